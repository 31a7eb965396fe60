//! The stock dFr miner plugin: a panel of normalised readings in, trends out
//! (`object_id, label, split, a, b, t, dfr`), mined in one sweep per object.
//!
//! Output rows come in sweep order — by object, then t, then pair — because that is the order
//! the single sweep produces them in without holding more than two time points.

pub mod miner;

use std::collections::VecDeque;
use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    Array, AsArray, Float64Array, Float64Builder, Int64Builder, RecordBatch, RecordBatchReader,
    StringArray, StringBuilder,
};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Float64Type, SchemaRef};
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::{Value, json};
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind, WholeObjects, object_ranges,
};
use rayon::prelude::*;

use crate::miner::{PairSweep, Pairs};

/// The dFr miner stage.
#[derive(Debug)]
pub struct DfrMiner {
    epsilon: f64,
    pairs: Option<Vec<String>>,
}

/// The schema of the trends table this miner writes (the SDK's, shared by every miner).
pub use dfr_plugin_sdk::trends_schema;

impl Stage for DfrMiner {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "dfr".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Miner,
            description: "differential ratio mining: dFr_t = ln(r_t / r_{t+1}) for every sensor \
                          pair, r = (min + ε) / (max + ε)"
                .into(),
            input: TableKind::Panel,
            output: TableKind::Trends,
            fitted: false,
            parameters: vec![
                ParamSpec::new(
                    "epsilon",
                    ParamType::Float,
                    json!(0.01),
                    "ε, added to both values of a ratio",
                )
                .range(Some(1e-12), None),
                ParamSpec::new(
                    "pairs",
                    ParamType::List,
                    Value::Null,
                    "mine only these pairs, each \"a,b\" (default: every pair, a before b)",
                ),
            ],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok(DfrMiner { epsilon: params.f64("epsilon")?, pairs: params.list("pairs") })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let schema = input.schema();
        TableKind::Panel.check_schema(&schema).map_err(StageError::Input)?;
        let names: Vec<String> = schema.fields()[4..].iter().map(|f| f.name().clone()).collect();
        for f in &schema.fields()[4..] {
            if !f.data_type().is_numeric() {
                return Err(StageError::Input(format!(
                    "sensor '{}' is {} — the dFr miner needs numbers: put the normalise stage \
                     before it (it encodes discrete sensors)",
                    f.name(),
                    f.data_type()
                )));
            }
        }
        let pairs = match &self.pairs {
            None => Pairs::all(names.len()),
            Some(list) => Pairs::from_indices(&resolve_pairs(list, &names)?),
        };
        Ok(Box::new(DfrStream::new(input, names, pairs, self.epsilon)))
    }
}

/// Turns `"a,b"` names into column indices among the sensors.
pub fn resolve_pairs(list: &[String], names: &[String]) -> Result<Vec<(usize, usize)>, StageError> {
    let find = |n: &str| {
        names.iter().position(|s| s == n.trim()).ok_or_else(|| {
            StageError::InvalidArgument(format!(
                "pair names sensor '{}', which the panel does not have (sensors: {})",
                n.trim(),
                names.join(", ")
            ))
        })
    };
    list.iter()
        .map(|p| {
            let (a, b) = p.split_once(',').ok_or_else(|| {
                StageError::InvalidArgument(format!("pair '{p}' must be written \"a,b\""))
            })?;
            let (a, b) = (find(a)?, find(b)?);
            if a == b {
                return Err(StageError::InvalidArgument(format!(
                    "pair '{p}' pairs a sensor with itself"
                )));
            }
            Ok((a, b))
        })
        .collect()
}

/// The miner's output stream: whole-object input batches, each mined in parallel chunks of
/// objects (every core), the chunks' outputs handed out in input order.
struct DfrStream {
    objects: WholeObjects,
    names: Vec<String>,
    pairs: Pairs,
    epsilon: f64,
    queue: VecDeque<RecordBatch>,
    schema: SchemaRef,
    failed: bool,
}

struct Builders {
    id: StringBuilder,
    label: StringBuilder,
    split: StringBuilder,
    a: StringBuilder,
    b: StringBuilder,
    t: Int64Builder,
    dfr: Float64Builder,
}

impl Builders {
    fn with_capacity(rows: usize) -> Self {
        Builders {
            id: StringBuilder::with_capacity(rows, rows * 8),
            label: StringBuilder::with_capacity(rows, rows * 8),
            split: StringBuilder::with_capacity(rows, rows * 5),
            a: StringBuilder::with_capacity(rows, rows * 8),
            b: StringBuilder::with_capacity(rows, rows * 8),
            t: Int64Builder::with_capacity(rows),
            dfr: Float64Builder::with_capacity(rows),
        }
    }

