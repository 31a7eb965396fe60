//! `dfr simulate mira`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use dfr_core::PanelSource;
use dfr_core::simulator::{MiraConfig, MiraSimulator};
use dfr_core::sources::csv::write_long_csv;
use dfr_store::{OutputFormat, check_dataset_name, check_output_file};

use super::Context;
use super::import::{import_into, report};
use crate::progress;

/// The simulated robots.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Robot {
    /// The MIRA-like mobile manipulator of the paper: 14 actions, 12 sensors at 10 Hz.
    Mira,
}

/// Options of `dfr simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Which robot.
    #[arg(value_enum)]
    pub robot: Robot,
    /// The dataset's name.
    #[arg(long, default_value = "mira")]
    pub name: String,
    /// The random seed: the same seed gives the same recordings.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Recordings per action.
    #[arg(long, default_value_t = 20)]
    pub reps: usize,
    /// Replace a dataset of the same name that holds other recordings.
    #[arg(long)]
    pub replace: bool,
    /// Write the recordings to this long CSV file instead of importing them.
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Replace the `--out` file if it exists.
    #[arg(long)]
    pub force: bool,
}

/// Simulates, then imports (or writes the CSV).
pub async fn run(ctx: &Context, args: SimulateArgs) -> anyhow::Result<()> {
    let Robot::Mira = args.robot;
    if let Some(out) = &args.out {
        check_output_file(out, OutputFormat::LongCsv, &ctx.workspace, args.force)?;
    }
    let mut simulator = MiraSimulator::new(MiraConfig { seed: args.seed, reps: args.reps })?;
    if let Some(out) = &args.out {
        let bar = progress::objects(format!("writing {}", out.display()), simulator.object_count());
        let written = write_long_csv(&mut simulator, out, &mut |n| bar.set_position(n));
        bar.finish_and_clear();
        println!("wrote {} recordings to {}", written?, out.display());
        return Ok(());
    }
    check_dataset_name(&args.name)?;
    let ws = ctx.workspace_for_writing().await?;
    let outcome = import_into(&ws, &mut simulator, &args.name, "simulator", args.replace).await;
    ws.close().await;
    report(&outcome?);
    Ok(())
}
