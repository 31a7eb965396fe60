//! `dfr import FILE`.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use dfr_core::sources::{self, DiscreteDeclaration, Format, ImportOptions, PanelSource};
use dfr_store::{ImportOutcome, Workspace, check_dataset_name};

use super::Context;
use crate::progress;

/// The formats `--format` names.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// Long CSV: `object_id,label,t,<sensors…>`.
    Csv,
    /// Parquet in the long layout.
    Parquet,
    /// UEA/UCR `.ts`.
    Ts,
    /// Weka ARFF (flat or relational).
    Arff,
}

impl From<FormatArg> for Format {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Csv => Format::Csv,
            FormatArg::Parquet => Format::Parquet,
            FormatArg::Ts => Format::Ts,
            FormatArg::Arff => Format::Arff,
        }
    }
}

/// Options of `dfr import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The file to import; `-` reads standard input (then --format is needed). The input is
    /// read once, so a pipe, a FIFO or `<(command)` imports as a file does.
    file: PathBuf,
    /// The dataset's name (default: the file name without its extension).
    #[arg(long)]
    name: Option<String>,
    /// The file's format (default: from its extension).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Replace a dataset of the same name that holds other content.
    #[arg(long)]
    replace: bool,
    /// Declare a sensor discrete, optionally with its states in order: NAME or NAME:s1,s2,…
    #[arg(long, value_name = "NAME[:STATES]", value_parser = DiscreteDeclaration::parse)]
    discrete: Vec<DiscreteDeclaration>,
    /// The column holding object ids (long CSV and Parquet).
    #[arg(long, default_value = "object_id")]
    id_column: String,
    /// The column holding class labels.
    #[arg(long, default_value = "label")]
    label_column: String,
    /// The column holding reading times.
    #[arg(long, default_value = "t")]
    time_column: String,
    /// The column holding the split (train/test), read when present.
    #[arg(long, default_value = "split")]
    split_column: String,
}

/// Reads the input once into the workspace, validates that copy, then imports it.
pub async fn run(ctx: &Context, args: ImportArgs) -> anyhow::Result<()> {
    let name = match &args.name {
        Some(n) => n.clone(),
        None => default_name(&args.file)?,
    };
    check_dataset_name(&name)?;
    let options = ImportOptions {
        id_column: args.id_column,
        label_column: args.label_column,
        // A dataset is for classifying: every object needs its class.
        label_optional: false,
        time_column: args.time_column,
        split_column: args.split_column,
        discrete: args.discrete,
    };
    // Before anything is read: standard input has no extension to tell the format by.
    let format = sources::format_of(&args.file, args.format.map(Format::from))?;
    let shown = shown_name(&args.file);
    tracing::info!("reading {shown} ({})", format.name());
    let started = std::time::Instant::now();
    let spinner = progress::spinner(format!("checking {shown}"));
    let spool_dir = Workspace::spool_folder(&ctx.workspace);
    let opened = sources::open_once(&args.file, Some(format), &options, &spool_dir);
    spinner.finish_and_clear();
    let mut source = opened?;
    tracing::info!(
        "validated {shown}: {} objects, {} sensors in {:.2} s",
        source.object_count().map_or("?".to_string(), |n| n.to_string()),
        source.sensors().len(),
        started.elapsed().as_secs_f64()
    );
    let ws = ctx.workspace_for_writing().await?;
    let outcome = import_into(&ws, source.as_mut(), &name, format.name(), args.replace).await;
    ws.close().await;
    report(&outcome?);
    Ok(())
}

/// How messages name the input: `stdin` for `-`.
fn shown_name(file: &Path) -> String {
    if file == Path::new(sources::spool::STDIN) {
        "stdin".to_string()
    } else {
        file.display().to_string()
    }
}

/// Imports a validated source with a progress bar.
pub async fn import_into(
    ws: &Workspace,
    source: &mut dyn PanelSource,
    name: &str,
    format: &str,
    replace: bool,
) -> anyhow::Result<ImportOutcome> {
    let started = std::time::Instant::now();
    let bar = progress::objects(format!("importing {name}"), source.object_count());
    let outcome = ws.import(source, name, format, replace, &mut |n| bar.set_position(n)).await;
    bar.finish_and_clear();
    let outcome = outcome?;
    let (ImportOutcome::Imported(d) | ImportOutcome::Replaced(d) | ImportOutcome::Unchanged(d)) =
        &outcome;
    tracing::info!(
        "stored dataset '{}': {} objects, {} readings in {} ({:.2} s)",
        d.name,
        d.objects,
        d.readings,
        d.file,
        started.elapsed().as_secs_f64()
    );
    Ok(outcome)
}

/// Tells the user what the import did.
pub fn report(outcome: &ImportOutcome) {
    let (verb, d) = match outcome {
        ImportOutcome::Imported(d) => ("imported", d),
        ImportOutcome::Replaced(d) => ("replaced", d),
        ImportOutcome::Unchanged(d) => {
            println!("dataset '{}' already holds this content: nothing to do", d.name);
            return;
        }
    };
    println!(
        "{verb} dataset '{}': {} objects, {} sensors, {} classes, lengths {}–{}",
        d.name, d.objects, d.sensors, d.classes, d.min_length, d.max_length
    );
}

fn default_name(file: &Path) -> anyhow::Result<String> {
    if file == Path::new(sources::spool::STDIN) {
        anyhow::bail!(
            "standard input has no file name to make a dataset name from; pass --name NAME"
        );
    }
    let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
    if check_dataset_name(stem).is_err() {
        anyhow::bail!(
            "cannot make a dataset name from the file name '{}'; pass --name NAME",
            file.display()
        );
    }
    Ok(stem.to_string())
}
