//! Training a model (a feature set and a classifier fitted on a stratified split, scored on
//! its test part, saved with the sensors it reads) and classifying new recordings with it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{RecordBatch, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use dfr_core::PanelSource;
use dfr_core::atomic::AtomicFile;
use dfr_core::panel::{PanelBatchBuilder, panel_schema, sensors_from_schema};
use dfr_core::sources::conform::Conformed;
use dfr_core::sources::{self, Format, ImportOptions};
use dfr_host::evaluation::{Evaluation, Scored};
use dfr_host::pipeline::{FittedChain, MODEL_FORMAT, ModelSchema, SavedModel};
use dfr_host::plugin_host::Discovery;
use dfr_host::protocol::stratified_split;
use dfr_plugin_sdk::BatchReader;
use dfr_store::{Workspace, open_panel_file};
use serde_json::{Map, Value, json};

use crate::error::{AppError, Context as _, Result, bail};
use crate::features::{
    Classifier, DEFAULT_CLASSIFIER, FitSpec, PredictionRow, fit_and_score, parse_settings,
    read_predictions,
};
use crate::progress::Progress;

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainRequest {
    /// The dataset.
    pub dataset: String,
    /// The feature set, classifier and their parameters (`seed` is the split's).
    pub fit: FitSpec,
    /// The share of each class held out for testing.
    pub test_share: f64,
    /// Where the model is saved (JSON).
    pub model: PathBuf,
}

/// A trained and saved model's test scores.
#[derive(Debug)]
pub struct Trained {
    /// Scores on the test part.
    pub eval: Evaluation,
    /// What the model file describes (and `--json` prints).
    pub description: Value,
}

/// Trains, scores and saves a model.
pub async fn train(
    ws: &Workspace,
    plugins: &Discovery,
    request: &TrainRequest,
    progress: &dyn Progress,
) -> Result<Trained> {
    let file = ws.dataset_file(&request.dataset).await?;
    let objects = ws.objects(&request.dataset).await?;
    // The sensors exactly as the chain reads them, to be saved with the model.
    let sensors = sensors_from_schema(&open_panel_file(&file)?.schema())
        .map_err(|m| AppError::invalid(format!("{}: {m}", file.display())))?;
    let seed = request.fit.seed;
    let split = Arc::new(
        stratified_split(&objects, request.test_share, seed)
            .with_context(|| format!("dataset '{}'", request.dataset))?,
    );
    request.fit.classifier.check(plugins)?;
    progress.step(&format!(
        "training {} and {} on '{}' (seed {seed}, {:.0} % held out)",
        request.fit.features,
        request.fit.classifier.name,
        request.dataset,
        100.0 * request.test_share
    ));
    progress.start("training", None, "");
    let fitted = fit_and_score(plugins, &file, split, &request.fit);
    progress.finish();
    let fitted = fitted?;
    progress.step(&format!(
        "fitted {} stages in {:.2} s; {} test objects scored, accuracy {:.1} %",
        fitted.chain.records().len(),
        fitted.seconds,
        fitted.eval.objects,
        100.0 * fitted.eval.accuracy
    ));
    let timepoints = request.fit.options.timepoints;
    let description = json!({
        "features": request.fit.features.name(), "classifier": request.fit.classifier.name,
        "seed": seed, "test_share": request.test_share, "timepoints": timepoints,
        "classes": fitted.classes, "test": fitted.eval, "seconds": fitted.seconds,
    });
    let schema = ModelSchema { sensors, timepoints };
    let model = fitted.chain.to_model(&request.dataset, description.clone(), schema);
    write_model(&request.model, &model)?;
    progress.step(&format!("saved the model to {}", request.model.display()));
    Ok(Trained { eval: fitted.eval, description })
}

/// [`train`] on the workspace at `root`, opened for it and closed after (a missing catalog
/// said as the dataset missing).
pub async fn train_at(
    root: &Path,
    plugins: &Discovery,
    request: &TrainRequest,
    progress: &dyn Progress,
) -> Result<Trained> {
    let missing = format!("no dataset named '{}'", request.dataset);
    let ws = crate::workspace::holding(root, missing).await?;
    let trained = train(&ws, plugins, request, progress).await;
    ws.close().await;
    trained
}

fn write_model(path: &Path, model: &SavedModel) -> Result<()> {
    let cannot = || format!("cannot write {}", path.display());
    let temp = AtomicFile::create(path).with_context(cannot)?;
    serde_json::to_writer(std::io::BufWriter::new(temp.file()), model)?;
    temp.commit().with_context(cannot)
}