    fn finish(mut self, schema: &SchemaRef) -> Result<RecordBatch, ArrowError> {
        RecordBatch::try_new(
            schema.clone(),
            vec![
                Arc::new(self.id.finish()),
                Arc::new(self.label.finish()),
                Arc::new(self.split.finish()),
                Arc::new(self.a.finish()),
                Arc::new(self.b.finish()),
                Arc::new(self.t.finish()),
                Arc::new(self.dfr.finish()),
            ],
        )
    }
}

/// The columns of a panel batch the miner reads.
struct PanelColumns {
    ids: StringArray,
    labels: StringArray,
    splits: StringArray,
    sensors: Vec<Float64Array>,
}

impl PanelColumns {
    fn of(batch: &RecordBatch) -> Result<Self, ArrowError> {
        let text = |i: usize| -> Result<StringArray, ArrowError> {
            Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
        };
        let sensors = (4..batch.num_columns())
            .map(|i| {
                Ok(cast(batch.column(i), &DataType::Float64)?.as_primitive::<Float64Type>().clone())
            })
            .collect::<Result<_, ArrowError>>()?;
        Ok(PanelColumns { ids: text(0)?, labels: text(1)?, splits: text(2)?, sensors })
    }
}

/// Mines the objects at `ranges` (row ranges of one object each) in one sweep per object.
fn mine_objects(
    cols: &PanelColumns,
    ranges: &[(usize, usize)],
    names: &[String],
    pairs: &Pairs,
    epsilon: f64,
    schema: &SchemaRef,
) -> Result<RecordBatch, ArrowError> {
    let rows: usize = ranges.iter().map(|(s, e)| (e - s).saturating_sub(1) * pairs.len()).sum();
    let mut out = Builders::with_capacity(rows);
    let mut sweep = PairSweep::new(pairs.clone(), names.len(), epsilon);
    let mut readings = vec![0.0; names.len()];
    let pair_columns: Vec<(usize, usize)> = (0..pairs.len()).map(|p| pairs.get(p)).collect();
    for &(start, end) in ranges {
        sweep.reset();
        let id = cols.ids.value(start);
        let label = cols.labels.value(start);
        let split = (!cols.splits.is_null(start)).then(|| cols.splits.value(start));
        for r in start..end {
            for (x, column) in readings.iter_mut().zip(&cols.sensors) {
                *x = if column.is_null(r) { f64::NAN } else { column.value(r) };
                if *x < 0.0 {
                    return Err(ArrowError::InvalidArgumentError(format!(
                        "object '{id}': a reading is negative ({x}); dFr needs values in [0, 1] — \
                         put the normalise stage before the miner"
                    )));
                }
            }
            let Some(values) = sweep.push(&readings) else { continue };
            let t = (r - start) as i64;
            for (&v, &(a, b)) in values.iter().zip(&pair_columns) {
                out.id.append_value(id);
                out.label.append_value(label);
                out.split.append_option(split);
                out.a.append_value(&names[a]);
                out.b.append_value(&names[b]);
                out.t.append_value(t);
                out.dfr.append_option(v.is_finite().then_some(v));
            }
        }
    }
    out.finish(schema)
}

impl DfrStream {
    fn new(input: BatchReader, names: Vec<String>, pairs: Pairs, epsilon: f64) -> Self {
        DfrStream {
            objects: WholeObjects::new(input),
            names,
            pairs,
            epsilon,
            queue: VecDeque::new(),
            schema: trends_schema(),
            failed: false,
        }
    }

    /// Mines one batch of whole objects, split in chunks across the cores.
    fn mine_batch(&mut self, batch: &RecordBatch) -> Result<(), ArrowError> {
        let cols = PanelColumns::of(batch)?;
        let ranges = object_ranges(batch)?;
        let chunks = (rayon::current_num_threads() * 4).max(1);
        let per_chunk = ranges.len().div_ceil(chunks).max(1);
        let (names, pairs, eps, schema) = (&self.names, &self.pairs, self.epsilon, &self.schema);
        let outputs: Vec<Result<RecordBatch, ArrowError>> = ranges
            .par_chunks(per_chunk)
            .map(|chunk| mine_objects(&cols, chunk, names, pairs, eps, schema))
            .collect();
        for out in outputs {
            let out = out?;
            if out.num_rows() > 0 {
                self.queue.push_back(out);
            }
        }
        Ok(())
    }
}

impl Iterator for DfrStream {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(batch) = self.queue.pop_front() {
                return Some(Ok(batch));
            }
            if self.failed {
                return None;
            }
            let batch = match self.objects.next()? {
                Ok(b) => b,
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e));
                }
            };
            if let Err(e) = self.mine_batch(&batch) {
                self.failed = true;
                return Some(Err(e));
            }
        }
    }
}

impl RecordBatchReader for DfrStream {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!(DfrMiner);
