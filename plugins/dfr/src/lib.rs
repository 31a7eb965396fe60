//! The stock dFr miner plugin: a panel of normalised readings in, trends out
//! (`object_id, label, split, a, b, t, dfr`), mined in one sweep per object.
//!
//! Output rows come in sweep order — by object, then t, then pair — because that is the order
//! the single sweep produces them in without holding more than two time points.
//!
//! Asked for the compact layout (`layout = "compact"`, the SDK's [`dfr_plugin_sdk::compact`];
//! `dfr mine` asks for it), it writes one row per (object, pair) instead —
//! `object_id, label, split, a, b, values` with the pair's T − 1 values as a list — each object's
//! sweep (t-major, pairs inner) transposed into one run of values per pair: no string repeats
//! per value. The long layout is the default and unchanged.
//!
//! Where the time goes: the dFr values themselves ([`miner::mine_object`]) are a small part;
//! most of it is writing the table's text columns, five strings per value. They are built as
//! offsets and bytes directly — the object's id, label and split repeated, the `a` and `b`
//! names copied one whole row of pairs at a time — rather than one string at a time.

pub mod miner;

use std::collections::VecDeque;
use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    Array, AsArray, BooleanBufferBuilder, Float64Array, Int64Array, ListArray, RecordBatch,
    RecordBatchReader, StringArray,
};
use dfr_plugin_sdk::arrow::buffer::{
    BooleanBuffer, Buffer, NullBuffer, OffsetBuffer, ScalarBuffer,
};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Float64Type, SchemaRef};
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::{Value, json};
use dfr_plugin_sdk::{
    BatchReader, FromParams, ParamSpec, ParamType, Params, PluginMetadata, SensorPairs, Stage,
    StageError, StageKind, TableKind, TrendsLayout, WholeObjects, compact_trends_schema,
    object_ranges,
};
use rayon::prelude::*;

use crate::miner::{ObjectScratch, Pairs};

/// The dFr miner stage.
#[derive(Debug)]
pub struct DfrMiner {
    epsilon: f64,
    pairs: Option<Vec<(String, String)>>,
    layout: TrendsLayout,
}

/// The miner's parameters, each declared once (see [`FromParams`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DfrParams {
    /// ε, added to both values of a ratio.
    pub epsilon: f64,
    /// The pairs to mine, as parsed (`None`: every pair).
    pub pairs: Option<Vec<(String, String)>>,
    /// The trends layout to write (long unless asked for compact).
    pub layout: TrendsLayout,
}

impl FromParams for DfrParams {
    fn specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::new(
                "epsilon",
                ParamType::Float,
                json!(0.01),
                "ε, added to both values of a ratio",
            )
            .range(Some(1e-12), None),
            ParamSpec::new(
                "pairs",
                ParamType::List,
                Value::Null,
                "mine only these pairs, each \"a,b\" (default: every pair, a before b)",
            ),
            TrendsLayout::param_spec(),
        ]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        Ok(DfrParams {
            epsilon: params.f64("epsilon")?,
            pairs: params.pairs("pairs")?,
            layout: TrendsLayout::from_params(params)?,
        })
    }
}

/// The schema of the trends table this miner writes (the SDK's, shared by every miner).
pub use dfr_plugin_sdk::trends_schema;

impl Stage for DfrMiner {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "dfr".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Miner,
            description: "differential ratio mining: dFr_t = ln(r_t / r_{t+1}) for every sensor \
                          pair, r = (min + ε) / (max + ε)"
                .into(),
            input: TableKind::Panel,
            output: TableKind::Trends,
            fitted: false,
            parameters: DfrParams::specs(),
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let DfrParams { epsilon, pairs, layout } = params.read()?;
        Ok(DfrMiner { epsilon, pairs, layout })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let schema = input.schema();
        TableKind::Panel.check_schema(&schema).map_err(StageError::Input)?;
        let names: Vec<String> = schema.fields()[4..].iter().map(|f| f.name().clone()).collect();
        for f in &schema.fields()[4..] {
            if !f.data_type().is_numeric() {
                return Err(StageError::Input(format!(
                    "sensor '{}' is {} — the dFr miner needs numbers: put the normalise stage \
                     before it (it encodes discrete sensors)",
                    f.name(),
                    f.data_type()
                )));
            }
        }
        // The SDK's one pair enumeration: a before b in column order, each pair once.
        let pairs = match &self.pairs {
            None => Pairs::all(names.len()),
            Some(list) => {
                Pairs::from_indices(&SensorPairs::resolve(&schema, "pairs", Some(list))?.pairs)
            }
        };
        Ok(Box::new(DfrStream::new(input, names, pairs, self.epsilon, self.layout)?))
    }
}

