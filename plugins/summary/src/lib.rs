//! The `summary` stage: trends in, features out — per sensor pair the summary analysts read off
//! a trend ([`TrendSummary`], DESIGN.md 2.6) as four features, `a|b|mean` (mean dFr),
//! `a|b|max_abs` (largest |dFr|), `a|b|std` (its spread) and `a|b|peak_t` (where the largest
//! |dFr| is). It is the compact form of the trends: 4 features per pair instead of T − 1.
//!
//! `peak_t` is scaled to [0, 1] as `(t − 1) / (T − 2)` by default (`scale_peak_t`), so that it
//! weighs in a classifier like the other features; unscaled it is the 1-based t. A trend with
//! no value gives missing features (a classifier imputes 0, "no change").

use std::collections::HashMap;
use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    Array, ArrayRef, AsArray, Float64Builder, RecordBatch, RecordBatchReader, StringArray,
    StringBuilder,
};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Float64Type, Int64Type, SchemaRef};
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind, TrendSummary, WholeObjects, features_schema, object_ranges,
};

/// The summary features of one pair, in column order.
pub const FEATURES: [&str; 4] = ["mean", "max_abs", "std", "peak_t"];

/// The `summary` stage.
#[derive(Debug)]
pub struct SummaryStage {
    scale_peak_t: bool,
}

impl SummaryStage {
    /// The four features of a trend whose values are `values[t − 1]`.
    pub fn features(&self, values: &[Option<f64>]) -> [Option<f64>; 4] {
        let s = TrendSummary::of(values, f64::INFINITY);
        let peak_t = s.peak_t.map(|t| {
            if !self.scale_peak_t {
                t as f64
            } else if values.len() > 1 {
                (t - 1) as f64 / (values.len() - 1) as f64
            } else {
                0.0
            }
        });
        [s.mean, s.max_abs, s.std, peak_t]
    }
}

/// One object's trends: its pairs in first-seen order, each with its values by t − 1.
type ObjectTrends = Vec<((String, String), Vec<Option<f64>>)>;

/// The trends of the object in rows `start..end` of a trends batch.
fn object_trends(
    a: &StringArray,
    b: &StringArray,
    t: &dfr_plugin_sdk::arrow::array::Int64Array,
    dfr: &dfr_plugin_sdk::arrow::array::Float64Array,
    start: usize,
    end: usize,
) -> ObjectTrends {
    let mut index: HashMap<(&str, &str), usize> = HashMap::new();
    let mut trends: ObjectTrends = Vec::new();
    for r in start..end {
        let key = (a.value(r), b.value(r));
        let slot = *index.entry(key).or_insert_with(|| {
            trends.push(((key.0.to_string(), key.1.to_string()), Vec::new()));
            trends.len() - 1
        });
        let i = (t.value(r).max(1) - 1) as usize;
        let values = &mut trends[slot].1;
        if values.len() <= i {
            values.resize(i + 1, None);
        }
        values[i] = (!dfr.is_null(r)).then(|| dfr.value(r)).filter(|v| v.is_finite());
    }
    trends
}

/// Summarises each object of a trends stream into one feature row.
struct Summaries {
    stage: SummaryStage,
    objects: WholeObjects,
    first: Option<RecordBatch>,
    pairs: Vec<(String, String)>,
    schema: SchemaRef,
}

