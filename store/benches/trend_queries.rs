//! The analysts' trend queries over ten million stored trends (issue #5, DESIGN.md §4: "the
//! trend queries answer in milliseconds on millions of trends").
//!
//! Builds once, in a temporary workspace: 150 000 objects × 66 pairs (12 sensors) = 9.9 million
//! object-level summaries with T − 1 = 9 values each, in 14 classes, written through the real
//! writer ([`SummaryWriter`], which sorts each buffer into row groups), and their 14 × 66 class-level
//! trends in a real SQLite catalog (through [`Workspace::save_class_trends`]), beside the class
//! trends of other runs so that the table is not trivially small. Then times:
//!
//! - class level (SQLite): `--peak-at 6`; `--pair s03,s07`; `--class c05 --peak-at 6 --top 10`;
//! - object level (Parquet, pruned by statistics): `--pair s03,s07`; `--peak-at 6`;
//!   `--pair s03,s07 --peak-at 6`; `--class c05 --top 10`. Each iteration opens the file and
//!   reads its footer and page index, as `dfr trends` does; `open_only` (a class no row group
//!   holds) times that opening and the pruning alone.
//!
//! With `DFR_BENCH_TRENDS=runs/<id>/trends.parquet` it also times reading one pair's full trends
//! from a mined run's stored trends (what `dfr plot --pair` reads), for the stored-versus-
//! recomputed comparison in docs/trends.md.
//!
//! Run: `cargo bench -p dfr-store --bench trend_queries`. Sizes can be changed for measuring the
//! layout: `DFR_BENCH_OBJECTS` (150000), `DFR_BENCH_ROW_GROUP_ROWS`, `DFR_BENCH_PAGE_ROWS`,
//! `DFR_BENCH_PEAK_PAGE_ROWS`,
//! `DFR_BENCH_BUFFER_ROWS` (the writer's defaults), `DFR_BENCH_OTHER_RUNS` (100); and
//! `DFR_BENCH_WORKSPACE=DIR` builds the workspace there (a new folder) and keeps it.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use arrow::array::{Array, AsArray, RecordBatchReader};
use criterion::{Criterion, criterion_group, criterion_main};
use dfr_core::trends::{ClassPairTrend, ClassTrendBuilder, ObjectTrendRef, TrendSummary};
use dfr_store::{
    NewRun, SummaryLayout, SummaryWriter, TrendQuery, Workspace, open_panel_file,
    query_object_summaries,
};

const CLASSES: usize = 14;
const SENSORS: usize = 12;
const VALUES: usize = 9;

/// A size from the environment, or its default.
fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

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

fn sensor(i: usize) -> String {
    format!("s{i:02}")
}

fn class(i: usize) -> String {
    format!("c{i:02}")
}

/// Every pair (a before b), 66 for 12 sensors.
fn pairs() -> Vec<(String, String)> {
    (0..SENSORS).flat_map(|a| (a + 1..SENSORS).map(move |b| (sensor(a), sensor(b)))).collect()
}

fn new_run<'a>(parameters: &'a serde_json::Value) -> NewRun<'a> {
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

/// The built data: the workspace, the run, its summaries file.
struct Built {
    ws: Workspace,
    run: i64,
    summaries: PathBuf,
}

