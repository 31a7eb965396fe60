//! The MLP's hyper-parameters, in the manner of linfa: an [`MlpParams`] builder whose
//! [`check`](MlpParams::check) returns the validated [`MlpValidParams`] the algorithm runs with.
//!
//! Defaults follow Weka's `MultilayerPerceptron`: hidden layer `"a"`, learning rate 0.3,
//! momentum 0.2, 500 epochs, online updates (batch size 1), seed 0, no early stopping — the
//! paper's protocol. Every parameter is declared once, in [`MlpValidParams::specs`]: the schema
//! the plugin's metadata publishes (and the host checks), read back typed by
//! [`FromParams::from_params`] and checked once by [`MlpParams::check`].

use std::fmt;
use std::str::FromStr;

use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{FromParams, ParamSpec, ParamType, Params, StageError};
use serde::{Deserialize, Serialize};

use crate::errors::MlpError;

/// The most epochs a fit may run (`epochs` above it is refused): far beyond any real training
/// (the paper's 500, scikit-learn's default 200), low enough that a typo such as 10000000000 is
/// caught before it runs for days.
pub const MAX_EPOCHS: usize = 1_000_000;

/// The most weights and biases a network may have (8 bytes each, kept two to four times over by
/// the optimiser: at most ≈ 3.2 GB with Adam). A hidden layer that would need more is refused
/// before anything is allocated, instead of aborting the process when memory runs out.
pub const MAX_WEIGHTS: usize = 100_000_000;

/// The largest magnitude a weight may reach in training or in a loaded state. Weights of a
/// network that learns stay within a few hundred; one beyond 1e100 only comes from a learning
/// rate so large that every update overshoots (1e308 leaves weights near 1e304 — finite, but the
/// outputs are saturated at 0 or 1 and meaningless), so training stops there with an error.
pub const MAX_WEIGHT_MAGNITUDE: f64 = 1e100;

/// The number of weights and biases of a network with these layer sizes (inputs, hidden…,
/// outputs), or `None` when it overflows.
pub fn weight_count(sizes: &[usize]) -> Option<usize> {
    sizes
        .windows(2)
        .try_fold(0usize, |total, w| w[0].checked_add(1)?.checked_mul(w[1])?.checked_add(total))
}

/// The weights of a network of these sizes, refused beyond [`MAX_WEIGHTS`]: the message names
/// the layer sizes and the limit.
pub fn check_network_size(sizes: &[usize]) -> Result<usize, MlpError> {
    match weight_count(sizes) {
        Some(n) if n <= MAX_WEIGHTS => Ok(n),
        n => Err(MlpError::InvalidParameter {
            name: "hidden",
            reason: format!(
                "layer sizes {sizes:?} need {} weights, more than the limit of {MAX_WEIGHTS}; \
                 use fewer hidden units",
                n.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string())
            ),
        }),
    }
}

/// The activation of the hidden units (the output units are always sigmoid).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// The logistic function 1 / (1 + e^−z) (the default, as classic back-propagation).
    Sigmoid,
    /// tanh z.
    Tanh,
    /// max(0, z).
    Relu,
}

