//! The stock MLP classifier (DESIGN.md 2.8): a feed-forward network trained by
//! back-propagation — sigmoid (or tanh, relu) hidden units, one sigmoid output per class,
//! one-hot targets, squared error, SGD with momentum (Weka's `MultilayerPerceptron`) or Adam.
//!
//! A *features* table in, a *predictions* table out: `object_id, label, split, predicted`, then
//! one score column per class (the sigmoid outputs, in [0, 1]) named by the class label, the
//! classes sorted. The network is fitted on the rows whose split is `train`; missing inputs are
//! imputed as 0 ("no change" for dFr features); inputs are otherwise used as given (the pipeline
//! normalises them).
//!
//! The crate is laid out like a linfa algorithm: [`hyperparams`] (the parameters and their
//! checks), [`algorithm`] (the network on ndarray matrices), [`metrics`] (evaluation), [`errors`],
//! and here the [`Stage`] glue and its JSON state ([`MlpState`]).

pub mod algorithm;
pub mod errors;
pub mod hyperparams;
pub mod metrics;
mod table;

use std::collections::BTreeSet;
use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    ArrayRef, Float64Array, RecordBatch, RecordBatchReader, StringArray,
};
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::{
    BatchReader, FromParams, Params, PluginMetadata, Stage, StageError, StageKind, TableKind,
    train_rows,
};
use ndarray::{Array1, Array2, Axis};
use serde::{Deserialize, Serialize};

pub use crate::algorithm::{Layer, Mlp, TrainingReport};
pub use crate::errors::MlpError;
pub use crate::hyperparams::{
    Activation, HiddenLayers, MAX_EPOCHS, MAX_WEIGHT_MAGNITUDE, MAX_WEIGHTS, MlpParams,
    MlpValidParams, Optimizer,
};
pub use crate::table::KEY_COLUMNS;

/// The predictions schema's metadata key holding the fitted network's layer sizes as a JSON
/// array `[inputs, hidden…, classes]` (docs/architecture.md, "Classifiers").
pub const LAYERS_METADATA: &str = "dfr.classifier.layers";

/// The version of the [`MlpState`] layout.
pub const STATE_FORMAT: u32 = 1;

/// The fitted state: the bytes `fit` returns and `load_state` takes, as JSON.
///
/// ```json
/// {
///   "format": 1,
///   "features": ["f0", "f1", "f2"],
///   "classes": ["down", "up"],
///   "layer_sizes": [3, 2, 2],
///   "activation": "sigmoid",
///   "output_activation": "sigmoid",
///   "layers": [
///     {"weights": [w00, w01, w10, w11, w20, w21], "biases": [b0, b1]},
///     {"weights": [...], "biases": [...]}
///   ],
///   "training": {"optimizer": "sgd", "learning_rate": 0.3, "momentum": 0.2, "epochs": 500,
///                "epochs_run": 500, "tol": 0.0, "early_stopping": false, "validation_fraction": null,
///                "best_epoch": null, "validation_accuracy": null, "batch_size": 1, "seed": 0,
///                "train_objects": 2, "final_loss": 0.12}
/// }
/// ```
///
/// - `features` are the input columns in order (an input to `apply` must have exactly these
///   after its key columns); `classes` the sorted class labels, one output each, in order.
/// - `layer_sizes` = [inputs, hidden…, classes]; `layers[k]` connects layer k (n = sizes[k]
///   units) to layer k + 1 (u = sizes[k + 1] units): `weights` is the n × u matrix in row-major
///   order, so `weights[i * u + j]` is the weight from unit i of layer k to unit j of layer
///   k + 1, and `biases[j]` is unit j's bias. Unit j's output is
///   f(biases[j] + Σ_i a_i · weights[i * u + j]) with f = `activation` on hidden layers and the
///   sigmoid on the output layer.
/// - `training` records how the network was trained (informational; not needed to predict).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MlpState {
    /// [`STATE_FORMAT`].
    pub format: u32,
    /// The input columns, in order.
    pub features: Vec<String>,
    /// The class labels, sorted; one output each.
    pub classes: Vec<String>,
    /// Units per layer: inputs, hidden…, outputs.
    pub layer_sizes: Vec<usize>,
    /// The hidden units' activation.
    pub activation: Activation,
    /// Always `"sigmoid"`.
    pub output_activation: String,
    /// The weights, input side first.
    pub layers: Vec<LayerState>,
    /// How it was trained.
    #[serde(default)]
    pub training: Option<TrainingInfo>,
}

