//! The stock ridge classifier: scikit-learn's `RidgeClassifierCV` on standardised features —
//! one-vs-rest ridge regressions of ±1 targets with a fitted intercept, the penalty α chosen
//! from a grid by efficient leave-one-out through one SVD (see [`algorithm`]).
//!
//! A *features* table in, a *predictions* table out (`object_id, label, split, predicted`, then
//! one score column per class named by its label, the classes sorted), written by the SDK's
//! [`classifier_table`](dfr_plugin_sdk::classifier_table) as the MLP writes it. The model is
//! fitted on the rows whose split is `train`; missing feature values are imputed as 0.
//!
//! **Scores.** Class k's decision value d_k fits its ±1 target; by default the score column
//! holds `(d_k + 1) / 2`, which is exactly the ridge fit of the class's 0/1 indicator (the
//! one-hot target the study scores against: ridge is linear in its targets, and `y = 2t − 1`),
//! so the study's MSE is the ridge's own squared error and the boundary accuracy at b asks
//! that the true class's fitted indicator be ≥ 1 − b and every other ≤ b, as for the MLP's
//! sigmoid outputs. The values are not clipped: they can fall a little outside [0, 1]. With
//! `scores = "decision"` the columns hold d_k itself (scikit-learn's `decision_function`), on
//! which b = 0.1 / 0.2 and the MSE against 0/1 targets mean nothing. The predicted class (the
//! largest) is the same either way.
//!
//! Laid out as the MLP: [`hyperparams`] (parameters and their checks), [`algorithm`] (the fit
//! on ndarray matrices), [`errors`], and here the [`Stage`] glue and the JSON state
//! ([`RidgeState`]).

pub mod algorithm;
pub mod errors;
pub mod hyperparams;

use std::sync::Arc;

use dfr_plugin_sdk::classifier_table::{
    Scorer, Standardiser, TrainingSet, check_same_features, feature_columns, predictions,
};
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind,
};
use ndarray::{Array1, Array2, ArrayView2};
use serde::{Deserialize, Serialize};

pub use crate::algorithm::{AlphaChoice, Ridge};
pub use crate::errors::RidgeError;
pub use crate::hyperparams::{DEFAULT_ALPHAS, RidgeParams, RidgeValidParams, Scores};

/// The version of the [`RidgeState`] layout.
pub const STATE_FORMAT: u32 = 1;

/// How the classifier names itself in messages.
const WHO: &str = "the ridge classifier";

/// The fitted state: the bytes `fit` returns and `load_state` takes, as JSON.
///
/// ```json
/// {
///   "format": 1,
///   "features": ["f0", "f1"],
///   "classes": ["down", "up"],
///   "mean": [0.4, 0.1], "scale": [0.2, 1.0],
///   "coef": [w00, w01, w10, w11],
///   "intercept": [b0, b1],
///   "alpha": 0.1,
///   "scores": "indicator",
///   "training": {"alphas": [...], "loo_sse": [...], "train_objects": 40, "route": "svd"}
/// }
/// ```
///
/// Class k's decision value for a row x is `d_k = b_k + Σ_j ((x_j − mean_j) / scale_j) ·
/// coef[j · K + k]` (`coef` is the p × K matrix in row-major order, K = the number of classes);
/// its score is `(d_k + 1) / 2` for `"indicator"` scores, `d_k` for `"decision"`. `training`
/// records how α was chosen (informational): the grid, each α's squared leave-one-out error
/// summed over objects and classes, and whether the SVD (n > p) or Gram (n ≤ p) route was
/// taken.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RidgeState {
    /// [`STATE_FORMAT`].
    pub format: u32,
    /// The input columns, in order.
    pub features: Vec<String>,
    /// The class labels, sorted; one score each.
    pub classes: Vec<String>,
    /// Each feature's training mean.
    pub mean: Vec<f64>,
    /// Each feature's training standard deviation (1 for a constant feature).
    pub scale: Vec<f64>,
    /// The p × K coefficients on the standardised features, row-major.
    pub coef: Vec<f64>,
    /// One intercept per class.
    pub intercept: Vec<f64>,
    /// The penalty chosen.
    pub alpha: f64,
    /// What the score columns hold.
    pub scores: Scores,
    /// How α was chosen.
    #[serde(default)]
    pub training: Option<TrainingInfo>,
}

