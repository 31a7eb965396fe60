//! `dfr import FILE`: the arguments and what the import did (the work is `dfr_app::datasets`).

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use dfr_app::datasets::{self, ImportRequest};
use dfr_core::sources::{DiscreteDeclaration, Format, ImportOptions};
use dfr_store::ImportOutcome;

use super::Context;
use crate::progress::Bars;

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
    #[command(flatten)]
    columns: Columns,
}

/// How a file's columns are read (`dfr import`, `dfr predict`).
#[derive(Debug, Args)]
pub struct Columns {
    /// Declare a sensor discrete (its values read as states, numbers too, e.g. a 0/1 gripper),
    /// optionally with its states in order: NAME or NAME:s1,s2,…
    #[arg(long, value_name = "NAME[:STATES]", value_parser = DiscreteDeclaration::parse)]
    discrete: Vec<DiscreteDeclaration>,
    /// The column holding object ids (long CSV and Parquet).
    #[arg(long, default_value = "object_id")]
    id_column: String,
    /// The column holding class labels (`dfr predict`: read when present).
    #[arg(long, default_value = "label")]
    label_column: String,
    /// The column holding reading times.
    #[arg(long, default_value = "t")]
    time_column: String,
    /// The column holding the split (train/test), read when present.
    #[arg(long, default_value = "split")]
    split_column: String,
}

impl Columns {
    /// The import options of these columns; `label_optional`: whether an object may lack its
    /// class (new recordings to classify) or not (a dataset, for classifying).
    pub fn options(self, label_optional: bool) -> ImportOptions {
        ImportOptions {
            id_column: self.id_column,
            label_column: self.label_column,
            label_optional,
            time_column: self.time_column,
            split_column: self.split_column,
            discrete: self.discrete,
        }
    }
}

/// Imports the file through `dfr_app::datasets` and tells what it did.
pub async fn run(ctx: &Context, args: ImportArgs) -> anyhow::Result<()> {
    let request = ImportRequest {
        file: args.file,
        name: args.name,
        format: args.format.map(Format::from),
        replace: args.replace,
        options: args.columns.options(false),
    };
    report(&datasets::import_file(&ctx.workspace, &request, &Bars::default()).await?);
    Ok(())
}

/// Tells the user what an import did.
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
