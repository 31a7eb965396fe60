//! One plugin stage run on a stored dataset's panel (`dfr plugins run`): a plugin tried on its
//! own, outside a pipeline. A fitted stage is fitted on the panel first (it reads the split
//! column for its train rows), then applied to the whole panel; its output table streams back
//! to the caller, to be written to a file or shown.

use std::path::Path;

use arrow::array::{RecordBatch, RecordBatchReader};
use dfr_host::plugin_host::{Discovery, PluginOutput};
use dfr_plugin_sdk::TableKind;
use serde_json::{Map, Value};

use crate::error::Result;

/// What a stage gave: its output table's kind and the table itself, as a stream.
#[derive(Debug)]
pub struct StageRun {
    /// The kind of table the plugin declares it writes.
    pub kind: TableKind,
    /// The output, read batch by batch.
    pub output: PluginOutput,
}

/// A stage's output read through: its size, its columns and its first rows.
#[derive(Debug)]
pub struct StageSummary {
    /// Rows in all.
    pub rows: usize,
    /// The output's column names.
    pub columns: Vec<String>,
    /// The first rows (at most the number asked for), as read.
    pub head: Vec<RecordBatch>,
}

/// Reads a whole output, counting its rows and keeping its first `head` rows (what `dfr
/// plugins run` shows of a stage it does not write to a file).
pub fn summarise(output: impl RecordBatchReader, head: usize) -> Result<StageSummary> {
    let columns = output.schema().fields().iter().map(|f| f.name().clone()).collect();
    let (mut rows, mut kept, mut batches) = (0, 0, Vec::new());
    for batch in output {
        let batch = batch?;
        rows += batch.num_rows();
        if kept < head {
            let take = batch.num_rows().min(head - kept);
            kept += take;
            batches.push(batch.slice(0, take));
        }
    }
    Ok(StageSummary { rows, columns, head: batches })
}

/// Runs plugin `name` with `params` (checked by the host against what it declares) on dataset
/// `dataset` of the workspace at `root`.
pub async fn run_stage(
    root: &Path,
    plugins: &Discovery,
    name: &str,
    dataset: &str,
    params: &Map<String, Value>,
) -> Result<StageRun> {
    let library = plugins.get(name)?;
    let ws = crate::workspace::holding(root, format!("no dataset named '{dataset}'")).await?;
    let fit_input = ws.panel_batches(dataset).await;
    let apply_input = ws.panel_batches(dataset).await;
    ws.close().await;
    let mut stage = library.instantiate(params)?;
    if library.metadata().fitted {
        stage.fit(fit_input?)?;
    }
    let output = stage.apply(apply_input?)?;
    Ok(StageRun { kind: library.metadata().output, output })
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{Int64Array, RecordBatchIterator};
    use arrow::datatypes::{DataType, Field, Schema};

    use super::*;

    #[test]
    fn a_summary_counts_every_row_and_keeps_only_the_first() {
        let schema = Arc::new(Schema::new(vec![Field::new("x", DataType::Int64, false)]));
        let batch = |from: i64, n: i64| {
            let column = Arc::new(Int64Array::from_iter_values(from..from + n));
            RecordBatch::try_new(schema.clone(), vec![column]).expect("a batch")
        };
        let batches = vec![Ok(batch(0, 4)), Ok(batch(4, 8)), Ok(batch(12, 5))];
        let s = summarise(RecordBatchIterator::new(batches, schema.clone()), 10).expect("read");
        assert_eq!((s.rows, s.columns.as_slice()), (17, ["x".to_string()].as_slice()));
        let kept: Vec<usize> = s.head.iter().map(RecordBatch::num_rows).collect();
        assert_eq!(kept, [4, 6], "ten rows kept, the rest only counted");
    }
}
