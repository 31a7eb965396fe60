//! The pipeline engine: a chain of plugin stages over a re-readable source of batches.
//!
//! Table kinds are checked between stages before anything runs. A fitted stage learns from
//! the output of the stages before it (which are fitted first), read as a stream; the chain's
//! output is then one streaming pass through every stage. A stage's fitted state is kept as
//! bytes, so a saved pipeline can be restored without refitting.

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Instant;

use arrow::array::{RecordBatch, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use dfr_plugin_sdk::{BatchReader, TableKind};
use serde::Serialize;
use serde_json::{Map, Value, json};

use crate::plugin_host::{Discovery, HostError, IsolatedStage, PluginLibrary, StageInstance};
use crate::protocol::{ConcatFeatures, Pivot, PivotKind};
use dfr_core::panel::SensorMeta;

/// One stage of a chain: a plugin and the parameters it is given.
#[derive(Debug, Clone)]
pub struct StageSpec {
    /// The plugin.
    pub plugin: Arc<PluginLibrary>,
    /// Its parameters as given (checked and completed with defaults when instantiated).
    pub params: Map<String, Value>,
}

/// One step of a planned chain: a plugin stage, or a host-side pivot of a long table into one
/// feature row per object (inserted where a stage reads features).
#[derive(Debug, Clone)]
pub enum Step {
    /// A plugin stage.
    Plugin(StageSpec),
    /// A plugin stage run in a child process (`--isolate`): a crash there is an error naming
    /// the plugin, not the end of the host.
    Isolated(StageSpec),
    /// A pivot.
    Pivot(PivotKind),
    /// Branches over the same input, each ending in features, whose feature columns are joined
    /// side by side per object (`dfr+raw`: the dFr features beside the normalised readings).
    Concat(Vec<Vec<Step>>),
}

/// A step joining `branches` that each read a `source` table: every branch is planned as
/// [`plan`] does and, where it ends in a panel or trends, pivoted into features.
pub fn concat(branches: Vec<Vec<StageSpec>>, source: TableKind) -> Result<Step, PipelineError> {
    let mut planned = Vec::new();
    for stages in branches {
        let output = stages.last().map_or(source, |s| s.plugin.metadata().output);
        let mut steps = plan(stages, source)?;
        match output {
            TableKind::Panel => steps.push(Step::Pivot(PivotKind::Panel)),
            TableKind::Trends => steps.push(Step::Pivot(PivotKind::Trends)),
            TableKind::Features => {}
            TableKind::Predictions => {
                return Err(PipelineError::Source(
                    "a joined branch must end in features, not predictions".into(),
                ));
            }
        }
        planned.push(steps);
    }
    Ok(Step::Concat(planned))
}

/// The steps for `stages` over a source of `source` tables: each stage must read what the one
/// before it writes, except that a stage reading features may follow a panel or trends, which
/// are then pivoted into one feature row per object.
pub fn plan(stages: Vec<StageSpec>, source: TableKind) -> Result<Vec<Step>, PipelineError> {
    let mut steps = Vec::new();
    let mut previous = ("the dataset".to_string(), source);
    for (i, stage) in stages.into_iter().enumerate() {
        let meta = stage.plugin.metadata().clone();
        let pivot = match (meta.input, previous.1) {
            (a, b) if a == b => None,
            (TableKind::Features, TableKind::Panel) => Some(PivotKind::Panel),
            (TableKind::Features, TableKind::Trends) => Some(PivotKind::Trends),
            _ => {
                return Err(PipelineError::KindMismatch {
                    position: i + 1,
                    name: meta.name.clone(),
                    expected: meta.input,
                    got: previous.1,
                    previous: previous.0,
                });
            }
        };
        if let Some(kind) = pivot {
            steps.push(Step::Pivot(kind));
        }
        previous = (format!("stage {} ('{}')", i + 1, meta.name), meta.output);
        steps.push(Step::Plugin(stage));
    }
    Ok(steps)
}

/// The steps with every plugin stage that `isolate` picks run in a child process (branches of a
/// join too).
pub fn isolate(steps: Vec<Step>, isolate: &dyn Fn(&StageSpec) -> bool) -> Vec<Step> {
    steps
        .into_iter()
        .map(|step| match step {
            Step::Plugin(spec) if isolate(&spec) => Step::Isolated(spec),
            Step::Concat(branches) => {
                Step::Concat(branches.into_iter().map(|b| self::isolate(b, isolate)).collect())
            }
            other => other,
        })
        .collect()
}

/// What the catalog records of a stage that ran.
#[derive(Debug, Clone, Serialize)]
pub struct StageRecord {
    /// The plugin's name.
    pub name: String,
    /// Its version.
    pub version: String,
    /// Its file.
    pub path: String,
    /// The file's SHA-256.
    pub sha256: String,
    /// The resolved parameters.
    pub params: Map<String, Value>,
    /// Seconds spent fitting (0 for a stage that is not fitted).
    pub fit_seconds: f64,
    /// The fitted state's size in bytes.
    pub state_bytes: usize,
}

/// A step, instantiated.
#[derive(Debug)]
enum StepInstance {
    Plugin(StageInstance),
    Isolated(IsolatedStage),
    Pivot(PivotKind),
    Concat(Vec<FittedChain>),
}

/// A chain of steps, instantiated and fitted.
#[derive(Debug, Default)]
pub struct FittedChain {
    stages: Vec<StepInstance>,
    states: Vec<Vec<u8>>,
    records: Vec<StageRecord>,
}

/// An observer seen through a branch: the branch's stage indices follow the chain's.
struct Offset<'a> {
    inner: &'a mut dyn ChainObserver,
    offset: usize,
}

