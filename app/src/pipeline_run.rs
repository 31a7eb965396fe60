//! Running a pipeline file — a dataset and a chain of stages by plugin name, any plugin on the
//! search path — as a recorded run.
//!
//! The caller validates the whole pipeline first (the file, every stage instantiated with its
//! parameters, the chain's table kinds) and [`prepare`] checks the dataset and the split, so
//! that a pipeline that fails validation leaves the workspace exactly as it was. Then the run is
//! recorded, the chain is fitted stage by stage and streamed into `runs/<id>/output.parquet`
//! (and `out`), a classifier's predictions are scored on the test split, trends are summarised
//! as they stream past (what trend queries and figures read, as for mining), and the run is
//! committed, or marked failed with the error.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use arrow::array::{AsArray, RecordBatch, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use dfr_core::Split;
use dfr_host::evaluation::{Evaluation, evaluate};
use dfr_host::pipeline::{FittedChain, Step};
use dfr_host::pipeline_file::{PipelineFile, ResolvedPipeline, SplitSpec};
use dfr_host::plugin_host::Discovery;
use dfr_host::protocol::{PivotKind, WithSplit};
use dfr_plugin_sdk::{BatchReader, TableKind};
use dfr_store::{
    NewRun, OutputFormat, TrendSummariser, Workspace, check_output_file, open_panel_file,
    write_table_file,
};
use serde_json::{Value, json};

use crate::error::{AppError, Result};
use crate::features::read_predictions;
use crate::progress::{Progress, StageProgress};
use crate::runs::{PIPELINE_OUTPUT, RUN_SUMMARIES, Run};

/// What `dfr run` asks for: a pipeline file, checked only or run.
#[derive(Debug, Clone, Default)]
pub struct RunRequest {
    /// The pipeline file.
    pub pipeline: PathBuf,
    /// Every stage in a child process (as `isolate = true` on each).
    pub isolate: bool,
    /// Only validate the pipeline and make its plan; nothing runs, nothing is written.
    pub check: bool,
    /// Also write the chain's output table here (.csv or .parquet).
    pub out: Option<PathBuf>,
    /// Replace `out` if it exists.
    pub force: bool,
}

/// What a pipeline file gave: its plan (checked only), or a finished run.
#[derive(Debug)]
pub enum RunOutcome {
    /// The plan of a valid pipeline ([`check_json`]).
    Checked(Value),
    /// The recorded run.
    Ran(PipelineRun),
}

/// Reads the pipeline file, validates it whole (every stage with its parameters, the chain's
/// kinds, the dataset and the split in the workspace at `root`) before anything is written,
/// then runs it as a recorded run, or with `check` makes its plan only. Returns the file read
/// with what it gave.
pub async fn run_file(
    root: &Path,
    plugins: &Discovery,
    request: &RunRequest,
    progress: &dyn Progress,
) -> Result<(PipelineFile, RunOutcome)> {
    if let Some(out) = &request.out {
        check_output_file(out, OutputFormat::Table, root, request.force)?;
    }
    let mut file = PipelineFile::read(&request.pipeline)?;
    if request.isolate {
        file.isolate_all();
    }
    let resolved = file.resolve(plugins, TableKind::Panel)?;
    let Some(ws) = Workspace::open_existing(root).await? else {
        return Err(file
            .dataset_error(format!(
                "no such dataset: workspace {} has no catalog (import or simulate one first)",
                root.display()
            ))
            .into());
    };
    let outcome = async {
        let prepared = prepare(&ws, &file).await?;
        if request.check {
            return Ok(RunOutcome::Checked(check_json(&file, &resolved, prepared.objects)));
        }
        run_pipeline(&ws, &file, &resolved, &prepared, request.out.as_deref(), progress)
            .await
            .map(RunOutcome::Ran)
    }
    .await;
    ws.close().await;
    Ok((file, outcome?))
}

/// The panel a pipeline reads, each time it is opened.
type Source = Arc<dyn Fn() -> std::result::Result<BatchReader, String> + Send + Sync>;

