//! Writing a panel source to a dataset Parquet file, atomically: the rows go to a temporary
//! file beside the final one, which is renamed into place only when the catalog takes it.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Arc, mpsc};

use arrow::array::{ArrayRef, DictionaryArray, RecordBatch, StringArray, UInt32Array};
use arrow::datatypes::UInt32Type;
use arrow::error::ArrowError;

use dfr_core::panel::{ContentHasher, LABEL, OBJECT_ID, PanelBatchBuilder};
use dfr_core::sources::PanelRows;
use dfr_core::{PanelSource, Split};
use dfr_plugin_sdk::IdFingerprints;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use tempfile::NamedTempFile;

use crate::file_writer_thread::{FileWriterThread, Hashed};
use crate::{ParallelParquetWriter, StoreError};

/// Rows per record batch handed to the Parquet writer.
const BATCH_ROWS: usize = 64 * 1024;
/// Rows per Parquet row group.
const ROW_GROUP_ROWS: usize = 256 * 1024;
/// Batches waiting for the writer thread: enough that neither stage waits on the other's
/// jitter, few enough that memory stays flat.
const WRITER_QUEUE: usize = 2;

/// One object's catalog row.
#[derive(Debug, Clone)]
pub(crate) struct ObjectRow {
    pub id: String,
    pub label: String,
    pub split: Option<Split>,
    pub length: usize,
}

/// Where an import's catalog rows of its objects go while the file is written: the catalog
/// connection's staging table (see `Workspace::import`), filled on a thread of its own beside
/// the encoding, so that the catalog transaction at the end copies them inside SQLite rather
/// than inserting them then, after the file (a third of an import of 100 000 objects).
pub(crate) trait ObjectStager: Send {
    /// Stages `rows`, the objects that follow the ones staged before, in file order.
    fn stage(&mut self, rows: &[ObjectRow]) -> Result<(), StoreError>;
}

/// Object rows handed to the stager at once.
const STAGE_ROWS: usize = 500;
/// Chunks of object rows waiting for the stager.
const STAGE_QUEUE: usize = 8;

/// A dataset written to a temporary file, not yet visible.
#[derive(Debug)]
pub(crate) struct WrittenDataset {
    pub temp: NamedTempFile,
    /// The temporary file, written but not yet synced to the disk: [`WrittenDataset::sync`]
    /// does it (beside the catalog's inserts) before it is renamed into place.
    pub unsynced: Option<File>,
    pub content_hash: String,
    pub file_sha256: String,
    pub file_bytes: u64,
    /// Objects written, and their least and greatest numbers of readings (0 without objects).
    pub objects: usize,
    pub min_length: usize,
    pub max_length: usize,
    pub readings: u64,
    pub classes: BTreeMap<String, usize>,
}

impl WrittenDataset {
    /// Starts syncing the file to the disk on a thread of its own (a tenth of an import's
    /// time on this machine's disk: 25–35 ms for 60 MB), so that the catalog's rows are
    /// inserted meanwhile; [`Syncing::wait`] before the rename.
    pub(crate) fn sync(&mut self) -> Syncing {
        let path = self.temp.path().to_path_buf();
        let handle = self.unsynced.take().map(|file| {
            std::thread::Builder::new().name("dataset-fsync".into()).spawn(move || file.sync_all())
        });
        Syncing { path, handle }
    }
}

/// A file being synced to the disk ([`WrittenDataset::sync`]).
#[derive(Debug)]
pub(crate) struct Syncing {
    path: PathBuf,
    handle: Option<std::io::Result<std::thread::JoinHandle<std::io::Result<()>>>>,
}

impl Syncing {
    /// Waits for the sync; its error names the file.
    pub(crate) fn wait(self) -> Result<(), StoreError> {
        let path = self.path;
        match self.handle {
            None => Ok(()),
            Some(Err(source)) => Err(StoreError::Io { path, source }),
            Some(Ok(handle)) => match handle.join() {
                Ok(synced) => synced.map_err(|source| StoreError::Io { path, source }),
                Err(_) => Err(StoreError::Io {
                    path,
                    source: std::io::Error::other("the thread syncing the file failed"),
                }),
            },
        }
    }
}

