//! Stage-level tests: the Stage called directly (no FFI), on Arrow features tables.

use dfr_plugin_sdk::arrow::array::{Float32Array, Int64Array, RecordBatchIterator, StringArray};
use dfr_plugin_sdk::serde_json::{Map, Value};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::*;

/// A stage with these parameters over the defaults, resolved as the host resolves them.
fn stage(given: Value) -> Result<PcaStage, StageError> {
    let given = given.as_object().cloned().unwrap_or_default();
    let resolved =
        PcaStage::metadata().resolve_params(&given).map_err(StageError::InvalidArgument)?;
    PcaStage::new(Params::new(resolved))
}

fn default_stage() -> PcaStage {
    stage(Value::Object(Map::new())).expect("defaults are valid")
}

/// A features table: rows of (split, values); `None` is a missing value.
fn table(names: &[&str], rows: &[(Option<&str>, Vec<Option<f64>>)]) -> RecordBatch {
    let mut fields = vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
    ];
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values((0..rows.len()).map(|i| format!("o{i}")))),
        Arc::new(StringArray::from_iter_values((0..rows.len()).map(|i| ["a", "b"][i % 2]))),
        Arc::new(rows.iter().map(|(s, _)| *s).collect::<StringArray>()),
    ];
    for (j, name) in names.iter().enumerate() {
        fields.push(Field::new(*name, DataType::Float64, true));
        columns.push(Arc::new(rows.iter().map(|(_, v)| v[j]).collect::<Float64Array>()));
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).expect("valid batch")
}

fn reader(batches: Vec<RecordBatch>) -> BatchReader {
    let schema = batches[0].schema();
    Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), schema))
}

fn collect(output: BatchReader) -> Vec<RecordBatch> {
    output.collect::<Result<Vec<_>, _>>().expect("the stream works")
}

fn column(batches: &[RecordBatch], name: &str) -> Vec<f64> {
    batches
        .iter()
        .flat_map(|b| {
            b.column_by_name(name).expect("column").as_primitive::<Float64Type>().values().to_vec()
        })
        .collect()
}

/// `n` rows of correlated 4-D data, alternately train and test.
fn sample(n: usize, seed: u64) -> Vec<(Option<&'static str>, Vec<Option<f64>>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let z: Vec<f64> = (0..4).map(|_| StandardNormal.sample(&mut rng)).collect();
            let values =
                vec![3.0 * z[0] + 1.0, 2.0 * z[0] + z[1], 0.5 * z[2] - z[1], 0.1 * z[3] + 7.0];
            let split = if i % 2 == 0 { "train" } else { "test" };
            (Some(split), values.into_iter().map(Some).collect())
        })
        .collect()
}

const NAMES: [&str; 4] = ["f1", "f2", "f3", "f4"];

#[test]
fn metadata_and_output_schema_are_valid() {
    let meta = PcaStage::metadata();
    meta.check().expect("valid metadata");
    assert_eq!(
        (meta.input, meta.output, meta.fitted),
        (TableKind::Features, TableKind::Features, true)
    );
    assert_eq!(meta.kind, StageKind::Transform);
    let mut s = default_stage();
    let input = table(&NAMES, &sample(40, 1));
    s.fit(reader(vec![input.clone()])).expect("fits");
    let out = s.apply(reader(vec![input])).expect("applies");
    TableKind::Features.check_schema(&out.schema()).expect("a features table");
    let names: Vec<String> = out.schema().fields().iter().map(|f| f.name().clone()).collect();
    let k = s.state().expect("fitted").n_components();
    assert_eq!(names[..3], ["object_id", "label", "split"]);
    assert_eq!(names[3..], component_names(k)[..]);
}

#[test]
fn fit_uses_only_training_rows() {
    let rows = sample(40, 2);
    let mut changed = rows.clone();
    for (_, values) in changed.iter_mut().filter(|(s, _)| *s != Some("train")) {
        *values = vec![Some(1e6), Some(-1e6), None, Some(42.0)];
    }
    // A row without a split is not training data either.
    changed.push((None, vec![Some(1e9); 4]));
    let state = |rows| default_stage().fit(reader(vec![table(&NAMES, rows)])).expect("fits");
    assert_eq!(state(&rows), state(&changed));
}

#[test]
fn training_scores_are_centred_with_the_explained_variances() {
    let rows = sample(200, 3);
    let mut s = stage(json!({"components": 4})).expect("valid");
    s.fit(reader(vec![table(&NAMES, &rows)])).expect("fits");
    let train: Vec<_> = rows.iter().filter(|(s, _)| *s == Some("train")).cloned().collect();
    let out = collect(s.apply(reader(vec![table(&NAMES, &train)])).expect("applies"));
    let state = s.state().expect("fitted").clone();
    assert_eq!(state.n_components(), 4);
    for (c, name) in state.output_names().iter().enumerate() {
        let v = column(&out, name);
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let ev = state.explained_variance()[c];
        assert!(mean.abs() < 1e-9, "{name}: mean {mean}");
        assert!((var - ev).abs() < 1e-9 * ev.max(1.0), "{name}: {var} vs {ev}");
    }
    let sum: f64 = state.explained_variance_ratio().iter().sum();
    assert!((sum - 1.0).abs() < 1e-10);
}

