//! Object-level trend summaries, one row per (object, pair), in `runs/<id>/summaries.parquet`.
//!
//! **Layout.** The file is sorted by `(a, b, peak_t, class, object_id)` (nulls of `peak_t`
//! last), so that the statistics Parquet keeps per row group and per page prune the analysts'
//! object-level queries: a `--pair` query opens only the row groups (and pages) holding that
//! pair, and a `--peak-at` query skips every page whose `peak_t` range excludes the t asked for.
//! docs/trends.md documents the columns and shows the measurements behind the sizes.
//!
//! **Bounded memory.** [`SummaryWriter`] takes summaries one by one as mining streams past
//! (it is the [`ObjectTrendSink`] of the miner's [`TrendCollector`]). It buffers at most
//! [`SummaryLayout::spill_rows`] rows; a full buffer is sorted and spilled to a temporary
//! Parquet file beside the destination, and [`SummaryWriter::finish`] k-way merges the sorted
//! runs into the final file, which is written atomically (a temporary name, renamed when
//! complete). Memory therefore does not grow with the number of objects; a run that fits one
//! buffer is sorted in memory and written straight away.
//!
//! **Queries.** [`query_object_summaries`] selects row groups with
//! [`ParquetRecordBatchReaderBuilder::with_row_groups`] after checking their statistics,
//! narrows them to pages with the page index (a [`RowSelection`]), evaluates the exact filters
//! as a [`RowFilter`] (so the other columns are decoded only for matching rows), and, for
//! `--top K`, keeps a bounded heap of K rows.
//!
//! [`TrendCollector`]: dfr_core::trends::TrendCollector

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, BooleanArray, Float64Array, Int64Array, Int64Builder, ListArray,
    ListBuilder, RecordBatch, StringArray, StringBuilder, UInt32Array,
};
use arrow::compute::kernels::cmp::eq;
use arrow::compute::{and, interleave, or, take};
use arrow::datatypes::{
    DataType, Field, Float64Type, Int32Type, Int64Type, Schema, SchemaRef, UInt32Type,
};
use arrow::error::ArrowError;
use dfr_core::trends::{NameIndex, ObjectTrend, ObjectTrendRef, ObjectTrendSink, PairIndex};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::statistics::StatisticsConverter;
use parquet::arrow::arrow_reader::{
    ArrowPredicate, ArrowPredicateFn, ArrowReaderMetadata, ArrowReaderOptions,
    ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder, RowFilter, RowSelection,
    RowSelector,
};
use parquet::basic::{Compression, ZstdLevel};
use parquet::errors::ParquetError;
use parquet::file::metadata::{KeyValue, PageIndexPolicy, ParquetMetaData, SortingColumn};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use tempfile::NamedTempFile;

use crate::page_checksums::open_checked;
use crate::{ObjectTrendRow, ParallelParquetWriter, StoreError, TrendQuery};

/// The sort key, most significant first, as column positions in [`summaries_schema`]:
/// a, b, peak_t, class, object_id.
const SORT_KEY: [usize; 5] = [2, 3, 4, 1, 0];

/// Rows per record batch read back from a spill file, and per batch the merge writes.
const MERGE_BATCH_ROWS: usize = 8192;

/// Rows per batch each sorted run is read in during a merge: small, because a merge holds one
/// batch of every run at once (with [`MAX_FAN_IN`] runs, about 20 MB in all).
const RUN_BATCH_ROWS: usize = 1024;

/// The most sorted runs one merge reads at once (each an open file and a batch in memory);
/// more are merged in groups first.
const MAX_FAN_IN: usize = 64;

/// Rows per row group of a spill file.
const SPILL_ROW_GROUP_ROWS: usize = 64 * 1024;

/// The most rows a writer reserves room for up front (a layout may allow more).
const MAX_RESERVED_ROWS: usize = 1 << 20;

/// Rows per record batch a query reads.
const QUERY_BATCH_ROWS: usize = 8192;

/// The schema of `summaries.parquet`: plain Arrow types (strings, 64-bit integers and floats, a
/// list of integers), which pandas, polars and DuckDB read without extensions.
pub fn summaries_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("class", DataType::Utf8, false),
        Field::new("a", DataType::Utf8, false),
        Field::new("b", DataType::Utf8, false),
        Field::new("peak_t", DataType::Int64, true),
        Field::new("peak_value", DataType::Float64, true),
        Field::new("mean", DataType::Float64, true),
        Field::new("max_abs", DataType::Float64, true),
        Field::new("std", DataType::Float64, true),
        Field::new(
            "local_peaks",
            DataType::List(Arc::new(Field::new_list_field(DataType::Int64, false))),
            false,
        ),
    ]))
}

/// How `summaries.parquet` is cut up, and how much the writer may buffer. The defaults were
/// chosen by measurement (docs/trends.md, "Choosing the sizes").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SummaryLayout {
    /// Rows buffered before a sorted run is spilled to a temporary file: the writer's memory
    /// bound (about 100 bytes a row, plus as much again while a run is sorted).
    pub spill_rows: usize,
    /// Rows per row group of the final file (the unit a `--pair` query prunes).
    pub row_group_rows: usize,
    /// Rows per data page (the unit the page index prunes within a row group, e.g. for
    /// `--peak-at`).
    pub page_rows: usize,
}

impl Default for SummaryLayout {
    fn default() -> Self {
        SummaryLayout { spill_rows: 250_000, row_group_rows: 131_072, page_rows: 4096 }
    }
}

/// What [`SummaryWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WrittenSummaries {
    /// The final file's SHA-256 and size, taken as it was written.
    pub digest: crate::FileDigest,
    /// Rows (one per object and pair).
    pub rows: u64,
    /// Sorted runs spilled to temporary files and merged (0: sorted in memory).
    pub spills: usize,
    /// Row groups of the final file.
    pub row_groups: usize,
}

/// The spill files' schema: the final columns with the class and the pair as the writer's ids
/// instead of their names, by which the merge orders rows without comparing names (and which
/// cost a spill four bytes instead of a string each). [`NameColumns`] turns them back.
fn spill_schema() -> SchemaRef {
    let mut fields: Vec<Field> = summaries_schema()
        .fields()
        .iter()
        .filter(|f| !matches!(f.name().as_str(), "class" | "a" | "b"))
        .map(|f| f.as_ref().clone())
        .collect();
    fields.push(Field::new("pair_id", DataType::UInt32, false));
    fields.push(Field::new("class_id", DataType::UInt32, false));
    Arc::new(Schema::new(fields))
}

/// The names behind a writer's ids as Arrow arrays, to turn spill batches into final ones with
/// one `take` per column.
#[derive(Debug)]
struct NameColumns {
    class: StringArray,
    a: StringArray,
    b: StringArray,
}

impl NameColumns {
    fn of(names: &Names) -> Self {
        let pairs = (0..names.pairs.len()).map(|id| names.pairs.names(id));
        NameColumns {
            class: names.classes.names().iter().map(|c| Some(c.as_str())).collect(),
            a: pairs.clone().map(|(a, _)| Some(a)).collect(),
            b: pairs.map(|(_, b)| Some(b)).collect(),
        }
    }

    /// A batch of [`spill_schema`] as one of [`summaries_schema`].
    fn final_batch(&self, batch: RecordBatch) -> Result<RecordBatch, ArrowError> {
        let column = |name: &str| {
            batch.column_by_name(name).cloned().ok_or_else(|| {
                ArrowError::SchemaError(format!("a spill batch has no column {name}"))
            })
        };
        let pair_ids = column("pair_id")?;
        let class_ids = column("class_id")?;
        let named = |names: &StringArray, ids: &ArrayRef| take(names, ids.as_ref(), None);
        let columns = summaries_schema()
            .fields()
            .iter()
            .map(|f| match f.name().as_str() {
                "class" => named(&self.class, &class_ids),
                "a" => named(&self.a, &pair_ids),
                "b" => named(&self.b, &pair_ids),
                other => column(other),
            })
            .collect::<Result<Vec<_>, _>>()?;
        RecordBatch::try_new(summaries_schema(), columns)
    }
}

/// The pairs and classes a writer has seen, by dense id, for the whole of its life (so that
/// ids mean the same in every spilled run).
#[derive(Debug, Default)]
struct Names {
    pairs: PairIndex,
    classes: NameIndex,
}