impl ChainObserver for Offset<'_> {
    fn stage_started(&mut self, index: usize, name: &str, fitting: bool) {
        self.inner.stage_started(self.offset + index, name, fitting);
    }
    fn stage_finished(&mut self, index: usize, name: &str, seconds: f64) {
        self.inner.stage_finished(self.offset + index, name, seconds);
    }
}

/// One stream of a fresh source through `stages`.
fn open_through(
    stages: &mut [StepInstance],
    source: &dyn Fn() -> Result<BatchReader, String>,
) -> Result<BatchReader, PipelineError> {
    let Some((last, before)) = stages.split_last_mut() else {
        return source().map_err(PipelineError::Source);
    };
    Ok(match last {
        StepInstance::Plugin(instance) => Box::new(instance.apply(open_through(before, source)?)?),
        StepInstance::Isolated(stage) => stage.apply(open_through(before, source)?)?,
        StepInstance::Pivot(kind) => Box::new(
            Pivot::new(*kind, open_through(before, source)?)
                .map_err(|e| PipelineError::Source(e.to_string()))?,
        ),
        StepInstance::Concat(branches) => {
            let mut outputs = Vec::new();
            for branch in branches {
                let upstream = std::cell::RefCell::new(Some(open_through(before, source)?));
                let once = || {
                    upstream.borrow_mut().take().ok_or_else(|| "the branch read twice".to_string())
                };
                outputs.push(branch.stream(&once)?);
            }
            Box::new(
                ConcatFeatures::new(outputs).map_err(|e| PipelineError::Source(e.to_string()))?,
            )
        }
    })
}

/// A stream that shows each of its batches to a tap as it passes.
struct Tapped {
    inner: BatchReader,
    tap: Box<dyn FnMut(&RecordBatch) + Send>,
}

impl Iterator for Tapped {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let item = self.inner.next()?;
        if let Ok(batch) = &item {
            (self.tap)(batch);
        }
        Some(item)
    }
}

impl RecordBatchReader for Tapped {
    fn schema(&self) -> SchemaRef {
        self.inner.schema()
    }
}

