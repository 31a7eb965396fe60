//! Feature sets and classifiers: the stock feature sets (the study's raw, PCA, dFr and summary
//! sets), feature sets given as a file of `[[stage]]` tables (a team's own miner or transform),
//! the chain of stages each builds before a classifier plugin, and one fit of such a chain on a
//! split's training part scored on its test part.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use arrow::array::{Array, AsArray};
use arrow::datatypes::Float64Type;
use dfr_core::Split;
use dfr_host::evaluation::{Evaluation, Scored, evaluate};
use dfr_host::pipeline::{FittedChain, StageSpec, Step, concat, plan};
use dfr_host::pipeline_file::PipelineFile;
use dfr_host::plugin_host::Discovery;
use dfr_host::protocol::{PivotKind, WithSplit};
use dfr_plugin_sdk::{BatchReader, TableKind};
use dfr_store::{open_panel_file, write_table_file};
use serde_json::{Map, Value, json};

use crate::error::{AppError, Context as _, Result, bail};
use crate::mine::normaliser_settings;

/// The classifier a study and `train` use unless told otherwise.
pub const DEFAULT_CLASSIFIER: &str = "mlp";

/// The predictions schema's metadata key under which a classifier may give its fitted model's
/// layer sizes, a JSON array `[inputs, hidden…, classes]` (the stock MLP does); the study
/// reports its `inputs` and `hidden` from it, and 0 for a classifier that does not say.
pub const LAYERS_METADATA: &str = "dfr.classifier.layers";

/// θ of the stock dFr feature sets' selection (the filter in select mode, share 0.5): the
/// study's setting, which is not the filter plugin's default (0.1, for analysis).
pub const SELECTION_THETA: f64 = 0.05;

/// Every stock set's name, comma-separated in the study's order ([`FeatureSet::ALL`]): the
/// default list of a study's feature sets.
pub const STOCK_NAMES: &str = "raw,pca,dfr,dfr+raw,summary,summary+raw";

/// The stock feature sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FeatureSet {
    /// The normalised readings (V·T inputs).
    Raw,
    /// Principal components of the normalised readings.
    Pca,
    /// The selected dFr trends (pairs·(T−1) inputs before selection).
    Dfr,
    /// The selected dFr trends beside the normalised readings.
    DfrRaw,
    /// Per pair the trend summaries: mean dFr, max |dFr|, standard deviation, peak t.
    Summary,
    /// The trend summaries beside the normalised readings.
    SummaryRaw,
}

impl FeatureSet {
    /// Every stock set, in the study's order.
    pub const ALL: [FeatureSet; 6] = [
        FeatureSet::Raw,
        FeatureSet::Pca,
        FeatureSet::Dfr,
        FeatureSet::DfrRaw,
        FeatureSet::Summary,
        FeatureSet::SummaryRaw,
    ];

    /// The name as the CLI and the study's results spell it.
    pub fn name(self) -> &'static str {
        match self {
            FeatureSet::Raw => "raw",
            FeatureSet::Pca => "pca",
            FeatureSet::Dfr => "dfr",
            FeatureSet::DfrRaw => "dfr+raw",
            FeatureSet::Summary => "summary",
            FeatureSet::SummaryRaw => "summary+raw",
        }
    }
}

impl FromStr for FeatureSet {
    type Err = AppError;

    fn from_str(s: &str) -> Result<Self> {
        FeatureSet::ALL.into_iter().find(|f| f.name() == s.trim()).ok_or_else(|| {
            let names: Vec<&str> = FeatureSet::ALL.iter().map(|f| f.name()).collect();
            AppError::invalid(format!(
                "unknown feature set '{s}' (feature sets: {}, or NAME=FILE.toml)",
                names.join(", ")
            ))
        })
    }
}

/// A feature set of a study or a model: a stock one, or the stages of a file.
#[derive(Debug, Clone)]
pub enum Features {
    /// A stock feature set.
    Stock(FeatureSet),
    /// `NAME=FILE.toml`: `[[stage]]` tables, the normaliser first, ending in a features or
    /// trends table (trends are pivoted into one feature row per object).
    File {
        /// The name it is keyed by.
        name: String,
        /// The file.
        path: PathBuf,
        /// The file, parsed.
        stages: Arc<PipelineFile>,
    },
}