/// A pipeline whose dataset and split were checked against the workspace.
pub struct Prepared {
    source: Source,
    /// The dataset's objects.
    pub objects: usize,
    content_hash: String,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared").field("objects", &self.objects).finish()
    }
}

/// Checks what the pipeline reads against the workspace — the dataset, its split — before
/// anything is written.
pub async fn prepare(ws: &Workspace, file: &PipelineFile) -> Result<Prepared> {
    let summary = ws.require(file.dataset()).await.map_err(|e| file.dataset_error(e))?;
    let path = ws.dataset_file(file.dataset()).await.map_err(|e| file.dataset_error(e))?;
    let objects = ws.objects(file.dataset()).await.map_err(|e| file.dataset_error(e))?;
    let split = file.split_map(&objects)?.map(Arc::new);
    if let Some(split) = &split
        && !split.values().any(|s| *s == Split::Train)
    {
        return Err(file.split_error("no object is in the train split").into());
    }
    if *file.split() == SplitSpec::Dataset {
        let detail = ws.detail(file.dataset()).await?;
        if detail.class_counts.iter().all(|c| c.train == 0) {
            return Err(file
                .split_error(
                    "method = \"dataset\" keeps the split the dataset was imported with, but no \
                     object of it has split = train (give a stratified [split] instead)",
                )
                .into());
        }
    }
    let source = move || -> std::result::Result<BatchReader, String> {
        let reader = open_panel_file(&path).map_err(|e| e.to_string())?;
        Ok(match &split {
            Some(split) => Box::new(WithSplit::new(reader, split.clone())),
            None => reader,
        })
    };
    Ok(Prepared {
        source: Arc::new(source),
        objects: objects.len(),
        content_hash: summary.content_hash,
    })
}

/// A finished pipeline run.
#[derive(Debug)]
pub struct PipelineRun {
    /// The run's id.
    pub id: i64,
    /// The run as JSON (what `--json` prints; its `outputs` are the catalog's).
    pub report: Value,
    /// The test split's scores, for a chain ending in a classifier.
    pub scores: Option<Evaluation>,
    /// Rows and objects of the output.
    pub rows: u64,
    /// Objects of the output.
    pub objects: u64,
}

/// Runs a checked pipeline: records the run, fits and streams the chain into the run's folder
/// (and `out`), scores a classifier's predictions on the test split, summarises trends, and
/// commits the run — or marks it failed (keeping no files), naming the stage and its line when
/// the error came from one.
pub async fn run_pipeline(
    ws: &Workspace,
    file: &PipelineFile,
    resolved: &ResolvedPipeline,
    prepared: &Prepared,
    out: Option<&Path>,
    progress: &dyn Progress,
) -> Result<PipelineRun> {
    let (plugins, parameters) = resolved.catalog_json();
    let seed = match file.split() {
        SplitSpec::Stratified { seed, .. } => file.seed().or(Some(*seed)),
        _ => file.seed(),
    };
    let seed = seed
        .map(i64::try_from)
        .transpose()
        .map_err(|_| AppError::invalid("the seed is too large"))?;
    let started = Instant::now();
    let run = Run::start(
        ws,
        &NewRun {
            kind: "pipeline",
            dataset: file.dataset(),
            dataset_hash: &prepared.content_hash,
            parameters: &parameters,
            plugins: &plugins,
            pipeline: Some(file.text()),
            seed,
        },
    )
    .await?;
    let run_id = run.id();
    let output_kind = resolved.output_kind(TableKind::Panel);
    let source = prepared.source.clone();
    let source = move || source();
    let outcome = match execute(&run, resolved, &source, output_kind, out, progress) {
        Ok(mut done) => match done.summariser.take() {
            Some(summariser) => {
                summariser.finish(ws, run_id).await.map(|_| done).map_err(Into::into)
            }
            None => Ok(done),
        },
        Err(e) => Err(e),
    };
    let outcome = match outcome {
        Ok(done) => done,
        Err(e) => {
            let e = match file.locate(&e.to_string()) {
                Some((position, stage, at)) => AppError::Context {
                    context: format!("{at}: stage {position} ('{}')", stage.plugin),
                    source: Box::new(e),
                },
                None => e,
            };
            let id = run.id();
            let e = run.fail(e).await;
            // The run's own words: "run N (FILE) failed: …".
            let e = match e {
                AppError::Context { source, .. } => *source,
                other => other,
            };
            return Err(AppError::Context {
                context: format!("run {id} ({}) failed", file.path().display()),
                source: Box::new(e),
            });
        }
    };
    let seconds = started.elapsed().as_secs_f64();
    let report = report(run_id, file, resolved, &outcome, output_kind, out, seconds);
    // Seconds per stage (its fit; 0 for a stage that is not fitted), then the one streaming pass
    // of the fitted chain that writes the output, where stages that are not fitted do their work.
    let stage_seconds: Vec<Value> = outcome
        .chain
        .records()
        .iter()
        .map(|r| json!({"name": r.name, "seconds": r.fit_seconds}))
        .collect();
    let timings = json!({
        "stages": stage_seconds,
        "stream": outcome.stream_seconds,
        "total": seconds,
    });
    let metrics: Vec<(&str, f64)> = outcome
        .scores
        .as_ref()
        .map(|e| {
            vec![
                ("accuracy", e.accuracy),
                ("boundary_0.1", e.boundary_01),
                ("boundary_0.2", e.boundary_02),
                ("mse", e.mse),
            ]
        })
        .unwrap_or_default();
    run.finish(&timings, &report["outputs"], &metrics).await?;
    Ok(PipelineRun {
        id: run_id,
        report,
        scores: outcome.scores,
        rows: outcome.rows,
        objects: outcome.objects,
    })
}