/// Why a chain cannot run.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// Stage `index` reads a kind that the stage before it does not write.
    #[error(
        "stage {position} ('{name}') reads {expected} tables, but {previous} gives it {got} tables"
    )]
    KindMismatch {
        /// 1-based position.
        position: usize,
        /// The stage's plugin name.
        name: String,
        /// What it reads.
        expected: TableKind,
        /// What it is given.
        got: TableKind,
        /// The stage or source before it.
        previous: String,
    },
    /// A plugin failed.
    #[error(transparent)]
    Host(#[from] HostError),
    /// The source could not be read.
    #[error("{0}")]
    Source(String),
}

/// Watches a chain being fitted (progress on a terminal, timings in the catalog).
pub trait ChainObserver {
    /// Plugin stage `index` (0-based among the chain's plugin stages) starts; `fitting` tells
    /// whether it learns from its input or is only instantiated.
    fn stage_started(&mut self, index: usize, name: &str, fitting: bool) {
        let _ = (index, name, fitting);
    }
    /// Plugin stage `index` is ready, after `seconds`.
    fn stage_finished(&mut self, index: usize, name: &str, seconds: f64) {
        let _ = (index, name, seconds);
    }
}

/// An observer that watches nothing.
#[derive(Debug, Default)]
pub struct Unobserved;

impl ChainObserver for Unobserved {}

impl FittedChain {
    /// Instantiates every step and fits the fitted stages, in order; `source` opens a fresh
    /// stream of the chain's input each time it is called.
    pub fn fit_steps(
        steps: &[Step],
        source: &dyn Fn() -> Result<BatchReader, String>,
    ) -> Result<FittedChain, PipelineError> {
        Self::fit_steps_observed(steps, source, &mut Unobserved)
    }

    /// [`FittedChain::fit_steps`], telling `observer` as each plugin stage starts and ends.
    pub fn fit_steps_observed(
        steps: &[Step],
        source: &dyn Fn() -> Result<BatchReader, String>,
        observer: &mut dyn ChainObserver,
    ) -> Result<FittedChain, PipelineError> {
        let mut chain = FittedChain::default();
        for step in steps {
            let spec = match step {
                Step::Pivot(kind) => {
                    chain.stages.push(StepInstance::Pivot(*kind));
                    chain.states.push(Vec::new());
                    continue;
                }
                Step::Concat(branches) => {
                    let mut fitted = Vec::new();
                    let mut records = Vec::new();
                    {
                        let offset = chain.records.len();
                        let cell = std::cell::RefCell::new(&mut chain);
                        let upstream =
                            || cell.borrow_mut().stream(source).map_err(|e| e.to_string());
                        for branch in branches {
                            let mut seen =
                                Offset { inner: observer, offset: offset + records.len() };
                            let sub =
                                FittedChain::fit_steps_observed(branch, &upstream, &mut seen)?;
                            records.extend(sub.records.iter().cloned());
                            fitted.push(sub);
                        }
                    }
                    chain.records.extend(records);
                    chain.stages.push(StepInstance::Concat(fitted));
                    chain.states.push(Vec::new());
                    continue;
                }
                Step::Isolated(spec) => {
                    let index = chain.records.len();
                    let meta = spec.plugin.metadata();
                    observer.stage_started(index, &meta.name, meta.fitted);
                    let mut stage = IsolatedStage::new(spec.plugin.clone(), &spec.params)?;
                    let started = Instant::now();
                    let state =
                        if meta.fitted { stage.fit(chain.stream(source)?)? } else { Vec::new() };
                    chain.records.push(StageRecord {
                        name: meta.name.clone(),
                        version: meta.version.clone(),
                        path: spec.plugin.path().display().to_string(),
                        sha256: spec.plugin.sha256().to_string(),
                        params: stage.params().clone(),
                        fit_seconds: started.elapsed().as_secs_f64(),
                        state_bytes: state.len(),
                    });
                    observer.stage_finished(index, &meta.name, started.elapsed().as_secs_f64());
                    chain.states.push(state);
                    chain.stages.push(StepInstance::Isolated(stage));
                    continue;
                }
                Step::Plugin(spec) => spec,
            };
            let index = chain.records.len();
            let fitting = spec.plugin.metadata().fitted;
            observer.stage_started(index, &spec.plugin.metadata().name, fitting);
            let mut instance = spec.plugin.instantiate(&spec.params)?;
            let started = Instant::now();
            let state = if fitting {
                let input = chain.stream(source)?;
                instance.fit(input)?
            } else {
                Vec::new()
            };
            let meta = spec.plugin.metadata();
            chain.records.push(StageRecord {
                name: meta.name.clone(),
                version: meta.version.clone(),
                path: spec.plugin.path().display().to_string(),
                sha256: spec.plugin.sha256().to_string(),
                params: instance.params().clone(),
                fit_seconds: started.elapsed().as_secs_f64(),
                state_bytes: state.len(),
            });
            observer.stage_finished(
                index,
                &spec.plugin.metadata().name,
                started.elapsed().as_secs_f64(),
            );
            chain.states.push(state);
            chain.stages.push(StepInstance::Plugin(instance));
        }
        Ok(chain)
    }

