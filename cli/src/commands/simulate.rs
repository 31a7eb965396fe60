//! `dfr simulate mira`: a dataset of recordings, or (`--stream`) a continuous session for
//! `dfr watch` with its true segments.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, ValueEnum};
use dfr_app::datasets;
use dfr_app::watch_session::simulate_session;
use dfr_core::simulator::{MiraConfig, SessionConfig};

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
    /// Write the recordings to this long CSV file instead of importing them (with
    /// `--stream`: the session, `-` for standard output).
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Replace the `--out` (and `--truth`) file if it exists.
    #[arg(long)]
    pub force: bool,
    /// Play one continuous session instead: actions in random order with idle gaps, one
    /// reading per line (`t,<sensors…>`), for `dfr watch`; needs `--out` and `--truth`.
    #[arg(long, conflicts_with_all = ["reps", "name", "replace"])]
    pub stream: bool,
    /// With `--stream`: how many actions the session plays.
    #[arg(long, default_value_t = 100, requires = "stream")]
    pub actions: usize,
    /// With `--stream`: the longest idle gap after an action, in readings (0.1 s each).
    #[arg(long, default_value_t = 10, requires = "stream")]
    pub max_gap: usize,
    /// With `--stream`: play the readings in real time (one every 0.1 s).
    #[arg(long, requires = "stream")]
    pub realtime: bool,
    /// With `--stream`: where the true segments go (CSV `start_t,end_t,action`).
    #[arg(long, value_name = "FILE.csv", requires = "stream")]
    pub truth: Option<PathBuf>,
}

/// Simulates, then imports (or writes the CSV), through `dfr_app::datasets`.
pub async fn run(ctx: &Context, args: SimulateArgs) -> anyhow::Result<()> {
    let Robot::Mira = args.robot;
    if args.stream {
        return stream(ctx, &args);
    }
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

/// `--stream`: plays the session to `--out` (or standard output) and the truth to `--truth`.
fn stream(ctx: &Context, args: &SimulateArgs) -> anyhow::Result<()> {
    let (Some(out), Some(truth)) = (&args.out, &args.truth) else {
        bail!("--stream needs --out SESSION.csv (or - for standard output) and --truth TRUTH.csv");
    };
    let config = SessionConfig { seed: args.seed, actions: args.actions, max_gap: args.max_gap };
    let to_stdout = out.as_os_str() == "-";
    let target = (!to_stdout).then_some(out.as_path());
    let written =
        simulate_session(&ctx.workspace, config, target, truth, args.force, args.realtime)?;
    let message = format!(
        "played {} actions, {} readings ({:.1} s); true segments in {}",
        written.actions,
        written.readings,
        written.readings as f64 / 10.0,
        truth.display()
    );
    if to_stdout {
        eprintln!("{message}");
    } else {
        println!("{message} (session in {})", out.display());
    }
    Ok(())
}