impl Names {
    /// The id of `class`.
    fn class(&mut self, class: &str) -> u32 {
        self.classes.of(class) as u32
    }

    /// Every id's place in the names' order: by (a, b) for pairs, by name for classes. The
    /// ranks of the names known so far keep their relative order when names are added, so a
    /// run sorted by the ranks of its time is sorted by the final ones too.
    fn ranks(&self) -> Ranks {
        Ranks {
            pair: ranks_of((0..self.pairs.len()).map(|id| self.pairs.names(id)).collect()),
            class: ranks_of(self.classes.names().iter().map(String::as_str).collect()),
        }
    }
}

/// The rank of each element of `keys` in their sorted order.
fn ranks_of<K: Ord>(keys: Vec<K>) -> Vec<u32> {
    let mut order: Vec<usize> = (0..keys.len()).collect();
    order.sort_unstable_by(|&x, &y| keys[x].cmp(&keys[y]));
    let mut rank = vec![0u32; keys.len()];
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r as u32;
    }
    rank
}

/// Pair and class ids' ranks (see [`Names::ranks`]).
#[derive(Debug, Clone, Default)]
struct Ranks {
    pair: Vec<u32>,
    class: Vec<u32>,
}

impl Ranks {
    /// The sort key's leading part — (a, b), peak_t (nulls last), class — as one integer whose
    /// low 32 bits are left for the object's rank; object ids break the ties in a merge.
    fn prefix(&self, pair: u32, peak_t: Option<i64>, class: u32) -> u128 {
        let peak = peak_t.map_or(u32::MAX, |t| t.clamp(0, i64::from(u32::MAX - 1)) as u32);
        (u128::from(self.pair[pair as usize]) << 96)
            | (u128::from(peak) << 64)
            | (u128::from(self.class[class as usize]) << 32)
    }
}

/// The rows being buffered, compactly (about 50 bytes a row): names by id (an object's id
/// once, as consecutive summaries share it), the numbers in columns with NaN or `u32::MAX` for
/// a missing value (a trend's summaries are otherwise finite).
#[derive(Debug, Default)]
struct Buffer {
    object_text: String,
    object_ends: Vec<usize>,
    object: Vec<u32>,
    pair: Vec<u32>,
    class: Vec<u32>,
    peak_t: Vec<u32>,
    peak_value: Vec<f64>,
    mean: Vec<f64>,
    max_abs: Vec<f64>,
    std: Vec<f64>,
    local_peaks: Vec<u32>,
    local_peak_ends: Vec<u32>,
}

/// `peak_t`'s missing value in a [`Buffer`].
const NO_PEAK: u32 = u32::MAX;

impl Buffer {
    /// An empty buffer with room for `rows` rows, so that filling it never doubles a column.
    fn with_capacity(rows: usize) -> Self {
        Buffer {
            object: Vec::with_capacity(rows),
            pair: Vec::with_capacity(rows),
            class: Vec::with_capacity(rows),
            peak_t: Vec::with_capacity(rows),
            peak_value: Vec::with_capacity(rows),
            mean: Vec::with_capacity(rows),
            max_abs: Vec::with_capacity(rows),
            std: Vec::with_capacity(rows),
            local_peak_ends: Vec::with_capacity(rows),
            ..Buffer::default()
        }
    }

    fn len(&self) -> usize {
        self.object.len()
    }

    fn object_id(&self, k: usize) -> &str {
        let start = if k == 0 { 0 } else { self.object_ends[k - 1] };
        &self.object_text[start..self.object_ends[k]]
    }

    fn push(&mut self, t: ObjectTrendRef<'_>, pair: u32, class: u32) {
        let objects = self.object_ends.len();
        if objects == 0 || self.object_id(objects - 1) != t.object_id {
            self.object_text.push_str(t.object_id);
            self.object_ends.push(self.object_text.len());
        }
        self.object.push((self.object_ends.len() - 1) as u32);
        self.pair.push(pair);
        self.class.push(class);
        let s = t.summary;
        let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
        self.peak_t.push(s.peak_t.map_or(NO_PEAK, |p| p.min(NO_PEAK as usize - 1) as u32));
        self.peak_value.push(nan(s.peak_value));
        self.mean.push(nan(s.mean));
        self.max_abs.push(nan(s.max_abs));
        self.std.push(nan(s.std));
        self.local_peaks.extend(s.local_peaks.iter().map(|&p| p.min(u32::MAX as usize) as u32));
        self.local_peak_ends.push(self.local_peaks.len() as u32);
    }

    fn peak(&self, r: usize) -> Option<i64> {
        (self.peak_t[r] != NO_PEAK).then(|| i64::from(self.peak_t[r]))
    }

    /// The rows in the sort order (a, b, peak_t nulls last, class, object_id), compared as
    /// integers: the names' ranks, and each object id's rank among the buffer's objects.
    fn order(&self, ranks: &Ranks) -> Vec<u32> {
        let ids = (0..self.object_ends.len()).map(|k| self.object_id(k)).collect();
        let object_rank = ranks_of(ids);
        let mut keyed: Vec<(u128, u32)> = (0..self.len())
            .map(|r| {
                let prefix = ranks.prefix(self.pair[r], self.peak(r), self.class[r]);
                (prefix | u128::from(object_rank[self.object[r] as usize]), r as u32)
            })
            .collect();
        keyed.sort_unstable();
        keyed.into_iter().map(|(_, r)| r).collect()
    }

    /// Rows `rows`, in that order, as a batch of [`spill_schema`].
    fn batch(&self, rows: &[u32]) -> Result<RecordBatch, ArrowError> {
        let n = rows.len();
        let rows = || rows.iter().map(|&r| r as usize);
        let mut object_id = StringBuilder::with_capacity(n, n * 8);
        let mut local_peaks = ListBuilder::new(Int64Builder::new())
            .with_field(Arc::new(Field::new_list_field(DataType::Int64, false)));
        for r in rows() {
            object_id.append_value(self.object_id(self.object[r] as usize));
            let start = if r == 0 { 0 } else { self.local_peak_ends[r - 1] as usize };
            let peaks = &self.local_peaks[start..self.local_peak_ends[r] as usize];
            for &p in peaks {
                local_peaks.values().append_value(i64::from(p));
            }
            local_peaks.append(true);
        }
        let numbers = |column: &[f64]| -> ArrayRef {
            Arc::new(
                rows().map(|r| Some(column[r]).filter(|v| !v.is_nan())).collect::<Float64Array>(),
            )
        };
        RecordBatch::try_new(
            spill_schema(),
            vec![
                Arc::new(object_id.finish()),
                Arc::new(rows().map(|r| self.peak(r)).collect::<Int64Array>()),
                numbers(&self.peak_value),
                numbers(&self.mean),
                numbers(&self.max_abs),
                numbers(&self.std),
                Arc::new(local_peaks.finish()),
                Arc::new(rows().map(|r| self.pair[r]).collect::<UInt32Array>()),
                Arc::new(rows().map(|r| self.class[r]).collect::<UInt32Array>()),
            ],
        )
    }

    /// The buffer in sort order, as batches of [`spill_schema`] of at most
    /// [`MERGE_BATCH_ROWS`] rows, built one at a time so that sorting costs little memory.
    fn sorted_batches<'a>(
        &'a self,
        names: &'a Names,
    ) -> impl Iterator<Item = Result<RecordBatch, ArrowError>> + 'a {
        let order = self.order(&names.ranks());
        (0..order.len()).step_by(MERGE_BATCH_ROWS).map(move |start| {
            self.batch(&order[start..(start + MERGE_BATCH_ROWS).min(order.len())])
        })
    }
}

