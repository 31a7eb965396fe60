//! `dfr import FILE`: the arguments and what the import did (the work is `dfr_app::datasets`).

use std::path::PathBuf;

use clap::Args;
use clap::builder::{PossibleValuesParser, TypedValueParser as _};
use dfr_app::datasets::{self, FORMATS, ImportRequest, format_named};
use dfr_core::sources::{DiscreteDeclaration, Format, ImportOptions};
use dfr_store::ImportOutcome;

use super::Context;
use crate::progress::Bars;

/// Options of `dfr import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The file to import; `-` reads standard input (then --format is needed). The input is
    /// read once, so a pipe, a FIFO or `<(command)` imports as a file does.
    file: PathBuf,
    /// The dataset's name (default: the file name without its extension).
    #[arg(long)]
    name: Option<String>,
    /// Replace a dataset of the same name that holds other content.
    #[arg(long)]
    replace: bool,
    #[command(flatten)]
    columns: Columns,
}

/// How a file is read (`dfr import`, `dfr predict`): its format and its columns.
#[derive(Debug, Args)]
pub struct Columns {
    /// The file's format: csv (long CSV, `object_id,label,t,<sensors…>`), parquet (the same
    /// long layout), ts (UEA/UCR) or arff (Weka, flat or relational); default: from its
    /// extension.
    #[arg(long, value_parser = PossibleValuesParser::new(FORMATS.map(Format::name))
        .try_map(|name| format_named(&name)))]
    pub format: Option<Format>,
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
        format: args.columns.format,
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
