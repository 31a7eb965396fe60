//! `dfr runs`: every run of the workspace — what ran (kind, plugins and their parameters), on
//! which dataset, how it ended and how long it took — so that a run's id can be found again for
//! `dfr trends` and `dfr plot`.

use clap::Args;
use dfr_app::runs::{stage_descriptions, status_line};

use super::Context;
use crate::output;

/// Options of `dfr runs`.
#[derive(Debug, Args)]
pub struct RunsArgs {
    /// Print a JSON array instead of a table.
    #[arg(long)]
    json: bool,
}

/// Lists the runs, oldest first.
pub async fn run(ctx: &Context, args: RunsArgs) -> anyhow::Result<()> {
    let runs = dfr_app::runs::list(&ctx.workspace).await?;
    if args.json {
        return output::json(&runs);
    }
    if runs.is_empty() {
        eprintln!(
            "no runs in {}; make one with `dfr mine DATASET` or `dfr run PIPELINE.toml`",
            ctx.workspace.display()
        );
        return Ok(());
    }
    let mut table = output::table([
        "id",
        "kind",
        "dataset",
        "output",
        "stages (plugin version: parameters)",
        "status",
        "created (UTC)",
        "duration",
    ]);
    for r in &runs {
        table.add_row(vec![
            r.id.to_string(),
            r.kind.clone(),
            r.dataset.clone(),
            r.output.clone().unwrap_or_default(),
            stage_descriptions(r).join("\n"),
            status_line(r),
            r.created.replace('T', " ").split('.').next().unwrap_or_default().to_string(),
            r.duration_seconds.map(duration).unwrap_or_default(),
        ]);
    }
    println!("{table}");
    Ok(())
}

/// Seconds as `0.84 s`, or `3 min 05 s` from a minute on.
fn duration(seconds: f64) -> String {
    if seconds < 60.0 {
        format!("{seconds:.2} s")
    } else {
        let whole = seconds.round() as u64;
        format!("{} min {:02} s", whole / 60, whole % 60)
    }
}