/// What to classify with which model.
#[derive(Debug, Clone)]
pub struct PredictRequest {
    /// A model saved by [`train`].
    pub model: PathBuf,
    /// The recordings (any format import reads; the label column optional).
    pub file: PathBuf,
    /// Its format (`None`: from its extension).
    pub format: Option<Format>,
    /// How its columns are read.
    pub options: ImportOptions,
}

/// The classified objects and the class order of their scores.
#[derive(Debug)]
pub struct Predicted {
    /// Each object's id, split and scores.
    pub rows: Vec<PredictionRow>,
    /// The classes, in score order.
    pub classes: Vec<String>,
}

impl Predicted {
    /// An object's label, `None` when it is empty (unknown).
    pub fn label(s: &Scored) -> Option<&str> {
        (!s.label.trim().is_empty()).then_some(s.label.as_str())
    }

    /// Each object as JSON: its id, label (`null` when unknown), predicted class and the
    /// scores keyed by class (what `dfr predict --json` prints).
    pub fn to_json(&self) -> Vec<Value> {
        self.rows
            .iter()
            .map(|(id, _, s)| {
                let scores: Map<String, Value> =
                    self.classes.iter().cloned().zip(s.outputs.iter().map(|&x| json!(x))).collect();
                json!({"object_id": id, "label": Predicted::label(s), "predicted": s.predicted, "scores": scores})
            })
            .collect()
    }

    /// An object's highest score (NaN when it has none).
    pub fn best_score(s: &Scored) -> f64 {
        s.outputs.iter().copied().fold(f64::NAN, f64::max)
    }

    /// How many objects have a label, and the share of those predicted right (`None` when
    /// none has one).
    pub fn labelled_accuracy(&self) -> Option<(usize, f64)> {
        let labelled: Vec<_> =
            self.rows.iter().map(|(_, _, s)| s).filter(|s| Predicted::label(s).is_some()).collect();
        let correct = labelled.iter().filter(|s| s.label == s.predicted).count();
        (!labelled.is_empty()).then(|| (labelled.len(), correct as f64 / labelled.len() as f64))
    }
}

/// The classifiers named (the stock one when none is), each once, each with `params`.
pub fn classifiers(names: &[String], params: &Map<String, Value>) -> Vec<Classifier> {
    let mut out: Vec<Classifier> = Vec::new();
    if names.is_empty() {
        out.push(Classifier { name: DEFAULT_CLASSIFIER.to_string(), params: params.clone() });
    }
    for name in names.iter().map(|n| n.trim()) {
        if !out.iter().any(|c| c.name == name) {
            out.push(Classifier { name: name.to_string(), params: params.clone() });
        }
    }
    out
}

/// The classifiers named (see [`classifiers`]) with the parameters given: the `KEY=VALUE`
/// settings (`--set`, [`parse_settings`]), and over them the parameters a front end has flags
/// for (`given`, a JSON object; a null is a flag not given, so the plugin's default holds).
pub fn classifiers_given(
    names: &[String],
    settings: &[String],
    given: Value,
) -> Result<Vec<Classifier>> {
    let mut params = parse_settings(settings)?;
    for (name, value) in given.as_object().into_iter().flatten() {
        if !value.is_null() {
            params.insert(name.clone(), value.clone());
        }
    }
    Ok(classifiers(names, &params))
}

/// The one classifier of a model (a model has one; several named is an error).
pub fn single(mut classifiers: Vec<Classifier>) -> Result<Classifier> {
    if classifiers.len() != 1 {
        bail!("--classifier: a model has one classifier (got {})", classifiers.len());
    }
    Ok(classifiers.remove(0))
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

/// Reads and restores a saved model: its format and schema checked, every plugin found by name
/// and version and given its fitted state. Returns the model, the sensors its input must have
/// and the chain (what `predict` and `dfr watch` classify with).
pub fn load(
    path: &Path,
    plugins: &Discovery,
) -> Result<(SavedModel, Vec<dfr_core::SensorMeta>, FittedChain)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read model {}", path.display()))?;
    let model: SavedModel = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a dfr model", path.display()))?;
    if model.format != MODEL_FORMAT {
        bail!(
            "{}: model format '{}', this dfr reads '{MODEL_FORMAT}'",
            path.display(),
            model.format
        );
    }
    let sensors = model.schema().with_context(|| path.display().to_string())?.sensors.clone();
    let chain = FittedChain::restore(&model, plugins)
        .with_context(|| format!("cannot restore model {}", path.display()))?;
    Ok((model, sensors, chain))
}

