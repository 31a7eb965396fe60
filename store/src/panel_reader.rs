//! Reading a dataset file with its columns decoded on two threads.
//!
//! Decoding a dataset's Parquet file (zstd, then the values) is most of what a pass over it
//! costs — `dfr mine` reads the file twice, once to fit the normaliser and once to mine — and
//! one thread decodes every column in turn. Here the columns are split into two groups of
//! about equal compressed size, each group read by its own Parquet reader on its own thread,
//! through its own handle on the file (its pages checked as [`CheckedFile`] checks them), a
//! few batches ahead of the consumer; the
//! consumer gets the groups' batches put back together, column for column, in the file's
//! order: the batches one reader would have given, on two cores instead of one.

use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use arrow::array::{ArrayRef, RecordBatch, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::{ArrowReaderMetadata, ParquetRecordBatchReaderBuilder};

use crate::page_checksums::CheckedFile;

/// Batches each group's reader may decode ahead of the consumer.
const AHEAD: usize = 2;

/// The root columns split into two groups of about equal compressed size (each group's
/// indices in file order), or `None` when the file is not worth splitting: fewer than two
/// columns, nested columns, or a single core.
fn groups(metadata: &ArrowReaderMetadata) -> Option<[Vec<usize>; 2]> {
    let parquet = metadata.metadata();
    let columns = metadata.schema().fields().len();
    let leaves = parquet.file_metadata().schema_descr().num_columns();
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    if columns < 2 || leaves != columns || cores < 2 {
        return None;
    }
    let mut sizes: Vec<(i64, usize)> = (0..columns)
        .map(|c| {
            let size: i64 =
                parquet.row_groups().iter().map(|g| g.column(c).compressed_size()).sum();
            (size, c)
        })
        .collect();
    sizes.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut groups = [Vec::new(), Vec::new()];
    let mut totals = [0i64; 2];
    for (size, c) in sizes {
        let lighter = usize::from(totals[1] < totals[0]);
        groups[lighter].push(c);
        totals[lighter] += size;
    }
    for g in &mut groups {
        g.sort_unstable();
    }
    groups.iter().all(|g| !g.is_empty()).then_some(groups)
}

/// The batches of `file` (read with `metadata`, `batch_size` rows at a time) with its columns
/// decoded on two threads, or `None` when [`groups`] finds it not worth splitting (the caller
/// reads it on one thread).
pub(crate) fn read_in_two(
    file: CheckedFile,
    metadata: &ArrowReaderMetadata,
    batch_size: usize,
) -> Result<Result<TwoReaders, CheckedFile>, parquet::errors::ParquetError> {
    let Some(groups) = groups(metadata) else { return Ok(Err(file)) };
    // Each reader has its own handle on the file (see [`CheckedFile::reopen`]).
    let second = file.reopen().map_err(|e| parquet::errors::ParquetError::External(e.into()))?;
    let descr = metadata.metadata().file_metadata().schema_descr_ptr();
    let mut readers = Vec::new();
    for (group, file) in groups.iter().zip([file, second]) {
        let reader = ParquetRecordBatchReaderBuilder::new_with_metadata(file, metadata.clone())
            .with_projection(ProjectionMask::roots(&descr, group.iter().copied()))
            .with_batch_size(batch_size)
            .build()?;
        readers.push(reader);
    }
    let mut receivers = Vec::new();
    let mut threads = Vec::new();
    for (i, reader) in readers.into_iter().enumerate() {
        let (to, from): (SyncSender<_>, Receiver<_>) = sync_channel(AHEAD);
        let thread =
            std::thread::Builder::new().name(format!("dataset-read-{i}")).spawn(move || {
                for batch in reader {
                    // The consumer is gone: stop reading.
                    if to.send(batch).is_err() {
                        break;
                    }
                }
            });
        match thread {
            Ok(t) => threads.push(t),
            Err(e) => {
                return Err(parquet::errors::ParquetError::General(format!(
                    "cannot start a thread to read the dataset: {e}"
                )));
            }
        }
        receivers.push(from);
    }
    Ok(Ok(TwoReaders { schema: metadata.schema().clone(), groups, receivers, threads }))
}

/// The batches of the two groups' readers, put back together.
#[derive(Debug)]
pub(crate) struct TwoReaders {
    schema: SchemaRef,
    groups: [Vec<usize>; 2],
    receivers: Vec<Receiver<Result<RecordBatch, ArrowError>>>,
    threads: Vec<JoinHandle<()>>,
}

impl TwoReaders {
    fn join(&self, parts: Vec<RecordBatch>) -> Result<RecordBatch, ArrowError> {
        let rows = parts[0].num_rows();
        if parts.iter().any(|p| p.num_rows() != rows) {
            return Err(ArrowError::ExternalError(
                "the dataset's column readers disagree on the rows of a batch".into(),
            ));
        }
        let mut columns: Vec<Option<ArrayRef>> = vec![None; self.schema.fields().len()];
        for (group, part) in self.groups.iter().zip(&parts) {
            for (&c, column) in group.iter().zip(part.columns()) {
                columns[c] = Some(column.clone());
            }
        }
        let columns = columns.into_iter().collect::<Option<Vec<_>>>().ok_or_else(|| {
            ArrowError::ExternalError("a column of the dataset was not read".into())
        })?;
        RecordBatch::try_new(self.schema.clone(), columns)
    }
}

impl Iterator for TwoReaders {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.receivers.is_empty() {
            return None;
        }
        let mut parts = Vec::with_capacity(self.receivers.len());
        let mut ended = 0;
        for receiver in &self.receivers {
            match receiver.recv() {
                Ok(Ok(part)) => parts.push(part),
                Ok(Err(e)) => {
                    self.receivers.clear();
                    return Some(Err(e));
                }
                Err(_) => ended += 1,
            }
        }
        match ended {
            0 => Some(self.join(parts)),
            n if n == self.receivers.len() => None,
            _ => {
                self.receivers.clear();
                Some(Err(ArrowError::ExternalError(
                    "the dataset's column readers disagree on its rows (one ended early)".into(),
                )))
            }
        }
    }
}