/// Streams every object of `source` into a temporary Parquet file in `dir`.
///
/// Two stages overlap: this thread reads the source's objects (the importer's decoding and
/// assembly), hashes them and gathers them into record batches, while a `dataset-writer`
/// thread encodes the batches (its columns on every core) and writes them. With one thread
/// doing both, each waited for the other.
///
/// A source that holds its input as columns in the stored layout already
/// ([`PanelSource::next_rows`]: a table or Parquet file sorted by object and time) hands over
/// whole panel batches instead of objects, cut where the batch builder would cut them, so the
/// file is the same; their content hash and catalog rows are then taken on a third thread,
/// `dataset-hasher`, beside the reading and the encoding.
///
/// With a `stager`, the objects' catalog rows are handed to it, in order, on a thread of its
/// own (`catalog-stager`) as they are counted; its error fails the import.
pub(crate) fn write_temp(
    dir: &Path,
    source: &mut dyn PanelSource,
    progress: &mut dyn FnMut(u64),
    stager: Option<&mut dyn ObjectStager>,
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
    // The kernel's copy of the file's bytes, their digest and the start of their writeback
    // run on a thread of their own, beside the encoding.
    let sink =
        FileWriterThread::spawn("dataset-write", Hashed::new(file)).map_err(io(&temp_path))?;

    let sensors = source.sensors().to_vec();
    let mut builder = PanelBatchBuilder::new(&sensors);
    let mut props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
        .set_created_by(format!("dfr {}", env!("CARGO_PKG_VERSION")));
    // A continuous sensor's readings rarely repeat: a dictionary of them grows to its size
    // limit and is thrown away, page after page (a fifth of an import's encoding time).
    // Ids, labels, splits, times and states repeat, and keep theirs. The readings are stored
    // BYTE_STREAM_SPLIT (the k-th bytes of all values together, then zstd): the sign and
    // exponent bytes of sensor values compress well apart from the mantissas, and zstd gives
    // up quickly on the noisy ones. On the import benchmark's random walks the file is 16 %
    // smaller (49.3 MB, not 58.9 MB) and the encoding cheaper than plain zstd; a Parquet
    // reader reads the encoding (parquet-rs, pyarrow and polars checked).
    //
    // Statistics: min and max per row group of the splits, times and states, and none of the
    // continuous readings, which no query of a dataset filters by (their min/max were a
    // comparison per reading; the column index, statistics per page, a footer entry per page
    // that nothing read), nor of the ids and labels: no reader of dfr's prunes a dataset file
    // by them, a row group's ids in import order span nearly the whole range of the file's
    // anyway (so a reader such as DuckDB or polars looking for one object skips little), and
    // their min and max were a string comparison per reading, a tenth of the encoding (the
    // encoder alone writing the import benchmark's table, 12 alternated runs: 207 → 187 ms).
    props = props.set_statistics_enabled(EnabledStatistics::Chunk);
    for column in [OBJECT_ID, LABEL] {
        props =
            props.set_column_statistics_enabled(ColumnPath::from(column), EnabledStatistics::None);
    }
    for sensor in sensors.iter().filter(|s| s.kind.states().is_none()) {
        let column = ColumnPath::from(sensor.name.as_str());
        props = props
            .set_column_dictionary_enabled(column.clone(), false)
            .set_column_encoding(column.clone(), Encoding::BYTE_STREAM_SPLIT)
            .set_column_statistics_enabled(column, EnabledStatistics::None);
    }
    let props = props.build();
    let parquet_err = |source| StoreError::Parquet { path: temp_path.clone(), source };
    let mut writer =
        ParallelParquetWriter::try_new(sink, builder.schema(), props).map_err(parquet_err)?;
    let hasher = ContentHasher::new(&sensors);
    let (batches, received) = mpsc::sync_channel::<RecordBatch>(WRITER_QUEUE);
    let (rows_out, rows_in) = mpsc::sync_channel::<PanelRows>(WRITER_QUEUE);
    let (staged_out, staged_in) = mpsc::sync_channel::<Vec<ObjectRow>>(STAGE_QUEUE);
    let (read, tally, written, staged) = std::thread::scope(|scope| {
        let staging = match stager {
            None => None,
            Some(stager) => {
                let spawned = std::thread::Builder::new()
                    .name("catalog-stager".into())
                    .spawn_scoped(scope, move || {
                        for rows in staged_in {
                            stager.stage(&rows)?;
                        }
                        Ok::<_, StoreError>(())
                    })
                    .map_err(io(&temp_path));
                match spawned {
                    Ok(thread) => Some(thread),
                    Err(e) => return (Err(e), None, None, None),
                }
            }
        };
        let staged_out = staging.is_some().then_some(staged_out);
        let stage_for_hasher = staged_out.clone();
        // On the early returns below, the senders of rows to the stager go with this closure's
        // locals, so that the stager finishes and the scope joins it.
        let encoder = std::thread::Builder::new()
            .name("dataset-writer".into())
            .spawn_scoped(scope, move || {
                for batch in received {
                    writer.write(&batch)?;
                }
                writer.into_inner()
            })
            .map_err(io(&temp_path));
        let encoder = match encoder {
            Ok(encoder) => encoder,
            Err(e) => return (Err(e), None, None, None),
        };
        // A source that holds its input as columns hands over panel batches: their hash and
        // their objects' catalog rows are taken on a thread of their own, beside the source's
        // reading and the encoding.
        let counter = std::thread::Builder::new()
            .name("dataset-hasher".into())
            .spawn_scoped(scope, move || {
                let mut tally = Tally::new(hasher, stage_for_hasher);
                for rows in rows_in {
                    tally.hasher.update_rows(&rows).map_err(std::io::Error::other)?;
                    for object in rows.objects {
                        tally.count(object.id, object.label, object.split, object.rows);
                    }
                }
                tally.end_staging();
                Ok::<_, std::io::Error>(tally)
            })
            .map_err(io(&temp_path));
        let counter = match counter {
            Ok(counter) => counter,
            Err(e) => {
                drop(batches);
                return (Err(e), None, Some(encoder.join()), None);
            }
        };
        let mut by_object: Option<Tally> = None;
        let read = (|| -> Result<(), StoreError> {
            let mut objects = 0u64;
            while let Some(rows) = source.next_rows(BATCH_ROWS) {
                let Some(rows) = rows? else { return Ok(()) };
                objects += rows.objects.len() as u64;
                // A refused batch means the writer (or the hasher) stopped on an error, which
                // its result carries.
                let keyed = keyed_by_object(&rows)
                    .map_err(|e| parquet_err(parquet::errors::ParquetError::from(e)))?;
                if batches.send(keyed).is_err() || rows_out.send(rows).is_err() {
                    return Ok(());
                }
                progress(objects);
            }
            if objects > 0 {
                // A source hands over columns from its first call on, or never: objects after
                // batches would be counted apart from them.
                return Err(StoreError::Io {
                    path: temp_path.clone(),
                    source: std::io::Error::other("the source stopped handing over columns"),
                });
            }
            let tally =
                by_object.insert(Tally::new(ContentHasher::new(&sensors), staged_out.clone()));
            while let Some(object) = source.next_object()? {
                tally.hasher.update(&object);
                builder.push(&object);
                let length = object.t.len();
                tally.count(object.id, object.label, object.split, length);
                if builder.rows() >= BATCH_ROWS && batches.send(builder.finish()).is_err() {
                    // The writer stopped on an error, which its result carries.
                    return Ok(());
                }
                progress(tally.objects as u64);
            }
            if builder.rows() > 0 {
                // As above: a refused batch means the writer's result holds the error.
                let _ = batches.send(builder.finish());
            }
            tally.end_staging();
            Ok(())
        })();
        drop(batches);
        drop(rows_out);
        let counted = counter.join();
        let mut tally = match (by_object, counted) {
            (Some(tally), _) => Some(Ok(tally)),
            (None, Ok(Ok(tally))) => Some(Ok(tally)),
            (None, Ok(Err(e))) => Some(Err(e)),
            (None, Err(_)) => None,
        };
        let written = Some(encoder.join());
        // The stager finishes once every sender of rows is gone: the tallies' too, whatever
        // stopped the import.
        drop(staged_out);
        if let Some(Ok(tally)) = tally.as_mut() {
            tally.end_staging();
        }
        let staged = staging.map(|thread| thread.join());
        (read, tally, written, staged)
    });
    read?;
    match staged {
        None | Some(Ok(Ok(()))) => {}
        Some(Ok(Err(e))) => return Err(e),
        Some(Err(_)) => {
            return Err(StoreError::Io {
                path: temp_path.clone(),
                source: std::io::Error::other("the catalog stager thread failed"),
            });
        }
    }
    let thread_failed = |what: &str| StoreError::Io {
        path: temp_path.clone(),
        source: std::io::Error::other(format!("the dataset {what} thread failed")),
    };
    let (sink, _) = match written {
        Some(Ok(result)) => result.map_err(parquet_err)?,
        Some(Err(_)) | None => return Err(thread_failed("writer")),
    };
    let tally = match tally {
        Some(Ok(tally)) => tally,
        Some(Err(source)) => return Err(StoreError::Io { path: temp_path.clone(), source }),
        None => return Err(thread_failed("hasher")),
    };
    // Object ids are unique within a dataset: the importers check it as they validate, and
    // this holds it for every source (the catalog keeps no index of them: migration 6).
    if let Some(id) = &tally.repeated {
        return Err(StoreError::Source(dfr_core::SourceError::invalid(
            dfr_core::Location::file(source.origin()),
            format!("object '{id}' appears twice; object ids must be unique in a dataset"),
        )));
    }
    let (file, digest) = sink.finish().map_err(io(&temp_path))?.finish();
    Ok(WrittenDataset {
        temp,
        unsynced: Some(file),
        content_hash: tally.hasher.finish(),
        file_sha256: digest.sha256,
        file_bytes: digest.bytes,
        objects: tally.objects,
        min_length: if tally.objects == 0 { 0 } else { tally.min_length },
        max_length: tally.max_length,
        readings: tally.readings,
        classes: tally.classes,
    })
}

