//! Pipeline files: a dataset and a chain of stages, by plugin name with their parameters, in
//! TOML (`dfr run PIPELINE.toml`; the format is documented in `docs/pipelines.md`).
//!
//! Parsing keeps the span of every key and value (`toml::Spanned`), so that every error, from
//! a TOML syntax error to a parameter a plugin refuses or a stage that cannot read what the one
//! before it writes, names the file and the line to fix. [`PipelineFile::resolve`] validates the
//! whole pipeline — each stage found, instantiated with its parameters, and the chain planned —
//! before anything runs, so that a pipeline that fails validation writes nothing.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use dfr_plugin_sdk::TableKind;
use serde::Deserialize;
use serde_json::{Map, Value, json};
use toml::Spanned;

use crate::pipeline::{PipelineError, StageSpec, Step, plan};
use crate::plugin_host::{Discovery, HostError, PluginLibrary};
use crate::protocol::stratified_split;
use dfr_core::Location;
use dfr_core::panel::Split;

/// The test share of a stratified split when `[split]` does not give one (the paper's 25 %).
pub const DEFAULT_TEST_SHARE: f64 = 0.25;

/// Why a pipeline file cannot run; every variant but [`PipelineFileError::Read`] names the
/// file and line.
#[derive(Debug, thiserror::Error)]
pub enum PipelineFileError {
    /// The file could not be read.
    #[error("cannot read pipeline {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML, or a key has a value of the wrong type.
    #[error("{location}: invalid pipeline (column {column}): {message}")]
    Toml {
        /// Where.
        location: Location,
        /// The 1-based column.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A key of the pipeline itself (not a stage parameter) has a value out of its range, or is
    /// missing.
    #[error("{location}: {message}")]
    Invalid {
        /// Where.
        location: Location,
        /// What is wrong.
        message: String,
    },
    /// A stage has no `plugin` key.
    #[error("{location}: stage {position} has no `plugin` key naming the plugin it runs")]
    MissingPlugin {
        /// The stage's `[[stage]]` line.
        location: Location,
        /// Its 1-based position.
        position: usize,
    },
    /// No plugin of this name was found on the search path.
    #[error("{location}: stage {position}: no plugin named '{name}' (plugins: {known})")]
    UnknownPlugin {
        /// The line of the stage's `plugin` key.
        location: Location,
        /// The stage's 1-based position.
        position: usize,
        /// The name asked for.
        name: String,
        /// The names found, comma-separated.
        known: String,
    },
    /// The plugin refused the stage's parameters: an unknown name, a wrong type, a value out of
    /// range, or a value the plugin itself cannot use.
    #[error("{location}: stage {position}: {message}")]
    Parameter {
        /// The parameter's line (or the stage's, when no one parameter is to blame).
        location: Location,
        /// The stage's 1-based position.
        position: usize,
        /// The parameter, when one is to blame.
        parameter: Option<String>,
        /// The host's or the plugin's message.
        message: String,
    },
    /// A stage reads a table kind the stage before it does not write.
    #[error("{location}: {source}")]
    KindMismatch {
        /// The stage's `[[stage]]` line.
        location: Location,
        /// The planner's error, naming both stages and kinds (boxed: it is large).
        #[source]
        source: Box<PipelineError>,
    },
    /// A stage's plugin failed while being checked, for a reason other than its parameters.
    #[error("{location}: stage {position}: {source}")]
    Plugin {
        /// The stage's `[[stage]]` line.
        location: Location,
        /// The stage's 1-based position.
        position: usize,
        /// The host's error (boxed: it is large).
        #[source]
        source: Box<HostError>,
    },
}

impl PipelineFileError {
    /// The 1-based line the error points at, if any.
    pub fn line(&self) -> Option<u64> {
        match self {
            PipelineFileError::Read { .. } => None,
            PipelineFileError::Toml { location, .. }
            | PipelineFileError::Invalid { location, .. }
            | PipelineFileError::MissingPlugin { location, .. }
            | PipelineFileError::UnknownPlugin { location, .. }
            | PipelineFileError::Parameter { location, .. }
            | PipelineFileError::KindMismatch { location, .. }
            | PipelineFileError::Plugin { location, .. } => location.line,
        }
    }
}

/// How the objects are split into `train` and `test` before the chain runs; fitted stages
/// (normaliser, filter selection, PCA, MLP) learn from the `train` rows only, and a classifier's
/// predictions are scored on the `test` rows.
#[derive(Debug, Clone, PartialEq)]
pub enum SplitSpec {
    /// No `[split]` table: every object is `train`, so fitted stages learn from all of them and
    /// there is nothing to score.
    AllTrain,
    /// `method = "dataset"`: the `split` column as the dataset was imported (a UEA or ARFF
    /// file's TRAIN/TEST); objects without one are neither fitted on nor scored.
    Dataset,
    /// `method = "stratified"` (the default of a `[split]` table): a seeded stratified random
    /// split, [`stratified_split`].
    Stratified {
        /// The share of each class held out for testing, in (0, 1).
        test_share: f64,
        /// The split's seed.
        seed: u64,
    },
}

impl SplitSpec {
    /// The split as JSON, for run records.
    pub fn to_json(&self) -> Value {
        match self {
            SplitSpec::AllTrain => json!({"method": "none"}),
            SplitSpec::Dataset => json!({"method": "dataset"}),
            SplitSpec::Stratified { test_share, seed } => {
                json!({"method": "stratified", "test_share": test_share, "seed": seed})
            }
        }
    }
}

/// One parameter as the file gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamEntry {
    /// Its name.
    pub name: String,
    /// Its value, as JSON (what the plugin ABI takes).
    pub value: Value,
    /// The 1-based line of its key (of the top-level `seed` for a seed filled in from there).
    pub line: u64,
}

