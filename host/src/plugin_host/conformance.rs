//! `dfr plugins check FILE`: a conformance suite a plugin author runs on a build, as sktime's
//! `check_estimator` does for estimators. Each check runs the plugin through the real ABI on
//! small generated inputs of its input kind and records passed or failed with a reason.

use std::path::Path;
use std::sync::Arc;

use arrow::array::{
    ArrayRef, Float64Array, Int64Array, RecordBatch, RecordBatchIterator, StringArray,
};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use dfr_plugin_sdk::abi::ABI_VERSION;
use dfr_plugin_sdk::{BatchReader, TableKind};
use serde::Serialize;
use serde_json::Map;

use super::{HostError, PluginLibrary};

/// One check's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct CheckResult {
    /// What was checked.
    pub check: String,
    /// Whether it held.
    pub passed: bool,
    /// Why not (or a note).
    pub detail: String,
}

/// Runs every check on the plugin at `path`. Loading failures are the first failed check.
pub fn check_plugin(path: &Path) -> Vec<CheckResult> {
    let mut results = Vec::new();
    let mut record = |check: &str, outcome: Result<String, String>| {
        let (passed, detail) = match outcome {
            Ok(d) => (true, d),
            Err(d) => (false, d),
        };
        results.push(CheckResult { check: check.to_string(), passed, detail });
        passed
    };
    let library = match PluginLibrary::load(path) {
        Ok(lib) => lib,
        Err(e) => {
            record("loads, speaks ABI version 1 and has valid metadata", Err(e.to_string()));
            return results;
        }
    };
    let meta = library.metadata().clone();
    record(
        "loads, speaks ABI version 1 and has valid metadata",
        Ok(format!(
            "{} {} ({}, {} → {})",
            meta.name, meta.version, meta.kind, meta.input, meta.output
        )),
    );
    record(
        "metadata names ABI version",
        if meta.abi_version == ABI_VERSION {
            Ok(format!("{ABI_VERSION}"))
        } else {
            Err(format!("{} ≠ {ABI_VERSION}", meta.abi_version))
        },
    );
    record(
        "parameter defaults satisfy the parameter schema",
        meta.resolve_params(&Map::new()).map(|p| format!("{} parameters", p.len())),
    );

    let cases: Vec<InputCase> = match inputs(meta.input) {
        Ok(cases) => cases,
        Err(e) => {
            record("generate inputs", Err(e));
            return results;
        }
    };
    let mut outputs = Vec::new();
    for (i, (name, batches, schema)) in cases.iter().enumerate() {
        let outcome = run_once(&library, schema.clone(), batches.clone(), true);
        // The typical input must work; the edge cases may be refused, but cleanly.
        let verdict = match &outcome {
            Ok((rows, _)) => {
                Ok(format!("{} rows", rows.iter().map(RecordBatch::num_rows).sum::<usize>()))
            }
            Err(e) if is_poison(&outcome) => Err(e.to_string()),
            Err(e @ HostError::WrongSchema { .. }) => Err(e.to_string()),
            Err(e) if i == 0 => Err(e.to_string()),
            Err(e) => Ok(format!("refused cleanly: {e}")),
        };
        let ok = record(
            &format!("{name}: output is of the declared kind '{}', without panic", meta.output),
            verdict,
        );
        if !ok && is_poison(&outcome) {
            record(
                "no panic poisoned the plugin",
                Err("the plugin panicked; later checks skipped".into()),
            );
            return results;
        }
        outputs.push(outcome.ok());
    }

    let (name, batches, schema) = &cases[0];
    let again = run_once(&library, schema.clone(), batches.clone(), true);
    record(
        &format!("{name}: fit then apply twice gives the same result"),
        match (&outputs[0], &again) {
            (Some((a, _)), Ok((b, _))) if a == b => Ok("identical".into()),
            (Some(_), Ok(_)) => Err("the two runs differ".into()),
            (_, Err(e)) => Err(e.to_string()),
            (None, _) => Err("the first run failed".into()),
        },
    );
    if meta.fitted {
        let restored = outputs[0].as_ref().map(|(out, state)| {
            let result = (|| -> Result<Vec<RecordBatch>, HostError> {
                let mut stage = library.instantiate(&Map::new())?;
                stage.load_state(state)?;
                collect(stage.apply(reader(schema.clone(), batches.clone()))?, &library)
            })();
            (out.clone(), result)
        });
        record(
            "fitted state round-trips through bytes",
            match restored {
                Some((a, Ok(b))) if a == b => Ok("same output after load_state".into()),
                Some((_, Ok(_))) => Err("output after load_state differs".into()),
                Some((_, Err(e))) => Err(e.to_string()),
                None => Err("the first run failed".into()),
            },
        );
    }
    results
}

fn is_poison<T>(outcome: &Result<T, HostError>) -> bool {
    matches!(outcome, Err(HostError::Plugin { status, .. }) if *status == dfr_plugin_sdk::abi::STATUS_PANIC || *status == dfr_plugin_sdk::abi::STATUS_POISONED)
        || matches!(outcome, Err(e) if e.to_string().contains("panicked"))
}

