//! `lagdiff`: an example third-party dfr miner, and the worked example of `docs/plugins.md`.
//!
//! For every pair of continuous sensors (a, b), a before b in column order, and every object, it
//! emits for t = 1 … T−lag the lagged change of a minus that of b,
//!
//! ```text
//! lagdiff_t = (x_{t+lag} − x_t) − (y_{t+lag} − y_t)
//! ```
//!
//! — how differently the two sensors move over `lag` readings — in the trends layout
//! (`object_id, label, split, a, b, t, dfr`, the value in the `dfr` column). A missing or
//! non-finite reading at either end makes the value null (so does an overflow); an object with
//! at most `lag` readings contributes no rows. Discrete (text) sensors are skipped.
//!
//! The miner streams: it reads its input one object at a time with the SDK's object reader
//! ([`PanelObjects`]: memory holds one input batch and one object), mines the pairs the SDK
//! enumerates ([`SensorPairs`]) and writes rows with the SDK's [`TrendsBuilder`], cutting a
//! batch of each object's rows. Its parameters are declared once
//! ([`LagDiffParams`], a [`FromParams`]).
//!
//! The algorithm is a plain Rust [`Stage`]; the last line of this file exports it through the
//! dfr plugin ABI, so the same crate is unit-tested as an `rlib` and loaded as a `cdylib`.

use std::collections::VecDeque;

use dfr_plugin_sdk::abi::ABI_VERSION;
use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::panel::{RecordedObject, Series, Split};
use dfr_plugin_sdk::serde_json::{Value, json};
use dfr_plugin_sdk::{
    BatchReader, FromParams, Keys, PanelObjects, ParamSpec, ParamType, Params, PluginMetadata,
    SensorPairs, Stage, StageError, StageKind, TableKind, TrendsBuilder,
};

/// The stage's name, by which pipelines and `dfr plugins run` name it.
pub const NAME: &str = "lagdiff";

/// The lagged-difference miner.
#[derive(Debug, Clone)]
pub struct LagDiff {
    params: LagDiffParams,
}

/// lagdiff's parameters, each declared once: the schema the host checks and the typed values.
#[derive(Debug, Clone, PartialEq)]
pub struct LagDiffParams {
    /// Readings between the two ends of each change (at least 1).
    pub lag: usize,
    /// The `pairs` restriction as given (checked against the input's columns in `apply`), or
    /// `None` for every pair.
    pub pairs: Option<Vec<(String, String)>>,
}

impl FromParams for LagDiffParams {
    fn specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::new(
                "lag",
                ParamType::Int,
                json!(1),
                "readings between the two ends of each change",
            )
            .range(Some(1.0), None),
            ParamSpec::new(
                "pairs",
                ParamType::List,
                Value::Null,
                "restrict to these sensor pairs, each \"a,b\" (default: every pair of \
                 continuous sensors)",
            ),
        ]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        Ok(LagDiffParams { lag: params.usize("lag")?, pairs: params.pairs("pairs")? })
    }
}

impl LagDiff {
    /// The lag, in readings.
    pub fn lag(&self) -> usize {
        self.params.lag
    }
}

/// The schema of the trends table this miner writes (the SDK's, shared by every miner).
pub use dfr_plugin_sdk::trends_schema;

impl Stage for LagDiff {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: ABI_VERSION,
            name: NAME.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            kind: StageKind::Miner,
            description:
                "Lagged differences of sensor pairs: (x[t+lag] - x[t]) - (y[t+lag] - y[t])"
                    .to_string(),
            input: TableKind::Panel,
            output: TableKind::Trends,
            fitted: false,
            parameters: LagDiffParams::specs(),
        }
    }

    fn value_column() -> Option<&'static str> {
        Some(NAME)
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok(LagDiff { params: params.read()? })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        // The schema and the `pairs` names are checked now, so that an error comes back from
        // `apply` (with STATUS_INVALID_ARGUMENT) rather than from the first batch.
        let schema = input.schema();
        TableKind::Panel
            .check_schema(&schema)
            .map_err(|e| StageError::Input(format!("{NAME} reads a panel: {e}")))?;
        let pairs = SensorPairs::resolve(&schema, "pairs", self.params.pairs.as_deref())?;
        let objects = PanelObjects::new(input)?;
        Ok(Box::new(LagDiffReader {
            objects: Some(objects),
            pairs,
            lag: self.params.lag,
            out: TrendsBuilder::new(),
            ready: VecDeque::new(),
        }))
    }
}