/// One `[[stage]]` as the file gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct StageEntry {
    /// The plugin's name.
    pub plugin: String,
    /// The 1-based line of its `[[stage]]` header.
    pub line: u64,
    /// The 1-based line of its `plugin` key.
    pub plugin_line: u64,
    /// Its parameters, in file order.
    pub params: Vec<ParamEntry>,
    /// Run it in a child process (`isolate = true`), so that a crash is an error naming it.
    pub isolate: bool,
}

/// A parsed pipeline file: syntactically valid, with every pipeline-level key checked; its
/// stages are checked against the plugins by [`PipelineFile::resolve`].
#[derive(Debug, Clone)]
pub struct PipelineFile {
    path: PathBuf,
    text: String,
    dataset: String,
    dataset_line: u64,
    description: Option<String>,
    seed: Option<u64>,
    seed_line: u64,
    split: SplitSpec,
    split_line: u64,
    stages: Vec<StageEntry>,
}

/// One stage, found and checked: its plugin, the parameters it runs with (defaults filled in)
/// and where the file declares it.
#[derive(Debug, Clone)]
pub struct ResolvedStage {
    /// The plugin.
    pub plugin: Arc<PluginLibrary>,
    /// The resolved parameters.
    pub params: Map<String, Value>,
    /// The 1-based line of its `[[stage]]` header.
    pub line: u64,
}

/// A validated pipeline: every stage instantiated once with its parameters and the chain
/// planned (pivots inserted where a stage reads features).
#[derive(Debug, Clone)]
pub struct ResolvedPipeline {
    /// The steps to fit and run.
    pub steps: Vec<Step>,
    /// The plugin stages, in order.
    pub stages: Vec<ResolvedStage>,
}

impl ResolvedPipeline {
    /// The kind of table the chain's last stage writes (`source` for an empty chain).
    pub fn output_kind(&self, source: TableKind) -> TableKind {
        self.stages.last().map_or(source, |s| s.plugin.metadata().output)
    }

    /// What the catalog records before the run starts, in the shape of
    /// [`crate::pipeline::FittedChain::catalog_json`]: `[{name, version, path, sha256}]` and
    /// `[{stage, params}]`.
    pub fn catalog_json(&self) -> (Value, Value) {
        let plugins = self
            .stages
            .iter()
            .map(|s| {
                let meta = s.plugin.metadata();
                json!({
                    "name": meta.name, "version": meta.version,
                    "path": s.plugin.path().display().to_string(), "sha256": s.plugin.sha256(),
                })
            })
            .collect();
        let params = self
            .stages
            .iter()
            .map(|s| json!({"stage": s.plugin.metadata().name, "params": s.params}))
            .collect();
        (Value::Array(plugins), Value::Array(params))
    }
}

/// A table of keys and values with their spans.
type SpannedTable = BTreeMap<Spanned<String>, Spanned<toml::Value>>;

