//! `dfr run PIPELINE.toml`: validate a pipeline file whole, then run it as a recorded run
//! (the work is `dfr_app::pipeline_run`); `--check` prints the plan without running it.

use std::path::PathBuf;

use clap::Args;
use dfr_app::pipeline_run::{PipelineRun, RunOutcome, RunRequest, run_file, split_description};
use dfr_host::pipeline_file::PipelineFile;
use serde_json::Value;

use super::Context;
use crate::output;
use crate::progress::Bars;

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

/// Runs `dfr run` through `dfr_app::pipeline_run` and shows the plan or the run.
pub async fn run(ctx: &Context, args: RunArgs) -> anyhow::Result<()> {
    let request = RunRequest {
        pipeline: args.pipeline,
        isolate: args.isolate,
        check: args.check,
        out: args.out,
        force: args.force,
    };
    let plugins = ctx.discover_plugins();
    let (file, outcome) = run_file(&ctx.workspace, &plugins, &request, &Bars::default()).await?;
    match outcome {
        RunOutcome::Checked(plan) if args.json => output::json(&plan),
        RunOutcome::Checked(plan) => {
            print_check(&file, &plan);
            Ok(())
        }
        RunOutcome::Ran(run) if args.json => output::json(&run.report),
        RunOutcome::Ran(run) => {
            print_report(&run, &file);
            Ok(())
        }
    }
}

/// A plan's or a run's steps, `a → b → c`.
fn steps(steps: &Value) -> String {
    let names: Vec<&str> =
        steps.as_array().into_iter().flatten().filter_map(Value::as_str).collect();
    names.join(" → ")
}

fn print_check(file: &PipelineFile, plan: &Value) {
    println!(
        "{}: valid — dataset '{}' ({} objects), {}; {} → {} tables (not run: --check)",
        file.path().display(),
        file.dataset(),
        plan["objects"],
        split_description(file.split()),
        steps(&plan["steps"]),
        plan["output"].as_str().unwrap_or("?")
    );
}

fn print_report(run: &PipelineRun, file: &PipelineFile) {
    let report = &run.report;
    println!(
        "run {}: {} on '{}' ({}) → {} rows of {} ({} objects) in {:.2} s",
        report["run"],
        file.path().display(),
        file.dataset(),
        steps(&report["outputs"]["steps"]),
        run.rows,
        report["outputs"]["kind"].as_str().unwrap_or("?"),
        run.objects,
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
    if let Some(e) = &run.scores {
        println!("test split: {}", output::scores(e, "objects"));
    }
    for f in report["outputs"]["files"].as_array().into_iter().flatten() {
        println!("wrote {}", f.as_str().unwrap_or(""));
    }
}
