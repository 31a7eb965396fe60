//! `dfr demo`: the paper's whole study on the embedded MIRA simulator, with no download —
//! simulate and import MIRA, mine its trends, answer the analysts' example queries, draw the
//! trend figures for `lift` and `put`, then run the comparative study and print its Table I
//! analogue beside the paper's own figures. Each step is the real command, run in-process.

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use clap::{Args, FromArgMatches};

use super::{Context, experiment, mine, plot, simulate, sql, trends};
use crate::output;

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

/// The marker file that says a folder was written by `dfr demo` and may be replaced.
const MARKER: &str = ".dfr-demo";

/// A command's options parsed from words, as the command line would give them.
fn parsed<T: Args + FromArgMatches>(words: &[&str]) -> anyhow::Result<T> {
    let command = T::augment_args(clap::Command::new("dfr"));
    let matches =
        command.try_get_matches_from(std::iter::once("dfr").chain(words.iter().copied()))?;
    Ok(T::from_arg_matches(&matches)?)
}

fn step(n: usize, what: &str) {
    println!("\n== {n}/5 {what}\n");
}

/// Prepares the output folder: created, or emptied if an earlier demo wrote it.
fn prepare(out: &PathBuf) -> anyhow::Result<()> {
    if out.exists() {
        if !out.join(MARKER).exists() {
            if std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true) {
                bail!(
                    "{} exists and was not written by dfr demo; choose another --out",
                    out.display()
                );
            }
        } else {
            std::fs::remove_dir_all(out)
                .with_context(|| format!("cannot replace {}", out.display()))?;
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join(MARKER), b"written by dfr demo\n")
        .with_context(|| format!("cannot write in {}", out.display()))
}

/// Runs `dfr demo`.
pub async fn run(ctx: &Context, args: DemoArgs) -> anyhow::Result<()> {
    dfr_store::check_output_folder(&args.out, &ctx.workspace)?;
    prepare(&args.out)?;
    let out = |name: &str| args.out.join(name).display().to_string();

    step(1, "simulating the MIRA robot (14 actions × 20 recordings, 12 sensors) and importing it");
    simulate::run(ctx, parsed(&["mira", "--name", "mira"])?).await?;

    step(2, "mining every sensor pair's dFr trends (normalised on the whole dataset, T = 10)");
    mine::run(ctx, parsed(&["mira", "--normalise", "whole"])?).await?;
    let run = {
        let ws =
            ctx.existing_workspace().await?.context("the workspace vanished while the demo ran")?;
        let id = ws.latest_run("mine", "mira").await;
        ws.close().await;
        id?.context("the mining run was not recorded")?
    };
    let id = run.to_string();

    step(3, "asking what was mined");
    println!(
        "$ dfr trends {id} --peak-at 6 --class lift   (which pairs peak at t = 6 during lift?)"
    );
    trends::run(ctx, parsed(&[&id, "--peak-at", "6", "--class", "lift"])?).await?;
    println!("\n$ dfr trends {id} --class put --top 5   (the strongest trends of put)");
    trends::run(ctx, parsed(&[&id, "--class", "put", "--top", "5"])?).await?;
    let query = format!(
        "SELECT peak_t, count(*) AS pairs, round(avg(support), 3) AS mean_support FROM \
         class_trends WHERE run_id = {id} GROUP BY peak_t ORDER BY peak_t"
    );
    println!("\n$ dfr sql \"{query}\"   (where the class-level trends peak)");
    sql::run(ctx, parsed(&[&query])?).await?;

    step(4, "drawing the trends of lift and put, peaks labelled (the paper's Fig. 3 and Fig. 5)");
    for class in ["lift", "put"] {
        let file = out(&format!("{class}.png"));
        plot::run(ctx, parsed(&[&id, "--class", class, "--top", "5", "--out", &file])?).await?;
    }
    // The paper's Fig. 3: every lift recording's (lift_m, gripper) trend and their mean,
    // peaking at t = 6 where the robot grips the object and raises it.
    let file = out("lift-objects.png");
    plot::run(ctx, parsed(&[&id, "--pair", "lift_m,gripper", "--class", "lift", "--out", &file])?)
        .await?;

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
    let reps = args.reps.to_string();
    let epochs = args.epochs.to_string();
    let tol = args.tol.to_string();
    let report_dir = out("report");
    let study_args: experiment::ExperimentArgs = parsed(&[
        "mira",
        "--reps",
        &reps,
        "--epochs",
        &epochs,
        "--tol",
        &tol,
        "--features",
        &args.features,
        "--report",
        &report_dir,
    ])?;
    experiment::run(ctx, study_args).await?;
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