impl Activation {
    /// Every activation, by name.
    pub const NAMES: [&'static str; 3] = ["sigmoid", "tanh", "relu"];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Sigmoid => "sigmoid",
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
        }
    }

    /// f(z).
    #[inline]
    pub fn apply(self, z: f64) -> f64 {
        match self {
            Activation::Sigmoid => sigmoid(z),
            Activation::Tanh => z.tanh(),
            Activation::Relu => z.max(0.0),
        }
    }

    /// f′(z) expressed through the output a = f(z), which is what back-propagation has at hand.
    #[inline]
    pub fn derivative_from_output(self, a: f64) -> f64 {
        match self {
            Activation::Sigmoid => a * (1.0 - a),
            Activation::Tanh => 1.0 - a * a,
            Activation::Relu => {
                if a > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// The logistic function.
#[inline]
pub fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

impl fmt::Display for Activation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Activation {
    type Err = MlpError;

    fn from_str(s: &str) -> Result<Self, MlpError> {
        match s {
            "sigmoid" => Ok(Activation::Sigmoid),
            "tanh" => Ok(Activation::Tanh),
            "relu" => Ok(Activation::Relu),
            other => Err(MlpError::InvalidParameter {
                name: "activation",
                reason: format!("'{other}' is not one of {}", Activation::NAMES.join(", ")),
            }),
        }
    }
}

/// How the weights are updated from the gradient.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    /// Gradient descent with momentum: `v ← μ·v − η·g; w ← w + v` (classic back-propagation,
    /// Weka's `MultilayerPerceptron`).
    Sgd,
    /// Adam (Kingma & Ba 2015) with β₁ = 0.9, β₂ = 0.999, ε = 1e-8, in the bias-corrected
    /// step-size form scikit-learn uses.
    Adam,
}

impl Optimizer {
    /// Every optimiser, by name.
    pub const NAMES: [&'static str; 2] = ["sgd", "adam"];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Optimizer::Sgd => "sgd",
            Optimizer::Adam => "adam",
        }
    }
}

impl fmt::Display for Optimizer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Optimizer {
    type Err = MlpError;

    fn from_str(s: &str) -> Result<Self, MlpError> {
        match s {
            "sgd" => Ok(Optimizer::Sgd),
            "adam" => Ok(Optimizer::Adam),
            other => Err(MlpError::InvalidParameter {
                name: "optimizer",
                reason: format!("'{other}' is not one of {}", Optimizer::NAMES.join(", ")),
            }),
        }
    }
}

/// The size of one hidden layer: a number, or one of Weka's wildcards.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayerSize {
    /// Exactly this many units.
    Units(usize),
    /// `a`: (inputs + classes) / 2, rounded down (at least 1).
    A,
    /// `i`: as many units as inputs.
    I,
    /// `o`: as many units as classes.
    O,
    /// `t`: inputs + classes.
    T,
    /// `0.7i`: a share of the inputs, in thousandths (rounded, at least 1 unit) — the paper's
    /// ratios (half the inputs for raw data and PCA, 0.7 × inputs for dFr).
    ShareOfInputs(u32),
}

impl LayerSize {
    /// The number of units for a network with these inputs and classes.
    pub fn resolve(self, inputs: usize, classes: usize) -> usize {
        match self {
            LayerSize::Units(n) => n,
            LayerSize::A => ((inputs + classes) / 2).max(1),
            LayerSize::I => inputs,
            LayerSize::O => classes,
            LayerSize::T => inputs + classes,
            LayerSize::ShareOfInputs(m) => {
                ((inputs as f64 * f64::from(m) / 1000.0).round() as usize).max(1)
            }
        }
    }
}

impl fmt::Display for LayerSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LayerSize::Units(n) => write!(f, "{n}"),
            LayerSize::A => f.write_str("a"),
            LayerSize::I => f.write_str("i"),
            LayerSize::O => f.write_str("o"),
            LayerSize::T => f.write_str("t"),
            LayerSize::ShareOfInputs(m) => write!(f, "{}i", f64::from(*m) / 1000.0),
        }
    }
}

/// The hidden layers, from input to output side: Weka's `-H` syntax, comma-separated sizes
/// such as `"60"`, `"60,30"` or `"a"`, where `a`, `i`, `o` and `t` are the wildcards of
/// [`LayerSize`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HiddenLayers(Vec<LayerSize>);

impl HiddenLayers {
    /// The layers as given.
    pub fn sizes(&self) -> &[LayerSize] {
        &self.0
    }

    /// The number of units per hidden layer for a network with these inputs and classes.
    pub fn resolve(&self, inputs: usize, classes: usize) -> Vec<usize> {
        self.0.iter().map(|s| s.resolve(inputs, classes)).collect()
    }
}