/// The miner's output stream: whole-object input batches, each cut into chunks of objects of
/// at most [`CHUNK_ROWS`] output rows; one chunk per core is mined at a time (rayon) and the
/// chunks' outputs are handed out in input order. Memory holds two input batches and one
/// output batch per core, whatever the number of objects.
///
/// The input is read one batch ahead on a thread of its own ([`Prefetch`]): pulling a batch
/// runs everything upstream (the dataset's decoding, the normaliser), which would otherwise
/// wait while the chunks are mined, and the chunks wait while it runs.
struct DfrStream {
    objects: Prefetch,
    miner: Arc<ChunkMiner>,
    /// The input batch being mined, and the object chunks of it not yet mined.
    current: Option<(Arc<PanelColumns>, VecDeque<ObjectChunk>)>,
    queue: VecDeque<RecordBatch>,
    failed: bool,
}

/// The row ranges (one per object) of a chunk of objects mined together.
type ObjectChunk = Vec<(usize, usize)>;

/// An input batch's columns and its objects cut into chunks.
type Prepared = (Arc<PanelColumns>, VecDeque<ObjectChunk>);

/// Input batches read ahead: a thread pulls the whole-object batches (and so runs the stages
/// upstream), reads their columns and cuts their objects into chunks, at most one batch ahead
/// of the miner. The batches and their order are those of reading them in place.
struct Prefetch {
    batches: std::sync::mpsc::Receiver<Result<Prepared, ArrowError>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Prefetch {
    fn new(input: BatchReader, pairs: usize) -> Result<Self, ArrowError> {
        let (to, batches) = std::sync::mpsc::sync_channel(1);
        let thread = std::thread::Builder::new()
            .name("dfr-input".into())
            .spawn(move || {
                let mut objects = WholeObjects::new(input);
                for batch in objects.by_ref() {
                    let prepared = batch.and_then(|batch| {
                        let cols = PanelColumns::of(&batch)?;
                        let ranges = object_ranges(&batch)?;
                        Ok((Arc::new(cols), chunk_objects(ranges, pairs, CHUNK_ROWS)))
                    });
                    let failed = prepared.is_err();
                    if to.send(prepared).is_err() || failed {
                        break;
                    }
                }
                // The input (and everything upstream of it) is released before the stream's
                // end is seen.
                drop(objects);
                drop(to);
            })
            .map_err(|e| {
                ArrowError::ExternalError(
                    format!("cannot start the miner's input thread: {e}").into(),
                )
            })?;
        Ok(Prefetch { batches, thread: Some(thread) })
    }

    /// The next input batch, `None` at the end; a panic of the reading thread is an error, never
    /// an early end.
    fn next(&mut self) -> Option<Result<Prepared, ArrowError>> {
        match self.batches.recv() {
            Ok(prepared) => Some(prepared),
            Err(_) => match self.thread.take().map(std::thread::JoinHandle::join) {
                Some(Err(_)) => Some(Err(ArrowError::ExternalError(
                    "the dfr miner's input thread panicked".into(),
                ))),
                _ => None,
            },
        }
    }
}

impl Drop for Prefetch {
    /// Stops the reading thread (its next send fails) and waits for it, so that no thread
    /// outlives the stream.
    fn drop(&mut self) {
        let (_, hung_up) = std::sync::mpsc::sync_channel(0);
        drop(std::mem::replace(&mut self.batches, hung_up));
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Output rows per mined chunk (about 10 MB of trends): large enough that a chunk's work
/// dwarfs its scheduling, small enough that memory stays bounded.
const CHUNK_ROWS: usize = 128 * 1024;

/// What every chunk needs: the sensors' names, the pairs, ε, the layout and the output schema.
struct ChunkMiner {
    names: Vec<String>,
    pairs: Pairs,
    epsilon: f64,
    layout: TrendsLayout,
    schema: SchemaRef,
    /// One time point's row of `a` names (and of `b` names): their bytes concatenated and the
    /// end of each name in those bytes, copied once per row of pairs.
    a_row: NameRow,
    b_row: NameRow,
    /// The compact layout's `a` and `b` columns for this many objects (every object's rows are
    /// the same row of pairs): built once, and sliced for each chunk instead of built again.
    pair_columns: std::sync::Mutex<Option<(usize, StringArray, StringArray)>>,
}

/// The names of one row of pairs, ready to be copied into a string column.
struct NameRow {
    bytes: Vec<u8>,
    ends: Vec<usize>,
}

impl NameRow {
    fn of<'a>(names: impl Iterator<Item = &'a str>) -> Self {
        let mut row = NameRow { bytes: Vec::new(), ends: Vec::new() };
        for n in names {
            row.bytes.extend_from_slice(n.as_bytes());
            row.ends.push(row.bytes.len());
        }
        row
    }
}

/// A string column being built: offsets and bytes, appended to in runs.
struct StringColumn {
    offsets: Vec<i32>,
    bytes: Vec<u8>,
}

impl StringColumn {
    fn with_capacity(rows: usize, bytes: usize) -> Self {
        let mut offsets = Vec::with_capacity(rows + 1);
        offsets.push(0);
        StringColumn { offsets, bytes: Vec::with_capacity(bytes) }
    }

