//! The Parquet importer: the long layout of the CSV importer (`object_id, label, [split,] t,
//! <sensors…>`) as a Parquet file, read in record batches.
//!
//! Numeric sensor columns are continuous; text columns are discrete, with their states taken
//! from the column's `dfr.states` metadata when dfr wrote the file, else sorted. A dataset dfr
//! stored itself is read back with [`ParquetSource::open_trusted`], which skips validation.

use std::collections::{HashSet, VecDeque};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, Float64Array, RecordBatch, RecordBatchReader, StringArray,
    StringBuilder,
};
use arrow::buffer::{BooleanBuffer, NullBuffer};
use arrow::compute::{cast, concat};
use arrow::datatypes::{DataType, Float64Type, Schema};
use dfr_plugin_sdk::IdFingerprints;
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};
use parquet::file::metadata::ParquetMetaData;

use crate::error::{Location, SourceError};
use crate::panel::{
    META_STATES, RecordedObject, SensorKind, SensorMeta, Split, panel_schema, sensors_from_schema,
};
use crate::sources::long::{
    Cell, KeyColumns, LongRow, LongScan, ObjectAssembler, RowPos, error_at,
};
use crate::sources::{DiscreteDeclaration, ImportOptions, ObjectSpan, PanelRows, PanelSource};

const BATCH_ROWS: usize = 8192;

/// A Parquet file in the long layout, streamed object by object.
pub struct ParquetSource {
    path: PathBuf,
    columns: KeyColumns,
    sensors: Vec<SensorMeta>,
    objects: Option<usize>,
    reader: Option<Box<dyn RecordBatchReader + Send>>,
    batch: Option<(Decoded, usize)>,
    row: u64,
    assembler: ObjectAssembler,
    done: bool,
    /// Set when the first pass found the input in the stored layout already (see
    /// [`FastScan`]): [`PanelSource::next_rows`] then cuts the input's columns into panel
    /// batches instead of assembling objects reading by reading.
    columnar: Option<Columnar>,
}

impl std::fmt::Debug for ParquetSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParquetSource")
            .field("path", &self.path)
            .field("sensors", &self.sensors)
            .field("row", &self.row)
            .finish()
    }
}

/// One record batch's columns, cast to the types the long layout reads.
#[derive(Debug)]
struct Decoded {
    id: ArrayRef,
    /// `None` when labels are optional and the file has no label column.
    label: Option<ArrayRef>,
    split: Option<ArrayRef>,
    time: ArrayRef,
    sensors: Vec<SensorColumn>,
}

/// A decoded sensor column, its type resolved once a batch rather than once a cell.
#[derive(Debug)]
enum SensorColumn {
    Number(Float64Array),
    Text(StringArray),
}

impl ParquetSource {
    /// Opens and validates `path`.
    pub fn open(path: &Path, options: &ImportOptions) -> Result<Self, SourceError> {
        let (schema, _) = open_reader(path)?;
        let batches = || -> Result<_, SourceError> {
            let (_, mut reader) = open_reader(path)?;
            Ok(std::iter::from_fn(move || {
                guarded(path, || Ok(reader.next()))
                    .map(|next| next.map(|b| b.map_err(|e| arrow_error(path, e))))
                    .transpose()
                    .map(|checked| checked.and_then(|batch| batch))
            }))
        };
        let (columns, sensors, objects, fast) = validate(path, &schema, batches, None, options)?;
        let mut source = Self::streaming(path, columns, sensors, Some(objects))?;
        source.columnar = fast.then(Columnar::default);
        Ok(source)
    }

    /// Opens and validates record batches held in memory in the long layout (a DataFrame
    /// handed over through Arrow), exactly as [`ParquetSource::open`] validates a file; `name`
    /// names the table in messages. The batches are read twice (validated, then streamed),
    /// never copied.
    pub fn from_memory(
        schema: &Schema,
        batches: Vec<RecordBatch>,
        name: &str,
        options: &ImportOptions,
    ) -> Result<Self, SourceError> {
        let path = Path::new(name);
        let (schema, batches) = &narrow_text(path, schema, batches)?;
        let checked = || Ok(batches.iter().map(|b| Ok(b.clone())));
        let (columns, sensors, objects, fast) =
            validate(path, schema, checked, Some(batches), options)?;
        let mut source = Self::streaming(path, columns, sensors, Some(objects))?;
        source.columnar = fast.then(Columnar::default);
        let reader = arrow::array::RecordBatchIterator::new(
            batches.clone().into_iter().map(Ok),
            std::sync::Arc::new(schema.clone()),
        );
        source.reader = Some(Box::new(reader));
        Ok(source)
    }

    /// Opens a panel file dfr wrote itself (already validated when it was imported).
    pub fn open_trusted(path: &Path) -> Result<Self, SourceError> {
        let (schema, _) = open_reader(path)?;
        let options = ImportOptions::default();
        let columns = find_columns(path, &schema, &options)?;
        let sensors = sensors_from_schema(&schema)
            .map_err(|m| SourceError::invalid(Location::file(path), m))?;
        Self::streaming(path, columns, sensors, None)
    }

    /// Reads objects from a stream of panel batches that dfr produced (a stored dataset, or a
    /// stage's output): discrete sensors must carry their `dfr.states` metadata. `name` names
    /// the stream in messages.
    pub fn from_batches(
        reader: Box<dyn RecordBatchReader + Send>,
        name: &str,
    ) -> Result<Self, SourceError> {
        let path = Path::new(name);
        let schema = reader.schema();
        let columns = find_columns(path, &schema, &ImportOptions::default())?;
        let sensors = sensors_from_schema(&schema)
            .map_err(|m| SourceError::invalid(Location::file(path), m))?;
        if let Some(s) = sensors.iter().find(|s| s.kind.states().is_some_and(<[String]>::is_empty))
        {
            return Err(SourceError::invalid(
                Location::file(path),
                format!("discrete sensor '{}' has no {META_STATES} metadata", s.name),
            ));
        }
        let mut source = Self::streaming(path, columns, sensors, None)?;
        source.reader = Some(reader);
        Ok(source)
    }

    fn streaming(
        path: &Path,
        columns: KeyColumns,
        sensors: Vec<SensorMeta>,
        objects: Option<usize>,
    ) -> Result<Self, SourceError> {
        Ok(ParquetSource {
            path: path.to_path_buf(),
            assembler: ObjectAssembler::new(path, &sensors),
            columns,
            sensors,
            objects,
            reader: None,
            batch: None,
            row: 0,
            done: false,
            columnar: None,
        })
    }
}