/// The final file's writer properties: zstd, statistics per row group and per page (the
/// column index), the offset index (so a reader can skip pages), the sort order recorded in the
/// footer, and no dictionary for the float columns (their values are nearly all distinct).
fn final_properties(layout: &SummaryLayout) -> WriterProperties {
    let sorting = SORT_KEY
        .iter()
        .map(|&c| SortingColumn { column_idx: c as i32, descending: false, nulls_first: false })
        .collect();
    let mut builder = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_statistics_enabled(EnabledStatistics::Page)
        .set_max_row_group_row_count(Some(layout.row_group_rows.max(1)))
        .set_data_page_row_count_limit(layout.page_rows.max(1))
        .set_write_batch_size(layout.page_rows.clamp(1, 1024))
        .set_sorting_columns(Some(sorting))
        .set_key_value_metadata(Some(vec![
            KeyValue::new("dfr.table".into(), "object_summaries".to_string()),
            KeyValue::new(
                "dfr.sort".into(),
                "a, b, peak_t (nulls last), class, object_id".to_string(),
            ),
        ]));
    // Sorted by pair first, the object ids of a row group are nearly all distinct, so a
    // dictionary of them would be tried and abandoned, like the floats'.
    for column in ["object_id", "peak_value", "mean", "max_abs", "std"] {
        builder = builder.set_column_dictionary_enabled(ColumnPath::from(column), false);
    }
    // Page statistics (the column index, held in memory until the footer is written) only for
    // the columns queries prune by.
    for column in ["object_id", "peak_value", "mean", "max_abs", "std", "local_peaks"] {
        let path = if column == "local_peaks" {
            ColumnPath::new(vec![column.into(), "list".into(), "item".into()])
        } else {
            ColumnPath::from(column)
        };
        builder = builder.set_column_statistics_enabled(path, EnabledStatistics::Chunk);
    }
    builder.build()
}

/// Spill files hold one sorted run each and live only until the merge: written fast (no
/// compression, no statistics, no dictionaries: the class and pair are ids already), read once.
/// The merge holds a page of every column of every run at once, so pages are small.
fn spill_properties() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::UNCOMPRESSED)
        .set_statistics_enabled(EnabledStatistics::None)
        .set_offset_index_disabled(true)
        .set_dictionary_enabled(false)
        .set_data_page_size_limit(8 * 1024)
        // A writer holds a row group's encoded pages until the row group is complete: small
        // row groups keep that to a few MB, however long the run (merged runs are long).
        .set_max_row_group_row_count(Some(SPILL_ROW_GROUP_ROWS))
        .build()
}

/// Writes object-level summaries to `summaries.parquet`, sorted, with bounded memory (see the
/// module's documentation). Dropped without [`finish`](Self::finish), it leaves nothing
/// behind: the spill files are removed and the destination is untouched.
#[derive(Debug)]
pub struct SummaryWriter {
    path: PathBuf,
    layout: SummaryLayout,
    names: Names,
    buffer: Buffer,
    spills: Vec<NamedTempFile>,
    rows: u64,
}

impl SummaryWriter {
    /// A writer of `path` with the default layout.
    pub fn create(path: &Path) -> Result<Self, StoreError> {
        Self::with_layout(path, SummaryLayout::default())
    }

    /// A writer of `path` with `layout` (benchmarks and tests choose their own sizes).
    pub fn with_layout(path: &Path, layout: SummaryLayout) -> Result<Self, StoreError> {
        Ok(SummaryWriter {
            path: path.to_path_buf(),
            layout: SummaryLayout { spill_rows: layout.spill_rows.max(1), ..layout },
            names: Names::default(),
            buffer: Buffer::with_capacity(layout.spill_rows.clamp(1, MAX_RESERVED_ROWS)),
            spills: Vec::new(),
            rows: 0,
        })
    }

    /// Adds one (object, pair) summary; a full buffer is sorted and spilled.
    pub fn push(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), StoreError> {
        let pair = self.names.pairs.of(trend.a, trend.b) as u32;
        let class = self.names.class(trend.class);
        self.buffer.push(trend, pair, class);
        self.rows += 1;
        if self.buffer.len() >= self.layout.spill_rows {
            self.spill()?;
        }
        Ok(())
    }

    /// Sorts the buffer and writes it to a new spill file beside the destination.
    fn spill(&mut self) -> Result<(), StoreError> {
        let path = &self.path;
        let batches =
            self.buffer.sorted_batches(&self.names).map(|b| b.map_err(|e| arrow_error(path, e)));
        let spill = write_spill(path, batches)?;
        self.spills.push(spill);
        self.buffer = Buffer::with_capacity(self.layout.spill_rows.clamp(1, MAX_RESERVED_ROWS));
        Ok(())
    }

    /// Writes the final file: the one buffer sorted in memory, or every spilled run merged.
    /// The spill files are removed either way.
    pub fn finish(mut self) -> Result<WrittenSummaries, StoreError> {
        let path = self.path.clone();
        let names = NameColumns::of(&self.names);
        if self.spills.is_empty() {
            let batches = self
                .buffer
                .sorted_batches(&self.names)
                .map(|b| b.and_then(|b| names.final_batch(b)).map_err(|e| arrow_error(&path, e)));
            let (row_groups, digest) = write_final(&path, &self.layout, batches)?;
            return Ok(WrittenSummaries { digest, rows: self.rows, spills: 0, row_groups });
        }
        if self.buffer.len() > 0 {
            self.spill()?;
        }
        let spills = self.spills.len();
        let ranks = self.names.ranks();
        // More runs than one merge reads at once (open files, a batch each in memory) are first
        // merged in groups into longer runs.
        let mut runs = std::mem::take(&mut self.spills);
        while runs.len() > MAX_FAN_IN {
            let mut longer = Vec::with_capacity(runs.len().div_ceil(MAX_FAN_IN));
            let mut shorter = runs.into_iter();
            loop {
                let group: Vec<NamedTempFile> = shorter.by_ref().take(MAX_FAN_IN).collect();
                if group.is_empty() {
                    break;
                }
                longer.push(write_spill(&path, Merge::open(&group, &ranks)?)?);
                // Dropping a group removes its files, so the disk holds the runs about once.
            }
            runs = longer;
        }
        let merged = Merge::open(&runs, &ranks)?
            .map(|b| b.and_then(|b| names.final_batch(b).map_err(|e| arrow_error(&path, e))));
        // The merge and the final file's encoding (zstd, statistics) run on two threads.
        let layout = self.layout;
        let (row_groups, digest) = std::thread::scope(|scope| {
            let (to_writer, batches) = std::sync::mpsc::sync_channel(2);
            let writer = scope.spawn(|| write_final(&path, &layout, batches.into_iter()));
            for batch in merged {
                let failed = batch.is_err();
                if to_writer.send(batch).is_err() || failed {
                    break;
                }
            }
            drop(to_writer);
            writer.join().unwrap_or_else(|_| {
                Err(StoreError::Io {
                    path: path.clone(),
                    source: std::io::Error::other("the summaries' writer panicked"),
                })
            })
        })?;
        Ok(WrittenSummaries { digest, rows: self.rows, spills, row_groups })
    }
}

/// Writes sorted batches to a new spill file beside `path` (removed when dropped).
fn write_spill(
    path: &Path,
    batches: impl Iterator<Item = Result<RecordBatch, StoreError>>,
) -> Result<NamedTempFile, StoreError> {
    let dir = parent_dir(path);
    let temp = tempfile::Builder::new()
        .prefix(&dfr_core::atomic::temporary_prefix("spill"))
        .suffix(".parquet.tmp")
        .tempfile_in(&dir)
        .map_err(|source| StoreError::Io { path: dir.clone(), source })?;
    let spill_path = temp.path().to_path_buf();
    let file = temp
        .as_file()
        .try_clone()
        .map_err(|source| StoreError::Io { path: spill_path.clone(), source })?;
    let parquet_err = |source| StoreError::Parquet { path: spill_path.clone(), source };
    let mut writer =
        ParallelParquetWriter::with_digest(file, spill_schema(), spill_properties(), false)
            .map_err(parquet_err)?;
    for batch in batches {
        writer.write(&batch?).map_err(parquet_err)?;
    }
    writer.close().map_err(parquet_err)?;
    Ok(temp)
}

impl ObjectTrendSink for SummaryWriter {
    type Error = StoreError;

    fn accept(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), StoreError> {
        self.push(trend)
    }
}

/// Writes sorted batches to `path` atomically with the final layout; returns the row groups
/// and the file's digest.
fn write_final(
    path: &Path,
    layout: &SummaryLayout,
    batches: impl Iterator<Item = Result<RecordBatch, StoreError>>,
) -> Result<(usize, crate::FileDigest), StoreError> {
    let io = |source| StoreError::Io { path: path.to_path_buf(), source };
    let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
    let temp = dfr_core::atomic::AtomicFile::create(path).map_err(io)?;
    let file = temp.file().try_clone().map_err(io)?;
    let mut writer =
        ParallelParquetWriter::try_new(file, summaries_schema(), final_properties(layout))
            .map_err(parquet_err)?;
    for batch in batches {
        writer.write(&batch?).map_err(parquet_err)?;
    }
    let (groups, digest) = writer.close().map_err(parquet_err)?;
    temp.commit().map_err(io)?;
    Ok((groups.len(), digest))
}