#[test]
fn variance_share_chooses_k() {
    // f1 and f2 carry nearly all the variance together (one direction), f3 a little, f4 almost
    // none.
    let rows = sample(400, 4);
    let k = |share: f64| {
        let mut s = stage(json!({"variance": share})).expect("valid");
        s.fit(reader(vec![table(&NAMES, &rows)])).expect("fits");
        let state = s.state().expect("fitted").clone();
        let ratios = state.explained_variance_ratio().to_vec();
        let cumulative: Vec<f64> = ratios
            .iter()
            .scan(0.0, |acc, r| {
                *acc += r;
                Some(*acc)
            })
            .collect();
        // The smallest sufficient k: reaches the share, one fewer would not.
        assert!(cumulative[cumulative.len() - 1] >= share - 1e-12, "{share}: {cumulative:?}");
        if cumulative.len() > 1 {
            assert!(cumulative[cumulative.len() - 2] < share);
        }
        state.n_components()
    };
    assert_eq!(k(0.5), 1);
    assert!(k(0.95) >= 2);
    assert!(k(0.99999) >= k(0.95));
    assert_eq!(k(1.0), 4);
}

#[test]
fn state_round_trips_through_bytes() {
    let input = table(&NAMES, &sample(60, 5));
    let mut a = stage(json!({"components": 3, "scale": true})).expect("valid");
    let bytes = a.fit(reader(vec![input.clone()])).expect("fits");
    let first = collect(a.apply(reader(vec![input.clone()])).expect("applies"));
    let mut b = default_stage();
    b.load_state(&bytes).expect("loads");
    let second = collect(b.apply(reader(vec![input])).expect("applies"));
    assert_eq!(first, second);
    // The documented layout, through the public accessors.
    let state = parse_state(&bytes).expect("parses");
    assert_eq!(state.feature_names(), NAMES.map(String::from));
    assert_eq!(state.n_components(), 3);
    assert_eq!(state.components().len(), 3);
    assert!(state.components().iter().all(|r| r.len() == 4));
    assert_eq!(state.scales().map(<[f64]>::len), Some(4));
    assert_eq!(state.n_train(), 30);
    let loadings = state.loadings(0).expect("pc1");
    assert_eq!(loadings[0].0, "f1");
    let json: Value = dfr_plugin_sdk::serde_json::from_slice(&bytes).expect("JSON");
    for key in [
        "feature_names",
        "means",
        "scales",
        "components",
        "explained_variance",
        "explained_variance_ratio",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
    // Largest-magnitude loading positive.
    for row in state.components() {
        let largest =
            row.iter().copied().fold(0.0f64, |m, v| if v.abs() > m.abs() { v } else { m });
        assert!(largest > 0.0, "{row:?}");
    }
}

#[test]
fn missing_values_are_imputed_with_the_training_mean() {
    let rows = vec![
        (Some("train"), vec![Some(1.0), Some(10.0)]),
        (Some("train"), vec![Some(3.0), None]),
        (Some("train"), vec![None, Some(30.0)]),
        (Some("train"), vec![Some(5.0), Some(20.0)]),
        (Some("test"), vec![None, None]),
        (Some("test"), vec![Some(f64::NAN), Some(20.0)]),
    ];
    let mut s = stage(json!({"components": 2})).expect("valid");
    s.fit(reader(vec![table(&["x", "y"], &rows)])).expect("fits");
    let state = s.state().expect("fitted").clone();
    assert_eq!(state.means(), &[3.0, 20.0]);
    let out = collect(s.apply(reader(vec![table(&["x", "y"], &rows)])).expect("applies"));
    for name in ["pc1", "pc2"] {
        let v = column(&out, name);
        assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
        // Row 4 is all missing: it sits at the mean, the origin.
        assert!(v[4].abs() < 1e-12, "{name}: {}", v[4]);
    }
    assert_eq!(out[0].column(3).null_count(), 0);
}

#[test]
fn streams_batch_by_batch() {
    let rows = sample(30, 6);
    let whole = table(&NAMES, &rows);
    let parts = vec![whole.slice(0, 7), whole.slice(7, 0), whole.slice(7, 23)];
    let mut s = default_stage();
    let bytes = s.fit(reader(parts.clone())).expect("fits in parts");
    assert_eq!(bytes, default_stage().fit(reader(vec![whole.clone()])).expect("fits"));
    let out = collect(s.apply(reader(parts)).expect("applies"));
    assert_eq!(out.iter().map(RecordBatch::num_rows).collect::<Vec<_>>(), [7, 0, 23]);
    let single = collect(s.apply(reader(vec![whole])).expect("applies"));
    assert_eq!(column(&out, "pc1"), column(&single, "pc1"));
}

#[test]
fn float32_features_are_read() {
    let rows = sample(20, 7);
    let f64s = table(&NAMES, &rows);
    let mut fields: Vec<Field> =
        f64s.schema().fields().iter().map(|f| f.as_ref().clone()).collect();
    let mut columns = f64s.columns().to_vec();
    fields[3] = Field::new("f1", DataType::Float32, true);
    columns[3] = Arc::new(
        columns[3]
            .as_primitive::<Float64Type>()
            .iter()
            .map(|v| v.map(|v| v as f32))
            .collect::<Float32Array>(),
    );
    let f32s = RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).expect("valid");
    let mut s = default_stage();
    s.fit(reader(vec![f32s.clone()])).expect("fits");
    let out = collect(s.apply(reader(vec![f32s])).expect("applies"));
    assert_eq!(out[0].num_rows(), 20);
}

