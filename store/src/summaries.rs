//! Object-level trend summaries, one row per (object, pair), in `runs/<id>/summaries.parquet`.
//!
//! **Layout.** Every row group is sorted by `(a, b, peak_t, class, object_id)` (nulls of
//! `peak_t` last; recorded in its `sorting_columns`), so that the statistics Parquet keeps per
//! row group and per page prune the analysts' object-level queries: a `--pair` query opens only
//! the row groups (and pages) holding that pair, and a `--peak-at` query skips every page whose
//! `peak_t` range excludes the t asked for. The file as a whole is not sorted: each buffer of
//! rows the writer holds is sorted and written as row groups of its own. Files written before
//! issue #17 are sorted as a whole and store a `max_abs` column; they read the same.
//! docs/trends.md documents the columns and shows the measurements behind the sizes.
//!
//! **Bounded memory, no spill.** [`SummaryWriter`] takes summaries one by one as mining streams
//! past (it is the [`ObjectTrendSink`] of the miner's [`TrendCollector`]). It buffers at most
//! [`SummaryLayout::buffer_rows`] rows, compactly (names as ids); a full buffer goes to the
//! writer's encoding thread, which sorts it by integer keys (a counting sort) and encodes it
//! straight into the final file while the next buffer fills. The file is written atomically (a
//! temporary name, renamed when complete). Memory does not grow with the number of objects.
//!
//! **Queries.** [`query_object_summaries`] selects row groups after checking their statistics,
//! narrows them to pages with the page index (a [`RowSelection`]), evaluates the exact filters
//! as a [`RowFilter`] (so the other columns are decoded only for matching rows), reads each row
//! group as a sorted run of its own, and merges the runs' rows into the order of the sort key (what a
//! globally sorted file gave); `--top K` keeps a bounded heap of K rows, ties in key order.
//!
//! [`TrendCollector`]: dfr_core::trends::TrendCollector

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use arrow::array::{
    Array, ArrayRef, AsArray, BooleanArray, DictionaryArray, Float64Array, Int64Array,
    Int64Builder, ListArray, ListBuilder, RecordBatch, StringArray, UInt32Array,
};
use arrow::buffer::{NullBuffer, OffsetBuffer};
use arrow::compute::kernels::cmp::eq;
use arrow::compute::{and, or};
use arrow::datatypes::{
    DataType, Field, Float64Type, Int32Type, Int64Type, Schema, SchemaRef, UInt32Type,
};
use arrow::error::ArrowError;
use bytes::Bytes;
use dfr_core::trends::{NameIndex, ObjectTrend, ObjectTrendRef, ObjectTrendSink, PairIndex};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::statistics::StatisticsConverter;
use parquet::arrow::arrow_reader::{
    ArrowPredicate, ArrowPredicateFn, ArrowReaderMetadata, ArrowReaderOptions,
    ParquetRecordBatchReaderBuilder, RowFilter, RowSelection, RowSelector,
};
use parquet::basic::Compression;
use parquet::errors::ParquetError;
use parquet::file::metadata::{KeyValue, PageIndexPolicy, ParquetMetaData, SortingColumn};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::file::reader::{ChunkReader, Length};
use parquet::schema::types::ColumnPath;

use crate::file_writer_thread::{FileWriterThread, Hashed};
use crate::page_checksums::{CheckedFile, open_checked};
use crate::{ObjectTrendRow, ParallelParquetWriter, StoreError, TrendQuery};

/// The sort key of every row group, most significant first, as column positions in
/// [`summaries_file_schema`] (and in the older files' schema, which has `max_abs` after them):
/// a, b, peak_t, class, object_id.
const SORT_KEY: [usize; 5] = [2, 3, 4, 1, 0];

/// The footer's key for how many row groups each sorted buffer (run) was written as, in order.
const RUNS_KEY: &str = "dfr.runs";

/// The footer's key for each row group's first and last pair, `[[first a, first b, last a,
/// last b], …]` in row-group order (JSON), written since issue #17's seventh session. A row
/// group's rows are sorted by (a, b), so a pair outside that range is not in it: a `--pair`
/// query skips the row groups beside its pair's, which the separate statistics of `a` and `b`
/// cannot tell apart (both columns' ranges hold the pair's names).
const PAIR_RANGES_KEY: &str = "dfr.pair_ranges";

/// Each row group's first and last pair, from [`PAIR_RANGES_KEY`]; `None` when the file does
/// not say (written before it was kept, or a list that does not match its row groups).
fn pair_ranges_of(metadata: &ParquetMetaData) -> Option<Vec<[String; 4]>> {
    let kv = metadata.file_metadata().key_value_metadata()?;
    let value = kv.iter().find(|e| e.key == PAIR_RANGES_KEY)?.value.as_deref()?;
    let ranges: Vec<[String; 4]> = serde_json::from_str(value).ok()?;
    (ranges.len() == metadata.num_row_groups()).then_some(ranges)
}

/// Whether a row group whose first and last pairs are `range` may hold `a` = `x`, `b` = `y`.
fn pair_in_range(range: &[String; 4], x: &str, y: &str) -> bool {
    let first = (range[0].as_str(), range[1].as_str());
    let last = (range[2].as_str(), range[3].as_str());
    first <= (x, y) && (x, y) <= last
}

/// Each row group's sorted run, by index: from [`RUNS_KEY`] in files written since issue #17
/// (each row group its own run if it is missing or does not add up); one run for the files
/// written before, sorted as a whole (or, the earliest, not sorted, read in file order).
fn runs_of(metadata: &ParquetMetaData) -> Vec<usize> {
    let groups = metadata.num_row_groups();
    let kv = metadata.file_metadata().key_value_metadata();
    let value = |key: &str| {
        kv.and_then(|kv| kv.iter().find(|e| e.key == key)).and_then(|e| e.value.as_deref())
    };
    if !value("dfr.sort").is_some_and(|s| s.contains("within each row group")) {
        return vec![0; groups];
    }
    let counts: Option<Vec<usize>> =
        value(RUNS_KEY).map(|v| v.split(',').filter_map(|c| c.trim().parse().ok()).collect());
    match counts {
        Some(counts) if counts.iter().sum::<usize>() == groups => {
            counts.iter().enumerate().flat_map(|(run, &n)| std::iter::repeat_n(run, n)).collect()
        }
        _ => (0..groups).collect(),
    }
}

/// The most rows a writer reserves room for up front (a layout may allow more).
const MAX_RESERVED_ROWS: usize = 1 << 20;

/// The most buckets (pairs × peaks × classes) a buffer is counting-sorted into; more (a run
/// with thousands of pairs and classes and long trends) are sorted by comparison instead.
const MAX_BUCKETS: usize = 1 << 22;

/// Rows per record batch a query reads, and per batch of its merged result.
const QUERY_BATCH_ROWS: usize = 8192;

/// The schema of object-level query results (and of `summaries.parquet` as written before
/// issue #17): plain Arrow types (strings, 64-bit integers and floats, a list of integers),
/// which pandas, polars and DuckDB read without extensions. `max_abs` is |peak_value|.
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
        Field::new("local_peaks", local_peaks_type(), false),
    ]))
}

/// The schema of `summaries.parquet` as written now: [`summaries_schema`] without `max_abs`,
/// which is |peak_value| and is derived when read (a column of 8 bytes a row saved).
pub fn summaries_file_schema() -> SchemaRef {
    let fields: Vec<Field> = summaries_schema()
        .fields()
        .iter()
        .filter(|f| f.name() != "max_abs")
        .map(|f| f.as_ref().clone())
        .collect();
    Arc::new(Schema::new(fields))
}

fn local_peaks_type() -> DataType {
    DataType::List(Arc::new(Field::new_list_field(DataType::Int64, false)))
}

/// How `summaries.parquet` is cut up, and how much the writer may buffer. The defaults were
/// chosen by measurement (docs/trends.md, "Choosing the sizes").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SummaryLayout {
    /// Rows buffered before they are sorted and written as row groups: the writer's memory
    /// bound (about 55 bytes a row; two buffers live at once, one filling while the other is
    /// encoded).
    pub buffer_rows: usize,
    /// Rows per row group of the file at most (the unit a `--pair` query prunes); every
    /// buffer's last row group may be shorter.
    pub row_group_rows: usize,
    /// Rows per data page (the unit the page index prunes within a row group, e.g. for
    /// `--pair` and `--class`).
    pub page_rows: usize,
    /// Rows per data page of `peak_t`, the unit `--peak-at` prunes.
    pub peak_page_rows: usize,
}

impl Default for SummaryLayout {
    fn default() -> Self {
        SummaryLayout {
            buffer_rows: 1 << 19,
            row_group_rows: 131_072,
            page_rows: 4096,
            peak_page_rows: 1024,
        }
    }
}

/// What [`SummaryWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WrittenSummaries {
    /// The final file's SHA-256 and size, taken as it was written.
    pub digest: crate::FileDigest,
    /// Rows (one per object and pair).
    pub rows: u64,
    /// Buffers sorted and written (each one or more row groups).
    pub buffers: usize,
    /// Row groups of the final file.
    pub row_groups: usize,
}

/// The pairs and classes a writer has seen, by dense id, for the whole of its life. Looking a
/// name up compares it with the previous row's (and, for pairs, the next in the miner's
/// cycle) before hashing it: rows of one object repeat its class, and pairs come round in one
/// order. (The names are compared, not their addresses: a caller may hand a reused buffer,
/// whose address stays while its text changes.)
#[derive(Debug, Default)]
struct Names {
    pairs: PairIndex,
    classes: NameIndex,
}