/// One sorted run being merged: its reader, the batch it is in, and that batch's key
/// prefixes and object ids.
#[derive(Debug)]
struct Cursor {
    reader: ParquetRecordBatchReader,
    prefixes: Vec<u128>,
    objects: StringArray,
    pos: usize,
    slot: usize,
}

impl Cursor {
    /// The key of every row of `batch` (of [`spill_schema`]): its prefix and object id.
    fn keys(batch: &RecordBatch, ranks: &Ranks) -> Result<(Vec<u128>, StringArray), ArrowError> {
        let column = |name: &str| {
            batch.column_by_name(name).ok_or_else(|| {
                ArrowError::SchemaError(format!("a spill file has no column {name}"))
            })
        };
        let pairs = column("pair_id")?.as_primitive_opt::<UInt32Type>().cloned();
        let classes = column("class_id")?.as_primitive_opt::<UInt32Type>().cloned();
        let peaks = column("peak_t")?.as_primitive_opt::<Int64Type>().cloned();
        let objects = column("object_id")?.as_string_opt::<i32>().cloned();
        let (Some(pairs), Some(classes), Some(peaks), Some(objects)) =
            (pairs, classes, peaks, objects)
        else {
            return Err(ArrowError::SchemaError("a spill file's columns have other types".into()));
        };
        let mut prefixes = Vec::with_capacity(batch.num_rows());
        for r in 0..batch.num_rows() {
            let (pair, class) = (pairs.value(r), classes.value(r));
            if pair as usize >= ranks.pair.len() || class as usize >= ranks.class.len() {
                return Err(ArrowError::InvalidArgumentError(
                    "a spill file names a pair or class its writer never saw".into(),
                ));
            }
            let peak = (!peaks.is_null(r)).then(|| peaks.value(r));
            prefixes.push(ranks.prefix(pair, peak, class));
        }
        Ok((prefixes, objects))
    }
}

/// A k-way merge of sorted spill files into sorted batches (of [`spill_schema`]). The heap
/// holds the cursors (by index) ordered by their current row's key; output rows are gathered
/// as (batch, row) pairs and assembled with `interleave` every [`MERGE_BATCH_ROWS`] rows, after
/// which the batches no cursor still reads are released.
#[derive(Debug)]
struct Merge {
    path: PathBuf,
    ranks: Ranks,
    cursors: Vec<Cursor>,
    heap: Vec<usize>,
    slots: Vec<RecordBatch>,
    pending: Vec<(usize, usize)>,
}

impl Merge {
    fn open(spills: &[NamedTempFile], ranks: &Ranks) -> Result<Self, StoreError> {
        let path = spills.first().map(|s| s.path().to_path_buf()).unwrap_or_default();
        let mut merge = Merge {
            path,
            ranks: ranks.clone(),
            cursors: Vec::with_capacity(spills.len()),
            heap: Vec::with_capacity(spills.len()),
            slots: Vec::new(),
            pending: Vec::with_capacity(MERGE_BATCH_ROWS),
        };
        for spill in spills {
            let path = spill.path();
            let (file, metadata) = open_checked(path, ArrowReaderOptions::new())?;
            let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
            let mut reader = ParquetRecordBatchReaderBuilder::new_with_metadata(file, metadata)
                .with_batch_size(RUN_BATCH_ROWS)
                .build()
                .map_err(parquet_err)?;
            let Some(batch) = reader.next() else { continue };
            let batch = batch.map_err(|e| arrow_error(path, e))?;
            let (prefixes, objects) =
                Cursor::keys(&batch, &merge.ranks).map_err(|e| arrow_error(path, e))?;
            merge.slots.push(batch);
            let slot = merge.slots.len() - 1;
            merge.cursors.push(Cursor { reader, prefixes, objects, pos: 0, slot });
            merge.heap.push(merge.cursors.len() - 1);
        }
        for at in (0..merge.heap.len() / 2).rev() {
            merge.sift_down(at);
        }
        Ok(merge)
    }

    /// Whether cursor `i`'s current row sorts before cursor `j`'s.
    fn less(&self, i: usize, j: usize) -> bool {
        let (x, y) = (&self.cursors[i], &self.cursors[j]);
        (x.prefixes[x.pos], x.objects.value(x.pos)) < (y.prefixes[y.pos], y.objects.value(y.pos))
    }

    fn sift_down(&mut self, mut at: usize) {
        let n = self.heap.len();
        loop {
            let left = 2 * at + 1;
            if left >= n {
                return;
            }
            let mut least = left;
            if left + 1 < n && self.less(self.heap[left + 1], self.heap[left]) {
                least = left + 1;
            }
            if !self.less(self.heap[least], self.heap[at]) {
                return;
            }
            self.heap.swap(at, least);
            at = least;
        }
    }

    /// Moves the least cursor one row on (to its next batch at the end of one); `false` when
    /// that cursor is exhausted and has left the heap.
    fn advance(&mut self, c: usize) -> Result<bool, StoreError> {
        let cursor = &mut self.cursors[c];
        cursor.pos += 1;
        if cursor.pos < cursor.prefixes.len() {
            return Ok(true);
        }
        match cursor.reader.next() {
            None => Ok(false),
            Some(batch) => {
                let batch = batch.map_err(|e| arrow_error(&self.path, e))?;
                let (prefixes, objects) =
                    Cursor::keys(&batch, &self.ranks).map_err(|e| arrow_error(&self.path, e))?;
                self.slots.push(batch);
                let cursor = &mut self.cursors[c];
                cursor.prefixes = prefixes;
                cursor.objects = objects;
                cursor.pos = 0;
                cursor.slot = self.slots.len() - 1;
                Ok(true)
            }
        }
    }

    /// Assembles the pending rows into a batch and releases the batches no cursor reads.
    fn flush(&mut self) -> Result<RecordBatch, StoreError> {
        let schema = spill_schema();
        let columns = (0..schema.fields().len())
            .map(|c| {
                let arrays: Vec<&dyn Array> =
                    self.slots.iter().map(|b| b.column(c).as_ref()).collect();
                interleave(&arrays, &self.pending)
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| arrow_error(&self.path, e))?;
        self.pending.clear();
        let mut kept = Vec::with_capacity(self.heap.len());
        for &c in &self.heap {
            let cursor = &mut self.cursors[c];
            kept.push(self.slots[cursor.slot].clone());
            cursor.slot = kept.len() - 1;
        }
        self.slots = kept;
        RecordBatch::try_new(schema, columns).map_err(|e| arrow_error(&self.path, e))
    }

    fn next_batch(&mut self) -> Result<Option<RecordBatch>, StoreError> {
        while let Some(&top) = self.heap.first() {
            let cursor = &self.cursors[top];
            self.pending.push((cursor.slot, cursor.pos));
            if self.advance(top)? {
                self.sift_down(0);
            } else {
                self.heap.swap_remove(0);
                self.sift_down(0);
            }
            if self.pending.len() >= MERGE_BATCH_ROWS {
                return self.flush().map(Some);
            }
        }
        if self.pending.is_empty() { Ok(None) } else { self.flush().map(Some) }
    }
}

impl Iterator for Merge {
    type Item = Result<RecordBatch, StoreError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_batch().transpose()
    }
}

/// Writes object-level summaries to `path` (sorted, atomically) in one call: for callers that
/// hold them all already. Mining streams into a [`SummaryWriter`] instead.
pub fn write_object_summaries(path: &Path, rows: &[ObjectTrend]) -> Result<u64, StoreError> {
    let mut writer = SummaryWriter::create(path)?;
    for row in rows {
        writer.push(row.as_ref())?;
    }
    Ok(writer.finish()?.rows)
}

/// What an object-level query read: how much the statistics pruned.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ScanStats {
    /// Row groups in the file.
    pub row_groups: usize,
    /// The row groups whose statistics could match, and were read.
    pub row_groups_read: Vec<usize>,
    /// Rows in the file.
    pub rows: u64,
    /// Rows in the pages the page index kept within the row groups read: at most this many rows
    /// had their filter columns decoded.
    pub rows_selected: u64,
    /// Rows that passed the filters and were decoded in full. With `--top K` only the rows that
    /// could still be among the K strongest when they were read count (the exact K are then
    /// kept from these).
    pub rows_matched: u64,
}

