//! `dfr run PIPELINE.toml`: run a pipeline file — a dataset and a chain of stages by plugin
//! name, any plugin on the search path — and record the run in the catalog.
//!
//! The whole pipeline is validated first (the file, every stage instantiated with its
//! parameters, the chain's table kinds, the dataset, the split, `--out`), so that a pipeline
//! that fails validation leaves the workspace exactly as it was. Then a `running` row is
//! written, the chain is fitted stage by stage and streamed into `runs/<id>/output.parquet`
//! (and `--out`), a classifier's predictions are scored on the test split, trends are
//! summarised as they stream past (what `dfr trends` and `dfr plot` read, as for `dfr mine`),
//! and the row is completed as `done`, or marked `failed` with the error.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context as _, bail};
use arrow::array::{ArrayRef, AsArray, RecordBatch, RecordBatchReader};
use arrow::compute::cast;
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use arrow::error::ArrowError;
use clap::Args;
use dfr_core::Split;
use dfr_host::evaluation::{Evaluation, evaluate};
use dfr_host::pipeline::{ChainObserver, FittedChain, Step};
use dfr_host::pipeline_file::{PipelineFile, ResolvedPipeline, SplitSpec};
use dfr_host::protocol::{PivotKind, WithSplit};
use dfr_plugin_sdk::{BatchReader, TableKind};
use dfr_store::{
    NewRun, OutputFormat, PIPELINE_OUTPUT, RUN_SUMMARIES, TrendSummariser, Workspace,
    check_output_file, open_panel_file, write_table_file,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};

use super::Context;
use super::model::read_predictions;
use crate::output;
use crate::progress;

/// The file each run keeps its output in, under `runs/<id>/`.
const OUTPUT_FILE: &str = PIPELINE_OUTPUT;

/// Options of `dfr run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The pipeline file (TOML: a dataset, an optional [split], and [[stage]] tables; see
    /// docs/pipelines.md).
    pipeline: PathBuf,
    /// Also write the chain's output table to this file (.csv or .parquet).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Replace the `--out` file if it exists.
    #[arg(long)]
    force: bool,
    /// Only validate the pipeline (file, plugins, parameters, kinds, dataset, split) and print
    /// its plan; nothing runs and nothing is written.
    #[arg(long)]
    check: bool,
    /// Print one JSON object (run, status, stages, outputs, metrics) instead of text.
    #[arg(long)]
    json: bool,
    /// Run every stage in a child process exchanging Arrow IPC with dfr, so that a plugin that
    /// crashes gives an error naming it (a stage can also say `isolate = true`).
    #[arg(long)]
    isolate: bool,
}

/// Runs `dfr run`.
pub async fn run(ctx: &Context, args: RunArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        check_output_file(out, OutputFormat::Table, &ctx.workspace, args.force)?;
    }
    let mut file = PipelineFile::read(&args.pipeline)?;
    if args.isolate {
        file.isolate_all();
    }
    let plugins = ctx.discover_plugins();
    let resolved = file.resolve(&plugins, TableKind::Panel)?;
    let Some(ws) = ctx.existing_workspace().await? else {
        return Err(file
            .dataset_error(format!(
                "no such dataset: workspace {} has no catalog (import or simulate one first)",
                ctx.workspace.display()
            ))
            .into());
    };
    let result = run_in(&ws, &file, resolved, &args).await;
    ws.close().await;
    result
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

async fn run_in(
    ws: &Workspace,
    file: &PipelineFile,
    resolved: ResolvedPipeline,
    args: &RunArgs,
) -> anyhow::Result<()> {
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
    if args.check {
        return print_check(file, &resolved, objects.len(), args.json);
    }
    let source = move || -> Result<BatchReader, String> {
        let reader = open_panel_file(&path).map_err(|e| e.to_string())?;
        Ok(match &split {
            Some(split) => Box::new(WithSplit::new(reader, split.clone())),
            None => reader,
        })
    };

    let (plugins, parameters) = resolved.catalog_json();
    let seed = match file.split() {
        SplitSpec::Stratified { seed, .. } => file.seed().or(Some(*seed)),
        _ => file.seed(),
    };
    let seed = seed.map(i64::try_from).transpose().context("the seed is too large")?;
    let started = Instant::now();
    let run_id = ws
        .start_run(&NewRun {
            kind: "pipeline",
            dataset: file.dataset(),
            dataset_hash: &summary.content_hash,
            parameters: &parameters,
            plugins: &plugins,
            pipeline: Some(file.text()),
            seed,
        })
        .await?;
    let output_kind = resolved.output_kind(TableKind::Panel);
    let outcome = match execute(ws, run_id, &resolved, &source, output_kind, args.out.as_deref()) {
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
            ws.fail_run(run_id, &format!("{e:#}")).await?;
            // A failed run keeps no files: its outputs would be partial.
            let _ = std::fs::remove_dir_all(ws.root().join("runs").join(run_id.to_string()));
            let e = match file.locate(&format!("{e:#}")) {
                Some((position, stage, at)) => {
                    e.context(format!("{at}: stage {position} ('{}')", stage.plugin))
                }
                None => e,
            };
            return Err(e.context(format!("run {run_id} ({}) failed", file.path().display())));
        }
    };
    let seconds = started.elapsed().as_secs_f64();
    let report = report(run_id, file, &resolved, &outcome, output_kind, args, seconds);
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
    if let Err(e) = ws.finish_run(run_id, &timings, &report["outputs"], &metrics).await {
        ws.fail_run(run_id, &e.to_string()).await?;
        return Err(anyhow::Error::new(e).context(format!("run {run_id} failed")));
    }
    if args.json {
        return output::json(&report);
    }
    print_report(&report, &outcome, file);
    Ok(())
}

