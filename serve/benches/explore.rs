//! The explorer's answers on a run of ten million trends (issue #19: the peak map and a trend
//! view in under 100 ms), timed through the real server over loopback HTTP.
//!
//! Builds once, in a temporary workspace: a finished mining run of 150 000 objects × 66 pairs
//! (12 sensors) = 9.9 million object-level trends (T − 1 = 9 values each) in 14 classes, written
//! through the store's sorted [`SummaryWriter`], with its 14 × 66 class trends in the catalog
//! (through [`Workspace::save_class_trends`]) beside 100 other runs' (93 324 rows in all). Then
//! starts `dfr_serve::serve` on a free loopback port and times, each as one HTTP request (a new
//! connection, the JSON read whole):
//!
//! - `peaks`: `/api/runs/1/peaks`, the peak map (classes × t);
//! - `cell`: `/api/runs/1/trends?class=c05&peak_at=6`, the pairs of a clicked cell;
//! - `trend_mean`: `/api/runs/1/trends?class=c05&pair=s03,s07`, the trend view's mean trend;
//! - `trend_objects`: `/api/runs/1/trends?level=object&class=c05&pair=s03,s07`, the peaks of
//!   the class's 10 715 objects behind it (from the summaries' Parquet file, pruned by its
//!   statistics);
//! - `top`: `/api/runs/1/trends?class=c05&top=10`, the trend view of a class's 10 strongest pairs.
//!
//! Run: `cargo bench -p dfr-serve --bench explore`. `DFR_BENCH_OBJECTS` changes the number of
//! objects (150000); `DFR_BENCH_WORKSPACE=DIR` builds the workspace there (a new folder) and
//! keeps it, or reuses it when it already holds the run.

use std::io::{Read as _, Write as _};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use dfr_core::trends::{ClassPairTrend, ClassTrendBuilder, ObjectTrendRef, TrendSummary};
use dfr_store::{NewRun, SummaryWriter, Workspace};

const CLASSES: usize = 14;
const SENSORS: usize = 12;
const VALUES: usize = 9;

/// xorshift64*: a fast deterministic stream of numbers in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn new_run(parameters: &serde_json::Value) -> NewRun<'_> {
    NewRun {
        kind: "mine",
        dataset: "synthetic",
        dataset_hash: "bench",
        parameters,
        plugins: parameters,
        pipeline: None,
        seed: None,
    }
}

