//! The stock dFr miner plugin: a panel of normalised readings in, trends out
//! (`object_id, label, split, a, b, t, dfr`), mined in one sweep per object.
//!
//! Output rows come in sweep order — by object, then t, then pair — because that is the order
//! the single sweep produces them in without holding more than two time points.

pub mod miner;

use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    Array, AsArray, Float64Builder, Int64Builder, RecordBatch, RecordBatchReader, StringArray,
    StringBuilder,
};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Float64Type, Schema, SchemaRef};
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::{Value, json};
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind,
};

use crate::miner::{PairSweep, Pairs};

/// Rows per output batch.
const BATCH_ROWS: usize = 64 * 1024;

/// The dFr miner stage.
#[derive(Debug)]
pub struct DfrMiner {
    epsilon: f64,
    pairs: Option<Vec<String>>,
}

/// The trends schema.
pub fn trends_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("label", DataType::Utf8, false),
        Field::new("split", DataType::Utf8, true),
        Field::new("a", DataType::Utf8, false),
        Field::new("b", DataType::Utf8, false),
        Field::new("t", DataType::Int64, false),
        Field::new("dfr", DataType::Float64, true),
    ]))
}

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

struct DfrStream {
    input: BatchReader,
    names: Vec<String>,
    sweep: PairSweep,
    pair_columns: Vec<(usize, usize)>,
    readings: Vec<f64>,
    current: Option<(String, String, Option<String>)>,
    t: i64,
    out: Builders,
    schema: SchemaRef,
    done: bool,
}

struct Builders {
    id: StringBuilder,
    label: StringBuilder,
    split: StringBuilder,
    a: StringBuilder,
    b: StringBuilder,
    t: Int64Builder,
    dfr: Float64Builder,
    rows: usize,
}

impl Builders {
    fn new() -> Self {
        Builders {
            id: StringBuilder::new(),
            label: StringBuilder::new(),
            split: StringBuilder::new(),
            a: StringBuilder::new(),
            b: StringBuilder::new(),
            t: Int64Builder::new(),
            dfr: Float64Builder::new(),
            rows: 0,
        }
    }

    fn finish(&mut self, schema: &SchemaRef) -> Result<RecordBatch, ArrowError> {
        self.rows = 0;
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

impl DfrStream {
    fn new(input: BatchReader, names: Vec<String>, pairs: Pairs, epsilon: f64) -> Self {
        let sensors = names.len();
        let pair_columns = (0..pairs.len()).map(|p| pairs.get(p)).collect();
        DfrStream {
            input,
            pair_columns,
            sweep: PairSweep::new(pairs, sensors, epsilon),
            readings: vec![0.0; sensors],
            names,
            current: None,
            t: 0,
            out: Builders::new(),
            schema: trends_schema(),
            done: false,
        }
    }

    fn mine_batch(&mut self, batch: &RecordBatch) -> Result<(), ArrowError> {
        let text = |i: usize| -> Result<StringArray, ArrowError> {
            Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
        };
        let (ids, labels, splits) = (text(0)?, text(1)?, text(2)?);
        let sensors: Vec<_> = (4..batch.num_columns())
            .map(|i| {
                Ok(cast(batch.column(i), &DataType::Float64)?.as_primitive::<Float64Type>().clone())
            })
            .collect::<Result<_, ArrowError>>()?;
        for r in 0..batch.num_rows() {
            let id = ids.value(r);
            if self.current.as_ref().is_none_or(|c| c.0 != id) {
                let split = (!splits.is_null(r)).then(|| splits.value(r).to_string());
                self.current = Some((id.to_string(), labels.value(r).to_string(), split));
                self.sweep.reset();
                self.t = 0;
            }
            for (x, column) in self.readings.iter_mut().zip(&sensors) {
                *x = if column.is_null(r) { f64::NAN } else { column.value(r) };
                if *x < 0.0 {
                    return Err(ArrowError::InvalidArgumentError(format!(
                        "object '{id}': a reading is negative ({x}); dFr needs values in [0, 1] — \
                         put the normalise stage before the miner"
                    )));
                }
            }
            self.t += 1;
            let Some(values) = self.sweep.push(&self.readings) else { continue };
            let Some((id, label, split)) = &self.current else { continue };
            let t = self.t - 1;
            for (&v, &(a, b)) in values.iter().zip(&self.pair_columns) {
                let o = &mut self.out;
                o.id.append_value(id);
                o.label.append_value(label);
                o.split.append_option(split.as_deref());
                o.a.append_value(&self.names[a]);
                o.b.append_value(&self.names[b]);
                o.t.append_value(t);
                o.dfr.append_option(v.is_finite().then_some(v));
            }
            self.out.rows += values.len();
        }
        Ok(())
    }
}

impl Iterator for DfrStream {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done && self.out.rows < BATCH_ROWS {
            match self.input.next() {
                Some(Ok(batch)) => {
                    if let Err(e) = self.mine_batch(&batch) {
                        self.done = true;
                        return Some(Err(e));
                    }
                }
                Some(Err(e)) => {
                    self.done = true;
                    return Some(Err(e));
                }
                None => self.done = true,
            }
        }
        if self.out.rows == 0 {
            return None;
        }
        Some(self.out.finish(&self.schema))
    }
}

impl RecordBatchReader for DfrStream {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!(DfrMiner);