/// Fits the chain, streams its output into the run's folder (and `out`), and scores a
/// classifier's predictions on the test rows.
fn execute(
    ws: &Workspace,
    run_id: i64,
    resolved: &ResolvedPipeline,
    source: &dyn Fn() -> Result<BatchReader, String>,
    output_kind: TableKind,
    out: Option<&Path>,
) -> anyhow::Result<Outcome> {
    let total = resolved.stages.len();
    let mut observer = StageBars { total, current: None };
    let mut chain = FittedChain::fit_steps_observed(&resolved.steps, source, &mut observer)?;
    let dir = ws.run_dir(run_id)?;
    let stored = dir.join(OUTPUT_FILE);
    let streamed = Instant::now();
    let bar = progress::objects(format!("streaming {total} stages into {OUTPUT_FILE}"), None);
    let summariser = match output_kind {
        TableKind::Trends => Some(TrendSummariser::create(&dir.join(RUN_SUMMARIES))?),
        _ => None,
    };
    let mut reader = Counting {
        inner: chain.stream(source)?,
        bar: bar.clone(),
        last: None,
        objects: 0,
        summariser,
    };
    let rows = write_table_file(&stored, &mut reader);
    bar.finish_and_clear();
    let rows = rows?;
    let stream_seconds = streamed.elapsed().as_secs_f64();
    tracing::info!(
        "streamed {} objects ({rows} rows) through {total} stages into {} in {stream_seconds:.2} s",
        reader.objects,
        stored.display()
    );
    if let Some(out) = out {
        // The stored file again, rather than a second pass through every stage.
        write_table_file(out, &mut open_panel_file(&stored)?)?;
    }
    let scores = match output_kind {
        TableKind::Predictions => score(&stored)?,
        _ => None,
    };
    let relative = stored.strip_prefix(ws.root()).unwrap_or(&stored).display().to_string();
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
fn score(path: &Path) -> anyhow::Result<Option<Evaluation>> {
    let reader = Predictions::new(open_panel_file(path)?)?;
    let (rows, classes) = read_predictions(Box::new(reader), Some("test"))?;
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
    args: &RunArgs,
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
    if let Some(out) = &args.out {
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

/// `--check`: the validated plan, without running it.
fn print_check(
    file: &PipelineFile,
    resolved: &ResolvedPipeline,
    objects: usize,
    json_out: bool,
) -> anyhow::Result<()> {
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
    if json_out {
        return output::json(&json!({
            "pipeline": file.path().display().to_string(), "valid": true,
            "dataset": file.dataset(), "objects": objects, "seed": file.seed(),
            "split": file.split().to_json(), "stages": stages, "steps": steps,
            "output": output.name(),
        }));
    }
    println!(
        "{}: valid — dataset '{}' ({objects} objects), {}; {} → {} tables (not run: --check)",
        file.path().display(),
        file.dataset(),
        match file.split() {
            SplitSpec::AllTrain => "no split (every object is train)".to_string(),
            SplitSpec::Dataset => "the dataset's own split".to_string(),
            SplitSpec::Stratified { test_share, seed } => {
                format!("stratified split (test share {test_share}, seed {seed})")
            }
        },
        steps.join(" → "),
        output.name()
    );
    Ok(())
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

fn print_report(report: &Value, outcome: &Outcome, file: &PipelineFile) {
    let steps = report["outputs"]["steps"]
        .as_array()
        .map(|s| s.iter().filter_map(Value::as_str).collect::<Vec<_>>().join(" → "))
        .unwrap_or_default();
    println!(
        "run {}: {} on '{}' ({steps}) → {} rows of {} ({} objects) in {:.2} s",
        report["run"],
        file.path().display(),
        file.dataset(),
        outcome.rows,
        report["outputs"]["kind"].as_str().unwrap_or("?"),
        outcome.objects,
        report["seconds"].as_f64().unwrap_or(0.0),
    );
    let mut table = output::table(["stage", "plugin", "version", "fit s", "sha256"]);
    for s in report["stages"].as_array().into_iter().flatten() {
        let sha = s["sha256"].as_str().unwrap_or("");
        table.add_row(vec![
            s["position"].to_string(),
            s["name"].as_str().unwrap_or("").to_string(),
            s["version"].as_str().unwrap_or("").to_string(),
            format!("{:.3}", s["seconds"].as_f64().unwrap_or(0.0)),
            sha.get(..12).unwrap_or(sha).to_string(),
        ]);
    }
    println!("{table}");
    if let Some(e) = &outcome.scores {
        println!(
            "test split: {} objects — accuracy {:.1} %, boundary 0.1 {:.1} %, boundary 0.2 {:.1} %, MSE {:.3}",
            e.objects,
            100.0 * e.accuracy,
            100.0 * e.boundary_01,
            100.0 * e.boundary_02,
            e.mse
        );
    }
    for f in report["outputs"]["files"].as_array().into_iter().flatten() {
        println!("wrote {}", f.as_str().unwrap_or(""));
    }
}

/// One progress line per plugin stage while the chain is fitted: a spinner while it works,
/// left on screen with its time when it is ready (drawn only on a terminal).
struct StageBars {
    total: usize,
    current: Option<ProgressBar>,
}

impl ChainObserver for StageBars {
    fn stage_started(&mut self, index: usize, name: &str, fitting: bool) {
        let doing = if fitting { "fitting" } else { "loading" };
        self.current =
            Some(progress::spinner(format!("stage {}/{} {name}: {doing}", index + 1, self.total)));
    }

    fn stage_finished(&mut self, index: usize, name: &str, seconds: f64) {
        tracing::info!("stage {}/{} {name}: ready in {seconds:.2} s", index + 1, self.total);
        if let Some(bar) = self.current.take() {
            bar.set_style(
                ProgressStyle::with_template("  {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            bar.finish_with_message(format!(
                "stage {}/{} {name}: ready in {seconds:.2} s",
                index + 1,
                self.total
            ));
        }
    }
}

impl Drop for StageBars {
    /// A stage that never finished (its fit failed) keeps its line, marked as failed.
    fn drop(&mut self) {
        if let Some(bar) = self.current.take() {
            bar.abandon_with_message(format!("{}: failed", bar.message()));
        }
    }
}

/// Counts the objects of the chain's output as it streams past, for the progress bar and the
/// run's outputs (every table kind starts with `object_id`, grouped by object), and hands
/// trends to their summariser on the way.
struct Counting {
    inner: BatchReader,
    bar: ProgressBar,
    last: Option<String>,
    objects: u64,
    summariser: Option<TrendSummariser>,
}

impl Iterator for Counting {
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
            self.bar.set_position(self.objects);
        }
        if let (Ok(batch), Some(summariser)) = (&item, self.summariser.as_mut())
            && let Err(e) = summariser.observe(batch)
        {
            return Some(Err(e));
        }
        Some(item)
    }
}

impl RecordBatchReader for Counting {
    fn schema(&self) -> SchemaRef {
        self.inner.schema()
    }
}

/// A predictions table with its key columns as Utf8 and its scores as Float64, whatever text
/// and float types the classifier wrote (the host accepts any), so they read without panics.
struct Predictions {
    inner: BatchReader,
    schema: SchemaRef,
}

impl Predictions {
    fn new(inner: BatchReader) -> anyhow::Result<Predictions> {
        let given = inner.schema();
        if given.fields().len() < 5 {
            bail!("the predictions have {} columns; at least 5 expected", given.fields().len());
        }
        let fields: Vec<Field> = given
            .fields()
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let ty = if i < 4 { DataType::Utf8 } else { DataType::Float64 };
                Field::new(f.name(), ty, true)
            })
            .collect();
        Ok(Predictions { inner, schema: Arc::new(Schema::new(fields)) })
    }
}

