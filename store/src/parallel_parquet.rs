//! A Parquet writer that encodes the columns of each batch at once, one per core (rayon).
//!
//! Encoding dominates writing a wide table: a mined run's trends are seven columns, five of them
//! text, and one thread encoding them was the slowest stage of `dfr mine`. This writer gives
//! every column its own `ArrowColumnWriter` (parquet's low-level, parallel interface), cuts row
//! groups at the properties' row count, and appends the encoded column chunks in order, so the
//! file is the one [`ArrowWriter`] would write, Arrow schema in the footer included, plus a
//! CRC32 of every page in the footer (see [`crate::page_checksums`]). Every Parquet file dfr
//! writes goes through it.

use std::io::Write;
use std::sync::Arc;

use arrow::array::RecordBatch;
use arrow::datatypes::SchemaRef;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_writer::{
    ArrowColumnChunk, ArrowColumnWriter, ArrowLeafColumn, ArrowRowGroupWriterFactory,
    compute_leaves,
};
use parquet::errors::Result;
use parquet::file::metadata::RowGroupMetaData;
use parquet::file::properties::{DEFAULT_MAX_ROW_GROUP_ROW_COUNT, WriterProperties};
use parquet::file::writer::SerializedFileWriter;
use rayon::prelude::*;

use crate::page_checksums::ChecksumSink;

/// Writes record batches to Parquet, encoding their columns in parallel.
pub struct ParallelParquetWriter<W: Write + Send> {
    file: SerializedFileWriter<ChecksumSink<W>>,
    factory: ArrowRowGroupWriterFactory,
    schema: SchemaRef,
    columns: Option<Vec<ArrowColumnWriter>>,
    row_group: usize,
    rows_in_group: usize,
    max_rows: usize,
}

impl<W: Write + Send> std::fmt::Debug for ParallelParquetWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParallelParquetWriter")
            .field("row_group", &self.row_group)
            .field("rows_in_group", &self.rows_in_group)
            .finish_non_exhaustive()
    }
}

impl<W: Write + Send> ParallelParquetWriter<W> {
    /// A writer of `schema`'s batches to `sink` with `props`. A file whose SHA-256 is recorded
    /// is hashed by its sink (`Hashed`), on the thread that writes it.
    pub fn try_new(sink: W, schema: SchemaRef, props: WriterProperties) -> Result<Self> {
        let max_rows =
            props.max_row_group_row_count().unwrap_or(DEFAULT_MAX_ROW_GROUP_ROW_COUNT).max(1);
        // ArrowWriter sets up the file (the Arrow schema in the key-value metadata, the Parquet
        // schema converted as it would) and hands over its low-level parts before writing.
        let (file, factory) =
            ArrowWriter::try_new(ChecksumSink::new(sink), Arc::clone(&schema), Some(props))?
                .into_serialized_writer()?;
        Ok(ParallelParquetWriter {
            file,
            factory,
            schema,
            columns: None,
            row_group: 0,
            rows_in_group: 0,
            max_rows,
        })
    }

