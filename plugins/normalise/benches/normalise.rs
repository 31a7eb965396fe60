//! Resampling and normalising (DESIGN.md 2.1–2.3): 10 000 objects of 100 readings of 12
//! sensors (11 continuous, one discrete gripper of 3 states, like the simulated MIRA robot) to
//! T = 10 points — the three resampling modes alone, then the normaliser's whole work: fitting
//! the ranges on the training objects and normalising every object.
//!
//! Readings come from a seeded xorshift generator. Run:
//! `cargo bench -p dfr-plugin-normalise --bench normalise`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dfr_plugin_normalise::Normaliser;
use dfr_plugin_sdk::panel::{RecordedObject, SensorMeta, Series, Split};
use dfr_plugin_sdk::resample::{ResampleMode, Resampler};
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{Params, Stage};

const OBJECTS: usize = 10_000;
const LENGTH: usize = 100;

fn sensors() -> Vec<SensorMeta> {
    let mut s: Vec<SensorMeta> = (0..11).map(|i| SensorMeta::continuous(format!("s{i}"))).collect();
    s.push(SensorMeta::discrete("gripper", ["open", "half", "closed"]));
    s
}

fn objects() -> Vec<RecordedObject> {
    let mut state = 0x1234_5678_9abc_def1u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..OBJECTS)
        .map(|o| {
            let mut series: Vec<Series> = (0..11)
                .map(|_| Series::Continuous((0..LENGTH).map(|_| 10.0 * next() - 5.0).collect()))
                .collect();
            series.push(Series::Discrete(
                (0..LENGTH).map(|i| Some((i * 3 / LENGTH) as u32)).collect(),
            ));
            RecordedObject {
                id: format!("o{o}"),
                label: format!("c{}", o % 14),
                split: Some(if o % 4 == 0 { Split::Test } else { Split::Train }),
                t: (0..LENGTH).map(|i| i as f64 * 0.1).collect(),
                series,
            }
        })
        .collect()
}

fn resample(c: &mut Criterion) {
    let objects = objects();
    let mut group = c.benchmark_group("resample");
    group.throughput(Throughput::Elements(OBJECTS as u64));
    for mode in [ResampleMode::Pick, ResampleMode::Interpolate, ResampleMode::Mean] {
        let r = Resampler::new(10, mode).expect("valid");
        group.bench_function(format!("{mode}/{OBJECTS}x{LENGTH}x12"), |b| {
            b.iter(|| {
                for o in &objects {
                    black_box(r.resample(o).expect("resamples"));
                }
            })
        });
    }
    group.finish();
}

fn normalise(c: &mut Criterion) {
    let objects = objects();
    let mut group = c.benchmark_group("normalise");
    group.throughput(Throughput::Elements(OBJECTS as u64));
    group.bench_function(format!("fit+apply/pick/{OBJECTS}x{LENGTH}x12"), |b| {
        b.iter(|| {
            let params = json!({"timepoints": 10, "resample": "pick", "mode": "train"});
            let mut n =
                Normaliser::new(Params::of::<Normaliser>(params).expect("valid")).expect("valid");
            let sensors = sensors();
            // The clone is part of every variant.
            n.fit_objects(&sensors, objects.iter().cloned().map(Ok)).expect("fits");
            for o in &objects {
                black_box(n.normalise(&sensors, o.clone()).expect("normalises"));
            }
        })
    });
    group.finish();
}

/// The stage as the host runs it: fit on a stream of panel batches, then apply (every output
/// batch read), the objects cut across input batches of 8192 rows as a Parquet reader's are.
fn stage(c: &mut Criterion) {
    use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchIterator};
    use dfr_plugin_sdk::panel::PanelBatchBuilder;
    let objects = objects();
    let mut builder = PanelBatchBuilder::new(&sensors());
    objects.iter().for_each(|o| builder.push(o));
    let all = builder.finish();
    let batches: Vec<RecordBatch> = (0..all.num_rows())
        .step_by(8192)
        .map(|at| all.slice(at, 8192.min(all.num_rows() - at)))
        .collect();
    let input = || {
        Box::new(RecordBatchIterator::new(batches.clone().into_iter().map(Ok), all.schema()))
            as dfr_plugin_sdk::BatchReader
    };
    let mut group = c.benchmark_group("stage");
    group.throughput(Throughput::Elements(OBJECTS as u64));
    group.bench_function(format!("fit+apply/pick/{OBJECTS}x{LENGTH}x12"), |b| {
        b.iter(|| {
            let params = json!({"timepoints": 10, "resample": "pick", "mode": "train"});
            let mut n =
                Normaliser::new(Params::of::<Normaliser>(params).expect("valid")).expect("valid");
            n.fit(input()).expect("fits");
            for batch in n.apply(input()).expect("applies") {
                black_box(batch.expect("normalises"));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, resample, normalise, stage);
criterion_main!(benches);