/// The file as TOML gives it, before the checks.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    dataset: Option<Spanned<String>>,
    seed: Option<Spanned<i64>>,
    description: Option<Spanned<String>>,
    split: Option<Spanned<RawSplit>>,
    #[serde(default)]
    stage: Vec<Spanned<SpannedTable>>,
}

/// The `[split]` table as TOML gives it.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSplit {
    method: Option<Spanned<String>>,
    test_share: Option<Spanned<f64>>,
    seed: Option<Spanned<i64>>,
}

/// Line and column (both 1-based) of byte `at` of `text`.
fn position(text: &str, at: usize) -> (u64, usize) {
    let mut at = at.min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    let before = &text[..at];
    let line = before.matches('\n').count() as u64 + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The parameter a plugin's `message` is about: the first whose name it quotes (`'pairs'`),
/// else the first with a text value (or a comma-separated part of one, as in `"a,b"` pairs)
/// that it quotes (`unknown sensor 'b'`).
fn blamed_param<'a>(params: &'a [ParamEntry], message: &str) -> Option<&'a ParamEntry> {
    let quotes = |text: &str| message.contains(&format!("'{text}'"));
    let texts = |value: &'a Value| -> Vec<&'a str> {
        let items: Vec<&str> = match value {
            Value::String(s) => vec![s.as_str()],
            Value::Array(items) => items.iter().filter_map(Value::as_str).collect(),
            _ => Vec::new(),
        };
        items.iter().flat_map(|s| std::iter::once(*s).chain(s.split(',').map(str::trim))).collect()
    };
    params.iter().find(|p| quotes(&p.name)).or_else(|| {
        params.iter().find(|p| texts(&p.value).into_iter().any(|t| !t.is_empty() && quotes(t)))
    })
}

/// A TOML value as the JSON the plugin ABI takes; `Err` says why it cannot be one.
fn to_json(value: &toml::Value) -> Result<Value, String> {
    Ok(match value {
        toml::Value::String(s) => Value::String(s.clone()),
        toml::Value::Integer(i) => json!(i),
        toml::Value::Float(f) => serde_json::Number::from_f64(*f)
            .map(Value::Number)
            .ok_or_else(|| format!("{f} is not a finite number"))?,
        toml::Value::Boolean(b) => Value::Bool(*b),
        toml::Value::Datetime(d) => {
            return Err(format!("{d} is a date; parameters are numbers, text, booleans or lists"));
        }
        toml::Value::Array(items) => {
            Value::Array(items.iter().map(to_json).collect::<Result<_, _>>()?)
        }
        toml::Value::Table(table) => Value::Object(
            table
                .iter()
                .map(|(k, v)| Ok((k.clone(), to_json(v)?)))
                .collect::<Result<_, String>>()?,
        ),
    })
}

