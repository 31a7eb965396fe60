//! The stock trend filters (DESIGN.md 2.5, the paper's III.B), one plugin named `filter`:
//!
//! - `method = "threshold"`: a trend (object, pair) passes if `max_t |dFr_t| ≥ θ`;
//! - `method = "mean"`: it passes if `mean_t |dFr_t| ≥ θ`;
//! - `signed = true` uses dFr itself instead of its magnitude.
//!
//! In `mode = "analysis"` failing trends are dropped. In `mode = "select"` (feature selection
//! before a classifier) the stage is fitted: a pair is kept if at least a share `share` of the
//! *training* objects' trends of that pair pass, and `apply` keeps the kept pairs' rows for
//! every object. Missing dFr values are left out of the max and the mean; a trend with no value
//! does not pass.

use std::collections::{BTreeSet, HashMap};

use dfr_plugin_sdk::arrow::array::{BooleanArray, RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::compute::filter_record_batch;
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, FromParams, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError,
    StageKind, TableKind, TrendObjects,
};
use serde::{Deserialize, Serialize};

/// How a trend is scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The largest value over t.
    Threshold,
    /// The mean value over t.
    Mean,
}

/// A checked filter configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrendFilter {
    /// How a trend is scored.
    pub method: Method,
    /// θ.
    pub theta: f64,
    /// Score dFr itself rather than |dFr|.
    pub signed: bool,
}

impl TrendFilter {
    /// A trend's score, compared with θ: its max (or mean) |dFr| (dFr when signed); `None` for
    /// a trend with no value (missing values are skipped).
    pub fn score(&self, values: &[Option<f64>]) -> Option<f64> {
        let xs = values.iter().flatten().map(|&v| if self.signed { v } else { v.abs() });
        match self.method {
            Method::Threshold => xs.fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x)))),
            Method::Mean => {
                let (sum, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
                (n > 0).then(|| sum / n as f64)
            }
        }
    }

    /// Whether a trend with these values passes: its [score](Self::score) is at least θ.
    pub fn passes(&self, values: &[Option<f64>]) -> bool {
        self.score(values).is_some_and(|score| score >= self.theta)
    }

    /// What the score is, in words: `max |dFr|`, `mean dFr`, …
    pub fn score_name(&self) -> String {
        let of = if self.signed { "dFr" } else { "|dFr|" };
        match self.method {
            Method::Threshold => format!("max {of}"),
            Method::Mean => format!("mean {of}"),
        }
    }
}

/// A number as a user would write it: 1e9 rather than 1000000000, 0.05 as is.
fn readable(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e6).contains(&x.abs()) { format!("{x:e}") } else { format!("{x}") }
}

/// The pairs kept by feature selection (the fitted state, as JSON).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Selection {
    /// Kept pairs as `[a, b]`, in the order first seen.
    pub pairs: Vec<(String, String)>,
}

/// The `filter` stage.
#[derive(Debug)]
pub struct FilterStage {
    filter: TrendFilter,
    select: Option<f64>,
    selection: Option<Selection>,
}

/// A sensor pair, by name.
type Pair = (String, String);

/// The filter's parameters, each declared once (see [`FromParams`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterParams {
    /// How trends are scored and the threshold.
    pub filter: TrendFilter,
    /// `mode = "select"`: the share of training objects whose trend must pass.
    pub select: Option<f64>,
}

impl FromParams for FilterParams {
    fn specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::new("method", ParamType::String, json!("threshold"), "threshold: max_t |dFr| ≥ θ; mean: mean_t |dFr| ≥ θ")
                .choices(&["threshold", "mean"]),
            ParamSpec::new("theta", ParamType::Float, json!(0.1), "θ").range(Some(f64::MIN), None),
            ParamSpec::new("signed", ParamType::Bool, json!(false), "score dFr itself, not its magnitude"),
            ParamSpec::new("mode", ParamType::String, json!("analysis"), "analysis: drop failing trends; select: keep pairs passing for a share of training objects")
                .choices(&["analysis", "select"]),
            ParamSpec::new("share", ParamType::Float, json!(0.5), "select: the share s of training objects whose trend must pass")
                .range(Some(0.0), Some(1.0)),
        ]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        let method = if params.str("method")? == "mean" { Method::Mean } else { Method::Threshold };
        let filter =
            TrendFilter { method, theta: params.f64("theta")?, signed: params.bool("signed")? };
        let select = (params.str("mode")? == "select").then(|| params.f64("share")).transpose()?;
        Ok(FilterParams { filter, select })
    }
}