    fn end(&self) -> Result<i32, ArrowError> {
        i32::try_from(self.bytes.len()).map_err(|_| {
            ArrowError::InvalidArgumentError("a trends batch outgrew 2 GiB of text".into())
        })
    }

    /// `value`, `times` times.
    fn repeat(&mut self, value: &str, times: usize) -> Result<(), ArrowError> {
        let base = self.end()?;
        let len = i32::try_from(value.len())
            .map_err(|_| ArrowError::InvalidArgumentError("a name is over 2 GiB".into()))?;
        self.offsets.extend((1..=times as i32).map(|i| base + i * len));
        if value.len() == 1 {
            self.bytes.resize(self.bytes.len() + times, value.as_bytes()[0]);
        } else {
            for _ in 0..times {
                self.bytes.extend_from_slice(value.as_bytes());
            }
        }
        self.end().map(|_| ())
    }

    /// One row of names.
    fn row(&mut self, row: &NameRow) -> Result<(), ArrowError> {
        let base = self.end()?;
        self.offsets.extend(row.ends.iter().map(|&e| base + e as i32));
        self.bytes.extend_from_slice(&row.bytes);
        self.end().map(|_| ())
    }

    fn finish(self, nulls: Option<NullBuffer>) -> Result<StringArray, ArrowError> {
        if let Some(n) = &nulls
            && n.len() + 1 != self.offsets.len()
        {
            return Err(ArrowError::InvalidArgumentError(format!(
                "a text column of {} rows has {} null flags",
                self.offsets.len() - 1,
                n.len()
            )));
        }
        let offsets = OffsetBuffer::new(ScalarBuffer::from(self.offsets));
        // SAFETY: every value was appended whole from a `&str` (`repeat`, `row`), so the bytes
        // are valid UTF-8 and every offset is at a value's boundary; the offsets start at 0
        // and never decrease (`end` refused a column past i32::MAX bytes), and the nulls, if
        // any, are one per row (checked above). Validating it all again was a pass over every
        // byte of every batch.
        Ok(unsafe { StringArray::new_unchecked(offsets, Buffer::from_vec(self.bytes), nulls) })
    }
}

/// The columns of a panel batch the miner reads.
struct PanelColumns {
    ids: StringArray,
    labels: StringArray,
    splits: StringArray,
    sensors: Vec<Float64Array>,
}

impl PanelColumns {
    fn of(batch: &RecordBatch) -> Result<Self, ArrowError> {
        let text = |i: usize| -> Result<StringArray, ArrowError> {
            Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
        };
        let sensors = (4..batch.num_columns())
            .map(|i| {
                Ok(cast(batch.column(i), &DataType::Float64)?.as_primitive::<Float64Type>().clone())
            })
            .collect::<Result<_, ArrowError>>()?;
        Ok(PanelColumns { ids: text(0)?, labels: text(1)?, splits: text(2)?, sensors })
    }
}

/// Reads the readings of the object at rows `start..end`, time point after time point (a
/// missing one as NaN), into `readings`; a negative reading is an error naming the object.
fn object_readings(
    cols: &PanelColumns,
    start: usize,
    end: usize,
    readings: &mut Vec<f64>,
) -> Result<(), ArrowError> {
    readings.clear();
    for r in start..end {
        for column in &cols.sensors {
            let x = if column.is_null(r) { f64::NAN } else { column.value(r) };
            if x < 0.0 {
                return Err(ArrowError::InvalidArgumentError(format!(
                    "object '{}': a reading is negative ({x}); dFr needs values in [0, 1] — put \
                     the normalise stage before the miner",
                    cols.ids.value(start)
                )));
            }
            readings.push(x);
        }
    }
    Ok(())
}

/// The values of a trends table: a missing one (NaN: a reading either side missing) is null,
/// never NaN (its slot holds 0). `all_finite`, when the caller already knows every value is
/// finite, skips the pass that looks for them.
fn values_array_of(values: Vec<f64>, all_finite: bool) -> Float64Array {
    if all_finite {
        return Float64Array::new(ScalarBuffer::from(values), None);
    }
    values_array(values)
}

/// The values of a trends table: a missing one (NaN: a reading either side missing) is null,
/// never NaN (its slot holds 0).
fn values_array(mut values: Vec<f64>) -> Float64Array {
    let valid = BooleanBuffer::from_iter(values.iter().map(|x| x.is_finite()));
    for x in values.iter_mut().filter(|x| !x.is_finite()) {
        *x = 0.0;
    }
    let nulls = Some(NullBuffer::new(valid)).filter(|n| n.null_count() > 0);
    Float64Array::new(ScalarBuffer::from(values), nulls)
}

impl ChunkMiner {
    fn new(names: Vec<String>, pairs: Pairs, epsilon: f64, layout: TrendsLayout) -> Self {
        let a_row = NameRow::of((0..pairs.len()).map(|p| names[pairs.get(p).0].as_str()));
        let b_row = NameRow::of((0..pairs.len()).map(|p| names[pairs.get(p).1].as_str()));
        let schema = match layout {
            TrendsLayout::Long => trends_schema(),
            TrendsLayout::Compact => compact_trends_schema(),
        };
        let pair_columns = std::sync::Mutex::new(None);
        ChunkMiner { names, pairs, epsilon, layout, schema, a_row, b_row, pair_columns }
    }

