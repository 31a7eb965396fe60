//! The MiniRocket transform as a dfr stage (issue #16): a *panel* in (`object_id, label, split,
//! t, <sensor…>`), a *features* table out (`object_id, label, split`, then one PPV feature per
//! kernel/dilation/bias, about `num_features` of them, named `k<kernel>|d<dilation>|<i>`).
//!
//! `fit` learns the dilations, the channel combinations and the biases from the objects whose
//! split is `train`; `apply` transforms every object, in parallel over objects. Each object's
//! series is prepared the same way in both:
//!
//! 1. **Missing readings** (null or non-finite) of a channel are filled by linear interpolation
//!    between the nearest present readings of that channel (the nearest one before the first and
//!    after the last); a channel with no reading at all is 0.
//! 2. **Resampling**: every object is resampled by the SDK's resampler in `interpolate` mode
//!    (linear interpolation at the positions `linspace(0, n − 1, L)`) to the common length L: the `length` parameter, or else the
//!    longest training object's number of readings (fixed at fit and kept in the state). An
//!    object of L readings is used as is. L must be at least 9, the kernels' length.
//! 3. Sensors must be numbers: a discrete (text) sensor is refused — put the normaliser, which
//!    encodes discrete sensors, before this stage.
//!
//! The fitted state is JSON ([`MiniRocketState`]). The crate is laid out as the other stock
//! plugins: [`hyperparams`], [`algorithm`] (the transform on plain arrays), [`errors`], and here
//! the Stage glue.

pub mod algorithm;
pub mod errors;
pub mod hyperparams;

use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::panel::{RecordedObject, SensorKind, Series};
use dfr_plugin_sdk::resample::{ResampleMode, Resampler};
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, FeaturesBuilder, Keys, PanelObjects, ParamSpec, ParamType, Params, PluginMetadata,
    Stage, StageError, StageKind, TableKind,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use crate::algorithm::{KERNEL_LENGTH, MiniRocket, NUM_KERNELS};
pub use crate::errors::MiniRocketError;
pub use crate::hyperparams::{MiniRocketParams, MiniRocketValidParams};

/// The version of the [`MiniRocketState`] layout.
pub const STATE_FORMAT: u32 = 1;

/// Objects transformed together (in parallel) into one output batch.
const OBJECTS_PER_BATCH: usize = 1024;

/// The fitted state: the bytes `fit` returns and `load_state` takes, as JSON.
///
/// ```json
/// {"format": 1, "sensors": ["dim_0", "dim_1"],
///  "model": {"length": 100, "channels": 2, "dilations": [1, 2, …],
///            "features_per_dilation": [34, 19, …], "channel_counts": [1, 2, …],
///            "channel_indices": [0, 1, 0, …], "biases": [0.12, …]}}
/// ```
///
/// `model` is an [`algorithm::MiniRocket`] (its documentation says how combinations and
/// features are ordered); `sensors` are the panel's sensor columns in order, which an input to
/// `apply` must have.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MiniRocketState {
    /// [`STATE_FORMAT`].
    pub format: u32,
    /// The sensor columns, in order.
    pub sensors: Vec<String>,
    /// The transform.
    pub model: MiniRocket,
}

/// The MiniRocket stage.
#[derive(Debug)]
pub struct MiniRocketStage {
    params: MiniRocketValidParams,
    fitted: Option<Arc<Fitted>>,
}

#[derive(Debug)]
struct Fitted {
    sensors: Vec<String>,
    model: MiniRocket,
    names: Vec<String>,
    resampler: Resampler,
}

impl MiniRocketStage {
    /// A stage with these parameters, not fitted.
    pub fn with_params(params: MiniRocketValidParams) -> Self {
        MiniRocketStage { params, fitted: None }
    }

    /// The fitted transform, once fitted or loaded.
    pub fn model(&self) -> Option<&MiniRocket> {
        self.fitted.as_ref().map(|f| &f.model)
    }
}

