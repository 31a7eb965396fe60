//! `dfr experiment DATASET`: the paper's protocol (DESIGN.md 2.10) — R repetitions of a
//! stratified 75 % / 25 % split with seeds 0 … R−1, every feature set fitted on the training
//! part only, an MLP on each, scores as mean ± sd over the repetitions (the Table I analogue).

use std::collections::BTreeMap;
use std::sync::Arc;

use anyhow::{Context as _, bail};
use clap::Args;
use dfr_core::protocol::stratified_split;
use rayon::prelude::*;
use serde_json::{Value, json};

use super::Context;
use super::model::{FeatureSet, TrainingOptions, fit_and_score};
use crate::output;

/// Options of `dfr experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// The dataset(s).
    #[arg(required = true)]
    datasets: Vec<String>,
    /// Repetitions (seeds 0 … R−1).
    #[arg(long, default_value_t = 10)]
    reps: u64,
    /// Feature sets, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "raw,pca,dfr")]
    features: Vec<FeatureSet>,
    /// Hidden layers for every feature set (default: the paper's ratios, half the inputs for raw
    /// and PCA, 0.7 × inputs for dFr).
    #[arg(long)]
    hidden: Option<String>,
    #[command(flatten)]
    training: TrainingOptions,
    /// Print one JSON object per dataset instead of the table.
    #[arg(long)]
    json: bool,
}

fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len().max(1) as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// Runs `dfr experiment`.
pub async fn run(ctx: &Context, args: ExperimentArgs) -> anyhow::Result<()> {
    if args.reps == 0 {
        bail!("--reps must be at least 1");
    }
    let Some(ws) = ctx.existing_workspace().await? else {
        bail!(
            "no dataset named '{}': workspace {} has no catalog",
            args.datasets[0],
            ctx.workspace.display()
        );
    };
    let mut inputs = Vec::new();
    for name in &args.datasets {
        let file = ws.dataset_file(name).await;
        let objects = ws.objects(name).await;
        inputs.push((name.clone(), file, objects));
    }
    ws.close().await;
    let plugins = ctx.discover_plugins();
    let mut reports = Vec::new();
    for (name, file, objects) in inputs {
        let (file, objects) = (file?, objects?);
        let splits: Vec<Arc<_>> = (0..args.reps)
            .map(|seed| {
                stratified_split(&objects, 0.25, seed)
                    .map(Arc::new)
                    .with_context(|| format!("dataset '{name}'"))
            })
            .collect::<anyhow::Result<_>>()?;
        let jobs: Vec<(FeatureSet, u64)> =
            args.features.iter().flat_map(|&f| (0..args.reps).map(move |r| (f, r))).collect();
        let started = std::time::Instant::now();
        let results: Vec<anyhow::Result<(FeatureSet, u64, Value)>> = jobs
            .par_iter()
            .map(|&(features, seed)| {
                let hidden = args.hidden.clone().unwrap_or_else(|| {
                    if features == FeatureSet::Dfr { "0.7i".into() } else { "0.5i".into() }
                });
                let spec = args.training.spec(features, hidden, seed);
                let fitted = fit_and_score(&plugins, &file, splits[seed as usize].clone(), &spec)
                    .with_context(|| format!("{name}: {} repetition {seed}", features.name()))?;
                let layers = &fitted.layers;
                Ok((
                    features,
                    seed,
                    json!({
                        "seed": seed, "accuracy": fitted.eval.accuracy,
                        "boundary_0.1": fitted.eval.boundary_01, "boundary_0.2": fitted.eval.boundary_02,
                        "mse": fitted.eval.mse, "inputs": layers.first(),
                        "hidden": layers.get(1..layers.len().saturating_sub(1)),
                        "seconds": fitted.seconds, "confusion": fitted.eval.confusion,
                        "classes": fitted.classes,
                    }),
                ))
            })
            .collect();
        let mut by_set: BTreeMap<&str, Vec<Value>> = BTreeMap::new();
        for r in results {
            let (features, _, value) = r?;
            by_set.entry(features.name()).or_default().push(value);
        }
        let mut summary = serde_json::Map::new();
        for (set, reps) in &by_set {
            let col = |k: &str| reps.iter().filter_map(|r| r[k].as_f64()).collect::<Vec<_>>();
            let (acc, acc_sd) = mean_sd(&col("accuracy"));
            let (b1, b1_sd) = mean_sd(&col("boundary_0.1"));
            let (b2, b2_sd) = mean_sd(&col("boundary_0.2"));
            let (mse, mse_sd) = mean_sd(&col("mse"));
            let (inputs, _) = mean_sd(&col("inputs"));
            let hidden: Vec<f64> = reps.iter().filter_map(|r| r["hidden"][0].as_f64()).collect();
            let (hidden, _) = mean_sd(&hidden);
            summary.insert(
                (*set).to_string(),
                json!({
                    "accuracy_mean": acc, "accuracy_std": acc_sd,
                    "boundary_0.1_mean": b1, "boundary_0.1_std": b1_sd,
                    "boundary_0.2_mean": b2, "boundary_0.2_std": b2_sd,
                    "mse_mean": mse, "mse_std": mse_sd,
                    "inputs": inputs, "hidden": hidden,
                    "seconds": col("seconds").iter().sum::<f64>(),
                    "repetitions": reps,
                }),
            );
        }
        let report = json!({
            "dataset": name, "reps": args.reps, "results": summary,
            "seconds": started.elapsed().as_secs_f64(),
        });
        if !args.json {
            print_table(&name, args.reps, &report);
        }
        reports.push(report);
    }
    if args.json {
        return if reports.len() == 1 { output::json(&reports[0]) } else { output::json(&reports) };
    }
    Ok(())
}

/// The Table I analogue.
pub fn print_table(dataset: &str, reps: u64, report: &Value) {
    let pct = |v: &Value, k: &str| {
        format!(
            "{:.1} ± {:.1}",
            100.0 * v[format!("{k}_mean")].as_f64().unwrap_or(0.0),
            100.0 * v[format!("{k}_std")].as_f64().unwrap_or(0.0)
        )
    };
    let mut table = output::table([
        "features",
        "inputs",
        "hidden",
        "b = 0.1 (%)",
        "b = 0.2 (%)",
        "accuracy (%)",
        "MSE",
    ]);
    if let Some(results) = report["results"].as_object() {
        for (set, v) in results {
            table.add_row(vec![
                set.clone(),
                format!("{:.0}", v["inputs"].as_f64().unwrap_or(0.0)),
                format!("{:.0}", v["hidden"].as_f64().unwrap_or(0.0)),
                pct(v, "boundary_0.1"),
                pct(v, "boundary_0.2"),
                pct(v, "accuracy"),
                format!(
                    "{:.3} ± {:.3}",
                    v["mse_mean"].as_f64().unwrap_or(0.0),
                    v["mse_std"].as_f64().unwrap_or(0.0)
                ),
            ]);
        }
    }
    println!(
        "{dataset}: {reps} repetitions of a stratified 75 % / 25 % split (mean ± sd on the test part)"
    );
    println!("{table}");
}
