use std::path::Path;
use std::time::Instant;
use dfr_store::{TrendQuery, query_object_summaries};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = Path::new(&args[1]);
    let n: usize = args[2].parse().unwrap();
    let q = match args[3].as_str() {
        "pair" => TrendQuery { pair: Some(("s03".into(), "s07".into())), ..Default::default() },
        "peak" => TrendQuery { peak_at: Some(6), ..Default::default() },
        "classtop" => TrendQuery { class: Some("c05".into()), top: Some(10), ..Default::default() },
        _ => TrendQuery { pair: Some(("s03".into(), "s07".into())), peak_at: Some(6), ..Default::default() },
    };
    for _ in 0..n {
        let t = Instant::now();
        let r = query_object_summaries(path, &q).unwrap();
        println!("{} rows {:?}", r.rows.len(), t.elapsed());
    }
}