/// Keeps the rows of trends that `keep` accepts (one output batch per object).
struct Filtered<F> {
    objects: TrendObjects,
    schema: SchemaRef,
    keep: F,
}

impl<F: FnMut(Option<&str>, &(String, String), &[Option<f64>]) -> bool> Iterator for Filtered<F> {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let object = match self.objects.next()? {
            Ok(o) => o,
            Err(e) => return Some(Err(e.into())),
        };
        let batch = &object.object.batch;
        let mut mask = vec![false; batch.num_rows()];
        for trend in &object.trends {
            let pair = (trend.a.clone(), trend.b.clone());
            if (self.keep)(object.object.split.as_deref(), &pair, &trend.values) {
                trend.rows.iter().for_each(|&r| mask[r] = true);
            }
        }
        Some(filter_record_batch(batch, &BooleanArray::from(mask)))
    }
}

impl<F: FnMut(Option<&str>, &(String, String), &[Option<f64>]) -> bool> RecordBatchReader
    for Filtered<F>
{
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

impl Stage for FilterStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "filter".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Filter,
            description: "threshold or mean trend filter: drop weak trends (analysis) or keep \
                          the pairs that pass for a share of the training objects (select)"
                .into(),
            input: TableKind::Trends,
            output: TableKind::Trends,
            fitted: true,
            parameters: FilterParams::specs(),
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let FilterParams { filter, select } = params.read()?;
        Ok(FilterStage { filter, select, selection: None })
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let Some(share) = self.select else {
            drop(input);
            return Ok(Vec::new());
        };
        let objects = TrendObjects::new(input)?;
        let mut order: Vec<(String, String)> = Vec::new();
        let mut tally: HashMap<(String, String), (usize, usize)> = HashMap::new();
        let mut train_objects = BTreeSet::new();
        // The largest score of a training trend, for the error when θ keeps no pair.
        let mut best: Option<f64> = None;
        for object in objects {
            let object = object?;
            if !object.object.is_train() {
                continue;
            }
            train_objects.insert(object.object.id);
            for trend in object.trends {
                let pair = (trend.a, trend.b);
                let values = trend.values;
                {
                    let score = self.filter.score(&values);
                    if let Some(x) = score {
                        best = Some(best.map_or(x, |b| b.max(x)));
                    }
                    let passes = score.is_some_and(|x| x >= self.filter.theta);
                    let entry = tally.entry(pair.clone()).or_insert_with(|| {
                        order.push(pair);
                        (0, 0)
                    });
                    entry.0 += usize::from(passes);
                    entry.1 += 1;
                }
            }
        }
        if train_objects.is_empty() {
            return Err(StageError::Input(
                "no trends have split = train to select pairs on".into(),
            ));
        }
        let n = train_objects.len() as f64;
        let pairs: Vec<Pair> = order
            .into_iter()
            .filter(|p| tally.get(p).is_some_and(|&(pass, _)| pass as f64 >= share * n))
            .collect();
        if pairs.is_empty() {
            // An empty selection leaves the classifier no feature: say why here, rather than
            // let the next stage find no rows.
            let score = self.filter.score_name();
            let largest = match best {
                Some(b) => format!("the largest {score} of a training trend is {}", readable(b)),
                None => "no training trend has a dFr value".to_string(),
            };
            return Err(StageError::InvalidArgument(format!(
                "the threshold θ = {} keeps no pair: none passes for a share {} of the {} \
                 training objects ({largest}); lower theta",
                readable(self.filter.theta),
                share,
                train_objects.len()
            )));
        }
        let selection = Selection { pairs };
        let bytes = serde_json::to_vec(&selection)
            .map_err(|e| StageError::InvalidArgument(e.to_string()))?;
        self.selection = Some(selection);
        Ok(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        if self.select.is_some() {
            self.selection = Some(serde_json::from_slice(state).map_err(|e| {
                StageError::InvalidArgument(format!("not a filter selection: {e}"))
            })?);
        }
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let objects = TrendObjects::new(input)?;
        let schema = objects.schema();
        match self.select {
            None => {
                let filter = self.filter;
                Ok(Box::new(Filtered {
                    objects,
                    schema,
                    keep: move |_: Option<&str>, _: &(String, String), v: &[Option<f64>]| {
                        filter.passes(v)
                    },
                }))
            }
            Some(_) => {
                let selection = self.selection.clone().ok_or_else(|| {
                    StageError::InvalidArgument(
                        "select mode: fit the filter (or load its state) before apply".into(),
                    )
                })?;
                let kept: BTreeSet<(String, String)> = selection.pairs.into_iter().collect();
                Ok(Box::new(Filtered {
                    objects,
                    schema,
                    keep: move |_: Option<&str>, p: &(String, String), _: &[Option<f64>]| {
                        kept.contains(p)
                    },
                }))
            }
        }
    }
}

