//! `dfr train DATASET` (fit a feature set and an MLP on a stratified split, report the test
//! scores, save the model) and `dfr predict MODEL FILE` (classify new recordings with it).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context as _, bail};
use arrow::array::{Array, AsArray, RecordBatch, RecordBatchReader};
use arrow::datatypes::{Float64Type, SchemaRef};
use clap::{Args, ValueEnum};
use dfr_core::PanelSource;
use dfr_core::atomic::AtomicFile;
use dfr_host::evaluation::{Evaluation, Scored, evaluate};
use dfr_core::panel::{PanelBatchBuilder, panel_schema, sensors_from_schema};
use dfr_host::pipeline::{
    FittedChain, MODEL_FORMAT, ModelSchema, SavedModel, StageSpec, Step, concat, plan,
};
use dfr_host::plugin_host::Discovery;
use dfr_host::protocol::{WithSplit, stratified_split};
use dfr_core::sources::conform::Conformed;
use dfr_core::sources::{self, DiscreteDeclaration, ImportOptions};
use dfr_plugin_sdk::{BatchReader, TableKind};
use dfr_store::{OutputFormat, check_output_file, open_panel_file};
use serde_json::{Map, Value, json};

use super::Context;
use crate::output;

/// The feature sets a model can be trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, ValueEnum)]
pub enum FeatureSet {
    /// The normalised readings (V·T inputs).
    Raw,
    /// Principal components of the normalised readings.
    Pca,
    /// The selected dFr trends (pairs·(T−1) inputs before selection).
    Dfr,
    /// The selected dFr trends beside the normalised readings.
    #[value(name = "dfr+raw")]
    DfrRaw,
    /// Per pair the trend summaries: mean dFr, max |dFr|, standard deviation, peak t.
    Summary,
    /// The trend summaries beside the normalised readings.
    #[value(name = "summary+raw")]
    SummaryRaw,
}

impl FeatureSet {
    /// The name as the CLI spells it.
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

    /// The paper's hidden layer size for these inputs: half the inputs for the readings and
    /// PCA, 0.7 × the inputs for anything built from dFr trends.
    pub fn default_hidden(self) -> &'static str {
        match self {
            FeatureSet::Raw | FeatureSet::Pca => "0.5i",
            _ => "0.7i",
        }
    }
}

/// Options of `dfr train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The dataset.
    dataset: String,
    /// The features the MLP learns from.
    #[arg(long, value_enum, default_value = "dfr")]
    features: FeatureSet,
    /// Where to save the model (JSON).
    #[arg(long, value_name = "FILE")]
    model: PathBuf,
    /// Replace the `--model` file if it exists.
    #[arg(long)]
    force: bool,
    /// The split's seed (stratified, the paper's 75 % / 25 %).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The share of each class held out for testing.
    #[arg(long, default_value_t = 0.25)]
    test_share: f64,
    /// Hidden layer sizes, e.g. `60` or `60,30` (Weka's wildcards a, i, o, t, or a share of the
    /// inputs such as `0.7i`); the network may have at most 100,000,000 weights.
    #[arg(long, default_value = "a")]
    hidden: String,
    #[command(flatten)]
    training: TrainingOptions,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// How the feature sets are built and the MLP trained (shared by `train` and `experiment`).
#[derive(Debug, Clone, Args)]
pub struct TrainingOptions {
    /// Time points per object: 2 to the dataset's longest object (at most 1,000,000), or 0 to
    /// keep every reading.
    #[arg(long, default_value_t = 10)]
    pub timepoints: i64,
    /// How the T points are taken: pick (the paper's), interpolate, or mean (segment means).
    #[arg(long, default_value = "pick", value_parser = ["pick", "interpolate", "mean"])]
    pub resample: String,
    /// Training epochs, 1 to 1,000,000.
    #[arg(long, default_value_t = 500)]
    pub epochs: i64,
    /// Early stopping: end training once the epoch's mean loss has not improved on the best
    /// by more than this for 10 epochs (scikit-learn's rule); 0 trains every epoch (the
    /// paper's protocol).
    #[arg(long, default_value_t = 0.0)]
    pub tol: f64,
    /// Learning rate; training that diverges (a loss that is not finite, or a weight beyond
    /// ±1e100) stops with an error naming it.
    #[arg(long, default_value_t = 0.3)]
    pub learning_rate: f64,
    /// sgd (with momentum) or adam.
    #[arg(long, default_value = "sgd")]
    pub optimizer: String,
    /// θ of the dFr feature-selection filter (threshold method, share 0.5); a θ that keeps no
    /// sensor pair is an error.
    #[arg(long, default_value_t = 0.05)]
    pub theta: f64,
}