/// The panel's objects and its sensor names, or why MiniRocket cannot read it (a discrete
/// sensor).
fn panel_objects(input: BatchReader) -> Result<(PanelObjects, Vec<String>), StageError> {
    let objects = PanelObjects::new(input)?;
    if let Some(s) = objects.sensors().iter().find(|s| !matches!(s.kind, SensorKind::Continuous)) {
        return Err(MiniRocketError::DiscreteSensor(s.name.clone()).into());
    }
    let names = objects.sensors().iter().map(|s| s.name.clone()).collect();
    Ok((objects, names))
}

/// The series MiniRocket reads from an object: each channel's missing readings filled
/// ([`algorithm::fill_missing`]), the object resampled to the resampler's length by the SDK's
/// linear interpolation unless it has that length already, channel-major `f32`.
fn prepare(mut object: RecordedObject, resampler: &Resampler) -> Result<Vec<f32>, StageError> {
    for series in &mut object.series {
        match series {
            Series::Continuous(values) => algorithm::fill_missing(values),
            Series::Discrete(_) => {
                return Err(MiniRocketError::Input(format!(
                    "object '{}' has a discrete sensor; MiniRocket reads numbers only",
                    object.id
                ))
                .into());
            }
        }
    }
    let length = resampler.timepoints();
    let object = if object.len() == length { object } else { resampler.resample(&object)? };
    let mut out = Vec::with_capacity(object.series.len() * length);
    for series in &object.series {
        if let Series::Continuous(values) = series {
            out.extend(values.iter().map(|&v| v as f32));
        }
    }
    Ok(out)
}

fn resampler(length: usize) -> Result<Resampler, StageError> {
    Resampler::new(length, ResampleMode::Interpolate)
}

fn count(params: &Params, name: &'static str) -> Result<usize, MiniRocketError> {
    let v = params
        .i64(name)
        .map_err(|e| MiniRocketError::InvalidParameter { name, reason: e.to_string() })?;
    usize::try_from(v).map_err(|_| MiniRocketError::InvalidParameter {
        name,
        reason: format!("{v} must not be negative"),
    })
}