/// `rows`' batch for the dataset's writer, with its `object_id` and `label` columns as
/// dictionary arrays keyed by object (the batch's objects' ids and labels as the values):
/// the Parquet writer then interns each object's id and label once, not once a reading (a
/// hash of the string for every row was the largest part of encoding an imported table). The
/// writer's schema keeps them plain strings, stored dictionary-encoded as before: the file's
/// bytes are the same. A batch whose objects do not account for its rows is passed as it is.
fn keyed_by_object(rows: &PanelRows) -> Result<RecordBatch, ArrowError> {
    let batch = &rows.batch;
    let schema = batch.schema();
    let columns = [OBJECT_ID, LABEL].map(|name| schema.index_of(name).ok());
    let [Some(id_column), Some(label_column)] = columns else { return Ok(batch.clone()) };
    if rows.objects.iter().map(|o| o.rows).sum::<usize>() != batch.num_rows() {
        return Ok(batch.clone());
    }
    let Ok(objects) = u32::try_from(rows.objects.len()) else { return Ok(batch.clone()) };
    let mut keys: Vec<u32> = Vec::with_capacity(batch.num_rows());
    for (k, object) in (0..objects).zip(&rows.objects) {
        keys.extend(std::iter::repeat_n(k, object.rows));
    }
    let keys = UInt32Array::from(keys);
    let keyed = |values: StringArray| -> Result<ArrayRef, ArrowError> {
        Ok(Arc::new(DictionaryArray::<UInt32Type>::try_new(keys.clone(), Arc::new(values))?))
    };
    let mut arrays = batch.columns().to_vec();
    arrays[id_column] = keyed(StringArray::from_iter_values(rows.objects.iter().map(|o| &o.id)))?;
    arrays[label_column] =
        keyed(StringArray::from_iter_values(rows.objects.iter().map(|o| &o.label)))?;
    let fields: Vec<arrow::datatypes::FieldRef> = schema
        .fields()
        .iter()
        .zip(&arrays)
        .map(|(f, a)| Arc::new(f.as_ref().clone().with_data_type(a.data_type().clone())))
        .collect();
    RecordBatch::try_new(
        Arc::new(arrow::datatypes::Schema::new_with_metadata(fields, schema.metadata().clone())),
        arrays,
    )
}

