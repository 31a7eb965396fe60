//! The stock logistic regression: scikit-learn's `LogisticRegression` (L2 penalty, C, L-BFGS)
//! on standardised features — multinomial (softmax) for more than two classes, binomial for
//! two (see [`algorithm`]).
//!
//! A *features* table in, a *predictions* table out (`object_id, label, split, predicted`, then
//! one score column per class named by its label, the classes sorted): the scores are the
//! class probabilities, in [0, 1] and summing to 1 over a row, so the study's MSE and boundary
//! accuracy read them as they read the MLP's outputs. Written by the SDK's
//! [`classifier_table`](dfr_plugin_sdk::classifier_table) as the MLP writes it. The model is
//! fitted on the rows whose split is `train`; missing feature values are imputed as 0.
//!
//! Laid out as the MLP: [`hyperparams`] (parameters and their checks), [`algorithm`] (the loss
//! and L-BFGS on ndarray matrices), [`errors`], and here the [`Stage`] glue and the JSON state
//! ([`LogisticState`]).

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

pub use crate::algorithm::{FitReport, Logistic};
pub use crate::errors::LogisticError;
pub use crate::hyperparams::{LogisticParams, LogisticValidParams, MAX_ITER};

/// The version of the [`LogisticState`] layout.
pub const STATE_FORMAT: u32 = 1;

/// How the classifier names itself in messages.
const WHO: &str = "the logistic regression";

/// The fitted state: the bytes `fit` returns and `load_state` takes, as JSON.
///
/// ```json
/// {
///   "format": 1,
///   "features": ["f0", "f1"],
///   "classes": ["a", "b", "c"],
///   "mean": [0.4, 0.1], "scale": [0.2, 1.0],
///   "coef": [w00, w01, w02, w10, w11, w12],
///   "intercept": [b0, b1, b2],
///   "training": {"C": 1.0, "max_iter": 100, "tol": 0.0001, "iterations": 17,
///                "evaluations": 19, "loss": 0.31, "gradient_norm": 8e-5, "converged": true,
///                "stop": "gtol", "train_objects": 40}
/// }
/// ```
///
/// With `z_j = (x_j − mean_j) / scale_j` and c = the number of coefficient columns (K classes
/// for K > 2; 1 for two classes), column k's logit is `l_k = intercept[k] + Σ_j z_j ·
/// coef[j · c + k]` (`coef` is the p × c matrix in row-major order). For K > 2 class k's
/// probability is `exp(l_k) / Σ exp(l)`; for two classes the second's is `1 / (1 + exp(−l_0))`
/// and the first's the rest. `training` records the fit (informational).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogisticState {
    /// [`STATE_FORMAT`].
    pub format: u32,
    /// The input columns, in order.
    pub features: Vec<String>,
    /// The class labels, sorted; one probability each.
    pub classes: Vec<String>,
    /// Each feature's training mean.
    pub mean: Vec<f64>,
    /// Each feature's training standard deviation (1 for a constant feature).
    pub scale: Vec<f64>,
    /// The p × c coefficients on the standardised features, row-major.
    pub coef: Vec<f64>,
    /// The c intercepts.
    pub intercept: Vec<f64>,
    /// How it was fitted.
    #[serde(default)]
    pub training: Option<TrainingInfo>,
}

/// The fit that produced a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// The inverse penalty.
    #[serde(rename = "C")]
    pub c: f64,
    /// The most iterations allowed.
    pub max_iter: usize,
    /// The gradient tolerance.
    pub tol: f64,
    /// L-BFGS iterations made.
    pub iterations: usize,
    /// Loss and gradient evaluations.
    pub evaluations: usize,
    /// The final loss (mean log-loss plus penalty).
    pub loss: f64,
    /// The largest gradient component at the end.
    pub gradient_norm: f64,
    /// Whether it converged before `max_iter` (scikit-learn warns when not).
    pub converged: bool,
    /// `gtol`, `ftol`, `max_iter` or `line_search`.
    pub stop: String,
    /// Training objects.
    pub train_objects: usize,
}

/// A fitted classifier: the model and the names of its inputs and outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedLogistic {
    /// The input columns, in order.
    pub features: Vec<String>,
    /// The class labels, sorted.
    pub classes: Vec<String>,
    /// The model.
    pub model: Logistic,
}

impl FittedLogistic {
    /// The state to save.
    pub fn to_state(&self, training: Option<TrainingInfo>) -> LogisticState {
        LogisticState {
            format: STATE_FORMAT,
            features: self.features.clone(),
            classes: self.classes.clone(),
            mean: self.model.standardiser.mean.clone(),
            scale: self.model.standardiser.scale.clone(),
            coef: self.model.coef.iter().copied().collect(),
            intercept: self.model.intercept.to_vec(),
            training,
        }
    }

