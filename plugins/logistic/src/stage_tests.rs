//! The stage through its Arrow tables: fit on the train rows only, probabilities as scores,
//! the state round trip, and refused states.

use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    AsArray, Float64Array, RecordBatch, RecordBatchIterator, StringArray,
};
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Float64Type, Schema};
use dfr_plugin_sdk::serde_json::{Map, Value};
use ndarray::Array2;

use super::*;

/// Ten objects of `k` classes, two features; the last four are test rows, and the last one has
/// a missing feature (read as 0).
fn table(k: usize) -> (BatchReader, Array2<f64>, Vec<usize>) {
    let n = 10;
    let f = |i: usize| (i as f64 * 1.7).sin() + (i % k) as f64;
    let g = |i: usize| (i as f64 * 0.9).cos() - (i % k) as f64 * 0.5;
    let schema = Arc::new(Schema::new(vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
        Field::new("f", DataType::Float64, true),
        Field::new("g", DataType::Float64, true),
    ]));
    let ids: Vec<String> = (0..n).map(|i| format!("o{i}")).collect();
    let labels: Vec<String> = (0..n).map(|i| format!("c{}", i % k)).collect();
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
    (reader, train, (0..6).map(|i| i % k).collect())
}

fn stage(params: &[(&str, Value)]) -> LogisticStage {
    let resolved = LogisticStage::metadata()
        .resolve_params(
            &params.iter().map(|(k, v)| (k.to_string(), v.clone())).collect::<Map<_, _>>(),
        )
        .expect("valid parameters");
    LogisticStage::new(Params::new(resolved)).expect("a stage")
}

#[test]
fn fit_uses_the_train_rows_and_apply_writes_probabilities() {
    for k in [2, 3] {
        let mut s = stage(&[("C", Value::from(0.5))]);
        let (input, train, targets) = table(k);
        s.fit(input).expect("fit");
        let params = LogisticParams::new().c(0.5).check().expect("valid");
        let (direct, _) = Logistic::fit(&params, train.view(), &targets, k).expect("direct fit");
        let (input, _, _) = table(k);
        let out: Vec<RecordBatch> =
            s.apply(input).expect("apply").collect::<Result<_, _>>().expect("rows");
        let batch = &out[0];
        assert_eq!(batch.num_columns(), 4 + k);
        let x9 = Array2::from_shape_vec((1, 2), vec![(9.0f64 * 1.7).sin() + (9 % k) as f64, 0.0])
            .expect("row");
        let p = direct.probabilities(x9.view()).expect("probabilities");
        for c in 0..k {
            let score = batch.column(4 + c).as_primitive::<Float64Type>().value(9);
            assert!(
                (score - p[[0, c]]).abs() < 1e-12,
                "K {k}, class {c}: {score} vs {}",
                p[[0, c]]
            );
        }
        for i in 0..10 {
            let sum: f64 =
                (0..k).map(|c| batch.column(4 + c).as_primitive::<Float64Type>().value(i)).sum();
            assert!((sum - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn the_state_round_trips_and_bad_states_are_refused() {
    let mut s = stage(&[]);
    let (input, _, _) = table(3);
    let bytes = s.fit(input).expect("fit");
    let mut loaded = stage(&[]);
    loaded.load_state(&bytes).expect("load");
    assert_eq!(loaded.model(), s.model());
    let state: LogisticState = serde_json::from_slice(&bytes).expect("json");
    let training = state.training.clone().expect("training");
    assert!(training.converged && training.gradient_norm <= 1e-4, "{training:?}");
    let mut broken = state.clone();
    broken.intercept.pop();
    let e = FittedLogistic::from_state(broken).expect_err("short").to_string();
    assert!(e.contains("intercepts"), "{e}");
    let mut broken = state;
    broken.classes.reverse();
    assert!(FittedLogistic::from_state(broken).is_err());
    assert!(
        s.apply(Box::new(RecordBatchIterator::new(Vec::new(), Arc::new(Schema::empty())))).is_err()
    );
}