/// The names behind a writer's ids at one moment, for the encoding thread: ids below these
/// lengths mean the same for the writer's whole life (names are only added).
#[derive(Debug, Default)]
struct NameSnapshot {
    pairs: Vec<(String, String)>,
    classes: Vec<String>,
}

impl NameSnapshot {
    fn of(names: &Names) -> Self {
        NameSnapshot {
            pairs: (0..names.pairs.len())
                .map(|id| {
                    let (a, b) = names.pairs.names(id);
                    (a.to_string(), b.to_string())
                })
                .collect(),
            classes: names.classes.names().to_vec(),
        }
    }
}

/// A snapshot's names as Arrow arrays and ranks, for sorting by ids and writing the name
/// columns as dictionary arrays over these values (the same arrays for every batch, so that the
/// Parquet encoder interns each name once per row group rather than once per row).
#[derive(Debug)]
struct NameColumns {
    class: ArrayRef,
    a: ArrayRef,
    b: ArrayRef,
    /// Each pair id's place in (a, b) order, each class id's in name order.
    pair_rank: Vec<u32>,
    class_rank: Vec<u32>,
}

impl NameColumns {
    fn of(names: &NameSnapshot) -> Self {
        NameColumns {
            class: Arc::new(
                names.classes.iter().map(|c| Some(c.as_str())).collect::<StringArray>(),
            ),
            a: Arc::new(names.pairs.iter().map(|(a, _)| Some(a.as_str())).collect::<StringArray>()),
            b: Arc::new(names.pairs.iter().map(|(_, b)| Some(b.as_str())).collect::<StringArray>()),
            pair_rank: ranks_of(names.pairs.iter().collect()),
            class_rank: ranks_of(names.classes.iter().collect()),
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

/// `rows` stably sorted by `key` (below `buckets`): a counting sort, two passes over the rows.
fn counting_sort(rows: &[u32], keys: &[u32], buckets: usize) -> Vec<u32> {
    let mut starts = vec![0u32; buckets + 1];
    for &r in rows {
        starts[keys[r as usize] as usize + 1] += 1;
    }
    for k in 0..buckets {
        starts[k + 1] += starts[k];
    }
    let mut out = vec![0u32; rows.len()];
    for &r in rows {
        let slot = &mut starts[keys[r as usize] as usize];
        out[*slot as usize] = r;
        *slot += 1;
    }
    out
}

/// The rows being buffered, compactly (about 50 bytes a row): names by id (an object's id
/// once, as consecutive summaries share it), the numbers in columns with NaN or `u32::MAX` for
/// a missing value (a trend's summaries are otherwise finite). `max_abs` is not kept: it is
/// |peak_value|.
#[derive(Debug, Default)]
struct Buffer {
    object_text: String,
    object_ends: Vec<usize>,
    /// Whether every object so far came after the previous one in id order, so that arrival
    /// order is object order.
    objects_ascending: bool,
    object: Vec<u32>,
    pair: Vec<u32>,
    class: Vec<u32>,
    peak_t: Vec<u32>,
    peak_value: Vec<f64>,
    mean: Vec<f64>,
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
            objects_ascending: true,
            object: Vec::with_capacity(rows),
            pair: Vec::with_capacity(rows),
            class: Vec::with_capacity(rows),
            peak_t: Vec::with_capacity(rows),
            peak_value: Vec::with_capacity(rows),
            mean: Vec::with_capacity(rows),
            std: Vec::with_capacity(rows),
            local_peaks: Vec::with_capacity(rows * 2),
            local_peak_ends: Vec::with_capacity(rows),
            ..Buffer::default()
        }
    }

    /// Empties the buffer, keeping its room, to fill it again.
    fn clear(&mut self) {
        self.object_text.clear();
        self.object_ends.clear();
        self.objects_ascending = true;
        self.object.clear();
        self.pair.clear();
        self.class.clear();
        self.peak_t.clear();
        self.peak_value.clear();
        self.mean.clear();
        self.std.clear();
        self.local_peaks.clear();
        self.local_peak_ends.clear();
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
            if objects > 0 && self.object_id(objects - 1) > t.object_id {
                self.objects_ascending = false;
            }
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
        self.std.push(nan(s.std));
        self.local_peaks.extend(s.local_peaks.iter().map(|&p| p.min(u32::MAX as usize) as u32));
        self.local_peak_ends.push(self.local_peaks.len() as u32);
    }

    /// The rows in the sort order (a, b, peak_t nulls last, class, object_id), by integer keys:
    /// a counting sort by (pair rank, peak, class rank) of the rows in object order, which is
    /// arrival order when the ids arrived ascending, else the order of the buffer's distinct
    /// ids, ranked once.
    fn order(&self, names: &NameColumns) -> Vec<u32> {
        let n = self.len();
        let arrival: Vec<u32> = (0..n as u32).collect();
        let by_object = if self.objects_ascending {
            arrival
        } else {
            let ids = (0..self.object_ends.len()).map(|k| self.object_id(k)).collect();
            let rank = ranks_of(ids);
            let keys: Vec<u32> = self.object.iter().map(|&o| rank[o as usize]).collect();
            counting_sort(&arrival, &keys, rank.len())
        };
        let max_peak = self.peak_t.iter().filter(|&&p| p != NO_PEAK).max().map_or(0, |&p| p);
        // Peaks 0 … max, then the missing ones.
        let peaks = max_peak as usize + 2;
        let (pairs, classes) = (names.pair_rank.len(), names.class_rank.len());
        let slot = |r: usize| {
            let p = self.peak_t[r];
            if p == NO_PEAK { peaks - 1 } else { p as usize }
        };
        let pair_rank = |r: usize| names.pair_rank[self.pair[r] as usize] as usize;
        let class_rank = |r: usize| names.class_rank[self.class[r] as usize] as usize;
        let buckets = pairs.saturating_mul(peaks).saturating_mul(classes);
        if buckets <= MAX_BUCKETS.max(n) && buckets < u32::MAX as usize {
            let keys: Vec<u32> = (0..n)
                .map(|r| ((pair_rank(r) * peaks + slot(r)) * classes + class_rank(r)) as u32)
                .collect();
            return counting_sort(&by_object, &keys, buckets);
        }
        let mut keyed: Vec<(u128, u32)> = by_object
            .iter()
            .enumerate()
            .map(|(place, &r)| {
                let r = r as usize;
                let key = ((pair_rank(r) as u128) << 96)
                    | ((slot(r) as u128) << 64)
                    | ((class_rank(r) as u128) << 32)
                    | place as u128;
                (key, r as u32)
            })
            .collect();
        keyed.sort_unstable();
        keyed.into_iter().map(|(_, r)| r).collect()
    }

    /// The buffer's object ids as one string array (object `k` at index `k`), built from its
    /// text without copying row by row: the values of the `object_id` dictionary array.
    fn object_values(&self) -> Result<ArrayRef, ArrowError> {
        let too_long = || ArrowError::ComputeError("object ids too long for one buffer".into());
        let mut offsets: Vec<i32> = Vec::with_capacity(self.object_ends.len() + 1);
        offsets.push(0);
        for &end in &self.object_ends {
            offsets.push(i32::try_from(end).map_err(|_| too_long())?);
        }
        let values = arrow::buffer::Buffer::from(self.object_text.as_bytes());
        Ok(Arc::new(StringArray::try_new(OffsetBuffer::new(offsets.into()), values, None)?))
    }

    /// Rows `rows`, in that order, as a batch for the file's writer: the columns of
    /// [`summaries_file_schema`], with `object_id`, `class`, `a` and `b` as dictionary arrays
    /// (keys gathered by row over `objects`, the buffer's [`object_values`](Self::object_values),
    /// and over the names' arrays). The Parquet writer stores them as the schema's plain
    /// strings, dictionary-encoded, interning each distinct value once per row group: no
    /// string is copied or hashed per row.
    fn batch(
        &self,
        rows: &[u32],
        names: &NameColumns,
        objects: &ArrayRef,
    ) -> Result<RecordBatch, ArrowError> {
        let n = rows.len();
        let mut peak_offsets: Vec<i32> = Vec::with_capacity(n + 1);
        let mut peak_values: Vec<i64> = Vec::with_capacity(n * 2);
        peak_offsets.push(0);
        for &r in rows {
            let r = r as usize;
            let start = if r == 0 { 0 } else { self.local_peak_ends[r - 1] as usize };
            let peaks = &self.local_peaks[start..self.local_peak_ends[r] as usize];
            peak_values.extend(peaks.iter().map(|&p| i64::from(p)));
            peak_offsets.push(i32::try_from(peak_values.len()).map_err(|_| {
                ArrowError::ComputeError("too many local peaks in one row group".into())
            })?);
        }
        let gather_ids = |column: &[u32]| -> UInt32Array {
            rows.iter().map(|&r| column[r as usize]).collect::<Vec<u32>>().into()
        };
        let dictionary = |keys: &UInt32Array, values: &ArrayRef| -> Result<ArrayRef, ArrowError> {
            Ok(Arc::new(DictionaryArray::<UInt32Type>::try_new(keys.clone(), Arc::clone(values))?))
        };
        let (pair_ids, class_ids) = (gather_ids(&self.pair), gather_ids(&self.class));
        let object_ids = gather_ids(&self.object);
        let numbers = |column: &[f64]| -> ArrayRef {
            let values: Vec<f64> = rows.iter().map(|&r| column[r as usize]).collect();
            let nulls = values
                .iter()
                .any(|v| v.is_nan())
                .then(|| NullBuffer::from_iter(values.iter().map(|v| !v.is_nan())));
            Arc::new(Float64Array::new(values.into(), nulls))
        };
        let peak_t: Vec<i64> = rows.iter().map(|&r| i64::from(self.peak_t[r as usize])).collect();
        let peak_nulls = rows.iter().any(|&r| self.peak_t[r as usize] == NO_PEAK).then(|| {
            NullBuffer::from_iter(rows.iter().map(|&r| self.peak_t[r as usize] != NO_PEAK))
        });
        let local_peaks = ListArray::try_new(
            Arc::new(Field::new_list_field(DataType::Int64, false)),
            OffsetBuffer::new(peak_offsets.into()),
            Arc::new(Int64Array::from(peak_values)),
            None,
        )?;
        RecordBatch::try_new(
            write_schema(),
            vec![
                dictionary(&object_ids, objects)?,
                dictionary(&class_ids, &names.class)?,
                dictionary(&pair_ids, &names.a)?,
                dictionary(&pair_ids, &names.b)?,
                Arc::new(Int64Array::new(peak_t.into(), peak_nulls)),
                numbers(&self.peak_value),
                numbers(&self.mean),
                numbers(&self.std),
                Arc::new(local_peaks),
            ],
        )
    }
}

/// A sorted buffer's row groups: ranges of `order` of at most `max` rows, each ending where a
/// pair's rows end when one does within it (`pair` is each row's pair, `order` the rows sorted
/// by pair first), so that a pair's rows are in one row group of the run, not two, unless
/// they are more than a row group holds. A `--pair` query then opens one row group a run.
fn pair_aligned_row_groups(order: &[u32], pair: &[u32], max: usize) -> Vec<std::ops::Range<usize>> {
    let max = max.max(1);
    let pair_at = |i: usize| pair[order[i] as usize];
    let mut groups = Vec::with_capacity(order.len().div_ceil(max) + 1);
    let mut start = 0;
    while start < order.len() {
        let mut end = (start + max).min(order.len());
        if end < order.len() {
            // Back to the start of the pair that row `end` belongs to, if it starts after
            // `start`; a pair longer than a row group is cut where the row group fills.
            let mut cut = end;
            while cut > start && pair_at(cut - 1) == pair_at(end) {
                cut -= 1;
            }
            if cut > start {
                end = cut;
            }
        }
        groups.push(start..end);
        start = end;
    }
    groups
}

/// The schema of the batches the encoding thread hands the file's writer:
/// [`summaries_file_schema`] with its text columns as `Dictionary<UInt32, Utf8>` (see
/// [`Buffer::batch`]). The file's own schema, which readers see, stays plain strings.
fn write_schema() -> SchemaRef {
    let fields: Vec<Field> = summaries_file_schema()
        .fields()
        .iter()
        .map(|f| match f.data_type() {
            DataType::Utf8 => f.as_ref().clone().with_data_type(DataType::Dictionary(
                Box::new(DataType::UInt32),
                Box::new(DataType::Utf8),
            )),
            _ => f.as_ref().clone(),
        })
        .collect();
    Arc::new(Schema::new(fields))
}

/// The file's writer properties: no compression (see below), statistics per row group and per
/// page (the column index) for the columns queries prune by and for no other, the offset index
/// (so a reader can skip pages), the sort order of every row group recorded in the footer,
/// `object_id`, `class`, `a`, `b`, `peak_t` and `local_peaks` dictionary-encoded, the float
/// columns plain.
fn final_properties(layout: &SummaryLayout) -> WriterProperties {
    let sorting = SORT_KEY
        .iter()
        .map(|&c| SortingColumn { column_idx: c as i32, descending: false, nulls_first: false })
        .collect();
    // Uncompressed (since issue #17): zstd saved 3.6–6.1 % of the floats, which are nearly
    // random in their low bytes (7.6 MB of 158 MB on the 100 000-object panel), for most of the
    // writer's compression time; and a query, which reads its few rows of a page from every
    // sorted run, decompressed whole pages of every column it decoded (the pages of a pair's
    // rows peaking at one t are in every run). The other columns are dictionary indices,
    // which zstd shrinks little (docs/trends.md, "Sizes").
    let mut builder = WriterProperties::builder()
        .set_compression(Compression::UNCOMPRESSED)
        .set_statistics_enabled(EnabledStatistics::Page)
        .set_max_row_group_row_count(Some(layout.row_group_rows.max(1)))
        .set_data_page_row_count_limit(layout.page_rows.max(1))
        .set_write_batch_size(layout.page_rows.clamp(1, 1024))
        .set_sorting_columns(Some(sorting))
        .set_key_value_metadata(Some(vec![
            KeyValue::new("dfr.table".into(), "object_summaries".to_string()),
            KeyValue::new(
                "dfr.sort".into(),
                "a, b, peak_t (nulls last), class, object_id, within each row group".to_string(),
            ),
        ]));
    // Finer pages for the column `--peak-at` prunes by: within a buffer's sorted rows, a pair's
    // trends peaking at one t are a run of only about buffer_rows / (pairs × T) rows (880 for
    // 12 sensors and T = 10), shorter than the other columns' pages. Its pages are small (a
    // few hundred bytes: small integers in runs), so finer ones cost little to read; but every
    // page is an entry of the page index and of the footer's checksums, read by every query:
    // 1 024 rows answered the benchmark's queries as fast as 512 or faster, and opened the file
    // in 3.2 ms instead of 4.2 (docs/trends.md).
    builder = builder.set_column_data_page_row_count_limit(
        ColumnPath::from("peak_t"),
        layout.peak_page_rows.max(1),
    );
    // `object_id` keeps the dictionary encoding: a row group holds a buffer's objects (about
    // 7 900) once per pair in it (about 16), so its indices (13 bits a row, uncompressed) are
    // smaller than the plain ids with zstd were, and the writer interns each id once per row
    // group (the batch's ids are a dictionary array). The floats are nearly all distinct.
    for column in ["peak_value", "mean", "std"] {
        builder = builder.set_column_dictionary_enabled(ColumnPath::from(column), false);
    }
    // Statistics (per row group, and per page: the column index, held in memory until the
    // footer is written) only for the columns queries prune by: the others' were never read,
    // and cost the writer a comparison a value (of a string, for `object_id`).
    for column in ["object_id", "peak_value", "mean", "std", "local_peaks"] {
        let path = if column == "local_peaks" {
            ColumnPath::new(vec![column.into(), "list".into(), "item".into()])
        } else {
            ColumnPath::from(column)
        };
        builder = builder.set_column_statistics_enabled(path, EnabledStatistics::None);
    }
    builder.build()
}

/// What the writer hands its encoding thread.
#[derive(Debug)]
enum Job {
    /// A full buffer, with the names its ids stand for.
    Rows(Box<Buffer>, Arc<NameSnapshot>),
    /// Every row was handed over: close the file and put it in place.
    Finish,
}

/// What the encoding thread wrote: row groups and the file's digest (`None`: told nothing
/// more comes before [`Job::Finish`], so nothing was kept).
type Encoded = Option<(usize, crate::FileDigest)>;

/// The encoding thread: sorts each buffer and writes it as row groups of the final file, under
/// a temporary name renamed into place at [`Job::Finish`]. Emptied buffers go back through
/// `spare`, so that the writer refills them rather than allocating.
fn encode(
    path: &Path,
    layout: SummaryLayout,
    jobs: Receiver<Job>,
    spare: SyncSender<Buffer>,
) -> Result<Encoded, StoreError> {
    let io = |source| StoreError::Io { path: path.to_path_buf(), source };
    let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
    let temp = dfr_core::atomic::AtomicFile::create(path).map_err(io)?;
    let file = temp.file().try_clone().map_err(io)?;
    // The kernel's copy of the file's bytes, and their digest, run on a thread of their own.
    let file = FileWriterThread::spawn("summaries-write", Hashed::new(file)).map_err(io)?;
    let mut writer =
        ParallelParquetWriter::try_new(file, summaries_file_schema(), final_properties(&layout))
            .map_err(parquet_err)?;
    let mut columns: Option<(Arc<NameSnapshot>, NameColumns)> = None;
    let mut runs: Vec<usize> = Vec::new();
    let mut pair_ranges: Vec<[String; 4]> = Vec::new();
    for job in jobs {
        let (mut buffer, names) = match job {
            Job::Rows(buffer, names) => (buffer, names),
            Job::Finish => {
                let runs: Vec<String> = runs.iter().map(usize::to_string).collect();
                writer.append_key_value_metadata(KeyValue::new(RUNS_KEY.into(), runs.join(",")));
                let ranges = serde_json::to_string(&pair_ranges).map_err(|e| io(e.into()))?;
                writer.append_key_value_metadata(KeyValue::new(PAIR_RANGES_KEY.into(), ranges));
                let (file, groups) = writer.into_inner().map_err(parquet_err)?;
                let (_, digest) = file.finish().map_err(io)?.finish();
                temp.commit().map_err(io)?;
                return Ok(Some((groups.len(), digest)));
            }
        };
        if !columns.as_ref().is_some_and(|(known, _)| Arc::ptr_eq(known, &names)) {
            columns = Some((Arc::clone(&names), NameColumns::of(&names)));
        }
        let Some((snapshot, named)) = columns.as_ref() else { continue };
        let order = buffer.order(named);
        let groups = pair_aligned_row_groups(&order, &buffer.pair, layout.row_group_rows);
        runs.push(groups.len());
        let objects = buffer.object_values().map_err(|e| arrow_error(path, e))?;
        let pair_of = |i: usize| &snapshot.pairs[buffer.pair[order[i] as usize] as usize];
        for group in groups {
            let ((first_a, first_b), (last_a, last_b)) =
                (pair_of(group.start), pair_of(group.end - 1));
            pair_ranges.push([first_a.clone(), first_b.clone(), last_a.clone(), last_b.clone()]);
            let rows = &order[group];
            let batch = buffer.batch(rows, named, &objects).map_err(|e| arrow_error(path, e))?;
            writer.write(&batch).map_err(parquet_err)?;
            writer.flush_row_group().map_err(parquet_err)?;
        }
        buffer.clear();
        let _ = spare.try_send(*buffer);
    }
    // Dropped unfinished: the temporary file goes with `temp`.
    Ok(None)
}

/// Writes object-level summaries to `summaries.parquet`, each buffer sorted into row groups,
/// with bounded memory (see the module's documentation). The sorting and encoding run on a
/// thread of the writer's own, so that [`push`](Self::push) costs the caller little more than
/// copying the summary. Dropped without [`finish`](Self::finish), it leaves nothing behind.
#[derive(Debug)]
pub struct SummaryWriter {
    path: PathBuf,
    layout: SummaryLayout,
    names: Names,
    snapshot: Arc<NameSnapshot>,
    buffer: Buffer,
    rows: u64,
    buffers: usize,
    jobs: Option<SyncSender<Job>>,
    spare: Receiver<Buffer>,
    encoder: Option<JoinHandle<Result<Encoded, StoreError>>>,
}

impl SummaryWriter {
    /// A writer of `path` with the default layout.
    pub fn create(path: &Path) -> Result<Self, StoreError> {
        Self::with_layout(path, SummaryLayout::default())
    }

