//! The 1-nearest-neighbour DTW classifier as a dfr stage (issue #16): a *features* table in, a
//! *predictions* table out (`object_id, label, split, predicted`, then one score per class, the
//! classes sorted).
//!
//! **Input.** A classifier reads a features table in this host, so the series are rebuilt from
//! the column names. The host's pivot of a (normalised) panel names its columns
//! `<sensor>|<k>` — reading k (0-based) of that sensor — so a pipeline `normalise → knn-dtw`
//! hands this stage every object's resampled series. The rule:
//!
//! - if every feature column is named `<channel>|<k>` or `<channel>|t<k>` (k a whole number;
//!   the channel is everything before the last `|`), and every channel has the same set of k,
//!   the series has one channel per distinct `<channel>` (in order of first appearance) and one
//!   reading per k (in increasing k);
//! - otherwise the row's features, in column order, are one univariate series.
//!
//! A missing or non-finite value is taken as 0, as the MLP does.
//!
//! **Fit.** The training rows (`split = train`) are kept as they are; the Sakoe–Chiba window is
//! chosen by leave-one-out cross-validation over the grid `0, window_step, … ≤ max_window`
//! (shares of the length; default 0 %, 5 %, …, 20 %), or fixed by `window`. See [`algorithm`].
//!
//! **Scores.** 1-NN decides without a confidence, so the scores are its decision: 1 for the
//! nearest series' class, 0 for the others (what aeon's `predict_proba` gives with one
//! neighbour). A prediction then passes the boundary constraint at any b < 1 exactly when it is
//! right: the boundary accuracies equal the accuracy, and claim no margin the classifier does not
//! have. Ties between equally near series go to the training row that comes first.
//!
//! The fitted state is JSON ([`KnnDtwState`]).

pub mod algorithm;
pub mod errors;
pub mod hyperparams;

use std::collections::BTreeSet;
use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    Array, ArrayRef, AsArray, Float64Array, RecordBatch, RecordBatchReader, StringArray,
};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Float64Type, Schema, SchemaRef};
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use crate::errors::KnnDtwError;
pub use crate::hyperparams::{KnnDtwParams, KnnDtwValidParams};

/// The version of the [`KnnDtwState`] layout.
pub const STATE_FORMAT: u32 = 1;

/// The key columns a features table starts with.
const KEYS: [&str; 3] = ["object_id", "label", "split"];

/// How a row's feature columns make a series: for each column, its channel and reading.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesLayout {
    /// The channels, in order of first appearance.
    pub channels: Vec<String>,
    /// Readings per channel.
    pub length: usize,
    /// For each feature column, the position of its value in the time-major series
    /// (`reading · channels + channel`).
    pub positions: Vec<usize>,
}

impl SeriesLayout {
    /// The layout of feature columns named `names` (the rule of the crate documentation).
    pub fn from_names(names: &[String]) -> Self {
        let univariate = SeriesLayout {
            channels: vec!["series".into()],
            length: names.len(),
            positions: (0..names.len()).collect(),
        };
        let mut parsed = Vec::with_capacity(names.len());
        for name in names {
            let Some((channel, k)) = name.rsplit_once('|') else { return univariate };
            let k = k.strip_prefix('t').unwrap_or(k);
            let Ok(k) = k.parse::<u64>() else { return univariate };
            parsed.push((channel, k));
        }
        let mut channels: Vec<&str> = Vec::new();
        for (channel, _) in &parsed {
            if !channels.contains(channel) {
                channels.push(channel);
            }
        }
        let steps: BTreeSet<u64> = parsed.iter().map(|(_, k)| *k).collect();
        let steps: Vec<u64> = steps.into_iter().collect();
        // Every (channel, k) exactly once: a complete grid.
        let unique: BTreeSet<(&str, u64)> = parsed.iter().copied().collect();
        if unique.len() != parsed.len() || parsed.len() != channels.len() * steps.len() {
            return univariate;
        }
        let positions = parsed
            .iter()
            .map(|(channel, k)| {
                let c = channels.iter().position(|x| x == channel).unwrap_or(0);
                let t = steps.binary_search(k).unwrap_or(0);
                t * channels.len() + c
            })
            .collect();
        SeriesLayout {
            channels: channels.into_iter().map(str::to_string).collect(),
            length: steps.len(),
            positions,
        }
    }
}