/// An object-level query's rows and how much it read. The rows stay columnar (the record
/// batches as decoded, about 60 bytes a row) until a caller asks for them one by one: a query
/// matching a million trends then costs no million allocations.
#[derive(Debug, Clone)]
pub struct ObjectQuery {
    batches: Vec<RecordBatch>,
    /// What was read.
    pub scan: ScanStats,
}

impl ObjectQuery {
    /// The matching rows as record batches: the columns of [`summaries_schema`], with `a`, `b`
    /// and `class` dictionary-encoded (`Dictionary<Int32, Utf8>`) as read, and `local_peaks`
    /// absent in files written before it was stored. File order (pair, peak t, class, object),
    /// or strongest |peak value| first with `--top`.
    pub fn batches(&self) -> &[RecordBatch] {
        &self.batches
    }

    /// How many rows matched.
    pub fn len(&self) -> usize {
        self.batches.iter().map(RecordBatch::num_rows).sum()
    }

    /// Whether no row matched.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The matching rows one by one, in order.
    pub fn rows(&self) -> impl Iterator<Item = ObjectTrendRow> + '_ {
        // The query checked every batch's columns, so `Columns::of` cannot fail here.
        self.batches
            .iter()
            .filter_map(|b| Columns::of(b).ok().map(|c| (b.num_rows(), c)))
            .flat_map(|(n, columns)| (0..n).map(move |r| columns.row(r)))
    }
}

/// Reads object-level summaries matching `q` (with `top`: strongest |peak value| first).
pub fn read_object_summaries(
    path: &Path,
    q: &TrendQuery,
) -> Result<Vec<ObjectTrendRow>, StoreError> {
    Ok(query_object_summaries(path, q)?.rows().collect())
}

/// A value a column must be able to hold for a row group or page to be read.
#[derive(Debug, Clone)]
enum Wanted {
    /// Any of these strings.
    Text(Vec<String>),
    /// This integer.
    Int(i64),
}

/// The query's conditions on single columns, for pruning by statistics. A pair asks for `a` and
/// `b` to be either of its sensors (the order in the file is the sensors' column order, which
/// the query does not know); the exact condition is checked row by row.
fn conditions(q: &TrendQuery) -> Vec<(&'static str, Wanted)> {
    let mut out = Vec::new();
    if let Some((x, y)) = &q.pair {
        let both = Wanted::Text(vec![x.clone(), y.clone()]);
        out.push(("a", both.clone()));
        out.push(("b", both));
    }
    if let Some(t) = q.peak_at {
        out.push(("peak_t", Wanted::Int(t)));
    }
    if let Some(c) = &q.class {
        out.push(("class", Wanted::Text(vec![c.clone()])));
    }
    out
}

/// Whether a row group or page with these statistics may hold a wanted value. Unknown
/// statistics (null min or max) may hold anything, unless every row is null.
fn may_hold(wanted: &Wanted, mins: &ArrayRef, maxes: &ArrayRef, i: usize, all_null: bool) -> bool {
    if all_null {
        return false;
    }
    if mins.is_null(i) || maxes.is_null(i) {
        return true;
    }
    match wanted {
        Wanted::Text(values) => {
            let (Some(lo), Some(hi)) = (mins.as_string_opt::<i32>(), maxes.as_string_opt::<i32>())
            else {
                return true;
            };
            let (lo, hi) = (lo.value(i).as_bytes(), hi.value(i).as_bytes());
            values.iter().any(|v| lo <= v.as_bytes() && v.as_bytes() <= hi)
        }
        Wanted::Int(v) => {
            let (Some(lo), Some(hi)) =
                (mins.as_primitive_opt::<Int64Type>(), maxes.as_primitive_opt::<Int64Type>())
            else {
                return true;
            };
            lo.value(i) <= *v && *v <= hi.value(i)
        }
    }
}

/// The row groups whose statistics may match `q`, and within them the pages the page index
/// keeps (a selection over those row groups' rows; `None` when every row of them is kept).
fn prune(
    metadata: &ParquetMetaData,
    schema: &Schema,
    q: &TrendQuery,
) -> Result<(Vec<usize>, Option<RowSelection>), ParquetError> {
    let parquet_schema = metadata.file_metadata().schema_descr();
    let groups = metadata.row_groups();
    let conditions: Vec<(StatisticsConverter, Wanted)> = conditions(q)
        .into_iter()
        .filter(|(column, _)| schema.column_with_name(column).is_some())
        .map(|(column, wanted)| {
            Ok((StatisticsConverter::try_new(column, schema, parquet_schema)?, wanted))
        })
        .collect::<Result<_, ParquetError>>()?;
    let mut keep: Vec<usize> = (0..groups.len()).collect();
    for (converter, wanted) in &conditions {
        let mins = converter.row_group_mins(groups.iter())?;
        let maxes = converter.row_group_maxes(groups.iter())?;
        let nulls = converter.row_group_null_counts(groups.iter())?;
        keep.retain(|&g| {
            let all_null = !nulls.is_null(g) && nulls.value(g) == groups[g].num_rows() as u64;
            may_hold(wanted, &mins, &maxes, g, all_null)
        });
    }
    let Some(page_index) = metadata.page_index().filter(|_| !conditions.is_empty()) else {
        return Ok((keep, None));
    };
    let mut selectors: Vec<RowSelector> = Vec::new();
    let mut groups_kept = Vec::with_capacity(keep.len());
    let mut narrowed = false;
    for g in keep {
        let rows = groups[g].num_rows() as usize;
        let mut selection = RowSelection::from(vec![RowSelector::select(rows)]);
        for (converter, wanted) in &conditions {
            let one = [g];
            let counts = converter.data_page_row_counts(page_index.as_ref(), groups, &one)?;
            let Some(counts) = counts.filter(|c| c.null_count() == 0 && !c.is_empty()) else {
                continue;
            };
            if counts.values().iter().sum::<u64>() != rows as u64 {
                continue;
            }
            let mins = converter.data_page_mins(page_index.as_ref(), &one)?;
            let maxes = converter.data_page_maxes(page_index.as_ref(), &one)?;
            let nulls = converter.data_page_null_counts(page_index.as_ref(), &one)?;
            if mins.len() != counts.len() || maxes.len() != counts.len() {
                continue;
            }
            let pages: Vec<RowSelector> = (0..counts.len())
                .map(|p| {
                    let n = counts.value(p);
                    let all_null = !nulls.is_null(p) && nulls.value(p) == n;
                    if may_hold(wanted, &mins, &maxes, p, all_null) {
                        RowSelector::select(n as usize)
                    } else {
                        RowSelector::skip(n as usize)
                    }
                })
                .collect();
            selection = selection.intersection(&RowSelection::from(pages));
        }
        if !selection.selects_any() {
            narrowed = true;
            continue;
        }
        if selection.row_count() < rows {
            narrowed = true;
        }
        groups_kept.push(g);
        selectors.extend(Vec::<RowSelector>::from(selection));
    }
    Ok((groups_kept, narrowed.then(|| RowSelection::from(selectors))))
}

/// The column of `batch` named `name`.
fn column<'b>(batch: &'b RecordBatch, name: &str) -> Result<&'b ArrayRef, ArrowError> {
    batch
        .schema_ref()
        .index_of(name)
        .map(|i| batch.column(i))
        .map_err(|_| ArrowError::SchemaError(format!("summaries: no column '{name}'")))
}

/// The exact filter of `q` (pair in either order, peak t, class) over a batch of the filter's
/// columns (`a`, `b` and `class` plain or dictionary-encoded: the comparison kernels take
/// either, and compare a dictionary's few values rather than every row).
fn matches(q: &TrendQuery, batch: &RecordBatch) -> Result<BooleanArray, ArrowError> {
    let mut terms = Vec::new();
    if let Some((x, y)) = &q.pair {
        let (a, b) = (column(batch, "a")?, column(batch, "b")?);
        let (x, y) = (StringArray::new_scalar(x), StringArray::new_scalar(y));
        let forward = and(&eq(a, &x)?, &eq(b, &y)?)?;
        let backward = and(&eq(a, &y)?, &eq(b, &x)?)?;
        terms.push(or(&forward, &backward)?);
    }
    if let Some(t) = q.peak_at {
        terms.push(eq(column(batch, "peak_t")?, &Int64Array::new_scalar(t))?);
    }
    if let Some(c) = &q.class {
        terms.push(eq(column(batch, "class")?, &StringArray::new_scalar(c))?);
    }
    let mut terms = terms.into_iter();
    let first = terms.next().unwrap_or_else(|| BooleanArray::from(vec![true; batch.num_rows()]));
    terms.try_fold(first, |all, term| and(&all, &term))
}