/// What a finished run produced.
#[derive(Debug)]
struct Outcome {
    chain: FittedChain,
    rows: u64,
    objects: u64,
    stored: String,
    stream_seconds: f64,
    scores: Option<Evaluation>,
    /// For trends: their summaries, to be stored with the run.
    summariser: Option<TrendSummariser>,
}

/// Fits the chain, streams its output into the run's folder (and `out`), and scores a
/// classifier's predictions on the test rows.
fn execute(
    run: &Run<'_>,
    resolved: &ResolvedPipeline,
    source: &dyn Fn() -> std::result::Result<BatchReader, String>,
    output_kind: TableKind,
    out: Option<&Path>,
    progress: &dyn Progress,
) -> Result<Outcome> {
    let total = resolved.stages.len();
    let mut observer = StageProgress { progress, total };
    let mut chain = FittedChain::fit_steps_observed(&resolved.steps, source, &mut observer)?;
    let stored = run.file(PIPELINE_OUTPUT);
    let streamed = Instant::now();
    progress.start(&format!("streaming {total} stages into {PIPELINE_OUTPUT}"), None, "objects");
    let summariser = match output_kind {
        TableKind::Trends => Some(TrendSummariser::create(&run.file(RUN_SUMMARIES))?),
        _ => None,
    };
    let mut reader =
        Counting { inner: chain.stream(source)?, progress, last: None, objects: 0, summariser };
    let rows = write_table_file(&stored, &mut reader);
    progress.finish();
    let rows = rows?;
    let stream_seconds = streamed.elapsed().as_secs_f64();
    progress.step(&format!(
        "streamed {} objects ({rows} rows) through {total} stages into {} in {stream_seconds:.2} s",
        reader.objects,
        stored.display()
    ));
    if let Some(out) = out {
        // The stored file again, rather than a second pass through every stage.
        write_table_file(out, &mut open_panel_file(&stored)?)?;
    }
    let scores = match output_kind {
        TableKind::Predictions => score(&stored)?,
        _ => None,
    };
    let relative = run.relative(&stored);
    Ok(Outcome {
        chain,
        rows,
        objects: reader.objects,
        stored: relative,
        stream_seconds,
        scores,
        summariser: reader.summariser.take(),
    })
}