/// The fitted state: the bytes `fit` returns and `load_state` takes, as JSON.
///
/// ```json
/// {"format": 1, "features": ["dim_0|0", "dim_1|0", …], "classes": ["a", "b"],
///  "window": 0.1, "radius": 10, "cross_validation": [[0.0, 0.9], [0.05, 0.95], …],
///  "train_labels": [0, 1, …], "train": [[0.1, 0.2, …], …]}
/// ```
///
/// `features` are the input columns in order (the series layout follows from them, see the
/// crate documentation); `train` the training series, time-major; `train_labels` their class
/// indices into `classes`; `window` the chosen share and `radius` the band in readings;
/// `cross_validation` each share tried with its leave-one-out accuracy (null when the window was
/// fixed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnnDtwState {
    /// [`STATE_FORMAT`].
    pub format: u32,
    /// The input columns, in order.
    pub features: Vec<String>,
    /// The class labels, sorted.
    pub classes: Vec<String>,
    /// The window share.
    pub window: f64,
    /// The band radius in readings.
    pub radius: usize,
    /// Each share tried and its leave-one-out accuracy.
    pub cross_validation: Vec<(f64, Option<f64>)>,
    /// The training series' classes.
    pub train_labels: Vec<usize>,
    /// The training series, time-major.
    pub train: Vec<Vec<f64>>,
}

#[derive(Debug)]
struct Fitted {
    state: KnnDtwState,
    layout: SeriesLayout,
    schema: SchemaRef,
}

/// The 1-NN DTW stage.
#[derive(Debug)]
pub struct KnnDtwStage {
    params: KnnDtwValidParams,
    fitted: Option<Arc<Fitted>>,
}

impl KnnDtwStage {
    /// A stage with these parameters, not fitted.
    pub fn with_params(params: KnnDtwValidParams) -> Self {
        KnnDtwStage { params, fitted: None }
    }

    /// The fitted state, once fitted or loaded.
    pub fn state(&self) -> Option<&KnnDtwState> {
        self.fitted.as_ref().map(|f| &f.state)
    }
}

fn is_text(d: &DataType) -> bool {
    matches!(d, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View)
}

/// The feature columns of a features table, after checking its kind.
fn feature_names(schema: &Schema) -> Result<Vec<String>, KnnDtwError> {
    TableKind::Features.check_schema(schema).map_err(KnnDtwError::Input)?;
    Ok(schema.fields()[KEYS.len()..].iter().map(|f| f.name().clone()).collect())
}

/// One batch's keys (as text) and series.
struct Rows {
    ids: StringArray,
    labels: StringArray,
    splits: StringArray,
    series: Vec<Vec<f64>>,
}

fn read_rows(batch: &RecordBatch, layout: &SeriesLayout) -> Result<Rows, KnnDtwError> {
    let features = layout.positions.len();
    if batch.num_columns() != KEYS.len() + features {
        return Err(KnnDtwError::Input(format!(
            "a batch has {} columns, the schema {}",
            batch.num_columns(),
            KEYS.len() + features
        )));
    }
    let text = |i: usize| -> Result<StringArray, KnnDtwError> {
        let column = batch.column(i);
        if !is_text(column.data_type()) {
            return Err(KnnDtwError::Input(format!("column '{}' is not text", KEYS[i])));
        }
        Ok(cast(column, &DataType::Utf8)?.as_string::<i32>().clone())
    };
    let rows = batch.num_rows();
    let mut series = vec![vec![0.0; features]; rows];
    for (j, &position) in layout.positions.iter().enumerate() {
        let column = cast(batch.column(KEYS.len() + j), &DataType::Float64)?;
        let column = column.as_primitive::<Float64Type>();
        for (r, s) in series.iter_mut().enumerate() {
            let v = column.value(r);
            if column.is_valid(r) && v.is_finite() {
                s[position] = v;
            }
        }
    }
    Ok(Rows { ids: text(0)?, labels: text(1)?, splits: text(2)?, series })
}

fn share(params: &Params, name: &'static str) -> Result<f64, KnnDtwError> {
    params.f64(name).map_err(|e| KnnDtwError::InvalidParameter { name, reason: e.to_string() })
}