/// A row's strength for `--top`: |peak value| (= max |dFr|); a trend without values is weakest.
fn strength(max_abs: &Float64Array, r: usize) -> f64 {
    if max_abs.is_null(r) { f64::NEG_INFINITY } else { max_abs.value(r) }
}

/// A `--top K` pre-filter evaluated while decoding: it passes a row only if the row is at least
/// as strong as the K-th strongest row seen so far, so the other columns are decoded for few
/// rows. Every row of the true top K passes (K stronger rows would have to precede it for it
/// not to); the exact top K is then kept by the reader's bounded heap.
fn top_k_prefilter(k: usize) -> impl FnMut(RecordBatch) -> Result<BooleanArray, ArrowError> {
    let mut strongest: BinaryHeap<Reverse<OrderedF64>> = BinaryHeap::with_capacity(k + 1);
    move |batch: RecordBatch| {
        let max_abs = column(&batch, "max_abs")?.as_primitive::<Float64Type>().clone();
        Ok((0..batch.num_rows())
            .map(|r| {
                let s = OrderedF64(strength(&max_abs, r));
                if strongest.len() < k {
                    strongest.push(Reverse(s));
                    return Some(true);
                }
                let weakest = strongest.peek().map_or(OrderedF64(f64::NEG_INFINITY), |w| w.0);
                if s > weakest {
                    strongest.pop();
                    strongest.push(Reverse(s));
                }
                Some(s >= weakest)
            })
            .collect())
    }
}

/// An `f64` ordered by `total_cmp`, for heaps.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OrderedF64(f64);

impl Eq for OrderedF64 {}

impl PartialOrd for OrderedF64 {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for OrderedF64 {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// A row held by the `--top` heap: ordered so that the heap's greatest is the row to drop
/// (weaker, or as strong but later in the file).
#[derive(Debug)]
struct Ranked {
    strength: OrderedF64,
    seq: u64,
    row: ObjectTrendRow,
}

impl PartialEq for Ranked {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Ranked {}

impl PartialOrd for Ranked {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Ranked {
    fn cmp(&self, other: &Self) -> Ordering {
        other.strength.cmp(&self.strength).then(self.seq.cmp(&other.seq))
    }
}

/// Reads the object-level summaries matching `q`, opening only the row groups and pages whose
/// statistics can match; with `top`, keeps the K strongest (|peak value|, ties in file order)
/// in a bounded heap. Also says how much it read.
pub fn query_object_summaries(path: &Path, q: &TrendQuery) -> Result<ObjectQuery, StoreError> {
    let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
    let options = ArrowReaderOptions::new().with_page_index_policy(PageIndexPolicy::Optional);
    let (file, metadata) = open_checked(path, options.clone())?;
    let parquet_meta = metadata.metadata().clone();
    let schema = metadata.schema().clone();
    // a, b and class hold a few distinct values each, stored dictionary-encoded: read them as
    // dictionaries, so filtering compares a dozen values rather than materialising millions.
    let read_schema = Arc::new(Schema::new_with_metadata(
        schema
            .fields()
            .iter()
            .map(|f| match (f.name().as_str(), f.data_type()) {
                ("a" | "b" | "class", DataType::Utf8) => {
                    Arc::new(f.as_ref().clone().with_data_type(DataType::Dictionary(
                        Box::new(DataType::Int32),
                        Box::new(DataType::Utf8),
                    )))
                }
                _ => f.clone(),
            })
            .collect::<Vec<_>>(),
        schema.metadata().clone(),
    ));
    let metadata =
        ArrowReaderMetadata::try_new(parquet_meta.clone(), options.with_schema(read_schema))
            .map_err(parquet_err)?;
    let mut scan = ScanStats {
        row_groups: parquet_meta.num_row_groups(),
        rows: parquet_meta.file_metadata().num_rows().max(0) as u64,
        ..ScanStats::default()
    };
    if q.top == Some(0) {
        return Ok(ObjectQuery { batches: Vec::new(), scan });
    }
    let (groups, selection) = prune(&parquet_meta, &schema, q).map_err(parquet_err)?;
    scan.rows_selected = match &selection {
        Some(s) => s.row_count() as u64,
        None => groups.iter().map(|&g| parquet_meta.row_group(g).num_rows().max(0) as u64).sum(),
    };
    scan.row_groups_read = groups.clone();
    if groups.is_empty() {
        return Ok(ObjectQuery { batches: Vec::new(), scan });
    }
    let parquet_schema = parquet_meta.file_metadata().schema_descr();
    let mut predicates: Vec<Box<dyn ArrowPredicate>> = Vec::new();
    let filter_columns: Vec<&str> = conditions(q).iter().map(|(c, _)| *c).collect();
    if !filter_columns.is_empty() {
        let projection = ProjectionMask::columns(parquet_schema, filter_columns.iter().copied());
        let q = q.clone();
        predicates.push(Box::new(ArrowPredicateFn::new(projection, move |b| matches(&q, &b))));
    }
    if let Some(k) = q.top
        && schema.column_with_name("max_abs").is_some()
    {
        let projection = ProjectionMask::columns(parquet_schema, ["max_abs"]);
        predicates.push(Box::new(ArrowPredicateFn::new(projection, top_k_prefilter(k))));
    }
    let mut builder = ParquetRecordBatchReaderBuilder::new_with_metadata(file, metadata)
        .with_batch_size(QUERY_BATCH_ROWS)
        .with_row_groups(groups);
    if let Some(selection) = selection {
        builder = builder.with_row_selection(selection);
    }
    if !predicates.is_empty() {
        builder = builder.with_row_filter(RowFilter::new(predicates));
    }
    let reader = builder.build().map_err(parquet_err)?;

    let mut batches = Vec::new();
    let mut top: BinaryHeap<Ranked> = BinaryHeap::new();
    let mut seq = 0u64;
    for batch in reader {
        let batch = batch.map_err(|e| arrow_error(path, e))?;
        let columns = Columns::of(&batch).map_err(|e| arrow_error(path, e))?;
        let Some(k) = q.top else {
            seq += batch.num_rows() as u64;
            batches.push(batch);
            continue;
        };
        for r in 0..batch.num_rows() {
            seq += 1;
            let strength = OrderedF64(strength(columns.max_abs, r));
            if top.len() == k && top.peek().is_some_and(|worst| strength <= worst.strength) {
                continue; // no stronger than the K-th: later in the file, so it ranks below
            }
            top.push(Ranked { strength, seq, row: columns.row(r) });
            if top.len() > k {
                top.pop();
            }
        }
    }
    if q.top.is_some() {
        let rows: Vec<ObjectTrendRow> = top.into_sorted_vec().into_iter().map(|r| r.row).collect();
        batches = vec![rows_to_batch(&rows).map_err(|e| arrow_error(path, e))?];
    }
    scan.rows_matched = seq;
    tracing::debug!(
        "{}: read {} of {} row groups, {} of {} rows selected by the page index, {} decoded",
        path.display(),
        scan.row_groups_read.len(),
        scan.row_groups,
        scan.rows_selected,
        scan.rows,
        scan.rows_matched
    );
    Ok(ObjectQuery { batches, scan })
}

/// Rows (the few `--top` keeps) back into a batch of [`summaries_schema`].
fn rows_to_batch(rows: &[ObjectTrendRow]) -> Result<RecordBatch, ArrowError> {
    let text = |f: fn(&ObjectTrendRow) -> &str| -> ArrayRef {
        Arc::new(rows.iter().map(|r| Some(f(r))).collect::<StringArray>())
    };
    let numbers = |f: fn(&ObjectTrendRow) -> Option<f64>| -> ArrayRef {
        Arc::new(rows.iter().map(f).collect::<Float64Array>())
    };
    let mut local_peaks = ListBuilder::new(Int64Builder::new())
        .with_field(Arc::new(Field::new_list_field(DataType::Int64, false)));
    for r in rows {
        local_peaks.values().append_slice(&r.local_peaks);
        local_peaks.append(true);
    }
    RecordBatch::try_new(
        summaries_schema(),
        vec![
            text(|r| &r.object_id),
            text(|r| &r.class),
            text(|r| &r.a),
            text(|r| &r.b),
            Arc::new(rows.iter().map(|r| r.peak_t).collect::<Int64Array>()),
            numbers(|r| r.peak_value),
            numbers(|r| r.mean),
            numbers(|r| r.max_abs),
            numbers(|r| r.std),
            Arc::new(local_peaks.finish()),
        ],
    )
}

/// A summaries batch's columns, typed.
struct Columns<'b> {
    object_id: Text<'b>,
    class: Text<'b>,
    a: Text<'b>,
    b: Text<'b>,
    peak_t: &'b Int64Array,
    peak_value: &'b Float64Array,
    mean: &'b Float64Array,
    max_abs: &'b Float64Array,
    std: &'b Float64Array,
    local_peaks: Option<&'b ListArray>,
}

impl<'b> Columns<'b> {
    fn of(batch: &'b RecordBatch) -> Result<Self, ArrowError> {
        let text = |name: &str| -> Result<Text<'b>, ArrowError> {
            let c = column(batch, name)?;
            let not_text = || ArrowError::SchemaError(format!("summaries: '{name}' is not text"));
            if let Some(plain) = c.as_string_opt::<i32>() {
                return Ok(Text::Plain(plain));
            }
            let dict = c.as_dictionary_opt::<Int32Type>().ok_or_else(not_text)?;
            let values = dict.values().as_string_opt::<i32>().ok_or_else(not_text)?;
            Ok(Text::Dictionary(dict.keys(), values))
        };
        let float = |name: &str| -> Result<&'b Float64Array, ArrowError> {
            column(batch, name)?.as_primitive_opt::<Float64Type>().ok_or_else(|| {
                ArrowError::SchemaError(format!("summaries: '{name}' is not Float64"))
            })
        };
        Ok(Columns {
            object_id: text("object_id")?,
            class: text("class")?,
            a: text("a")?,
            b: text("b")?,
            peak_t: column(batch, "peak_t")?.as_primitive_opt::<Int64Type>().ok_or_else(|| {
                ArrowError::SchemaError("summaries: 'peak_t' is not Int64".into())
            })?,
            peak_value: float("peak_value")?,
            mean: float("mean")?,
            max_abs: float("max_abs")?,
            std: float("std")?,
            // Files written before local peaks were stored lack the column.
            local_peaks: column(batch, "local_peaks").ok().and_then(|c| c.as_list_opt::<i32>()),
        })
    }