    /// The compact layout's `a` and `b` columns for `objects` objects: slices of the columns
    /// built once for the most objects a chunk has had (zero-copy), built anew only when a
    /// chunk has more.
    fn pair_columns(&self, objects: usize) -> Result<(StringArray, StringArray), ArrowError> {
        let rows = objects * self.pairs.len();
        if let Ok(cached) = self.pair_columns.lock()
            && let Some((n, a, b)) = cached.as_ref()
            && *n >= objects
        {
            return Ok((a.slice(0, rows), b.slice(0, rows)));
        }
        let column = |row: &NameRow| -> Result<StringArray, ArrowError> {
            let mut c = StringColumn::with_capacity(rows, row.bytes.len() * objects);
            for _ in 0..objects {
                c.row(row)?;
            }
            c.finish(None)
        };
        let (a, b) = (column(&self.a_row)?, column(&self.b_row)?);
        if let Ok(mut cached) = self.pair_columns.lock()
            && cached.as_ref().is_none_or(|(n, _, _)| *n < objects)
        {
            *cached = Some((objects, a.clone(), b.clone()));
        }
        Ok((a, b))
    }

    /// Mines the objects at `ranges` (row ranges of one object each) into their rows of the
    /// trends table, in the layout asked for.
    fn mine(
        &self,
        cols: &PanelColumns,
        ranges: &[(usize, usize)],
    ) -> Result<RecordBatch, ArrowError> {
        match self.layout {
            TrendsLayout::Long => self.mine_long(cols, ranges),
            TrendsLayout::Compact => self.mine_compact(cols, ranges),
        }
    }

    /// The compact layout: per object with at least two time points, one row per pair holding
    /// its T − 1 values — the object's sweep ([`miner::mine_object`], t-major with the pairs
    /// inner) transposed, so that each pair's values are one run of the list's values.
    fn mine_compact(
        &self,
        cols: &PanelColumns,
        ranges: &[(usize, usize)],
    ) -> Result<RecordBatch, ArrowError> {
        let (v, p) = (self.names.len(), self.pairs.len());
        let mined: Vec<(usize, usize)> =
            ranges.iter().copied().filter(|&(s, e)| e - s >= 2 && p > 0).collect();
        let rows = mined.len() * p;
        let total: usize = mined.iter().map(|(s, e)| (e - s - 1) * p).sum();
        let text_of = |c: &StringArray| mined.iter().map(|&(s, _)| c.value(s).len() * p).sum();
        let mut id = StringColumn::with_capacity(rows, text_of(&cols.ids));
        let mut label = StringColumn::with_capacity(rows, text_of(&cols.labels));
        let mut split = StringColumn::with_capacity(rows, rows * 5);
        let mut split_valid = BooleanBufferBuilder::new(rows);
        let (a, b) = self.pair_columns(mined.len())?;
        let mut offsets: Vec<i32> = Vec::with_capacity(rows + 1);
        offsets.push(0);
        let mut values = vec![0.0f64; total];
        let mut all_finite = true;
        let all = self.pairs.is_all(v);
        let mut scratch = ObjectScratch::default();
        let (mut readings, mut sweep) = (Vec::new(), Vec::new());
        let mut at = 0;
        for &(start, end) in &mined {
            object_readings(cols, start, end, &mut readings)?;
            let steps = end - start - 1;
            let n = steps * p;
            sweep.resize(n, 0.0);
            miner::mine_object(
                &readings,
                v,
                &self.pairs,
                all,
                self.epsilon,
                &mut scratch,
                &mut sweep,
            );
            let mut finite = true;
            for (pair, trend) in values[at..at + n].chunks_exact_mut(steps).enumerate() {
                for (t, x) in trend.iter_mut().enumerate() {
                    let value = sweep[t * p + pair];
                    finite &= value.is_finite();
                    *x = value;
                }
            }
            all_finite &= finite;
            at += n;
            let step = i32::try_from(steps).map_err(|_| {
                ArrowError::InvalidArgumentError("an object has over 2^31 time points".into())
            })?;
            for _ in 0..p {
                let last = offsets.last().copied().unwrap_or(0);
                offsets.push(last.checked_add(step).ok_or_else(|| {
                    ArrowError::InvalidArgumentError("a trends batch outgrew 2^31 values".into())
                })?);
            }
            id.repeat(cols.ids.value(start), p)?;
            label.repeat(cols.labels.value(start), p)?;
            if cols.splits.is_null(start) {
                split.repeat("", p)?;
                split_valid.append_n(p, false);
            } else {
                split.repeat(cols.splits.value(start), p)?;
                split_valid.append_n(p, true);
            }
        }
        let split_nulls =
            Some(NullBuffer::new(split_valid.finish())).filter(|n| n.null_count() > 0);
        let list = ListArray::try_new(
            Arc::new(Field::new_list_field(DataType::Float64, true)),
            OffsetBuffer::new(ScalarBuffer::from(offsets)),
            Arc::new(values_array_of(values, all_finite)),
            None,
        )?;
        RecordBatch::try_new(
            self.schema.clone(),
            vec![
                Arc::new(id.finish(None)?),
                Arc::new(label.finish(None)?),
                Arc::new(split.finish(split_nulls)?),
                Arc::new(a),
                Arc::new(b),
                Arc::new(list),
            ],
        )
    }

