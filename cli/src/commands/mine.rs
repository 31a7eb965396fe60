//! `dfr mine DATASET [--miner NAME]`: normalise then mine every sensor pair with a miner plugin
//! (`dfr` by default), recording the run (the work is `dfr_app::mine`).

use std::path::PathBuf;

use clap::Args;
use dfr_app::features::parse_settings;
use dfr_app::mine::{DEFAULT_MINER, MineRequest, mine, parse_timepoints};
use dfr_store::{OutputFormat, check_output_file};
use serde_json::json;

use super::Context;
use crate::output;
use crate::progress::Bars;

/// Options of `dfr mine`.
#[derive(Debug, Args)]
pub struct MineArgs {
    /// The dataset.
    dataset: String,
    /// The miner: any plugin whose output is a trends table (`dfr plugins` lists them).
    #[arg(long, default_value = DEFAULT_MINER)]
    miner: String,
    /// A parameter of the miner, KEY=VALUE (the value read as JSON, else as text); repeatable.
    /// Only the parameters given are passed; the rest take the miner's defaults.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Time points per object T, 2 to the dataset's longest object (at most 1,000,000), or
    /// `all` to mine the original readings without resampling (default: the normaliser
    /// plugin's).
    #[arg(long)]
    timepoints: Option<String>,
    /// How the T points are taken: pick (the paper's), interpolate, or mean (segment means;
    /// default: the normaliser plugin's).
    #[arg(long)]
    resample: Option<String>,
    /// ε, added to both values of every ratio (default: the plugin's); only for a miner that
    /// declares `epsilon`.
    #[arg(long)]
    epsilon: Option<f64>,
    /// Fit the min-max ranges on all objects (`whole`, the paper's setting for mining) or on
    /// the objects whose split is `train`.
    #[arg(long, default_value = "whole", value_parser = ["whole", "train"])]
    normalise: String,
    /// Mine only this pair, `A,B` (repeatable; default: every pair, a before b).
    #[arg(long = "pair", value_name = "A,B")]
    pairs: Vec<String>,
    /// Print the counts of the paper's eq. 6 and an estimated duration, without mining.
    #[arg(long)]
    dry_run: bool,
    /// Also write the trends to this file: `object_id,label,a,b,t,dfr` (.csv or .parquet).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Replace the `--out` file if it exists, and mine again even when a finished run of the
    /// same dataset with the same plugins and parameters is stored (without it, that run is
    /// reused and said so).
    #[arg(long)]
    force: bool,
    /// Print one JSON object (run id and counts) instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `dfr mine`.
pub async fn run(ctx: &Context, args: MineArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        check_output_file(out, OutputFormat::Table, &ctx.workspace, args.force)?;
    }
    let timepoints = args.timepoints.as_deref().map(parse_timepoints).transpose()?;
    let mut params = parse_settings(&args.set)?;
    if let Some(epsilon) = args.epsilon {
        params.insert("epsilon".into(), json!(epsilon));
    }
    let request = MineRequest {
        dataset: args.dataset.clone(),
        miner: args.miner.clone(),
        params,
        timepoints,
        resample: args.resample.clone(),
        normalise: args.normalise.clone(),
        pairs: args.pairs.clone(),
        out: args.out.clone(),
        force: args.force,
    };
    let ws = ctx.workspace_holding(format!("no dataset named '{}'", args.dataset)).await?;
    let plugins = ctx.discover_plugins();
    let mined = mine(&ws, &plugins, &request, args.dry_run, &Bars::default()).await;
    ws.close().await;
    let m = mined?;
    if args.json {
        return output::json(&m.report);
    }
    let values = m.values_phrase();
    match m.run {
        None => println!(
            "{}: {} objects, {} sensors, {} pairs, T = {}\nratios (eq. 6): {}\n{values}: {}\nestimated mining time: {:.3} s (not mined: --dry-run)",
            args.dataset,
            m.objects,
            m.sensors,
            m.pairs,
            m.timepoints,
            m.ratios,
            m.values,
            m.seconds
        ),
        Some(run) if m.reused => {
            println!(
                "run {run}: reused — '{}' was mined with the same plugins and parameters ({} \
                 objects × {} pairs × {} time points → {} {values}); --force mines again",
                args.dataset, m.objects, m.pairs, m.timepoints, m.values
            );
            if let Some(out) = &args.out {
                println!("wrote {}", out.display());
            }
        }
        Some(run) => {
            println!(
                "run {run}: mined {} objects × {} pairs × {} time points of '{}' with {} → {} {values} ({} ratios) in {:.2} s",
                m.objects,
                m.pairs,
                m.timepoints,
                args.dataset,
                m.miner,
                m.values,
                m.ratios,
                m.seconds
            );
            if let Some(out) = &args.out {
                println!("wrote {}", out.display());
            }
        }
    }
    Ok(())
}