fn fit_error(batch: RecordBatch) -> String {
    default_stage().fit(reader(vec![batch])).expect_err("refused").to_string()
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    // No train rows; one train row; an empty input.
    let rows = sample(6, 8);
    let tests: Vec<_> = rows.iter().map(|(_, v)| (Some("test"), v.clone())).collect();
    assert!(fit_error(table(&NAMES, &tests)).contains("no rows have split = train"));
    assert!(fit_error(table(&NAMES, &rows[..2])).contains("at least 2 training rows"));
    let schema = table(&NAMES, &rows).schema();
    let empty = Box::new(RecordBatchIterator::new(std::iter::empty(), schema.clone()));
    let e = default_stage().fit(empty).expect_err("nothing to fit").to_string();
    assert!(e.contains("no rows have split = train"), "{e}");
    // No feature columns.
    let keys = table(&[], &rows);
    assert!(fit_error(keys).contains("at least one feature column"));
    // A non-float feature column.
    let mut fields: Vec<Field> = schema.fields().iter().map(|f| f.as_ref().clone()).collect();
    let batch = table(&NAMES, &rows);
    let mut columns = batch.columns().to_vec();
    fields[4] = Field::new("f2", DataType::Int64, true);
    columns[4] = Arc::new(Int64Array::from(vec![1i64; rows.len()]));
    let ints = RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).expect("valid");
    let e = fit_error(ints);
    assert!(e.contains("'f2'") && e.contains("float"), "{e}");
    // Not a features table at all.
    let e = fit_error(table(&NAMES, &rows).project(&[1, 0, 2, 3]).expect("projects"));
    assert!(e.contains("object_id"), "{e}");
    // Apply before fit; a state that is not one.
    let mut s = default_stage();
    assert!(matches!(s.apply(reader(vec![batch.clone()])), Err(StageError::InvalidArgument(_))));
    for bad in [&b"not json"[..], b"{}", br#"{"feature_names":["a"],"means":[1.0],"scales":null,"components":[[1.0,2.0]],"explained_variance":[1.0],"explained_variance_ratio":[1.0]}"#] {
        let e = s.load_state(bad).expect_err("refused");
        assert!(matches!(e, StageError::InvalidArgument(_)), "{e}");
        assert!(e.to_string().contains("not a PCA state"), "{e}");
    }
    // Invalid parameters.
    assert!(stage(json!({"variance": 0.0})).expect_err("(0, 1]").to_string().contains("(0, 1]"));
    assert!(stage(json!({"variance": 1.5})).is_err());
    assert!(stage(json!({"components": -1})).is_err());
}

#[test]
fn apply_requires_the_fitted_features_by_name_and_order() {
    let rows = sample(20, 9);
    let mut s = default_stage();
    s.fit(reader(vec![table(&NAMES, &rows)])).expect("fits");
    let mut error = |names: &[&str]| match s.apply(reader(vec![table(names, &rows)])) {
        Err(StageError::Input(m)) => m,
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted {names:?}"),
    };
    let e = error(&["f1", "f2", "f4", "f3"]);
    assert!(e.contains("column 6 is 'f4' where the fitted order has 'f3'"), "{e}");
    let e = error(&["f1", "f2", "f3", "g"]);
    assert!(e.contains("missing 'f4'") && e.contains("not fitted on 'g'"), "{e}");
    let e = error(&["f1", "f2", "f3"]);
    assert!(e.contains("missing 'f4'") && e.contains("4 fitted, 3 in the input"), "{e}");
}

#[test]
fn other_text_types_for_split_are_read() {
    let rows = sample(20, 10);
    let batch = table(&NAMES, &rows);
    let mut fields: Vec<Field> =
        batch.schema().fields().iter().map(|f| f.as_ref().clone()).collect();
    let mut columns = batch.columns().to_vec();
    fields[2] = Field::new("split", DataType::LargeUtf8, true);
    columns[2] = cast(&columns[2], &DataType::LargeUtf8).expect("casts");
    let large = RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).expect("valid");
    let a = default_stage().fit(reader(vec![large])).expect("fits");
    let b = default_stage().fit(reader(vec![batch])).expect("fits");
    assert_eq!(a, b);
}
