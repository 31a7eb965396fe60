//! Printing results: JSON on stdout for `--json`, aligned tables otherwise.

use comfy_table::presets::UTF8_BORDERS_ONLY;
use comfy_table::{ContentArrangement, Table};
use dfr_host::evaluation::Evaluation;
use serde::Serialize;

/// Prints `value` as pretty JSON on stdout.
pub fn json<T: Serialize + ?Sized>(value: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

/// A table with a header row, ready for rows.
pub fn table<I, S>(header: I) -> Table
where
    I: IntoIterator<Item = S>,
    S: Into<comfy_table::Cell>,
{
    let mut table = Table::new();
    table.load_style(UTF8_BORDERS_ONLY).set_content_arrangement(ContentArrangement::Dynamic);
    table.set_header(header);
    table
}

/// A test part's scores in one line, `N <objects> — accuracy …, MSE …` (`dfr train`, `dfr run`).
pub fn scores(e: &Evaluation, objects: &str) -> String {
    format!(
        "{} {objects} — accuracy {:.1} %, boundary 0.1 {:.1} %, boundary 0.2 {:.1} %, MSE {:.3}",
        e.objects,
        100.0 * e.accuracy,
        100.0 * e.boundary_01,
        100.0 * e.boundary_02,
        e.mse
    )
}
