//! Importing a table held in memory (a pandas or polars DataFrame handed over through Arrow, in
//! the long layout `object_id, label, [split,] t, <sensors…>`) as a dataset. The rows are
//! validated by the Parquet importer's own check ([`ParquetSource::from_memory`]), so a table
//! is refused for exactly what a file would be, with the same messages, before the workspace
//! is opened for writing.

use std::path::Path;

use arrow::array::{RecordBatch, RecordBatchReader};
use dfr_core::sources::ImportOptions;
use dfr_core::sources::parquet::ParquetSource;
use dfr_store::{ImportOutcome, Workspace, check_dataset_name};

use crate::datasets::import_source;
use crate::error::Result;
use crate::progress::Progress;

/// The format the catalog records for a dataset imported from memory.
pub const FRAME_FORMAT: &str = "arrow";

/// Imports the record batches of `reader` (named `shown` in messages, e.g. "the DataFrame") as
/// dataset `name` into the workspace at `root` (created if missing). Every batch is read and
/// validated before anything is written; `replace` replaces a dataset of the same name that
/// holds other content.
pub async fn import_batches(
    root: &Path,
    reader: Box<dyn RecordBatchReader + Send>,
    shown: &str,
    name: &str,
    options: &ImportOptions,
    replace: bool,
    progress: &dyn Progress,
) -> Result<ImportOutcome> {
    check_dataset_name(name)?;
    let schema = reader.schema();
    let batches: Vec<RecordBatch> = reader.collect::<std::result::Result<_, _>>()?;
    progress.start(&format!("checking {shown}"), None, "");
    let checked = ParquetSource::from_memory(&schema, batches, shown, options);
    progress.finish();
    let mut source = checked?;
    let ws = Workspace::open_or_create(root).await?;
    let outcome = import_source(&ws, &mut source, name, FRAME_FORMAT, replace, progress).await;
    ws.close().await;
    outcome
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{Float64Array, Int64Array, RecordBatchIterator, StringArray};
    use arrow::datatypes::{DataType, Field, Schema};

    use super::*;
    use crate::NoProgress;

    fn table(t: Vec<i64>) -> Box<dyn RecordBatchReader + Send> {
        let n = t.len();
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("t", DataType::Int64, false),
            Field::new("x", DataType::Float64, true),
        ]));
        let ids: Vec<&str> = (0..n).map(|i| if i < n / 2 { "a" } else { "b" }).collect();
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![
                Arc::new(StringArray::from(ids.clone())),
                Arc::new(StringArray::from(ids)),
                Arc::new(Int64Array::from(t)),
                Arc::new(Float64Array::from((0..n).map(|i| i as f64).collect::<Vec<_>>())),
            ],
        )
        .expect("a batch");
        Box::new(RecordBatchIterator::new(vec![Ok(batch)], schema))
    }

    #[tokio::test]
    async fn a_table_is_stored_as_a_file_would_be() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let outcome = import_batches(
            dir.path(),
            table(vec![1, 2, 3, 1, 2, 3]),
            "the DataFrame",
            "frame",
            &ImportOptions::default(),
            false,
            &NoProgress,
        )
        .await
        .expect("imported");
        let d = crate::datasets::summary(&outcome);
        assert_eq!((d.objects, d.sensors, d.classes, d.min_length), (2, 1, 2, 3));
    }

    #[tokio::test]
    async fn a_bad_table_is_refused_by_name_and_nothing_is_written() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let root = dir.path().join("ws");
        let e = import_batches(
            &root,
            table(vec![1, 1, 3, 1, 2, 3]),
            "the DataFrame",
            "frame",
            &ImportOptions::default(),
            false,
            &NoProgress,
        )
        .await
        .expect_err("t repeats");
        assert!(e.to_string().contains("the DataFrame"), "{e}");
        assert!(!root.exists(), "nothing written");
    }
}