    /// The classifier a state describes, after checking it is consistent.
    pub fn from_state(state: LogisticState) -> Result<Self, LogisticError> {
        let bad = |m: String| LogisticError::BadState(m);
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
        let c = algorithm::columns(k);
        if p == 0 || state.mean.len() != p || state.scale.len() != p || state.intercept.len() != c {
            return Err(bad(format!(
                "{p} features and {k} classes need {p} means, {p} scales and {c} intercepts \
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
        let coef = Array2::from_shape_vec((p, c), state.coef)
            .map_err(|_| bad(format!("{p} features × {c} columns need {} coefficients", p * c)))?;
        let model = Logistic {
            standardiser: Standardiser { mean: state.mean, scale: state.scale },
            coef,
            intercept: Array1::from(state.intercept),
            classes: k,
        };
        Ok(FittedLogistic { features: state.features, classes: state.classes, model })
    }
}

/// The logistic regression stage.
#[derive(Debug)]
pub struct LogisticStage {
    params: LogisticValidParams,
    model: Option<Arc<FittedLogistic>>,
}

impl LogisticStage {
    /// A stage with these parameters, not fitted yet.
    pub fn with_params(params: LogisticValidParams) -> Self {
        LogisticStage { params, model: None }
    }

    /// The fitted classifier, if fitted or loaded.
    pub fn model(&self) -> Option<&FittedLogistic> {
        self.model.as_deref()
    }
}

fn invalid(name: &'static str) -> impl Fn(StageError) -> LogisticError {
    move |e| LogisticError::InvalidParameter { name, reason: e.to_string() }
}

impl Stage for LogisticStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "logistic".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Classifier,
            description: "logistic regression on standardised features: multinomial (softmax) \
                          with an L2 penalty, fitted by L-BFGS; class probabilities out \
                          (scikit-learn's LogisticRegression)"
                .into(),
            input: TableKind::Features,
            output: TableKind::Predictions,
            fitted: true,
            parameters: vec![
                ParamSpec::new(
                    "C",
                    ParamType::Float,
                    json!(1.0),
                    "inverse penalty, > 0: the loss is C · Σ log-loss + ½‖W‖² (scikit-learn's \
                     parametrisation; smaller C, stronger penalty)",
                )
                .range(Some(0.0), None),
                ParamSpec::new(
                    "max_iter",
                    ParamType::Int,
                    json!(100),
                    &format!(
                        "the most L-BFGS iterations (at most {MAX_ITER}); a fit stopped there is \
                         recorded as not converged in the state"
                    ),
                )
                .range(Some(1.0), Some(MAX_ITER as f64)),
                ParamSpec::new(
                    "tol",
                    ParamType::Float,
                    json!(1e-4),
                    "stop once every component of the mean loss's gradient is within ±tol \
                     (scipy's gtol, as scikit-learn sets it)",
                )
                .range(Some(0.0), None),
            ],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let max_iter = params.i64("max_iter").map_err(invalid("max_iter"))?;
        let max_iter = usize::try_from(max_iter).map_err(|_| LogisticError::InvalidParameter {
            name: "max_iter",
            reason: format!("{max_iter} must not be negative"),
        })?;
        let p = LogisticParams::new()
            .c(params.f64("C").map_err(invalid("C"))?)
            .max_iter(max_iter)
            .tol(params.f64("tol").map_err(invalid("tol"))?);
        Ok(LogisticStage::with_params(p.check()?))
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let set = TrainingSet::read(input, WHO)?;
        let x = Array2::from_shape_vec((set.rows(), set.features.len()), set.values)
            .map_err(|e| LogisticError::Shape(e.to_string()))?;
        let (model, report) =
            Logistic::fit(&self.params, x.view(), &set.targets, set.classes.len())?;
        let p = &self.params;
        let training = TrainingInfo {
            c: p.c(),
            max_iter: p.max_iter(),
            tol: p.tol(),
            iterations: report.iterations,
            evaluations: report.evaluations,
            loss: report.loss,
            gradient_norm: report.gradient_norm,
            converged: report.converged,
            stop: report.stop.into(),
            train_objects: set.targets.len(),
        };
        let fitted = FittedLogistic { features: set.features, classes: set.classes, model };
        let bytes = serde_json::to_vec(&fitted.to_state(Some(training)))
            .map_err(|e| StageError::InvalidArgument(format!("cannot write the state: {e}")))?;
        // Keep the model exactly as the bytes read back, so that a loaded model predicts bit
        // for bit what the fitted one does.
        self.load_state(&bytes)?;
        Ok(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let state: LogisticState =
            serde_json::from_slice(state).map_err(|e| LogisticError::BadState(e.to_string()))?;
        self.model = Some(Arc::new(FittedLogistic::from_state(state)?));
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let model = self.model.clone().ok_or(LogisticError::NotFitted)?;
        let features = feature_columns(&input.schema(), WHO)?;
        check_same_features(&model.features, &features, WHO)?;
        let classes = model.classes.clone();
        let p = model.features.len();
        let scorer: Scorer = Box::new(move |values, rows| {
            let x = ArrayView2::from_shape((rows, p), values).map_err(|e| e.to_string())?;
            let probabilities = model.model.probabilities(x).map_err(|e| e.to_string())?;
            Ok(probabilities.iter().copied().collect())
        });
        Ok(predictions(input, classes, scorer))
    }
}

dfr_plugin_sdk::export_plugin!(LogisticStage);

#[cfg(test)]
mod stage_tests;