    /// The long layout: mines the objects at `ranges` in one sweep per object
    /// ([`miner::mine_object`]) and builds their rows of the trends table, t by t.
    fn mine_long(
        &self,
        cols: &PanelColumns,
        ranges: &[(usize, usize)],
    ) -> Result<RecordBatch, ArrowError> {
        let (v, p) = (self.names.len(), self.pairs.len());
        let rows: usize = ranges.iter().map(|(s, e)| (e - s).saturating_sub(1) * p).sum();
        let text_of = |c: &StringArray| {
            ranges.iter().map(|&(s, e)| c.value(s).len() * (e - s).saturating_sub(1) * p).sum()
        };
        let mut id = StringColumn::with_capacity(rows, text_of(&cols.ids));
        let mut label = StringColumn::with_capacity(rows, text_of(&cols.labels));
        let mut split = StringColumn::with_capacity(rows, rows * 5);
        let mut split_valid = BooleanBufferBuilder::new(rows);
        let per_row = |r: &NameRow| r.bytes.len() * rows / p.max(1);
        let mut a = StringColumn::with_capacity(rows, per_row(&self.a_row));
        let mut b = StringColumn::with_capacity(rows, per_row(&self.b_row));
        let mut t = Vec::with_capacity(rows);
        let mut dfr = vec![0.0f64; rows];
        let all = self.pairs.is_all(v);
        let mut scratch = ObjectScratch::default();
        let mut readings = Vec::new();
        let mut at = 0;
        for &(start, end) in ranges {
            let id_value = cols.ids.value(start);
            object_readings(cols, start, end, &mut readings)?;
            let n = (end - start).saturating_sub(1) * p;
            if n == 0 {
                continue;
            }
            let out = &mut dfr[at..at + n];
            miner::mine_object(&readings, v, &self.pairs, all, self.epsilon, &mut scratch, out);
            at += n;
            id.repeat(id_value, n)?;
            label.repeat(cols.labels.value(start), n)?;
            if cols.splits.is_null(start) {
                split.repeat("", n)?;
                split_valid.append_n(n, false);
            } else {
                split.repeat(cols.splits.value(start), n)?;
                split_valid.append_n(n, true);
            }
            for step in 1..(end - start) as i64 {
                a.row(&self.a_row)?;
                b.row(&self.b_row)?;
                t.extend(std::iter::repeat_n(step, p));
            }
        }
        let split_nulls =
            Some(NullBuffer::new(split_valid.finish())).filter(|n| n.null_count() > 0);
        RecordBatch::try_new(
            self.schema.clone(),
            vec![
                Arc::new(id.finish(None)?),
                Arc::new(label.finish(None)?),
                Arc::new(split.finish(split_nulls)?),
                Arc::new(a.finish(None)?),
                Arc::new(b.finish(None)?),
                Arc::new(Int64Array::from(t)),
                Arc::new(values_array(dfr)),
            ],
        )
    }
}

/// Cuts a batch's objects into chunks of at most `max_rows` output rows each (an object larger
/// than that is a chunk of its own).
fn chunk_objects(
    ranges: Vec<(usize, usize)>,
    pairs: usize,
    max_rows: usize,
) -> VecDeque<ObjectChunk> {
    let mut chunks = VecDeque::new();
    let mut chunk = Vec::new();
    let mut rows = 0;
    for (s, e) in ranges {
        let n = (e - s).saturating_sub(1) * pairs;
        if !chunk.is_empty() && rows + n > max_rows {
            chunks.push_back(std::mem::take(&mut chunk));
            rows = 0;
        }
        chunk.push((s, e));
        rows += n;
    }
    if !chunk.is_empty() {
        chunks.push_back(chunk);
    }
    chunks
}

impl DfrStream {
    fn new(
        input: BatchReader,
        names: Vec<String>,
        pairs: Pairs,
        epsilon: f64,
        layout: TrendsLayout,
    ) -> Result<Self, ArrowError> {
        Ok(DfrStream {
            objects: Prefetch::new(input, pairs.len())?,
            miner: Arc::new(ChunkMiner::new(names, pairs, epsilon, layout)),
            current: None,
            queue: VecDeque::new(),
            failed: false,
        })
    }