fn reader(schema: SchemaRef, batches: Vec<RecordBatch>) -> BatchReader {
    Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), schema))
}

fn collect(
    output: super::PluginOutput,
    library: &Arc<PluginLibrary>,
) -> Result<Vec<RecordBatch>, HostError> {
    output
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| HostError::Arrow { plugin: library.metadata().name.clone(), source })
}

/// Fits (if the stage is fitted) and applies with default parameters; returns the output
/// batches and the state bytes.
fn run_once(
    library: &Arc<PluginLibrary>,
    schema: SchemaRef,
    batches: Vec<RecordBatch>,
    fit: bool,
) -> Result<(Vec<RecordBatch>, Vec<u8>), HostError> {
    let mut stage = library.instantiate(&Map::new())?;
    let state = if fit && library.metadata().fitted {
        stage.fit(reader(schema.clone(), batches.clone()))?
    } else {
        Vec::new()
    };
    let output = collect(stage.apply(reader(schema, batches))?, library)?;
    Ok((output, state))
}

/// A named generated input: its batches and their schema.
type InputCase = (&'static str, Vec<RecordBatch>, SchemaRef);

/// Small inputs of a kind: typical, empty, one object, with nulls, with variable lengths. The
/// typical objects have 12 readings, so that stages resampling to the default T = 10 (which
/// refuse a T above the longest object) accept them.
fn inputs(kind: TableKind) -> Result<Vec<InputCase>, String> {
    let typical = generate(kind, &[12, 12, 12, 12], false)?;
    let schema = typical.schema();
    Ok(vec![
        ("typical input", vec![typical], schema.clone()),
        ("empty input", Vec::new(), schema.clone()),
        ("one object", vec![generate(kind, &[12], false)?], schema.clone()),
        ("null readings", vec![generate(kind, &[12, 12, 12, 12], true)?], schema.clone()),
        ("variable-length objects", vec![generate(kind, &[3, 12, 1, 6], false)?], schema),
    ])
}

/// A table of `kind` whose objects have these lengths, alternately `train` and `test`, two
/// classes; values are a deterministic smooth pattern in [0, 1].
fn generate(kind: TableKind, lengths: &[usize], nulls: bool) -> Result<RecordBatch, String> {
    let mut ids = Vec::new();
    let mut labels = Vec::new();
    let mut splits = Vec::new();
    let mut t = Vec::new();
    let per_row = matches!(kind, TableKind::Panel | TableKind::Trends);
    for (o, &len) in lengths.iter().enumerate() {
        for i in 0..(if per_row { len } else { 1 }) {
            ids.push(format!("o{o}"));
            labels.push(if o % 2 == 0 { "up" } else { "down" }.to_string());
            splits.push(if o < 2 { "train" } else { "test" }.to_string());
            t.push(i);
        }
    }
    let n = ids.len();
    let value = |row: usize, col: usize| -> Option<f64> {
        if nulls && (row + col) % 5 == 2 {
            return None;
        }
        let x = ((row * 7 + col * 3) % 11) as f64 / 10.0;
        Some(x)
    };
    let mut fields = vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
    ];
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(ids)),
        Arc::new(StringArray::from(labels.clone())),
        Arc::new(StringArray::from(splits)),
    ];
    let floats =
        |col: usize| Arc::new((0..n).map(|r| value(r, col)).collect::<Float64Array>()) as ArrayRef;
    match kind {
        TableKind::Panel => {
            fields.push(Field::new("t", DataType::Float64, false));
            columns.push(Arc::new(t.iter().map(|&i| i as f64).collect::<Float64Array>()));
            for (c, name) in ["s0", "s1", "s2"].iter().enumerate() {
                fields.push(Field::new(*name, DataType::Float64, true));
                columns.push(floats(c));
            }
        }
        TableKind::Trends => {
            fields.push(Field::new("a", DataType::Utf8, false));
            fields.push(Field::new("b", DataType::Utf8, false));
            fields.push(Field::new("t", DataType::Int64, false));
            fields.push(Field::new("dfr", DataType::Float64, true));
            columns.push(Arc::new(StringArray::from(vec!["s0"; n])));
            columns.push(Arc::new(StringArray::from(vec!["s1"; n])));
            columns.push(Arc::new(t.iter().map(|&i| i as i64 + 1).collect::<Int64Array>()));
            columns.push(floats(0));
        }
        TableKind::Features => {
            for c in 0..3 {
                fields.push(Field::new(format!("f{c}"), DataType::Float64, true));
                columns.push(floats(c));
            }
        }
        TableKind::Predictions => {
            fields.push(Field::new("predicted", DataType::Utf8, false));
            columns.push(Arc::new(StringArray::from(labels)));
            for class in ["down", "up"] {
                fields.push(Field::new(class, DataType::Float64, true));
                columns.push(floats(class.len()));
            }
        }
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(|e| e.to_string())
}