impl Stage for KnnDtwStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "knn-dtw".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Classifier,
            description: "1-nearest neighbour under dependent multivariate DTW, Sakoe–Chiba \
                          window chosen by leave-one-out on the training rows, LB_Keogh pruning; \
                          reads series from <sensor>|<k> feature columns (a pivoted panel)"
                .into(),
            input: TableKind::Features,
            output: TableKind::Predictions,
            fitted: true,
            parameters: vec![
                ParamSpec::new(
                    "window",
                    ParamType::Float,
                    serde_json::Value::Null,
                    "a fixed Sakoe–Chiba window as a share of the length, in [0, 1] (radius \
                     ⌊share · length⌋ readings); unset: chosen by leave-one-out",
                )
                .range(Some(0.0), Some(1.0)),
                ParamSpec::new(
                    "max_window",
                    ParamType::Float,
                    json!(0.2),
                    "the largest window share the leave-one-out grid tries",
                )
                .range(Some(0.0), Some(1.0)),
                ParamSpec::new(
                    "window_step",
                    ParamType::Float,
                    json!(0.05),
                    "the grid's step: shares 0, step, 2·step, … up to max_window",
                )
                .range(Some(1e-6), Some(1.0)),
            ],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let window = match params.values().get("window") {
            None | Some(serde_json::Value::Null) => None,
            Some(_) => Some(share(&params, "window")?),
        };
        let p = KnnDtwParams::new()
            .window(window)
            .max_window(share(&params, "max_window")?)
            .window_step(share(&params, "window_step")?)
            .check()?;
        Ok(KnnDtwStage::with_params(p))
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let features = feature_names(&input.schema())?;
        let layout = SeriesLayout::from_names(&features);
        let mut series = Vec::new();
        let mut labels = Vec::new();
        for batch in input {
            let rows = read_rows(&batch?, &layout)?;
            for (r, s) in rows.series.into_iter().enumerate() {
                if rows.splits.is_null(r) || rows.splits.value(r) != "train" {
                    continue;
                }
                if rows.labels.is_null(r) {
                    return Err(KnnDtwError::MissingLabel(rows.ids.value(r).to_string()).into());
                }
                labels.push(rows.labels.value(r).to_string());
                series.push(s);
            }
        }
        if series.is_empty() {
            return Err(KnnDtwError::NoTrainRows.into());
        }
        let classes: Vec<String> =
            labels.iter().cloned().collect::<BTreeSet<_>>().into_iter().collect();
        if let Some(c) = classes.iter().find(|c| KEYS.contains(&c.as_str()) || *c == "predicted") {
            return Err(KnnDtwError::ReservedClass(c.clone()).into());
        }
        let train_labels: Vec<usize> =
            labels.iter().map(|l| classes.binary_search(l).unwrap_or_default()).collect();
        let channels = layout.channels.len();
        let (window, cross_validation) = algorithm::choose_window(
            &series,
            &train_labels,
            channels,
            layout.length,
            self.params.windows(),
        );
        let state = KnnDtwState {
            format: STATE_FORMAT,
            features,
            classes,
            window,
            radius: algorithm::radius(window, layout.length),
            cross_validation,
            train_labels,
            train: series,
        };
        let bytes = serde_json::to_vec(&state)
            .map_err(|e| StageError::InvalidArgument(format!("cannot write the state: {e}")))?;
        self.load_state(&bytes)?;
        Ok(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let bad = |m: String| StageError::from(KnnDtwError::InvalidState(m));
        let state: KnnDtwState = serde_json::from_slice(state).map_err(|e| bad(e.to_string()))?;
        if state.format != STATE_FORMAT {
            return Err(bad(format!(
                "state format {} (this plugin reads format {STATE_FORMAT})",
                state.format
            )));
        }
        let layout = SeriesLayout::from_names(&state.features);
        let width = state.features.len();
        if state.train.is_empty()
            || state.train.len() != state.train_labels.len()
            || state.train.iter().any(|s| s.len() != width)
            || state.train_labels.iter().any(|&l| l >= state.classes.len())
        {
            return Err(bad("the training series do not fit the features and classes".into()));
        }
        if state.classes.windows(2).any(|w| w[0] >= w[1]) {
            return Err(bad("the classes must be distinct and sorted".into()));
        }
        if state.radius >= layout.length.max(1) && layout.length > 0 {
            return Err(bad(format!(
                "radius {} for series of {} readings",
                state.radius, layout.length
            )));
        }
        let mut fields = vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, true),
            Field::new("split", DataType::Utf8, true),
            Field::new("predicted", DataType::Utf8, false),
        ];
        fields.extend(state.classes.iter().map(|c| Field::new(c, DataType::Float64, false)));
        let schema = Arc::new(Schema::new(fields));
        self.fitted = Some(Arc::new(Fitted { state, layout, schema }));
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let fitted = self.fitted.clone().ok_or(KnnDtwError::NotFitted)?;
        let features = feature_names(&input.schema())?;
        if features != fitted.state.features {
            let detail = match features.iter().zip(&fitted.state.features).position(|(a, b)| a != b)
            {
                Some(i) => format!(
                    "feature column {} is '{}', knn-dtw was fitted with '{}' there",
                    i + 1,
                    features[i],
                    fitted.state.features[i]
                ),
                None => format!(
                    "the input has {} feature columns, knn-dtw was fitted on {}",
                    features.len(),
                    fitted.state.features.len()
                ),
            };
            return Err(KnnDtwError::FeatureMismatch(detail).into());
        }
        Ok(Box::new(Predictions { input, fitted }))
    }
}