/// One layer's weights (row-major, inputs × units) and biases (one per unit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayerState {
    /// Row-major inputs × units.
    pub weights: Vec<f64>,
    /// One per unit.
    pub biases: Vec<f64>,
}

/// The training run that produced a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// `sgd` or `adam`.
    pub optimizer: Optimizer,
    /// η.
    pub learning_rate: f64,
    /// μ.
    pub momentum: f64,
    /// Passes over the training set asked for.
    pub epochs: usize,
    /// Passes made (fewer than `epochs` when early stopping ended training).
    #[serde(default)]
    pub epochs_run: Option<usize>,
    /// The early-stopping tolerance (0: off, without `early_stopping`).
    #[serde(default)]
    pub tol: f64,
    /// Whether training stopped on an inner validation share.
    #[serde(default)]
    pub early_stopping: bool,
    /// With early stopping: the share of each class held out for validation.
    #[serde(default)]
    pub validation_fraction: Option<f64>,
    /// With early stopping: the epoch (1-based) whose network was kept, the best on validation.
    #[serde(default)]
    pub best_epoch: Option<usize>,
    /// With early stopping: the validation accuracy of that epoch.
    #[serde(default)]
    pub validation_accuracy: Option<f64>,
    /// Objects per update.
    pub batch_size: usize,
    /// The seed.
    pub seed: u64,
    /// Training objects.
    pub train_objects: usize,
    /// Mean ½Σ(y − t)² per object in the last epoch.
    pub final_loss: Option<f64>,
}

/// A fitted classifier: the network and the names of its inputs and outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedMlp {
    /// The input columns, in order.
    pub features: Vec<String>,
    /// The class labels, sorted.
    pub classes: Vec<String>,
    /// The network.
    pub net: Mlp,
}

impl FittedMlp {
    /// The state to save.
    pub fn to_state(&self, training: Option<TrainingInfo>) -> MlpState {
        MlpState {
            format: STATE_FORMAT,
            features: self.features.clone(),
            classes: self.classes.clone(),
            layer_sizes: self.net.layer_sizes(),
            activation: self.net.activation(),
            output_activation: "sigmoid".into(),
            layers: self
                .net
                .layers()
                .iter()
                .map(|l| LayerState {
                    weights: l.weights.iter().copied().collect(),
                    biases: l.biases.to_vec(),
                })
                .collect(),
            training,
        }
    }

