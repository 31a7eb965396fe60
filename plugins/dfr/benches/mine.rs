//! The dFr miner on the panels of issue #7, in memory:
//!
//! - `dense/100000x12x10` and `dense/10000x64x50`: [`mine_dense`] on N objects × V sensors × T
//!   time points (every pair), into an output allocated once (59.4 M and 987.8 M values);
//!   beside each, `write/…`: a plain parallel write of the same number of f64 values into the
//!   same buffer — the machine's limit for producing the output.
//! - `stage/10000x12x10`: the plugin's stage (`DfrMiner::apply`) on Arrow panel batches, which
//!   also builds the trends table (`object_id, label, split, a, b, t, dfr`) that `dfr mine`
//!   stores.
//!
//! Readings are uniform in [0, 1] from a seeded xorshift generator, so every run mines the same
//! numbers. Run: `cargo bench -p dfr-plugin-dfr --bench mine` (the 64-sensor panel needs about
//! 8.2 GB of memory).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dfr_plugin_dfr::DfrMiner;
use dfr_plugin_dfr::miner::{DenseShape, Pairs, mine_dense};
use dfr_plugin_sdk::arrow::array::{
    ArrayRef, Float64Array, Int64Array, RecordBatch, RecordBatchIterator, StringArray,
};
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Schema};
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{BatchReader, Params, Stage};
use rayon::prelude::*;

/// `n` readings uniform in [0, 1), from a xorshift64 generator seeded with `seed`.
fn readings(n: usize, seed: u64) -> Vec<f64> {
    let mut state = seed.max(1);
    (0..n)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

fn dense(c: &mut Criterion) {
    let mut group = c.benchmark_group("dense");
    group.sample_size(10);
    for (objects, sensors, timepoints) in [(100_000, 12, 10), (10_000, 64, 50)] {
        let shape = DenseShape { objects, timepoints, sensors };
        let pairs = Pairs::all(sensors);
        let panel = readings(shape.readings(), 7);
        let mut out = vec![0.0f64; shape.values(&pairs)];
        group.throughput(Throughput::Elements(out.len() as u64));
        let name = format!("{objects}x{sensors}x{timepoints}");
        group.bench_function(format!("mine/{name}"), |b| {
            b.iter(|| {
                mine_dense(&panel, shape, &pairs, 0.01, &mut out).expect("shapes agree");
                black_box(out[out.len() / 2])
            });
        });
        group.bench_function(format!("write/{name}"), |b| {
            b.iter(|| {
                out.par_chunks_mut(1 << 16).for_each(|c| c.fill(1.0));
                black_box(out[out.len() / 2])
            });
        });
    }
    group.finish();
}

/// A panel as the normaliser hands it to the miner: batches of whole objects.
fn panel_batches(objects: usize, sensors: usize, timepoints: usize) -> Vec<RecordBatch> {
    let mut fields = vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
        Field::new("t", DataType::Int64, false),
    ];
    fields.extend((0..sensors).map(|s| Field::new(format!("s{s}"), DataType::Float64, true)));
    let schema = Arc::new(Schema::new(fields));
    let per_batch = 64 * 1024 / timepoints;
    let values = readings(objects * sensors * timepoints, 11);
    (0..objects)
        .step_by(per_batch)
        .map(|first| {
            let last = (first + per_batch).min(objects);
            let rows = (last - first) * timepoints;
            let object = |r: usize| first + r / timepoints;
            let mut columns: Vec<ArrayRef> = vec![
                Arc::new(StringArray::from_iter_values(
                    (0..rows).map(|r| format!("o{}", object(r))),
                )),
                Arc::new(StringArray::from_iter_values(
                    (0..rows).map(|r| format!("c{}", object(r) % 14)),
                )),
                Arc::new(StringArray::from_iter_values((0..rows).map(|_| "train"))),
                Arc::new(Int64Array::from_iter_values((0..rows).map(|r| (r % timepoints) as i64))),
            ];
            for s in 0..sensors {
                columns.push(Arc::new(Float64Array::from_iter_values(
                    (0..rows).map(|r| values[(first * timepoints + r) * sensors + s]),
                )));
            }
            RecordBatch::try_new(schema.clone(), columns).expect("panel batch")
        })
        .collect()
}

fn stage(c: &mut Criterion) {
    let (objects, sensors, timepoints) = (10_000, 12, 10);
    let batches = panel_batches(objects, sensors, timepoints);
    let schema = batches[0].schema();
    let pairs = sensors * (sensors - 1) / 2;
    let mut group = c.benchmark_group("stage");
    group.sample_size(10);
    group.throughput(Throughput::Elements((objects * pairs * (timepoints - 1)) as u64));
    group.bench_function(format!("{objects}x{sensors}x{timepoints}"), |b| {
        b.iter(|| {
            let params = json!({"epsilon": 0.01, "pairs": null});
            let params = Params::new(params.as_object().cloned().unwrap_or_default());
            let mut miner = DfrMiner::new(params).expect("valid parameters");
            let input: BatchReader = Box::new(RecordBatchIterator::new(
                batches.clone().into_iter().map(Ok),
                schema.clone(),
            ));
            let mut rows = 0;
            for batch in miner.apply(input).expect("a panel") {
                rows += batch.expect("mined").num_rows();
            }
            black_box(rows)
        });
    });
    group.finish();
}

criterion_group!(benches, dense, stage);
criterion_main!(benches);
