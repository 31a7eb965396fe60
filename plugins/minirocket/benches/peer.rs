//! The dfr side of `bench/peers.py`'s MiniRocket item: a plain program (no criterion) that fits
//! MiniRocket on the series `peers.py` wrote and transforms them, printing one JSON object, so
//! that aeon's `MiniRocket` and dfr's work on the very same numbers.
//!
//! ```text
//! peer --file F --objects N --channels C --length L [--features K] [--reps R]
//! ```
//!
//! `F` holds N series of C channels of L readings (little-endian f64, object-major then
//! channel-major). Prints the seconds of each fit and of each transform of all N series. Build
//! and find it with `cargo bench -p dfr-plugin-minirocket --bench peer --no-run`.

use std::time::Instant;

use dfr_plugin_minirocket::{MiniRocket, MiniRocketParams};

type Result<T> = std::result::Result<T, String>;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn number(args: &[String], name: &str, default: Option<usize>) -> Result<usize> {
    match (arg(args, name), default) {
        (Some(v), _) => v.parse().map_err(|_| format!("{name} must be a whole number")),
        (None, Some(d)) => Ok(d),
        (None, None) => Err(format!("{name} is required")),
    }
}

fn run(args: &[String]) -> Result<String> {
    let file = arg(args, "--file").ok_or("--file is required")?;
    let objects = number(args, "--objects", None)?;
    let channels = number(args, "--channels", None)?;
    let length = number(args, "--length", None)?;
    let features = number(args, "--features", Some(10_000))?;
    let reps = number(args, "--reps", Some(5))?;
    let bytes = std::fs::read(&file).map_err(|e| format!("{file}: {e}"))?;
    let per = channels * length;
    if bytes.len() != objects * per * 8 {
        return Err(format!(
            "{file}: {} bytes are not {objects} × {channels} × {length} f64",
            bytes.len()
        ));
    }
    let values: Vec<f32> = bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
        .collect();
    let series: Vec<Vec<f32>> = values.chunks_exact(per).map(<[f32]>::to_vec).collect();
    let params =
        MiniRocketParams::new().num_features(features).check().map_err(|e| e.to_string())?;
    let (mut fit, mut transform) = (Vec::new(), Vec::new());
    let mut kept = 0;
    for _ in 0..reps {
        let started = Instant::now();
        let model =
            MiniRocket::fit(&params, &series, channels, length).map_err(|e| e.to_string())?;
        fit.push(started.elapsed().as_secs_f64());
        let started = Instant::now();
        let x = model.transform(&series);
        transform.push(started.elapsed().as_secs_f64());
        kept = x.first().map_or(0, Vec::len);
    }
    let list = |s: &[f64]| s.iter().map(|s| format!("{s:.7}")).collect::<Vec<_>>().join(", ");
    Ok(format!(
        "{{\"fit\": [{}], \"transform\": [{}], \"objects\": {objects}, \"features\": {kept}}}",
        list(&fit),
        list(&transform)
    ))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(json) => println!("{json}"),
        Err(e) => {
            eprintln!("peer: {e}");
            std::process::exit(2);
        }
    }
}