/// Builds the workspace at `root`: the run's object summaries through the sorted writer, its
/// class-level trends and `other_runs` runs' worth of other class-level trends in the catalog.
async fn build(root: &Path, objects: usize, layout: SummaryLayout, other_runs: usize) -> Built {
    let ws = Workspace::open_or_create(root).await.expect("workspace");
    let params = serde_json::json!({});
    let run = ws.start_run(&new_run(&params)).await.expect("run");
    let summaries = ws.run_dir(run).expect("run dir").join("summaries.parquet");
    let pairs = pairs();
    // Each (class, pair) has a t its objects tend to peak at, and a strength.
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
    let mut writer = SummaryWriter::with_layout(&summaries, layout).expect("writer");
    let mut values = vec![None; VALUES];
    for o in 0..objects {
        let c = o % CLASSES;
        let object_id = format!("obj{o:07}");
        for (p, (a, b)) in pairs.iter().enumerate() {
            let (t, strength) = preferred[c][p];
            let bump = rng.next() < 0.6;
            for (i, v) in values.iter_mut().enumerate() {
                let noise = (rng.next() - 0.5) * 0.3;
                let signal = if bump && i == t { strength } else { 0.0 };
                *v = (rng.next() > 0.01).then_some(noise + signal);
            }
            builders[c][p].add(&values);
            let class = class(c);
            let summary = TrendSummary::of(&values, 0.0);
            writer
                .push(ObjectTrendRef {
                    object_id: &object_id,
                    class: &class,
                    a,
                    b,
                    summary: &summary,
                })
                .expect("push");
        }
    }
    let generated = started.elapsed().as_secs_f64();
    let written = writer.finish().expect("finish");
    let total = started.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&summaries).map(|m| m.len()).unwrap_or(0);
    println!(
        "object level: {} rows ({objects} objects × {} pairs) written in {total:.1} s \
         (generating and pushing {generated:.1} s, the last buffer and closing {:.1} s); {} buffers; \
         {} row groups; {:.1} MiB ({:.1} bytes/row); layout {layout:?}",
        written.rows,
        pairs.len(),
        total - generated,
        written.buffers,
        written.row_groups,
        bytes as f64 / (1 << 20) as f64,
        bytes as f64 / written.rows.max(1) as f64,
    );

    let classes: Vec<ClassPairTrend> = (0..CLASSES)
        .flat_map(|c| {
            let builders = &builders[c];
            pairs.iter().zip(builders).map(move |((a, b), builder)| ClassPairTrend {
                class: class(c),
                a: a.clone(),
                b: b.clone(),
                trend: builder.finish(),
            })
        })
        .collect();
    let started = Instant::now();
    ws.save_class_trends(run, &classes).await.expect("class trends");
    for _ in 0..other_runs {
        let other = ws.start_run(&new_run(&params)).await.expect("run");
        ws.save_class_trends(other, &classes).await.expect("class trends");
    }
    println!(
        "class level: {} rows for the run + {} of {other_runs} other runs in the catalog, \
         saved in {:.1} s",
        classes.len(),
        classes.len() * other_runs,
        started.elapsed().as_secs_f64()
    );
    Built { ws, run, summaries }
}

/// The process's peak resident memory so far (Linux), for the writer's memory bound.
fn peak_memory() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM:")).map(str::to_string))
        .map_or_else(|| "unknown".into(), |l| l.trim_start_matches("VmHWM:").trim().to_string())
}

fn pair(a: &str, b: &str) -> Option<(String, String)> {
    Some((a.to_string(), b.to_string()))
}

