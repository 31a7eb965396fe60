//! The dfr side of `bench/peers.py` for the in-memory and from-Parquet dFr items: a plain
//! program (no criterion) that mines the panel `peers.py` wrote and prints one JSON object of
//! timings, so that the Python peer and dfr work on the very same numbers in one run.
//!
//! ```text
//! peer dense   --panel FILE.f64 --objects N --timepoints T --sensors V [--reps R]
//! peer parquet --file FILE.parquet [--reps R]
//! ```
//!
//! - `dense`: FILE holds N × T × V little-endian f64 (numpy's `tofile`). Times [`mine_dense`]
//!   into an N × (T − 1) × pairs output allocated once and reused (so page faults are not
//!   counted), and beside it the machine's limit for that output: a plain parallel write of the
//!   same number of f64 values into the same buffer (`fill`, both with a non-zero value, i.e.
//!   ordinary stores, and with 0.0, which the C library's `memset` may do with streaming
//!   stores).
//! - `parquet`: FILE is a long panel (`object_id, label, t, <sensors…>`, every object the same
//!   number of rows, in order). Times reading it into a dense panel and mining it, end to end.
//!
//! Both print the sum of the finite dFr values, which `peers.py` compares with numpy's.
//! Build and find it with `cargo bench -p dfr-plugin-dfr --bench peer --no-run`.

use std::time::Instant;

use dfr_plugin_dfr::miner::{DenseShape, Pairs, mine_dense};
use dfr_plugin_sdk::arrow::array::{Array, AsArray};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Float64Type};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use rayon::prelude::*;

/// ε of the definition (DESIGN.md 2.4), as `peers.py` uses it.
const EPSILON: f64 = 0.01;

type Result<T> = std::result::Result<T, String>;

/// The value following `--name` among the arguments.
fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn number(args: &[String], name: &str, default: Option<usize>) -> Result<usize> {
    match arg(args, name) {
        Some(v) => v.parse().map_err(|_| format!("{name} must be a whole number, not '{v}'")),
        None => default.ok_or_else(|| format!("{name} is required")),
    }
}

/// Seconds of each of `reps` runs of `f`.
fn time(reps: usize, mut f: impl FnMut() -> Result<()>) -> Result<Vec<f64>> {
    (0..reps)
        .map(|_| {
            let started = Instant::now();
            f()?;
            Ok(started.elapsed().as_secs_f64())
        })
        .collect()
}

fn finite_sum(values: &[f64]) -> f64 {
    values.par_chunks(1 << 16).map(|c| c.iter().filter(|x| x.is_finite()).sum::<f64>()).sum()
}

fn json_list(xs: &[f64]) -> String {
    let items: Vec<String> = xs.iter().map(|x| format!("{x:.6}")).collect();
    format!("[{}]", items.join(", "))
}

fn dense(args: &[String]) -> Result<String> {
    let path = arg(args, "--panel").ok_or("--panel is required")?;
    let shape = DenseShape {
        objects: number(args, "--objects", None)?,
        timepoints: number(args, "--timepoints", None)?,
        sensors: number(args, "--sensors", None)?,
    };
    let reps = number(args, "--reps", Some(5))?;
    let bytes = std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?;
    if bytes.len() != shape.readings() * 8 {
        return Err(format!("{path}: {} bytes, not {} f64 values", bytes.len(), shape.readings()));
    }
    let panel: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect();
    drop(bytes);
    let pairs = Pairs::all(shape.sensors);
    let mut out = vec![0.0f64; shape.values(&pairs)];
    // Warm the buffer once (page faults), then time.
    out.par_chunks_mut(1 << 16).for_each(|c| c.fill(1.0));
    let write_stores = time(reps, || {
        out.par_chunks_mut(1 << 16).for_each(|c| c.fill(1.0));
        Ok(())
    })?;
    let write_memset = time(reps, || {
        out.par_chunks_mut(1 << 16).for_each(|c| c.fill(0.0));
        Ok(())
    })?;
    let mine = time(reps, || mine_dense(&panel, shape, &pairs, EPSILON, &mut out))?;
    Ok(format!(
        "{{\"values\": {}, \"threads\": {}, \"mine\": {}, \"write_stores\": {}, \
         \"write_memset\": {}, \"sum\": {:.17e}}}",
        out.len(),
        rayon::current_num_threads(),
        json_list(&mine),
        json_list(&write_stores),
        json_list(&write_memset),
        finite_sum(&out)
    ))
}