impl Iterator for Predictions {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = match self.inner.next()? {
            Ok(b) => b,
            Err(e) => return Some(Err(e)),
        };
        let columns: Result<Vec<ArrayRef>, ArrowError> = batch
            .columns()
            .iter()
            .zip(self.schema.fields())
            .map(|(c, f)| cast(c, f.data_type()))
            .collect();
        Some(columns.and_then(|c| RecordBatch::try_new(self.schema.clone(), c)))
    }
}

impl RecordBatchReader for Predictions {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

#[cfg(test)]
mod tests {
    use arrow::array::{Float32Array, LargeStringArray, RecordBatchIterator};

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
        let cast = Predictions::new(Box::new(reader)).expect("wraps");
        let (rows, classes) = read_predictions(Box::new(cast), Some("test")).expect("reads");
        assert_eq!(classes, ["a", "b"]);
        let e = evaluate(&rows.into_iter().map(|(_, _, s)| s).collect::<Vec<_>>(), &classes);
        assert_eq!(e.objects, 2);
        assert_eq!(e.accuracy, 0.5);
        assert_eq!(e.boundary_01, 0.5);
    }

    #[test]
    fn a_table_too_narrow_for_predictions_is_an_error() {
        let schema = Arc::new(Schema::new(vec![Field::new("object_id", DataType::Utf8, true)]));
        let reader =
            RecordBatchIterator::new(Vec::<Result<RecordBatch, ArrowError>>::new(), schema);
        assert!(Predictions::new(Box::new(reader)).is_err());
    }
}