    /// Encodes `batch`, closing row groups as they fill.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<()> {
        let mut remaining = batch.clone();
        while remaining.num_rows() > 0 {
            let room = self.max_rows - self.rows_in_group;
            let now = remaining.slice(0, room.min(remaining.num_rows()));
            remaining = remaining.slice(now.num_rows(), remaining.num_rows() - now.num_rows());
            self.encode(&now)?;
            if self.rows_in_group >= self.max_rows {
                self.close_row_group()?;
            }
        }
        Ok(())
    }

    /// Closes the row group being written, if it holds any rows, so that the next batch starts
    /// a new one: for writers whose row groups end at boundaries of their own (the summaries'
    /// writer ends one at every sorted buffer, so that each row group is sorted).
    pub fn flush_row_group(&mut self) -> Result<()> {
        if self.rows_in_group > 0 { self.close_row_group() } else { Ok(()) }
    }

    /// Adds `kv` to the footer's key-value metadata (written by [`close`](Self::close)): for
    /// what is known only once every row is written.
    pub fn append_key_value_metadata(&mut self, kv: parquet::file::metadata::KeyValue) {
        self.file.append_key_value_metadata(kv);
    }

    fn encode(&mut self, batch: &RecordBatch) -> Result<()> {
        if self.columns.is_none() {
            self.columns = Some(self.factory.create_column_writers(self.row_group)?);
        }
        let mut leaves: Vec<ArrowLeafColumn> = Vec::new();
        for (field, array) in self.schema.fields().iter().zip(batch.columns()) {
            leaves.extend(compute_leaves(field, array)?);
        }
        if let Some(columns) = self.columns.as_mut() {
            columns
                .par_iter_mut()
                .zip(leaves.par_iter())
                .try_for_each(|(writer, leaf)| writer.write(leaf))?;
        }
        self.rows_in_group += batch.num_rows();
        Ok(())
    }

    fn close_row_group(&mut self) -> Result<()> {
        let Some(columns) = self.columns.take() else { return Ok(()) };
        let chunks: Vec<ArrowColumnChunk> =
            columns.into_par_iter().map(ArrowColumnWriter::close).collect::<Result<_>>()?;
        // The pages' sizes (the offset index's, known before the chunks are laid out) and, once
        // the row group is written, their bytes: what their checksums are taken of.
        let page_sizes: Vec<Option<Vec<i32>>> = chunks
            .iter()
            .map(|c| {
                let index = c.close().offset_index.as_ref()?;
                Some(index.page_locations().iter().map(|p| p.compressed_page_size).collect())
            })
            .collect();
        self.file.flush()?;
        self.file.inner_mut().begin_row_group();
        let mut group = self.file.next_row_group()?;
        for chunk in chunks {
            chunk.append_to_row_group(&mut group)?;
        }
        let metadata = group.close()?;
        self.file.flush()?;
        self.file.inner_mut().end_row_group(&metadata, &page_sizes)?;
        self.row_group += 1;
        self.rows_in_group = 0;
        Ok(())
    }

    /// Writes the last row group and the footer (with the pages' checksums); returns the
    /// row groups written.
    pub fn close(self) -> Result<Vec<RowGroupMetaData>> {
        let (_, groups) = self.into_inner()?;
        Ok(groups)
    }

    /// As [`close`](Self::close), and hands back the writer it was given, flushed.
    pub fn into_inner(mut self) -> Result<(W, Vec<RowGroupMetaData>)> {
        if self.rows_in_group > 0 {
            self.close_row_group()?;
        }
        let checksums = self.file.inner().checksums();
        self.file.append_key_value_metadata(checksums);
        let groups = self.file.flushed_row_groups().to_vec();
        let mut sink = self.file.into_inner()?;
        sink.flush()?;
        Ok((sink.finish(), groups))
    }
}

#[cfg(test)]
mod tests {
    use arrow::array::{Float64Array, Int64Builder, ListBuilder, StringArray};
    use arrow::datatypes::{DataType, Field, Schema};
    use parquet::arrow::arrow_reader::{ArrowReaderOptions, ParquetRecordBatchReaderBuilder};
    use sha2::Digest;

    use super::*;
    use crate::file_writer_thread::Hashed;
    use crate::page_checksums::{CHECKSUMS_KEY, open_checked};

    /// Rows `from..to` of a table with text, nulls and a list column (a nested leaf).
    fn batch(schema: &SchemaRef, from: usize, to: usize) -> RecordBatch {
        let ids: StringArray = (from..to).map(|i| Some(format!("o{}", i / 3))).collect();
        let values: Float64Array =
            (from..to).map(|i| (i % 4 != 0).then_some(i as f64 / 7.0)).collect();
        let mut lists = ListBuilder::new(Int64Builder::new())
            .with_field(Arc::new(Field::new_list_field(DataType::Int64, false)));
        for i in from..to {
            lists.values().append_slice(&vec![i as i64; i % 3]);
            lists.append(true);
        }
        RecordBatch::try_new(
            Arc::clone(schema),
            vec![Arc::new(ids), Arc::new(values), Arc::new(lists.finish())],
        )
        .expect("batch")
    }