    /// A writer of `path` with `layout` (benchmarks and tests choose their own sizes).
    pub fn with_layout(path: &Path, layout: SummaryLayout) -> Result<Self, StoreError> {
        let layout = SummaryLayout {
            buffer_rows: layout.buffer_rows.clamp(1, u32::MAX as usize / 2),
            row_group_rows: layout.row_group_rows.max(1),
            page_rows: layout.page_rows.max(1),
            peak_page_rows: layout.peak_page_rows.max(1),
        };
        // No queue: a full buffer waits for the thread to finish the one before, so that two
        // buffers live at once.
        let (jobs, received) = sync_channel::<Job>(0);
        let (to_spare, spare) = sync_channel::<Buffer>(1);
        let target = path.to_path_buf();
        let io = |source| StoreError::Io { path: path.to_path_buf(), source };
        let encoder = std::thread::Builder::new()
            .name("summaries-encode".into())
            .spawn(move || encode(&target, layout, received, to_spare))
            .map_err(io)?;
        Ok(SummaryWriter {
            path: path.to_path_buf(),
            layout,
            names: Names::default(),
            snapshot: Arc::new(NameSnapshot::default()),
            buffer: Buffer::with_capacity(layout.buffer_rows.min(MAX_RESERVED_ROWS)),
            rows: 0,
            buffers: 0,
            jobs: Some(jobs),
            spare,
            encoder: Some(encoder),
        })
    }