/// The output stream: reads the input one object at a time (the SDK's [`PanelObjects`]) as it
/// is read, and hands out each object's rows as a batch.
struct LagDiffReader {
    objects: Option<PanelObjects>,
    pairs: SensorPairs,
    lag: usize,
    out: TrendsBuilder,
    ready: VecDeque<RecordBatch>,
}

impl std::fmt::Debug for LagDiffReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LagDiffReader").field("pairs", &self.pairs).field("lag", &self.lag).finish()
    }
}

impl LagDiffReader {
    /// Reads one object (or the end of the input) and queues the batch it completes.
    fn step(&mut self) -> Result<(), ArrowError> {
        let Some(objects) = self.objects.as_mut() else { return Ok(()) };
        match objects.next() {
            Some(object) => {
                // A batch per object: rows reach the host as soon as their object is complete.
                self.emit(&object?);
                if self.out.rows() > 0 {
                    self.ready.push_back(self.out.finish()?);
                }
            }
            None => {
                self.objects = None;
                if self.out.rows() > 0 {
                    self.ready.push_back(self.out.finish()?);
                }
            }
        }
        Ok(())
    }

    /// Appends an object's rows: pair by pair, t = 1 … L − lag.
    fn emit(&mut self, object: &RecordedObject) {
        let lag = self.lag;
        if object.len() <= lag {
            return;
        }
        let keys =
            Keys { id: &object.id, label: &object.label, split: object.split.map(Split::as_str) };
        let mut values = Vec::with_capacity(object.len() - lag);
        for p in 0..self.pairs.pairs.len() {
            let (i, j) = self.pairs.pairs[p];
            let (Series::Continuous(x), Series::Continuous(y)) =
                (&object.series[i], &object.series[j])
            else {
                continue; // text sensors are in no pair
            };
            values.clear();
            // NaN (a missing reading) and ±inf (an overflow) become null in the builder.
            values
                .extend((0..object.len() - lag).map(|t| (x[t + lag] - x[t]) - (y[t + lag] - y[t])));
            let (a, b) = self.pairs.names(p);
            self.out.trend(keys, a, b, &values);
        }
    }
}

impl Iterator for LagDiffReader {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(batch) = self.ready.pop_front() {
                return Some(Ok(batch));
            }
            self.objects.as_ref()?;
            if let Err(e) = self.step() {
                // After an error the stream ends.
                self.objects = None;
                self.ready.clear();
                return Some(Err(e));
            }
        }
    }
}

impl RecordBatchReader for LagDiffReader {
    fn schema(&self) -> SchemaRef {
        trends_schema()
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use std::sync::Arc;

    use dfr_plugin_sdk::arrow::array::{
        Array, ArrayRef, AsArray, Float64Array, Int64Array, RecordBatchIterator, StringArray,
    };
    use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Float64Type, Schema};
    use dfr_plugin_sdk::serde_json::Map;

    use super::*;

    /// One panel row: object, label, split, t, x, gripper (discrete), y, z.
    type Row = (
        &'static str,
        &'static str,
        Option<&'static str>,
        f64,
        f64,
        &'static str,
        Option<f64>,
        f64,
    );