impl RecordBatchReader for TwoReaders {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

impl Drop for TwoReaders {
    /// Stops the readers (their next send fails) and waits for them, so that no thread holds
    /// the file once the reader is dropped.
    fn drop(&mut self) {
        self.receivers.clear();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{Float64Array, StringArray};
    use arrow::datatypes::{DataType, Field, Schema};

    use super::*;
    use crate::page_checksums::open_checked;

    #[test]
    fn two_threads_give_the_batches_one_reader_gives() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("t.parquet");
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("x", DataType::Float64, true),
            Field::new("y", DataType::Float64, false),
            Field::new("g", DataType::Utf8, true),
        ]));
        let rows = 300_000;
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![
                Arc::new(StringArray::from_iter_values((0..rows).map(|i| format!("o{}", i / 7)))),
                Arc::new(Float64Array::from_iter(
                    (0..rows).map(|i| (i % 5 != 0).then_some(i as f64 * 0.25)),
                )),
                Arc::new(Float64Array::from_iter_values((0..rows).map(|i| (i as f64).sin()))),
                Arc::new(StringArray::from_iter(
                    (0..rows).map(|i| (i % 3 != 0).then(|| ["open", "shut"][i % 2])),
                )),
            ],
        )
        .expect("batch");
        // Written as dfr writes its files: every page with its CRC32, checked as it is read
        // (two readers sharing one file position would read each other's bytes and fail it).
        let mut input = arrow::array::RecordBatchIterator::new([Ok(batch)], schema);
        crate::write_table_file(&path, &mut input).expect("writes");
        let (_, metadata) = open_checked(&path, Default::default()).expect("opens");
        assert!(metadata.metadata().num_row_groups() >= 1);

        let read = |batch_size| {
            let (file, metadata) = open_checked(&path, Default::default()).expect("opens");
            let one: Vec<RecordBatch> =
                ParquetRecordBatchReaderBuilder::new_with_metadata(file, metadata.clone())
                    .with_batch_size(batch_size)
                    .build()
                    .expect("reader")
                    .collect::<Result<_, _>>()
                    .expect("reads");
            let (file, metadata) = open_checked(&path, Default::default()).expect("opens");
            let Ok(two) = read_in_two(file, &metadata, batch_size).expect("splits") else {
                // One core: nothing to compare.
                return;
            };
            assert_eq!(two.groups.iter().map(Vec::len).sum::<usize>(), 4);
            let two: Vec<RecordBatch> = two.collect::<Result<_, _>>().expect("reads");
            assert_eq!(one, two, "batch size {batch_size}");
        };
        for _ in 0..5 {
            read(8192);
            read(1000);
        }
        // Dropped before the end: the threads stop.
        let (file, metadata) = open_checked(&path, Default::default()).expect("opens");
        if let Ok(mut two) = read_in_two(file, &metadata, 100).expect("splits") {
            assert!(two.next().is_some());
        }
    }
}