    /// Writes rows 0..57 of [`batch`] in row groups of 10 rows to a new file in `dir`.
    fn write_test_file(dir: &std::path::Path) -> (std::path::PathBuf, SchemaRef, Vec<i64>) {
        let schema = Arc::new(
            Schema::new(vec![
                Field::new("id", DataType::Utf8, false),
                Field::new("value", DataType::Float64, true),
                Field::new(
                    "peaks",
                    DataType::List(Arc::new(Field::new_list_field(DataType::Int64, false))),
                    false,
                ),
            ])
            .with_metadata(std::collections::HashMap::from([("dfr.table".into(), "test".into())])),
        );
        let props = WriterProperties::builder().set_max_row_group_row_count(Some(10)).build();
        let path = dir.join("t.parquet");
        let file = Hashed::new(std::fs::File::create(&path).expect("file"));
        let mut writer =
            ParallelParquetWriter::try_new(file, Arc::clone(&schema), props).expect("writer");
        let cuts = [0, 7, 20, 33, 34, 57];
        for w in cuts.windows(2) {
            writer.write(&batch(&schema, w[0], w[1])).expect("write");
        }
        let (file, groups) = writer.into_inner().expect("close");
        let (_, digest) = file.finish();
        assert_eq!(digest.bytes, std::fs::metadata(&path).expect("size").len());
        let written = std::fs::read(&path).expect("read");
        assert_eq!(digest.sha256, hex::encode(sha2::Sha256::digest(&written)));
        (path, schema, groups.iter().map(|g| g.num_rows()).collect())
    }

    fn read_checked(path: &std::path::Path) -> Result<(SchemaRef, Vec<RecordBatch>), String> {
        let (file, metadata) =
            open_checked(path, ArrowReaderOptions::new()).map_err(|e| e.to_string())?;
        let builder = ParquetRecordBatchReaderBuilder::new_with_metadata(file, metadata);
        let schema = builder.schema().clone();
        let reader = builder.build().map_err(|e| e.to_string())?;
        let batches = reader.collect::<Result<Vec<_>, _>>().map_err(|e| e.to_string())?;
        Ok((schema, batches))
    }

    #[test]
    fn writes_what_arrow_writer_writes_in_row_groups_of_the_set_size() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (path, schema, groups) = write_test_file(dir.path());
        assert_eq!(groups, [10, 10, 10, 10, 10, 7]);
        let (read_schema, read) = read_checked(&path).expect("reads");
        assert_eq!(read_schema, schema, "the Arrow schema, metadata included, is kept");
        let read = arrow::compute::concat_batches(&schema, &read).expect("concat");
        assert_eq!(read, batch(&schema, 0, 57));
        let plain =
            ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).expect("open"))
                .expect("any reader reads it");
        assert!(plain.schema().metadata().contains_key(CHECKSUMS_KEY));
    }

    #[test]
    fn a_changed_byte_in_any_page_is_an_error_naming_the_file_and_doctor() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (path, _, _) = write_test_file(dir.path());
        let good = std::fs::read(&path).expect("read");
        let (file, _) = open_checked(&path, ArrowReaderOptions::new()).expect("opens");
        let pages = file.check_all().expect("every page is sound");
        assert!(pages >= 6 * 3, "a block per page or chunk of every column: {pages}");
        let ParquetMetaDataLike { ranges } = ParquetMetaDataLike::of(&path);
        for (start, len) in ranges {
            for at in [start, start + len / 2, start + len - 1] {
                let mut bad = good.clone();
                bad[at as usize] ^= 0x40;
                std::fs::write(&path, &bad).expect("write");
                let e = read_checked(&path).expect_err("a damaged page is refused");
                assert!(
                    e.contains(&path.display().to_string()) && e.contains("dfr doctor"),
                    "byte {at}: {e}"
                );
            }
        }
    }

    /// The column chunks' byte ranges of a file.
    struct ParquetMetaDataLike {
        ranges: Vec<(u64, u64)>,
    }

    impl ParquetMetaDataLike {
        fn of(path: &std::path::Path) -> Self {
            let builder =
                ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).expect("open"))
                    .expect("parquet");
            let ranges = builder
                .metadata()
                .row_groups()
                .iter()
                .flat_map(|g| g.columns().iter().map(|c| c.byte_range()).collect::<Vec<_>>())
                .collect();
            ParquetMetaDataLike { ranges }
        }
    }
}