/// The choice of α that produced a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// The grid.
    pub alphas: Vec<f64>,
    /// Each α's squared leave-one-out error, summed over objects and classes.
    pub loo_sse: Vec<f64>,
    /// Training objects.
    pub train_objects: usize,
    /// `svd` (n > p) or `gram` (n ≤ p).
    pub route: String,
}

/// A fitted classifier: the model and the names of its inputs and outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedRidge {
    /// The input columns, in order.
    pub features: Vec<String>,
    /// The class labels, sorted.
    pub classes: Vec<String>,
    /// The model.
    pub ridge: Ridge,
    /// The penalty it was fitted with.
    pub alpha: f64,
    /// What the score columns hold.
    pub scores: Scores,
}

impl FittedRidge {
    /// The state to save.
    pub fn to_state(&self, training: Option<TrainingInfo>) -> RidgeState {
        RidgeState {
            format: STATE_FORMAT,
            features: self.features.clone(),
            classes: self.classes.clone(),
            mean: self.ridge.standardiser.mean.clone(),
            scale: self.ridge.standardiser.scale.clone(),
            coef: self.ridge.coef.iter().copied().collect(),
            intercept: self.ridge.intercept.to_vec(),
            alpha: self.alpha,
            scores: self.scores,
            training,
        }
    }

    /// The classifier a state describes, after checking it is consistent.
    pub fn from_state(state: RidgeState) -> Result<Self, RidgeError> {
        let bad = |m: String| RidgeError::BadState(m);
        if state.format != STATE_FORMAT {
            return Err(bad(format!(
                "state format {} (this plugin reads format {STATE_FORMAT})",
                state.format
            )));
        }
        let (p, k) = (state.features.len(), state.classes.len());
        if k < 2 || state.classes.windows(2).any(|w| w[0] >= w[1]) {
            return Err(bad("the classes must be ≥ 2 distinct labels, sorted".into()));
        }
        if p == 0 || state.mean.len() != p || state.scale.len() != p || state.intercept.len() != k {
            return Err(bad(format!(
                "{p} features and {k} classes need {p} means, {p} scales and {k} intercepts \
                 (the state has {}, {} and {})",
                state.mean.len(),
                state.scale.len(),
                state.intercept.len()
            )));
        }
        if state.scale.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || state.mean.iter().chain(&state.coef).chain(&state.intercept).any(|v| !v.is_finite())
        {
            return Err(bad("a mean, scale, coefficient or intercept is not finite (or a scale \
                            is not above 0)"
                .into()));
        }
        let coef = Array2::from_shape_vec((p, k), state.coef)
            .map_err(|_| bad(format!("{p} features × {k} classes need {} coefficients", p * k)))?;
        let ridge = Ridge {
            standardiser: Standardiser { mean: state.mean, scale: state.scale },
            coef,
            intercept: Array1::from(state.intercept),
        };
        Ok(FittedRidge {
            features: state.features,
            classes: state.classes,
            ridge,
            alpha: state.alpha,
            scores: state.scores,
        })
    }

    /// The scores (`rows × K`, row-major) of a row-major matrix of the fitted features.
    pub fn scores(&self, x: ArrayView2<'_, f64>) -> Result<Vec<f64>, RidgeError> {
        let d = self.ridge.decision(x)?;
        Ok(d.iter().map(|&v| self.scores.of(v)).collect())
    }
}

/// The ridge stage.
#[derive(Debug)]
pub struct RidgeStage {
    params: RidgeValidParams,
    model: Option<Arc<FittedRidge>>,
}