impl Summaries {
    fn summarise(&self, batch: &RecordBatch) -> Result<RecordBatch, ArrowError> {
        let text = |i: usize| -> Result<StringArray, ArrowError> {
            Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
        };
        let (ids, labels, splits, a, b) = (text(0)?, text(1)?, text(2)?, text(3)?, text(4)?);
        let t = cast(batch.column(5), &DataType::Int64)?;
        let t = t.as_primitive::<Int64Type>();
        let dfr = cast(batch.column(6), &DataType::Float64)?;
        let dfr = dfr.as_primitive::<Float64Type>();
        let (mut id_b, mut label_b, mut split_b) =
            (StringBuilder::new(), StringBuilder::new(), StringBuilder::new());
        let mut features: Vec<Float64Builder> =
            (0..self.pairs.len() * FEATURES.len()).map(|_| Float64Builder::new()).collect();
        for (start, end) in object_ranges(batch)? {
            let id = ids.value(start);
            let trends = object_trends(&a, &b, t, dfr, start, end);
            let by_pair: HashMap<&(String, String), &Vec<Option<f64>>> =
                trends.iter().map(|(p, v)| (p, v)).collect();
            if by_pair.len() != self.pairs.len()
                || self.pairs.iter().any(|p| !by_pair.contains_key(p))
            {
                return Err(ArrowError::InvalidArgumentError(format!(
                    "object '{id}' has trends of {} pairs but the first object has {}: every \
                     object needs the same pairs",
                    by_pair.len(),
                    self.pairs.len()
                )));
            }
            id_b.append_value(id);
            label_b.append_value(labels.value(start));
            split_b.append_option((!splits.is_null(start)).then(|| splits.value(start)));
            for (p, pair) in self.pairs.iter().enumerate() {
                let values = by_pair.get(pair).map(|v| v.as_slice()).unwrap_or(&[]);
                for (k, v) in self.stage.features(values).into_iter().enumerate() {
                    features[p * FEATURES.len() + k].append_option(v);
                }
            }
        }
        let mut columns: Vec<ArrayRef> =
            vec![Arc::new(id_b.finish()), Arc::new(label_b.finish()), Arc::new(split_b.finish())];
        columns.extend(features.iter_mut().map(|f| Arc::new(f.finish()) as ArrayRef));
        RecordBatch::try_new(self.schema.clone(), columns)
    }
}

impl Iterator for Summaries {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = match self.first.take() {
            Some(b) => b,
            None => match self.objects.next()? {
                Ok(b) => b,
                Err(e) => return Some(Err(e)),
            },
        };
        Some(self.summarise(&batch))
    }
}

impl RecordBatchReader for Summaries {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

/// The features schema for these pairs: `a|b|<feature>` for each pair, in order.
fn schema(pairs: &[(String, String)]) -> SchemaRef {
    let names: Vec<String> = pairs
        .iter()
        .flat_map(|(a, b)| FEATURES.iter().map(move |f| format!("{a}|{b}|{f}")))
        .collect();
    features_schema(&names)
}

impl Stage for SummaryStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "summary".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Transform,
            description: "trend summaries as features: per pair the mean dFr, max |dFr|, \
                          standard deviation and peak t of each object's trend"
                .into(),
            input: TableKind::Trends,
            output: TableKind::Features,
            fitted: false,
            parameters: vec![ParamSpec::new(
                "scale_peak_t",
                ParamType::Bool,
                json!(true),
                "give peak t as (t − 1)/(T − 2) in [0, 1] rather than the 1-based t",
            )],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok(SummaryStage { scale_peak_t: params.bool("scale_peak_t")? })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        TableKind::Trends.check_schema(&input.schema()).map_err(StageError::Input)?;
        let stage = SummaryStage { scale_peak_t: self.scale_peak_t };
        let mut objects = WholeObjects::new(input);
        // The pairs (and so the columns) are the first object's.
        let first = objects.next().transpose()?;
        let pairs = match &first {
            Some(batch) => {
                let (start, end) = object_ranges(batch)?.first().copied().unwrap_or((0, 0));
                let text = |i: usize| -> Result<StringArray, ArrowError> {
                    Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
                };
                let (a, b) = (text(3)?, text(4)?);
                let mut pairs: Vec<(String, String)> = Vec::new();
                for r in start..end {
                    let pair = (a.value(r).to_string(), b.value(r).to_string());
                    if !pairs.contains(&pair) {
                        pairs.push(pair);
                    }
                }
                pairs
            }
            None => Vec::new(),
        };
        let schema = schema(&pairs);
        Ok(Box::new(Summaries { stage, objects, first, pairs, schema }))
    }
}

dfr_plugin_sdk::export_plugin!(SummaryStage);

#[cfg(test)]
mod tests {
    use dfr_plugin_sdk::arrow::array::{Float64Array, Int64Array, RecordBatchIterator};
    use dfr_plugin_sdk::arrow::compute::concat_batches;
    use dfr_plugin_sdk::trends_schema;

    use super::*;