dfr_plugin_sdk::export_plugin!(FilterStage);

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use dfr_plugin_sdk::arrow::array::{
        AsArray, Float64Array, Int64Array, RecordBatchIterator, StringArray,
    };

    use super::*;

    /// A trends row: object, split, a, b, t, dfr.
    type Row<'a> = (&'a str, &'a str, &'a str, &'a str, i64, Option<f64>);

    fn trends(rows: &[Row<'_>]) -> RecordBatch {
        let schema = dfr_plugin_sdk::trends_schema();
        let col = |i: usize| {
            let values: Vec<&str> = rows
                .iter()
                .map(|r| match i {
                    0 => r.0,
                    1 => r.1,
                    2 => r.2,
                    _ => r.3,
                })
                .collect();
            Arc::new(StringArray::from(values))
        };
        RecordBatch::try_new(
            schema,
            vec![
                col(0),
                Arc::new(StringArray::from(vec!["c"; rows.len()])),
                col(1),
                col(2),
                col(3),
                Arc::new(Int64Array::from(rows.iter().map(|r| r.4).collect::<Vec<_>>())),
                Arc::new(Float64Array::from(rows.iter().map(|r| r.5).collect::<Vec<_>>())),
            ],
        )
        .expect("batch")
    }

    fn reader(batches: Vec<RecordBatch>) -> BatchReader {
        let schema = batches[0].schema();
        Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), schema))
    }

    fn stage(params: serde_json::Value) -> FilterStage {
        let meta = FilterStage::metadata();
        let map = params.as_object().cloned().unwrap_or_default();
        let resolved = meta.resolve_params(&map).expect("valid");
        FilterStage::new(Params::new(resolved)).expect("stage")
    }

    fn rows_of(out: BatchReader) -> Vec<(String, String, String)> {
        let mut rows = Vec::new();
        for b in out {
            let b = b.expect("batch");
            let ids = b.column(0).as_string::<i32>().clone();
            let a = b.column(3).as_string::<i32>().clone();
            let bb = b.column(4).as_string::<i32>().clone();
            for i in 0..b.num_rows() {
                rows.push((
                    ids.value(i).to_string(),
                    a.value(i).to_string(),
                    bb.value(i).to_string(),
                ));
            }
        }
        rows.dedup();
        rows
    }

    #[test]
    fn threshold_and_mean_scores() {
        let f = TrendFilter { method: Method::Threshold, theta: 0.5, signed: false };
        assert!(f.passes(&[Some(0.1), Some(-0.6)]), "magnitude reaches θ once");
        assert!(!f.passes(&[Some(0.1), Some(0.4), None]));
        assert!(!f.passes(&[None, None]), "no value never passes");
        let signed = TrendFilter { signed: true, ..f };
        assert!(!signed.passes(&[Some(0.1), Some(-0.6)]), "signed: −0.6 < 0.5");
        let mean = TrendFilter { method: Method::Mean, theta: 0.3, signed: false };
        assert!(mean.passes(&[Some(0.2), Some(-0.4)]), "mean |dFr| = 0.3");
        assert!(!mean.passes(&[Some(0.2), Some(0.39)]));
        let signed_mean = TrendFilter { signed: true, ..mean };
        assert!(!signed_mean.passes(&[Some(0.2), Some(-0.4)]), "mean dFr = −0.1");
    }

    #[test]
    fn analysis_drops_failing_trends_across_batch_boundaries() {
        let b1 = trends(&[
            ("o1", "train", "x", "y", 1, Some(0.9)),
            ("o1", "train", "x", "z", 1, Some(0.0)),
        ]);
        let b2 = trends(&[
            ("o1", "train", "x", "y", 2, Some(0.0)),
            ("o1", "train", "x", "z", 2, Some(0.05)),
            ("o2", "test", "x", "y", 1, Some(0.0)),
            ("o2", "test", "x", "z", 1, Some(-0.7)),
        ]);
        let mut s = stage(json!({"theta": 0.5}));
        let kept = rows_of(s.apply(reader(vec![b1, b2])).expect("applies"));
        let want: Vec<(String, String, String)> = [("o1", "x", "y"), ("o2", "x", "z")]
            .map(|(o, a, b)| (o.into(), a.into(), b.into()))
            .into();
        assert_eq!(kept, want);
    }

    #[test]
    fn selection_keeps_pairs_passing_for_a_share_of_training_objects() {
        let batch = trends(&[
            ("o1", "train", "x", "y", 1, Some(0.9)),
            ("o1", "train", "x", "z", 1, Some(0.0)),
            ("o2", "train", "x", "y", 1, Some(0.0)),
            ("o2", "train", "x", "z", 1, Some(0.0)),
            ("o3", "test", "x", "y", 1, Some(0.0)),
            ("o3", "test", "x", "z", 1, Some(9.0)),
        ]);
        // x,y passes for 1 of 2 training objects (share 0.5 → kept); x,z for none; the test
        // object's strong x,z trend must not count.
        let mut s = stage(json!({"theta": 0.5, "mode": "select", "share": 0.5}));
        let state = s.fit(reader(vec![batch.clone()])).expect("fits");
        let selection: Selection = serde_json::from_slice(&state).expect("json");
        assert_eq!(selection.pairs, vec![("x".to_string(), "y".to_string())]);
        let mut restored = stage(json!({"theta": 0.5, "mode": "select", "share": 0.5}));
        restored.load_state(&state).expect("loads");
        let kept = rows_of(restored.apply(reader(vec![batch])).expect("applies"));
        assert_eq!(kept.len(), 3, "x,y kept for every object: {kept:?}");
        assert!(kept.iter().all(|(_, a, b)| (a.as_str(), b.as_str()) == ("x", "y")));
        // A selection keeping no pair is an error saying so, with the best score there was.
        let mut strict = stage(json!({"theta": 0.5, "mode": "select", "share": 0.75}));
        let e = strict
            .fit(reader(vec![trends(&[
                ("o1", "train", "x", "y", 1, Some(-0.9)),
                ("o2", "train", "x", "y", 1, Some(0.0)),
            ])]))
            .expect_err("keeps no pair")
            .to_string();
        assert!(e.contains("θ = 0.5 keeps no pair"), "{e}");
        assert!(e.contains("the largest max |dFr| of a training trend is 0.9"), "{e}");
        let mut huge = stage(json!({"theta": 1e9, "mode": "select"}));
        let e = huge
            .fit(reader(vec![trends(&[("o1", "train", "x", "y", 1, Some(0.25))])]))
            .expect_err("keeps no pair")
            .to_string();
        assert!(e.contains("θ = 1e9 keeps no pair") && e.contains("is 0.25"), "{e}");
    }
}