/// Classifies the recordings of a file with a saved model: the whole file is checked against
/// the model's sensors first, so a reading the model cannot take is refused before any output.
pub fn predict(
    plugins: &Discovery,
    request: &PredictRequest,
    progress: &dyn Progress,
) -> Result<Predicted> {
    let path = &request.model;
    let (model, sensors, mut chain) = load(path, plugins)?;
    progress.step(&format!(
        "restored the model {} (trained on '{}', {} steps)",
        path.display(),
        model.dataset,
        model.steps.len()
    ));
    let (format, mut options) = (request.format, request.options.clone());
    // New recordings: their class is what is asked.
    options.label_optional = true;
    let file = request.file.clone();
    let open = move || -> std::result::Result<Conformed, dfr_core::SourceError> {
        Conformed::new(sources::open(&file, format, &options)?, &sensors, &file)
    };
    let started = std::time::Instant::now();
    let mut check = open()?;
    let mut objects = 0usize;
    while check.next_object()?.is_some() {
        objects += 1;
    }
    let sensors = check.sensors().to_vec();
    drop(check);
    progress.step(&format!(
        "validated {}: {objects} objects, {} sensors in {:.2} s",
        request.file.display(),
        sensors.len(),
        started.elapsed().as_secs_f64()
    ));
    let started = std::time::Instant::now();
    let source = move || -> std::result::Result<BatchReader, String> {
        let source = open().map_err(|e| e.to_string())?;
        let builder = PanelBatchBuilder::new(&sensors);
        Ok(Box::new(SourceBatches {
            source: Box::new(source),
            builder,
            schema: panel_schema(&sensors),
        }))
    };
    let (rows, classes) = read_predictions(chain.stream(&source)?, None)?;
    progress.step(&format!(
        "classified {} objects in {:.2} s",
        rows.len(),
        started.elapsed().as_secs_f64()
    ));
    Ok(Predicted { rows, classes })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classifiers_are_the_stock_one_or_each_named_once_with_the_parameters() {
        let params: Map<String, Value> = [("epochs".to_string(), json!(5))].into_iter().collect();
        let stock = classifiers(&[], &params);
        assert_eq!(stock.len(), 1);
        assert_eq!((stock[0].name.as_str(), &stock[0].params), (DEFAULT_CLASSIFIER, &params));
        let named = classifiers(&["ridge".into(), " logistic".into(), "ridge".into()], &params);
        let names: Vec<_> = named.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["ridge", "logistic"]);
        assert!(named.iter().all(|c| c.params["epochs"] == 5));
    }

    #[test]
    fn flags_override_settings_and_a_flag_not_given_passes_nothing() {
        let set = ["epochs=3".to_string(), "optimizer=adam".to_string()];
        let given = json!({"epochs": 7, "tol": null, "learning_rate": 0.1});
        let c = single(classifiers_given(&[], &set, given).expect("parsed")).expect("one");
        assert_eq!(c.name, DEFAULT_CLASSIFIER);
        assert_eq!(
            c.params,
            json!({"epochs": 7, "optimizer": "adam", "learning_rate": 0.1})
                .as_object()
                .cloned()
                .expect("an object")
        );
        let two = classifiers_given(&["mlp".into(), "ridge".into()], &[], json!({})).expect("two");
        let e = single(two).expect_err("a model has one");
        assert!(e.to_string().contains("one classifier (got 2)"), "{e}");
        assert!(classifiers_given(&[], &["epochs".into()], json!({})).is_err());
    }

    #[tokio::test]
    async fn training_in_a_folder_with_no_catalog_names_the_dataset_and_saves_nothing() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let model = dir.path().join("m.json");
        let request = TrainRequest {
            dataset: "bm".into(),
            fit: FitSpec {
                features: crate::features::Features::parse("raw").expect("a stock set"),
                options: crate::features::FeatureOptions {
                    timepoints: 10,
                    resample: "pick".into(),
                    theta: None,
                },
                classifier: Classifier::named(DEFAULT_CLASSIFIER),
                hidden: None,
                seed: 0,
            },
            test_share: 0.25,
            model: model.clone(),
        };
        let none = Discovery::search(&[]);
        let e = train_at(dir.path(), &none, &request, &crate::progress::NoProgress)
            .await
            .expect_err("no catalog");
        assert!(e.to_string().starts_with("no dataset named 'bm': workspace"), "{e}");
        assert!(!model.exists() && !dir.path().join("catalog.sqlite").exists());
    }

    #[test]
    fn the_best_score_is_the_highest_output() {
        let s = Scored { label: "a".into(), predicted: "b".into(), outputs: vec![0.2, 0.7, 0.1] };
        assert_eq!(Predicted::best_score(&s), 0.7);
        let none = Scored { outputs: vec![], ..s };
        assert!(Predicted::best_score(&none).is_nan());
    }
}