impl Features {
    /// Parses a stock name, or `NAME=FILE.toml` (the file read and checked now).
    pub fn parse(text: &str) -> Result<Features> {
        let Some((name, file)) = text.split_once('=') else {
            return Ok(Features::Stock(text.parse()?));
        };
        let name = name.trim();
        if name.is_empty() || name.contains('/') {
            bail!("feature set '{text}': write NAME=FILE.toml, NAME without '/'");
        }
        if FeatureSet::ALL.iter().any(|f| f.name() == name) {
            bail!("feature set '{text}': '{name}' is a stock feature set's name; choose another");
        }
        let path = PathBuf::from(file.trim());
        let stages = PipelineFile::read_stages(&path)?;
        match stages.stages().first() {
            Some(first) if first.plugin == "normalise" => {}
            _ => bail!(
                "{}: a feature set's stages start with the normaliser (`plugin = \"normalise\"`)",
                path.display()
            ),
        }
        Ok(Features::File { name: name.to_string(), path, stages: Arc::new(stages) })
    }

    /// The name results are keyed by.
    pub fn name(&self) -> &str {
        match self {
            Features::Stock(set) => set.name(),
            Features::File { name, .. } => name,
        }
    }

    /// The paper's hidden layer size for these inputs: half the inputs for the readings and
    /// PCA, 0.7 × the inputs for anything built from trends.
    pub fn default_hidden(&self) -> &'static str {
        match self {
            Features::Stock(FeatureSet::Raw | FeatureSet::Pca) => "0.5i",
            _ => "0.7i",
        }
    }

    /// Whether the set is built from dFr trends (and so selected with θ).
    fn uses_theta(&self) -> bool {
        matches!(self, Features::Stock(FeatureSet::Dfr | FeatureSet::DfrRaw))
    }
}

/// The feature sets named (stock names or `NAME=FILE.toml`), each once: a name given again is
/// dropped, the first one kept, so that a study never fits (and reports) one set twice.
pub fn parse_list<S: AsRef<str>>(texts: &[S]) -> Result<Vec<Features>> {
    let mut features: Vec<Features> = Vec::new();
    for text in texts {
        let f = Features::parse(text.as_ref())?;
        if !features.iter().any(|g| g.name() == f.name()) {
            features.push(f);
        }
    }
    Ok(features)
}

