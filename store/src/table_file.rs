//! Writing a table (any kind: trends, features, predictions) to a user's CSV or Parquet file,
//! atomically: a failure or a plugin error mid-stream leaves no file behind.

use std::path::Path;

use arrow::array::RecordBatchReader;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;

use crate::{ParallelParquetWriter, StoreError};

/// The file formats a table is written in, by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableFormat {
    /// Comma-separated, with a header; a null is an empty field.
    Csv,
    /// Parquet, zstd-compressed.
    Parquet,
}

impl TableFormat {
    /// The format `path`'s extension names.
    pub fn from_path(path: &Path) -> Option<TableFormat> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "csv" => Some(TableFormat::Csv),
            "parquet" | "pq" => Some(TableFormat::Parquet),
            _ => None,
        }
    }
}

/// Writes every batch of `reader` to `path` (CSV or Parquet by extension); returns the rows.
pub fn write_table_file(
    path: &Path,
    reader: &mut dyn RecordBatchReader,
) -> Result<u64, StoreError> {
    let staged = stage_table_file(path, reader)?;
    let rows = staged.rows();
    staged.commit()?;
    Ok(rows)
}

/// A table written in full under a temporary name beside its path, not yet in place: `dfr
/// mine` writes its `--out` file while the trends stream and puts it in place only once the
/// whole run has succeeded (dropped, it is removed).
#[derive(Debug)]
pub struct StagedTable {
    temp: dfr_core::atomic::AtomicFile,
    path: std::path::PathBuf,
    rows: u64,
}

impl StagedTable {
    /// The rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Puts the file in place.
    pub fn commit(self) -> Result<(), StoreError> {
        let path = self.path;
        self.temp.commit().map_err(|source| StoreError::Io { path, source })
    }
}

/// As [`write_table_file`], but the file is left staged: in place only once
/// [`StagedTable::commit`] is called.
pub fn stage_table_file(
    path: &Path,
    reader: &mut dyn RecordBatchReader,
) -> Result<StagedTable, StoreError> {
    write_with(path, reader, default_properties())
}

/// Writes a mining run's trends (`object_id, label, split, a, b, t, dfr`) to `path` as Parquet:
/// as [`write_table_file`], but with no dictionary for the text columns and `dfr`. A text
/// value repeats in runs (an object's id and label over its hundreds of rows, a pair's names at
/// every t), which zstd compresses as well as a dictionary would (462 MB against 473 MB for
/// 59.4 M trends) at a fifth less encoding time; `dfr`'s values are nearly all distinct, so a
/// dictionary would be tried and abandoned in every row group.
pub fn write_trends_file(
    path: &Path,
    reader: &mut dyn RecordBatchReader,
) -> Result<u64, StoreError> {
    // Statistics per column chunk only: a page index of every page of a billion-row file
    // stays in memory until the footer is written (about 80 MB more at 1 M objects), and
    // nothing reads the trends by page.
    let mut props =
        default_properties().into_builder().set_statistics_enabled(EnabledStatistics::Chunk);
    for column in ["object_id", "label", "split", "a", "b", "dfr"] {
        props = props.set_column_dictionary_enabled(ColumnPath::from(column), false);
    }
    // Every row group holds every class and pair, so their statistics would prune nothing;
    // computing them is a string comparison per value.
    for column in ["label", "split", "a", "b"] {
        props =
            props.set_column_statistics_enabled(ColumnPath::from(column), EnabledStatistics::None);
    }
    let staged = write_with(path, reader, props.build())?;
    let rows = staged.rows();
    staged.commit()?;
    Ok(rows)
}

/// Parquet's properties for a user's table: zstd, the rest parquet's defaults.
fn default_properties() -> WriterProperties {
    WriterProperties::builder().set_compression(Compression::ZSTD(ZstdLevel::default())).build()
}

fn write_with(
    path: &Path,
    reader: &mut dyn RecordBatchReader,
    props: WriterProperties,
) -> Result<StagedTable, StoreError> {
    let format = TableFormat::from_path(path).ok_or_else(|| StoreError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "the output file must end in .csv or .parquet",
        ),
    })?;
    let io = |source| StoreError::Io { path: path.to_path_buf(), source };
    let temp = dfr_core::atomic::AtomicFile::create(path).map_err(io)?;
    let file = temp.file().try_clone().map_err(io)?;
    let arrow_err = |e: arrow::error::ArrowError| StoreError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(format!(
            "not written: {}",
            e.to_string().trim_start_matches("External error: ")
        )),
    };
    let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
    let mut rows = 0u64;
    match format {
        TableFormat::Csv => {
            let mut writer = arrow::csv::WriterBuilder::new()
                .with_header(true)
                .build(std::io::BufWriter::with_capacity(1 << 20, file));
            for batch in reader {
                let batch = batch.map_err(arrow_err)?;
                rows += batch.num_rows() as u64;
                writer.write(&batch).map_err(arrow_err)?;
            }
            let mut inner = writer.into_inner();
            std::io::Write::flush(&mut inner).map_err(io)?;
        }
        TableFormat::Parquet => {
            let mut writer = ParallelParquetWriter::try_new(file, reader.schema(), props)
                .map_err(parquet_err)?;
            for batch in reader {
                let batch = batch.map_err(arrow_err)?;
                rows += batch.num_rows() as u64;
                writer.write(&batch).map_err(parquet_err)?;
            }
            writer.close().map_err(parquet_err)?;
        }
    }
    Ok(StagedTable { temp, path: path.to_path_buf(), rows })
}
