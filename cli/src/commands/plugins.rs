//! `dfr plugins`: list the plugins found, check one for conformance, run one on a dataset, or
//! write a new plugin crate (`new`, the SDK's template).

use std::path::PathBuf;

use clap::builder::PossibleValuesParser;
use clap::{Args, Subcommand};
use dfr_app::features::parse_settings;
use dfr_app::plugins::{TEMPLATE_KINDS, new_plugin, parameters_line};
use dfr_app::stage::{self, StageRun, summarise};
use dfr_host::plugin_host::Discovery;
use dfr_store::{OutputFormat, check_output_file, write_table_file};

use super::Context;
use crate::output;

/// Options of `dfr plugins`.
#[derive(Debug, Args)]
pub struct PluginsArgs {
    #[command(subcommand)]
    action: Option<PluginsAction>,
    /// Print a JSON array instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Subcommand)]
enum PluginsAction {
    /// Write a new plugin crate (Cargo.toml, src/lib.rs with the stage and one unit test) that
    /// builds against the SDK out of any workspace and passes `dfr plugins check`.
    New {
        /// The plugin's name: lowercase letters, digits and '_' (the library is
        /// libdfr_plugin_NAME.so).
        name: String,
        /// What the stage does.
        #[arg(long, value_parser = PossibleValuesParser::new(TEMPLATE_KINDS.map(|k| k.name())))]
        kind: String,
        /// The crate's folder (created; must be empty) [default: ./NAME].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// The SDK to depend on by path [default: the SDK this dfr was built from].
        #[arg(long, value_name = "PATH")]
        sdk: Option<PathBuf>,
    },
    /// Run the conformance suite on a plugin library file.
    Check {
        /// The shared library.
        file: PathBuf,
        /// Print the results as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run one stage on a stored dataset's panel (fit on its train rows first if it is fitted).
    Run {
        /// The plugin's name.
        name: String,
        /// The dataset.
        dataset: String,
        /// A parameter, as KEY=VALUE (the value is read as JSON, else as text); repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Write the output table here (.csv or .parquet) instead of printing a summary.
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Replace the `--out` file if it exists.
        #[arg(long)]
        force: bool,
    },
}

impl Context {
    /// The plugins on the search path (`dfr_app::plugins::discover`).
    pub fn discover_plugins(&self) -> Discovery {
        dfr_app::plugins::discover(&self.plugin_dirs, &self.workspace)
    }
}

/// `dfr plugins new`: the SDK's template written out (`dfr_app::plugins::new_plugin`).
fn new_crate(
    name: &str,
    kind: &str,
    out: Option<PathBuf>,
    sdk: Option<PathBuf>,
) -> anyhow::Result<()> {
    let made = new_plugin(name, kind, out.as_deref(), sdk.as_deref())?;
    for file in &made.files {
        println!("wrote {}", file.display());
    }
    println!(
        "build it with `cargo build --release` in {}; the plugin is target/release/{}",
        made.dir.display(),
        made.library_file
    );
    Ok(())
}

/// Runs `dfr plugins …`.
pub async fn run(ctx: &Context, args: PluginsArgs) -> anyhow::Result<()> {
    match args.action {
        None => list(ctx, args.json),
        Some(PluginsAction::New { name, kind, out, sdk }) => new_crate(&name, &kind, out, sdk),
        Some(PluginsAction::Check { file, json }) => check(&file, json || args.json),
        Some(PluginsAction::Run { name, dataset, set, out, force }) => {
            if let Some(out) = &out {
                check_output_file(out, OutputFormat::Table, &ctx.workspace, force)?;
            }
            run_stage(ctx, &name, &dataset, &set, out).await
        }
    }
}

fn list(ctx: &Context, json_out: bool) -> anyhow::Result<()> {
    let found = ctx.discover_plugins();
    for warning in dfr_app::plugins::warnings(&found) {
        eprintln!("warning: {warning}");
    }
    if json_out {
        return output::json(&dfr_app::plugins::listing(&found));
    }
    if found.plugins.is_empty() {
        eprintln!("no plugins found; give a folder with --plugin-dir or DFR_PLUGIN_PATH");
        return print_refused(&found);
    }
    let mut table =
        output::table(["name", "version", "kind", "in → out", "parameters", "path", "sha256"]);
    for p in &found.plugins {
        let m = p.library.metadata();
        table.add_row(vec![
            m.name.clone(),
            m.version.clone(),
            m.kind.to_string(),
            format!("{} → {}", m.input, m.output),
            parameters_line(m),
            p.library.path().display().to_string(),
            p.library.sha256()[..12].to_string(),
        ]);
    }
    println!("{table}");
    print_refused(&found)
}

/// The files of the plugin folders that were not loaded, each with why (after the table of
/// those that were).
fn print_refused(found: &Discovery) -> anyhow::Result<()> {
    if found.refused.is_empty() {
        return Ok(());
    }
    let mut table = output::table(["refused", "path", "why"]);
    for r in &found.refused {
        let path = r.path().map(|p| p.display().to_string()).unwrap_or_default();
        table.add_row(vec![r.name.clone(), path, r.error.reason()]);
    }
    println!("{table}");
    Ok(())
}

fn check(file: &std::path::Path, json_out: bool) -> anyhow::Result<()> {
    let (results, failed) = dfr_app::plugins::check(file);
    if json_out {
        output::json(&results)?;
    } else {
        for r in &results {
            let mark = if r.passed { "pass" } else { "FAIL" };
            println!("{mark}  {}  — {}", r.check, r.detail);
        }
        println!("{} passed, {} failed", results.len() - failed, failed);
    }
    if failed > 0 {
        anyhow::bail!("{}: {failed} conformance check(s) failed", file.display());
    }
    Ok(())
}

/// `dfr plugins run`: the stage's output (`dfr_app::stage`) written to `out` or summarised.
async fn run_stage(
    ctx: &Context,
    name: &str,
    dataset: &str,
    set: &[String],
    out: Option<PathBuf>,
) -> anyhow::Result<()> {
    let params = parse_settings(set)?;
    let plugins = ctx.discover_plugins();
    let StageRun { kind, mut output } =
        stage::run_stage(&ctx.workspace, &plugins, name, dataset, &params).await?;
    if let Some(path) = out {
        let rows = write_table_file(&path, &mut output)?;
        println!("wrote {rows} rows of {} to {}", kind, path.display());
        return Ok(());
    }
    let summary = summarise(output, 10)?;
    println!("{} rows of {} ({})", summary.rows, kind, summary.columns.join(", "));
    println!("{}", arrow::util::pretty::pretty_format_batches(&summary.head)?);
    Ok(())
}
