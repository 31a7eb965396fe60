//! `dfr watch MODEL`: live recognition over a stream of readings (docs/watch.md); the work is
//! `dfr_app::watch`, this module parses the options and prints each decision as it comes.

use std::io::Write as _;
use std::path::PathBuf;

use clap::Args;
use dfr_app::watch::{Decision, Input, Recogniser, Segmentation, WatchRequest, watch};
use dfr_app::watch_session::{read_truth, score_session};

use super::Context;

/// Options of `dfr watch`.
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// A model saved by `dfr train`.
    model: PathBuf,
    /// Where the readings come from: `-` (standard input), a CSV file, or
    /// `tcp://127.0.0.1:PORT` (dfr watch connects to a server on a loopback address that
    /// sends the lines). A header line first (`t`, the model's sensors, optionally `object_id`:
    /// one stream per id), then one reading per line.
    #[arg(long, default_value = "-")]
    input: String,
    /// How actions are cut: `auto` (at change points of the sensors, 12 to 120 readings) or a
    /// fixed window of N readings.
    #[arg(long, default_value = "auto")]
    window: String,
    /// Print one JSON object per decision (start_t, end_t, decided_t, action, score, sure,
    /// scores, …) instead of a line of text.
    #[arg(long)]
    json: bool,
    /// The true segments (`dfr simulate mira --stream --truth`): at the end, print on stderr
    /// the share of actions named correctly and the delay of their decisions.
    #[arg(long, value_name = "TRUTH.csv")]
    truth: Option<PathBuf>,
}

/// Runs `dfr watch`.
pub async fn run(ctx: &Context, args: WatchArgs) -> anyhow::Result<()> {
    let segmentation = Segmentation::parse(&args.window)?;
    let input = Input::parse(&args.input)?;
    let truth = args.truth.as_deref().map(read_truth).transpose()?;
    let plugins = ctx.discover_plugins();
    let mut recogniser = Recogniser::load(&args.model, &plugins)?;
    let mut reader = input.open()?;
    let stdout = std::io::stdout();
    let mut kept: Vec<Decision> = Vec::new();
    let mut print = |d: &Decision| -> dfr_app::Result<()> {
        let mut out = stdout.lock();
        if args.json {
            writeln!(out, "{}", d.to_json())?;
        } else {
            let stream = d.stream.as_deref().map(|s| format!("{s} ")).unwrap_or_default();
            writeln!(
                out,
                "{stream}{:.1}–{:.1} s: {} ({:.3}, {})",
                d.start_t,
                d.end_t,
                d.action,
                d.score,
                if d.sure { "sure" } else { "unsure" }
            )?;
        }
        out.flush()?;
        if truth.is_some() {
            kept.push(d.clone());
        }
        Ok(())
    };
    let mut skipped = |s: &dfr_app::watch::SkippedLine| eprintln!("{}: {s}", input.name());
    let request = WatchRequest { segmentation };
    let summary = match watch(
        &mut recogniser,
        &mut reader,
        &input.name(),
        &request,
        &mut print,
        &mut skipped,
    ) {
        Ok(summary) => summary,
        // The reader of the decisions has gone (`dfr watch … | head`): stop quietly, as
        // every dfr command does.
        Err(dfr_app::AppError::Io(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            return Ok(());
        }
        Err(e) => return Err(e.into()),
    };
    let per = |d: std::time::Duration, n: u64| 1e3 * d.as_secs_f64() / n.max(1) as f64;
    let undecided = summary.readings.saturating_sub(summary.decided_readings);
    eprintln!(
        "watched {} readings ({} lines skipped): {} decisions, {} sure; {:.3} ms per reading, \
         {:.1} ms per decision (longest {:.1} ms), {:.1} s in all",
        summary.readings,
        summary.skipped,
        summary.decisions,
        summary.sure,
        per(summary.reading_time, undecided),
        per(summary.decision_time, summary.decided_readings),
        1e3 * summary.max_latency.as_secs_f64(),
        summary.elapsed.as_secs_f64()
    );
    if let Some(truth) = truth {
        let s = score_session(&truth, &kept);
        eprintln!(
            "against the truth: {} of {} actions named correctly ({:.1} %), {} missed; delay \
             from an action's end to its decision {:.2} s on average, {:.2} s at most",
            s.correct,
            s.actions,
            100.0 * s.accuracy(),
            s.missed,
            s.mean_delay,
            s.max_delay
        );
    }
    Ok(())
}