    /// Restores a saved model: every plugin found by name, given its parameters and state.
    /// A plugin whose file's checksum differs from the one the model recorded is used (its
    /// name and version match), with a warning naming it, both checksums and its file — once
    /// per plugin.
    pub fn restore(model: &SavedModel, plugins: &Discovery) -> Result<FittedChain, PipelineError> {
        Self::restore_steps(&model.steps, plugins, &mut HashSet::new())
    }

    fn restore_steps(
        steps: &[SavedStep],
        plugins: &Discovery,
        checked: &mut HashSet<String>,
    ) -> Result<FittedChain, PipelineError> {
        let mut chain = FittedChain::default();
        for step in steps {
            match step {
                SavedStep::Pivot { pivot } => {
                    let kind = if pivot == "trends" { PivotKind::Trends } else { PivotKind::Panel };
                    chain.stages.push(StepInstance::Pivot(kind));
                    chain.states.push(Vec::new());
                }
                SavedStep::Concat { concat } => {
                    let branches = concat
                        .iter()
                        .map(|b| Self::restore_steps(b, plugins, checked))
                        .collect::<Result<Vec<_>, _>>()?;
                    chain.stages.push(StepInstance::Concat(branches));
                    chain.states.push(Vec::new());
                }
                SavedStep::Plugin { plugin, version, sha256, params, state } => {
                    let library = plugins.get(plugin)?;
                    if library.sha256() != sha256 && checked.insert(plugin.clone()) {
                        let prefix = |s: &str| s.chars().take(12).collect::<String>();
                        tracing::warn!(
                            "plugin '{plugin}' differs from the one the model was made with: its \
                             file {} has sha256 {}…, the model recorded {}… (same name and \
                             version; predictions may differ from the model's)",
                            library.path().display(),
                            prefix(library.sha256()),
                            prefix(sha256)
                        );
                    }
                    let found = &library.metadata().version;
                    if found != version {
                        return Err(PipelineError::Source(format!(
                            "the model was made with plugin '{plugin}' version {version}, but \
                             version {found} is installed ({})",
                            library.path().display()
                        )));
                    }
                    let mut instance = library.instantiate(params)?;
                    let bytes = hex::decode(state).map_err(|e| {
                        PipelineError::Source(format!(
                            "the model's state for '{plugin}' is corrupt: {e}"
                        ))
                    })?;
                    if !bytes.is_empty() {
                        instance.load_state(&bytes)?;
                    }
                    chain.states.push(bytes);
                    chain.stages.push(StepInstance::Plugin(instance));
                }
            }
        }
        Ok(chain)
    }

    /// The fitted chain as a model to save, with the schema of the data it was fitted on.
    pub fn to_model(&self, dataset: &str, description: Value, schema: ModelSchema) -> SavedModel {
        SavedModel {
            format: MODEL_FORMAT.to_string(),
            dataset: dataset.to_string(),
            description,
            schema: Some(schema),
            steps: self.saved_steps(),
        }
    }

