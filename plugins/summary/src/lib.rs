//! The `summary` stage: trends in, features out — per sensor pair the summary analysts read off
//! a trend ([`TrendSummary`], DESIGN.md 2.6) as four features, `a|b|mean` (mean dFr),
//! `a|b|max_abs` (largest |dFr|), `a|b|std` (its spread) and `a|b|peak_t` (where the largest
//! |dFr| is). It is the compact form of the trends: 4 features per pair instead of T − 1.
//!
//! `peak_t` is scaled to [0, 1] as `(t − 1) / (T − 2)` by default (`scale_peak_t`), so that it
//! weighs in a classifier like the other features; unscaled it is the 1-based t. A trend with
//! no value gives missing features (a classifier imputes 0, "no change").

use std::collections::HashMap;

use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, FeaturesBuilder, FromParams, Keys, ObjectTrends, ParamSpec, ParamType, Params,
    PluginMetadata, Stage, StageError, StageKind, TableKind, TrendObjects, TrendSummary,
};

/// The summary features of one pair, in column order.
pub const FEATURES: [&str; 4] = ["mean", "max_abs", "std", "peak_t"];

/// Objects summarised per output batch.
const OBJECTS_PER_BATCH: usize = 4096;

/// The `summary` stage.
#[derive(Debug, Clone, Copy)]
pub struct SummaryStage {
    scale_peak_t: bool,
}

impl FromParams for SummaryStage {
    fn specs() -> Vec<ParamSpec> {
        vec![ParamSpec::new(
            "scale_peak_t",
            ParamType::Bool,
            json!(true),
            "give peak t as (t − 1)/(T − 2) in [0, 1] rather than the 1-based t",
        )]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        Ok(SummaryStage { scale_peak_t: params.bool("scale_peak_t")? })
    }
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

/// Summarises each object of a trends stream (the SDK's [`TrendObjects`]) into one feature
/// row, the columns following the first object's pairs.
struct Summaries {
    stage: SummaryStage,
    objects: TrendObjects,
    first: Option<ObjectTrends>,
    pairs: Vec<(String, String)>,
    out: FeaturesBuilder,
    done: bool,
}

impl Summaries {
    fn summarise(&mut self, object: &ObjectTrends) -> Result<(), StageError> {
        let by_pair: HashMap<(&str, &str), &[Option<f64>]> = object
            .trends
            .iter()
            .map(|t| ((t.a.as_str(), t.b.as_str()), t.values.as_slice()))
            .collect();
        let id = &object.object.id;
        if by_pair.len() != self.pairs.len()
            || self.pairs.iter().any(|(a, b)| !by_pair.contains_key(&(a.as_str(), b.as_str())))
        {
            return Err(StageError::Input(format!(
                "object '{id}' has trends of {} pairs but the first object has {}: every object \
                 needs the same pairs",
                by_pair.len(),
                self.pairs.len()
            )));
        }
        let mut row = Vec::with_capacity(self.pairs.len() * FEATURES.len());
        for (a, b) in &self.pairs {
            let values = by_pair.get(&(a.as_str(), b.as_str())).copied().unwrap_or(&[]);
            row.extend(self.stage.features(values));
        }
        let o = &object.object;
        let keys = Keys { id: &o.id, label: &o.label, split: o.split.as_deref() };
        self.out.row(keys, &row)?;
        Ok(())
    }

    fn fill(&mut self) -> Result<(), StageError> {
        while self.out.rows() < OBJECTS_PER_BATCH {
            let object = match self.first.take() {
                Some(o) => o,
                None => match self.objects.next() {
                    Some(o) => o?,
                    None => {
                        self.done = true;
                        return Ok(());
                    }
                },
            };
            self.summarise(&object)?;
        }
        Ok(())
    }
}

impl Iterator for Summaries {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done && self.out.rows() == 0 {
            return None;
        }
        if let Err(e) = self.fill() {
            self.done = true;
            return Some(Err(e.into()));
        }
        (self.out.rows() > 0).then(|| self.out.finish())
    }
}

impl RecordBatchReader for Summaries {
    fn schema(&self) -> SchemaRef {
        self.out.schema()
    }
}

/// The feature names for these pairs: `a|b|<feature>` for each pair, in order.
fn feature_names(pairs: &[(String, String)]) -> Vec<String> {
    pairs.iter().flat_map(|(a, b)| FEATURES.iter().map(move |f| format!("{a}|{b}|{f}"))).collect()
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
            parameters: SummaryStage::specs(),
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        params.read()
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let mut objects = TrendObjects::new(input)?;
        // The pairs (and so the columns) are the first object's, in the order they appear.
        let first = objects.next().transpose()?;
        let pairs: Vec<(String, String)> = first
            .as_ref()
            .map(|o| o.trends.iter().map(|t| (t.a.clone(), t.b.clone())).collect())
            .unwrap_or_default();
        let out = FeaturesBuilder::new(&feature_names(&pairs));
        Ok(Box::new(Summaries { stage: *self, objects, first, pairs, out, done: false }))
    }
}

dfr_plugin_sdk::export_plugin!(SummaryStage);

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use dfr_plugin_sdk::arrow::array::{
        Array, ArrayRef, AsArray, Float64Array, Int64Array, RecordBatchIterator, StringArray,
    };
    use dfr_plugin_sdk::arrow::compute::concat_batches;
    use dfr_plugin_sdk::arrow::datatypes::Float64Type;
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
