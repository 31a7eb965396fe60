//! `dfr simulate mira`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use dfr_app::datasets;
use dfr_core::simulator::MiraConfig;

use super::Context;
use super::import::report;
use crate::progress::Bars;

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

/// Simulates, then imports (or writes the CSV), through `dfr_app::datasets`.
pub async fn run(ctx: &Context, args: SimulateArgs) -> anyhow::Result<()> {
    let Robot::Mira = args.robot;
    let config = MiraConfig { seed: args.seed, reps: args.reps };
    if let Some(out) = &args.out {
        let written = datasets::simulate_mira_to_csv(
            &ctx.workspace,
            config,
            out,
            args.force,
            &Bars::default(),
        )?;
        println!("wrote {written} recordings to {}", out.display());
        return Ok(());
    }
    let outcome =
        datasets::simulate_mira(&ctx.workspace, config, &args.name, args.replace, &Bars::default())
            .await?;
    report(&outcome);
    Ok(())
}
