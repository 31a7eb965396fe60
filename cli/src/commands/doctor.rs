//! `dfr doctor`: checks a workspace — the catalog's integrity (a catalog too damaged to open is
//! reported like any problem, `--json` included), every dataset file against the size and
//! SHA-256 the catalog recorded, every finished run's files against theirs (and their pages'
//! checksums), runs left `running` by a killed process, files nothing names, leftover temporary
//! files — and reports. With `--fix` it repairs what is safe to repair. Exits non-zero while a
//! problem remains.

use anyhow::bail;
use clap::Args;

use super::Context;
use crate::output;

/// Options of `dfr doctor`.
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// Repair what can be: mark interrupted runs failed, remove temporary files of ended
    /// processes, and remove orphan files and run folders older than ten minutes.
    #[arg(long)]
    fix: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `dfr doctor`.
pub async fn run(ctx: &Context, args: DoctorArgs) -> anyhow::Result<()> {
    let (health, repaired) = dfr_app::doctor::check(&ctx.workspace, args.fix).await?;
    let problems = health.problems.len();
    if args.json {
        output::json(&dfr_app::doctor::to_json(&ctx.workspace, &health, &repaired))?;
    } else {
        println!(
            "workspace {}: catalog integrity {}; {} dataset file(s), {} run(s) and {} run file(s) \
             checked",
            ctx.workspace.display(),
            health.integrity.join("; "),
            health.datasets_checked,
            health.runs_checked,
            health.run_files_checked
        );
        for line in &repaired {
            println!("repaired: {line}");
        }
        for p in &health.in_progress {
            println!("in progress (a live process is writing it): {p}");
        }
        if problems == 0 {
            println!("no problems found");
        } else {
            let mut table = output::table(["problem", "what", "detail", "--fix"]);
            for p in &health.problems {
                table.add_row(vec![
                    p.kind.to_string(),
                    p.subject.clone(),
                    p.detail.clone(),
                    if p.fixable { "yes" } else { "no" }.to_string(),
                ]);
            }
            println!("{table}");
        }
    }
    if problems > 0 {
        bail!("{problems} problem(s) found in workspace {}", ctx.workspace.display());
    }
    Ok(())
}