/// Builds the workspace at `root` (run 1: `objects` objects, finished), unless it holds it.
async fn build(root: &Path, objects: usize) {
    if root.join("runs/1/summaries.parquet").is_file() {
        println!("reusing the workspace at {}", root.display());
        return;
    }
    let ws = Workspace::open_or_create(root).await.expect("workspace");
    let params = serde_json::json!({});
    let run = ws.start_run(&new_run(&params)).await.expect("run");
    let summaries = ws.run_dir(run).expect("run dir").join("summaries.parquet");
    let pairs: Vec<(String, String)> = (0..SENSORS)
        .flat_map(|a| (a + 1..SENSORS).map(move |b| (format!("s{a:02}"), format!("s{b:02}"))))
        .collect();
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let preferred: Vec<Vec<(usize, f64)>> = (0..CLASSES)
        .map(|_| {
            (0..pairs.len())
                .map(|_| ((rng.next() * VALUES as f64) as usize, 0.2 + rng.next()))
                .collect()
        })
        .collect();
    let mut builders = vec![vec![ClassTrendBuilder::new(); pairs.len()]; CLASSES];
    let started = Instant::now();
    let mut writer = SummaryWriter::create(&summaries).expect("writer");
    let mut values = vec![None; VALUES];
    for o in 0..objects {
        let c = o % CLASSES;
        let (object_id, class) = (format!("obj{o:07}"), format!("c{c:02}"));
        for (p, (a, b)) in pairs.iter().enumerate() {
            let (t, strength) = preferred[c][p];
            let bump = rng.next() < 0.6;
            for (i, v) in values.iter_mut().enumerate() {
                let noise = (rng.next() - 0.5) * 0.3;
                let signal = if bump && i == t { strength } else { 0.0 };
                *v = (rng.next() > 0.01).then_some(noise + signal);
            }
            builders[c][p].add(&values);
            let summary = TrendSummary::of(&values, 0.0);
            let trend =
                ObjectTrendRef { object_id: &object_id, class: &class, a, b, summary: &summary };
            writer.push(trend).expect("push");
        }
    }
    let written = writer.finish().expect("finish");
    let classes: Vec<ClassPairTrend> = (0..CLASSES)
        .flat_map(|c| {
            let builders = &builders[c];
            pairs.iter().zip(builders).map(move |((a, b), builder)| ClassPairTrend {
                class: format!("c{c:02}"),
                a: a.clone(),
                b: b.clone(),
                trend: builder.finish(),
            })
        })
        .collect();
    ws.save_class_trends(run, &classes).await.expect("class trends");
    let outputs = serde_json::json!({"summaries": "runs/1/summaries.parquet"});
    ws.finish_run(run, &serde_json::json!({}), &outputs, &[]).await.expect("finished");
    for _ in 0..100 {
        let other = ws.start_run(&new_run(&params)).await.expect("run");
        ws.save_class_trends(other, &classes).await.expect("class trends");
        ws.finish_run(other, &serde_json::json!({}), &outputs, &[]).await.expect("finished");
    }
    ws.close().await;
    println!(
        "built {} object trends ({objects} objects × {} pairs) and {} class trends (+100 runs' \
         as many) in {:.1} s",
        written.rows,
        pairs.len(),
        classes.len(),
        started.elapsed().as_secs_f64()
    );
}

/// One GET over a new loopback connection; the body's length (the status must be 200).
fn get(addr: SocketAddr, path: &str) -> usize {
    let mut stream = TcpStream::connect(addr).expect("connect");
    write!(stream, "GET {path} HTTP/1.0\r\nHost: {addr}\r\n\r\n").expect("send");
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).expect("read");
    assert!(
        raw.starts_with(b"HTTP/1.0 200") || raw.starts_with(b"HTTP/1.1 200"),
        "{path}: {}",
        String::from_utf8_lossy(&raw[..raw.len().min(400)])
    );
    raw.len()
}

fn explore(c: &mut Criterion) {
    let objects =
        std::env::var("DFR_BENCH_OBJECTS").ok().and_then(|v| v.parse().ok()).unwrap_or(150_000);
    let temp = tempfile::tempdir().expect("a temporary folder");
    let root = std::env::var_os("DFR_BENCH_WORKSPACE")
        .map_or_else(|| temp.path().join("ws"), std::path::PathBuf::from);
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("rt");
    runtime.block_on(build(&root, objects));
    drop(runtime);
    // The server, on its own thread and runtime (as `dfr serve` runs it).
    let (tx, rx) = std::sync::mpsc::channel();
    let served = root.clone();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("rt");
        let loopback: SocketAddr = "127.0.0.1:0".parse().expect("an address");
        let outcome =
            rt.block_on(dfr_serve::serve(&served, &[], loopback, |a| tx.send(a).expect("send")));
        outcome.expect("served");
    });
    let addr = rx.recv().expect("the server's address");
    let mut group = c.benchmark_group("explore");
    group.sample_size(20);
    for (name, path) in [
        ("peaks", "/api/runs/1/peaks"),
        ("cell", "/api/runs/1/trends?class=c05&peak_at=6"),
        ("trend_mean", "/api/runs/1/trends?class=c05&pair=s03,s07"),
        ("trend_objects", "/api/runs/1/trends?level=object&class=c05&pair=s03,s07"),
        ("top", "/api/runs/1/trends?class=c05&top=10"),
    ] {
        println!("{name}: {path} answers {} bytes", get(addr, path));
        group.bench_function(name, |b| b.iter(|| get(addr, path)));
    }
    group.finish();
}

criterion_group!(benches, explore);
criterion_main!(benches);