    fn row(&self, r: usize) -> ObjectTrendRow {
        let opt = |c: &Float64Array| (!c.is_null(r)).then(|| c.value(r));
        let local_peaks = self
            .local_peaks
            .filter(|l| !l.is_null(r))
            .and_then(|l| l.value(r).as_primitive_opt::<Int64Type>().map(|v| v.values().to_vec()))
            .unwrap_or_default();
        ObjectTrendRow {
            object_id: self.object_id.value(r).to_string(),
            class: self.class.value(r).to_string(),
            a: self.a.value(r).to_string(),
            b: self.b.value(r).to_string(),
            peak_t: (!self.peak_t.is_null(r)).then(|| self.peak_t.value(r)),
            peak_value: opt(self.peak_value),
            mean: opt(self.mean),
            max_abs: opt(self.max_abs),
            std: opt(self.std),
            local_peaks,
        }
    }
}

/// A text column, plain or dictionary-encoded (as queries read `a`, `b` and `class`).
#[derive(Debug, Clone, Copy)]
enum Text<'b> {
    Plain(&'b StringArray),
    Dictionary(&'b arrow::array::Int32Array, &'b StringArray),
}

impl Text<'_> {
    fn value(&self, r: usize) -> &str {
        match self {
            Text::Plain(values) => values.value(r),
            Text::Dictionary(keys, values) => values.value(keys.value(r).max(0) as usize),
        }
    }
}

/// The folder `path` is in (`.` for a bare file name).
fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// An Arrow error while writing or reading `path`, as a store error naming the file.
fn arrow_error(path: &Path, e: ArrowError) -> StoreError {
    StoreError::Io { path: path.to_path_buf(), source: std::io::Error::other(e.to_string()) }
}

#[cfg(test)]
mod tests {
    use dfr_core::trends::TrendSummary;

    use super::*;

    /// A deterministic stream of pseudo-random numbers in [0, 1) (no test depends on `rand`).
    struct Lcg(u64);

    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// `objects` objects of 5 classes × every pair of 6 sensors, in mining order (by object),
    /// with T − 1 = 9 values each, a few missing and one trend with no value at all.
    fn trends(objects: usize) -> Vec<ObjectTrend> {
        let mut rng = Lcg(7);
        let sensors = ["s0", "s1", "s2", "s3", "s4", "s5"];
        let mut out = Vec::new();
        for o in 0..objects {
            for a in 0..sensors.len() {
                for b in a + 1..sensors.len() {
                    let values: Vec<Option<f64>> = (0..9)
                        .map(|_| {
                            let v = rng.next() * 2.0 - 1.0;
                            (rng.next() > 0.05 && !(o == 3 && a == 0 && b == 1)).then_some(v)
                        })
                        .collect();
                    out.push(ObjectTrend {
                        object_id: format!("o{o:04}"),
                        class: format!("c{}", o % 5),
                        a: sensors[a].into(),
                        b: sensors[b].into(),
                        summary: TrendSummary::of(&values, 0.0),
                    });
                }
            }
        }
        out
    }

    /// What a stored row must hold for `t`, comparable exactly.
    type Key = (String, String, String, String, Option<i64>, Option<u64>, Vec<i64>);

    fn key_of_trend(t: &ObjectTrend) -> Key {
        (
            t.a.clone(),
            t.b.clone(),
            t.class.clone(),
            t.object_id.clone(),
            t.summary.peak_t.map(|p| p as i64),
            t.summary.peak_value.map(f64::to_bits),
            t.summary.local_peaks.iter().map(|&p| p as i64).collect(),
        )
    }

    fn key_of_row(r: &ObjectTrendRow) -> Key {
        (
            r.a.clone(),
            r.b.clone(),
            r.class.clone(),
            r.object_id.clone(),
            r.peak_t,
            r.peak_value.map(f64::to_bits),
            r.local_peaks.clone(),
        )
    }

    /// The file's sort key of a row: (a, b, peak_t with nulls last, class, object_id).
    fn sort_key(r: &ObjectTrendRow) -> (String, String, (bool, i64), String, String) {
        let t = (r.peak_t.is_none(), r.peak_t.unwrap_or(0));
        (r.a.clone(), r.b.clone(), t, r.class.clone(), r.object_id.clone())
    }

    fn write(path: &Path, input: &[ObjectTrend], layout: SummaryLayout) -> WrittenSummaries {
        let mut writer = SummaryWriter::with_layout(path, layout).expect("writer");
        for t in input {
            writer.push(t.as_ref()).expect("push");
        }
        writer.finish().expect("finish")
    }

