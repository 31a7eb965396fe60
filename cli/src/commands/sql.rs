//! `dfr sql 'SELECT …'`: read-only SQL over the catalog, for questions the flags do not cover.

use clap::Args;
use dfr_store::Workspace;
use serde_json::{Map, Value};

use super::Context;
use crate::output;

/// Options of `dfr sql`.
#[derive(Debug, Args)]
pub struct SqlArgs {
    /// One SQL statement (the catalog is opened read-only; a write is refused).
    pub query: String,
    /// Print a JSON array of objects instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dfr sql`.
pub async fn run(ctx: &Context, args: SqlArgs) -> anyhow::Result<()> {
    let (columns, rows) = Workspace::read_only_query(&ctx.workspace, &args.query).await?;
    render(&columns, rows, args.json)
}

/// Shows a query's rows: a table, or a JSON array of objects keyed by column.
pub fn render(columns: &[String], rows: Vec<Vec<Value>>, json: bool) -> anyhow::Result<()> {
    if json {
        let list: Vec<Value> = rows
            .into_iter()
            .map(|r| Value::Object(columns.iter().cloned().zip(r).collect::<Map<_, _>>()))
            .collect();
        return output::json(&list);
    }
    let mut table = output::table(columns.iter().map(String::as_str));
    for row in rows {
        table.add_row(
            row.iter()
                .map(|v| match v {
                    Value::String(s) => s.clone(),
                    Value::Null => String::new(),
                    other => other.to_string(),
                })
                .collect::<Vec<_>>(),
        );
    }
    println!("{table}");
    Ok(())
}