    /// Mines the next chunks of the current batch, one per core, into the queue.
    fn mine_chunks(&mut self) -> Result<(), ArrowError> {
        let Some((cols, chunks)) = self.current.as_mut() else { return Ok(()) };
        let take = rayon::current_num_threads().max(1).min(chunks.len());
        let work: Vec<ObjectChunk> = chunks.drain(..take).collect();
        let (miner, cols) = (&self.miner, &**cols);
        let outputs: Vec<Result<RecordBatch, ArrowError>> =
            work.par_iter().map(|chunk| miner.mine(cols, chunk)).collect();
        if self.current.as_ref().is_some_and(|(_, c)| c.is_empty()) {
            self.current = None;
        }
        for out in outputs {
            let out = out?;
            if out.num_rows() > 0 {
                self.queue.push_back(out);
            }
        }
        Ok(())
    }
}

impl Iterator for DfrStream {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(batch) = self.queue.pop_front() {
                return Some(Ok(batch));
            }
            if self.failed {
                return None;
            }
            if self.current.is_none() {
                match self.objects.next()? {
                    Ok(prepared) => self.current = Some(prepared),
                    Err(e) => {
                        self.failed = true;
                        return Some(Err(e));
                    }
                }
            }
            if let Err(e) = self.mine_chunks() {
                self.failed = true;
                return Some(Err(e));
            }
        }
    }
}

impl RecordBatchReader for DfrStream {
    fn schema(&self) -> SchemaRef {
        self.miner.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!(DfrMiner);

#[cfg(test)]
mod tests {
    use dfr_plugin_sdk::arrow::array::RecordBatchIterator;
    use dfr_plugin_sdk::arrow::datatypes::{Field, Schema};

    use super::*;
    use crate::miner::PairSweep;

    /// A panel batch: objects of the given lengths over `v` sensors, every 50th reading
    /// missing, every third object without a split.
    fn panel(lengths: &[usize], v: usize) -> RecordBatch {
        let mut fields = vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("split", DataType::Utf8, true),
            Field::new("t", DataType::Int64, false),
        ];
        fields.extend((0..v).map(|s| Field::new(format!("sensor{s}"), DataType::Float64, true)));
        let (mut ids, mut labels, mut splits, mut ts) = (vec![], vec![], vec![], vec![]);
        let mut values: Vec<Vec<Option<f64>>> = vec![Vec::new(); v];
        let mut k = 0u64;
        for (o, &len) in lengths.iter().enumerate() {
            for t in 0..len {
                ids.push(format!("object-{o}"));
                labels.push(if o % 2 == 0 { "lift" } else { "put" });
                splits.push((o % 3 != 0).then_some("train"));
                ts.push(t as i64);
                for column in values.iter_mut() {
                    k += 1;
                    column.push((k % 50 != 7).then(|| ((k * 37) % 101) as f64 / 100.0));
                }
            }
        }
        let mut columns: Vec<Arc<dyn Array>> = vec![
            Arc::new(StringArray::from(ids)),
            Arc::new(StringArray::from(labels)),
            Arc::new(StringArray::from(splits)),
            Arc::new(Int64Array::from(ts)),
        ];
        columns
            .extend(values.into_iter().map(|c| Arc::new(Float64Array::from(c)) as Arc<dyn Array>));
        RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).expect("panel batch")
    }

    fn mine(batch: RecordBatch, pairs: Option<Vec<String>>) -> Vec<RecordBatch> {
        mine_as(batch, pairs, "long")
    }

