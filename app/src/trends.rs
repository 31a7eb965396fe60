//! Trend queries: what a run whose output is a trends table found (a mining run with any miner,
//! or a pipeline run ending in trends) — class-level trends from the catalog, or object-level
//! summaries from the run's Parquet file, each query checked against the run first.

use dfr_store::{ClassTrendRow, ObjectQuery, TrendQuery, Workspace, query_object_summaries};

use crate::error::Result;
use crate::mine::value_label;

/// Which trends a query reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// The mean trend of each (class, pair), with its support.
    Class,
    /// Each (object, pair) trend.
    Object,
}

/// What a trends query found: class-level rows (few: classes × pairs of one run), or an
/// object-level result (up to millions of rows) kept columnar until shown.
#[derive(Debug)]
pub enum TrendRows {
    /// Class-level rows.
    Class(Vec<ClassTrendRow>),
    /// Object-level rows.
    Object(ObjectQuery),
}

/// The trends of `run` matching `query`. A class, pair or t the run does not have is an error
/// listing what it has; a valid question with no answer is an empty result.
pub async fn trends(
    ws: &Workspace,
    run: i64,
    query: &TrendQuery,
    level: Level,
) -> Result<TrendRows> {
    let found = ws.checked_trends_run(run, query).await?;
    Ok(match level {
        Level::Class => TrendRows::Class(ws.class_trends(run, query).await?),
        // Only the row groups and pages whose statistics can match are read.
        Level::Object => TrendRows::Object(query_object_summaries(&found.summaries_file, query)?),
    })
}

/// How a run's trend values are named: "dFr" for the stock miner, else the miner's name (for
/// a pipeline, the last stage's).
pub async fn run_value_label(ws: &Workspace, run: i64) -> Result<String> {
    let Some(record) = ws.run_record(run).await? else {
        return Ok(value_label(crate::mine::DEFAULT_MINER));
    };
    let miner = record.outputs["miner"]["name"]
        .as_str()
        .map(str::to_string)
        .or_else(|| {
            let plugins = record.plugins.as_array()?;
            let last = if record.kind == "mine" { plugins.get(1) } else { plugins.last() };
            last.and_then(|p| p["name"].as_str()).map(str::to_string)
        })
        .unwrap_or_else(|| crate::mine::DEFAULT_MINER.to_string());
    Ok(value_label(&miner))
}

/// Parses a query's pair, `A,B` (`--pair` of `dfr trends` and `dfr plot`). Unlike a miner's
/// `pairs` (the SDK's `parse_pair`), a pair of a sensor with itself is read as written, so that
/// the run's check can say it has no such pair and list the pairs it has.
pub fn parse_query_pair(text: &str) -> Result<(String, String)> {
    match text.split_once(',') {
        Some((a, b)) => Ok((a.trim().to_string(), b.trim().to_string())),
        None => Err(crate::AppError::invalid(format!("--pair '{text}': write a pair as A,B"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_query_pair_is_two_trimmed_names() {
        let pair = parse_query_pair(" lift_m , gripper").expect("a pair");
        assert_eq!(pair, ("lift_m".to_string(), "gripper".to_string()));
        assert_eq!(parse_query_pair("a,a").expect("read as written").1, "a");
        let e = parse_query_pair("lift_m").expect_err("no comma");
        assert_eq!(e.to_string(), "--pair 'lift_m': write a pair as A,B");
    }
}