impl fmt::Display for HiddenLayers {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{s}")?;
        }
        Ok(())
    }
}

impl FromStr for HiddenLayers {
    type Err = MlpError;

    fn from_str(s: &str) -> Result<Self, MlpError> {
        let bad = |reason: String| MlpError::InvalidParameter { name: "hidden", reason };
        let layers = s
            .split(',')
            .map(|token| match token.trim() {
                "a" => Ok(LayerSize::A),
                "i" => Ok(LayerSize::I),
                "o" => Ok(LayerSize::O),
                "t" => Ok(LayerSize::T),
                "" => Err(bad(format!(
                    "'{s}' has an empty layer; give comma-separated sizes such as \"60,30\""
                ))),
                n if n.len() > 1 && n.ends_with('i') => match n[..n.len() - 1].parse::<f64>() {
                    Ok(x) if x > 0.0 && x <= 100.0 => {
                        Ok(LayerSize::ShareOfInputs((x * 1000.0).round().max(1.0) as u32))
                    }
                    _ => Err(bad(format!(
                        "'{n}' is not a share of the inputs such as 0.5i or 0.7i (above 0, at \
                         most 100)"
                    ))),
                },
                n => match n.parse::<usize>() {
                    Ok(0) => Err(bad(format!(
                        "'{s}' has a layer of 0 units; the MLP needs at least one hidden unit per \
                         layer"
                    ))),
                    Ok(n) if n > MAX_WEIGHTS => Err(bad(format!(
                        "a layer of {n} units needs more than the limit of {MAX_WEIGHTS} \
                         weights; use fewer hidden units"
                    ))),
                    Ok(n) => Ok(LayerSize::Units(n)),
                    Err(_) => Err(bad(format!(
                        "'{n}' is neither a number of units nor one of the wildcards a, i, o, t"
                    ))),
                },
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(HiddenLayers(layers))
    }
}

/// The hyper-parameters as a user sets them; [`check`](Self::check) validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpParams {
    hidden: String,
    activation: Activation,
    optimizer: Optimizer,
    learning_rate: f64,
    momentum: f64,
    epochs: usize,
    batch_size: usize,
    seed: u64,
    tol: f64,
    n_iter_no_change: usize,
    early_stopping: bool,
    validation_fraction: f64,
}

impl Default for MlpParams {
    fn default() -> Self {
        MlpParams {
            hidden: "a".into(),
            activation: Activation::Sigmoid,
            optimizer: Optimizer::Sgd,
            learning_rate: 0.3,
            momentum: 0.2,
            epochs: 500,
            batch_size: 1,
            seed: 0,
            tol: 0.0,
            n_iter_no_change: 10,
            early_stopping: false,
            validation_fraction: 0.1,
        }
    }
}

impl MlpParams {
    /// Weka's defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// The hidden layers, in Weka's syntax (`"a"`, `"60"`, `"60,30"`).
    pub fn hidden(mut self, hidden: &str) -> Self {
        self.hidden = hidden.to_string();
        self
    }

    /// The hidden units' activation.
    pub fn activation(mut self, activation: Activation) -> Self {
        self.activation = activation;
        self
    }

    /// The optimiser.
    pub fn optimizer(mut self, optimizer: Optimizer) -> Self {
        self.optimizer = optimizer;
        self
    }

    /// The learning rate η (> 0).
    pub fn learning_rate(mut self, learning_rate: f64) -> Self {
        self.learning_rate = learning_rate;
        self
    }

    /// The momentum μ in [0, 1) (SGD only).
    pub fn momentum(mut self, momentum: f64) -> Self {
        self.momentum = momentum;
        self
    }

    /// Passes over the training set (1 to [`MAX_EPOCHS`]).
    pub fn epochs(mut self, epochs: usize) -> Self {
        self.epochs = epochs;
        self
    }