    fn mine_as(batch: RecordBatch, pairs: Option<Vec<String>>, layout: &str) -> Vec<RecordBatch> {
        let mut params = json!({"epsilon": 0.01, "layout": layout});
        if let Some(p) = pairs {
            params["pairs"] = json!(p);
        }
        let mut miner = DfrMiner::new(Params::of::<DfrMiner>(params).expect("valid parameters"))
            .expect("valid parameters");
        let schema = batch.schema();
        let input: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], schema));
        miner.apply(input).expect("a panel").collect::<Result<_, _>>().expect("mined")
    }

    /// One trends row: object, label, split, a, b, t and the value's bits (None if null).
    type Row = (String, String, Option<String>, String, String, i64, Option<u64>);

    fn rows(batches: &[RecordBatch]) -> Vec<Row> {
        let mut out = Vec::new();
        for b in batches {
            let s = |i: usize| b.column(i).as_string::<i32>().clone();
            let (id, label, split, a, bb) = (s(0), s(1), s(2), s(3), s(4));
            let t = b.column(5).as_primitive::<dfr_plugin_sdk::arrow::datatypes::Int64Type>();
            let v = b.column(6).as_primitive::<Float64Type>();
            for r in 0..b.num_rows() {
                out.push((
                    id.value(r).to_string(),
                    label.value(r).to_string(),
                    (!split.is_null(r)).then(|| split.value(r).to_string()),
                    a.value(r).to_string(),
                    bb.value(r).to_string(),
                    t.value(r),
                    (!v.is_null(r)).then(|| v.value(r).to_bits()),
                ));
            }
        }
        out
    }

    /// The expected rows, from the reference sweep over each object.
    fn reference(batch: &RecordBatch, pairs: &Pairs) -> Vec<Row> {
        let cols = PanelColumns::of(batch).expect("columns");
        let names: Vec<String> =
            batch.schema().fields()[4..].iter().map(|f| f.name().clone()).collect();
        let mut out = Vec::new();
        for (start, end) in object_ranges(batch).expect("ranges") {
            let mut sweep = PairSweep::new(pairs.clone(), names.len(), 0.01);
            for r in start..end {
                let readings: Vec<f64> = cols
                    .sensors
                    .iter()
                    .map(|c| if c.is_null(r) { f64::NAN } else { c.value(r) })
                    .collect();
                let Some(values) = sweep.push(&readings) else { continue };
                for (p, &x) in values.iter().enumerate() {
                    let (a, b) = pairs.get(p);
                    out.push((
                        cols.ids.value(start).to_string(),
                        cols.labels.value(start).to_string(),
                        (!cols.splits.is_null(start)).then(|| cols.splits.value(start).to_string()),
                        names[a].clone(),
                        names[b].clone(),
                        (r - start) as i64,
                        x.is_finite().then(|| x.to_bits()),
                    ));
                }
            }
        }
        out
    }

    #[test]
    fn the_stage_writes_the_sweeps_values_in_sweep_order_across_chunks() {
        // 12 sensors (66 pairs), 10 points: 594 rows an object, so 600 objects are three
        // chunks; one object has a single reading (no values), one two.
        let mut lengths = vec![10; 600];
        lengths[3] = 1;
        lengths[4] = 2;
        let batch = panel(&lengths, 12);
        let out = mine(batch.clone(), None);
        assert!(out.len() >= 3, "{} batches", out.len());
        assert!(out.iter().all(|b| b.num_rows() <= CHUNK_ROWS));
        let got = rows(&out);
        assert_eq!(got, reference(&batch, &Pairs::all(12)));
        assert!(got.iter().any(|r| r.6.is_none()), "missing readings give nulls");
        assert!(got.iter().any(|r| r.2.is_none()), "objects without a split keep it null");
    }

    #[test]
    fn the_compact_layout_holds_the_long_layouts_values_one_row_per_object_and_pair() {
        // Three chunks of 594-value objects, objects of 1 and 2 readings, objects of other
        // lengths, missing readings and objects without a split; every pair and chosen ones.
        let mut lengths = vec![10; 600];
        (lengths[3], lengths[4], lengths[5], lengths[6]) = (1, 2, 7, 13);
        let batch = panel(&lengths, 12);
        for pairs in [None, Some(vec!["sensor11,sensor0".to_string(), "sensor2,sensor3".into()])] {
            let long = mine_as(batch.clone(), pairs.clone(), "long");
            let compact = mine_as(batch.clone(), pairs.clone(), "compact");
            assert_eq!(compact.len(), long.len(), "one compact batch per long batch");
            let p = if pairs.is_some() { 2 } else { 66 };
            let objects = lengths.iter().filter(|&&l| l >= 2).count();
            assert_eq!(compact.iter().map(|b| b.num_rows()).sum::<usize>(), objects * p);
            for (c, l) in compact.iter().zip(&long) {
                assert_eq!(c.schema(), compact_trends_schema());
                TableKind::Trends.check_schema(&c.schema()).expect("a trends table");
                assert_eq!(dfr_plugin_sdk::trend_values(c), l.num_rows());
                // Converted back, the very rows of the long layout, in its order.
                let back = dfr_plugin_sdk::compact_to_long(c).expect("converts");
                assert_eq!(rows(std::slice::from_ref(&back)), rows(std::slice::from_ref(l)));
            }
        }
    }

    #[test]
    fn the_compact_pair_columns_are_shared_between_chunks_and_grow_with_them() {
        // A batch of 3 objects, then one of 600 (chunks of 220, 220, 160): the pair columns are
        // built for 3 objects, built again for 220 and sliced for 160, and every batch still
        // converts back to the long layout's rows.
        let small = panel(&[10, 4, 10], 12);
        let big = panel(&vec![10; 600], 12);
        let run = |layout: &str| {
            let mut miner = DfrMiner::new(
                Params::of::<DfrMiner>(json!({"layout": layout})).expect("valid parameters"),
            )
            .expect("valid parameters");
            let schema = small.schema();
            let input: BatchReader =
                Box::new(RecordBatchIterator::new([Ok(small.clone()), Ok(big.clone())], schema));
            let out: Vec<RecordBatch> =
                miner.apply(input).expect("a panel").collect::<Result<_, _>>().expect("mined");
            out
        };
        let (long, compact) = (run("long"), run("compact"));
        assert_eq!(compact.len(), long.len());
        assert!(compact.len() >= 4, "{} batches", compact.len());
        for (c, l) in compact.iter().zip(&long) {
            let back = dfr_plugin_sdk::compact_to_long(c).expect("converts");
            assert_eq!(rows(std::slice::from_ref(&back)), rows(std::slice::from_ref(l)));
        }
    }

    #[test]
    fn an_error_upstream_reaches_the_output_after_the_batches_before_it() {
        let batch = panel(&[10, 10, 10], 4);
        let schema = batch.schema();
        let input: BatchReader = Box::new(RecordBatchIterator::new(
            [Ok(batch.clone()), Ok(batch.clone()), Err(ArrowError::ComputeError("boom".into()))],
            schema,
        ));
        let mut miner =
            DfrMiner::new(Params::of::<DfrMiner>(json!({})).expect("defaults")).expect("valid");
        let out: Vec<Result<RecordBatch, ArrowError>> =
            miner.apply(input).expect("a panel").collect();
        let e = out.iter().find_map(|r| r.as_ref().err()).expect("the error is handed on");
        assert!(e.to_string().contains("boom"), "{e}");
        assert!(out.first().is_some_and(Result::is_ok), "the rows before it come first");
        assert!(out.last().is_some_and(Result::is_err), "nothing after it");
    }

    #[test]
    fn a_stream_dropped_early_stops_its_input_thread() {
        let batch = panel(&vec![10; 50], 4);
        let schema = batch.schema();
        let many = std::iter::repeat_n(batch, 200).map(Ok);
        let input: BatchReader = Box::new(RecordBatchIterator::new(many, schema));
        let mut miner =
            DfrMiner::new(Params::of::<DfrMiner>(json!({})).expect("defaults")).expect("valid");
        let mut stream = miner.apply(input).expect("a panel");
        assert!(stream.next().is_some_and(|b| b.is_ok()));
        drop(stream); // joins the input thread, which must not wait for a reader that is gone
    }

    #[test]
    fn the_layout_parameter_is_declared_and_defaults_to_long() {
        assert!(TrendsLayout::declared_by(&DfrMiner::metadata()));
        let batch = panel(&[4, 3], 3);
        let schema = batch.schema();
        let mut miner =
            DfrMiner::new(Params::of::<DfrMiner>(json!({})).expect("defaults")).expect("valid");
        let input: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], schema));
        assert_eq!(miner.apply(input).expect("a panel").schema(), trends_schema());
        assert!(Params::of::<DfrMiner>(json!({"layout": "wide"})).is_err());
    }

    #[test]
    fn chosen_pairs_are_mined_in_column_order_once() {
        let batch = panel(&[5, 3, 7], 4);
        let chosen = ["sensor3,sensor1", "sensor0, sensor2", "sensor1,sensor3"];
        let out = mine(batch.clone(), Some(chosen.iter().map(|p| p.to_string()).collect()));
        let pairs = Pairs::from_indices(&[(0, 2), (1, 3)]);
        assert_eq!(rows(&out), reference(&batch, &pairs));
    }

    #[test]
    fn negative_readings_are_refused_naming_the_object() {
        let batch = panel(&[3], 2);
        let mut columns = batch.columns().to_vec();
        columns[4] = Arc::new(Float64Array::from(vec![0.5, -0.25, 0.5]));
        let batch = RecordBatch::try_new(batch.schema(), columns).expect("batch");
        let mut miner = DfrMiner::new(Params::new(
            json!({"epsilon": 0.01}).as_object().cloned().unwrap_or_default(),
        ))
        .expect("valid");
        let schema = batch.schema();
        let input: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], schema));
        let err = miner.apply(input).expect("a panel").find_map(Result::err).expect("refused");
        assert!(err.to_string().contains("object 'object-0'"), "{err}");
    }

    #[test]
    fn chunks_bound_their_rows_and_keep_big_objects_whole() {
        let ranges = vec![(0, 10), (10, 20), (20, 30), (30, 100), (100, 101)];
        let chunks = chunk_objects(ranges, 2, 40);
        assert_eq!(
            chunks.into_iter().collect::<Vec<_>>(),
            vec![vec![(0, 10), (10, 20)], vec![(20, 30)], vec![(30, 100)], vec![(100, 101)]]
        );
    }
}