    fn panel_schema() -> SchemaRef {
        Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("split", DataType::Utf8, true),
            Field::new("t", DataType::Float64, false),
            Field::new("x", DataType::Float64, true),
            Field::new("gripper", DataType::Utf8, true),
            Field::new("y", DataType::Float64, true),
            Field::new("z", DataType::Float64, true),
        ]))
    }

    /// Two objects of 4 and 3 readings; `y` is missing at o1's third reading.
    const ROWS: [Row; 7] = [
        ("o1", "lift", Some("train"), 0.0, 0.0, "open", Some(1.0), 5.0),
        ("o1", "lift", Some("train"), 0.1, 1.0, "open", Some(1.0), 4.0),
        ("o1", "lift", Some("train"), 0.2, 3.0, "closed", None, 3.0),
        ("o1", "lift", Some("train"), 0.3, 6.0, "closed", Some(2.0), 2.0),
        ("o2", "put", None, 0.0, 2.0, "open", Some(0.0), 1.0),
        ("o2", "put", None, 0.1, 2.0, "open", Some(1.0), 3.0),
        ("o2", "put", None, 0.2, 2.0, "open", Some(4.0), 6.0),
    ];

    fn batch(rows: &[Row]) -> RecordBatch {
        let columns: Vec<ArrayRef> = vec![
            Arc::new(rows.iter().map(|r| Some(r.0)).collect::<StringArray>()),
            Arc::new(rows.iter().map(|r| Some(r.1)).collect::<StringArray>()),
            Arc::new(rows.iter().map(|r| r.2).collect::<StringArray>()),
            Arc::new(rows.iter().map(|r| Some(r.3)).collect::<Float64Array>()),
            Arc::new(rows.iter().map(|r| Some(r.4)).collect::<Float64Array>()),
            Arc::new(rows.iter().map(|r| Some(r.5)).collect::<StringArray>()),
            Arc::new(rows.iter().map(|r| r.6).collect::<Float64Array>()),
            Arc::new(rows.iter().map(|r| Some(r.7)).collect::<Float64Array>()),
        ];
        RecordBatch::try_new(panel_schema(), columns).expect("a valid panel batch")
    }

    fn reader(batches: Vec<RecordBatch>) -> BatchReader {
        Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), panel_schema()))
    }

    fn stage(params: Value) -> Result<LagDiff, StageError> {
        LagDiff::new(Params::of::<LagDiff>(params)?)
    }

    /// A trends row: object, split, a, b, t, value.
    type Out = (String, Option<String>, String, String, i64, Option<f64>);

    fn rows_of(batches: &[RecordBatch]) -> Vec<Out> {
        let mut rows = Vec::new();
        for b in batches {
            let s = |i: usize| b.column(i).as_string::<i32>().clone();
            let (ids, splits, a, bb) = (s(0), s(2), s(3), s(4));
            let t = b.column(5).as_primitive::<dfr_plugin_sdk::arrow::datatypes::Int64Type>();
            let v = b.column(6).as_primitive::<Float64Type>();
            for r in 0..b.num_rows() {
                rows.push((
                    ids.value(r).to_string(),
                    (!splits.is_null(r)).then(|| splits.value(r).to_string()),
                    a.value(r).to_string(),
                    bb.value(r).to_string(),
                    t.value(r),
                    (!v.is_null(r)).then(|| v.value(r)),
                ));
            }
        }
        rows
    }

    fn run(params: Value, batches: Vec<RecordBatch>) -> Vec<RecordBatch> {
        let mut s = stage(params).expect("valid parameters");
        let out = s.apply(reader(batches)).expect("apply starts");
        let schema = out.schema();
        TableKind::Trends.check_schema(&schema).expect("a trends schema");
        let batches = out.collect::<Result<Vec<_>, _>>().expect("the stream reads");
        for b in &batches {
            assert_eq!(b.schema(), schema, "every batch has the stream's schema");
        }
        batches
    }

    /// (object, a, b, expected values for t = 1, 2, …).
    fn expect(cases: &[(&str, &str, &str, &[Option<f64>])]) -> Vec<Out> {
        let mut rows = Vec::new();
        for (object, a, b, values) in cases {
            let split = (*object == "o1").then(|| "train".to_string());
            for (t, v) in values.iter().enumerate() {
                rows.push((
                    object.to_string(),
                    split.clone(),
                    a.to_string(),
                    b.to_string(),
                    t as i64 + 1,
                    *v,
                ));
            }
        }
        rows
    }

    #[test]
    fn lag_one_by_hand_skips_the_discrete_sensor_and_nulls_missing_ends() {
        let got = rows_of(&run(json!({}), vec![batch(&ROWS)]));
        // o1: Δx = 1, 2, 3; Δy = 0, −, −; Δz = −1, −1, −1.
        // o2: Δx = 0, 0;    Δy = 1, 3;    Δz = 2, 3.
        let want = expect(&[
            ("o1", "x", "y", &[Some(1.0), None, None]),
            ("o1", "x", "z", &[Some(2.0), Some(3.0), Some(4.0)]),
            ("o1", "y", "z", &[Some(1.0), None, None]),
            ("o2", "x", "y", &[Some(-1.0), Some(-3.0)]),
            ("o2", "x", "z", &[Some(-2.0), Some(-3.0)]),
            ("o2", "y", "z", &[Some(-1.0), Some(0.0)]),
        ]);
        assert_eq!(got, want);
        assert!(!got.iter().any(|r| r.2 == "gripper" || r.3 == "gripper"));
    }

    #[test]
    fn lag_two_by_hand() {
        let got = rows_of(&run(json!({"lag": 2}), vec![batch(&ROWS)]));
        // o1: Δ²x = 3, 5; Δ²y = −, 1; Δ²z = −2, −2.  o2: Δ²x = 0; Δ²y = 4; Δ²z = 5.
        let want = expect(&[
            ("o1", "x", "y", &[None, Some(4.0)]),
            ("o1", "x", "z", &[Some(5.0), Some(7.0)]),
            ("o1", "y", "z", &[None, Some(3.0)]),
            ("o2", "x", "y", &[Some(-4.0)]),
            ("o2", "x", "z", &[Some(-5.0)]),
            ("o2", "y", "z", &[Some(-1.0)]),
        ]);
        assert_eq!(got, want);
    }

    #[test]
    fn objects_no_longer_than_the_lag_give_no_rows() {
        // o2 has 3 readings: nothing at lag 3; o1 has one value per pair.
        let got = rows_of(&run(json!({"lag": 3}), vec![batch(&ROWS)]));
        let want = expect(&[
            ("o1", "x", "y", &[Some(5.0)]),
            ("o1", "x", "z", &[Some(9.0)]),
            ("o1", "y", "z", &[Some(4.0)]),
        ]);
        assert_eq!(got, want);
        assert!(rows_of(&run(json!({"lag": 4}), vec![batch(&ROWS)])).is_empty());
    }

    #[test]
    fn pairs_restrict_and_are_put_in_column_order() {
        let got = rows_of(&run(json!({"pairs": ["z, x", "x,z"]}), vec![batch(&ROWS)]));
        let want = expect(&[
            ("o1", "x", "z", &[Some(2.0), Some(3.0), Some(4.0)]),
            ("o2", "x", "z", &[Some(-2.0), Some(-3.0)]),
        ]);
        assert_eq!(got, want);
        let got = rows_of(&run(json!({"pairs": ["y,z", "x,y"]}), vec![batch(&ROWS)]));
        let pairs: Vec<(&str, &str)> = got.iter().map(|r| (r.2.as_str(), r.3.as_str())).collect();
        assert_eq!(pairs[..3], [("x", "y"); 3]);
        assert_eq!(pairs[3..6], [("y", "z"); 3]);
    }

    #[test]
    fn bad_pairs_are_invalid_arguments_naming_the_sensor() {
        let apply_err = |pairs: Value| {
            let mut s = stage(json!({ "pairs": pairs })).expect("well-formed pairs");
            match s.apply(reader(vec![batch(&ROWS)])) {
                Err(StageError::InvalidArgument(m)) => m,
                Err(e) => panic!("expected InvalidArgument, got {e}"),
                Ok(_) => panic!("expected an error"),
            }
        };
        let m = apply_err(json!(["x,nope"]));
        assert!(m.contains("unknown sensor 'nope'"), "{m}");
        let m = apply_err(json!(["t,x"]));
        assert!(m.contains("unknown sensor 't'"), "{m}");
        let m = apply_err(json!(["x,gripper"]));
        assert!(m.contains("'gripper' is discrete"), "{m}");
        for bad in [json!(["x"]), json!(["x,y,z"]), json!(["x,x"]), json!([",y"]), json!([])] {
            assert!(
                matches!(
                    stage(json!({ "pairs": bad.clone() })),
                    Err(StageError::InvalidArgument(_))
                ),
                "{bad}"
            );
        }
        assert!(matches!(stage(json!({"lag": 0})), Err(StageError::InvalidArgument(_))));
        assert!(matches!(stage(json!({"lag": 1.5})), Err(StageError::InvalidArgument(_))));
        assert!(matches!(stage(json!({"nope": 1})), Err(StageError::InvalidArgument(_))));
    }

    #[test]
    fn empty_input_gives_an_empty_trends_stream() {
        let batches = run(json!({}), Vec::new());
        assert!(batches.is_empty());
        // A batch with no rows is no different.
        let batches = run(json!({}), vec![batch(&[])]);
        assert_eq!(batches.iter().map(RecordBatch::num_rows).sum::<usize>(), 0);
    }

    #[test]
    fn one_object_and_batches_splitting_objects_give_the_same_rows() {
        let whole = rows_of(&run(json!({}), vec![batch(&ROWS)]));
        let split = rows_of(&run(
            json!({}),
            vec![batch(&ROWS[..1]), batch(&ROWS[1..5]), batch(&[]), batch(&ROWS[5..])],
        ));
        assert_eq!(whole, split);
        let one = rows_of(&run(json!({}), vec![batch(&ROWS[..4])]));
        assert_eq!(one, whole.iter().filter(|r| r.0 == "o1").cloned().collect::<Vec<_>>());
        // Deterministic.
        assert_eq!(whole, rows_of(&run(json!({}), vec![batch(&ROWS)])));
    }

    #[test]
    fn output_streams_as_objects_complete() {
        // Three objects, one batch each; count how many input batches have been pulled.
        let pulled = Arc::new(AtomicUsize::new(0));
        let counter = pulled.clone();
        let o3: Vec<Row> =
            ROWS[4..].iter().map(|r| ("o3", r.1, r.2, r.3, r.4, r.5, r.6, r.7)).collect();
        let batches = vec![batch(&ROWS[..4]), batch(&ROWS[4..]), batch(&o3)];
        let input = batches.into_iter().map(move |b| {
            counter.fetch_add(1, Ordering::SeqCst);
            Ok(b)
        });
        let input: BatchReader = Box::new(RecordBatchIterator::new(input, panel_schema()));
        let mut s = stage(json!({})).expect("defaults");
        let mut out = s.apply(input).expect("apply starts");
        assert_eq!(pulled.load(Ordering::SeqCst), 0, "nothing is read before the first pull");
        let first = out.next().expect("a batch").expect("no error");
        // o1 is known complete once o2's first row is read.
        assert_eq!(pulled.load(Ordering::SeqCst), 2);
        assert!(rows_of(std::slice::from_ref(&first)).iter().all(|r| r.0 == "o1"));
        assert_eq!(first.num_rows(), 9);
        let rest = out.collect::<Result<Vec<_>, _>>().expect("the stream reads");
        assert_eq!(rest.iter().map(RecordBatch::num_rows).sum::<usize>(), 12);
    }

    #[test]
    fn unsorted_or_malformed_input_is_an_input_error() {
        let mut rows = ROWS;
        rows.swap(1, 2);
        let mut s = stage(json!({})).expect("defaults");
        let out = s.apply(reader(vec![batch(&rows)])).expect("apply starts");
        let e = out.collect::<Result<Vec<_>, _>>().expect_err("t goes back");
        assert!(e.to_string().contains("object 'o1': t goes back"), "{e}");

        let not_a_panel = Arc::new(Schema::new(vec![Field::new("x", DataType::Float64, true)]));
        let input: BatchReader =
            Box::new(RecordBatchIterator::new(std::iter::empty(), not_a_panel));
        assert!(matches!(s.apply(input), Err(StageError::Input(_))));
    }

    #[test]
    fn non_finite_readings_give_null_values() {
        let mut rows = ROWS;
        rows[5].4 = f64::INFINITY; // o2's x at its second reading
        let got = rows_of(&run(json!({"pairs": ["x,z"]}), vec![batch(&rows)]));
        let o2: Vec<Option<f64>> = got.iter().filter(|r| r.0 == "o2").map(|r| r.5).collect();
        assert_eq!(o2, [None, None]);
    }

    #[test]
    fn integer_sensor_columns_count_as_continuous() {
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("split", DataType::Utf8, true),
            Field::new("t", DataType::Float64, false),
            Field::new("p", DataType::Int64, true),
            Field::new("q", DataType::Float64, true),
        ]));
        let columns: Vec<ArrayRef> = vec![
            Arc::new(StringArray::from(vec!["o", "o"])),
            Arc::new(StringArray::from(vec!["l", "l"])),
            Arc::new(StringArray::from(vec![Some("test"), Some("test")])),
            Arc::new(Float64Array::from(vec![0.0, 1.0])),
            Arc::new(Int64Array::from(vec![1, 4])),
            Arc::new(Float64Array::from(vec![0.5, 1.0])),
        ];
        let b = RecordBatch::try_new(schema.clone(), columns).expect("batch");
        let mut s = stage(json!({})).expect("defaults");
        let out = s.apply(Box::new(RecordBatchIterator::new([Ok(b)], schema))).expect("apply");
        let rows = rows_of(&out.collect::<Result<Vec<_>, _>>().expect("reads"));
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].5, Some(2.5));
    }

    #[test]
    fn metadata_and_output_schema_are_valid() {
        let meta = LagDiff::metadata();
        meta.check().expect("metadata passes its own check");
        assert_eq!(meta.name, NAME);
        assert_eq!(
            (meta.kind, meta.input, meta.output, meta.fitted),
            (StageKind::Miner, TableKind::Panel, TableKind::Trends, false)
        );
        let defaults = meta.resolve_params(&Map::new()).expect("defaults resolve");
        assert_eq!(defaults.get("lag"), Some(&json!(1)));
        assert!(!defaults.contains_key("pairs"));
        // The metadata survives the JSON round trip the ABI makes.
        let text = dfr_plugin_sdk::serde_json::to_string(&meta).expect("serialises");
        let back: PluginMetadata = dfr_plugin_sdk::serde_json::from_str(&text).expect("parses");
        assert_eq!(back, meta);
        TableKind::Trends.check_schema(&trends_schema()).expect("trends schema");
        assert_eq!(stage(json!({})).expect("defaults").lag(), 1);
    }
}

dfr_plugin_sdk::export_plugin!(LagDiff);