    /// Adds one (object, pair) summary; a full buffer goes to the encoding thread.
    pub fn push(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), StoreError> {
        let pair = self.names.pairs.of(trend.a, trend.b) as u32;
        let class = self.names.classes.of(trend.class) as u32;
        self.buffer.push(trend, pair, class);
        self.rows += 1;
        if self.buffer.len() >= self.layout.buffer_rows {
            self.hand_over()?;
        }
        Ok(())
    }

    /// Sends the buffer to the encoding thread (waiting while it encodes the one before), and
    /// takes an emptied one back to fill.
    fn hand_over(&mut self) -> Result<(), StoreError> {
        if self.snapshot.pairs.len() != self.names.pairs.len()
            || self.snapshot.classes.len() != self.names.classes.names().len()
        {
            self.snapshot = Arc::new(NameSnapshot::of(&self.names));
        }
        let full = std::mem::take(&mut self.buffer);
        self.send(Job::Rows(Box::new(full), Arc::clone(&self.snapshot)))?;
        self.buffers += 1;
        self.buffer = match self.spare.try_recv() {
            Ok(buffer) => buffer,
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => {
                Buffer::with_capacity(self.layout.buffer_rows.min(MAX_RESERVED_ROWS))
            }
        };
        Ok(())
    }

    /// Sends `job`; if the encoding thread has stopped, its error.
    fn send(&mut self, job: Job) -> Result<(), StoreError> {
        if self.jobs.as_ref().is_some_and(|jobs| jobs.send(job).is_ok()) {
            return Ok(());
        }
        Err(self.join().err().unwrap_or_else(|| self.stopped()))
    }

    /// The encoding thread's outcome (once).
    fn join(&mut self) -> Result<Encoded, StoreError> {
        self.jobs = None;
        match self.encoder.take() {
            None => Ok(None),
            Some(handle) => handle.join().unwrap_or_else(|_| Err(self.stopped())),
        }
    }

    fn stopped(&self) -> StoreError {
        StoreError::Io {
            path: self.path.clone(),
            source: std::io::Error::other("the summaries' encoding thread stopped"),
        }
    }

    /// Writes the last buffer and puts the file in place.
    pub fn finish(mut self) -> Result<WrittenSummaries, StoreError> {
        if self.buffer.len() > 0 {
            self.hand_over()?;
        }
        self.send(Job::Finish)?;
        let (row_groups, digest) = self.join()?.ok_or_else(|| self.stopped())?;
        Ok(WrittenSummaries { digest, rows: self.rows, buffers: self.buffers, row_groups })
    }
}

impl Drop for SummaryWriter {
    /// Unfinished, the encoding thread is told nothing more comes and drops the temporary
    /// file; it is waited for, so that no thread outlives the writer.
    fn drop(&mut self) {
        let _ = self.join();
    }
}

impl ObjectTrendSink for SummaryWriter {
    type Error = StoreError;

