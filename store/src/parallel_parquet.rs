//! A Parquet writer that encodes the columns of each batch at once, one per core (rayon).
//!
//! Encoding dominates writing a wide table: a mined run's trends are seven columns, five of them
//! text, and one thread encoding them was the slowest stage of `dfr mine`. This writer gives
//! every column its own `ArrowColumnWriter` (parquet's low-level, parallel interface), cuts row
//! groups at the properties' row count, and appends the encoded column chunks in order, so the
//! file is the one [`ArrowWriter`] would write, Arrow schema in the footer included.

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
use parquet::file::metadata::ParquetMetaData;
use parquet::file::properties::{DEFAULT_MAX_ROW_GROUP_ROW_COUNT, WriterProperties};
use parquet::file::writer::SerializedFileWriter;
use rayon::prelude::*;

/// Writes record batches to Parquet, encoding their columns in parallel.
pub struct ParallelParquetWriter<W: Write + Send> {
    file: SerializedFileWriter<W>,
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
    /// A writer of `schema`'s batches to `sink` with `props`.
    pub fn try_new(sink: W, schema: SchemaRef, props: WriterProperties) -> Result<Self> {
        let max_rows =
            props.max_row_group_row_count().unwrap_or(DEFAULT_MAX_ROW_GROUP_ROW_COUNT).max(1);
        // ArrowWriter sets up the file (the Arrow schema in the key-value metadata, the Parquet
        // schema converted as it would) and hands over its low-level parts before writing.
        let (file, factory) = ArrowWriter::try_new(sink, Arc::clone(&schema), Some(props))?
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
        let mut group = self.file.next_row_group()?;
        for chunk in chunks {
            chunk.append_to_row_group(&mut group)?;
        }
        group.close()?;
        self.row_group += 1;
        self.rows_in_group = 0;
        Ok(())
    }

    /// Writes the last row group and the footer.
    pub fn close(mut self) -> Result<ParquetMetaData> {
        if self.rows_in_group > 0 {
            self.close_row_group()?;
        }
        self.file.close()
    }
}

#[cfg(test)]
mod tests {
    use arrow::array::{Float64Array, Int64Builder, ListBuilder, StringArray};
    use arrow::datatypes::{DataType, Field, Schema};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

    use super::*;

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

    #[test]
    fn writes_what_arrow_writer_writes_in_row_groups_of_the_set_size() {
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
        let file = tempfile::tempfile().expect("file");
        let sink = file.try_clone().expect("file");
        let mut writer =
            ParallelParquetWriter::try_new(sink, Arc::clone(&schema), props).expect("writer");
        let cuts = [0, 7, 20, 33, 34, 57];
        for w in cuts.windows(2) {
            writer.write(&batch(&schema, w[0], w[1])).expect("write");
        }
        let metadata = writer.close().expect("close");
        let groups: Vec<i64> = metadata.row_groups().iter().map(|g| g.num_rows()).collect();
        assert_eq!(groups, [10, 10, 10, 10, 10, 7]);

        let builder = ParquetRecordBatchReaderBuilder::try_new(file).expect("parquet");
        assert_eq!(builder.schema(), &schema, "the Arrow schema, metadata included, is kept");
        let reader = builder.build().expect("reader");
        let read: Vec<RecordBatch> = reader.map(|b| b.expect("batch")).collect();
        let read = arrow::compute::concat_batches(&schema, &read).expect("concat");
        assert_eq!(read, batch(&schema, 0, 57));
    }
}