    /// The classifier a state describes, after checking it is consistent.
    pub fn from_state(state: MlpState) -> Result<Self, MlpError> {
        let bad = |m: String| MlpError::BadState(m);
        if state.format != STATE_FORMAT {
            return Err(bad(format!(
                "state format {} (this plugin reads format {STATE_FORMAT})",
                state.format
            )));
        }
        if state.output_activation != "sigmoid" {
            return Err(bad(format!("output activation '{}'", state.output_activation)));
        }
        let sizes = &state.layer_sizes;
        if sizes.len() < 3 || state.layers.len() != sizes.len() - 1 {
            return Err(bad(format!(
                "{} layer sizes and {} layers of weights (need ≥ 3 sizes and one layer fewer)",
                sizes.len(),
                state.layers.len()
            )));
        }
        if sizes[0] != state.features.len() || sizes[sizes.len() - 1] != state.classes.len() {
            return Err(bad(format!(
                "layer sizes {sizes:?} do not fit {} features and {} classes",
                state.features.len(),
                state.classes.len()
            )));
        }
        // Sizes read from a file: bounded before any matrix is shaped from them.
        hyperparams::check_network_size(sizes).map_err(|e| bad(e.to_string()))?;
        if state.classes.len() < 2 || state.classes.windows(2).any(|w| w[0] >= w[1]) {
            return Err(bad("the classes must be ≥ 2 distinct labels, sorted".into()));
        }
        let layers = state
            .layers
            .into_iter()
            .zip(sizes.windows(2))
            .enumerate()
            .map(|(k, (l, w))| {
                if l.weights
                    .iter()
                    .chain(&l.biases)
                    .any(|v| v.is_nan() || v.abs() > MAX_WEIGHT_MAGNITUDE)
                {
                    return Err(bad(format!(
                        "layer {k} has a weight that is not finite or beyond \
                         ±{MAX_WEIGHT_MAGNITUDE:e} (a network that diverged in training)"
                    )));
                }
                let weights = Array2::from_shape_vec((w[0], w[1]), l.weights)
                    .map_err(|_| bad(format!("layer {k} needs {} × {} weights", w[0], w[1])))?;
                if l.biases.len() != w[1] {
                    return Err(bad(format!("layer {k} needs {} biases", w[1])));
                }
                Ok(Layer { weights, biases: Array1::from(l.biases) })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let net = Mlp::from_layers(state.activation, layers).map_err(|e| bad(e.to_string()))?;
        Ok(FittedMlp { features: state.features, classes: state.classes, net })
    }

    /// The predictions table's schema for an input with these key fields. Its metadata says
    /// the network's shape under [`LAYERS_METADATA`], so that a study reports the inputs and
    /// hidden units without reading the fitted state (which is the plugin's own).
    fn output_schema(&self, input: &Schema) -> SchemaRef {
        let mut fields: Vec<Field> =
            input.fields()[..KEY_COLUMNS.len()].iter().map(|f| f.as_ref().clone()).collect();
        fields.push(Field::new("predicted", DataType::Utf8, false));
        fields.extend(self.classes.iter().map(|c| Field::new(c, DataType::Float64, false)));
        let layers = serde_json::to_string(&self.net.layer_sizes()).unwrap_or_default();
        let metadata = std::collections::HashMap::from([(LAYERS_METADATA.to_string(), layers)]);
        Arc::new(Schema::new(fields).with_metadata(metadata))
    }

    /// Predictions for one batch of a features table.
    fn predict_batch(
        &self,
        schema: &SchemaRef,
        batch: &RecordBatch,
    ) -> Result<RecordBatch, MlpError> {
        let x = table::feature_matrix(batch, self.features.len())?;
        let scores = self.net.predict(x.view())?;
        let predicted: StringArray = scores
            .axis_iter(Axis(0))
            .map(|row| Some(self.classes[metrics::argmax(row)].as_str()))
            .collect();
        let mut columns: Vec<ArrayRef> = batch.columns()[..KEY_COLUMNS.len()].to_vec();
        columns.push(Arc::new(predicted));
        for column in scores.axis_iter(Axis(1)) {
            columns.push(Arc::new(Float64Array::from_iter_values(column.iter().copied())));
        }
        Ok(RecordBatch::try_new(schema.clone(), columns)?)
    }
}

/// The MLP stage.
#[derive(Debug)]
pub struct MlpStage {
    params: MlpValidParams,
    model: Option<Arc<FittedMlp>>,
}

impl MlpStage {
    /// A stage with these parameters, not fitted yet.
    pub fn with_params(params: MlpValidParams) -> Self {
        MlpStage { params, model: None }
    }

    /// The fitted classifier, if fitted or loaded.
    pub fn model(&self) -> Option<&FittedMlp> {
        self.model.as_deref()
    }
}

impl Stage for MlpStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "mlp".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Classifier,
            description: "multi-layer perceptron trained by back-propagation (sigmoid outputs, \
                          one per class, squared error; SGD with momentum or Adam)"
                .into(),
            input: TableKind::Features,
            output: TableKind::Predictions,
            fitted: true,
            parameters: MlpValidParams::specs(),
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok(MlpStage::with_params(params.read()?))
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let features = table::feature_names(&input.schema())?;
        let mut matrices = Vec::new();
        let mut labels: Vec<String> = Vec::new();
        for batch in input {
            let train = train_rows(&table::with_utf8_split(batch?)?)?;
            if train.num_rows() == 0 {
                continue;
            }
            let ids = table::text_column(&train, 0)?;
            let batch_labels = table::text_column(&train, 1)?;
            for (id, label) in ids.iter().zip(&batch_labels) {
                let label = label.ok_or_else(|| {
                    MlpError::MissingLabel(id.unwrap_or("(no object_id)").to_string())
                })?;
                labels.push(label.to_string());
            }
            matrices.push(table::feature_matrix(&train, features.len())?);
        }
        let classes: Vec<String> =
            labels.iter().cloned().collect::<BTreeSet<_>>().into_iter().collect();
        match classes.as_slice() {
            [] => return Err(MlpError::NoTrainRows.into()),
            [only] => return Err(MlpError::SingleClass(only.clone()).into()),
            _ => {}
        }
        if let Some(c) =
            classes.iter().find(|c| KEY_COLUMNS.contains(&c.as_str()) || *c == "predicted")
        {
            return Err(MlpError::ReservedClass(c.clone()).into());
        }
        let targets: Vec<usize> =
            labels.iter().map(|l| classes.binary_search(l).unwrap_or_default()).collect();
        let views: Vec<_> = matrices.iter().map(|m| m.view()).collect();
        let x =
            ndarray::concatenate(Axis(0), &views).map_err(|e| MlpError::Shape(e.to_string()))?;
        let (net, report) = Mlp::fit(&self.params, x.view(), &targets, classes.len())?;
        let p = &self.params;
        let training = TrainingInfo {
            optimizer: p.optimizer(),
            learning_rate: p.learning_rate(),
            momentum: p.momentum(),
            epochs: p.epochs(),
            epochs_run: Some(report.loss.len()),
            tol: p.tol(),
            early_stopping: p.early_stopping(),
            validation_fraction: p.early_stopping().then_some(p.validation_fraction()),
            best_epoch: report.best_epoch,
            validation_accuracy: report
                .best_epoch
                .and_then(|e| report.validation.get(e - 1))
                .copied(),
            batch_size: p.batch_size(),
            seed: p.seed(),
            train_objects: labels.len(),
            final_loss: Some(report.final_loss()).filter(|l| l.is_finite()),
        };
        let fitted = FittedMlp { features, classes, net };
        let bytes = serde_json::to_vec(&fitted.to_state(Some(training)))
            .map_err(|e| StageError::InvalidArgument(format!("cannot write the state: {e}")))?;
        // Keep the network exactly as the bytes read back: serde_json's default float parsing
        // can land an ulp away from the printed value, and a loaded model must predict bit for
        // bit what the fitted one does.
        self.load_state(&bytes)?;
        Ok(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let state: MlpState =
            serde_json::from_slice(state).map_err(|e| MlpError::BadState(e.to_string()))?;
        self.model = Some(Arc::new(FittedMlp::from_state(state)?));
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let model = self.model.clone().ok_or(MlpError::NotFitted)?;
        let in_schema = input.schema();
        let features = table::feature_names(&in_schema)?;
        dfr_plugin_sdk::classifier_table::check_same_features(
            &model.features,
            &features,
            "the MLP",
        )?;
        let schema = model.output_schema(&in_schema);
        Ok(Box::new(PredictionStream { input, model, schema }))
    }
}

/// Predictions, one output batch per input batch.
struct PredictionStream {
    input: BatchReader,
    model: Arc<FittedMlp>,
    schema: SchemaRef,
}

impl Iterator for PredictionStream {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = self.input.next()?;
        Some(batch.and_then(|b| {
            self.model
                .predict_batch(&self.schema, &b)
                .map_err(|e| ArrowError::ExternalError(Box::new(e)))
        }))
    }
}

impl RecordBatchReader for PredictionStream {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!(MlpStage);

#[cfg(test)]
mod stage_tests;
