//! The fitted state: the bytes [`Stage::fit`](dfr_plugin_sdk::Stage::fit) returns and
//! [`Stage::load_state`](dfr_plugin_sdk::Stage::load_state) reads.
//!
//! # Layout
//!
//! A UTF-8 JSON object (`p` features, `k` kept components):
//!
//! ```json
//! {
//!   "feature_names": ["lift|gripper@1", "lift|gripper@2", "…"],
//!   "means": [0.41, 0.12, "…"],
//!   "scales": null,
//!   "components": [[0.71, -0.02, "…"], ["…"]],
//!   "explained_variance": [3.2, 1.1],
//!   "explained_variance_ratio": [0.62, 0.21],
//!   "n_train": 210
//! }
//! ```
//!
//! - `feature_names` (`p` texts): the input's feature columns, in order; `apply` requires
//!   exactly these.
//! - `means` (`p` numbers): the training mean of each feature over its non-missing values (0
//!   for a feature never observed); missing values are imputed with it, then it is subtracted.
//! - `scales` (`null`, or `p` positive numbers): with `scale = true`, the training standard
//!   deviation (`n − 1` denominator) each centred feature is divided by; 1 for a feature
//!   without spread.
//! - `components` (`k` rows of `p` numbers, row-major): row `c` holds the **loadings** of
//!   output column `pc{c+1}` — the weight of each feature, in `feature_names` order, in that
//!   component (unit length; its largest-magnitude loading is positive). These are what a
//!   report prints to show which named features (for dFr: which sensor pair at which time
//!   step) a component mixes together.
//! - `explained_variance` (`k` numbers, nonincreasing): the training variance of each
//!   component's scores, σ² / (n − 1).
//! - `explained_variance_ratio` (`k` numbers): each component's share of the total training
//!   variance (of the centred, and if asked scaled, features); their sum is the share kept.
//! - `n_train`: the number of training rows fitted on (0 in states that do not record it).
//!
//! A row's output is `pc_c = Σ_j components[c][j] · (x_j − means[j]) / scales[j]`.
//! Unknown fields are ignored, so later versions may add fields.

use faer::Mat;
use serde::{Deserialize, Serialize};

use crate::algorithm::Pca;
use crate::errors::{PcaError, Result};

/// A parsed PCA state (see the [module documentation](self) for its JSON layout).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PcaState {
    feature_names: Vec<String>,
    means: Vec<f64>,
    scales: Option<Vec<f64>>,
    components: Vec<Vec<f64>>,
    explained_variance: Vec<f64>,
    explained_variance_ratio: Vec<f64>,
    #[serde(default)]
    n_train: usize,
}

/// Parses the bytes a PCA stage's `fit` returned, checking that the parts fit together.
pub fn parse_state(bytes: &[u8]) -> Result<PcaState> {
    PcaState::from_bytes(bytes)
}

impl PcaState {
    /// The state of a model fitted on features with these names.
    pub fn new(feature_names: Vec<String>, model: &Pca) -> Result<PcaState> {
        if feature_names.len() != model.n_features() {
            return Err(PcaError::InvalidState(format!(
                "{} feature names for a model of {} features",
                feature_names.len(),
                model.n_features()
            )));
        }
        let c = model.components();
        Ok(PcaState {
            feature_names,
            means: model.means().to_vec(),
            scales: model.scales().map(<[f64]>::to_vec),
            components: (0..c.nrows()).map(|i| c.row(i).iter().copied().collect()).collect(),
            explained_variance: model.explained_variance().to_vec(),
            explained_variance_ratio: model.explained_variance_ratio().to_vec(),
            n_train: model.n_samples(),
        })
    }

    /// Parses and checks a state.
    pub fn from_bytes(bytes: &[u8]) -> Result<PcaState> {
        let state: PcaState =
            serde_json::from_slice(bytes).map_err(|e| PcaError::InvalidState(e.to_string()))?;
        if state.feature_names.len() != state.means.len() {
            return Err(PcaError::InvalidState(format!(
                "{} feature names but {} means",
                state.feature_names.len(),
                state.means.len()
            )));
        }
        state.model()?;
        Ok(state)
    }

    /// The JSON bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        serde_json::to_vec(self).map_err(|e| PcaError::InvalidState(e.to_string()))
    }

    /// The model the state describes.
    pub fn model(&self) -> Result<Pca> {
        let (k, p) = (self.components.len(), self.means.len());
        if let Some(row) = self.components.iter().position(|r| r.len() != p) {
            return Err(PcaError::InvalidState(format!(
                "component {} has {} loadings, there are {p} features",
                row + 1,
                self.components[row].len()
            )));
        }
        let components = Mat::from_fn(k, p, |i, j| self.components[i][j]);
        Pca::from_parts(
            self.means.clone(),
            self.scales.clone(),
            components.as_ref(),
            self.explained_variance.clone(),
            self.explained_variance_ratio.clone(),
            self.n_train,
        )
    }

    /// The feature columns fitted on, in order.
    pub fn feature_names(&self) -> &[String] {
        &self.feature_names
    }

    /// The names of the output columns: `pc1 … pck`.
    pub fn output_names(&self) -> Vec<String> {
        component_names(self.n_components())
    }

    /// `k`.
    pub fn n_components(&self) -> usize {
        self.components.len()
    }

    /// The training rows fitted on (0 if not recorded).
    pub fn n_train(&self) -> usize {
        self.n_train
    }

    /// The training mean of each feature.
    pub fn means(&self) -> &[f64] {
        &self.means
    }

    /// The divisor of each centred feature, when scaling.
    pub fn scales(&self) -> Option<&[f64]> {
        self.scales.as_deref()
    }

    /// The `k × p` loadings: `components()[c][j]` is feature `j`'s weight in `pc{c+1}`.
    pub fn components(&self) -> &[Vec<f64>] {
        &self.components
    }

    /// The loadings of one component (0-based), with their feature names.
    pub fn loadings(&self, component: usize) -> Option<Vec<(&str, f64)>> {
        let row = self.components.get(component)?;
        Some(self.feature_names.iter().map(String::as_str).zip(row.iter().copied()).collect())
    }

    /// The training variance of each component's scores.
    pub fn explained_variance(&self) -> &[f64] {
        &self.explained_variance
    }

    /// Each component's share of the total training variance.
    pub fn explained_variance_ratio(&self) -> &[f64] {
        &self.explained_variance_ratio
    }
}

/// `pc1 … pck`.
pub fn component_names(k: usize) -> Vec<String> {
    (1..=k).map(|c| format!("pc{c}")).collect()
}