impl PanelSource for ParquetSource {
    fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }

    fn object_count(&self) -> Option<usize> {
        self.objects
    }

    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        if self.done {
            return Ok(None);
        }
        if self.reader.is_none() {
            self.reader = Some(Box::new(open_reader(&self.path)?.1));
        }
        loop {
            if self.batch.is_none() {
                let reader = &mut self.reader;
                let next = guarded(&self.path, || Ok(reader.as_mut().and_then(Iterator::next)));
                let next = next.inspect_err(|_| self.done = true)?;
                match next {
                    None => {
                        self.done = true;
                        return Ok(self.assembler.finish());
                    }
                    Some(batch) => {
                        let batch = batch.map_err(|e| arrow_error(&self.path, e))?;
                        let decoded = decode(&self.path, &batch, &self.columns)?;
                        self.batch = Some((decoded, 0));
                    }
                }
            }
            let Some((decoded, r)) = self.batch.as_mut() else {
                continue;
            };
            if *r >= decoded.id.len() {
                self.batch = None;
                continue;
            }
            let index = *r;
            *r += 1;
            self.row += 1;
            let pos = RowPos::Row(self.row);
            let row = decoded.row(index, pos);
            // The cells go straight to the assembler: no vector a row.
            let cells = decoded.sensors.iter().map(|column| trusted_cell(column, index));
            if let Some(object) = self.assembler.push(&row, cells)? {
                return Ok(Some(object));
            }
        }
    }

    fn origin(&self) -> String {
        format!("parquet file {}", self.path.display())
    }

    fn next_rows(&mut self, min_rows: usize) -> Option<Result<Option<PanelRows>, SourceError>> {
        self.columnar.as_ref()?;
        Some(self.columnar_rows(min_rows))
    }
}

/// The streaming state of [`ParquetSource::next_rows`]: the decoded input batches whose rows
/// are not handed out yet, and the objects seen since the last cut.
#[derive(Debug, Default)]
struct Columnar {
    /// Decoded input batches, from the one holding the next row to hand out.
    held: VecDeque<Decoded>,
    /// The first row of `held[0]` not yet handed out.
    cut: usize,
    /// Where the scan for object boundaries stands: a batch of `held`, a row of it.
    scan_batch: usize,
    scan_row: usize,
    /// The object the scan is in (its rows counted so far).
    current: Option<ObjectSpan>,
    /// The whole objects since the cut, and their rows.
    objects: Vec<ObjectSpan>,
    rows: usize,
}

impl ParquetSource {
    /// The next whole objects, at least `min_rows` rows of them but for the last: the input's
    /// rows from the last cut to the first object boundary at or past `min_rows`, as columns.
    fn columnar_rows(&mut self, min_rows: usize) -> Result<Option<PanelRows>, SourceError> {
        if self.done {
            return Ok(None);
        }
        if self.reader.is_none() {
            self.reader = Some(Box::new(open_reader(&self.path)?.1));
        }
        let Some(state) = self.columnar.as_mut() else { return Ok(None) };
        loop {
            if state.scan_batch == state.held.len() {
                let reader = &mut self.reader;
                let next = guarded(&self.path, || Ok(reader.as_mut().and_then(Iterator::next)));
                let next = next.inspect_err(|_| self.done = true)?;
                match next {
                    None => {
                        self.done = true;
                        if let Some(object) = state.current.take() {
                            state.rows += object.rows;
                            state.objects.push(object);
                        }
                        if state.rows == 0 {
                            return Ok(None);
                        }
                        let end = state.held.len();
                        return state.emit(&self.sensors, &self.columns, end, 0).map(Some);
                    }
                    Some(batch) => {
                        let batch = batch.map_err(|e| arrow_error(&self.path, e))?;
                        state.held.push_back(decode(&self.path, &batch, &self.columns)?);
                        state.scan_row = 0;
                    }
                }
            }
            let decoded = &state.held[state.scan_batch];
            let ids = decoded.id.as_string::<i32>();
            while state.scan_row < ids.len() {
                let r = state.scan_row;
                let id = ids.value(r);
                match state.current.as_mut() {
                    Some(object) if object.id == id => object.rows += 1,
                    _ => {
                        if let Some(object) = state.current.take() {
                            state.rows += object.rows;
                            state.objects.push(object);
                            if state.rows >= min_rows {
                                let at = state.scan_batch;
                                return state.emit(&self.sensors, &self.columns, at, r).map(Some);
                            }
                        }
                        let row = decoded.row(r, RowPos::Row(0));
                        state.current = Some(ObjectSpan {
                            id: id.to_string(),
                            label: row.label.to_string(),
                            split: row.split.and_then(Split::parse),
                            rows: 1,
                        });
                    }
                }
                state.scan_row += 1;
            }
            state.scan_batch += 1;
        }
    }
}

impl Columnar {
    /// Hands out the rows from the cut to row `row` of `held[batch]` (the whole objects seen
    /// since the cut) as one panel batch, and moves the cut there.
    fn emit(
        &mut self,
        sensors: &[SensorMeta],
        columns: &KeyColumns,
        batch: usize,
        row: usize,
    ) -> Result<PanelRows, SourceError> {
        // The parts of the held batches that make up the rows: (batch, first row, rows).
        let mut parts: Vec<(usize, usize, usize)> = Vec::new();
        for (b, decoded) in self.held.iter().enumerate().take(batch + 1) {
            let from = if b == 0 { self.cut } else { 0 };
            let to = if b == batch { row } else { decoded.id.len() };
            if to > from {
                parts.push((b, from, to - from));
            }
        }
        let rows = std::mem::take(&mut self.rows);
        let objects = std::mem::take(&mut self.objects);
        let internal = |e: arrow::error::ArrowError| SourceError::Arrow {
            path: PathBuf::from("the panel's columns"),
            source: e,
        };
        let gather = |pick: &dyn Fn(&Decoded) -> &dyn Array| -> Result<ArrayRef, SourceError> {
            let slices: Vec<ArrayRef> =
                parts.iter().map(|&(b, from, n)| pick(&self.held[b]).slice(from, n)).collect();
            match slices.as_slice() {
                [one] => Ok(Arc::clone(one)),
                many => {
                    let refs: Vec<&dyn Array> = many.iter().map(|a| a.as_ref()).collect();
                    concat(&refs).map_err(internal)
                }
            }
        };
        let mut arrays: Vec<ArrayRef> = Vec::with_capacity(4 + sensors.len());
        arrays.push(gather(&|d| d.id.as_ref())?);
        arrays.push(match columns.label {
            Some(_) => gather(&|d| d.label.as_deref().unwrap_or(d.id.as_ref()))?,
            None => Arc::new(StringArray::from_iter_values(std::iter::repeat_n("", rows))),
        });
        let mut split = StringBuilder::with_capacity(rows, 0);
        for object in &objects {
            match object.split {
                Some(s) => (0..object.rows).for_each(|_| split.append_value(s.as_str())),
                None => split.append_nulls(object.rows),
            }
        }
        arrays.push(Arc::new(split.finish()));
        arrays.push(gather(&|d| d.time.as_ref())?);
        for s in 0..sensors.len() {
            let values = gather(&|d| match &d.sensors[s] {
                SensorColumn::Number(a) => a as &dyn Array,
                SensorColumn::Text(a) => a as &dyn Array,
            })?;
            let values = values.as_primitive::<arrow::datatypes::Float64Type>();
            // A non-finite reading (NaN: the check refused infinities) is stored as missing. A
            // column without one keeps its nulls: building the mask of every value anyway was
            // a tenth of the reading thread's time in an import of a table.
            let nulls = if any_value(values.values(), |x| !x.is_finite()) {
                let finite =
                    BooleanBuffer::collect_bool(values.len(), |i| values.value(i).is_finite());
                NullBuffer::union(values.nulls(), Some(&NullBuffer::new(finite)))
            } else {
                values.nulls().cloned()
            };
            let nulls = nulls.filter(|n| n.null_count() > 0);
            let array = Float64Array::try_new(values.values().clone(), nulls).map_err(internal)?;
            arrays.push(Arc::new(array));
        }
        let batch_out = RecordBatch::try_new(panel_schema(sensors), arrays).map_err(internal)?;
        for _ in 0..batch.min(self.held.len()) {
            self.held.pop_front();
        }
        self.scan_batch -= batch.min(self.scan_batch);
        self.cut = if self.held.is_empty() { 0 } else { row };
        Ok(PanelRows { batch: batch_out, objects })
    }
}