impl Stage for MiniRocketStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "minirocket".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Transform,
            description: "MiniRocket (Dempster et al., KDD 2021), multivariate: 84 fixed kernels \
                          of length 9, dilations, biases from quantiles of the training \
                          convolutions, proportion-of-positive-values features"
                .into(),
            input: TableKind::Panel,
            output: TableKind::Features,
            fitted: true,
            parameters: vec![
                ParamSpec::new(
                    "num_features",
                    ParamType::Int,
                    json!(10_000),
                    "features asked for, rounded down to a multiple of 84 (10 000 → 9 996, \
                     the paper's default)",
                )
                .range(Some(NUM_KERNELS as f64), Some(hyperparams::MAX_FEATURES as f64)),
                ParamSpec::new(
                    "max_dilations_per_kernel",
                    ParamType::Int,
                    json!(32),
                    "the most dilations per kernel (32 in the paper)",
                )
                .range(Some(1.0), None),
                ParamSpec::new(
                    "length",
                    ParamType::Int,
                    json!(0),
                    "readings every object is resampled to by linear interpolation (0: the \
                     longest training object's; otherwise at least 9)",
                )
                .range(Some(0.0), Some(hyperparams::MAX_LENGTH as f64)),
                ParamSpec::new(
                    "seed",
                    ParamType::Int,
                    json!(0),
                    "seed of the channel combinations and of the examples the biases come from",
                )
                .range(Some(0.0), None),
            ],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let p = MiniRocketParams::new()
            .num_features(count(&params, "num_features")?)
            .max_dilations_per_kernel(count(&params, "max_dilations_per_kernel")?)
            .length(count(&params, "length")?)
            .seed(count(&params, "seed")? as u64)
            .check()?;
        Ok(MiniRocketStage::with_params(p))
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let (objects, sensors) = panel_objects(input)?;
        let mut train = Vec::new();
        let mut seen = 0;
        for object in objects {
            let object = object?;
            seen += 1;
            if object.split == Some(dfr_plugin_sdk::panel::Split::Train) && !object.is_empty() {
                train.push(object);
            }
        }
        if train.is_empty() {
            return Err(MiniRocketError::NoTrainObjects(seen).into());
        }
        let length = match self.params.length() {
            Some(length) => length,
            None => train.iter().map(RecordedObject::len).max().unwrap_or(0),
        };
        if length < KERNEL_LENGTH {
            return Err(MiniRocketError::TooShort(length).into());
        }
        let resampler = resampler(length)?;
        let series: Vec<Vec<f32>> =
            train.into_par_iter().map(|o| prepare(o, &resampler)).collect::<Result<_, _>>()?;
        let model = MiniRocket::fit(&self.params, &series, sensors.len(), length)?;
        let state = MiniRocketState { format: STATE_FORMAT, sensors, model };
        let bytes = serde_json::to_vec(&state)
            .map_err(|e| StageError::InvalidArgument(format!("cannot write the state: {e}")))?;
        // Transform with the model as the bytes describe it, so that a loaded state gives
        // exactly this stage's output.
        self.load_state(&bytes)?;
        Ok(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let state: MiniRocketState = serde_json::from_slice(state)
            .map_err(|e| MiniRocketError::InvalidState(e.to_string()))?;
        if state.format != STATE_FORMAT {
            return Err(MiniRocketError::InvalidState(format!(
                "state format {} (this plugin reads format {STATE_FORMAT})",
                state.format
            ))
            .into());
        }
        state.model.validate().map_err(MiniRocketError::InvalidState)?;
        if state.sensors.len() != state.model.channels {
            return Err(MiniRocketError::InvalidState(format!(
                "{} sensors for a model of {} channels",
                state.sensors.len(),
                state.model.channels
            ))
            .into());
        }
        let names = state.model.feature_names();
        let resampler = resampler(state.model.length)?;
        self.fitted =
            Some(Arc::new(Fitted { sensors: state.sensors, model: state.model, names, resampler }));
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let fitted = self.fitted.clone().ok_or_else(|| {
            StageError::InvalidArgument(
                "MiniRocket must be fitted (or its state loaded) before apply".into(),
            )
        })?;
        let (objects, sensors) = panel_objects(input)?;
        if sensors != fitted.sensors {
            return Err(MiniRocketError::Mismatch(format!(
                "the input's sensors ({}) are not those MiniRocket was fitted on ({})",
                sensors.join(", "),
                fitted.sensors.join(", ")
            ))
            .into());
        }
        let builder = FeaturesBuilder::new(&fitted.names);
        Ok(Box::new(Transformed { objects, fitted, builder, failed: false }))
    }
}

/// The output stream: up to [`OBJECTS_PER_BATCH`] objects at a time, transformed in parallel.
struct Transformed {
    objects: PanelObjects,
    fitted: Arc<Fitted>,
    builder: FeaturesBuilder,
    failed: bool,
}

impl Transformed {
    /// The next batch, or `None` at the end of the input.
    fn next_batch(&mut self) -> Result<Option<RecordBatch>, StageError> {
        let objects: Vec<RecordedObject> =
            self.objects.by_ref().take(OBJECTS_PER_BATCH).collect::<Result<_, _>>()?;
        if objects.is_empty() {
            return Ok(None);
        }
        let fitted = &self.fitted;
        let features: Vec<Vec<Option<f64>>> = objects
            .par_iter()
            .map(|o| {
                let x = prepare(o.clone(), &fitted.resampler)?;
                Ok(fitted.model.transform_one(&x).into_iter().map(Some).collect())
            })
            .collect::<Result<_, StageError>>()?;
        for (o, f) in objects.iter().zip(&features) {
            let split = o.split.map(|s| s.as_str());
            self.builder.row(Keys { id: &o.id, label: &o.label, split }, f)?;
        }
        Ok(Some(self.builder.finish()?))
    }
}

impl Iterator for Transformed {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let result = match self.next_batch() {
            Ok(None) => return None,
            Ok(Some(batch)) => Ok(batch),
            Err(StageError::Arrow(e)) => Err(e),
            Err(e) => Err(ArrowError::ExternalError(Box::new(e))),
        };
        self.failed = result.is_err();
        Some(result)
    }
}

impl RecordBatchReader for Transformed {
    fn schema(&self) -> SchemaRef {
        self.builder.schema()
    }
}

dfr_plugin_sdk::export_plugin!(MiniRocketStage);