    type Row = (&'static str, &'static str, &'static str, i64, Option<f64>);

    fn trends(rows: &[Row]) -> BatchReader {
        let schema = trends_schema();
        let col = |f: fn(&Row) -> &'static str| {
            Arc::new(StringArray::from(rows.iter().map(f).collect::<Vec<_>>())) as ArrayRef
        };
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![
                col(|r| r.0),
                col(|r| if r.0 == "o1" { "lift" } else { "put" }),
                Arc::new(StringArray::from(vec![Some("train"); rows.len()])),
                col(|r| r.1),
                col(|r| r.2),
                Arc::new(Int64Array::from(rows.iter().map(|r| r.3).collect::<Vec<_>>())),
                Arc::new(Float64Array::from(rows.iter().map(|r| r.4).collect::<Vec<_>>())),
            ],
        )
        .expect("batch");
        Box::new(RecordBatchIterator::new([Ok(batch)], schema))
    }

    fn run(input: BatchReader, scale: bool) -> Result<RecordBatch, StageError> {
        let mut stage = SummaryStage { scale_peak_t: scale };
        let out = stage.apply(input)?;
        let schema = out.schema();
        let batches: Vec<RecordBatch> = out.collect::<Result<_, _>>()?;
        Ok(concat_batches(&schema, &batches)?)
    }

    #[test]
    fn each_pair_gives_mean_max_abs_std_and_peak_t() {
        let input = trends(&[
            ("o1", "x", "y", 1, Some(0.5)),
            ("o1", "x", "y", 2, Some(-1.5)),
            ("o1", "x", "y", 3, Some(0.1)),
            ("o1", "x", "z", 1, None),
            ("o1", "x", "z", 2, None),
            ("o1", "x", "z", 3, None),
            ("o2", "x", "z", 3, Some(2.0)),
            ("o2", "x", "y", 1, Some(1.0)),
            ("o2", "x", "y", 2, Some(1.0)),
            ("o2", "x", "y", 3, Some(1.0)),
            ("o2", "x", "z", 1, Some(0.0)),
            ("o2", "x", "z", 2, Some(0.0)),
        ]);
        let out = run(input, true).expect("summarises");
        let names: Vec<&str> =
            out.schema_ref().fields()[3..].iter().map(|f| f.name().as_str()).collect();
        assert_eq!(
            names,
            [
                "x|y|mean",
                "x|y|max_abs",
                "x|y|std",
                "x|y|peak_t",
                "x|z|mean",
                "x|z|max_abs",
                "x|z|std",
                "x|z|peak_t"
            ]
        );
        let v = |c: usize, r: usize| {
            let col = out.column(c).as_primitive::<Float64Type>();
            (!col.is_null(r)).then(|| col.value(r))
        };
        let mean = (0.5 - 1.5 + 0.1) / 3.0;
        assert!((v(3, 0).unwrap_or(f64::NAN) - mean).abs() < 1e-12);
        assert_eq!(v(4, 0), Some(1.5));
        let var = [0.5f64, -1.5, 0.1].iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 3.0;
        assert!((v(5, 0).unwrap_or(f64::NAN) - var.sqrt()).abs() < 1e-12);
        assert_eq!(v(6, 0), Some(0.5), "peak at t = 2 of 3 scales to 0.5");
        assert_eq!((v(7, 0), v(10, 0)), (None, None), "a trend with no value is missing");
        // o2's rows come in another pair order; features still follow the first object's.
        assert_eq!(v(8, 1), Some(2.0));
        assert_eq!(v(10, 1), Some(1.0), "peak at the last t scales to 1");
        assert_eq!(v(6, 1), Some(0.0), "ties take the first t");
    }

    #[test]
    fn peak_t_unscaled_is_the_one_based_t() {
        let input = trends(&[("o1", "x", "y", 1, Some(0.1)), ("o1", "x", "y", 2, Some(0.9))]);
        let out = run(input, false).expect("summarises");
        assert_eq!(out.column(6).as_primitive::<Float64Type>().value(0), 2.0);
    }

    #[test]
    fn objects_with_other_pairs_are_an_error_naming_the_object() {
        let input = trends(&[("o1", "x", "y", 1, Some(0.1)), ("o2", "x", "z", 1, Some(0.9))]);
        let err = run(input, true).expect_err("different pairs");
        assert!(err.to_string().contains("object 'o2'"), "{err}");
    }
}