/// The scores of the predictions stored at `path` on their test rows (`None` without any).
fn score(path: &Path) -> Result<Option<Evaluation>> {
    let (rows, classes) = read_predictions(open_panel_file(path)?, Some("test"))?;
    if rows.is_empty() {
        return Ok(None);
    }
    let scored: Vec<_> = rows.into_iter().map(|(_, _, s)| s).collect();
    Ok(Some(evaluate(&scored, &classes)))
}

/// The run as JSON: what `--json` prints and the catalog's `outputs`.
fn report(
    run_id: i64,
    file: &PipelineFile,
    resolved: &ResolvedPipeline,
    outcome: &Outcome,
    kind: TableKind,
    out: Option<&Path>,
    seconds: f64,
) -> Value {
    let fitted: Vec<bool> = resolved.stages.iter().map(|s| s.plugin.metadata().fitted).collect();
    let stages: Vec<Value> = outcome
        .chain
        .records()
        .iter()
        .enumerate()
        .map(|(i, r)| {
            json!({
                "position": i + 1, "name": r.name, "version": r.version, "sha256": r.sha256,
                "path": r.path, "params": r.params, "fitted": fitted.get(i).copied().unwrap_or(false),
                "seconds": r.fit_seconds, "state_bytes": r.state_bytes,
            })
        })
        .collect();
    let step_names: Vec<String> = resolved.steps.iter().map(step_name).collect();
    let mut files = vec![json!(outcome.stored)];
    if let Some(out) = out {
        files.push(json!(out.display().to_string()));
    }
    let mut outputs = json!({
        "kind": kind.name(), "rows": outcome.rows, "objects": outcome.objects, "files": files,
        "steps": step_names,
    });
    if kind == TableKind::Trends {
        // Beside the output, what `dfr trends` and `dfr plot` read (class trends: the catalog).
        outputs["summaries"] = json!(format!("runs/{run_id}/{RUN_SUMMARIES}"));
    }
    let metrics = match &outcome.scores {
        Some(e) => {
            outputs["test_objects"] = json!(e.objects);
            json!({
                "accuracy": e.accuracy, "boundary_0.1": e.boundary_01,
                "boundary_0.2": e.boundary_02, "mse": e.mse,
            })
        }
        None => json!({}),
    };
    outputs["metrics"] = metrics.clone();
    json!({
        "run": run_id, "status": "done", "pipeline": file.path().display().to_string(),
        "description": file.description(), "dataset": file.dataset(), "seed": file.seed(),
        "split": file.split().to_json(), "stages": stages, "outputs": outputs,
        "metrics": metrics, "seconds": seconds,
    })
}

/// `--check`: the validated plan as JSON, without running it.
pub fn check_json(file: &PipelineFile, resolved: &ResolvedPipeline, objects: usize) -> Value {
    let stages: Vec<Value> = resolved
        .stages
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let meta = s.plugin.metadata();
            json!({
                "position": i + 1, "line": s.line, "name": meta.name, "version": meta.version,
                "sha256": s.plugin.sha256(), "path": s.plugin.path().display().to_string(),
                "params": s.params, "fitted": meta.fitted, "input": meta.input.name(),
                "output": meta.output.name(),
            })
        })
        .collect();
    let steps: Vec<String> = resolved.steps.iter().map(step_name).collect();
    let output = resolved.output_kind(TableKind::Panel);
    json!({
        "pipeline": file.path().display().to_string(), "valid": true,
        "dataset": file.dataset(), "objects": objects, "seed": file.seed(),
        "split": file.split().to_json(), "stages": stages, "steps": steps,
        "output": output.name(),
    })
}

/// How a pipeline splits its dataset, in words (what a plan shows of it).
pub fn split_description(split: &SplitSpec) -> String {
    match split {
        SplitSpec::AllTrain => "no split (every object is train)".to_string(),
        SplitSpec::Dataset => "the dataset's own split".to_string(),
        SplitSpec::Stratified { test_share, seed } => {
            format!("stratified split (test share {test_share}, seed {seed})")
        }
    }
}