impl RidgeStage {
    /// A stage with these parameters, not fitted yet.
    pub fn with_params(params: RidgeValidParams) -> Self {
        RidgeStage { params, model: None }
    }

    /// The fitted classifier, if fitted or loaded.
    pub fn model(&self) -> Option<&FittedRidge> {
        self.model.as_deref()
    }
}

fn text<'a>(params: &'a Params, name: &'static str) -> Result<&'a str, RidgeError> {
    params.str(name).map_err(|e| RidgeError::InvalidParameter { name, reason: e.to_string() })
}

impl Stage for RidgeStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "ridge".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Classifier,
            description: "ridge classifier on standardised features, one-vs-rest, the penalty \
                          chosen by efficient leave-one-out (scikit-learn's RidgeClassifierCV)"
                .into(),
            input: TableKind::Features,
            output: TableKind::Predictions,
            fitted: true,
            parameters: vec![
                ParamSpec::new(
                    "alphas",
                    ParamType::String,
                    json!(DEFAULT_ALPHAS),
                    "the penalties α to choose from by leave-one-out: comma-separated numbers \
                     (\"0.1, 1, 10\", scikit-learn's default) or logspace(a, b, k), k values \
                     from 10^a to 10^b log-spaced as numpy's",
                ),
                ParamSpec::new(
                    "scores",
                    ParamType::String,
                    json!("indicator"),
                    "indicator: (d + 1) / 2, the ridge fit of each class's 0/1 indicator, which \
                     the study's MSE and boundary accuracy read; decision: the raw decision \
                     value d of the ±1 target (scikit-learn's decision_function)",
                )
                .choices(&Scores::NAMES),
            ],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let p = RidgeParams::new()
            .alphas(text(&params, "alphas")?)
            .scores(text(&params, "scores")?.parse()?);
        Ok(RidgeStage::with_params(p.check()?))
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let set = TrainingSet::read(input, WHO)?;
        let x = Array2::from_shape_vec((set.rows(), set.features.len()), set.values)
            .map_err(|e| RidgeError::Shape(e.to_string()))?;
        let (ridge, choice) = Ridge::fit(&self.params, x.view(), &set.targets, set.classes.len())?;
        let training = TrainingInfo {
            alphas: self.params.alphas().to_vec(),
            loo_sse: choice.loo_sse,
            train_objects: set.targets.len(),
            route: if x.nrows() > x.ncols() { "svd" } else { "gram" }.into(),
        };
        let fitted = FittedRidge {
            features: set.features,
            classes: set.classes,
            ridge,
            alpha: choice.alpha,
            scores: self.params.scores(),
        };
        let bytes = serde_json::to_vec(&fitted.to_state(Some(training)))
            .map_err(|e| StageError::InvalidArgument(format!("cannot write the state: {e}")))?;
        // Keep the model exactly as the bytes read back, so that a loaded model predicts bit
        // for bit what the fitted one does.
        self.load_state(&bytes)?;
        Ok(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let state: RidgeState =
            serde_json::from_slice(state).map_err(|e| RidgeError::BadState(e.to_string()))?;
        self.model = Some(Arc::new(FittedRidge::from_state(state)?));
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let model = self.model.clone().ok_or(RidgeError::NotFitted)?;
        let features = feature_columns(&input.schema(), WHO)?;
        check_same_features(&model.features, &features, WHO)?;
        let classes = model.classes.clone();
        let p = model.features.len();
        let scorer: Scorer = Box::new(move |values, rows| {
            let x = ArrayView2::from_shape((rows, p), values).map_err(|e| e.to_string())?;
            model.scores(x).map_err(|e| e.to_string())
        });
        Ok(predictions(input, classes, scorer))
    }
}

dfr_plugin_sdk::export_plugin!(RidgeStage);

#[cfg(test)]
mod stage_tests;
