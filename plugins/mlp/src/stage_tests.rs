//! The stage through the `Stage` trait (no FFI): schemas, errors, state, determinism.

use dfr_plugin_sdk::arrow::array::{Array, AsArray, Int64Array, RecordBatchIterator};
use dfr_plugin_sdk::arrow::datatypes::Float64Type;
use dfr_plugin_sdk::serde_json::{Map, Value, json};

use super::*;

/// One row of a features table: id, label, split, features.
type Row<'a> = (&'a str, &'a str, Option<&'a str>, Vec<Option<f64>>);

fn batch(rows: &[Row<'_>], names: &[&str]) -> RecordBatch {
    let mut fields = vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, true),
        Field::new("split", DataType::Utf8, true),
    ];
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(rows.iter().map(|r| Some(r.0)).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| Some(r.1)).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| r.2).collect::<StringArray>()),
    ];
    for (j, name) in names.iter().enumerate() {
        fields.push(Field::new(*name, DataType::Float64, true));
        columns.push(Arc::new(rows.iter().map(|r| r.3[j]).collect::<Float64Array>()));
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).expect("batch")
}

fn reader(batches: Vec<RecordBatch>) -> BatchReader {
    let schema = batches[0].schema();
    Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), schema))
}

fn stage(params: Value) -> MlpStage {
    let given: Map<String, Value> = params.as_object().cloned().unwrap_or_default();
    let resolved = MlpStage::metadata().resolve_params(&given).expect("valid parameters");
    MlpStage::new(Params::new(resolved)).expect("stage")
}

/// A small two-class table: class "up" has a large f0, "down" a small one; every third row is
/// a test row.
fn two_classes() -> RecordBatch {
    let ids: Vec<String> = (0..12).map(|i| format!("o{i}")).collect();
    let rows: Vec<Row<'_>> = ids
        .iter()
        .enumerate()
        .map(|(i, id)| {
            let up = i % 2 == 0;
            let f0 = if up { 0.8 + 0.01 * i as f64 } else { 0.1 + 0.01 * i as f64 };
            let f1 = if i % 4 == 1 { None } else { Some(0.5) };
            (
                id.as_str(),
                if up { "up" } else { "down" },
                if i % 3 == 2 { Some("test") } else { Some("train") },
                vec![Some(f0), f1],
            )
        })
        .collect();
    batch(&rows, &["f0", "f1"])
}

fn fast() -> Value {
    json!({"epochs": 100, "learning_rate": 0.5, "momentum": 0.5})
}

fn collect(out: BatchReader) -> Vec<RecordBatch> {
    out.collect::<Result<Vec<_>, _>>().expect("output batches")
}

#[test]
fn metadata_is_valid() {
    let meta = MlpStage::metadata();
    meta.check().expect("valid metadata");
    assert_eq!((meta.name.as_str(), meta.kind, meta.fitted), ("mlp", StageKind::Classifier, true));
    assert_eq!((meta.input, meta.output), (TableKind::Features, TableKind::Predictions));
    let defaults = meta.resolve_params(&Map::new()).expect("defaults");
    assert_eq!(defaults["epochs"], json!(500));
    assert_eq!(defaults["hidden"], json!("a"));
    let bad = meta.resolve_params(json!({"optimizer": "lbfgs"}).as_object().expect("object"));
    assert!(bad.expect_err("not a choice").contains("sgd, adam"));
    let e = MlpStage::new(Params::new(
        meta.resolve_params(json!({"hidden": "4,x"}).as_object().expect("object"))
            .expect("a string"),
    ))
    .expect_err("bad hidden");
    assert!(e.to_string().contains("hidden"), "{e}");
}