    fn accept(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), StoreError> {
        self.push(trend)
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

/// An object-level query's rows and how much it read. The rows stay columnar (record batches,
/// about 60 bytes a row) until a caller asks for them one by one: a query matching a million
/// trends then costs no million allocations.
#[derive(Debug, Clone)]
pub struct ObjectQuery {
    batches: Vec<RecordBatch>,
    /// What was read.
    pub scan: ScanStats,
}

impl ObjectQuery {
    /// The matching rows as record batches: the columns of [`summaries_schema`] (`max_abs`
    /// derived from `peak_value` for files that do not store it), with `a`, `b` and `class`
    /// dictionary-encoded (`Dictionary<Int32, Utf8>`) as read, and `local_peaks` absent in files
    /// written before it was stored. In sort-key order (pair, peak t, class, object), or
    /// strongest |peak value| first with `--top` (ties in sort-key order).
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

/// The row groups whose statistics may match `q`, each with the pages of it the page index
/// keeps (a selection over the row group's rows; `None` when every row of it is kept).
fn prune(
    metadata: &ParquetMetaData,
    schema: &Schema,
    q: &TrendQuery,
) -> Result<Vec<(usize, Option<RowSelection>)>, ParquetError> {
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
    if let (Some((x, y)), Some(ranges)) = (&q.pair, pair_ranges_of(metadata)) {
        // Either way round, the pair must be within the row group's range of pairs and its
        // names within `a`'s and `b`'s: the range alone would keep (y, x) wherever it falls
        // between the first and the last pair in name order, though never stored.
        let statistics = |column: &str| -> Result<Option<(ArrayRef, ArrayRef)>, ParquetError> {
            if schema.column_with_name(column).is_none() {
                return Ok(None);
            }
            let converter = StatisticsConverter::try_new(column, schema, parquet_schema)?;
            Ok(Some((
                converter.row_group_mins(groups.iter())?,
                converter.row_group_maxes(groups.iter())?,
            )))
        };
        let (a, b) = (statistics("a")?, statistics("b")?);
        let within = |side: &Option<(ArrayRef, ArrayRef)>, name: &str, g: usize| {
            side.as_ref().is_none_or(|(lo, hi)| {
                may_hold(&Wanted::Text(vec![name.to_string()]), lo, hi, g, false)
            })
        };
        let may_be = |g: usize, first: &str, second: &str| {
            pair_in_range(&ranges[g], first, second)
                && within(&a, first, g)
                && within(&b, second, g)
        };
        keep.retain(|&g| may_be(g, x, y) || may_be(g, y, x));
    }
    let Some(page_index) = metadata.page_index().filter(|_| !conditions.is_empty()) else {
        return Ok(keep.into_iter().map(|g| (g, None)).collect());
    };
    let mut kept = Vec::with_capacity(keep.len());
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
            continue;
        }
        let narrowed = selection.row_count() < rows;
        kept.push((g, narrowed.then_some(selection)));
    }
    Ok(kept)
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

/// The column a row's strength for `--top` is read from: `max_abs` where a file stores it, else
/// `peak_value` (whose magnitude it is).
fn strength_column(schema: &Schema) -> &'static str {
    if schema.column_with_name("max_abs").is_some() { "max_abs" } else { "peak_value" }
}

/// A row's strength for `--top`: |peak value| (= max |dFr|) from [`strength_column`]; a trend
/// without values is weakest.
fn strength(values: &Float64Array, r: usize) -> f64 {
    if values.is_null(r) { f64::NEG_INFINITY } else { values.value(r).abs() }
}

/// The K strongest strengths seen so far, shared by the `--top K` pre-filters of the row
/// groups being read.
type Strongest = Arc<Mutex<BinaryHeap<Reverse<OrderedF64>>>>;

/// A `--top K` pre-filter evaluated while decoding: it passes a row only if the row is at least
/// as strong as the K-th strongest row seen so far (in any row group), so the other columns are
/// decoded for few rows. Every row of the true top K passes (K stronger rows would have to
/// precede it for it not to); the exact top K is then kept by the reader's bounded heap.
fn top_k_prefilter(
    k: usize,
    column_name: &'static str,
    strongest: Strongest,
) -> impl FnMut(RecordBatch) -> Result<BooleanArray, ArrowError> {
    move |batch: RecordBatch| {
        let values = column(&batch, column_name)?.as_primitive::<Float64Type>().clone();
        let mut strongest = strongest.lock().map_err(|_| {
            ArrowError::ComputeError("a --top pre-filter failed in another thread".into())
        })?;
        Ok((0..batch.num_rows())
            .map(|r| {
                let s = OrderedF64(strength(&values, r));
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

/// A row's place in the sort key (a, b, peak_t nulls last, class, object_id).
fn key_order(x: &ObjectTrendRow, y: &ObjectTrendRow) -> Ordering {
    let peak = |r: &ObjectTrendRow| (r.peak_t.is_none(), r.peak_t.unwrap_or(0));
    (x.a.as_str(), x.b.as_str(), peak(x), x.class.as_str(), x.object_id.as_str()).cmp(&(
        y.a.as_str(),
        y.b.as_str(),
        peak(y),
        y.class.as_str(),
        y.object_id.as_str(),
    ))
}

/// A row held by the `--top` heap: ordered so that the heap's greatest is the row to drop
/// (weaker, or as strong but later in the sort key's order, as a globally sorted file read in
/// order would rank it).
#[derive(Debug)]
struct Ranked {
    strength: OrderedF64,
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
        other.strength.cmp(&self.strength).then_with(|| key_order(&self.row, &other.row))
    }
}

/// A checked file shared by the readers of several row groups.
#[derive(Debug, Clone)]
struct SharedFile(Arc<CheckedFile>);

impl Length for SharedFile {
    fn len(&self) -> u64 {
        self.0.len()
    }
}

impl ChunkReader for SharedFile {
    type T = <CheckedFile as ChunkReader>::T;

    fn get_read(&self, start: u64) -> parquet::errors::Result<Self::T> {
        self.0.get_read(start)
    }

    fn get_bytes(&self, start: u64, length: usize) -> parquet::errors::Result<Bytes> {
        self.0.get_bytes(start, length)
    }
}

/// Reads the object-level summaries matching `q`, opening only the row groups and pages whose
/// statistics can match (each row group a sorted run), and merges them into the sort
/// key's order; with `top`, keeps the K strongest (|peak value|, ties in the key's order) in a
/// bounded heap. Also says how much it read.
pub fn query_object_summaries(path: &Path, q: &TrendQuery) -> Result<ObjectQuery, StoreError> {
    let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
    let options = ArrowReaderOptions::new().with_page_index_policy(PageIndexPolicy::Optional);
    let (file, metadata) = open_checked(path, options.clone())?;
    let file = SharedFile(Arc::new(file));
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
    let groups = prune(&parquet_meta, &schema, q).map_err(parquet_err)?;
    scan.rows_selected = groups
        .iter()
        .map(|(g, s)| match s {
            Some(s) => s.row_count() as u64,
            None => parquet_meta.row_group(*g).num_rows().max(0) as u64,
        })
        .sum();
    scan.row_groups_read = groups.iter().map(|(g, _)| *g).collect();
    if groups.is_empty() {
        return Ok(ObjectQuery { batches: Vec::new(), scan });
    }
    let parquet_schema = parquet_meta.file_metadata().schema_descr();
    let filter_columns: Vec<&str> = conditions(q).iter().map(|(c, _)| *c).collect();
    let strength_of = strength_column(&schema);
    let strongest: Strongest = Arc::new(Mutex::new(BinaryHeap::new()));
    // One reader per sorted run (a buffer's row groups), so that its rows come out sorted.
    let run_of = runs_of(&parquet_meta);
    let mut by_run: Vec<(Vec<usize>, Option<RowSelection>)> = Vec::new();
    let mut last_run = None;
    for (g, _) in &groups {
        let run = run_of.get(*g).copied().unwrap_or(*g);
        if last_run != Some(run) {
            by_run.push((Vec::new(), None));
            last_run = Some(run);
        }
        if let Some((kept, _)) = by_run.last_mut() {
            kept.push(*g);
        }
    }
    for (kept, selection) in &mut by_run {
        let parts: Vec<Option<&RowSelection>> = kept
            .iter()
            .map(|g| groups.iter().find(|(x, _)| x == g).and_then(|(_, s)| s.as_ref()))
            .collect();
        if parts.iter().any(Option::is_some) {
            let mut selectors: Vec<RowSelector> = Vec::new();
            for (g, part) in kept.iter().zip(parts) {
                match part {
                    Some(s) => selectors.extend(Vec::<RowSelector>::from(s.clone())),
                    None => selectors
                        .push(RowSelector::select(parquet_meta.row_group(*g).num_rows() as usize)),
                }
            }
            *selection = Some(RowSelection::from(selectors));
        }
    }
    let read_group = |file: &SharedFile, (g, selection): &(Vec<usize>, Option<RowSelection>)| {
        let mut predicates: Vec<Box<dyn ArrowPredicate>> = Vec::new();
        if !filter_columns.is_empty() {
            let projection =
                ProjectionMask::columns(parquet_schema, filter_columns.iter().copied());
            let q = q.clone();
            predicates.push(Box::new(ArrowPredicateFn::new(projection, move |b| matches(&q, &b))));
        }
        if let Some(k) = q.top {
            let projection = ProjectionMask::columns(parquet_schema, [strength_of]);
            let prefilter = top_k_prefilter(k, strength_of, Arc::clone(&strongest));
            predicates.push(Box::new(ArrowPredicateFn::new(projection, prefilter)));
        }
        let mut builder =
            ParquetRecordBatchReaderBuilder::new_with_metadata(file.clone(), metadata.clone())
                .with_batch_size(QUERY_BATCH_ROWS)
                .with_row_groups(g.clone());
        if let Some(selection) = selection {
            builder = builder.with_row_selection(selection.clone());
        }
        if !predicates.is_empty() {
            builder = builder.with_row_filter(RowFilter::new(predicates));
        }
        let reader = builder.build().map_err(parquet_err)?;
        reader
            .map(|b| {
                let b = b.map_err(|e| arrow_error(path, e))?;
                Columns::of(&b).map_err(|e| arrow_error(path, e))?;
                Ok(b)
            })
            .collect::<Result<Vec<RecordBatch>, StoreError>>()
    };
    let read_all = |file: &SharedFile, runs: &[(Vec<usize>, Option<RowSelection>)]| {
        runs.iter().map(|run| read_group(file, run)).collect::<Result<Vec<_>, StoreError>>()
    };
    // Several runs are read on two threads, each with a file handle of its own (threads sharing
    // one handle would race on its position), the first half here and the second beside it.
    let runs: Vec<Vec<RecordBatch>> = if by_run.len() < 2 {
        read_all(&file, &by_run)?
    } else {
        let io = |source| StoreError::Io { path: path.to_path_buf(), source };
        let second = SharedFile(Arc::new(file.0.reopen().map_err(io)?));
        let (first, rest) = by_run.split_at(by_run.len().div_ceil(2));
        std::thread::scope(|scope| {
            let other = std::thread::Builder::new()
                .name("summaries-read".into())
                .spawn_scoped(scope, || read_all(&second, rest))
                .map_err(io)?;
            let mut runs = read_all(&file, first)?;
            let stopped = || io(std::io::Error::other("a summaries reading thread stopped"));
            runs.extend(other.join().map_err(|_| stopped())??);
            Ok::<_, StoreError>(runs)
        })?
    };
    scan.rows_matched = runs.iter().flatten().map(|b| b.num_rows() as u64).sum();

    let batches = match q.top {
        Some(k) => {
            let mut top: BinaryHeap<Ranked> = BinaryHeap::with_capacity(k + 1);
            for batch in runs.iter().flatten() {
                let columns = Columns::of(batch).map_err(|e| arrow_error(path, e))?;
                let values = column(batch, strength_of)
                    .ok()
                    .and_then(|c| c.as_primitive_opt::<Float64Type>())
                    .ok_or_else(|| {
                        arrow_error(path, ArrowError::SchemaError(strength_of.into()))
                    })?;
                for r in 0..batch.num_rows() {
                    let strength = OrderedF64(strength(values, r));
                    if top.len() == k && top.peek().is_some_and(|worst| strength < worst.strength) {
                        continue;
                    }
                    top.push(Ranked { strength, row: columns.row(r) });
                    if top.len() > k {
                        top.pop();
                    }
                }
            }
            let rows: Vec<ObjectTrendRow> =
                top.into_sorted_vec().into_iter().map(|r| r.row).collect();
            vec![rows_to_batch(&rows).map_err(|e| arrow_error(path, e))?]
        }
        None => merge_runs(runs)
            .and_then(|merged| merged.iter().map(with_max_abs).collect())
            .map_err(|e| arrow_error(path, e))?,
    };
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

/// `batch` with a `max_abs` column (|peak_value|) after `mean`, if it has none: the columns of
/// [`summaries_schema`] whichever layout the file has.
fn with_max_abs(batch: &RecordBatch) -> Result<RecordBatch, ArrowError> {
    let schema = batch.schema();
    if schema.column_with_name("max_abs").is_some() {
        return Ok(batch.clone());
    }
    let peak = column(batch, "peak_value")?
        .as_primitive_opt::<Float64Type>()
        .ok_or_else(|| ArrowError::SchemaError("summaries: 'peak_value' is not Float64".into()))?;
    let max_abs: Float64Array = arrow::compute::kernels::arity::unary(peak, f64::abs);
    let at = schema.index_of("mean").map_or(schema.fields().len(), |i| i + 1);
    let mut fields: Vec<Arc<Field>> = schema.fields().iter().cloned().collect();
    let mut columns = batch.columns().to_vec();
    fields.insert(at, Arc::new(Field::new("max_abs", DataType::Float64, true)));
    columns.insert(at, Arc::new(max_abs));
    RecordBatch::try_new(
        Arc::new(Schema::new_with_metadata(fields, schema.metadata().clone())),
        columns,
    )
}

/// The ranks of the text values of one column across every batch of a query, in string order,
/// and those values, as the one dictionary the merged batches share.
#[derive(Debug)]
struct TextRanks {
    ranks: HashMap<String, u32>,
    values: ArrayRef,
}

impl TextRanks {
    fn of<'b>(texts: impl Iterator<Item = Text<'b>>) -> Self {
        let mut values: Vec<&str> = Vec::new();
        for text in texts {
            match text {
                Text::Plain(strings) | Text::Dictionary(_, strings) => {
                    values.extend((0..strings.len()).map(|i| strings.value(i)));
                }
            }
        }
        values.sort_unstable();
        values.dedup();
        TextRanks {
            ranks: values.iter().enumerate().map(|(i, v)| (v.to_string(), i as u32)).collect(),
            values: Arc::new(values.into_iter().map(Some).collect::<StringArray>()),
        }
    }

    /// The rank of every row of `text`.
    fn of_rows(&self, text: Text<'_>, rows: usize) -> Vec<u32> {
        let rank = |v: &str| self.ranks.get(v).copied().unwrap_or(0);
        match text {
            Text::Plain(values) => (0..rows).map(|r| rank(values.value(r))).collect(),
            Text::Dictionary(keys, values) => {
                let ranks: Vec<u32> = (0..values.len()).map(|i| rank(values.value(i))).collect();
                (0..rows)
                    .map(|r| ranks.get(keys.value(r).max(0) as usize).copied().unwrap_or(0))
                    .collect()
            }
        }
    }

    /// `ranks` (of a dictionary-encoded column's rows) as a column with the shared dictionary,
    /// so that concatenating the merged pieces does not merge dictionaries.
    fn recode(&self, ranks: &[u32]) -> Result<ArrayRef, ArrowError> {
        let keys: arrow::array::Int32Array =
            ranks.iter().map(|&r| r as i32).collect::<Vec<_>>().into();
        Ok(Arc::new(arrow::array::DictionaryArray::<Int32Type>::try_new(
            keys,
            Arc::clone(&self.values),
        )?))
    }
}

/// One sorted run's matching rows in a merge: each row's key without the object id, its object
/// id, and where it is, as (batch among the merge's batches, row within it).
#[derive(Debug)]
struct Run<'b> {
    prefixes: Vec<u128>,
    ids: Vec<&'b str>,
    places: Vec<(usize, usize)>,
}

impl Run<'_> {
    /// Where the rows with the key prefix of row `at` end.
    fn segment_end(&self, at: usize) -> usize {
        let p = self.prefixes[at];
        (at + self.prefixes[at..].partition_point(|&x| x == p)).max(at + 1)
    }
}

/// The rows of several sorted runs in the order of the sort key, as batches of up to
/// [`QUERY_BATCH_ROWS`] rows. Rows are compared by integer keys — the ranks of `a`, `b` and
/// `class` among the query's values and `peak_t` — and, only where several runs hold rows with
/// the same key, by object id (ties by run): runs whose rows of that key follow one another in
/// id order (ids that arrived ascending, each buffer after the one before) are taken whole,
/// others merged row by row with a heap. The merged order is a list of (batch, row) places,
/// gathered into the result with one `interleave` per output batch: a piece of one row costs
/// no more than a row of a long piece.
fn merge_runs(runs: Vec<Vec<RecordBatch>>) -> Result<Vec<RecordBatch>, ArrowError> {
    let runs: Vec<Vec<RecordBatch>> = runs
        .into_iter()
        .map(|r| r.into_iter().filter(|b| b.num_rows() > 0).collect::<Vec<_>>())
        .filter(|r| !r.is_empty())
        .collect();
    if runs.len() <= 1 {
        return Ok(runs.into_iter().flatten().collect());
    }
    let all: Vec<&RecordBatch> = runs.iter().flatten().collect();
    let columns: Vec<Columns<'_>> = all.iter().map(|b| Columns::of(b)).collect::<Result<_, _>>()?;
    let ranks_a = TextRanks::of(columns.iter().map(|c| c.a));
    let ranks_b = TextRanks::of(columns.iter().map(|c| c.b));
    let ranks_class = TextRanks::of(columns.iter().map(|c| c.class));
    drop(columns);
    // Each row's key prefix, and the batch with `a`, `b` and `class` over shared dictionaries
    // (so that interleaving them gathers keys, not strings) and `object_id` as plain strings.
    let keyed = |batch: &RecordBatch| -> Result<(Vec<u128>, RecordBatch, ArrayRef), ArrowError> {
        let c = Columns::of(batch)?;
        let n = batch.num_rows();
        let (a, b) = (ranks_a.of_rows(c.a, n), ranks_b.of_rows(c.b, n));
        let class = ranks_class.of_rows(c.class, n);
        let prefixes = (0..n)
            .map(|r| {
                let peak = if c.peak_t.is_null(r) {
                    u32::MAX
                } else {
                    c.peak_t.value(r).clamp(0, i64::from(u32::MAX - 1)) as u32
                };
                (u128::from(a[r]) << 96)
                    | (u128::from(b[r]) << 64)
                    | (u128::from(peak) << 32)
                    | u128::from(class[r])
            })
            .collect();
        let schema = batch.schema();
        let mut columns = batch.columns().to_vec();
        for (name, ranks, of) in
            [("a", &a, &ranks_a), ("b", &b, &ranks_b), ("class", &class, &ranks_class)]
        {
            let Ok(i) = schema.index_of(name) else { continue };
            if matches!(schema.field(i).data_type(), DataType::Dictionary(_, _)) {
                columns[i] = of.recode(ranks)?;
            }
        }
        let ids = arrow::compute::cast(column(batch, "object_id")?, &DataType::Utf8)?;
        Ok((prefixes, RecordBatch::try_new(schema, columns)?, ids))
    };
    let mut batches: Vec<RecordBatch> = Vec::with_capacity(all.len());
    let mut ids: Vec<ArrayRef> = Vec::with_capacity(all.len());
    let mut run_prefixes: Vec<Vec<u128>> = Vec::with_capacity(runs.len());
    let mut run_batches: Vec<std::ops::Range<usize>> = Vec::with_capacity(runs.len());
    for run in &runs {
        let first = batches.len();
        let mut prefixes = Vec::new();
        for batch in run {
            let (keys, batch, id) = keyed(batch)?;
            prefixes.extend(keys);
            batches.push(batch);
            ids.push(id);
        }
        run_prefixes.push(prefixes);
        run_batches.push(first..batches.len());
    }
    drop(all);
    let mut merging: Vec<Run<'_>> = Vec::with_capacity(runs.len());
    for (prefixes, range) in run_prefixes.into_iter().zip(run_batches) {
        let mut run_ids = Vec::with_capacity(prefixes.len());
        let mut places = Vec::with_capacity(prefixes.len());
        for b in range {
            let id = ids[b].as_string::<i32>();
            run_ids.extend((0..id.len()).map(|i| id.value(i)));
            places.extend((0..id.len()).map(|i| (b, i)));
        }
        merging.push(Run { prefixes, ids: run_ids, places });
    }
    let total: usize = merging.iter().map(|r| r.places.len()).sum();
    let mut order: Vec<(usize, usize)> = Vec::with_capacity(total);
    let mut at = vec![0usize; merging.len()];
    let mut segments: Vec<(usize, usize, usize)> = Vec::with_capacity(merging.len());
    loop {
        let least = (0..merging.len())
            .filter(|&k| at[k] < merging[k].prefixes.len())
            .map(|k| merging[k].prefixes[at[k]])
            .min();
        let Some(least) = least else { break };
        segments.clear();
        segments.extend(
            (0..merging.len())
                .filter(|&k| {
                    at[k] < merging[k].prefixes.len() && merging[k].prefixes[at[k]] == least
                })
                .map(|k| (k, at[k], merging[k].segment_end(at[k]))),
        );
        let in_id_order = |segments: &[(usize, usize, usize)]| {
            segments.windows(2).all(|w| {
                let ((x, _, x_end), (y, y_start, _)) = (w[0], w[1]);
                merging[x].ids[x_end - 1] < merging[y].ids[y_start]
            })
        };
        let ordered = segments.len() == 1 || in_id_order(&segments) || {
            segments.sort_by(|x, y| merging[x.0].ids[x.1].cmp(merging[y.0].ids[y.1]));
            in_id_order(&segments)
        };
        if ordered {
            for &(run, start, end) in &segments {
                order.extend_from_slice(&merging[run].places[start..end]);
            }
        } else {
            // Interleaved ids: merge these segments row by row, by (object id, run).
            let mut heads: BinaryHeap<Reverse<(&str, usize, usize, usize)>> = segments
                .iter()
                .map(|&(run, start, end)| Reverse((merging[run].ids[start], run, start, end)))
                .collect();
            while let Some(Reverse((_, run, row, end))) = heads.pop() {
                order.push(merging[run].places[row]);
                if row + 1 < end {
                    heads.push(Reverse((merging[run].ids[row + 1], run, row + 1, end)));
                }
            }
        }
        for &(run, _, end) in &segments {
            at[run] = end;
        }
    }
    let refs: Vec<&RecordBatch> = batches.iter().collect();
    order
        .chunks(QUERY_BATCH_ROWS)
        .map(|chunk| arrow::compute::interleave_record_batch(&refs, chunk))
        .collect()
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
    /// Absent in files written since issue #17: |peak_value|.
    max_abs: Option<&'b Float64Array>,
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
            max_abs: match column(batch, "max_abs") {
                Ok(_) => Some(float("max_abs")?),
                Err(_) => None,
            },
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
        let peak_value = opt(self.peak_value);
        ObjectTrendRow {
            object_id: self.object_id.value(r).to_string(),
            class: self.class.value(r).to_string(),
            a: self.a.value(r).to_string(),
            b: self.b.value(r).to_string(),
            peak_t: (!self.peak_t.is_null(r)).then(|| self.peak_t.value(r)),
            peak_value,
            mean: opt(self.mean),
            max_abs: self.max_abs.map_or(peak_value.map(f64::abs), opt),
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

/// An Arrow error while writing or reading `path`, as a store error naming the file.
fn arrow_error(path: &Path, e: ArrowError) -> StoreError {
    StoreError::Io { path: path.to_path_buf(), source: std::io::Error::other(e.to_string()) }
}

#[cfg(test)]
mod tests {
    use dfr_core::trends::TrendSummary;
    use parquet::basic::ZstdLevel;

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

    /// `trends(objects)` with the objects in a scrambled order (each object's rows together).
    fn scrambled(objects: usize) -> Vec<ObjectTrend> {
        let all = trends(objects);
        let per_object = all.len() / objects;
        let mut order: Vec<usize> = (0..objects).collect();
        let mut rng = Lcg(11);
        for i in (1..order.len()).rev() {
            order.swap(i, (rng.next() * (i + 1) as f64) as usize);
        }
        order
            .into_iter()
            .flat_map(|o| all[o * per_object..(o + 1) * per_object].iter().cloned())
            .collect()
    }

    /// What a stored row must hold for `t`, comparable exactly.
    type Key = (String, String, String, String, Option<i64>, Option<u64>, Option<u64>, Vec<i64>);

    fn key_of_trend(t: &ObjectTrend) -> Key {
        (
            t.a.clone(),
            t.b.clone(),
            t.class.clone(),
            t.object_id.clone(),
            t.summary.peak_t.map(|p| p as i64),
            t.summary.peak_value.map(f64::to_bits),
            t.summary.max_abs.map(f64::to_bits),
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
            r.max_abs.map(f64::to_bits),
            r.local_peaks.clone(),
        )
    }

    /// The sort key of a row: (a, b, peak_t with nulls last, class, object_id).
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

    fn metadata(path: &Path) -> Arc<ParquetMetaData> {
        ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).expect("open"))
            .expect("parquet")
            .metadata()
            .clone()
    }

    /// Every row group's rows, read in file order.
    fn row_groups(path: &Path) -> Vec<Vec<ObjectTrendRow>> {
        let groups = metadata(path).num_row_groups();
        (0..groups)
            .map(|g| {
                let file = std::fs::File::open(path).expect("open");
                let reader = ParquetRecordBatchReaderBuilder::try_new(file)
                    .expect("parquet")
                    .with_row_groups(vec![g])
                    .build()
                    .expect("reader");
                reader
                    .flat_map(|b| {
                        let b = with_max_abs(&b.expect("batch")).expect("max_abs");
                        let c = Columns::of(&b).expect("columns");
                        (0..b.num_rows()).map(|r| c.row(r)).collect::<Vec<_>>()
                    })
                    .collect()
            })
            .collect()
    }

    const SMALL: SummaryLayout =
        SummaryLayout { buffer_rows: 97, row_group_rows: 64, page_rows: 16, peak_page_rows: 16 };

    #[test]
    fn each_buffer_becomes_sorted_row_groups_and_queries_see_one_sorted_whole() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let input = trends(60);
        let written = write(&path, &input, SMALL);
        assert_eq!(written.rows, input.len() as u64);
        assert_eq!(written.buffers, input.len().div_ceil(97), "a buffer per 97 rows");
        assert_eq!(files_in(dir.path()), ["summaries.parquet"], "no spill file, no temporary");

        // Each buffer of 97 rows (the last one's the rest): row groups of at most 64 rows,
        // each ending where a pair's rows end unless it is full.
        let groups = row_groups(&path);
        assert_eq!(groups.len(), written.row_groups);
        let run_of = runs_of(&metadata(&path));
        assert_eq!(run_of.len(), groups.len());
        let mut run_rows = vec![0; written.buffers];
        for (g, rows) in groups.iter().enumerate() {
            assert!(!rows.is_empty() && rows.len() <= 64, "row group {g}: {} rows", rows.len());
            run_rows[run_of[g]] += rows.len();
            let next = groups.get(g + 1).filter(|_| run_of.get(g + 1) == Some(&run_of[g]));
            if let (Some(next), Some(last)) = (next, rows.last()) {
                let pair = |r: &ObjectTrendRow| (r.a.clone(), r.b.clone());
                assert!(
                    rows.len() == 64 || pair(last) != pair(&next[0]),
                    "row group {g} ends inside a pair without being full"
                );
            }
        }
        let mut want = vec![97; input.len() / 97];
        want.extend(Some(input.len() % 97).filter(|&n| n > 0));
        assert_eq!(run_rows, want);
        for (g, rows) in groups.iter().enumerate() {
            let keys: Vec<_> = rows.iter().map(sort_key).collect();
            assert!(keys.windows(2).all(|w| w[0] < w[1]), "row group {g} is sorted");
        }
        let meta = metadata(&path);
        assert!(meta.row_groups().iter().all(|g| g.sorting_columns().is_some()));
        let schema = meta.file_metadata().schema_descr();
        assert!(
            (0..schema.num_columns()).all(|c| schema.column(c).name() != "max_abs"),
            "max_abs is derived, not stored"
        );

        let rows = read_object_summaries(&path, &TrendQuery::default()).expect("reads");
        assert_eq!(rows.len(), input.len());
        let keys: Vec<_> = rows.iter().map(sort_key).collect();
        assert!(keys.windows(2).all(|w| w[0] < w[1]), "merged by (a, b, peak_t, class, id)");
        let mut got: Vec<Key> = rows.iter().map(key_of_row).collect();
        let mut want: Vec<Key> = input.iter().map(key_of_trend).collect();
        got.sort();
        want.sort();
        assert_eq!(got, want, "the file holds exactly the rows pushed, max_abs = |peak|");
    }

    #[test]
    fn names_first_seen_late_and_objects_out_of_order_still_come_out_sorted() {
        let dir = tempfile::tempdir().expect("tempdir");
        for (case, mut input) in [("reversed", trends(30)), ("scrambled", scrambled(30))] {
            if case == "reversed" {
                input.reverse();
            }
            // The last ones bring a class and a pair that sort before every earlier name,
            // after several buffers were written.
            for t in input.iter_mut().rev().take(40) {
                t.class = "a-late-class".into();
                t.a = "a-late-sensor".into();
            }
            let path = dir.path().join(format!("{case}.parquet"));
            let written = write(&path, &input, SMALL);
            assert!(written.buffers > 2, "{case}: {} buffers", written.buffers);
            for rows in row_groups(&path) {
                let keys: Vec<_> = rows.iter().map(sort_key).collect();
                assert!(keys.windows(2).all(|w| w[0] <= w[1]), "{case}: a row group is sorted");
            }
            let rows = read_object_summaries(&path, &TrendQuery::default()).expect("reads");
            let keys: Vec<_> = rows.iter().map(sort_key).collect();
            assert!(keys.windows(2).all(|w| w[0] <= w[1]), "{case}: sorted");
            assert_eq!(rows[0].a, "a-late-sensor");
            let mut got: Vec<Key> = rows.iter().map(key_of_row).collect();
            let mut want: Vec<Key> = input.iter().map(key_of_trend).collect();
            got.sort();
            want.sort();
            assert_eq!(got, want, "{case}");
        }
    }

    #[test]
    fn one_buffer_or_many_give_the_same_answers_in_the_same_order() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (many, one) = (dir.path().join("x.parquet"), dir.path().join("y.parquet"));
        let input = scrambled(20);
        write(&many, &input, SMALL);
        let written = write(&one, &input, SummaryLayout { buffer_rows: 10_000, ..SMALL });
        assert_eq!(written.buffers, 1);
        let all = TrendQuery::default();
        let x = read_object_summaries(&many, &all).expect("reads");
        let y = read_object_summaries(&one, &all).expect("reads");
        assert_eq!(
            x.iter().map(key_of_row).collect::<Vec<_>>(),
            y.iter().map(key_of_row).collect::<Vec<_>>()
        );
    }

    #[test]
    fn row_groups_end_where_pairs_end_when_they_can() {
        // Pairs of 3, 4, 2 and 6 rows, sorted; row groups of at most 5.
        let pair: Vec<u32> = [0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3, 3, 3, 3, 3].to_vec();
        let order: Vec<u32> = (0..pair.len() as u32).collect();
        assert_eq!(
            pair_aligned_row_groups(&order, &pair, 5),
            vec![0..3, 3..7, 7..9, 9..14, 14..15]
        );
        // Large enough for all: one row group.
        assert_eq!(pair_aligned_row_groups(&order, &pair, 100), vec![0..15]);
        // The order is followed, not the rows' places: reversed rows, reversed pairs.
        let reversed: Vec<u32> = order.iter().rev().copied().collect();
        assert_eq!(pair_aligned_row_groups(&reversed, &pair, 7), vec![0..6, 6..12, 12..15]);
        assert!(pair_aligned_row_groups(&[], &pair, 5).is_empty());
    }

    #[test]
    fn an_empty_writer_writes_an_empty_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let written = write(&path, &[], SMALL);
        assert_eq!((written.rows, written.buffers, written.row_groups), (0, 0, 0));
        assert!(read_object_summaries(&path, &TrendQuery::default()).expect("reads").is_empty());
    }

