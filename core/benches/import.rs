//! Importing a long panel (`object_id,label,t,<sensors…>`): 2 000 objects × 100 readings × 12
//! sensors (200 000 rows, about 19 MB of CSV), from CSV and from Parquet — opening (which
//! validates every row) and streaming every object out, as `dfr import` does before it writes.
//!
//! The files are generated once per run in a temporary folder from a seeded xorshift
//! generator. Run: `cargo bench -p dfr-core --bench import`.

use std::hint::black_box;
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow::datatypes::{DataType, Field, Schema};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dfr_core::sources::csv::CsvSource;
use dfr_core::sources::parquet::ParquetSource;
use dfr_core::{ImportOptions, PanelSource};
use parquet::arrow::ArrowWriter;

const OBJECTS: usize = 2_000;
const LENGTH: usize = 100;
const SENSORS: usize = 12;

fn value(k: u64) -> f64 {
    let mut x = k.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x2545_f491_4f6c_dd1d;
    x ^= x >> 29;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 32;
    (x >> 11) as f64 / (1u64 << 53) as f64
}

fn write_csv(path: &Path) {
    let file = std::fs::File::create(path).expect("create");
    let mut w = std::io::BufWriter::new(file);
    let names: Vec<String> = (0..SENSORS).map(|s| format!("s{s}")).collect();
    writeln!(w, "object_id,label,t,{}", names.join(",")).expect("write");
    let mut k = 0;
    for o in 0..OBJECTS {
        for t in 0..LENGTH {
            write!(w, "o{o},c{},{t}", o % 14).expect("write");
            for _ in 0..SENSORS {
                k += 1;
                write!(w, ",{:.6}", value(k)).expect("write");
            }
            writeln!(w).expect("write");
        }
    }
    w.flush().expect("flush");
}

fn write_parquet(path: &Path) {
    let mut fields = vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("t", DataType::Int64, false),
    ];
    fields.extend((0..SENSORS).map(|s| Field::new(format!("s{s}"), DataType::Float64, true)));
    let schema = Arc::new(Schema::new(fields));
    let file = std::fs::File::create(path).expect("create");
    let mut writer = ArrowWriter::try_new(file, schema.clone(), None).expect("writer");
    let per_batch = 100;
    let mut k = 0;
    for first in (0..OBJECTS).step_by(per_batch) {
        let rows = per_batch * LENGTH;
        let object = |r: usize| first + r / LENGTH;
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(StringArray::from_iter_values((0..rows).map(|r| format!("o{}", object(r))))),
            Arc::new(StringArray::from_iter_values(
                (0..rows).map(|r| format!("c{}", object(r) % 14)),
            )),
            Arc::new(Int64Array::from_iter_values((0..rows).map(|r| (r % LENGTH) as i64))),
        ];
        let mut values: Vec<Vec<f64>> = (0..SENSORS).map(|_| Vec::with_capacity(rows)).collect();
        for _ in 0..rows {
            for column in values.iter_mut() {
                k += 1;
                column.push(value(k));
            }
        }
        columns.extend(values.into_iter().map(|v| Arc::new(Float64Array::from(v)) as ArrayRef));
        writer
            .write(&RecordBatch::try_new(schema.clone(), columns).expect("batch"))
            .expect("write");
    }
    writer.close().expect("close");
}

fn drain(mut source: impl PanelSource) -> usize {
    let mut n = 0;
    while let Some(o) = source.next_object().expect("streams") {
        n += black_box(o).len();
    }
    n
}

fn import(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let (csv, pq) = (dir.path().join("panel.csv"), dir.path().join("panel.parquet"));
    write_csv(&csv);
    write_parquet(&pq);
    let options = ImportOptions::default();
    let mut group = c.benchmark_group("import");
    group.sample_size(10);
    group.throughput(Throughput::Elements((OBJECTS * LENGTH) as u64));
    group.bench_function(format!("csv/{OBJECTS}x{LENGTH}x{SENSORS}"), |b| {
        b.iter(|| drain(CsvSource::open(&csv, &options).expect("valid")))
    });
    group.bench_function(format!("parquet/{OBJECTS}x{LENGTH}x{SENSORS}"), |b| {
        b.iter(|| drain(ParquetSource::open(&pq, &options).expect("valid")))
    });
    group.finish();
}

criterion_group!(benches, import);
criterion_main!(benches);
