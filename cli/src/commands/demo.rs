//! `dfr demo`: the paper's whole study on the embedded MIRA simulator, with no download —
//! simulate and import MIRA, mine its trends, answer the analysts' example queries, draw the
//! trend figures for `lift` and `put`, then run the comparative study and print its Table I
//! analogue beside the paper's own figures. Each step calls the library as the command would
//! (`dfr_app`), and shows its result as the command does.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use dfr_app::datasets;
use dfr_app::demo;
use dfr_app::mine::{MineRequest, mine};
use dfr_app::plot::plot;
use dfr_app::trends::Level;
use dfr_store::Workspace;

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
    #[arg(long, default_value = "raw,pca,dfr,dfr+raw,summary,summary+raw")]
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
    demo::prepare_folder(&args.out, &ctx.workspace)?;

    step(1, "simulating the MIRA robot (14 actions × 20 recordings, 12 sensors) and importing it");
    let mira = demo::SIMULATION;
    import::report(
        &datasets::simulate_mira(&ctx.workspace, mira, demo::DATASET, false, &Bars::default())
            .await?,
    );

    step(2, "mining every sensor pair's dFr trends (normalised on the whole dataset, T = 10)");
    let plugins = ctx.discover_plugins();
    let ws =
        ctx.existing_workspace().await?.context("the workspace vanished while the demo ran")?;
    let mined =
        mine(&ws, &plugins, &MineRequest::new(demo::DATASET), false, &Bars::default()).await;
    let mined = match mined {
        Ok(m) => m,
        Err(e) => {
            ws.close().await;
            return Err(e.into());
        }
    };
    let run = mined.run.context("the mining run was not recorded")?;
    println!(
        "run {run}: mined {} objects × {} pairs × {} time points of 'mira' → {} dFr values ({} ratios) in {:.2} s",
        mined.objects, mined.pairs, mined.timepoints, mined.values, mined.ratios, mined.seconds
    );
    let id = run.to_string();

    step(3, "asking what was mined");
    for (i, (command, query)) in demo::queries(run).iter().enumerate() {
        println!("{}$ {command}", if i > 0 { "\n" } else { "" });
        match dfr_app::trends::trends(&ws, run, query, Level::Class).await {
            Ok(found) => trends::render(found, false)?,
            Err(e) => {
                ws.close().await;
                return Err(e.into());
            }
        }
    }
    let sql_query = demo::peaks_sql(run);
    println!("\n$ dfr sql \"{sql_query}\"   (where the class-level trends peak)");
    let (columns, rows) = Workspace::read_only_query(&ctx.workspace, &sql_query).await?;
    sql::render(&columns, rows, false)?;

    step(4, "drawing the trends of lift and put, peaks labelled (the paper's Fig. 3 and Fig. 5)");
    for request in demo::figures(run, &args.out) {
        match plot(&ws, &request).await {
            Ok(drawn) => println!("wrote {} ({} lines)", request.out.display(), drawn.lines),
            Err(e) => {
                ws.close().await;
                return Err(e.into());
            }
        }
    }
    ws.close().await;

    step(
        5,
        &format!(
            "the comparative study: {} stratified 75 % / 25 % splits, an MLP per feature set{}",
            args.reps,
            if args.tol > 0.0 {
                format!(
                    " (stopping early at tol {}; `--reps 10 --tol 0` is the paper's protocol)",
                    args.tol
                )
            } else {
                String::new()
            }
        ),
    );
    let report_dir = args.out.join("report");
    let study = demo::study_request(&plugins, args.reps, args.epochs, args.tol, &args.features)?;
    dfr_app::report::check_target(&report_dir)?;
    experiment::study(ctx, &plugins, &study, false, Some(&report_dir)).await?;
    let report_dir = report_dir.display().to_string();
    print_paper();
    print_next_steps(&args, &id, &ctx.workspace, &report_dir);
    Ok(())
}

/// Where the demo's files are and what to try next.
fn print_next_steps(args: &DemoArgs, run: &str, workspace: &std::path::Path, report: &str) {
    let out = args.out.display();
    println!("\n== done\n");
    println!("the workspace (catalog and Parquet files): {}", workspace.display());
    println!("the figures: {out}/lift.png, {out}/put.png, {out}/lift-objects.png");
    println!("the study's report (Markdown, CSV, JSON, figures): {report}/");
    println!("\nwhat to try next:");
    for (command, what) in [
        (
            format!("dfr trends {run} --class lift --pair lift_m,gripper --level object"),
            "each lift recording's own peak",
        ),
        (
            format!("dfr plot {run} --pair lift_m,gripper --out pair.png"),
            "one pair across all 14 actions",
        ),
        ("dfr runs".to_string(), "every run in the workspace"),
        (
            format!(
                "dfr experiment mira --reps 10{}",
                if args.tol > 0.0 { " --tol 0" } else { "" }
            ),
            "the paper's full protocol (10 repetitions, every epoch)",
        ),
        ("dfr train mira --features dfr --model mira.json".to_string(), "train and save a model"),
        ("dfr predict mira.json recordings.csv".to_string(), "classify new recordings with it"),
    ] {
        println!("  {command:<72} {what}");
    }
}

/// The paper's Table I (the MIRA robot's real recordings, which are not public).
fn print_paper() {
    let mut table =
        output::table(["features", "inputs", "hidden", "b = 0.1 (%)", "b = 0.2 (%)", "MSE"]);
    table.add_row(vec!["normalised data", "120", "60", "52.0", "75.1", "0.26"]);
    table.add_row(vec!["dFr results", "240", "166", "81.4", "95.1", "0.09"]);
    println!("\nthe paper's Table I, for comparison (real MIRA recordings, test data)\n{table}");
    println!(
        "the simulator is not the paper's robot: compare the ranking and the gap between \
         feature sets, not the figures themselves"
    );
}