impl TrainingOptions {
    /// The fit of one feature set with these options.
    pub fn spec(&self, features: FeatureSet, hidden: String, seed: u64) -> FitSpec {
        FitSpec {
            features,
            timepoints: self.timepoints,
            resample: self.resample.clone(),
            hidden,
            epochs: self.epochs,
            tol: self.tol,
            learning_rate: self.learning_rate,
            optimizer: self.optimizer.clone(),
            theta: self.theta,
            seed,
        }
    }
}

/// Options of `dfr predict`.
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// A model saved by `dfr train`.
    model: PathBuf,
    /// The recordings to classify (any format `dfr import` reads; the label column is optional,
    /// and an empty label means unknown). Their sensors are matched to the model's by name, and
    /// a discrete sensor's states by name to the model's state order.
    file: PathBuf,
    /// The file's format (default: from its extension).
    #[arg(long, value_enum)]
    format: Option<super::import::FormatArg>,
    /// Read a sensor's values as states (numbers too, e.g. a 0/1 gripper), as `dfr import
    /// --discrete` does: NAME or NAME:s1,s2,…
    #[arg(long, value_name = "NAME[:STATES]", value_parser = DiscreteDeclaration::parse)]
    discrete: Vec<DiscreteDeclaration>,
    /// The column holding object ids (long CSV and Parquet).
    #[arg(long, default_value = "object_id")]
    id_column: String,
    /// The column holding class labels, read when present.
    #[arg(long, default_value = "label")]
    label_column: String,
    /// The column holding reading times.
    #[arg(long, default_value = "t")]
    time_column: String,
    /// The column holding the split (train/test), read when present.
    #[arg(long, default_value = "split")]
    split_column: String,
    /// Print a JSON array instead of a table.
    #[arg(long)]
    json: bool,
}

fn params(value: Value) -> Map<String, Value> {
    value.as_object().cloned().unwrap_or_default()
}

/// The steps of a feature set followed by the MLP: the normaliser, then the feature set's own
/// stages; the `+raw` sets join their features beside the normalised readings.
pub fn feature_steps(
    plugins: &Discovery,
    spec: &FitSpec,
    mlp: Map<String, Value>,
) -> anyhow::Result<Vec<Step>> {
    let stage = |name: &str, p: Value| -> anyhow::Result<StageSpec> {
        Ok(StageSpec { plugin: plugins.get(name)?, params: params(p) })
    };
    let normalise = stage(
        "normalise",
        json!({"timepoints": spec.timepoints, "resample": spec.resample, "mode": "train"}),
    )?;
    let dfr = || -> anyhow::Result<Vec<StageSpec>> {
        Ok(vec![
            stage("dfr", json!({}))?,
            stage("filter", json!({"mode": "select", "theta": spec.theta, "share": 0.5}))?,
        ])
    };
    let summary = || -> anyhow::Result<Vec<StageSpec>> {
        Ok(vec![stage("dfr", json!({}))?, stage("summary", json!({}))?])
    };
    let mlp = StageSpec { plugin: plugins.get("mlp")?, params: mlp };
    let mut steps = plan(vec![normalise], TableKind::Panel)?;
    let (features, joined) = match spec.features {
        FeatureSet::Raw => (vec![], false),
        FeatureSet::Pca => (vec![stage("pca", json!({}))?], false),
        FeatureSet::Dfr => (dfr()?, false),
        FeatureSet::Summary => (summary()?, false),
        FeatureSet::DfrRaw => (dfr()?, true),
        FeatureSet::SummaryRaw => (summary()?, true),
    };
    if joined {
        steps.push(concat(vec![features, vec![]], TableKind::Panel)?);
        steps.extend(plan(vec![mlp], TableKind::Features)?);
    } else {
        let mut stages = features;
        stages.push(mlp);
        steps.extend(plan(stages, TableKind::Panel)?);
    }
    Ok(steps)
}