    /// Objects per weight update (≥ 1; 1 is online back-propagation).
    pub fn batch_size(mut self, batch_size: usize) -> Self {
        self.batch_size = batch_size;
        self
    }

    /// The seed of the weight initialisation and the per-epoch shuffles.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// The tolerance of early stopping. Without [`early_stopping`](Self::early_stopping), as
    /// scikit-learn's `MLPClassifier` with `early_stopping=False`: training ends once the
    /// epoch's mean training loss has failed to fall below the best so far by more than `tol`
    /// for [`n_iter_no_change`](Self::n_iter_no_change) epochs in a row, and `0` (the default,
    /// Weka's and the paper's behaviour) trains every epoch. With it, an epoch improves when
    /// its validation accuracy beats the best so far by more than `tol` (0: by anything).
    pub fn tol(mut self, tol: f64) -> Self {
        self.tol = tol;
        self
    }

    /// Epochs without an improvement of more than `tol` before training stops (≥ 1).
    pub fn n_iter_no_change(mut self, n: usize) -> Self {
        self.n_iter_no_change = n;
        self
    }

    /// Early stopping on an inner validation share, as scikit-learn's `early_stopping=True`
    /// and Weka's `validationSetSize`: a stratified share
    /// [`validation_fraction`](Self::validation_fraction) of the training objects is held out
    /// of training, its accuracy is measured after every epoch, training ends once it has not
    /// improved (see [`tol`](Self::tol)) for [`n_iter_no_change`](Self::n_iter_no_change)
    /// epochs in a row, and the network of the best epoch is kept.
    pub fn early_stopping(mut self, on: bool) -> Self {
        self.early_stopping = on;
        self
    }

    /// The share of each class's training objects held out for early stopping's validation,
    /// in (0, 1) (scikit-learn's default 0.1).
    pub fn validation_fraction(mut self, share: f64) -> Self {
        self.validation_fraction = share;
        self
    }

    /// Validates the parameters.
    pub fn check(&self) -> Result<MlpValidParams, MlpError> {
        let bad = |name: &'static str, reason: String| MlpError::InvalidParameter { name, reason };
        let hidden: HiddenLayers = self.hidden.parse()?;
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(bad("learning_rate", format!("{} must be above 0", self.learning_rate)));
        }
        if !(self.momentum.is_finite() && (0.0..1.0).contains(&self.momentum)) {
            return Err(bad("momentum", format!("{} must be in [0, 1)", self.momentum)));
        }
        if !(1..=MAX_EPOCHS).contains(&self.epochs) {
            return Err(bad("epochs", format!("{} must be from 1 to {MAX_EPOCHS}", self.epochs)));
        }
        if self.batch_size == 0 {
            return Err(bad("batch_size", "must be at least 1".into()));
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(bad("tol", format!("{} must be 0 (off) or above", self.tol)));
        }
        if self.n_iter_no_change == 0 {
            return Err(bad("n_iter_no_change", "must be at least 1".into()));
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return Err(bad(
                "validation_fraction",
                format!("{} must be above 0 and below 1", self.validation_fraction),
            ));
        }
        Ok(MlpValidParams {
            hidden,
            activation: self.activation,
            optimizer: self.optimizer,
            learning_rate: self.learning_rate,
            momentum: self.momentum,
            epochs: self.epochs,
            batch_size: self.batch_size,
            seed: self.seed,
            tol: self.tol,
            n_iter_no_change: self.n_iter_no_change,
            early_stopping: self.early_stopping,
            validation_fraction: self.validation_fraction,
        })
    }
}

/// Checked hyper-parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpValidParams {
    hidden: HiddenLayers,
    activation: Activation,
    optimizer: Optimizer,
    learning_rate: f64,
    momentum: f64,
    epochs: usize,
    batch_size: usize,
    seed: u64,
    tol: f64,
    n_iter_no_change: usize,
    early_stopping: bool,
    validation_fraction: f64,
}

impl MlpValidParams {
    /// The hidden layers.
    pub fn hidden(&self) -> &HiddenLayers {
        &self.hidden
    }