    #[test]
    fn a_writer_dropped_unfinished_leaves_nothing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let mut writer = SummaryWriter::with_layout(&path, SMALL).expect("writer");
        for t in &trends(10) {
            writer.push(t.as_ref()).expect("push");
        }
        assert!(!path.exists(), "nothing in place before finish");
        drop(writer);
        assert!(files_in(dir.path()).is_empty(), "{:?}", files_in(dir.path()));
    }

    /// The rows of `input` a query must return, by brute force (top: strongest first, ties in
    /// the sort key's order).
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

    fn query_cases() -> Vec<TrendQuery> {
        let pair = |a: &str, b: &str| Some((a.to_string(), b.to_string()));
        vec![
            TrendQuery { pair: pair("s2", "s4"), ..TrendQuery::default() },
            TrendQuery { pair: pair("s4", "s2"), ..TrendQuery::default() },
            TrendQuery { peak_at: Some(6), ..TrendQuery::default() },
            TrendQuery { pair: pair("s0", "s5"), peak_at: Some(3), ..TrendQuery::default() },
            TrendQuery { class: Some("c3".into()), top: Some(7), ..TrendQuery::default() },
            TrendQuery { pair: pair("s1", "s3"), top: Some(4), ..TrendQuery::default() },
            TrendQuery { top: Some(5), ..TrendQuery::default() },
            TrendQuery { class: Some("c1".into()), peak_at: Some(2), ..TrendQuery::default() },
        ]
    }