    fn files_in(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    const SMALL: SummaryLayout =
        SummaryLayout { spill_rows: 97, row_group_rows: 64, page_rows: 16 };

    #[test]
    fn spilled_runs_merge_into_one_sorted_file_with_the_same_content() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let input = trends(60);
        let written = write(&path, &input, SMALL);
        assert_eq!(written.rows, input.len() as u64);
        assert_eq!(written.spills, input.len().div_ceil(97), "a spill per 97 rows");
        assert_eq!(files_in(dir.path()), ["summaries.parquet"], "the spill files are removed");

        let rows = read_object_summaries(&path, &TrendQuery::default()).expect("reads");
        assert_eq!(rows.len(), input.len());
        let keys: Vec<_> = rows.iter().map(sort_key).collect();
        assert!(keys.windows(2).all(|w| w[0] < w[1]), "sorted by (a, b, peak_t, class, id)");
        let mut got: Vec<Key> = rows.iter().map(key_of_row).collect();
        let mut want: Vec<Key> = input.iter().map(key_of_trend).collect();
        got.sort();
        want.sort();
        assert_eq!(got, want, "the merged file holds exactly the rows pushed");

        let meta =
            ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).expect("open"))
                .expect("parquet")
                .metadata()
                .clone();
        assert_eq!(meta.num_row_groups(), written.row_groups);
        assert!(meta.row_groups().iter().all(|g| g.num_rows() <= 64));
        assert!(meta.row_group(0).sorting_columns().is_some(), "the sort order is recorded");
    }

    #[test]
    fn more_runs_than_one_merge_reads_are_merged_in_rounds() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let input = trends(60);
        let layout = SummaryLayout { spill_rows: 7, ..SMALL };
        let written = write(&path, &input, layout);
        assert!(written.spills > MAX_FAN_IN, "{} runs", written.spills);
        assert_eq!(files_in(dir.path()), ["summaries.parquet"]);
        let rows = read_object_summaries(&path, &TrendQuery::default()).expect("reads");
        let keys: Vec<_> = rows.iter().map(sort_key).collect();
        assert!(keys.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(rows.len(), input.len());
    }

    #[test]
    fn names_first_seen_late_and_objects_out_of_order_still_merge_sorted() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let mut input = trends(30);
        // Objects arrive in no order of their ids; the last ones bring a class and a pair
        // that sort before every earlier name, after several runs have been spilled.
        input.reverse();
        for t in input.iter_mut().rev().take(40) {
            t.class = "a-late-class".into();
            t.a = "a-late-sensor".into();
        }
        let written = write(&path, &input, SMALL);
        assert!(written.spills > 2, "{} runs", written.spills);
        let rows = read_object_summaries(&path, &TrendQuery::default()).expect("reads");
        let keys: Vec<_> = rows.iter().map(sort_key).collect();
        assert!(keys.windows(2).all(|w| w[0] <= w[1]), "sorted by (a, b, peak_t, class, id)");
        assert_eq!(rows[0].a, "a-late-sensor");
        let mut got: Vec<Key> = rows.iter().map(key_of_row).collect();
        let mut want: Vec<Key> = input.iter().map(key_of_trend).collect();
        got.sort();
        want.sort();
        assert_eq!(got, want);
    }

    #[test]
    fn a_run_that_fits_the_buffer_is_sorted_in_memory_alike() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (spilled, in_memory) = (dir.path().join("x.parquet"), dir.path().join("y.parquet"));
        let input = trends(20);
        write(&spilled, &input, SMALL);
        let written = write(&in_memory, &input, SummaryLayout { spill_rows: 10_000, ..SMALL });
        assert_eq!(written.spills, 0);
        let all = TrendQuery::default();
        let x = read_object_summaries(&spilled, &all).expect("reads");
        let y = read_object_summaries(&in_memory, &all).expect("reads");
        assert_eq!(
            x.iter().map(key_of_row).collect::<Vec<_>>(),
            y.iter().map(key_of_row).collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_writer_dropped_unfinished_leaves_nothing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let mut writer = SummaryWriter::with_layout(&path, SMALL).expect("writer");
        for t in &trends(10) {
            writer.push(t.as_ref()).expect("push");
        }
        assert_eq!(files_in(dir.path()).len(), 1, "spilled while pushing");
        drop(writer);
        assert!(files_in(dir.path()).is_empty(), "{:?}", files_in(dir.path()));
    }

    /// The rows of `input` a query must return, by brute force (top: strongest first, ties in
    /// the file's order).
    fn expected(input: &[ObjectTrend], q: &TrendQuery) -> Vec<Key> {
        let mut hits: Vec<&ObjectTrend> = input
            .iter()
            .filter(|t| q.peak_at.is_none_or(|p| t.summary.peak_t == Some(p as usize)))
            .filter(|t| q.class.as_ref().is_none_or(|c| *c == t.class))
            .filter(|t| {
                q.pair
                    .as_ref()
                    .is_none_or(|(x, y)| (*x == t.a && *y == t.b) || (*x == t.b && *y == t.a))
            })
            .collect();
        let order = |t: &ObjectTrend| {
            let p = t.summary.peak_t;
            (
                t.a.clone(),
                t.b.clone(),
                (p.is_none(), p.unwrap_or(0)),
                t.class.clone(),
                t.object_id.clone(),
            )
        };
        hits.sort_by_key(|t| order(t));
        if let Some(k) = q.top {
            let s = |t: &ObjectTrend| t.summary.max_abs.unwrap_or(f64::NEG_INFINITY);
            hits.sort_by(|x, y| s(y).total_cmp(&s(x)));
            hits.truncate(k);
        }
        hits.into_iter().map(key_of_trend).collect()
    }

    #[test]
    fn queries_read_only_the_row_groups_and_pages_that_can_match() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let input = trends(300);
        write(&path, &input, SMALL);
        let pair = |a: &str, b: &str| Some((a.to_string(), b.to_string()));
        let cases = [
            TrendQuery { pair: pair("s2", "s4"), ..TrendQuery::default() },
            TrendQuery { pair: pair("s4", "s2"), ..TrendQuery::default() },
            TrendQuery { peak_at: Some(6), ..TrendQuery::default() },
            TrendQuery { pair: pair("s0", "s5"), peak_at: Some(3), ..TrendQuery::default() },
            TrendQuery { class: Some("c3".into()), top: Some(7), ..TrendQuery::default() },
            TrendQuery { pair: pair("s1", "s3"), top: Some(4), ..TrendQuery::default() },
            TrendQuery { top: Some(5), ..TrendQuery::default() },
        ];
        for q in &cases {
            let got = query_object_summaries(&path, q).expect("query");
            let want = expected(&input, q);
            assert!(!want.is_empty(), "{q:?} matches some rows");
            assert_eq!(got.rows().map(|r| key_of_row(&r)).collect::<Vec<_>>(), want, "{q:?}");
            assert_eq!(got.len(), want.len());
            let scan = &got.scan;
            assert_eq!(scan.rows, input.len() as u64);
            if q.pair.is_some() {
                assert!(
                    scan.row_groups_read.len() * 4 < scan.row_groups,
                    "{q:?}: a pair is 1/15 of the file, read {} of {} row groups",
                    scan.row_groups_read.len(),
                    scan.row_groups
                );
            }
            if q.peak_at.is_some() {
                assert!(
                    scan.rows_selected * 3 < scan.rows,
                    "{q:?}: the page index keeps {} of {} rows",
                    scan.rows_selected,
                    scan.rows
                );
            }
            if q.top.is_some() && q.pair.is_none() {
                assert!(scan.rows_matched < 100, "{q:?}: decoded {}", scan.rows_matched);
            }
        }
        let none = TrendQuery { pair: pair("s0", "nope"), ..TrendQuery::default() };
        let got = query_object_summaries(&path, &none).expect("query");
        assert!(got.is_empty());
        assert!(got.scan.row_groups_read.is_empty(), "no row group holds sensor 'nope'");
    }

    #[test]
    fn files_written_before_the_sorted_layout_are_still_read() {
        // The earlier layout: unsorted, no local_peaks column, written by write_table_file.
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("old.parquet");
        let input = trends(4);
        let (mut names, mut buffer) = (Names::default(), Buffer::default());
        for t in &input {
            let pair = names.pairs.of(&t.a, &t.b) as u32;
            let class = names.class(&t.class);
            buffer.push(t.as_ref(), pair, class);
        }
        let in_order: Vec<u32> = (0..buffer.len() as u32).collect();
        let batch = buffer
            .batch(&in_order)
            .and_then(|b| NameColumns::of(&names).final_batch(b))
            .expect("batch");
        let keep: Vec<usize> = (0..9).collect();
        let old = batch.project(&keep).expect("project");
        let schema = old.schema();
        let mut reader = arrow::array::RecordBatchIterator::new([Ok(old)], schema);
        crate::write_table_file(&path, &mut reader).expect("writes");
        let q = TrendQuery { peak_at: Some(2), ..TrendQuery::default() };
        let rows = read_object_summaries(&path, &q).expect("reads");
        let want = input.iter().filter(|t| t.summary.peak_t == Some(2)).count();
        assert_eq!(rows.len(), want);
        assert!(rows.iter().all(|r| r.local_peaks.is_empty()));
    }
}