/// A step as the run's outputs list it: the plugin's name, or the host's pivot.
fn step_name(step: &Step) -> String {
    match step {
        Step::Plugin(spec) => spec.plugin.metadata().name.clone(),
        Step::Pivot(PivotKind::Panel) => "pivot(panel)".into(),
        Step::Pivot(PivotKind::Trends) => "pivot(trends)".into(),
        _ => "join".into(),
    }
}

/// Counts the objects of the chain's output as it streams past, for the progress bar and the
/// run's outputs (every table kind starts with `object_id`, grouped by object), and hands
/// trends to their summariser on the way.
struct Counting<'p> {
    inner: BatchReader,
    progress: &'p dyn Progress,
    last: Option<String>,
    objects: u64,
    summariser: Option<TrendSummariser>,
}

impl Iterator for Counting<'_> {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let item = self.inner.next()?;
        if let Ok(batch) = &item
            && let Some(ids) = batch.columns().first().and_then(|c| c.as_string_opt::<i32>())
        {
            for id in ids.iter().flatten() {
                if self.last.as_deref() != Some(id) {
                    self.last = Some(id.to_string());
                    self.objects += 1;
                }
            }
            self.progress.advance(self.objects);
        }
        if let (Ok(batch), Some(summariser)) = (&item, self.summariser.as_mut())
            && let Err(e) = summariser.observe(batch)
        {
            return Some(Err(e));
        }
        Some(item)
    }
}

impl RecordBatchReader for Counting<'_> {
    fn schema(&self) -> SchemaRef {
        self.inner.schema()
    }
}

#[cfg(test)]
mod tests {
    use arrow::array::{ArrayRef, Float32Array, LargeStringArray, RecordBatchIterator};
    use arrow::datatypes::{DataType, Field, Schema};

    use super::*;

    #[test]
    fn predictions_of_any_text_and_float_types_are_scored() {
        let text = |v: &[&str]| Arc::new(LargeStringArray::from(v.to_vec())) as ArrayRef;
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::LargeUtf8, true),
            Field::new("label", DataType::LargeUtf8, true),
            Field::new("split", DataType::LargeUtf8, true),
            Field::new("predicted", DataType::LargeUtf8, true),
            Field::new("a", DataType::Float32, true),
            Field::new("b", DataType::Float32, true),
        ]));
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![
                text(&["o1", "o2", "o3"]),
                text(&["a", "b", "b"]),
                text(&["test", "test", "train"]),
                text(&["a", "a", "b"]),
                Arc::new(Float32Array::from(vec![1.0, 0.5, 0.0])),
                Arc::new(Float32Array::from(vec![0.0, 0.5, 1.0])),
            ],
        )
        .expect("batch");
        let reader = RecordBatchIterator::new([Ok(batch)], schema);
        let (rows, classes) = read_predictions(Box::new(reader), Some("test")).expect("reads");
        assert_eq!(classes, ["a", "b"]);
        let e = evaluate(&rows.into_iter().map(|(_, _, s)| s).collect::<Vec<_>>(), &classes);
        assert_eq!(e.objects, 2);
        assert_eq!(e.accuracy, 0.5);
        assert_eq!(e.boundary_01, 0.5);
    }

    #[test]
    fn each_split_is_said_in_words() {
        let stratified = SplitSpec::Stratified { test_share: 0.25, seed: 3 };
        assert_eq!(split_description(&stratified), "stratified split (test share 0.25, seed 3)");
        assert_eq!(split_description(&SplitSpec::Dataset), "the dataset's own split");
        assert!(split_description(&SplitSpec::AllTrain).starts_with("no split"));
    }

    #[test]
    fn a_table_too_narrow_for_predictions_is_an_error() {
        let schema = Arc::new(Schema::new(vec![Field::new("object_id", DataType::Utf8, true)]));
        let batches = Vec::<std::result::Result<RecordBatch, ArrowError>>::new();
        let reader = RecordBatchIterator::new(batches, schema);
        assert!(read_predictions(Box::new(reader), Some("test")).is_err());
    }
}