    /// The hidden units' activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// The optimiser.
    pub fn optimizer(&self) -> Optimizer {
        self.optimizer
    }

    /// η.
    pub fn learning_rate(&self) -> f64 {
        self.learning_rate
    }

    /// μ (SGD only).
    pub fn momentum(&self) -> f64 {
        self.momentum
    }

    /// Passes over the training set.
    pub fn epochs(&self) -> usize {
        self.epochs
    }

    /// Objects per update.
    pub fn batch_size(&self) -> usize {
        self.batch_size
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The early-stopping tolerance (0: off).
    pub fn tol(&self) -> f64 {
        self.tol
    }

    /// Epochs without improvement before training stops (when `tol` > 0 or with early
    /// stopping).
    pub fn n_iter_no_change(&self) -> usize {
        self.n_iter_no_change
    }

    /// Whether training stops early on an inner validation share.
    pub fn early_stopping(&self) -> bool {
        self.early_stopping
    }

    /// The share of each class held out for validation (with early stopping).
    pub fn validation_fraction(&self) -> f64 {
        self.validation_fraction
    }
}

impl FromParams for MlpValidParams {
    fn specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::new(
                "hidden",
                ParamType::String,
                json!("a"),
                &format!(
                    "hidden layer sizes, comma-separated (\"60\", \"60,30\"); Weka's \
                     wildcards: a = (inputs + classes) / 2, i = inputs, o = classes, t = \
                     inputs + classes, and shares of the inputs such as 0.7i; the network may \
                     have at most {MAX_WEIGHTS} weights"
                ),
            ),
            ParamSpec::new(
                "activation",
                ParamType::String,
                json!("sigmoid"),
                "hidden units' activation (outputs are always sigmoid)",
            )
            .choices(&Activation::NAMES),
            ParamSpec::new(
                "optimizer",
                ParamType::String,
                json!("sgd"),
                "sgd: gradient descent with momentum (classic back-propagation); adam",
            )
            .choices(&Optimizer::NAMES),
            ParamSpec::new(
                "learning_rate",
                ParamType::Float,
                json!(0.3),
                "learning rate, > 0 (0.3 is Weka's for sgd; 0.001 is usual for adam); \
                 training that diverges (a non-finite loss, or a weight beyond ±1e100) \
                 stops with an error",
            )
            .range(Some(0.0), None),
            ParamSpec::new(
                "momentum",
                ParamType::Float,
                json!(0.2),
                "momentum of sgd, in [0, 1) (ignored by adam)",
            )
            .range(Some(0.0), Some(1.0)),
            ParamSpec::new(
                "epochs",
                ParamType::Int,
                json!(500),
                &format!("passes over the training rows, at most (at most {MAX_EPOCHS})"),
            )
            .range(Some(1.0), Some(MAX_EPOCHS as f64)),
            ParamSpec::new(
                "tol",
                ParamType::Float,
                json!(0.0),
                "early stopping's tolerance. Without early_stopping, as scikit-learn: stop once \
                 the epoch's mean training loss has not improved on the best by more than tol \
                 for n_iter_no_change epochs (0: off, every epoch runs, as Weka and the paper). \
                 With early_stopping: the validation accuracy must beat the best by more than \
                 tol (0: by anything)",
            )
            .range(Some(0.0), None),
            ParamSpec::new(
                "n_iter_no_change",
                ParamType::Int,
                json!(10),
                "epochs without improvement before training stops (when tol > 0 or with \
                 early_stopping)",
            )
            .range(Some(1.0), None),
            ParamSpec::new(
                "early_stopping",
                ParamType::Bool,
                json!(false),
                "hold out a stratified validation_fraction of the training rows, stop once \
                 their accuracy has not improved for n_iter_no_change epochs and keep the \
                 best epoch's network (scikit-learn's early_stopping, Weka's \
                 validationSetSize); off: the paper's protocol",
            ),
            ParamSpec::new(
                "validation_fraction",
                ParamType::Float,
                json!(0.1),
                "with early_stopping: the share of each class's training rows held out for \
                 validation, in (0, 1)",
            )
            .range(Some(0.0), Some(1.0)),
            ParamSpec::new(
                "batch_size",
                ParamType::Int,
                json!(1),
                "objects per weight update (1: online updates, as Weka; larger batches go \
                 through matrix products)",
            )
            .range(Some(1.0), None),
            ParamSpec::new(
                "seed",
                ParamType::Int,
                json!(0),
                "seed of the initial weights, the validation share and the per-epoch shuffles",
            )
            .range(Some(0.0), None),
        ]
    }

    fn from_params(p: &Params) -> Result<Self, StageError> {
        let params = MlpParams::new()
            .hidden(p.str("hidden")?)
            .activation(p.parse("activation")?)
            .optimizer(p.parse("optimizer")?)
            .learning_rate(p.f64("learning_rate")?)
            .momentum(p.f64("momentum")?)
            .epochs(p.usize("epochs")?)
            .batch_size(p.usize("batch_size")?)
            .tol(p.f64("tol")?)
            .n_iter_no_change(p.usize("n_iter_no_change")?)
            .early_stopping(p.bool("early_stopping")?)
            .validation_fraction(p.f64("validation_fraction")?)
            .seed(p.usize("seed")? as u64);
        Ok(params.check()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn network_sizes_are_counted_without_overflow_and_bounded() {
        assert_eq!(weight_count(&[2, 3, 2]), Some(3 * 3 + 4 * 2));
        assert_eq!(weight_count(&[usize::MAX, 2, 2]), None);
        assert!(check_network_size(&[240, 166, 14]).is_ok());
        let e = check_network_size(&[240, 1_000_000_000, 14]).expect_err("too big").to_string();
        assert!(e.contains("hidden") && e.contains("100000000"), "{e}");
    }

    #[test]
    fn hidden_layers_parse_with_wildcards() {
        let h: HiddenLayers = "60, 30".parse().expect("sizes");
        assert_eq!(h.resolve(10, 3), vec![60, 30]);
        let h: HiddenLayers = "a,i,o,t".parse().expect("wildcards");
        assert_eq!(h.resolve(120, 14), vec![67, 120, 14, 134]);
        assert_eq!(h.to_string(), "a,i,o,t");
        assert_eq!("a".parse::<HiddenLayers>().expect("a").resolve(1, 2), vec![1]);
        let h: HiddenLayers = "0.5i,0.7i".parse().expect("shares of the inputs");
        assert_eq!(h.resolve(240, 14), vec![120, 168]);
        assert_eq!(h.to_string(), "0.5i,0.7i");
        for bad in ["", "0", "3,,4", "x", "0i", "-0.7i", "-2", "1000000000"] {
            let e = bad.parse::<HiddenLayers>().expect_err(bad).to_string();
            assert!(e.contains("hidden"), "{e}");
        }
    }

    #[test]
    fn check_rejects_out_of_range_values() {
        assert!(MlpParams::new().check().is_ok());
        let e = |p: MlpParams| p.check().expect_err("invalid").to_string();
        assert!(e(MlpParams::new().learning_rate(0.0)).contains("learning_rate"));
        assert!(e(MlpParams::new().momentum(1.0)).contains("momentum"));
        assert!(e(MlpParams::new().epochs(0)).contains("epochs"));
        assert!(e(MlpParams::new().epochs(MAX_EPOCHS + 1)).contains("1000000"));
        assert!(MlpParams::new().epochs(MAX_EPOCHS).check().is_ok());
        assert!(e(MlpParams::new().batch_size(0)).contains("batch_size"));
        assert!("softmax".parse::<Activation>().is_err());
        assert_eq!("adam".parse::<Optimizer>().expect("adam"), Optimizer::Adam);
    }
}
