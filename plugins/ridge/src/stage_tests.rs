//! The stage through its Arrow tables: fit on the train rows only, predictions as the MLP
//! writes them, the state round trip, and refused inputs and states.

use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    AsArray, Float64Array, RecordBatch, RecordBatchIterator, StringArray,
};
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Float64Type, Schema};
use dfr_plugin_sdk::serde_json::{Map, Value};
use ndarray::Array2;

use super::*;

/// Ten objects of three classes, two features; the last four are test rows, and the last one
/// has a missing feature (read as 0).
fn table() -> (BatchReader, Array2<f64>, Vec<usize>) {
    let n = 10;
    let f = |i: usize| (i as f64 * 1.7).sin() + (i % 3) as f64;
    let g = |i: usize| (i as f64 * 0.9).cos() - (i % 3) as f64 * 0.5;
    let schema = Arc::new(Schema::new(vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
        Field::new("f", DataType::Float64, true),
        Field::new("g", DataType::Float64, true),
    ]));
    let ids: Vec<String> = (0..n).map(|i| format!("o{i}")).collect();
    let labels: Vec<String> = (0..n).map(|i| format!("c{}", i % 3)).collect();
    let splits: Vec<&str> = (0..n).map(|i| if i < 6 { "train" } else { "test" }).collect();
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![
            Arc::new(StringArray::from(ids)),
            Arc::new(StringArray::from(labels)),
            Arc::new(StringArray::from(splits)),
            Arc::new((0..n).map(|i| Some(f(i))).collect::<Float64Array>()),
            Arc::new((0..n).map(|i| (i != 9).then(|| g(i))).collect::<Float64Array>()),
        ],
    )
    .expect("batch");
    let train = Array2::from_shape_fn((6, 2), |(i, j)| if j == 0 { f(i) } else { g(i) });
    let reader = Box::new(RecordBatchIterator::new(vec![Ok(batch)], schema));
    (reader, train, (0..6).map(|i| i % 3).collect())
}

fn stage(params: &[(&str, Value)]) -> RidgeStage {
    let resolved = RidgeStage::metadata()
        .resolve_params(
            &params.iter().map(|(k, v)| (k.to_string(), v.clone())).collect::<Map<_, _>>(),
        )
        .expect("valid parameters");
    RidgeStage::new(Params::new(resolved)).expect("a stage")
}

#[test]
fn fit_uses_the_train_rows_and_apply_writes_the_scores_of_every_row() {
    let mut s = stage(&[("alphas", Value::from("0.01, 1, 100"))]);
    let (input, train, targets) = table();
    s.fit(input).expect("fit");
    let params = RidgeParams::new().alphas("0.01, 1, 100").check().expect("valid");
    let (ridge, choice) = Ridge::fit(&params, train.view(), &targets, 3).expect("direct fit");
    let model = s.model().expect("fitted");
    assert_eq!(model.alpha, choice.alpha);
    assert_eq!(model.classes, ["c0", "c1", "c2"]);
    let (input, _, _) = table();
    let out: Vec<RecordBatch> =
        s.apply(input).expect("apply").collect::<Result<_, _>>().expect("rows");
    let batch = &out[0];
    assert_eq!(batch.num_rows(), 10);
    // Row 9 with g missing is scored as g = 0.
    let x9 = Array2::from_shape_vec((1, 2), vec![(9.0f64 * 1.7).sin(), 0.0]).expect("row");
    let d = ridge.decision(x9.view()).expect("decision");
    for k in 0..3 {
        let score = batch.column(4 + k).as_primitive::<Float64Type>().value(9);
        assert!((score - (d[[0, k]] + 1.0) / 2.0).abs() < 1e-12, "class {k}");
    }
    let sums: Vec<f64> = (0..10)
        .map(|i| (0..3).map(|k| batch.column(4 + k).as_primitive::<Float64Type>().value(i)).sum())
        .collect();
    assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-12), "indicator fits sum to 1: {sums:?}");
}

#[test]
fn the_state_round_trips_and_bad_states_are_refused() {
    let mut s = stage(&[]);
    let (input, _, _) = table();
    let bytes = s.fit(input).expect("fit");
    let mut loaded = stage(&[]);
    loaded.load_state(&bytes).expect("load");
    assert_eq!(loaded.model(), s.model());
    let state: RidgeState = serde_json::from_slice(&bytes).expect("json");
    assert_eq!(
        state.training.as_ref().map(|t| (t.alphas.len(), t.route.as_str())),
        Some((13, "svd"))
    );
    let mut broken = state.clone();
    broken.coef.pop();
    let e = FittedRidge::from_state(broken).expect_err("short").to_string();
    assert!(e.contains("coefficients"), "{e}");
    let mut broken = state;
    broken.scale[0] = 0.0;
    assert!(FittedRidge::from_state(broken).is_err());
    assert!(loaded.load_state(b"{").is_err());
}

#[test]
fn apply_refuses_other_features_and_an_unfitted_stage() {
    let mut s = stage(&[]);
    let (input, _, _) = table();
    let e = s.apply(input).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(e.contains("fitted"), "{e}");
    let (input, _, _) = table();
    s.fit(input).expect("fit");
    let schema = Arc::new(Schema::new(vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
        Field::new("f", DataType::Float64, true),
        Field::new("h", DataType::Float64, true),
    ]));
    let other = Box::new(RecordBatchIterator::new(Vec::new(), schema));
    let e = s.apply(other).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(e.contains("'h'") && e.contains("'g'"), "{e}");
}