/// The batches with their wide text columns (`LargeUtf8`, `Utf8View`: what pandas and polars
/// export) cast to `Utf8` once, rather than by each of the two passes' [`decode`].
fn narrow_text(
    path: &Path,
    schema: &Schema,
    batches: Vec<RecordBatch>,
) -> Result<(Schema, Vec<RecordBatch>), SourceError> {
    let wide = |dt: &DataType| matches!(dt, DataType::LargeUtf8 | DataType::Utf8View);
    if !schema.fields().iter().any(|f| wide(f.data_type())) {
        return Ok((schema.clone(), batches));
    }
    let fields: Vec<arrow::datatypes::Field> = (schema.fields().iter())
        .map(|f| {
            if wide(f.data_type()) {
                f.as_ref().clone().with_data_type(DataType::Utf8)
            } else {
                f.as_ref().clone()
            }
        })
        .collect();
    let narrow = std::sync::Arc::new(Schema::new_with_metadata(fields, schema.metadata().clone()));
    let batches = batches
        .into_iter()
        .map(|batch| {
            let columns = (batch.columns().iter().zip(narrow.fields()))
                .map(|(array, field)| {
                    narrow_large_text(array)
                        .unwrap_or_else(|| cast(array, field.data_type()))
                        .map_err(|e| {
                            let message = format!("column '{}': {e}", field.name());
                            SourceError::invalid(Location::file(path), message)
                        })
                })
                .collect::<Result<Vec<_>, _>>()?;
            RecordBatch::try_new(std::sync::Arc::clone(&narrow), columns)
                .map_err(|e| arrow_error(path, e))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((narrow.as_ref().clone(), batches))
}

/// `array` as 32-bit-offset text when it is 64-bit-offset text (pandas' strings through
/// pyarrow, DuckDB's): its text and nulls shared, only the offsets narrowed in one pass, which
/// Arrow's cast does offset by offset (an import of a 100 000-object pandas DataFrame spent a
/// fifth of its time there). `None` for any other array; an error when the text is longer than
/// 32-bit offsets reach.
fn narrow_large_text(array: &ArrayRef) -> Option<Result<ArrayRef, arrow::error::ArrowError>> {
    let large = array.as_any().downcast_ref::<arrow::array::LargeStringArray>()?;
    let offsets = large.value_offsets();
    if offsets.last().is_some_and(|&end| end > i64::from(i32::MAX)) {
        return Some(Err(arrow::error::ArrowError::ComputeError(
            "more than 2 GiB of text in one batch".into(),
        )));
    }
    let narrow: Vec<i32> = offsets.iter().map(|&o| o as i32).collect();
    let narrowed = StringArray::try_new(
        arrow::buffer::OffsetBuffer::new(narrow.into()),
        large.values().clone(),
        large.nulls().cloned(),
    );
    Some(narrowed.map(|a| Arc::new(a) as ArrayRef))
}

/// Validates a long-layout stream (`path` names it; `batches` reads it from the start, as
/// often as asked): finds the key columns, checks every row and returns the columns, the
/// sensors, the number of objects, and whether the input is in the stored layout already
/// ([`FastScan`]: then it streams as columns).
///
/// A table whose sensors are all numeric and undeclared is checked column by column first
/// ([`FastScan`]); anything that scan cannot vouch for is checked again row by row
/// ([`LongScan`]), which finds the first problem in row order and says it as it always has.
///
/// `in_memory` holds the batches when they are in memory (a DataFrame): the column-by-column
/// check then runs on two threads ([`fast_scan_halves`]).
fn validate<I>(
    path: &Path,
    schema: &Schema,
    batches: impl Fn() -> Result<I, SourceError>,
    in_memory: Option<&[RecordBatch]>,
    options: &ImportOptions,
) -> Result<(KeyColumns, Vec<SensorMeta>, usize, bool), SourceError>
where
    I: Iterator<Item = Result<RecordBatch, SourceError>>,
{
    let columns = find_columns(path, schema, options)?;
    let declared = declarations(path, schema, &columns, options)?;
    let names: Vec<String> =
        columns.sensors.iter().map(|&i| schema.field(i).name().clone()).collect();
    let numeric = columns.sensors.iter().all(|&i| !is_text(schema.field(i).data_type()));
    if numeric && declared.discrete.is_empty() {
        let label_optional = options.label_optional;
        let vouched =
            match in_memory.and_then(|b| fast_scan_halves(path, b, &columns, label_optional)) {
                Some(vouched) => vouched,
                None => (|| {
                    fast_scan(path, batches().ok()?, &columns, label_optional)
                        .map(|(objects, _)| objects)
                })(),
            };
        if let Some(objects) = vouched {
            let sensors = names.iter().map(SensorMeta::continuous).collect();
            return Ok((columns, sensors, objects, true));
        }
    }
    let mut scan = LongScan::new(path, names, &declared)?;
    let mut row_number = 0u64;
    for batch in batches()? {
        let batch = batch?;
        let decoded = decode(path, &batch, &columns)?;
        // One buffer of cells a batch, refilled for every row.
        let mut cells = Vec::with_capacity(columns.sensors.len());
        for r in 0..batch.num_rows() {
            row_number += 1;
            let pos = RowPos::Row(row_number);
            let row = decoded.row(r, pos);
            decoded.cells(path, r, pos, schema, &columns, &mut cells)?;
            scan.row(&row, cells.drain(..))?;
        }
    }
    let (sensors, objects) = scan.finish()?;
    Ok((columns, sensors, objects, false))
}

/// [`FastScan`] over `batches` in order: the objects and their ids' fingerprints, when it
/// vouches for the whole.
fn fast_scan(
    path: &Path,
    batches: impl Iterator<Item = Result<RecordBatch, SourceError>>,
    columns: &KeyColumns,
    label_optional: bool,
) -> Option<(usize, IdFingerprints)> {
    let mut scan = FastScan::new(label_optional);
    for batch in batches {
        let decoded = decode(path, &batch.ok()?, columns).ok()?;
        scan.batch(&decoded).then_some(())?;
    }
    scan.finish()
}

/// Rows below which a table in memory is checked on one thread: two cost more than they save.
const HALVES_MIN_ROWS: usize = 1 << 16;
/// Rows past the middle searched for the end of an object to cut at.
const HALVES_CUT_WINDOW: usize = 1 << 16;

/// [`FastScan`] over a table in memory on two threads: `Some(objects)` or `Some(None)` (what
/// the scan over the whole table would answer), or `None` when the table is too small to be
/// worth it or no object ends near its middle (then the caller scans it whole).
///
/// The rows are cut where the object id changes at or after the middle, and each half is
/// scanned as a table of its own: the halves vouch for the whole exactly when each does and
/// no id (fingerprint) is in both. Every check of the scan is within an object except that an
/// id must not come back after another: within a half the half's scan finds that, across the
/// cut (where one object ends and another begins) an id in both halves is such a repeat.
fn fast_scan_halves(
    path: &Path,
    batches: &[RecordBatch],
    columns: &KeyColumns,
    label_optional: bool,
) -> Option<Option<usize>> {
    let rows: usize = batches.iter().map(RecordBatch::num_rows).sum();
    if rows < HALVES_MIN_ROWS {
        return None;
    }
    // The batch holding the middle row, and the middle's row within it (at least 1, so that
    // the row before it is in the same batch).
    let (mut i, mut middle) = (0, rows / 2);
    while middle >= batches[i].num_rows() {
        middle -= batches[i].num_rows();
        i += 1;
    }
    let batch = &batches[i];
    let start = middle.max(1) - 1;
    let window = batch
        .column(columns.id)
        .slice(start, (batch.num_rows() - start).min(HALVES_CUT_WINDOW + 1));
    // The ids as the scan reads them (decoded as `decode` does), only the id column.
    let ids = cast_column(&window, &DataType::Utf8).ok()?;
    let ids = ids.as_string::<i32>();
    let change = (1..ids.len()).find(|&k| ids.value(k) != ids.value(k - 1))?;
    let cut = start + change;
    let mut first: Vec<RecordBatch> = batches[..i].to_vec();
    first.push(batch.slice(0, cut));
    let mut second = vec![batch.slice(cut, batch.num_rows() - cut)];
    second.extend_from_slice(&batches[i + 1..]);
    let scan = |part: &[RecordBatch]| {
        fast_scan(path, part.iter().cloned().map(Ok), columns, label_optional)
    };
    let (a, b) = std::thread::scope(|scope| {
        let a = std::thread::Builder::new()
            .name("import-check".into())
            .spawn_scoped(scope, || scan(&first))
            .ok()?;
        let b = scan(&second);
        Some((a.join().ok()?, b))
    })?;
    Some(match (a, b) {
        (Some((a, a_ids)), Some((b, b_ids))) if a_ids.is_disjoint(&b_ids) => Some(a + b),
        _ => None,
    })
}

/// The first pass over a table whose sensors are all numeric and undeclared, column by
/// column: it vouches for the table when every object's rows are together, in increasing
/// `t`, with one id, label and split (written alike on all its rows), at least one reading,
/// no infinite value and no null key, which is what [`LongScan`] accepts, and what the
/// stored layout is. It is stricter than [`LongScan`] (a table in another order, or with
/// nulls where [`LongScan`] reads empty text, is not vouched for), never looser: what it
/// does not vouch for, [`LongScan`] checks again row by row, and what it vouches for streams
/// as columns ([`ParquetSource::next_rows`]).
#[derive(Debug)]
struct FastScan {
    label_optional: bool,
    /// Each finished object's id, as a fingerprint. One met again (the same id, or two ids by
    /// chance) is not vouched for: [`LongScan`] then compares the ids themselves.
    finished: IdFingerprints,
    current: Option<FastObject>,
    /// The last finished object, whose text buffers the next one reuses (no allocation an
    /// object).
    spare: Option<FastObject>,
    objects: usize,
}

#[derive(Debug)]
struct FastObject {
    id: String,
    label: String,
    split: Option<String>,
    last_t: f64,
    readings: bool,
}

impl FastScan {
    fn new(label_optional: bool) -> Self {
        FastScan {
            label_optional,
            finished: IdFingerprints::default(),
            current: None,
            spare: None,
            objects: 0,
        }
    }

    /// Checks one decoded batch; `false` when it cannot vouch for it.
    fn batch(&mut self, decoded: &Decoded) -> bool {
        let ids = decoded.id.as_string::<i32>();
        let labels = decoded.label.as_ref().map(|a| a.as_string::<i32>());
        let splits = decoded.split.as_ref().map(|a| a.as_string::<i32>());
        let t = decoded.time.as_primitive::<Float64Type>();
        if ids.null_count() > 0
            || labels.is_some_and(|l| l.null_count() > 0)
            || (labels.is_none() && !self.label_optional)
            || t.null_count() > 0
            || any_value(t.values(), |t| !t.is_finite())
        {
            return false;
        }
        let mut sensors = Vec::with_capacity(decoded.sensors.len());
        for column in &decoded.sensors {
            match column {
                // Infinities are refused; one under a null is not, but is not vouched for.
                SensorColumn::Number(a) if !any_value(a.values(), f64::is_infinite) => {
                    sensors.push(a)
                }
                _ => return false,
            }
        }
        for r in 0..ids.len() {
            let id = ids.value(r);
            let label = labels.map_or("", |l| l.value(r));
            let split = splits.map(|s| if s.is_null(r) { "" } else { s.value(r) });
            let tr = t.value(r);
            match self.current.as_mut() {
                Some(c) if c.id == id => {
                    // Times are finite (checked above): not increasing is `<=`.
                    if c.label != label || c.split.as_deref() != split || tr <= c.last_t {
                        return false;
                    }
                    c.last_t = tr;
                }
                _ => {
                    let bad_split = split.is_some_and(|s| {
                        let s = s.trim();
                        !s.is_empty() && Split::parse(s).is_none()
                    });
                    if !self.end_object()
                        || id.trim().is_empty()
                        || (!self.label_optional && label.trim().is_empty())
                        || bad_split
                        || self.finished.contains(id)
                    {
                        return false;
                    }
                    let mut next = self.spare.take().unwrap_or_else(|| FastObject {
                        id: String::new(),
                        label: String::new(),
                        split: None,
                        last_t: tr,
                        readings: false,
                    });
                    refill(&mut next.id, id);
                    refill(&mut next.label, label);
                    match (split, next.split.as_mut()) {
                        (None, _) => next.split = None,
                        (Some(s), Some(buffer)) => refill(buffer, s),
                        (Some(s), None) => next.split = Some(s.to_string()),
                    }
                    next.last_t = tr;
                    next.readings = false;
                    self.current = Some(next);
                }
            }
            if let Some(c) = self.current.as_mut()
                && !c.readings
            {
                c.readings = sensors.iter().any(|a| a.is_valid(r) && !a.value(r).is_nan());
            }
        }
        true
    }

    /// Ends the object the scan is in; `false` when it has no reading.
    fn end_object(&mut self) -> bool {
        let Some(object) = self.current.take() else { return true };
        if !object.readings {
            return false;
        }
        self.finished.insert(&object.id);
        self.spare = Some(object);
        self.objects += 1;
        true
    }

    /// The number of objects and their ids' fingerprints, when the scan vouches for the whole
    /// table.
    fn finish(mut self) -> Option<(usize, IdFingerprints)> {
        (self.end_object() && self.objects > 0).then_some((self.objects, self.finished))
    }
}

/// Whether `test` holds for any of `values`: in blocks the compiler vectorises, stopping at
/// the first block with one (`Iterator::any` tests and branches value by value).
fn any_value(values: &[f64], test: impl Fn(f64) -> bool) -> bool {
    values.chunks(1024).any(|block| block.iter().fold(false, |found, &x| found | test(x)))
}

/// `buffer` holding `text` (its allocation reused).
fn refill(buffer: &mut String, text: &str) {
    buffer.clear();
    buffer.push_str(text);
}

fn open_reader(path: &Path) -> Result<(Schema, ParquetRecordBatchReader), SourceError> {
    let file =
        File::open(path).map_err(|source| SourceError::Io { path: path.to_path_buf(), source })?;
    let size = file
        .metadata()
        .map_err(|source| SourceError::Io { path: path.to_path_buf(), source })?
        .len();
    guarded(path, || {
        let builder = ParquetRecordBatchReaderBuilder::try_new(file)
            .map_err(|source| SourceError::Parquet { path: path.to_path_buf(), source })?;
        check_chunks(path, builder.metadata(), size)?;
        let schema = builder.schema().as_ref().clone();
        let reader = builder
            .with_batch_size(BATCH_ROWS)
            .build()
            .map_err(|source| SourceError::Parquet { path: path.to_path_buf(), source })?;
        Ok((schema, reader))
    })
}

/// A Parquet decoding error of `path` with `message`.
fn unreadable(path: &Path, message: String) -> SourceError {
    SourceError::Parquet {
        path: path.to_path_buf(),
        source: parquet::errors::ParquetError::General(message),
    }
}

/// Refuses column chunks that lie outside the file: the decoder panics on a negative offset
/// or size (`ColumnChunkMetaData::byte_range`) instead of returning an error.
fn check_chunks(path: &Path, metadata: &ParquetMetaData, size: u64) -> Result<(), SourceError> {
    for (g, group) in metadata.row_groups().iter().enumerate() {
        for column in group.columns() {
            let start = column.dictionary_page_offset().unwrap_or(column.data_page_offset());
            let length = column.compressed_size();
            let inside = u64::try_from(start)
                .ok()
                .zip(u64::try_from(length).ok())
                .and_then(|(start, length)| start.checked_add(length))
                .is_some_and(|end| end <= size);
            if !inside {
                return Err(unreadable(
                    path,
                    format!(
                        "row group {g}, column '{}': its data ({length} bytes at offset {start}) \
                         lies outside the file ({size} bytes)",
                        column.column_path().string()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Runs a call into the Parquet decoder, turning a panic into an error: the decoder panics on
/// some malformed files, and bad input must be an error naming the file, never a crash. The
/// known cases are checked before (see [`check_chunks`]), so that no panic message is printed.
fn guarded<T>(
    path: &Path,
    call: impl FnOnce() -> Result<T, SourceError>,
) -> Result<T, SourceError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(call)).unwrap_or_else(|payload| {
        let what = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("a panic");
        Err(unreadable(path, format!("the decoder failed: {what}")))
    })
}

fn arrow_error(path: &Path, e: arrow::error::ArrowError) -> SourceError {
    SourceError::Arrow { path: path.to_path_buf(), source: e }
}

fn find_columns(
    path: &Path,
    schema: &Schema,
    options: &ImportOptions,
) -> Result<KeyColumns, SourceError> {
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    let mut seen = HashSet::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        let problem = if name.trim().is_empty() {
            format!("column {} has no name", i + 1)
        } else if !seen.insert(*name) {
            format!("the file names column '{name}' twice")
        } else {
            continue;
        };
        return Err(SourceError::invalid(Location::file(path), problem));
    }
    let columns = KeyColumns::find(&names, options, &Location::file(path), "the file")?;
    for &i in &columns.sensors {
        let dt = schema.field(i).data_type();
        if !(dt.is_numeric() || is_text(dt)) {
            return Err(SourceError::invalid(
                Location::file(path),
                format!(
                    "sensor column '{}' has type {dt}; a sensor is numeric (continuous) or text \
                     (discrete)",
                    names[i]
                ),
            ));
        }
    }
    Ok(columns)
}

fn is_text(dt: &DataType) -> bool {
    match dt {
        DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => true,
        DataType::Dictionary(_, value) => is_text(value),
        _ => false,
    }
}

/// The user's declarations plus the states that dfr's own files carry in their metadata.
fn declarations(
    path: &Path,
    schema: &Schema,
    columns: &KeyColumns,
    options: &ImportOptions,
) -> Result<ImportOptions, SourceError> {
    let mut declared = options.clone();
    let sensor_schema =
        Schema::new(columns.sensors.iter().map(|&i| schema.field(i).clone()).collect::<Vec<_>>());
    let sensors = sensors_from_schema(&sensor_schema)
        .map_err(|m| SourceError::invalid(Location::file(path), m))?;
    for sensor in sensors {
        if let SensorKind::Discrete { states } = sensor.kind
            && !states.is_empty()
            && declared.declared(&sensor.name).is_none()
        {
            declared.discrete.push(DiscreteDeclaration { name: sensor.name, states: Some(states) });
        }
    }
    Ok(declared)
}

/// `array` as `to`: [`cast`], but integers to `Float64` by a plain `as` over the values
/// (what `cast` does too, one value at a time through `num_traits`: 40 % of a table's check
/// went there, casting an integer `t`). The values and nulls are `cast`'s.
fn cast_column(array: &ArrayRef, to: &DataType) -> Result<ArrayRef, arrow::error::ArrowError> {
    use arrow::compute::kernels::arity::unary;
    use arrow::datatypes::{Int32Type, Int64Type};
    Ok(match (array.data_type(), to) {
        (DataType::Int64, DataType::Float64) => {
            Arc::new(unary::<Int64Type, _, Float64Type>(array.as_primitive(), |v| v as f64))
        }
        (DataType::Int32, DataType::Float64) => {
            Arc::new(unary::<Int32Type, _, Float64Type>(array.as_primitive(), f64::from))
        }
        _ => cast(array, to)?,
    })
}

fn decode(path: &Path, batch: &RecordBatch, columns: &KeyColumns) -> Result<Decoded, SourceError> {
    let to = |i: usize, dt: &DataType| {
        cast_column(batch.column(i), dt).map_err(|e| {
            let name = batch.schema().field(i).name().clone();
            SourceError::invalid(Location::file(path), format!("column '{name}': {e}"))
        })
    };
    let sensors = columns
        .sensors
        .iter()
        .map(|&i| {
            let dt = batch.schema().field(i).data_type().clone();
            Ok(if is_text(&dt) {
                SensorColumn::Text(to(i, &DataType::Utf8)?.as_string::<i32>().clone())
            } else {
                SensorColumn::Number(
                    to(i, &DataType::Float64)?.as_primitive::<Float64Type>().clone(),
                )
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Decoded {
        id: to(columns.id, &DataType::Utf8)?,
        label: columns.label.map(|i| to(i, &DataType::Utf8)).transpose()?,
        split: columns.split.map(|i| to(i, &DataType::Utf8)).transpose()?,
        time: to(columns.time, &DataType::Float64)?,
        sensors,
    })
}

impl Decoded {
    fn row(&self, r: usize, pos: RowPos) -> LongRow<'_> {
        fn text(a: &ArrayRef, r: usize) -> &str {
            let s = a.as_string::<i32>();
            if s.is_null(r) { "" } else { s.value(r) }
        }
        let time = self.time.as_primitive::<Float64Type>();
        LongRow {
            pos,
            id: text(&self.id, r),
            label: self.label.as_ref().map_or("", |a| text(a, r)),
            split: self.split.as_ref().map(|a| text(a, r)),
            t: (!time.is_null(r)).then(|| time.value(r)),
        }
    }

    /// Fills `cells` with row `r`'s sensor cells, refusing an infinite value.
    fn cells<'a>(
        &'a self,
        path: &Path,
        r: usize,
        pos: RowPos,
        schema: &Schema,
        columns: &KeyColumns,
        cells: &mut Vec<Cell<'a>>,
    ) -> Result<(), SourceError> {
        cells.clear();
        for (column, &i) in self.sensors.iter().zip(&columns.sensors) {
            let cell = trusted_cell(column, r);
            if matches!(cell, Cell::Missing) && is_infinite(column, r) {
                return Err(error_at(
                    path,
                    pos,
                    format!(
                        "sensor '{}' holds an infinite value; a missing reading is null or NaN",
                        schema.field(i).name()
                    ),
                ));
            }
            cells.push(cell);
        }
        Ok(())
    }
}

fn is_infinite(column: &SensorColumn, r: usize) -> bool {
    match column {
        SensorColumn::Number(a) => !a.is_null(r) && a.value(r).is_infinite(),
        SensorColumn::Text(_) => false,
    }
}

/// A cell of a decoded sensor column: null and non-finite numbers are missing.
fn trusted_cell(column: &SensorColumn, r: usize) -> Cell<'_> {
    match column {
        SensorColumn::Number(values) => {
            let x = values.value(r);
            if values.is_null(r) || !x.is_finite() { Cell::Missing } else { Cell::Number(x) }
        }
        SensorColumn::Text(s) if !s.is_null(r) && !s.value(r).is_empty() => {
            Cell::Text(std::borrow::Cow::Borrowed(s.value(r)))
        }
        SensorColumn::Text(_) => Cell::Missing,
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{Float64Array, Int64Array, StringArray};
    use arrow::datatypes::Field;
    use parquet::arrow::ArrowWriter;

    use super::*;
    use crate::panel::{PanelBatchBuilder, Series, Split};

    /// Integers cast to `Float64` by [`cast_column`] are `cast`'s values and nulls, past
    /// 2^53 too (where `as` rounds as `num_traits` does).
    #[test]
    fn integer_columns_cast_as_arrow_casts_them() {
        let big = (1i64 << 53) + 1;
        let columns: [ArrayRef; 2] = [
            Arc::new(Int64Array::from(vec![Some(1), None, Some(-7), Some(big), Some(i64::MIN)])),
            Arc::new(arrow::array::Int32Array::from(vec![Some(3), None, Some(i32::MAX)])),
        ];
        for column in columns {
            let fast = cast_column(&column, &DataType::Float64).expect("casts");
            let slow = cast(&column, &DataType::Float64).expect("casts");
            assert_eq!(fast.as_ref(), slow.as_ref());
        }
    }

    fn write_batch(path: &Path, batch: &RecordBatch) {
        let file = File::create(path).expect("create");
        let mut writer = ArrowWriter::try_new(file, batch.schema(), None).expect("writer");
        writer.write(batch).expect("write");
        writer.close().expect("close");
    }

    #[test]
    fn reads_a_foreign_long_table_with_int_ids() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("x.parquet");
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Int64, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("t", DataType::Int64, false),
            Field::new("v", DataType::Float64, true),
            Field::new("g", DataType::Utf8, true),
        ]));
        let batch = RecordBatch::try_new(
            schema,
            vec![
                Arc::new(Int64Array::from(vec![7, 7, 8])),
                Arc::new(StringArray::from(vec!["a", "a", "b"])),
                Arc::new(Int64Array::from(vec![1, 0, 0])),
                Arc::new(Float64Array::from(vec![Some(2.0), None, Some(f64::NAN)])),
                Arc::new(StringArray::from(vec![Some("on"), Some("off"), Some("on")])),
            ],
        )
        .expect("batch");
        write_batch(&path, &batch);
        let mut source = ParquetSource::open(&path, &ImportOptions::default()).expect("valid");
        assert_eq!(source.sensors()[1], SensorMeta::discrete("g", ["off", "on"]));
        let a = source.next_object().expect("reads").expect("one object");
        assert_eq!(a.id, "7");
        assert_eq!(a.t, vec![0.0, 1.0]);
        assert_eq!(a.series[1], Series::Discrete(vec![Some(0), Some(1)]));
        let b = source.next_object().expect("reads").expect("two objects");
        assert_eq!(b.id, "8");
        assert!(source.next_object().expect("reads").is_none());
    }

    #[test]
    fn round_trips_a_panel_written_by_dfr() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("p.parquet");
        let sensors = vec![SensorMeta::continuous("h"), SensorMeta::discrete("g", ["z", "a"])];
        let object = RecordedObject {
            id: "o".into(),
            label: "lift".into(),
            split: Some(Split::Test),
            t: vec![0.0, 0.5],
            series: vec![
                Series::Continuous(vec![1.5, f64::NAN]),
                Series::Discrete(vec![Some(1), Some(0)]),
            ],
        };
        let mut builder = PanelBatchBuilder::new(&sensors);
        builder.push(&object);
        write_batch(&path, &builder.finish());
        for mut source in [
            ParquetSource::open(&path, &ImportOptions::default()).expect("valid"),
            ParquetSource::open_trusted(&path).expect("valid"),
        ] {
            assert_eq!(source.sensors(), &sensors[..], "declared state order survives");
            let back = source.next_object().expect("reads").expect("object");
            assert_eq!(back.series[1], object.series[1]);
            assert_eq!(back.split, Some(Split::Test));
            assert_eq!(back.t, object.t);
        }
    }

    /// A long table of `objects` (each id's rows, in order) of `length` readings each, as two
    /// batches cut at `split` rows, with `edit` applied to its (id, t) rows first.
    fn long_table(
        objects: usize,
        length: usize,
        split: usize,
        edit: impl Fn(&mut Vec<(String, i64)>),
    ) -> (Vec<RecordBatch>, KeyColumns) {
        let mut rows: Vec<(String, i64)> = (0..objects)
            .flat_map(|o| (0..length).map(move |t| (format!("o{o}"), t as i64)))
            .collect();
        edit(&mut rows);
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("t", DataType::Int64, false),
            Field::new("v", DataType::Float64, true),
        ]));
        let batch = RecordBatch::try_new(
            Arc::clone(&schema),
            vec![
                Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.0.as_str()))),
                Arc::new(StringArray::from_iter_values(rows.iter().map(|_| "c"))),
                Arc::new(Int64Array::from_iter_values(rows.iter().map(|r| r.1))),
                Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.1 as f64))),
            ],
        )
        .expect("batch");
        let columns =
            find_columns(Path::new("t"), &schema, &ImportOptions::default()).expect("keys");
        let split = split.min(batch.num_rows());
        (vec![batch.slice(0, split), batch.slice(split, batch.num_rows() - split)], columns)
    }

    /// The check on two threads answers what the check of the whole table does: for a table
    /// in the stored layout, and for tables that break it at the cut or away from it.
    #[test]
    fn the_check_in_halves_answers_as_the_whole_check() {
        let n = 10_000;
        let length = 20;
        let whole = |batches: &[RecordBatch], columns: &KeyColumns| {
            fast_scan(Path::new("t"), batches.iter().cloned().map(Ok), columns, false)
                .map(|(objects, _)| objects)
        };
        let middle = n * length / 2;
        type Edit = Box<dyn Fn(&mut Vec<(String, i64)>)>;
        let cases: Vec<(&str, Edit, Option<usize>)> = vec![
            ("stored layout", Box::new(|_| {}), Some(n)),
            // The first object's id again, after the middle.
            ("repeat across the cut", Box::new(move |r| r[middle + 100].0 = "o0".into()), None),
            // The object after the cut takes the id of the one before it.
            (
                "the id before the cut again after it",
                Box::new(move |r| {
                    let before = r[middle - 1].0.clone();
                    let at = (middle..r.len()).find(|&k| r[k].0 != before).expect("a change");
                    for row in r.iter_mut().skip(at + length).take(length) {
                        row.0 = before.clone();
                    }
                }),
                None,
            ),
            ("repeat within a half", Box::new(move |r| r[5 * length].0 = "o1".into()), None),
            ("time going back after the cut", Box::new(move |r| r[middle + 3].1 = -1), None),
            (
                "an object spanning the middle",
                Box::new(move |r| {
                    for row in r.iter_mut().skip(middle - 7).take(length) {
                        row.0 = "long".into();
                    }
                }),
                None,
            ),
        ];
        for (name, edit, expected) in cases {
            for split in [middle - 5, 3, n * length] {
                let (batches, columns) = long_table(n, length, split, &edit);
                let once = whole(&batches, &columns);
                let halves = fast_scan_halves(Path::new("t"), &batches, &columns, false);
                assert_eq!(halves, Some(once), "{name}, batches cut at {split}");
                if name == "stored layout" {
                    assert_eq!(once, expected, "{name}");
                }
            }
        }
        // One object spanning the whole table has no cut: the caller scans it whole.
        let (batches, columns) = long_table(1, 1 << 17, 5, |_| {});
        assert_eq!(fast_scan_halves(Path::new("t"), &batches, &columns, false), None);
    }

    /// 64-bit-offset text narrows to the same values and nulls, sliced or not.
    #[test]
    fn large_text_narrows_to_the_same_values() {
        use arrow::array::LargeStringArray;
        let values = vec![Some("ab"), None, Some("c"), Some("dé"), Some("")];
        let large: ArrayRef = Arc::new(LargeStringArray::from(values.clone()));
        for (offset, len) in [(0, 5), (1, 3), (2, 3), (5, 0)] {
            let narrow =
                narrow_large_text(&large.slice(offset, len)).expect("large").expect("fits");
            let expected = StringArray::from(values[offset..offset + len].to_vec());
            assert_eq!(narrow.as_string::<i32>(), &expected, "slice {offset}..+{len}");
        }
        let already: ArrayRef = Arc::new(StringArray::from(vec!["a"]));
        assert!(narrow_large_text(&already).is_none());
    }

    /// pandas exports text as `LargeUtf8`: such a table reads as its `Utf8` twin does, and is
    /// refused with the same messages.
    #[test]
    fn a_table_with_wide_text_columns_reads_as_its_narrow_twin() {
        use arrow::array::LargeStringArray;
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::LargeUtf8, false),
            Field::new("label", DataType::LargeUtf8, false),
            Field::new("t", DataType::Int64, false),
            Field::new("v", DataType::Float64, true),
            Field::new("g", DataType::LargeUtf8, true),
        ]));
        let table = |t: Vec<i64>| {
            let batch = RecordBatch::try_new(
                Arc::clone(&schema),
                vec![
                    Arc::new(LargeStringArray::from(vec!["a", "a", "b"])),
                    Arc::new(LargeStringArray::from(vec!["x", "x", "y"])),
                    Arc::new(Int64Array::from(t)),
                    Arc::new(Float64Array::from(vec![Some(2.0), None, Some(1.0)])),
                    Arc::new(LargeStringArray::from(vec![Some("on"), Some("off"), None])),
                ],
            )
            .expect("batch");
            ParquetSource::from_memory(
                &schema,
                vec![batch],
                "the DataFrame",
                &ImportOptions::default(),
            )
        };
        let mut source = table(vec![2, 1, 5]).expect("valid");
        assert_eq!(source.sensors()[1], SensorMeta::discrete("g", ["off", "on"]));
        let a = source.next_object().expect("reads").expect("one object");
        assert_eq!((a.id.as_str(), a.label.as_str(), a.t.clone()), ("a", "x", vec![1.0, 2.0]));
        assert_eq!(a.series[1], Series::Discrete(vec![Some(0), Some(1)]));
        let b = source.next_object().expect("reads").expect("two objects");
        assert_eq!((b.id.as_str(), b.series[1].clone()), ("b", Series::Discrete(vec![None])));
        assert!(source.next_object().expect("reads").is_none());
        let e = table(vec![1, 1, 5]).expect_err("t repeats").to_string();
        assert!(e.contains("the DataFrame") && e.contains("two readings at t = 1"), "{e}");
    }

    /// A table in the stored layout streams as columns: the same batches, cut at the same
    /// objects, as its objects fed one by one to the panel builder; objects span the input's
    /// batches, readings are missing as null and as NaN, the split is read as written.
    #[test]
    fn a_table_in_the_stored_layout_streams_as_its_objects_would() {
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("split", DataType::Utf8, true),
            Field::new("t", DataType::Int64, false),
            Field::new("v", DataType::Float64, true),
            Field::new("w", DataType::Int32, true),
        ]));
        let batch = |from: usize, to: usize| {
            let object = |r: usize| r / 3 + r / 7;
            let ids: Vec<String> = (from..to).map(|r| format!("o{}", object(r))).collect();
            let labels: Vec<String> = (from..to).map(|r| format!("c{}", object(r) % 2)).collect();
            let splits: Vec<Option<&str>> =
                (from..to).map(|r| [Some("train"), Some(" Test"), None][object(r) % 3]).collect();
            let t: Vec<i64> = (from..to).map(|r| r as i64).collect();
            let v: Vec<Option<f64>> = (from..to)
                .map(|r| match r % 5 {
                    0 => None,
                    1 => Some(f64::NAN),
                    _ => Some(r as f64 / 3.0),
                })
                .collect();
            let w: Vec<Option<i32>> =
                (from..to).map(|r| (r % 5 != 2).then_some(r as i32)).collect();
            RecordBatch::try_new(
                Arc::clone(&schema),
                vec![
                    Arc::new(StringArray::from(ids)),
                    Arc::new(StringArray::from(labels)),
                    Arc::new(StringArray::from(splits)),
                    Arc::new(Int64Array::from(t)),
                    Arc::new(Float64Array::from(v)),
                    Arc::new(arrow::array::Int32Array::from(w)),
                ],
            )
            .expect("batch")
        };
        let cuts = [0, 5, 6, 20, 41, 42, 90];
        let batches: Vec<RecordBatch> = cuts.windows(2).map(|w| batch(w[0], w[1])).collect();
        let open = || {
            ParquetSource::from_memory(&schema, batches.clone(), "t", &ImportOptions::default())
                .expect("valid")
        };
        for min_rows in [1, 4, 9, 1000] {
            let mut columns = open();
            let mut by_rows = Vec::new();
            while let Some(rows) = columns.next_rows(min_rows).expect("columnar").expect("reads") {
                by_rows.push(rows);
            }
            let mut objects = open();
            let mut builder = PanelBatchBuilder::new(objects.sensors());
            let (mut expected, mut spans, mut all) = (Vec::new(), Vec::new(), Vec::new());
            while let Some(o) = objects.next_object().expect("reads") {
                builder.push(&o);
                spans.push(ObjectSpan {
                    id: o.id,
                    label: o.label,
                    split: o.split,
                    rows: o.t.len(),
                });
                if builder.rows() >= min_rows {
                    expected.push(builder.finish());
                    all.push(std::mem::take(&mut spans));
                }
            }
            if builder.rows() > 0 {
                expected.push(builder.finish());
                all.push(spans);
            }
            assert_eq!(by_rows.len(), expected.len(), "min_rows {min_rows}");
            for ((got, batch), spans) in by_rows.iter().zip(&expected).zip(&all) {
                assert_eq!(&got.batch, batch, "min_rows {min_rows}");
                assert_eq!(&got.objects, spans, "min_rows {min_rows}");
            }
        }
        // Out of time order: vouched for by the row-by-row check only, streamed as objects.
        let mut late = batches.clone();
        let mut columns = late[0].columns().to_vec();
        columns[3] = Arc::new(Int64Array::from(vec![4, 3, 2, 1, 0]));
        late[0] = RecordBatch::try_new(Arc::clone(&schema), columns).expect("batch");
        let mut source =
            ParquetSource::from_memory(&schema, late, "t", &ImportOptions::default()).expect("ok");
        assert!(source.next_rows(4).is_none());
    }

    #[test]
    fn truncated_file_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("t.parquet");
        let sensors = vec![SensorMeta::continuous("h")];
        let mut builder = PanelBatchBuilder::new(&sensors);
        builder.push(&RecordedObject {
            id: "o".into(),
            label: "l".into(),
            split: None,
            t: vec![0.0],
            series: vec![Series::Continuous(vec![1.0])],
        });
        write_batch(&path, &builder.finish());
        let bytes = std::fs::read(&path).expect("read");
        std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("truncate");
        let e = ParquetSource::open(&path, &ImportOptions::default()).expect_err("refused");
        assert!(e.to_string().contains("t.parquet") && e.to_string().contains("Parquet"), "{e}");
    }
}