#[test]
fn predicts_every_row_in_the_predictions_schema() {
    let mut s = stage(fast());
    let input = two_classes();
    s.fit(reader(vec![input.clone()])).expect("fits");
    let out = collect(s.apply(reader(vec![input.clone()])).expect("applies"));
    let schema = out[0].schema();
    TableKind::Predictions.check_schema(&schema).expect("a predictions table");
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    assert_eq!(names, ["object_id", "label", "split", "predicted", "down", "up"]);
    let out = &out[0];
    assert_eq!(out.num_rows(), input.num_rows());
    assert_eq!(out.column(0), input.column(0));
    assert_eq!(out.column(2), input.column(2), "test rows are predicted too");
    let labels = out.column(1).as_string::<i32>();
    let predicted = out.column(3).as_string::<i32>();
    assert_eq!(labels, predicted, "the classes are separable, on train and test rows");
    for c in 4..6 {
        let scores = out.column(c).as_primitive::<Float64Type>();
        assert!(scores.values().iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(scores.null_count(), 0);
    }
}

#[test]
fn apply_streams_batch_by_batch() {
    let mut s = stage(fast());
    let input = two_classes();
    s.fit(reader(vec![input.clone()])).expect("fits");
    let whole = collect(s.apply(reader(vec![input.clone()])).expect("applies"));
    let parts = vec![input.slice(0, 5), input.slice(5, 0), input.slice(5, 7)];
    let out = collect(s.apply(reader(parts)).expect("applies"));
    assert_eq!(out.iter().map(RecordBatch::num_rows).collect::<Vec<_>>(), vec![5, 0, 7]);
    let joined =
        dfr_plugin_sdk::arrow::compute::concat_batches(&out[0].schema(), &out).expect("concat");
    assert_eq!(joined, whole[0]);
}

#[test]
fn state_round_trips_through_bytes() {
    let mut s = stage(fast());
    let input = two_classes();
    let bytes = s.fit(reader(vec![input.clone()])).expect("fits");
    let before = collect(s.apply(reader(vec![input.clone()])).expect("applies"));
    // A stage with other parameters: the state alone decides.
    let mut loaded = stage(json!({"hidden": "7", "activation": "relu"}));
    loaded.load_state(&bytes).expect("loads");
    let after = collect(loaded.apply(reader(vec![input])).expect("applies"));
    assert_eq!(before, after);
    assert_eq!(s.model(), loaded.model());
    let state: MlpState = serde_json::from_slice(&bytes).expect("JSON");
    assert_eq!(state.features, ["f0", "f1"]);
    assert_eq!(state.classes, ["down", "up"]);
    assert_eq!(state.layer_sizes, [2, 2, 2], "hidden \"a\" = (2 + 2) / 2");
    assert_eq!(state.layers[0].weights.len(), 4);
    assert_eq!(state.training.as_ref().map(|t| t.train_objects), Some(8));
    let e = loaded.load_state(b"{\"format\": 1}").expect_err("incomplete");
    assert!(e.to_string().contains("not an MLP state"), "{e}");
    let mut broken = state.clone();
    broken.layers[1].biases.pop();
    let e = loaded.load_state(&serde_json::to_vec(&broken).expect("JSON")).expect_err("shape");
    assert!(e.to_string().contains("biases"), "{e}");
}

#[test]
fn a_seed_fixes_the_state() {
    let input = two_classes();
    let fit = |params: Value| stage(params).fit(reader(vec![input.clone()])).expect("fits");
    for optimizer in ["sgd", "adam"] {
        let p = |seed: u64| json!({"epochs": 30, "optimizer": optimizer, "seed": seed, "batch_size": 3});
        assert_eq!(fit(p(4)), fit(p(4)), "{optimizer}");
        assert_ne!(fit(p(4)), fit(p(5)), "{optimizer}");
    }
}

#[test]
fn only_train_rows_influence_the_fit() {
    let input = two_classes();
    let bytes = stage(fast()).fit(reader(vec![input.clone()])).expect("fits");
    // Change every test row: other features, and a class never seen in training.
    let split = input.column(2).as_string::<i32>();
    let test: Vec<bool> = split.iter().map(|s| s == Some("test")).collect();
    let labels: StringArray = input
        .column(1)
        .as_string::<i32>()
        .iter()
        .zip(&test)
        .map(|(l, &t)| if t { Some("sideways") } else { l })
        .collect();
    let f0: Float64Array = input
        .column(3)
        .as_primitive::<Float64Type>()
        .iter()
        .zip(&test)
        .map(|(v, &t)| if t { Some(-5.0) } else { v })
        .collect();
    let mut columns = input.columns().to_vec();
    columns[1] = Arc::new(labels);
    columns[3] = Arc::new(f0);
    let changed = RecordBatch::try_new(input.schema(), columns).expect("batch");
    let again = stage(fast()).fit(reader(vec![changed.clone()])).expect("fits");
    assert_eq!(bytes, again);
    // Null splits are not training rows either.
    let mut columns = input.columns().to_vec();
    columns[2] =
        Arc::new(split.iter().map(|s| s.filter(|s| *s == "train")).collect::<StringArray>());
    let nulls = RecordBatch::try_new(input.schema(), columns).expect("batch");
    assert_eq!(bytes, stage(fast()).fit(reader(vec![nulls])).expect("fits"));
}

#[test]
fn degenerate_training_sets_are_clear_errors() {
    let names = ["f"];
    let rows = |splits: [Option<&'static str>; 3], labels: [&'static str; 3]| -> RecordBatch {
        let r: Vec<Row<'_>> = (0..3)
            .map(|i| (["a", "b", "c"][i], labels[i], splits[i], vec![Some(i as f64)]))
            .collect();
        batch(&r, &names)
    };
    let fit_err =
        |b: RecordBatch| stage(fast()).fit(reader(vec![b])).expect_err("refused").to_string();
    let e = fit_err(rows([Some("train"), Some("train"), Some("test")], ["lift", "lift", "put"]));
    assert!(e.contains("'lift'") && e.contains("2 classes"), "{e}");
    let e = fit_err(rows([Some("test"), None, Some("test")], ["lift", "put", "put"]));
    assert!(e.contains("split = train"), "{e}");
    let e = fit_err(rows([Some("train"); 3], ["lift", "predicted", "put"]));
    assert!(e.contains("'predicted'"), "{e}");

    // No feature columns, and a non-float one.
    let keys = two_classes().project(&[0, 1, 2]).expect("keys");
    assert!(fit_err(keys).contains("no feature columns"));
    let input = two_classes();
    let mut columns = input.columns().to_vec();
    columns.push(Arc::new(Int64Array::from(vec![1; input.num_rows()])));
    let mut fields: Vec<Field> =
        input.schema().fields().iter().map(|f| f.as_ref().clone()).collect();
    fields.push(Field::new("count", DataType::Int64, false));
    let ints = RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).expect("batch");
    let e = fit_err(ints);
    assert!(e.contains("'count'") && e.contains("Int64"), "{e}");
    let e = fit_err(input.project(&[1, 0, 2, 3]).expect("swapped"));
    assert!(e.contains("object_id"), "{e}");

    // Empty input.
    let empty =
        RecordBatchIterator::new(Vec::<Result<RecordBatch, ArrowError>>::new(), input.schema());
    let e = stage(fast()).fit(Box::new(empty)).expect_err("empty").to_string();
    assert!(e.contains("split = train"), "{e}");
}