/// One predicted object: its id, its split, and its scores.
pub type PredictionRow = (String, Option<String>, Scored);

/// Reads a predictions stream into scored objects (restricted to `split` when given) and the
/// class order of its score columns.
pub fn read_predictions(
    reader: BatchReader,
    split: Option<&str>,
) -> anyhow::Result<(Vec<PredictionRow>, Vec<String>)> {
    let schema = reader.schema();
    let classes: Vec<String> = schema.fields()[4..].iter().map(|f| f.name().clone()).collect();
    let mut out = Vec::new();
    for batch in reader {
        let batch = batch?;
        let ids = batch.column(0).as_string::<i32>();
        let labels = batch.column(1).as_string::<i32>();
        let splits = batch.column(2).as_string::<i32>();
        let predicted = batch.column(3).as_string::<i32>();
        let scores: Vec<_> = (4..batch.num_columns())
            .map(|c| batch.column(c).as_primitive::<Float64Type>().clone())
            .collect();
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

/// Everything one fit of a feature set and its MLP needs.
#[derive(Debug, Clone)]
pub struct FitSpec {
    /// The feature set.
    pub features: FeatureSet,
    /// Time points per object.
    pub timepoints: i64,
    /// How the T points are taken.
    pub resample: String,
    /// Hidden layers (Weka syntax, or a share of the inputs such as `0.7i`).
    pub hidden: String,
    /// Training epochs.
    pub epochs: i64,
    /// Early-stopping tolerance (0: off).
    pub tol: f64,
    /// Learning rate.
    pub learning_rate: f64,
    /// `sgd` or `adam`.
    pub optimizer: String,
    /// θ of the dFr selection filter.
    pub theta: f64,
    /// The MLP's seed.
    pub seed: u64,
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
    /// The MLP's layer sizes (inputs, hidden…, outputs).
    pub layers: Vec<usize>,
    /// Seconds to fit and score.
    pub seconds: f64,
}

/// Fits the feature set and its MLP on the train split of a dataset file, then scores the
/// test split.
pub fn fit_and_score(
    plugins: &Discovery,
    file: &Path,
    split: Arc<std::collections::HashMap<String, dfr_core::Split>>,
    spec: &FitSpec,
) -> anyhow::Result<Fitted> {
    let mlp = params(json!({
        "hidden": spec.hidden, "epochs": spec.epochs, "tol": spec.tol,
        "learning_rate": spec.learning_rate,
        "optimizer": spec.optimizer, "seed": spec.seed,
    }));
    let steps = feature_steps(plugins, spec, mlp)?;
    let file = file.to_path_buf();
    let source = move || -> Result<BatchReader, String> {
        let reader = open_panel_file(&file).map_err(|e| e.to_string())?;
        Ok(Box::new(WithSplit::new(reader, split.clone())))
    };
    let started = std::time::Instant::now();
    let mut chain = FittedChain::fit_steps(&steps, &source)?;
    let (scored, classes) = read_predictions(chain.stream(&source)?, Some("test"))?;
    let predictions: Vec<(String, Scored)> = scored.into_iter().map(|(id, _, s)| (id, s)).collect();
    let eval = evaluate(&predictions.iter().map(|(_, s)| s.clone()).collect::<Vec<_>>(), &classes);
    let layers = chain
        .states()
        .last()
        .and_then(|s| serde_json::from_slice::<Value>(s).ok())
        .and_then(|v| serde_json::from_value::<Vec<usize>>(v["layer_sizes"].clone()).ok())
        .unwrap_or_default();
    Ok(Fitted {
        chain,
        eval,
        predictions,
        classes,
        layers,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Runs `dfr train`.
pub async fn train(ctx: &Context, args: TrainArgs) -> anyhow::Result<()> {
    check_output_file(&args.model, OutputFormat::Model, &ctx.workspace, args.force)?;
    let Some(ws) = ctx.existing_workspace().await? else {
        bail!(
            "no dataset named '{}': workspace {} has no catalog",
            args.dataset,
            ctx.workspace.display()
        );
    };
    let file = ws.dataset_file(&args.dataset).await;
    let objects = ws.objects(&args.dataset).await;
    ws.close().await;
    let (file, objects) = (file?, objects?);
    // The sensors exactly as the chain reads them, to be saved with the model.
    let sensors = sensors_from_schema(&open_panel_file(&file)?.schema())
        .map_err(|m| anyhow::anyhow!("{}: {m}", file.display()))?;
    let split = Arc::new(
        stratified_split(&objects, args.test_share, args.seed)
            .with_context(|| format!("dataset '{}'", args.dataset))?,
    );
    let plugins = ctx.discover_plugins();
    let spec = args.training.spec(args.features, args.hidden.clone(), args.seed);
    tracing::info!(
        "training {} and an MLP on '{}' (seed {}, {:.0} % held out)",
        args.features.name(),
        args.dataset,
        args.seed,
        100.0 * args.test_share
    );
    let fitted = fit_and_score(&plugins, &file, split, &spec)?;
    let (chain, eval, classes, seconds) =
        (fitted.chain, fitted.eval, fitted.classes, fitted.seconds);
    tracing::info!(
        "fitted {} stages in {seconds:.2} s; {} test objects scored, accuracy {:.1} %",
        chain.records().len(),
        eval.objects,
        100.0 * eval.accuracy
    );
    let description = json!({
        "features": args.features.name(), "seed": args.seed, "test_share": args.test_share,
        "timepoints": args.training.timepoints, "classes": classes, "test": eval, "seconds": seconds,
    });
    let schema = ModelSchema { sensors, timepoints: args.training.timepoints };
    let model = chain.to_model(&args.dataset, description.clone(), schema);
    write_model(&args.model, &model)?;
    tracing::info!("saved the model to {}", args.model.display());
    if args.json {
        let mut report = description;
        report["model"] = json!(args.model.display().to_string());
        report["dataset"] = json!(args.dataset);
        return output::json(&report);
    }
    print_evaluation(&args.dataset, args.features.name(), &eval);
    println!("saved model to {}", args.model.display());
    Ok(())
}

fn print_evaluation(dataset: &str, features: &str, e: &Evaluation) {
    println!(
        "{dataset} / {features}: {} test objects — accuracy {:.1} %, boundary 0.1 {:.1} %, boundary 0.2 {:.1} %, MSE {:.3}",
        e.objects,
        100.0 * e.accuracy,
        100.0 * e.boundary_01,
        100.0 * e.boundary_02,
        e.mse
    );
}

fn write_model(path: &Path, model: &SavedModel) -> anyhow::Result<()> {
    let cannot = || format!("cannot write {}", path.display());
    let temp = AtomicFile::create(path).with_context(cannot)?;
    serde_json::to_writer(std::io::BufWriter::new(temp.file()), model)?;
    temp.commit().with_context(cannot)
}

/// The objects of a panel source as record batches, one object per push.
struct SourceBatches {
    source: Box<dyn PanelSource>,
    builder: PanelBatchBuilder,
    schema: SchemaRef,
}

impl Iterator for SourceBatches {
    type Item = Result<RecordBatch, arrow::error::ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        while self.builder.rows() < 64 * 1024 {
            match self.source.next_object() {
                Ok(Some(o)) => self.builder.push(&o),
                Ok(None) => break,
                Err(e) => return Some(Err(arrow::error::ArrowError::ExternalError(Box::new(e)))),
            }
        }
        (self.builder.rows() > 0).then(|| Ok(self.builder.finish()))
    }
}

impl RecordBatchReader for SourceBatches {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

/// Runs `dfr predict`.
pub async fn predict(ctx: &Context, args: PredictArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.model)
        .with_context(|| format!("cannot read model {}", args.model.display()))?;
    let model: SavedModel = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a dfr model", args.model.display()))?;
    if model.format != MODEL_FORMAT {
        bail!(
            "{}: model format '{}', this dfr reads '{MODEL_FORMAT}'",
            args.model.display(),
            model.format
        );
    }
    let sensors = model.schema().with_context(|| args.model.display().to_string())?.sensors.clone();
    let plugins = ctx.discover_plugins();
    let mut chain = FittedChain::restore(&model, &plugins)
        .with_context(|| format!("cannot restore model {}", args.model.display()))?;
    tracing::info!(
        "restored the model {} (trained on '{}', {} steps)",
        args.model.display(),
        model.dataset,
        model.steps.len()
    );
    let format = args.format.map(sources::Format::from);
    let options = ImportOptions {
        id_column: args.id_column,
        label_column: args.label_column,
        time_column: args.time_column,
        split_column: args.split_column,
        // New recordings: their class is what is asked.
        label_optional: true,
        discrete: args.discrete,
    };
    let file = args.file.clone();
    let open = move || -> Result<Conformed, dfr_core::SourceError> {
        Conformed::new(sources::open(&file, format, &options)?, &sensors, &file)
    };
    // Check the whole file against the model's sensors first, so that a reading the model
    // cannot take is refused before anything is printed; then stream it once through the model.
    let started = std::time::Instant::now();
    let mut check = open()?;
    let mut objects = 0usize;
    while check.next_object()?.is_some() {
        objects += 1;
    }
    let sensors = check.sensors().to_vec();
    drop(check);
    tracing::info!(
        "validated {}: {objects} objects, {} sensors in {:.2} s",
        args.file.display(),
        sensors.len(),
        started.elapsed().as_secs_f64()
    );
    let started = std::time::Instant::now();
    let source = move || -> Result<BatchReader, String> {
        let source = open().map_err(|e| e.to_string())?;
        let builder = PanelBatchBuilder::new(&sensors);
        Ok(Box::new(SourceBatches {
            source: Box::new(source),
            builder,
            schema: panel_schema(&sensors),
        }))
    };
    let (scored, classes) = read_predictions(chain.stream(&source)?, None)?;
    tracing::info!(
        "classified {} objects in {:.2} s",
        scored.len(),
        started.elapsed().as_secs_f64()
    );
    // An empty label is an unknown one.
    fn label(s: &Scored) -> Option<&str> {
        (!s.label.trim().is_empty()).then_some(s.label.as_str())
    }
    if args.json {
        let rows: Vec<Value> = scored
            .iter()
            .map(|(id, _, s)| {
                let scores: Map<String, Value> =
                    classes.iter().cloned().zip(s.outputs.iter().map(|&x| json!(x))).collect();
                json!({"object_id": id, "label": label(s), "predicted": s.predicted, "scores": scores})
            })
            .collect();
        return output::json(&rows);
    }
    let mut table = output::table(["object_id", "label", "predicted", "score"]);
    for (id, _, s) in &scored {
        let best = s.outputs.iter().cloned().fold(f64::NAN, f64::max);
        let shown = label(s).unwrap_or("").to_string();
        table.add_row(vec![id.clone(), shown, s.predicted.clone(), format!("{best:.3}")]);
    }
    println!("{table}");
    let labelled: Vec<&Scored> =
        scored.iter().map(|(_, _, s)| s).filter(|s| label(s).is_some()).collect();
    if !labelled.is_empty() {
        let correct = labelled.iter().filter(|s| s.label == s.predicted).count();
        println!(
            "accuracy over the {} labelled of {} objects: {:.1} %",
            labelled.len(),
            scored.len(),
            100.0 * correct as f64 / labelled.len() as f64
        );
    }
    Ok(())
}
