//! The pipeline engine: a chain of plugin stages over a re-readable source of batches.
//!
//! Table kinds are checked between stages before anything runs. A fitted stage learns from
//! the output of the stages before it (which are fitted first), read as a stream; the chain's
//! output is then one streaming pass through every stage. A stage's fitted state is kept as
//! bytes, so a saved pipeline can be restored without refitting.

use std::sync::Arc;
use std::time::Instant;

use dfr_plugin_sdk::{BatchReader, TableKind};
use serde::Serialize;
use serde_json::{Map, Value, json};

use crate::plugin_host::{HostError, PluginLibrary, StageInstance};

/// One stage of a chain: a plugin and the parameters it is given.
#[derive(Debug, Clone)]
pub struct StageSpec {
    /// The plugin.
    pub plugin: Arc<PluginLibrary>,
    /// Its parameters as given (checked and completed with defaults when instantiated).
    pub params: Map<String, Value>,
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

/// A chain of stages, instantiated and fitted.
#[derive(Debug)]
pub struct FittedChain {
    stages: Vec<StageInstance>,
    states: Vec<Vec<u8>>,
    records: Vec<StageRecord>,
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

/// Checks that each stage reads what the one before it writes, starting from `source`.
pub fn check_kinds(stages: &[StageSpec], source: TableKind) -> Result<(), PipelineError> {
    let mut previous = ("the dataset".to_string(), source);
    for (i, stage) in stages.iter().enumerate() {
        let meta = stage.plugin.metadata();
        if meta.input != previous.1 {
            return Err(PipelineError::KindMismatch {
                position: i + 1,
                name: meta.name.clone(),
                expected: meta.input,
                got: previous.1,
                previous: previous.0,
            });
        }
        previous = (format!("stage {} ('{}')", i + 1, meta.name), meta.output);
    }
    Ok(())
}

impl FittedChain {
    /// Instantiates every stage and fits the fitted ones, in order; `source` opens a fresh
    /// stream of the chain's input each time it is called.
    pub fn fit(
        stages: &[StageSpec],
        source: &dyn Fn() -> Result<BatchReader, String>,
    ) -> Result<FittedChain, PipelineError> {
        let mut chain = FittedChain { stages: Vec::new(), states: Vec::new(), records: Vec::new() };
        for spec in stages {
            let mut instance = spec.plugin.instantiate(&spec.params)?;
            let started = Instant::now();
            let state = if spec.plugin.metadata().fitted {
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
            chain.states.push(state);
            chain.stages.push(instance);
        }
        Ok(chain)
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
        let mut reader = source().map_err(PipelineError::Source)?;
        for stage in self.stages.iter_mut().take(stages) {
            reader = Box::new(stage.apply(reader)?);
        }
        Ok(reader)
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
