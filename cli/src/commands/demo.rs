//! `dfr demo`: the paper's whole study on the embedded MIRA simulator, with no download —
//! simulate and import MIRA, mine its trends, answer the analysts' example queries, draw the
//! trend figures for `lift` and `put`, then run the comparative study and print its Table I
//! analogue beside the paper's own figures. Each step is a call of `dfr_app::demo`, shown as
//! the command of that step shows its result.

use std::path::PathBuf;

use clap::Args;
use dfr_app::datasets;
use dfr_app::demo;
use dfr_app::features::STOCK_NAMES;
use dfr_app::study::Protocol;

use super::{Context, experiment, import, sql, trends};
use crate::output;
use crate::progress::Bars;

/// Options of `dfr demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Repetitions of the study (seeds 0 … R−1). The demo runs 3 so that it finishes in about
    /// a minute; `--reps 10 --tol 0` (or `dfr experiment mira`) is the paper's full protocol.
    #[arg(long, default_value_t = 3)]
    reps: u64,
    /// MLP training epochs (at most, with early stopping).
    #[arg(long, default_value_t = 500)]
    epochs: i64,
    /// Early stopping of the MLPs: training ends once the mean loss has not improved by more
    /// than this for 10 epochs; 0 trains every epoch, as the paper.
    #[arg(long, default_value_t = 1e-5)]
    tol: f64,
    /// Feature sets of the study, comma-separated.
    #[arg(long, default_value = STOCK_NAMES)]
    features: String,
    /// Where the figures and the study's report go (replaced if an earlier demo wrote it).
    #[arg(long, default_value = "dfr-demo")]
    out: PathBuf,
}

fn step(n: usize, what: &str) {
    println!("\n== {n}/5 {what}\n");
}

/// Runs `dfr demo`.
pub async fn run(ctx: &Context, args: DemoArgs) -> anyhow::Result<()> {
    let root = &ctx.workspace;
    demo::prepare_folder(&args.out, root)?;

    step(1, &demo::simulation_title());
    let mira = demo::SIMULATION;
    let bars = Bars::default();
    import::report(&datasets::simulate_mira(root, mira, demo::DATASET, false, &bars).await?);

    let plugins = ctx.discover_plugins();
    step(2, &demo::mining_title(&plugins)?);
    let (run, m) = demo::mine_dataset(root, &plugins, &bars).await?;
    println!(
        "run {run}: mined {} objects × {} pairs × {} time points of 'mira' → {} dFr values ({} ratios) in {:.2} s",
        m.objects, m.pairs, m.timepoints, m.values, m.ratios, m.seconds
    );

    step(3, "asking what was mined");
    let explored = demo::explore(root, run, &args.out).await?;
    for (i, (command, found)) in explored.queries.into_iter().enumerate() {
        println!("{}$ {command}", if i > 0 { "\n" } else { "" });
        trends::render(found, false)?;
    }
    println!("\n$ dfr sql \"{}\"   (where the class-level trends peak)", explored.sql);
    sql::render(&explored.columns, explored.rows, false)?;

    step(4, "drawing the trends of lift and put, peaks labelled (the paper's Fig. 3 and Fig. 5)");
    for (file, lines) in &explored.figures {
        println!("wrote {} ({lines} lines)", file.display());
    }

    step(5, &demo::study_title(args.reps, args.tol));
    let report = args.out.join("report");
    let study = demo::study_request(&plugins, args.reps, args.epochs, args.tol, &args.features)?;
    dfr_app::report::check_target(&report)?;
    experiment::study(ctx, &plugins, &study, Protocol::Holdout, false, Some(&report)).await?;

    let mut paper = output::table(demo::PAPER_HEADER);
    paper.add_rows(demo::PAPER_ROWS);
    println!("\nthe paper's Table I, for comparison (real MIRA recordings, test data)\n{paper}");
    println!(
        "the simulator is not the paper's robot: compare the ranking and the gap between \
         feature sets, not the figures themselves"
    );
    let out = args.out.display();
    println!("\n== done\n");
    println!("the workspace (catalog and Parquet files): {}", root.display());
    println!("the figures: {out}/lift.png, {out}/put.png, {out}/lift-objects.png");
    println!("the study's report (Markdown, CSV, JSON, figures): {}/", report.display());
    println!("\nwhat to try next:");
    for (command, what) in demo::next_steps(run, args.tol) {
        println!("  {command:<72} {what}");
    }
    Ok(())
}