    fn saved_steps(&self) -> Vec<SavedStep> {
        self.stages
            .iter()
            .zip(&self.states)
            .map(|(stage, state)| match stage {
                StepInstance::Pivot(kind) => SavedStep::Pivot {
                    pivot: match kind {
                        PivotKind::Panel => "panel".into(),
                        PivotKind::Trends => "trends".into(),
                    },
                },
                StepInstance::Concat(branches) => {
                    SavedStep::Concat { concat: branches.iter().map(Self::saved_steps).collect() }
                }
                StepInstance::Plugin(instance) => SavedStep::Plugin {
                    plugin: instance.library().metadata().name.clone(),
                    version: instance.library().metadata().version.clone(),
                    sha256: instance.library().sha256().to_string(),
                    params: instance.params().clone(),
                    state: hex::encode(state),
                },
                // Isolation is how a stage runs, not what it is: a saved model restores it
                // in-process.
                StepInstance::Isolated(stage) => SavedStep::Plugin {
                    plugin: stage.library().metadata().name.clone(),
                    version: stage.library().metadata().version.clone(),
                    sha256: stage.library().sha256().to_string(),
                    params: stage.params().clone(),
                    state: hex::encode(state),
                },
            })
            .collect()
    }

    /// One streaming pass of a fresh source through every stage fitted so far.
    pub fn stream(
        &mut self,
        source: &dyn Fn() -> Result<BatchReader, String>,
    ) -> Result<BatchReader, PipelineError> {
        self.stream_through(self.stages.len(), source)
    }

    /// One streaming pass of a fresh source through the first `stages` stages.
    pub fn stream_through(
        &mut self,
        stages: usize,
        source: &dyn Fn() -> Result<BatchReader, String>,
    ) -> Result<BatchReader, PipelineError> {
        let stages = stages.min(self.stages.len());
        open_through(&mut self.stages[..stages], source)
    }

    /// One streaming pass of a fresh source through every stage, showing `tap` each batch that
    /// stage `after` (0-based) hands to the next: what flows between two stages is seen without
    /// a second pass (`dfr mine` counts the normalised panel this way as it mines it).
    pub fn stream_tapped(
        &mut self,
        after: usize,
        tap: Box<dyn FnMut(&RecordBatch) + Send>,
        source: &dyn Fn() -> Result<BatchReader, String>,
    ) -> Result<BatchReader, PipelineError> {
        let split = (after + 1).min(self.stages.len());
        let (head, tail) = self.stages.split_at_mut(split);
        let tapped: BatchReader = Box::new(Tapped { inner: open_through(head, source)?, tap });
        let upstream = std::cell::RefCell::new(Some(tapped));
        let once = || {
            upstream.borrow_mut().take().ok_or_else(|| "the tapped stream read twice".to_string())
        };
        open_through(tail, &once)
    }

    /// What ran, for the catalog.
    pub fn records(&self) -> &[StageRecord] {
        &self.records
    }

    /// The fitted states, one per stage (empty for stages that are not fitted).
    pub fn states(&self) -> &[Vec<u8>] {
        &self.states
    }

    /// The records as JSON: `[{name, version, path, sha256}]` and `{stage: params}`.
    pub fn catalog_json(&self) -> (Value, Value) {
        let plugins = self
            .records
            .iter()
            .map(|r| json!({"name": r.name, "version": r.version, "path": r.path, "sha256": r.sha256}))
            .collect();
        let params =
            self.records.iter().map(|r| json!({"stage": r.name, "params": r.params})).collect();
        (Value::Array(plugins), Value::Array(params))
    }
}

/// The format tag of a saved model file.
pub const MODEL_FORMAT: &str = "dfr-model-1";

/// A fitted chain saved to a file (JSON): what it was trained on, and each step with the
/// plugin's name, version and checksum, the resolved parameters and the fitted state (hex).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct SavedModel {
    /// [`MODEL_FORMAT`].
    pub format: String,
    /// The dataset it was trained on.
    pub dataset: String,
    /// What the model is (feature set, seed, metrics on its test split).
    pub description: Value,
    /// The sensors it was fitted on. `None` in a model saved before dfr recorded them: such a
    /// model cannot tell whether new recordings encode their sensors as it learnt them, and
    /// [`SavedModel::schema`] refuses it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schema: Option<ModelSchema>,
    /// The steps, in order.
    pub steps: Vec<SavedStep>,
}