impl fmt::Display for Features {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A classifier plugin with the parameters given for it (the rest take its defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct Classifier {
    /// The plugin's name.
    pub name: String,
    /// Parameters given (checked by the host against what the plugin declares).
    pub params: Map<String, Value>,
}

impl Classifier {
    /// The classifier `name` with no parameters given.
    pub fn named(name: impl Into<String>) -> Classifier {
        Classifier { name: name.into(), params: Map::new() }
    }

    /// Checks that the plugin exists, is a classifier (its output is predictions), and takes
    /// these parameters — once, before any work.
    pub fn check(&self, plugins: &Discovery) -> Result<()> {
        let plugin = plugins.get(&self.name)?;
        let meta = plugin.metadata();
        if meta.output != TableKind::Predictions {
            bail!(
                "plugin '{}' writes {} tables, not predictions: --classifier takes a classifier",
                self.name,
                meta.output
            );
        }
        meta.resolve_params(&self.params)
            .map_err(|message| dfr_host::plugin_host::HostError::Params { message })?;
        Ok(())
    }

    /// Whether the plugin declares a parameter of this name.
    pub fn declares(&self, plugins: &Discovery, param: &str) -> bool {
        plugins
            .get(&self.name)
            .is_ok_and(|p| p.metadata().parameters.iter().any(|q| q.name == param))
    }
}

/// How the feature stages are built (the parameters of the stock stages).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureOptions {
    /// Time points per object (0: every reading).
    pub timepoints: i64,
    /// How the T points are taken.
    pub resample: String,
    /// θ of the dFr selection filter (`None`: [`SELECTION_THETA`]).
    pub theta: Option<f64>,
}

impl FeatureOptions {
    /// The options asked for: T and the resampling as given, else the defaults the normaliser
    /// plugin declares (its metadata is their one source, [`normaliser_settings`]); θ as given.
    pub fn resolve(
        plugins: &Discovery,
        timepoints: Option<i64>,
        resample: Option<&str>,
        theta: Option<f64>,
    ) -> Result<FeatureOptions> {
        let (timepoints, resample) = normaliser_settings(plugins, timepoints, resample)?;
        Ok(FeatureOptions { timepoints, resample, theta })
    }
}

/// Everything one fit of a feature set and its classifier needs.
#[derive(Debug, Clone)]
pub struct FitSpec {
    /// The feature set.
    pub features: Features,
    /// The stock stages' parameters.
    pub options: FeatureOptions,
    /// The classifier, with its parameters (a seed and hidden layers are added when it
    /// declares them and they were not given).
    pub classifier: Classifier,
    /// Hidden layers for a classifier that has them (`None`: the plugin's default; a study
    /// gives each feature set's, [`Features::default_hidden`]).
    pub hidden: Option<String>,
    /// The split's seed, also the classifier's when it takes one.
    pub seed: u64,
}

fn params(value: Value) -> Map<String, Value> {
    value.as_object().cloned().unwrap_or_default()
}

/// The steps of a feature set followed by the classifier: [`matrix_steps`], then the
/// classifier reading the features.
pub fn feature_steps(plugins: &Discovery, spec: &FitSpec) -> Result<Vec<Step>> {
    let mut classifier_params = spec.classifier.params.clone();
    if spec.classifier.declares(plugins, "seed") {
        classifier_params.entry("seed").or_insert(json!(spec.seed));
    }
    if let Some(hidden) = &spec.hidden
        && spec.classifier.declares(plugins, "hidden")
        && !classifier_params.contains_key("hidden")
    {
        classifier_params.insert("hidden".into(), json!(hidden));
    }
    let classifier =
        StageSpec { plugin: plugins.get(&spec.classifier.name)?, params: classifier_params };
    let mut steps = matrix_steps(plugins, &spec.features, &spec.options)?;
    steps.extend(plan(vec![classifier], TableKind::Features)?);
    Ok(steps)
}

/// The steps of a feature set, ending in a features table (one row per object): the
/// normaliser, then the feature set's own stages; the `+raw` sets join their features beside
/// the normalised readings; a panel or trends at the end is pivoted into features by the engine
/// (columns `sensor|t<k>` and `a|b|t<t>`, `protocol::PivotKind`).
pub fn matrix_steps(
    plugins: &Discovery,
    features: &Features,
    options: &FeatureOptions,
) -> Result<Vec<Step>> {
    let stage = |name: &str, p: Value| -> Result<StageSpec> {
        Ok(StageSpec { plugin: plugins.get(name)?, params: params(p) })
    };
    let pivoted = |specs: Vec<StageSpec>| -> Result<Vec<Step>> {
        let output = specs.last().map_or(TableKind::Panel, |s| s.plugin.metadata().output);
        let mut steps = plan(specs, TableKind::Panel)?;
        match output {
            TableKind::Panel => steps.push(Step::Pivot(PivotKind::Panel)),
            TableKind::Trends => steps.push(Step::Pivot(PivotKind::Trends)),
            _ => {}
        }
        Ok(steps)
    };
    let set = match features {
        Features::Stock(set) => *set,
        Features::File { path, stages, .. } => {
            let resolved = stages.resolve(plugins, TableKind::Panel)?;
            let output = resolved.output_kind(TableKind::Panel);
            if !matches!(output, TableKind::Features | TableKind::Trends) {
                bail!(
                    "{}: a feature set's stages end in a features or trends table, these end in \
                     {output}",
                    path.display()
                );
            }
            let specs: Vec<StageSpec> = resolved
                .stages
                .into_iter()
                .map(|s| StageSpec { plugin: s.plugin, params: s.params })
                .collect();
            return pivoted(specs);
        }
    };
    let o = options;
    let normalise = stage(
        "normalise",
        json!({"timepoints": o.timepoints, "resample": o.resample, "mode": "train"}),
    )?;
    let dfr = || -> Result<Vec<StageSpec>> {
        let mut filter = json!({"mode": "select", "share": 0.5});
        if features.uses_theta() {
            filter["theta"] = json!(o.theta.unwrap_or(SELECTION_THETA));
        }
        Ok(vec![stage("dfr", json!({}))?, stage("filter", filter)?])
    };
    let summary = || -> Result<Vec<StageSpec>> {
        Ok(vec![stage("dfr", json!({}))?, stage("summary", json!({}))?])
    };
    let (stages, joined) = match set {
        FeatureSet::Raw => (vec![], false),
        FeatureSet::Pca => (vec![stage("pca", json!({}))?], false),
        FeatureSet::Dfr => (dfr()?, false),
        FeatureSet::Summary => (summary()?, false),
        FeatureSet::DfrRaw => (dfr()?, true),
        FeatureSet::SummaryRaw => (summary()?, true),
    };
    if joined {
        let mut steps = plan(vec![normalise], TableKind::Panel)?;
        steps.push(concat(vec![stages, vec![]], TableKind::Panel)?);
        Ok(steps)
    } else {
        let mut specs = vec![normalise];
        specs.extend(stages);
        pivoted(specs)
    }
}

/// A feature set's wide matrix of a dataset file, the table `dfr features` writes:
/// `object_id, label`, then one column per feature (named as [`matrix_steps`] says). Every
/// fitted stage (the normaliser's ranges, the dFr filter's selection, PCA) is fitted on every
/// object (all are put in the training part), so the matrix describes the whole dataset; a
/// classifier evaluated on it has seen its test objects' ranges (`dfr experiment` fits on the
/// training part only).
pub fn feature_matrix(
    plugins: &Discovery,
    file: &Path,
    objects: &[(String, String)],
    features: &Features,
    options: &FeatureOptions,
) -> Result<BatchReader> {
    let steps = matrix_steps(plugins, features, options)?;
    let split: Arc<HashMap<String, Split>> =
        Arc::new(objects.iter().map(|(id, _)| (id.clone(), Split::Train)).collect());
    let file = file.to_path_buf();
    let source = move || -> std::result::Result<BatchReader, String> {
        let reader = open_panel_file(&file).map_err(|e| e.to_string())?;
        Ok(Box::new(WithSplit::new(reader, split.clone())))
    };
    let mut chain = FittedChain::fit_steps(&steps, &source)?;
    let stream = chain.stream(&source)?;
    let schema = stream.schema();
    if schema.fields().len() < 3 || schema.field(2).name() != "split" {
        bail!("feature set '{}' did not end in a features table", features.name());
    }
    let keep: Vec<usize> = (0..schema.fields().len()).filter(|&i| i != 2).collect();
    let projected = Arc::new(schema.project(&keep)?);
    let batches = stream.map(move |batch| batch.and_then(|b| b.project(&keep)));
    Ok(Box::new(arrow::array::RecordBatchIterator::new(batches, projected)))
}

/// What [`write_matrix`] wrote: objects (rows) and features (columns after the id and label).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatrixWritten {
    /// Objects, one row each.
    pub objects: u64,
    /// Feature columns.
    pub features: usize,
}