#[test]
fn apply_checks_the_fitted_features() {
    let input = two_classes();
    let mut s = stage(fast());
    let e = s.apply(reader(vec![input.clone()])).err().expect("not fitted").to_string();
    assert!(e.contains("fitted"), "{e}");
    s.fit(reader(vec![input.clone()])).expect("fits");
    let swapped = input.project(&[0, 1, 2, 4, 3]).expect("swapped");
    let e = s.apply(reader(vec![swapped])).err().expect("other order").to_string();
    assert!(e.contains("'f1'") && e.contains("'f0'"), "{e}");
    let fewer = input.project(&[0, 1, 2, 3]).expect("fewer");
    let e = s.apply(reader(vec![fewer])).err().expect("fewer").to_string();
    assert!(e.contains("1 feature columns") && e.contains("fitted on 2"), "{e}");
}

#[test]
fn learns_xor_through_the_stage() {
    let rows: Vec<Row<'_>> =
        [(0.0, 0.0, "no"), (0.0, 1.0, "yes"), (1.0, 0.0, "yes"), (1.0, 1.0, "no")]
            .iter()
            .enumerate()
            .map(|(i, &(a, b, l))| {
                (["p", "q", "r", "s"][i], l, Some("train"), vec![Some(a), Some(b)])
            })
            .collect();
    let input = batch(&rows, &["a", "b"]);
    let mut s = stage(json!({"hidden": "8", "momentum": 0.9, "epochs": 600}));
    s.fit(reader(vec![input.clone()])).expect("fits");
    let out = collect(s.apply(reader(vec![input])).expect("applies"));
    let labels: Vec<&str> = out[0].column(1).as_string::<i32>().iter().flatten().collect();
    let classes = ["no", "yes"];
    let scores = Array2::from_shape_fn((4, 2), |(i, j)| {
        out[0].column(4 + j).as_primitive::<Float64Type>().value(i)
    });
    assert_eq!(metrics::accuracy(&labels, &classes, scores.view()).expect("accuracy"), 1.0);
    assert!(metrics::mse(&labels, &classes, scores.view()).expect("mse") < 0.1);
}

/// The parameters declared once: every spec has its default resolved, and early stopping set
/// through them reaches the fit and its recorded training.
#[test]
fn early_stopping_through_the_parameters_is_recorded_in_the_state() {
    let defaults = MlpStage::metadata().resolve_params(&Map::new()).expect("defaults");
    assert_eq!(defaults["early_stopping"], json!(false), "the paper's protocol by default");
    assert_eq!(defaults["validation_fraction"], json!(0.1));
    let names: Vec<String> = MlpValidParams::specs().into_iter().map(|p| p.name).collect();
    assert_eq!(names.len(), defaults.len());
    let mut s = stage(json!({"epochs": 400, "learning_rate": 0.5, "early_stopping": true,
                             "validation_fraction": 0.25, "n_iter_no_change": 5}));
    let bytes = s.fit(reader(vec![two_classes()])).expect("fits");
    let state: MlpState = serde_json::from_slice(&bytes).expect("JSON");
    let training = state.training.expect("training info");
    assert!(training.early_stopping);
    assert_eq!(training.validation_fraction, Some(0.25));
    let best = training.best_epoch.expect("a best epoch");
    assert_eq!(training.epochs_run, Some(best + 5));
    assert!(training.validation_accuracy.is_some_and(|a| (0.0..=1.0).contains(&a)));
    let e = MlpStage::new(Params::new(
        MlpStage::metadata()
            .resolve_params(json!({"validation_fraction": 1.0}).as_object().expect("object"))
            .expect("in the declared range"),
    ))
    .expect_err("1 leaves nothing to train on");
    assert!(e.to_string().contains("validation_fraction"), "{e}");
}