impl SavedModel {
    /// The schema of the data the model was fitted on; refused for a model saved without one
    /// (by a dfr before the schema was recorded), since recordings could then be encoded
    /// otherwise than the model learnt (a discrete sensor's states numbered in another order)
    /// and classified wrong without a word.
    ///
    /// Its T is read from a file, so it is bounded here before anything is sized by it: 0
    /// (every reading) or 2 to [`MAX_TIMEPOINTS`](dfr_core::resample::MAX_TIMEPOINTS).
    pub fn schema(&self) -> Result<&ModelSchema, PipelineError> {
        let schema = self.schema.as_ref().ok_or_else(|| {
            PipelineError::Source(format!(
                "the model (trained on '{}') was saved without the schema of its sensors, by an \
                 older dfr; train it again with `dfr train {} --model FILE` to use it",
                self.dataset, self.dataset
            ))
        })?;
        let t = schema.timepoints;
        let limit = dfr_core::resample::MAX_TIMEPOINTS;
        if t != 0 && !usize::try_from(t).is_ok_and(|t| (2..=limit).contains(&t)) {
            return Err(PipelineError::Source(format!(
                "the model's schema has timepoints {t}; a model's T is 0 (every reading) or 2 \
                 to {limit}: the file is damaged or was edited"
            )));
        }
        Ok(schema)
    }
}

/// What a model's input must be: the training data's sensors and the time points per object.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct ModelSchema {
    /// The sensors in column order: name, kind, and a discrete sensor's states in their
    /// declared order (the order its encoding uses).
    pub sensors: Vec<SensorMeta>,
    /// T, the points each object is resampled to (0: every reading kept).
    pub timepoints: i64,
}

/// One saved step.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum SavedStep {
    /// A plugin stage with its state.
    Plugin {
        /// The plugin's name.
        plugin: String,
        /// Its version.
        version: String,
        /// The file's checksum when the model was made.
        sha256: String,
        /// The resolved parameters.
        params: Map<String, Value>,
        /// The fitted state, hex-encoded (empty for stages that are not fitted).
        state: String,
    },
    /// A host-side pivot (`panel` or `trends`).
    Pivot {
        /// Which table it pivots.
        pivot: String,
    },
    /// Branches whose features are joined side by side.
    Concat {
        /// Each branch's steps.
        concat: Vec<Vec<SavedStep>>,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_keeps_its_schema_and_an_older_one_without_it_is_refused_by_name() {
        let schema = ModelSchema {
            sensors: vec![
                SensorMeta::continuous("lift_m"),
                SensorMeta::discrete("gripper", ["open", "closed"]),
            ],
            timepoints: 10,
        };
        let model = FittedChain::default().to_model("mira", json!({}), schema.clone());
        let text = serde_json::to_string(&model).expect("serialises");
        assert!(
            text.contains(r#"{"name":"gripper","kind":"discrete","states":["open","closed"]}"#),
            "{text}"
        );
        let back: SavedModel = serde_json::from_str(&text).expect("reads back");
        assert_eq!(back.schema().expect("has one"), &schema);

        let older = r#"{"format": "dfr-model-1", "dataset": "mira", "description": {},
                        "steps": [{"pivot": "panel"}]}"#;
        let older: SavedModel = serde_json::from_str(older).expect("an older model still reads");
        let e = older.schema().expect_err("no schema").to_string();
        assert!(e.contains("without the schema") && e.contains("dfr train mira"), "{e}");

        for t in [1, -10, 1_000_000_000_000] {
            let mut edited = back.clone();
            edited.schema.as_mut().expect("has one").timepoints = t;
            let e = edited.schema().expect_err("out of range").to_string();
            assert!(e.contains(&format!("timepoints {t}")), "{e}");
        }
    }
}