/// Writes the feature matrix ([`feature_matrix`]) of dataset `dataset` of the workspace at
/// `root` to `out`, CSV or Parquet by its extension (`dfr features`; the caller checks `out`
/// before any work).
pub async fn write_matrix(
    root: &Path,
    plugins: &Discovery,
    dataset: &str,
    features: &Features,
    options: &FeatureOptions,
    out: &Path,
) -> Result<MatrixWritten> {
    let ws = crate::workspace::holding(root, format!("no dataset named '{dataset}'")).await?;
    let inputs =
        async { Ok::<_, AppError>((ws.dataset_file(dataset).await?, ws.objects(dataset).await?)) }
            .await;
    ws.close().await;
    let (file, objects) = inputs?;
    let mut matrix = feature_matrix(plugins, &file, &objects, features, options)?;
    let columns = matrix.schema().fields().len();
    let objects = write_table_file(out, &mut matrix)?;
    Ok(MatrixWritten { objects, features: columns.saturating_sub(2) })
}

/// One predicted object: its id, its split, and its scores.
pub type PredictionRow = (String, Option<String>, Scored);

/// Reads a predictions stream into scored objects (restricted to `split` when given) and the
/// class order of its score columns.
pub fn read_predictions(
    reader: BatchReader,
    split: Option<&str>,
) -> Result<(Vec<PredictionRow>, Vec<String>)> {
    let schema = reader.schema();
    if schema.fields().len() < 5 {
        bail!("the predictions have {} columns; at least 5 expected", schema.fields().len());
    }
    let classes: Vec<String> = schema.fields()[4..].iter().map(|f| f.name().clone()).collect();
    let text = |batch: &arrow::array::RecordBatch, i: usize| -> Result<arrow::array::StringArray> {
        let cast = arrow::compute::cast(batch.column(i), &arrow::datatypes::DataType::Utf8)?;
        Ok(cast.as_string::<i32>().clone())
    };
    let mut out = Vec::new();
    for batch in reader {
        let batch = batch?;
        let (ids, labels, splits, predicted) =
            (text(&batch, 0)?, text(&batch, 1)?, text(&batch, 2)?, text(&batch, 3)?);
        let scores = (4..batch.num_columns())
            .map(|c| {
                let cast =
                    arrow::compute::cast(batch.column(c), &arrow::datatypes::DataType::Float64)?;
                Ok(cast.as_primitive::<Float64Type>().clone())
            })
            .collect::<Result<Vec<_>>>()?;
        for r in 0..batch.num_rows() {
            let s = (!splits.is_null(r)).then(|| splits.value(r).to_string());
            if split.is_some() && s.as_deref() != split {
                continue;
            }
            out.push((
                ids.value(r).to_string(),
                s,
                Scored {
                    label: labels.value(r).to_string(),
                    predicted: predicted.value(r).to_string(),
                    outputs: scores
                        .iter()
                        .map(|c| if c.is_null(r) { 0.0 } else { c.value(r) })
                        .collect(),
                },
            ));
        }
    }
    Ok((out, classes))
}

