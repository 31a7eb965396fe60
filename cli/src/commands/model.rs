//! `dfr train DATASET` (fit a feature set and a classifier on a stratified split, report the
//! test scores, save the model) and `dfr predict MODEL FILE` (classify new recordings with
//! it); the work is `dfr_app::model`.

use std::path::PathBuf;

use clap::Args;
use dfr_app::features::{Classifier, Features, FitSpec};
use dfr_app::model::{
    PredictRequest, Predicted, TrainRequest, classifiers_given, predict, train_at,
};
use dfr_host::pipeline_file::DEFAULT_TEST_SHARE;
use dfr_store::{OutputFormat, check_output_file};
use serde_json::json;

use super::Context;
use crate::output;
use crate::progress::Bars;

/// Options of `dfr train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The dataset.
    dataset: String,
    /// The features the classifier learns from: raw, pca, dfr, dfr+raw, summary, summary+raw,
    /// or NAME=FILE.toml (`[[stage]]` tables, the normaliser first, ending in features or
    /// trends).
    #[arg(long, default_value = "dfr")]
    features: String,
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
    #[arg(long, default_value_t = DEFAULT_TEST_SHARE)]
    test_share: f64,
    /// Hidden layer sizes, e.g. `60` or `60,30` (Weka's wildcards a, i, o, t, or a share of the
    /// inputs such as `0.7i`); the network may have at most 100,000,000 weights. Default: half
    /// the inputs for raw and PCA, 0.7 × the inputs for the trend sets.
    #[arg(long)]
    hidden: Option<String>,
    #[command(flatten)]
    training: TrainingOptions,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// How the feature sets are built and the classifier trained (shared by `train` and
/// `experiment`). The classifier's parameters default to what the plugin declares
/// (`dfr plugins` lists them); only those given are passed, and the host checks them.
#[derive(Debug, Clone, Args)]
pub struct TrainingOptions {
    #[command(flatten)]
    pub stages: super::features::StageFlags,
    /// The classifier plugin (for `experiment`, a comma-separated list); default mlp.
    #[arg(long, value_delimiter = ',')]
    pub classifier: Vec<String>,
    /// A parameter of the classifier, KEY=VALUE (the value read as JSON, else as text);
    /// repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Training epochs, 1 to 1,000,000 (default: the plugin's).
    #[arg(long)]
    pub epochs: Option<i64>,
    /// Early stopping: end training once the epoch's mean loss has not improved on the best
    /// by more than this for 10 epochs (scikit-learn's rule); 0 trains every epoch (default:
    /// the plugin's).
    #[arg(long)]
    pub tol: Option<f64>,
    /// Learning rate; training that diverges (a loss that is not finite, or a weight beyond
    /// ±1e100) stops with an error naming it (default: the plugin's).
    #[arg(long)]
    pub learning_rate: Option<f64>,
    /// sgd (with momentum) or adam (default: the plugin's).
    #[arg(long)]
    pub optimizer: Option<String>,
}

impl TrainingOptions {
    /// The classifiers asked for (the stock MLP if none), each with the parameters given.
    pub fn classifiers(&self) -> anyhow::Result<Vec<Classifier>> {
        let flags = json!({"epochs": self.epochs, "tol": self.tol,
            "learning_rate": self.learning_rate, "optimizer": self.optimizer});
        Ok(classifiers_given(&self.classifier, &self.set, flags)?)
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
    #[command(flatten)]
    columns: super::import::Columns,
    /// Print a JSON array instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `dfr train`.
pub async fn train_command(ctx: &Context, args: TrainArgs) -> anyhow::Result<()> {
    check_output_file(&args.model, OutputFormat::Model, &ctx.workspace, args.force)?;
    let features = Features::parse(&args.features)?;
    let classifier = dfr_app::model::single(args.training.classifiers()?)?;
    let plugins = ctx.discover_plugins();
    let request = TrainRequest {
        dataset: args.dataset.clone(),
        fit: FitSpec {
            features,
            options: args.training.stages.options(&plugins)?,
            classifier,
            hidden: args.hidden.clone(),
            seed: args.seed,
        },
        test_share: args.test_share,
        model: args.model.clone(),
    };
    let trained = train_at(&ctx.workspace, &plugins, &request, &Bars::default()).await?;
    if args.json {
        let mut report = trained.description;
        report["model"] = json!(args.model.display().to_string());
        report["dataset"] = json!(args.dataset);
        return output::json(&report);
    }
    let (dataset, features) = (&args.dataset, request.fit.features.name());
    println!("{dataset} / {features}: {}", output::scores(&trained.eval, "test objects"));
    println!("saved model to {}", args.model.display());
    Ok(())
}

/// Runs `dfr predict`.
pub async fn predict_command(ctx: &Context, args: PredictArgs) -> anyhow::Result<()> {
    let request = PredictRequest {
        model: args.model.clone(),
        file: args.file.clone(),
        format: args.columns.format,
        options: args.columns.options(true),
    };
    let plugins = ctx.discover_plugins();
    let predicted = predict(&plugins, &request, &Bars::default())?;
    if args.json {
        return output::json(&predicted.to_json());
    }
    let mut table = output::table(["object_id", "label", "predicted", "score"]);
    for (id, _, s) in &predicted.rows {
        let shown = Predicted::label(s).unwrap_or("").to_string();
        let best = format!("{:.3}", Predicted::best_score(s));
        table.add_row(vec![id.clone(), shown, s.predicted.clone(), best]);
    }
    println!("{table}");
    if let Some((labelled, accuracy)) = predicted.labelled_accuracy() {
        println!(
            "accuracy over the {labelled} labelled of {} objects: {:.1} %",
            predicted.rows.len(),
            100.0 * accuracy
        );
    }
    Ok(())
}