/// Reads a long Parquet panel into a dense objects × T × V buffer.
fn read_parquet(path: &str) -> Result<(Vec<f64>, DenseShape)> {
    let file = std::fs::File::open(path).map_err(|e| format!("{path}: {e}"))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| e.to_string())?;
    let schema = builder.schema().clone();
    let rows = builder.metadata().file_metadata().num_rows() as usize;
    let sensors: Vec<usize> = (0..schema.fields().len())
        .filter(|&i| {
            !["object_id", "label", "split", "t"].contains(&schema.field(i).name().as_str())
        })
        .collect();
    let id_col = schema.index_of("object_id").map_err(|e| e.to_string())?;
    let reader = builder.with_batch_size(64 * 1024).build().map_err(|e| e.to_string())?;
    let v = sensors.len();
    let mut panel = vec![0.0f64; rows * v];
    let (mut row, mut objects, mut last_id): (usize, usize, Option<String>) = (0, 0, None);
    for batch in reader {
        let batch = batch.map_err(|e| e.to_string())?;
        let n = batch.num_rows();
        let ids = cast(batch.column(id_col), &DataType::Utf8).map_err(|e| e.to_string())?;
        let ids = ids.as_string::<i32>();
        for r in 0..n {
            if last_id.as_deref() != Some(ids.value(r)) {
                objects += 1;
                last_id = Some(ids.value(r).to_string());
            }
        }
        let block = &mut panel[row * v..(row + n) * v];
        for (j, &c) in sensors.iter().enumerate() {
            let col = cast(batch.column(c), &DataType::Float64).map_err(|e| e.to_string())?;
            let col = col.as_primitive::<Float64Type>();
            for (r, x) in col.values().iter().enumerate() {
                block[r * v + j] = if col.is_null(r) { f64::NAN } else { *x };
            }
        }
        row += n;
    }
    if objects == 0 || !rows.is_multiple_of(objects) {
        return Err(format!("{path}: {rows} rows are not {objects} objects of equal length"));
    }
    Ok((panel, DenseShape { objects, timepoints: rows / objects, sensors: v }))
}

fn from_parquet(args: &[String]) -> Result<String> {
    let path = arg(args, "--file").ok_or("--file is required")?;
    let reps = number(args, "--reps", Some(3))?;
    let mut read = Vec::new();
    let mut last: Option<(Vec<f64>, usize)> = None;
    let total = time(reps, || {
        let started = Instant::now();
        let (panel, shape) = read_parquet(&path)?;
        read.push(started.elapsed().as_secs_f64());
        let pairs = Pairs::all(shape.sensors);
        let mut out = vec![0.0f64; shape.values(&pairs)];
        mine_dense(&panel, shape, &pairs, EPSILON, &mut out)?;
        let n = out.len();
        last = Some((out, n));
        Ok(())
    })?;
    let (out, n) = last.ok_or("no repetition ran")?;
    Ok(format!(
        "{{\"values\": {n}, \"threads\": {}, \"total\": {}, \"read\": {}, \"sum\": {:.17e}}}",
        rayon::current_num_threads(),
        json_list(&total),
        json_list(&read),
        finite_sum(&out)
    ))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let result = match args.first().map(String::as_str) {
        Some("dense") => dense(&args),
        Some("parquet") => from_parquet(&args),
        // `cargo bench` without arguments runs every bench target: nothing to do here.
        None => return,
        Some(other) => Err(format!("unknown mode '{other}' (dense, parquet)")),
    };
    match result {
        Ok(json) => println!("{json}"),
        Err(e) => {
            eprintln!("peer: {e}");
            std::process::exit(1);
        }
    }
}