    /// A layout whose buffers hold 150 objects: a row group holds about one pair of them.
    const QUERIED: SummaryLayout =
        SummaryLayout { buffer_rows: 2250, row_group_rows: 128, page_rows: 16, peak_page_rows: 8 };

    #[test]
    fn queries_read_only_the_row_groups_and_pages_that_can_match() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let input = trends(300);
        write(&path, &input, QUERIED);
        for q in &query_cases() {
            let got = query_object_summaries(&path, q).expect("query");
            let want = expected(&input, q);
            assert!(!want.is_empty(), "{q:?} matches some rows");
            assert_eq!(got.rows().map(|r| key_of_row(&r)).collect::<Vec<_>>(), want, "{q:?}");
            assert_eq!(got.len(), want.len());
            for batch in got.batches() {
                assert_eq!(batch.schema().index_of("max_abs").ok(), Some(7), "{q:?}");
            }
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
                assert!(scan.rows_matched < 150, "{q:?}: decoded {}", scan.rows_matched);
            }
        }
        let pair = |a: &str, b: &str| Some((a.to_string(), b.to_string()));
        let none = TrendQuery { pair: pair("s0", "nope"), ..TrendQuery::default() };
        let got = query_object_summaries(&path, &none).expect("query");
        assert!(got.is_empty());
        assert!(got.scan.row_groups_read.is_empty(), "no row group holds sensor 'nope'");
    }

    #[test]
    fn a_pair_query_opens_only_the_row_groups_holding_the_pair() {
        // Pages as large as row groups: the page index cannot tell a row group holding the
        // pair from its neighbours, whose `a` and `b` ranges hold the pair's names too; the
        // footer's first and last pair of each row group can.
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        let input = trends(300);
        // 100 objects a buffer: a pair's rows are 100 of its 1 500, a row group three pairs'
        // (the one holding (s0,s4), (s0,s5), (s1,s2) has `a` in s0..s1, `b` in s2..s5).
        let coarse = SummaryLayout {
            buffer_rows: 1500,
            row_group_rows: 350,
            page_rows: 350,
            peak_page_rows: 350,
        };
        write(&path, &input, coarse);
        let groups = row_groups(&path);
        let pair = |a: &str, b: &str| Some((a.to_string(), b.to_string()));
        for (x, y) in [("s1", "s4"), ("s4", "s1"), ("s0", "s5"), ("s3", "s4"), ("s1", "s2")] {
            let q = TrendQuery { pair: pair(x, y), ..TrendQuery::default() };
            let got = query_object_summaries(&path, &q).expect("query");
            assert_eq!(
                got.rows().map(|r| key_of_row(&r)).collect::<Vec<_>>(),
                expected(&input, &q)
            );
            let holds = |g: usize| {
                groups[g].iter().any(|r| (r.a == x && r.b == y) || (r.a == y && r.b == x))
            };
            let want: Vec<usize> = (0..groups.len()).filter(|&g| holds(g)).collect();
            assert!(!want.is_empty(), "{x},{y} is in the file");
            assert_eq!(got.scan.row_groups_read, want, "{x},{y}");
        }
    }

    #[test]
    fn top_ties_rank_in_the_sort_keys_order() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("summaries.parquet");
        // Every trend as strong as every other: --top keeps the first K in key order.
        let mut input = scrambled(40);
        for t in &mut input {
            t.summary = TrendSummary::of(&[Some(0.5), Some(-0.25)], 0.0);
        }
        write(&path, &input, SMALL);
        for k in [1, 9, 100] {
            let q = TrendQuery { top: Some(k), ..TrendQuery::default() };
            let got: Vec<Key> =
                read_object_summaries(&path, &q).expect("query").iter().map(key_of_row).collect();
            assert_eq!(got, expected(&input, &q), "top {k}");
        }
    }

    /// Writes `input` as `summaries.parquet` was written before issue #17: one globally sorted
    /// file, `max_abs` stored, row groups cut every `layout.row_group_rows` rows.
    fn write_old_layout(path: &Path, input: &[ObjectTrend], layout: SummaryLayout) {
        let mut rows: Vec<ObjectTrendRow> = input
            .iter()
            .map(|t| ObjectTrendRow {
                object_id: t.object_id.clone(),
                class: t.class.clone(),
                a: t.a.clone(),
                b: t.b.clone(),
                peak_t: t.summary.peak_t.map(|p| p as i64),
                peak_value: t.summary.peak_value,
                mean: t.summary.mean,
                max_abs: t.summary.max_abs,
                std: t.summary.std,
                local_peaks: t.summary.local_peaks.iter().map(|&p| p as i64).collect(),
            })
            .collect();
        rows.sort_by(key_order);
        let batch = rows_to_batch(&rows).expect("batch");
        let mut builder = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_statistics_enabled(EnabledStatistics::Page)
            .set_max_row_group_row_count(Some(layout.row_group_rows))
            .set_data_page_row_count_limit(layout.page_rows)
            .set_write_batch_size(layout.page_rows)
            .set_sorting_columns(Some(
                SORT_KEY
                    .iter()
                    .map(|&c| SortingColumn {
                        column_idx: c as i32,
                        descending: false,
                        nulls_first: false,
                    })
                    .collect(),
            ))
            .set_key_value_metadata(Some(vec![KeyValue::new(
                "dfr.table".into(),
                "object_summaries".to_string(),
            )]));
        for column in ["object_id", "peak_value", "mean", "max_abs", "std"] {
            builder = builder.set_column_dictionary_enabled(ColumnPath::from(column), false);
        }
        let file = std::fs::File::create(path).expect("create");
        let mut writer =
            ParallelParquetWriter::try_new(file, summaries_schema(), builder.build()).expect("w");
        writer.write(&batch).expect("write");
        writer.close().expect("close");
    }

    #[test]
    fn files_written_before_issue_17_read_and_query_the_same() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (old, new) = (dir.path().join("old.parquet"), dir.path().join("new.parquet"));
        let input = trends(300);
        write_old_layout(&old, &input, SummaryLayout { row_group_rows: 128, ..QUERIED });
        write(&new, &input, QUERIED);
        let stored = |p: &Path| {
            let schema = metadata(p).file_metadata().schema_descr_ptr();
            (0..schema.num_columns()).any(|c| schema.column(c).name() == "max_abs")
        };
        assert!(stored(&old) && !stored(&new));
        let mut cases = query_cases();
        cases.push(TrendQuery::default());
        for q in &cases {
            let from_old = query_object_summaries(&old, q).expect("old");
            let from_new = query_object_summaries(&new, q).expect("new");
            let rows =
                |found: &ObjectQuery| found.rows().map(|r| key_of_row(&r)).collect::<Vec<_>>();
            assert_eq!(rows(&from_old), expected(&input, q), "{q:?}: the old file's answer");
            assert_eq!(rows(&from_old), rows(&from_new), "{q:?}: the same from both layouts");
            let names = |found: &ObjectQuery| {
                found.batches().first().map(|b| {
                    b.schema().fields().iter().map(|f| f.name().clone()).collect::<Vec<_>>()
                })
            };
            assert_eq!(names(&from_old), names(&from_new), "{q:?}: the same columns");
        }
    }

    #[test]
    fn files_written_before_the_sorted_layout_are_still_read() {
        // The earliest layout: unsorted, no local_peaks column, written by write_table_file.
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("old.parquet");
        let input = trends(4);
        let rows: Vec<ObjectTrendRow> = input
            .iter()
            .map(|t| ObjectTrendRow {
                object_id: t.object_id.clone(),
                class: t.class.clone(),
                a: t.a.clone(),
                b: t.b.clone(),
                peak_t: t.summary.peak_t.map(|p| p as i64),
                peak_value: t.summary.peak_value,
                mean: t.summary.mean,
                max_abs: t.summary.max_abs,
                std: t.summary.std,
                local_peaks: Vec::new(),
            })
            .collect();
        let batch = rows_to_batch(&rows).expect("batch");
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