/// What an import counts of its objects as they pass: the content hash, the objects and their
/// lengths, the readings and the objects per class. The objects' catalog rows are not kept:
/// they go to the stager as they come, and the ids are remembered as fingerprints (as the SDK's
/// `ObjectReader` does), so that a million objects cost some 20 MB here rather than the rows.
struct Tally {
    hasher: ContentHasher,
    objects: usize,
    min_length: usize,
    max_length: usize,
    readings: u64,
    classes: BTreeMap<String, usize>,
    /// The ids so far, as fingerprints: an id met again is a repeat, or (the two hashes both
    /// colliding) refused as one all the same, naming it — never a repeat let through.
    seen: IdFingerprints,
    /// The first object id (in file order) that an earlier object has too.
    repeated: Option<String>,
    /// Where the rows go to be staged, and the rows not handed to it yet.
    staging: Option<mpsc::SyncSender<Vec<ObjectRow>>>,
    pending: Vec<ObjectRow>,
}

impl Tally {
    fn new(hasher: ContentHasher, staging: Option<mpsc::SyncSender<Vec<ObjectRow>>>) -> Self {
        Tally {
            hasher,
            objects: 0,
            min_length: usize::MAX,
            max_length: 0,
            readings: 0,
            classes: BTreeMap::new(),
            seen: IdFingerprints::default(),
            repeated: None,
            staging,
            pending: Vec::with_capacity(STAGE_ROWS),
        }
    }

