//! Writing a panel source to a dataset Parquet file, atomically: the rows go to a temporary
//! file beside the final one, which is renamed into place only when the catalog takes it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use dfr_core::panel::{ContentHasher, PanelBatchBuilder};
use dfr_core::{PanelSource, Split};
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use tempfile::NamedTempFile;

use crate::{ParallelParquetWriter, StoreError};

/// Rows per record batch handed to the Parquet writer.
const BATCH_ROWS: usize = 64 * 1024;
/// Rows per Parquet row group.
const ROW_GROUP_ROWS: usize = 256 * 1024;

/// One object's catalog row.
#[derive(Debug, Clone)]
pub(crate) struct ObjectRow {
    pub id: String,
    pub label: String,
    pub split: Option<Split>,
    pub length: usize,
}

/// A dataset written to a temporary file, not yet visible.
#[derive(Debug)]
pub(crate) struct WrittenDataset {
    pub temp: NamedTempFile,
    pub content_hash: String,
    pub file_sha256: String,
    pub file_bytes: u64,
    pub objects: Vec<ObjectRow>,
    pub readings: u64,
    pub classes: BTreeMap<String, usize>,
}

impl WrittenDataset {
    pub(crate) fn min_length(&self) -> usize {
        self.objects.iter().map(|o| o.length).min().unwrap_or(0)
    }

    pub(crate) fn max_length(&self) -> usize {
        self.objects.iter().map(|o| o.length).max().unwrap_or(0)
    }
}

/// Streams every object of `source` into a temporary Parquet file in `dir`.
pub(crate) fn write_temp(
    dir: &Path,
    source: &mut dyn PanelSource,
    progress: &mut dyn FnMut(u64),
) -> Result<WrittenDataset, StoreError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| StoreError::Io { path, source }
    };
    let mut builder = tempfile::Builder::new();
    let prefix = dfr_core::atomic::temporary_prefix("import");
    builder.prefix(&prefix).suffix(".parquet.tmp");
    // A dataset file is data, not a secret: readable as any file the user writes (not 0600).
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
    let temp = builder.tempfile_in(dir).map_err(io(dir))?;
    let temp_path: PathBuf = temp.path().to_path_buf();
    let file = temp.as_file().try_clone().map_err(io(&temp_path))?;
    let sink = BufWriter::with_capacity(1 << 20, file);

    let sensors = source.sensors().to_vec();
    let mut builder = PanelBatchBuilder::new(&sensors);
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
        .set_created_by(format!("dfr {}", env!("CARGO_PKG_VERSION")))
        .build();
    let parquet_err = |source| StoreError::Parquet { path: temp_path.clone(), source };
    let mut writer =
        ParallelParquetWriter::try_new(sink, builder.schema(), props).map_err(parquet_err)?;
    let mut hasher = ContentHasher::new(&sensors);
    let mut objects = Vec::new();
    let mut classes = BTreeMap::new();
    let mut readings = 0u64;
    while let Some(object) = source.next_object()? {
        hasher.update(&object);
        readings += object.len() as u64;
        *classes.entry(object.label.clone()).or_insert(0) += 1;
        builder.push(&object);
        objects.push(ObjectRow {
            id: object.id,
            label: object.label,
            split: object.split,
            length: object.t.len(),
        });
        if builder.rows() >= BATCH_ROWS {
            writer.write(&builder.finish()).map_err(parquet_err)?;
        }
        progress(objects.len() as u64);
    }
    if builder.rows() > 0 {
        writer.write(&builder.finish()).map_err(parquet_err)?;
    }
    let (sink, _, digest) = writer.into_inner().map_err(parquet_err)?;
    let file = sink
        .into_inner()
        .map_err(|e| StoreError::Io { path: temp_path.clone(), source: e.into_error() })?;
    file.sync_all().map_err(io(&temp_path))?;
    Ok(WrittenDataset {
        temp,
        content_hash: hasher.finish(),
        file_sha256: digest.sha256,
        file_bytes: digest.bytes,
        objects,
        readings,
        classes,
    })
}

/// Makes the rename of a file durable by syncing its folder.
pub(crate) fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| StoreError::Io { path: dir.to_path_buf(), source })
}