fn trend_queries(c: &mut Criterion) {
    let objects = env("DFR_BENCH_OBJECTS", 150_000);
    let defaults = SummaryLayout::default();
    let layout = SummaryLayout {
        buffer_rows: env("DFR_BENCH_BUFFER_ROWS", defaults.buffer_rows),
        row_group_rows: env("DFR_BENCH_ROW_GROUP_ROWS", defaults.row_group_rows),
        page_rows: env("DFR_BENCH_PAGE_ROWS", defaults.page_rows),
        peak_page_rows: env("DFR_BENCH_PEAK_PAGE_ROWS", defaults.peak_page_rows),
    };
    let other_runs = env("DFR_BENCH_OTHER_RUNS", 100);
    // A temporary workspace, removed at the end; or DFR_BENCH_WORKSPACE, kept for inspection
    // (with DuckDB, polars or `dfr sql`).
    let temp = tempfile::tempdir().expect("tempdir");
    let root = std::env::var_os("DFR_BENCH_WORKSPACE")
        .map_or_else(|| temp.path().to_path_buf(), PathBuf::from);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    let built = rt.block_on(build(&root, objects, layout, other_runs));
    println!("peak memory while building: {}", peak_memory());

    let class_queries = [
        ("peak_at_6", TrendQuery { peak_at: Some(6), ..TrendQuery::default() }),
        ("pair", TrendQuery { pair: pair("s03", "s07"), ..TrendQuery::default() }),
        (
            "class_peak_at_top10",
            TrendQuery {
                class: Some(class(5)),
                peak_at: Some(6),
                top: Some(10),
                ..TrendQuery::default()
            },
        ),
    ];
    let mut group = c.benchmark_group("class_level");
    for (name, q) in &class_queries {
        let rows = rt.block_on(built.ws.class_trends(built.run, q)).expect("query");
        let plan = rt.block_on(built.ws.class_trends_plan(built.run, q)).expect("plan");
        println!("class_level/{name}: {} rows; plan: {}", rows.len(), plan.join(" | "));
        group.bench_function(*name, |b| {
            b.iter(|| black_box(rt.block_on(built.ws.class_trends(built.run, q)).expect("query")))
        });
    }
    group.finish();

    let object_queries = [
        // No row group can match: opening the file, its footer and page index, and pruning.
        ("open_only", TrendQuery { class: Some("nosuch".into()), ..TrendQuery::default() }),
        ("pair", TrendQuery { pair: pair("s03", "s07"), ..TrendQuery::default() }),
        ("peak_at_6", TrendQuery { peak_at: Some(6), ..TrendQuery::default() }),
        (
            "pair_peak_at_6",
            TrendQuery { pair: pair("s03", "s07"), peak_at: Some(6), ..TrendQuery::default() },
        ),
        (
            "class_top10",
            TrendQuery { class: Some(class(5)), top: Some(10), ..TrendQuery::default() },
        ),
    ];
    let mut group = c.benchmark_group("object_level");
    group.sample_size(10);
    for (name, q) in &object_queries {
        let got = query_object_summaries(&built.summaries, q).expect("query");
        let s = &got.scan;
        println!(
            "object_level/{name}: {} rows; read {} of {} row groups, {} of {} rows selected by \
             the page index, {} decoded in full",
            got.len(),
            s.row_groups_read.len(),
            s.row_groups,
            s.rows_selected,
            s.rows,
            s.rows_matched
        );
        group.bench_function(*name, |b| {
            b.iter(|| black_box(query_object_summaries(&built.summaries, q).expect("query")))
        });
    }
    // The same query with every row turned into an `ObjectTrendRow` (strings and all), as
    // `dfr trends --json` does before printing: the cost of materialising a million rows.
    let (_, q) = &object_queries[2];
    group.bench_function("peak_at_6_as_rows", |b| {
        b.iter(|| {
            let found = query_object_summaries(&built.summaries, q).expect("query");
            black_box(found.rows().filter_map(|r| r.peak_t).sum::<i64>())
        })
    });
    group.finish();

    if let Ok(trends) = std::env::var("DFR_BENCH_TRENDS") {
        stored_pair(c, Path::new(&trends));
    }
    rt.block_on(built.ws.close());
}

/// Reads one pair's full trends from a mined run's `trends.parquet` (in the miner's order, by
/// object then t then pair, so every row group holds every pair and the whole file is read):
/// the first pair found, as `dfr plot --pair` would.
fn stored_pair(c: &mut Criterion, path: &Path) {
    let first = open_panel_file(path).expect("trends file").next().expect("a batch").expect("ok");
    let (a, b) = (first.column(3).as_string::<i32>(), first.column(4).as_string::<i32>());
    let (a, b) = (a.value(0).to_string(), b.value(0).to_string());
    let read = || {
        let reader = open_panel_file(path).expect("trends file");
        let schema = reader.schema();
        let (ai, bi) = (schema.index_of("a").expect("a"), schema.index_of("b").expect("b"));
        let mut rows = 0usize;
        for batch in reader {
            let batch = batch.expect("batch");
            let (x, y) = (batch.column(ai).as_string::<i32>(), batch.column(bi).as_string::<i32>());
            rows += (0..batch.num_rows())
                .filter(|&r| !x.is_null(r) && x.value(r) == a && y.value(r) == b)
                .count();
        }
        rows
    };
    println!("stored_trends/one_pair: {a},{b}: {} rows of {}", read(), path.display());
    let mut group = c.benchmark_group("stored_trends");
    group.sample_size(10);
    group.bench_function("one_pair", |bench| bench.iter(|| black_box(read())));
    group.finish();
}

criterion_group!(benches, trend_queries);
criterion_main!(benches);