    /// Hands the rows not yet staged to the stager. A stager that stopped (on an error, which
    /// its thread's result carries) is handed nothing more.
    fn stage(&mut self) {
        let Some(staging) = &self.staging else { return };
        if self.pending.is_empty() {
            return;
        }
        let rows = std::mem::replace(&mut self.pending, Vec::with_capacity(STAGE_ROWS));
        if staging.send(rows).is_err() {
            self.staging = None;
        }
    }

    /// Stages the last rows and lets the stager finish.
    fn end_staging(&mut self) {
        self.stage();
        self.staging = None;
    }

    /// Counts one object (its hash is the caller's to take).
    fn count(&mut self, id: String, label: String, split: Option<Split>, length: usize) {
        self.readings += length as u64;
        self.objects += 1;
        self.min_length = self.min_length.min(length);
        self.max_length = self.max_length.max(length);
        match self.classes.get_mut(&label) {
            Some(count) => *count += 1,
            None => {
                self.classes.insert(label.clone(), 1);
            }
        }
        if !self.seen.insert(&id) && self.repeated.is_none() {
            self.repeated = Some(id.clone());
        }
        if self.staging.is_some() {
            self.pending.push(ObjectRow { id, label, split, length });
            if self.pending.len() >= STAGE_ROWS {
                self.stage();
            }
        }
    }
}

/// Makes the rename of a file durable by syncing its folder.
pub(crate) fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| StoreError::Io { path: dir.to_path_buf(), source })
}

#[cfg(test)]
mod tests {
    use dfr_core::panel::{RecordedObject, Series};
    use dfr_core::{SensorMeta, SourceError};

    use super::*;

    /// A source of the objects it is given, in order: one that breaks the importers' rules.
    struct Objects {
        sensors: Vec<SensorMeta>,
        objects: std::vec::IntoIter<RecordedObject>,
    }

    impl PanelSource for Objects {
        fn sensors(&self) -> &[SensorMeta] {
            &self.sensors
        }
        fn object_count(&self) -> Option<usize> {
            None
        }
        fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
            Ok(self.objects.next())
        }
        fn origin(&self) -> String {
            "test objects".into()
        }
    }

    fn object(id: &str) -> RecordedObject {
        RecordedObject {
            id: id.into(),
            label: "c".into(),
            split: None,
            t: vec![0.0, 1.0],
            series: vec![Series::Continuous(vec![1.0, 2.0])],
        }
    }

    /// The catalog keeps no index of object ids (migration 6), so the store itself refuses a
    /// source whose objects repeat an id, naming it, and leaves no file behind.
    #[test]
    fn a_repeated_object_id_is_refused_whatever_the_source() {
        let dir = tempfile::tempdir().expect("tempdir");
        let objects = vec![object("a"), object("b"), object("a")];
        let mut source =
            Objects { sensors: vec![SensorMeta::continuous("v")], objects: objects.into_iter() };
        let e = write_temp(dir.path(), &mut source, &mut |_| {}, None).expect_err("refused");
        let message = e.to_string();
        assert!(message.contains("object 'a' appears twice"), "{message}");
        assert!(message.contains("test objects"), "{message}");
        assert_eq!(std::fs::read_dir(dir.path()).expect("dir").count(), 0, "no file is left");

        let mut source = Objects {
            sensors: vec![SensorMeta::continuous("v")],
            objects: vec![object("a"), object("b")].into_iter(),
        };
        let written = write_temp(dir.path(), &mut source, &mut |_| {}, None).expect("unique ids");
        assert_eq!((written.objects, written.min_length, written.max_length), (2, 2, 2));
    }
}
