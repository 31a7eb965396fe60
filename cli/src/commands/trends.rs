//! `dfr trends RUN`: what a run whose output is trends found (`dfr mine`, or `dfr run` of a
//! mining pipeline) — class-level trends (their peaks and support) from the catalog, or
//! object-level summaries from the run's Parquet file. The query is checked against the run
//! first: a class, sensor, pair or t it does not have is an error listing what it has.

use std::io::Write as _;

use clap::{Args, ValueEnum};
use dfr_app::trends::{TrendRows, parse_query_pair};
use dfr_store::{ObjectQuery, TrendQuery};

use super::Context;
use crate::output;

/// Which trends a query reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Level {
    /// The mean trend of each (class, pair), with its support.
    Class,
    /// Each (object, pair) trend.
    Object,
}

/// Options of `dfr trends`.
#[derive(Debug, Args)]
pub struct TrendsArgs {
    /// The run's id (as `dfr mine` or `dfr run` printed it; `dfr runs` lists them).
    pub run: i64,
    /// Trends whose peak is at this t (1-based).
    #[arg(long)]
    pub peak_at: Option<i64>,
    /// Only this pair, `A,B`.
    #[arg(long, value_name = "A,B")]
    pub pair: Option<String>,
    /// Only this class.
    #[arg(long)]
    pub class: Option<String>,
    /// The K strongest by peak magnitude.
    #[arg(long)]
    pub top: Option<usize>,
    /// At least this support (class level).
    #[arg(long)]
    pub min_support: Option<f64>,
    /// Class-level (default) or object-level trends.
    #[arg(long, value_enum, default_value = "class")]
    pub level: Level,
    /// Print a JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dfr trends`.
pub async fn run(ctx: &Context, args: TrendsArgs) -> anyhow::Result<()> {
    let pair = args.pair.as_deref().map(parse_query_pair).transpose()?;
    let query = TrendQuery {
        peak_at: args.peak_at,
        pair,
        class: args.class.clone(),
        min_support: args.min_support,
        top: args.top,
    };
    let ws = ctx.workspace_holding(format!("no run {}", args.run)).await?;
    let level = match args.level {
        Level::Class => dfr_app::trends::Level::Class,
        Level::Object => dfr_app::trends::Level::Object,
    };
    let found = dfr_app::trends::trends(&ws, args.run, &query, level).await;
    ws.close().await;
    render(found?, args.json)
}

/// Shows what a trends query found: a table (class- or object-level columns), or JSON.
pub fn render(found: TrendRows, json: bool) -> anyhow::Result<()> {
    let level = match &found {
        TrendRows::Class(_) => Level::Class,
        TrendRows::Object(_) => Level::Object,
    };
    let rows = match found {
        TrendRows::Object(found) if json => return print_object_json(&found),
        TrendRows::Object(found) => {
            serde_json::Value::Array(found.rows().map(|r| serde_json::json!(r)).collect())
        }
        TrendRows::Class(rows) => serde_json::to_value(rows)?,
    };
    if json {
        return output::json(&rows);
    }
    let list = rows.as_array().cloned().unwrap_or_default();
    if list.is_empty() {
        println!("no trends match");
        return Ok(());
    }
    let fmt = |v: &serde_json::Value| match v {
        serde_json::Value::Number(n) => n.as_f64().map_or(n.to_string(), |x| {
            if x.fract() == 0.0 && x.abs() < 1e15 { format!("{x}") } else { format!("{x:.4}") }
        }),
        serde_json::Value::Null => String::new(),
        other => other.as_str().map_or(other.to_string(), str::to_string),
    };
    let columns: &[&str] = match level {
        Level::Class => &["class", "a", "b", "peak_t", "peak_value", "support", "objects"],
        Level::Object => {
            &["object_id", "class", "a", "b", "peak_t", "peak_value", "mean", "max_abs"]
        }
    };
    let mut table = output::table(columns.iter().copied());
    for row in &list {
        table.add_row(columns.iter().map(|c| fmt(&row[*c])).collect::<Vec<_>>());
    }
    println!("{table}");
    Ok(())
}

/// Prints object-level rows as a pretty JSON array (the layout `output::json` prints), one row
/// at a time, without first building the whole document in memory. A reader that closes the
/// pipe early (`| head`) ends the output quietly.
fn print_object_json(found: &ObjectQuery) -> anyhow::Result<()> {
    match write_object_json(found) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}

fn write_object_json(found: &ObjectQuery) -> std::io::Result<()> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::with_capacity(1 << 16, stdout.lock());
    let mut first = true;
    out.write_all(b"[")?;
    for row in found.rows() {
        out.write_all(if first { b"\n" } else { b",\n" })?;
        first = false;
        let text = serde_json::to_string_pretty(&row).map_err(std::io::Error::other)?;
        for (i, line) in text.lines().enumerate() {
            if i > 0 {
                out.write_all(b"\n")?;
            }
            out.write_all(b"  ")?;
            out.write_all(line.as_bytes())?;
        }
    }
    out.write_all(if first { b"]\n" } else { b"\n]\n" })?;
    out.flush()?;
    Ok(())
}