/// The output stream: each batch of rows classified as it arrives.
struct Predictions {
    input: BatchReader,
    fitted: Arc<Fitted>,
}

impl Predictions {
    fn predict(&self, batch: &RecordBatch) -> Result<RecordBatch, KnnDtwError> {
        let fitted = &self.fitted;
        let state = &fitted.state;
        let rows = read_rows(batch, &fitted.layout)?;
        let neighbours =
            algorithm::Neighbours::new(&state.train, fitted.layout.channels.len(), state.radius);
        let nearest: Vec<usize> = rows
            .series
            .par_iter()
            .map(|s| neighbours.nearest(s, None).map_or(0, |(i, _)| state.train_labels[i]))
            .collect();
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(rows.ids),
            Arc::new(rows.labels),
            Arc::new(rows.splits),
            Arc::new(StringArray::from_iter_values(
                nearest.iter().map(|&c| state.classes[c].as_str()),
            )),
        ];
        for class in 0..state.classes.len() {
            columns.push(Arc::new(Float64Array::from_iter_values(
                nearest.iter().map(|&c| if c == class { 1.0 } else { 0.0 }),
            )));
        }
        Ok(RecordBatch::try_new(fitted.schema.clone(), columns)?)
    }
}

impl Iterator for Predictions {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = self.input.next()?;
        Some(batch.and_then(|b| {
            self.predict(&b).map_err(|e| match e {
                KnnDtwError::Arrow(e) => e,
                e => ArrowError::ExternalError(Box::new(e)),
            })
        }))
    }
}

impl RecordBatchReader for Predictions {
    fn schema(&self) -> SchemaRef {
        self.fitted.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!(KnnDtwStage);

#[cfg(test)]
mod tests {
    use super::*;

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn pivoted_panel_columns_become_a_multivariate_series() {
        // The host's pivot: reading-major, `sensor|t`.
        let layout = SeriesLayout::from_names(&names(&["a|0", "b|0", "a|1", "b|1", "a|2", "b|2"]));
        assert_eq!(layout.channels, ["a", "b"]);
        assert_eq!(layout.length, 3);
        assert_eq!(layout.positions, [0, 1, 2, 3, 4, 5]);
        // Sensor-major and `t<k>` spelling, a `|` inside a sensor name: the same rule.
        let layout = SeriesLayout::from_names(&names(&["x|y|t0", "x|y|t1", "z|t0", "z|t1"]));
        assert_eq!(layout.channels, ["x|y", "z"]);
        assert_eq!(layout.positions, [0, 2, 1, 3]);
        // Anything else (plain names, an incomplete grid): one univariate series.
        for list in [&["f0", "f1"][..], &["a|0", "a|1", "b|0"][..], &["a|0", "a|0"][..]] {
            let layout = SeriesLayout::from_names(&names(list));
            assert_eq!(layout.channels.len(), 1, "{list:?}");
            assert_eq!(layout.length, list.len());
        }
    }
}