/// A fitted chain and its scores on the test split.
#[derive(Debug)]
pub struct Fitted {
    /// The chain, fitted.
    pub chain: FittedChain,
    /// Scores on the test objects.
    pub eval: Evaluation,
    /// The test objects' ids and scores, in stream order.
    pub predictions: Vec<(String, Scored)>,
    /// The classes, in output order.
    pub classes: Vec<String>,
    /// The classifier's layer sizes (inputs, hidden…, outputs) if it says them
    /// ([`LAYERS_METADATA`]); empty otherwise.
    pub layers: Vec<usize>,
    /// Seconds to fit and score.
    pub seconds: f64,
}

/// Fits the feature set and its classifier on the train split of a dataset file, then scores
/// the test split.
pub fn fit_and_score(
    plugins: &Discovery,
    file: &Path,
    split: Arc<HashMap<String, Split>>,
    spec: &FitSpec,
) -> Result<Fitted> {
    let steps = feature_steps(plugins, spec)?;
    let file = file.to_path_buf();
    let source = move || -> std::result::Result<BatchReader, String> {
        let reader = open_panel_file(&file).map_err(|e| e.to_string())?;
        Ok(Box::new(WithSplit::new(reader, split.clone())))
    };
    let started = std::time::Instant::now();
    let mut chain = FittedChain::fit_steps(&steps, &source)?;
    let stream = chain.stream(&source)?;
    let layers = stream
        .schema()
        .metadata()
        .get(LAYERS_METADATA)
        .and_then(|v| serde_json::from_str::<Vec<usize>>(v).ok())
        .unwrap_or_default();
    let (scored, classes) = read_predictions(stream, Some("test"))?;
    let predictions: Vec<(String, Scored)> = scored.into_iter().map(|(id, _, s)| (id, s)).collect();
    let eval = evaluate(&predictions.iter().map(|(_, s)| s.clone()).collect::<Vec<_>>(), &classes);
    Ok(Fitted {
        chain,
        eval,
        predictions,
        classes,
        layers,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Parses `KEY=VALUE` settings (`--set`); a value that is valid JSON is taken as JSON, else
/// as text.
pub fn parse_settings(set: &[String]) -> Result<Map<String, Value>> {
    let mut params = Map::new();
    for s in set {
        let (k, v) = s.split_once('=').context(format!("--set '{s}': expected KEY=VALUE"))?;
        let value = serde_json::from_str(v).unwrap_or_else(|_| Value::String(v.to_string()));
        params.insert(k.trim().to_string(), value);
    }
    Ok(params)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stock_names_parse_and_unknown_ones_list_the_sets() {
        for set in FeatureSet::ALL {
            assert_eq!(set.name().parse::<FeatureSet>().expect("parses"), set);
        }
        let e = "dft".parse::<FeatureSet>().expect_err("unknown");
        assert!(e.to_string().contains("summary+raw, or NAME=FILE.toml"), "{e}");
        assert_eq!(Features::parse("dfr+raw").expect("parses").name(), "dfr+raw");
        assert_eq!(STOCK_NAMES, FeatureSet::ALL.map(FeatureSet::name).join(","));
    }

    #[test]
    fn a_stage_file_is_keyed_by_its_name_and_must_hold_stages_only() {
        let dir = tempfile::tempdir().expect("a folder");
        let good = dir.path().join("lag.toml");
        std::fs::write(
            &good,
            "[[stage]]\nplugin = \"normalise\"\n\n[[stage]]\nplugin = \"lagdiff\"\n",
        )
        .expect("writes");
        let f = Features::parse(&format!("lag={}", good.display())).expect("parses");
        assert_eq!(f.name(), "lag");
        assert_eq!(f.default_hidden(), "0.7i");

        let with_dataset = dir.path().join("d.toml");
        std::fs::write(&with_dataset, "dataset = \"bm\"\n[[stage]]\nplugin = \"normalise\"\n")
            .expect("writes");
        let e = Features::parse(&format!("d={}", with_dataset.display())).expect_err("refused");
        assert!(e.to_string().contains("[[stage]] tables only"), "{e}");
        assert!(e.to_string().contains("d.toml:1"), "names the line: {e}");

        let no_normaliser = dir.path().join("n.toml");
        std::fs::write(&no_normaliser, "[[stage]]\nplugin = \"lagdiff\"\n").expect("writes");
        let e = Features::parse(&format!("n={}", no_normaliser.display())).expect_err("refused");
        assert!(e.to_string().contains("start with the normaliser"), "{e}");

        let e = Features::parse(&format!("raw={}", good.display())).expect_err("refused");
        assert!(e.to_string().contains("stock feature set"), "{e}");
    }

    #[test]
    fn a_list_keeps_each_name_once_in_the_order_given() {
        let sets = parse_list(&["raw", "dfr", "raw", " dfr", "pca"]).expect("parses");
        let names: Vec<&str> = sets.iter().map(Features::name).collect();
        assert_eq!(names, ["raw", "dfr", "pca"]);
        assert!(parse_list(&["raw", "dft"]).is_err(), "an unknown name is refused");
    }

    #[test]
    fn options_default_to_the_normaliser_plugins_declaration_only() {
        // No normaliser plugin: no literal T stands in for its declaration.
        let none = Discovery::search(&[]);
        let e = FeatureOptions::resolve(&none, None, None, None).expect_err("no normaliser");
        assert!(e.to_string().contains("normalise"), "{e}");
    }

    #[test]
    fn settings_are_json_or_text() {
        let p = parse_settings(&["lag=2".into(), "mode=fast".into()]).expect("parses");
        assert_eq!(p["lag"], json!(2));
        assert_eq!(p["mode"], json!("fast"));
        assert!(parse_settings(&["lag".into()]).is_err());
    }
}