impl PipelineFile {
    /// Reads and parses the pipeline file at `path`.
    pub fn read(path: &Path) -> Result<PipelineFile, PipelineFileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| PipelineFileError::Read { path: path.to_path_buf(), source })?;
        PipelineFile::parse(path, &text)
    }

    /// Parses `text`, the contents of the file `path` (named in errors).
    pub fn parse(path: &Path, text: &str) -> Result<PipelineFile, PipelineFileError> {
        PipelineFile::parse_as(path, text, false)
    }

    /// Reads a file of `[[stage]]` tables only — a feature set's stages, which a study runs on
    /// each of its datasets and splits — refusing a `dataset`, `seed` or `[split]` in it.
    pub fn read_stages(path: &Path) -> Result<PipelineFile, PipelineFileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| PipelineFileError::Read { path: path.to_path_buf(), source })?;
        PipelineFile::parse_as(path, &text, true)
    }

    fn parse_as(
        path: &Path,
        text: &str,
        stages_only: bool,
    ) -> Result<PipelineFile, PipelineFileError> {
        let at = |line: u64| Location::line(path, line);
        let line_of = |span: Range<usize>| position(text, span.start).0;
        let invalid = |span: Range<usize>, message: String| PipelineFileError::Invalid {
            location: at(line_of(span)),
            message,
        };
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            let (line, column) = position(text, e.span().map_or(0, |s| s.start));
            PipelineFileError::Toml {
                location: at(line),
                column,
                message: e.message().trim().to_string(),
            }
        })?;

        if stages_only {
            let top = [
                ("dataset", raw.dataset.as_ref().map(Spanned::span)),
                ("seed", raw.seed.as_ref().map(Spanned::span)),
                ("[split]", raw.split.as_ref().map(Spanned::span)),
            ];
            if let Some((key, Some(span))) = top.into_iter().find(|(_, span)| span.is_some()) {
                return Err(invalid(
                    span,
                    format!(
                        "a feature set's file holds [[stage]] tables only (the study gives the \
                         dataset and the splits), but it has `{key}`"
                    ),
                ));
            }
        }
        let raw = if stages_only {
            RawFile { dataset: Some(Spanned::new(0..0, String::from("-"))), ..raw }
        } else {
            raw
        };
        let Some(dataset) = raw.dataset else {
            return Err(PipelineFileError::Invalid {
                location: at(1),
                message: "the pipeline names no dataset: add `dataset = \"NAME\"` (a dataset of \
                          the workspace, see `dfr datasets`) before the first table"
                    .into(),
            });
        };
        let dataset_line = line_of(dataset.span());
        if dataset.get_ref().trim().is_empty() {
            return Err(invalid(dataset.span(), "`dataset` is empty: name a dataset".into()));
        }
        let non_negative = |value: &Spanned<i64>, key: &str| {
            u64::try_from(*value.get_ref()).map_err(|_| {
                invalid(
                    value.span(),
                    format!("`{key}` must be a whole number ≥ 0, got {}", value.get_ref()),
                )
            })
        };
        let (seed, seed_line) = match &raw.seed {
            Some(s) => (Some(non_negative(s, "seed")?), line_of(s.span())),
            None => (None, 1),
        };

        let (split, split_line) = match &raw.split {
            None => (SplitSpec::AllTrain, 1),
            Some(table) => {
                let line = line_of(table.span());
                let r = table.get_ref();
                let method = r.method.as_ref().map_or("stratified", |m| m.get_ref().as_str());
                if !["stratified", "dataset", "none"].contains(&method) {
                    let span = r.method.as_ref().map_or(table.span(), Spanned::span);
                    return Err(invalid(
                        span,
                        format!(
                            "`split.method` is '{method}'; it must be one of stratified, \
                             dataset, none"
                        ),
                    ));
                }
                let only_stratified = |key: &str, span: Option<Range<usize>>| match span {
                    Some(span) if method != "stratified" => Err(invalid(
                        span,
                        format!("`{key}` applies only to `method = \"stratified\"`"),
                    )),
                    _ => Ok(()),
                };
                only_stratified("split.test_share", r.test_share.as_ref().map(Spanned::span))?;
                only_stratified("split.seed", r.seed.as_ref().map(Spanned::span))?;
                let spec = match method {
                    "stratified" => {
                        let test_share = match &r.test_share {
                            Some(s) => {
                                let share = *s.get_ref();
                                if !(share > 0.0 && share < 1.0) {
                                    return Err(invalid(
                                        s.span(),
                                        format!(
                                            "`split.test_share` must be between 0 and 1 \
                                             (exclusive), got {share}"
                                        ),
                                    ));
                                }
                                share
                            }
                            None => DEFAULT_TEST_SHARE,
                        };
                        let seed = match &r.seed {
                            Some(s) => non_negative(s, "split.seed")?,
                            None => seed.unwrap_or(0),
                        };
                        SplitSpec::Stratified { test_share, seed }
                    }
                    "dataset" => SplitSpec::Dataset,
                    _ => SplitSpec::AllTrain,
                };
                (spec, line)
            }
        };

        if raw.stage.is_empty() {
            return Err(PipelineFileError::Invalid {
                location: at(position(text, text.trim_end().len()).0),
                message: "the pipeline has no stages: add a `[[stage]]` table with \
                          `plugin = \"NAME\"` for each stage (see `dfr plugins`)"
                    .into(),
            });
        }
        let mut stages = Vec::with_capacity(raw.stage.len());
        for (i, table) in raw.stage.iter().enumerate() {
            let line = line_of(table.span());
            let mut keys: Vec<(&Spanned<String>, &Spanned<toml::Value>)> =
                table.get_ref().iter().collect();
            keys.sort_by_key(|(k, _)| k.span().start);
            let mut plugin = None;
            let mut params = Vec::new();
            let mut isolate = false;
            for (key, value) in keys {
                let key_line = line_of(key.span());
                if key.get_ref() == "isolate" {
                    isolate = value.get_ref().as_bool().ok_or_else(|| {
                        invalid(
                            value.span(),
                            format!("stage {}: `isolate` must be true or false", i + 1),
                        )
                    })?;
                    continue;
                }
                if key.get_ref() == "plugin" {
                    match value.get_ref().as_str() {
                        Some(name) if !name.trim().is_empty() => {
                            plugin = Some((name.to_string(), key_line));
                        }
                        _ => {
                            return Err(invalid(
                                value.span(),
                                format!(
                                    "stage {}: `plugin` must be a plugin's name in quotes \
                                     (see `dfr plugins`), got {}",
                                    i + 1,
                                    to_json(value.get_ref()).map_or_else(
                                        |_| value.get_ref().type_str().into(),
                                        |v| v.to_string()
                                    )
                                ),
                            ));
                        }
                    }
                    continue;
                }
                let json =
                    to_json(value.get_ref()).map_err(|why| PipelineFileError::Parameter {
                        location: at(key_line),
                        position: i + 1,
                        parameter: Some(key.get_ref().clone()),
                        message: format!("parameter '{}': {why}", key.get_ref()),
                    })?;
                params.push(ParamEntry {
                    name: key.get_ref().clone(),
                    value: json,
                    line: key_line,
                });
            }
            let Some((plugin, plugin_line)) = plugin else {
                return Err(PipelineFileError::MissingPlugin {
                    location: at(line),
                    position: i + 1,
                });
            };
            stages.push(StageEntry { plugin, line, plugin_line, params, isolate });
        }

        Ok(PipelineFile {
            path: path.to_path_buf(),
            text: text.to_string(),
            dataset: dataset.into_inner(),
            dataset_line,
            description: raw.description.map(Spanned::into_inner),
            seed,
            seed_line,
            split,
            split_line,
            stages,
        })
    }

    /// The file, as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's text, exactly as read (what the catalog records of the run).
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The dataset the pipeline reads.
    pub fn dataset(&self) -> &str {
        &self.dataset
    }

    /// The pipeline's `description`, if given.
    pub fn description(&self) -> Option<&str> {
        self.description.as_deref()
    }

    /// The top-level `seed`, if given.
    pub fn seed(&self) -> Option<u64> {
        self.seed
    }

    /// How objects are split into train and test.
    pub fn split(&self) -> &SplitSpec {
        &self.split
    }

    /// The stages, in order.
    pub fn stages(&self) -> &[StageEntry] {
        &self.stages
    }

    /// An error about the dataset (not in the workspace, unreadable), at its line.
    pub fn dataset_error(&self, message: impl fmt::Display) -> PipelineFileError {
        PipelineFileError::Invalid {
            location: Location::line(&self.path, self.dataset_line),
            message: format!("dataset '{}': {message}", self.dataset),
        }
    }

    /// Where an error raised while the pipeline runs points in the file: the first stage whose
    /// plugin `message` names (`plugin 'NAME'`), preferring one with a parameter the message
    /// names, and the line of that parameter (else of the stage; see [`blamed_param`]). For errors that only the
    /// data reveals, such as a sensor named in `pairs` that the dataset does not have.
    pub fn locate(&self, message: &str) -> Option<(usize, &StageEntry, Location)> {
        let named: Vec<(usize, &StageEntry)> = self
            .stages
            .iter()
            .enumerate()
            .filter(|(_, s)| message.contains(&format!("plugin '{}'", s.plugin)))
            .collect();
        let quoted = |s: &StageEntry| blamed_param(&s.params, message).map(|p| p.line);
        let (i, stage, line) = named
            .iter()
            .find_map(|(i, s)| quoted(s).map(|line| (*i, *s, line)))
            .or_else(|| named.first().map(|(i, s)| (*i, *s, s.line)))?;
        Some((i + 1, stage, Location::line(&self.path, line)))
    }

    /// An error about the split (it cannot be made for this dataset), at the `[split]` line.
    pub fn split_error(&self, message: impl fmt::Display) -> PipelineFileError {
        PipelineFileError::Invalid {
            location: Location::line(&self.path, self.split_line),
            message: format!("[split] of dataset '{}': {message}", self.dataset),
        }
    }

    /// The split map for `objects` (id, label) of the dataset, at the `[split]` table's line
    /// when the split cannot be made; `None` keeps the dataset's own `split` column.
    pub fn split_map(
        &self,
        objects: &[(String, String)],
    ) -> Result<Option<HashMap<String, Split>>, PipelineFileError> {
        match &self.split {
            SplitSpec::AllTrain => {
                Ok(Some(objects.iter().map(|(id, _)| (id.clone(), Split::Train)).collect()))
            }
            SplitSpec::Dataset => Ok(None),
            SplitSpec::Stratified { test_share, seed } => {
                stratified_split(objects, *test_share, *seed)
                    .map(Some)
                    .map_err(|e| self.split_error(e))
            }
        }
    }

    /// Validates the whole pipeline against the plugins found: each stage's plugin exists, its
    /// parameters are accepted (the top-level `seed` fills in a `seed` parameter the stage
    /// does not set), the plugin creates an instance with them, and each stage reads what the
    /// one before it writes, starting from a `source` table. Nothing runs.
    pub fn resolve(
        &self,
        plugins: &Discovery,
        source: TableKind,
    ) -> Result<ResolvedPipeline, PipelineFileError> {
        let at = |line: u64| Location::line(&self.path, line);
        let mut specs = Vec::with_capacity(self.stages.len());
        let mut resolved = Vec::with_capacity(self.stages.len());
        for (i, stage) in self.stages.iter().enumerate() {
            let position = i + 1;
            let plugin = plugins.get(&stage.plugin).map_err(|e| match e {
                HostError::UnknownPlugin { name, known } => PipelineFileError::UnknownPlugin {
                    location: at(stage.plugin_line),
                    position,
                    name,
                    known,
                },
                source => PipelineFileError::Plugin {
                    location: at(stage.line),
                    position,
                    source: Box::new(source),
                },
            })?;
            let mut entries = stage.params.clone();
            if let Some(seed) = self.seed
                && !entries.iter().any(|p| p.name == "seed")
                && plugin.metadata().parameters.iter().any(|p| p.name == "seed")
            {
                entries.push(ParamEntry {
                    name: "seed".into(),
                    value: json!(seed),
                    line: self.seed_line,
                });
            }
            let params: Map<String, Value> =
                entries.iter().map(|p| (p.name.clone(), p.value.clone())).collect();
            // An isolated stage's plugin code never runs in the host: its parameters are
            // checked against its schema only (its own checks run in its process).
            let checked = if stage.isolate {
                plugin
                    .metadata()
                    .resolve_params(&params)
                    .map_err(|message| HostError::Params { message })
            } else {
                plugin.instantiate(&params).map(|instance| instance.params().clone())
            };
            let checked =
                checked.map_err(|e| self.parameter_error(stage, position, &plugin, &entries, e))?;
            resolved.push(ResolvedStage {
                plugin: plugin.clone(),
                params: checked,
                line: stage.line,
            });
            specs.push(StageSpec { plugin, params });
        }
        let isolated: Vec<bool> = self.stages.iter().map(|s| s.isolate).collect();
        let steps = plan(specs, source).map_err(|e| match e {
            PipelineError::KindMismatch { position, .. } => PipelineFileError::KindMismatch {
                location: at(position
                    .checked_sub(1)
                    .and_then(|i| self.stages.get(i))
                    .map_or(1, |s| s.line)),
                source: Box::new(e),
            },
            PipelineError::Host(source) => {
                PipelineFileError::Plugin { location: at(1), position: 0, source: Box::new(source) }
            }
            other => PipelineFileError::Invalid { location: at(1), message: other.to_string() },
        })?;
        // Stage specs and plugin steps are in the same order: mark the isolated ones.
        let mut next = isolated.into_iter();
        let mut flags = Vec::new();
        for step in &steps {
            if let Step::Plugin(_) = step {
                flags.push(next.next().unwrap_or(false));
            }
        }
        let mut flags = flags.into_iter();
        let steps = steps
            .into_iter()
            .map(|step| match step {
                Step::Plugin(spec) if flags.next().unwrap_or(false) => Step::Isolated(spec),
                other => other,
            })
            .collect();
        Ok(ResolvedPipeline { steps, stages: resolved })
    }

    /// Runs every stage in a child process (`dfr run --isolate`).
    pub fn isolate_all(&mut self) {
        for stage in &mut self.stages {
            stage.isolate = true;
        }
    }

    /// The error for a stage whose plugin refused its parameters, at the line of the parameter
    /// to blame: one the plugin does not have, or one its schema rejects, or one the plugin's
    /// own message names; else at the stage's line.
    fn parameter_error(
        &self,
        stage: &StageEntry,
        position: usize,
        plugin: &PluginLibrary,
        entries: &[ParamEntry],
        error: HostError,
    ) -> PipelineFileError {
        let specs = &plugin.metadata().parameters;
        let (message, blamed) = match &error {
            HostError::Params { message } => {
                let blamed =
                    entries.iter().find(|p| match specs.iter().find(|s| s.name == p.name) {
                        None => true,
                        Some(spec) => spec.check(&p.value).is_err(),
                    });
                (message.clone(), blamed)
            }
            HostError::Plugin { message, .. } => {
                (error.to_string(), blamed_param(entries, message))
            }
            _ => {
                return PipelineFileError::Plugin {
                    location: Location::line(&self.path, stage.line),
                    position,
                    source: Box::new(error),
                };
            }
        };
        PipelineFileError::Parameter {
            location: Location::line(&self.path, blamed.map_or(stage.line, |p| p.line)),
            position,
            parameter: blamed.map(|p| p.name.clone()),
            message,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<PipelineFile, PipelineFileError> {
        PipelineFile::parse(Path::new("p.toml"), text)
    }

    fn error(text: &str) -> (u64, String) {
        match parse(text) {
            Ok(p) => panic!("parsed: {p:?}"),
            Err(e) => (e.line().unwrap_or(0), e.to_string()),
        }
    }

    const GOOD: &str = r#"# a pipeline
dataset = "mira"
seed = 3

[split]
test_share = 0.3

[[stage]]
plugin = "normalise"
timepoints = 10
mode = "train"

[[stage]]
epsilon = 0.01
plugin = "dfr"
pairs = ["a,b", "b,c"]
"#;

    #[test]
    fn a_pipeline_parses_with_lines_and_file_order() {
        let p = parse(GOOD).expect("parses");
        assert_eq!(p.dataset(), "mira");
        assert_eq!(p.seed(), Some(3));
        assert_eq!(p.split(), &SplitSpec::Stratified { test_share: 0.3, seed: 3 });
        let stages = p.stages();
        assert_eq!(stages.len(), 2);
        assert_eq!((stages[0].plugin.as_str(), stages[0].line), ("normalise", 8));
        assert_eq!(
            (stages[1].plugin.as_str(), stages[1].line, stages[1].plugin_line),
            ("dfr", 13, 15)
        );
        let names: Vec<(&str, u64)> =
            stages[1].params.iter().map(|p| (p.name.as_str(), p.line)).collect();
        assert_eq!(names, [("epsilon", 14), ("pairs", 16)]);
        assert_eq!(stages[1].params[1].value, json!(["a,b", "b,c"]));
        assert_eq!(stages[0].params[0].value, json!(10));
        assert_eq!(p.text(), GOOD);
    }

    #[test]
    fn split_defaults_and_methods() {
        let p = parse("dataset = \"d\"\n[[stage]]\nplugin = \"x\"\n").expect("parses");
        assert_eq!(p.split(), &SplitSpec::AllTrain);
        let p = parse("dataset = \"d\"\n[split]\n[[stage]]\nplugin = \"x\"\n").expect("parses");
        assert_eq!(p.split(), &SplitSpec::Stratified { test_share: 0.25, seed: 0 });
        let p =
            parse("dataset = \"d\"\n[split]\nmethod = \"dataset\"\n[[stage]]\nplugin = \"x\"\n")
                .expect("parses");
        assert_eq!(p.split(), &SplitSpec::Dataset);
        let objects = [("a", "x"), ("b", "x"), ("c", "y"), ("d", "y")]
            .map(|(i, l)| (i.to_string(), l.to_string()));
        let p = parse("dataset = \"d\"\n[[stage]]\nplugin = \"x\"\n").expect("parses");
        let map = p.split_map(&objects).expect("all train").expect("a map");
        assert!(map.values().all(|s| *s == Split::Train) && map.len() == 4);
        let p = parse("dataset = \"d\"\n\n[split]\ntest_share = 0.5\n[[stage]]\nplugin = \"x\"\n")
            .expect("parses");
        let map = p.split_map(&objects).expect("stratified").expect("a map");
        assert_eq!(map.values().filter(|s| **s == Split::Test).count(), 2);
        let e = p.split_map(&objects[..3]).expect_err("one object of class y");
        assert_eq!(e.line(), Some(3), "{e}");
    }

    #[test]
    fn every_error_names_the_file_and_line() {
        let cases: &[(&str, u64, &str)] = &[
            ("dataset = \"d\"\n[[stage]]\nplugin = \"x\n", 3, "invalid pipeline"),
            ("dataset = \"d\"\nseed = \"x\"\n[[stage]]\nplugin = \"x\"\n", 2, "invalid type"),
            ("dataset = \"d\"\ndatset = 1\n", 2, "unknown field `datset`"),
            ("seed = 1\n[[stage]]\nplugin = \"x\"\n", 1, "names no dataset"),
            ("dataset = \"d\"\n", 1, "no stages"),
            ("dataset = \"d\"\nseed = -1\n[[stage]]\nplugin = \"x\"\n", 2, "≥ 0"),
            (
                "dataset = \"d\"\n[[stage]]\nplugin = \"x\"\n\n[[stage]]\nlag = 2\n",
                5,
                "stage 2 has no `plugin`",
            ),
            ("dataset = \"d\"\n[[stage]]\nplugin = 3\n", 3, "plugin's name"),
            (
                "dataset = \"d\"\n[split]\ntest_share = 1.5\n[[stage]]\nplugin = \"x\"\n",
                3,
                "between 0 and 1",
            ),
            (
                "dataset = \"d\"\n[split]\nmethod = \"dataset\"\nseed = 1\n[[stage]]\nplugin = \"x\"\n",
                4,
                "only",
            ),
            (
                "dataset = \"d\"\n[split]\nmethod = \"kfold\"\n[[stage]]\nplugin = \"x\"\n",
                3,
                "one of",
            ),
            ("dataset = \"d\"\n[split]\nshare = 0.2\n", 3, "unknown field `share`"),
            ("dataset = \"d\"\n[[stage]]\nplugin = \"x\"\nwhen = 1979-05-27\n", 4, "is a date"),
            ("dataset = \"d\"\n[[stage]]\nplugin = \"x\"\nx = nan\n", 4, "finite"),
        ];
        for (text, line, needle) in cases {
            let (got, message) = error(text);
            assert_eq!(got, *line, "{text:?}: {message}");
            assert!(message.starts_with(&format!("p.toml:{line}: ")), "{text:?}: {message}");
            assert!(message.contains(needle), "{text:?}: {message}");
        }
    }

    #[test]
    fn an_unknown_plugin_lists_the_names_found() {
        let p = parse("dataset = \"d\"\n[[stage]]\n\nplugin = \"nope\"\n").expect("parses");
        let e = p.resolve(&Discovery::default(), TableKind::Panel).expect_err("no plugins");
        assert_eq!(e.line(), Some(4));
        assert!(e.to_string().contains("no plugin named 'nope' (plugins: none found)"), "{e}");
    }

    #[test]
    fn errors_of_a_running_stage_are_located_at_the_parameter_they_name() {
        let p = parse(
            "dataset = \"d\"\n[[stage]]\nplugin = \"normalise\"\n[[stage]]\nplugin = \"lagdiff\"\nlag = 1\npairs = [\"x,y\"]\n",
        )
        .expect("parses");
        let (position, stage, at) = p
            .locate("plugin 'lagdiff' (/x.so) failed: parameter 'pairs': unknown sensor 'x'")
            .expect("found");
        assert_eq!((position, stage.plugin.as_str(), at.line), (2, "lagdiff", Some(7)));
        let (_, _, at) = p.locate("plugin 'lagdiff' failed: pair names sensor 'y'").expect("found");
        assert_eq!(at.line, Some(7), "a quoted part of a value blames its parameter");
        let (position, _, at) = p.locate("plugin 'normalise' failed: no rows").expect("found");
        assert_eq!((position, at.line), (1, Some(2)));
        assert!(p.locate("the disk is full").is_none());
    }

    #[test]
    fn positions_count_lines_and_characters() {
        assert_eq!(position("ab\ncd", 0), (1, 1));
        assert_eq!(position("ab\ncd", 4), (2, 2));
        assert_eq!(position("é\nx", 1), (1, 1), "inside a character: its start");
        assert_eq!(position("ab", 99), (1, 3));
    }
}
