//! The one batches-to-objects reader, for every table kind: a stream of long tables (panel,
//! trends, features or predictions rows, grouped by object) read object by object.
//!
//! - [`WholeObjects`] re-groups the stream so that every batch holds whole objects, for stages
//!   that process a batch's objects together (in parallel, as the dFr miner does); with
//!   [`object_ranges`] a batch is cut into its objects.
//! - [`ObjectReader`] hands out one object at a time as an [`ObjectRows`] (its rows, id, label
//!   and split), checking what every kind promises: an `object_id` and a label on every row, one
//!   label and one split per object, and the rows of an object together.
//! - [`PanelObjects`] decodes a panel's objects into [`RecordedObject`]s (readings in time
//!   order, discrete sensors as state indices); [`TrendObjects`] gives each object's trends
//!   ([`ObjectTrends`]: per pair the values by t and the rows they came from).
//!
//! Memory holds at most one input batch plus one object, whatever the number of objects.

use std::collections::{HashMap, HashSet, VecDeque};
use std::hash::{BuildHasherDefault, Hasher};

use arrow::array::{Array, AsArray, RecordBatch, StringArray};
use arrow::compute::{cast, concat_batches};
use arrow::datatypes::{DataType, Float64Type, Int64Type, SchemaRef};
use arrow::error::ArrowError;

use crate::BatchReader;
use crate::metadata::TableKind;
use crate::panel::{
    META_STATES, PanelBatch, PanelSpan, RecordedObject, SensorKind, SensorMeta, Series, Split,
};
use crate::stage::StageError;

/// Batches of whole objects from a stream whose first column is `object_id` and whose rows are
/// grouped by object. An object split across input batches is joined; memory holds at most one
/// input batch plus one object.
pub struct WholeObjects {
    input: BatchReader,
    pending: Option<RecordBatch>,
    done: bool,
}

impl std::fmt::Debug for WholeObjects {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WholeObjects").field("done", &self.done).finish()
    }
}

impl WholeObjects {
    /// Wraps `input`.
    pub fn new(input: BatchReader) -> Self {
        WholeObjects { input, pending: None, done: false }
    }
}

impl Iterator for WholeObjects {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.done {
                return self.pending.take().map(Ok);
            }
            match self.input.next() {
                None => self.done = true,
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(batch)) if batch.num_rows() == 0 => {}
                Some(Ok(batch)) => {
                    let joined = match self.pending.take() {
                        Some(p) => match concat_batches(&batch.schema(), [&p, &batch]) {
                            Ok(j) => j,
                            Err(e) => return Some(Err(e)),
                        },
                        None => batch,
                    };
                    // Keep the last object back: it may continue in the next batch.
                    let ids = match cast(joined.column(0), &DataType::Utf8) {
                        Ok(ids) => ids,
                        Err(e) => return Some(Err(e)),
                    };
                    let ids = ids.as_string::<i32>();
                    let last = ids.value(joined.num_rows() - 1);
                    let mut cut = joined.num_rows();
                    while cut > 0 && ids.value(cut - 1) == last {
                        cut -= 1;
                    }
                    if cut == 0 {
                        self.pending = Some(joined);
                        continue;
                    }
                    self.pending = Some(joined.slice(cut, joined.num_rows() - cut));
                    return Some(Ok(joined.slice(0, cut)));
                }
            }
        }
    }
}

/// The row ranges `(start, end)` of the objects of a batch (runs of equal `object_id`).
pub fn object_ranges(batch: &RecordBatch) -> Result<Vec<(usize, usize)>, ArrowError> {
    let ids = cast(batch.column(0), &DataType::Utf8)?;
    let ids = ids.as_string::<i32>();
    let mut ranges = Vec::new();
    let mut start = 0;
    while start < batch.num_rows() {
        let mut end = start + 1;
        while end < batch.num_rows() && ids.value(end) == ids.value(start) {
            end += 1;
        }
        ranges.push((start, end));
        start = end;
    }
    Ok(ranges)
}

/// Column `i` of `batch` as Utf8 (any text type reads the same).
fn text(batch: &RecordBatch, i: usize) -> Result<StringArray, StageError> {
    let column = cast(batch.column(i), &DataType::Utf8)?;
    column.as_string_opt::<i32>().cloned().ok_or_else(|| {
        StageError::Input(format!("column '{}' is not text", batch.schema().field(i).name()))
    })
}

/// The rows of one object, with its keys: what [`ObjectReader`] hands out.
#[derive(Debug, Clone)]
pub struct ObjectRows {
    /// The object's identifier.
    pub id: String,
    /// Its class label.
    pub label: String,
    /// Its split (`train`, `test`), if it has one.
    pub split: Option<String>,
    /// Its rows (a slice of an input batch, in input order).
    pub batch: RecordBatch,
}

impl ObjectRows {
    /// Whether the object's split is `train` (the rows a fitted stage learns from).
    pub fn is_train(&self) -> bool {
        self.split.as_deref() == Some("train")
    }
}

/// One object at a time from a stream whose first three columns are `object_id, label, split`
/// and whose rows are grouped by object (every table kind). Errors name the object: a missing
/// `object_id` or label, a label or split that changes within an object, an object whose rows
/// come back after another object's.
pub struct ObjectReader {
    whole: WholeObjects,
    schema: SchemaRef,
    /// The batch being cut, its key columns as text, and its objects not yet handed out.
    current: Option<BatchObjects>,
    seen: IdFingerprints,
    failed: bool,
}

/// A set of object ids kept as 128-bit fingerprints ([`fingerprint`]) rather than as the ids
/// themselves: about 19 bytes an id instead of about 70 (the string, its heap block and the
/// table's slot), which at a million objects was some 50 MB for every stage reading a stream
/// (three in `dfr mine`). For the checks that refuse an object whose rows come back after
/// another's: two ids share a fingerprint only if both its hashes collide, so a check that
/// finds one either refuses a stream that may be good (naming the id) or looks again at the
/// ids themselves — never passes a bad one. The table hashes the fingerprints with
/// [`IdHasher`] (FxHash's multiply; the ids are the reader's own data, not an adversary's).
#[derive(Debug, Default)]
pub struct IdFingerprints(HashSet<u128, BuildHasherDefault<IdHasher>>);

impl IdFingerprints {
    /// Adds `id`: `false` when it was there already (or an id of the same fingerprint).
    pub fn insert(&mut self, id: &str) -> bool {
        self.0.insert(fingerprint(id))
    }

    /// Whether `id` (or an id of the same fingerprint) was added.
    pub fn contains(&self, id: &str) -> bool {
        self.0.contains(&fingerprint(id))
    }

    /// Whether no fingerprint is in both sets.
    pub fn is_disjoint(&self, other: &IdFingerprints) -> bool {
        self.0.is_disjoint(&other.0)
    }

    /// How many fingerprints are kept.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// An id's 128-bit fingerprint: FxHash's 64 bits beside SipHash-1-3's (std's `DefaultHasher`,
/// fixed keys) of its bytes. For the SipHash half alone, the chance that two of a million ids
/// share one is about 3 in 100 million.
fn fingerprint(id: &str) -> u128 {
    let mut fx = IdHasher::default();
    fx.write(id.as_bytes());
    let mut sip = std::hash::DefaultHasher::new();
    sip.write(id.as_bytes());
    (u128::from(fx.finish()) << 64) | u128::from(sip.finish())
}

/// FxHash (rustc's): a word at a time, rotate, xor, multiply; finished with MurmurHash3's
/// mixer so that the low bits (the hash table's bucket) depend on every byte.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct IdHasher(u64);

impl Hasher for IdHasher {
    fn write(&mut self, bytes: &[u8]) {
        const K: u64 = 0x51_7c_c1_b7_27_22_0a_95;
        let mut add = |word: u64| self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(K);
        let mut chunks = bytes.chunks_exact(8);
        for chunk in &mut chunks {
            let mut word = [0u8; 8];
            word.copy_from_slice(chunk);
            add(u64::from_le_bytes(word));
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mut word = [0u8; 8];
            word[..rest.len()].copy_from_slice(rest);
            add(u64::from_le_bytes(word) ^ ((rest.len() as u64) << 56));
        }
    }

    fn write_u8(&mut self, i: u8) {
        self.write(&[i]);
    }

    fn finish(&self) -> u64 {
        let mut h = self.0;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        h ^ (h >> 33)
    }
}

/// A batch of whole objects, its key columns, and the row ranges of its objects not yet handed
/// out.
pub(crate) type BatchObjects = (RecordBatch, KeyColumns, VecDeque<(usize, usize)>);

/// The key columns `object_id, label, split` of a batch, as text (cast once per batch).
#[derive(Debug, Clone)]
pub(crate) struct KeyColumns {
    pub(crate) ids: StringArray,
    pub(crate) labels: StringArray,
    pub(crate) splits: StringArray,
}

impl KeyColumns {
    fn of(batch: &RecordBatch) -> Result<Self, StageError> {
        Ok(KeyColumns { ids: text(batch, 0)?, labels: text(batch, 1)?, splits: text(batch, 2)? })
    }

    /// The id, label and split of the object at rows `start..end`, checked: an `object_id`
    /// and a label on every row, one label and one split, an id not `seen` before (it is
    /// added).
    fn object(
        &self,
        start: usize,
        end: usize,
        seen: &mut IdFingerprints,
    ) -> Result<(&str, &str, Option<&str>), StageError> {
        let KeyColumns { ids, labels, splits } = self;
        if (start..end).any(|r| ids.is_null(r)) {
            return Err(StageError::Input("a row has no object_id".into()));
        }
        let id = ids.value(start);
        if (start..end).any(|r| labels.is_null(r)) {
            return Err(StageError::Input(format!("object '{id}' has no label")));
        }
        let label = labels.value(start);
        if (start + 1..end).any(|r| labels.value(r) != label) {
            return Err(StageError::Input(format!("object '{id}' changes label within its rows")));
        }
        let split = |r: usize| (!splits.is_null(r)).then(|| splits.value(r));
        let first = split(start);
        if (start + 1..end).any(|r| split(r) != first) {
            return Err(StageError::Input(format!("object '{id}' changes split within its rows")));
        }
        if !seen.insert(id) {
            return Err(StageError::Input(format!(
                "object '{id}' appears again after other objects; the rows of one object must be \
                 together"
            )));
        }
        Ok((id, label, first))
    }
}

impl std::fmt::Debug for ObjectReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObjectReader").field("objects", &self.seen.len()).finish()
    }
}

impl ObjectReader {
    /// Reads the objects of `input`.
    pub fn new(input: BatchReader) -> Self {
        let schema = input.schema();
        ObjectReader {
            whole: WholeObjects::new(input),
            schema,
            current: None,
            seen: IdFingerprints::default(),
            failed: false,
        }
    }

    /// The input's schema.
    pub fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }

    fn next_object(&mut self) -> Option<Result<ObjectRows, StageError>> {
        loop {
            if let Some((batch, keys, ranges)) = self.current.as_mut() {
                if let Some((start, end)) = ranges.pop_front() {
                    return Some(keys.object(start, end, &mut self.seen).map(
                        |(id, label, split)| ObjectRows {
                            id: id.to_string(),
                            label: label.to_string(),
                            split: split.map(str::to_string),
                            batch: batch.slice(start, end - start),
                        },
                    ));
                }
                self.current = None;
            }
            match self.next_batch()? {
                Ok(current) => self.current = Some(current),
                Err(e) => return Some(Err(e)),
            }
        }
    }

    /// The next batch of whole objects with its key columns and its objects' row ranges.
    fn next_batch(&mut self) -> Option<Result<BatchObjects, StageError>> {
        let batch = match self.whole.next()? {
            Ok(b) => b,
            Err(e) => return Some(Err(e.into())),
        };
        let ranges = match object_ranges(&batch) {
            Ok(ranges) => ranges,
            Err(e) => return Some(Err(e.into())),
        };
        Some(KeyColumns::of(&batch).map(|keys| (batch, keys, ranges.into())))
    }

    /// The objects not yet handed out, as the rest of the current batch or the next batch:
    /// the batch, its key columns and the objects' row ranges (their keys not yet checked).
    /// `None` at the end or after an error.
    pub(crate) fn next_objects(&mut self) -> Option<Result<BatchObjects, StageError>> {
        loop {
            if self.failed {
                return None;
            }
            let item = match self.current.take() {
                Some(current) if !current.2.is_empty() => Some(Ok(current)),
                _ => self.next_batch(),
            };
            match item {
                None => return None,
                Some(Err(e)) => {
                    self.failed = true;
                    return Some(Err(e));
                }
                Some(Ok(current)) if current.2.is_empty() => {}
                Some(Ok(current)) => return Some(Ok(current)),
            }
        }
    }

    /// Checks the keys of the object at rows `start..end` of a batch with key columns `keys`
    /// (as [`ObjectReader`] does for every object it hands out) and remembers its id.
    pub(crate) fn check_keys<'k>(
        &mut self,
        keys: &'k KeyColumns,
        start: usize,
        end: usize,
    ) -> Result<(&'k str, &'k str, Option<&'k str>), StageError> {
        keys.object(start, end, &mut self.seen)
    }

    /// Ends the reader (after an error).
    pub(crate) fn fail(&mut self) {
        self.failed = true;
    }
}

impl Iterator for ObjectReader {
    type Item = Result<ObjectRows, StageError>;

    /// The next object; after an error the reader ends.
    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let item = self.next_object();
        if matches!(item, Some(Err(_))) {
            self.failed = true;
        }
        item
    }
}

/// The objects of a panel stream as [`RecordedObject`]s, or a batch of them at a time as a
/// [`PanelBatch`] ([`next_batch`](Self::next_batch), for stages that work column by column):
/// readings in time order (a `t` that goes back within an object is an error), continuous
/// sensors as `f64` (null and non-finite readings are NaN, missing), discrete (text) sensors as
/// indices into the states declared in their `dfr.states` field metadata (a value not among
/// them is an error naming the object and the sensor). Objects before an error are handed out
/// first; after it the reader ends.
///
/// Each input batch is decoded once, column by column; memory holds one input batch, its
/// decoded columns, and one object.
pub struct PanelObjects {
    objects: ObjectReader,
    sensors: Vec<SensorMeta>,
    /// For each discrete sensor, its states' indices by name.
    states: Vec<Option<HashMap<String, u32>>>,
    /// Whether each sensor's field declares its states (else they are taken as seen).
    declared: Vec<bool>,
    /// The decoded batch being handed out object by object, and its next object.
    current: Option<(PanelBatch, usize)>,
    /// An error met while decoding a batch, handed out after the objects before it.
    error: Option<StageError>,
}

impl std::fmt::Debug for PanelObjects {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PanelObjects").field("sensors", &self.sensors).finish()
    }
}

impl PanelObjects {
    /// Reads a panel stream; its schema must be a panel's. A discrete sensor whose field
    /// declares no states (`dfr.states`; every panel dfr writes declares them) takes its states
    /// in the order they are first seen, and [`sensors`](Self::sensors) lists those seen so far
    /// (through the batch being read).
    pub fn new(input: BatchReader) -> Result<Self, StageError> {
        let schema = input.schema();
        TableKind::Panel.check_schema(&schema).map_err(StageError::Input)?;
        let sensors = crate::panel::sensors_from_schema(&schema).map_err(StageError::Input)?;
        let states = sensors
            .iter()
            .map(|s| {
                s.kind.states().map(|states| {
                    states.iter().enumerate().map(|(i, s)| (s.clone(), i as u32)).collect()
                })
            })
            .collect();
        let declared =
            sensors.iter().map(|s| s.kind.states().is_some_and(|s| !s.is_empty())).collect();
        Ok(PanelObjects {
            objects: ObjectReader::new(input),
            sensors,
            states,
            declared,
            current: None,
            error: None,
        })
    }

    /// The panel's sensors, in column order.
    pub fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }

    /// Refuses a discrete sensor that declares no states (a stage whose encoding depends on the
    /// number of states, like the normaliser's, needs them before the first object).
    pub fn require_declared_states(&self) -> Result<(), StageError> {
        match self.sensors.iter().find(|s| s.kind.states().is_some_and(<[String]>::is_empty)) {
            Some(s) => Err(StageError::Input(format!(
                "discrete sensor '{}' has no {META_STATES} metadata",
                s.name
            ))),
            None => Ok(()),
        }
    }

    /// The next objects, decoded, as one batch of whole objects (the objects of one input
    /// batch not yet handed out by [`next`](Iterator::next)); `None` at the end. The objects
    /// before an error come first, then the error; after it the reader ends.
    pub fn next_batch(&mut self) -> Option<Result<PanelBatch, StageError>> {
        loop {
            if let Some((mut batch, next)) = self.current.take()
                && next < batch.spans.len()
            {
                batch.spans.drain(..next);
                return Some(Ok(batch));
            }
            if let Some(e) = self.error.take() {
                return Some(Err(e));
            }
            let (batch, keys, ranges) = match self.objects.next_objects()? {
                Ok(next) => next,
                Err(e) => return Some(Err(e)),
            };
            let (decoded, error) = self.decode(batch, keys, ranges);
            if let Some(e) = error {
                self.objects.fail();
                self.error = Some(e);
            }
            if !decoded.spans.is_empty() {
                return Some(Ok(decoded));
            }
        }
    }

    /// Decodes the objects at `ranges` of `batch`, in order, up to the first that is wrong:
    /// the batch of those before it and the error.
    fn decode(
        &mut self,
        batch: RecordBatch,
        keys: KeyColumns,
        ranges: VecDeque<(usize, usize)>,
    ) -> (PanelBatch, Option<StageError>) {
        let rows = batch.num_rows();
        let mut decoded = PanelBatch {
            keys,
            spans: Vec::with_capacity(ranges.len()),
            t: Vec::with_capacity(rows),
            series: Vec::with_capacity(self.sensors.len()),
        };
        let error = self.decode_into(&batch, ranges, &mut decoded).err();
        (decoded, error)
    }

    fn decode_into(
        &mut self,
        batch: &RecordBatch,
        ranges: VecDeque<(usize, usize)>,
        out: &mut PanelBatch,
    ) -> Result<(), StageError> {
        let t = cast(batch.column(3), &DataType::Float64)?;
        let t = t.as_primitive::<Float64Type>();
        // Continuous sensors never fail: decoded whole. Discrete ones are decoded object by
        // object below (a state not declared is an error naming the object, and undeclared
        // states are numbered in the order they are seen).
        let mut texts = Vec::with_capacity(self.sensors.len());
        for (k, states) in self.states.iter().enumerate() {
            let column = batch.column(4 + k);
            match states {
                None => {
                    let v = cast(column, &DataType::Float64)?;
                    let v = v.as_primitive::<Float64Type>();
                    let values = v.values();
                    let finite = |x: f64| if x.is_finite() { x } else { f64::NAN };
                    out.series.push(Series::Continuous(match v.nulls() {
                        None => values.iter().map(|&x| finite(x)).collect(),
                        Some(nulls) => values
                            .iter()
                            .zip(nulls.iter())
                            .map(|(&x, valid)| if valid { finite(x) } else { f64::NAN })
                            .collect(),
                    }));
                    texts.push(None);
                }
                Some(_) => {
                    out.series.push(Series::Discrete(Vec::with_capacity(batch.num_rows())));
                    texts.push(Some(text(batch, 4 + k)?));
                }
            }
        }
        for (start, end) in ranges {
            let (id, _, split) = self.objects.check_keys(&out.keys, start, end)?;
            for r in start..end {
                if t.is_null(r) || !t.value(r).is_finite() {
                    return Err(StageError::Input(format!(
                        "object '{id}': reading {} has no time t",
                        r - start + 1
                    )));
                }
                let x = t.value(r);
                if r > start
                    && let Some(&last) = out.t.last()
                    && x < last
                {
                    return Err(StageError::Input(format!(
                        "object '{id}': t goes back from {last} to {x} at reading {}; the panel \
                         must be sorted by object and then t",
                        r - start + 1
                    )));
                }
                out.t.push(x);
            }
            for (k, text) in texts.iter().enumerate() {
                let (Some(v), Series::Discrete(codes)) = (text, &mut out.series[k]) else {
                    continue;
                };
                let (sensor, states) = (&mut self.sensors[k], &mut self.states[k]);
                let Some(states) = states.as_mut() else { continue };
                // Runs of one state are the rule: the last state read is tried first.
                let mut last: Option<(&str, u32)> = None;
                for r in start..end {
                    if v.is_null(r) || v.value(r).is_empty() {
                        codes.push(None);
                        continue;
                    }
                    let value = v.value(r);
                    if let Some((text, i)) = last
                        && text == value
                    {
                        codes.push(Some(i));
                        continue;
                    }
                    let i = match (states.get(value), &mut sensor.kind) {
                        (Some(&i), _) => i,
                        (None, SensorKind::Discrete { states: seen }) if !self.declared[k] => {
                            seen.push(value.to_string());
                            let i = (seen.len() - 1) as u32;
                            states.insert(value.to_string(), i);
                            i
                        }
                        (None, _) => {
                            return Err(StageError::Input(format!(
                                "object '{id}': sensor '{}' holds '{value}', which is not one of \
                                 its declared states",
                                sensor.name
                            )));
                        }
                    };
                    last = Some((value, i));
                    codes.push(Some(i));
                }
            }
            let split = match split {
                None => None,
                Some(s) => Some(Split::parse(s).ok_or_else(|| {
                    StageError::Input(format!(
                        "object '{id}': split is '{s}'; it must be train, test or null"
                    ))
                })?),
            };
            out.spans.push(PanelSpan { start, end, split });
        }
        Ok(())
    }
}

impl Iterator for PanelObjects {
    type Item = Result<RecordedObject, StageError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some((batch, next)) = self.current.as_mut()
                && *next < batch.spans.len()
            {
                let object = batch.object(*next);
                *next += 1;
                return Some(Ok(object));
            }
            self.current = None;
            match self.next_batch()? {
                Ok(batch) => self.current = Some((batch, 0)),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// One trend of an object: a pair's values by t and the rows of the object they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Trend {
    /// The first sensor.
    pub a: String,
    /// The second sensor.
    pub b: String,
    /// The values at t = 1, 2, … (index t − 1); `None` where missing (null, NaN, or a t the
    /// trend does not have).
    pub values: Vec<Option<f64>>,
    /// The trend's rows within the object's batch, in input order.
    pub rows: Vec<usize>,
}

/// The trends of one object, as [`TrendObjects`] hands them out.
#[derive(Debug, Clone)]
pub struct ObjectTrends {
    /// The object's rows and keys.
    pub object: ObjectRows,
    /// Its trends, one per pair, in the order the pairs first appear.
    pub trends: Vec<Trend>,
}

/// The objects of a trends stream, each with its trends. Within an object the rows may come in
/// any order of pair and t (the dFr miner writes t by t, other miners pair by pair); a `t`
/// below 1 or a (pair, t) given twice is an error naming the object.
#[derive(Debug)]
pub struct TrendObjects {
    objects: ObjectReader,
}

impl TrendObjects {
    /// Reads a trends stream; its schema must be a trends table's (either layout: a compact one
    /// is read through [`crate::long_trends`]).
    pub fn new(input: BatchReader) -> Result<Self, StageError> {
        TableKind::Trends.check_schema(&input.schema()).map_err(StageError::Input)?;
        let input = crate::compact::long_trends(input);
        Ok(TrendObjects { objects: ObjectReader::new(input) })
    }

    /// The input's schema.
    pub fn schema(&self) -> SchemaRef {
        self.objects.schema()
    }

    fn decode(object: ObjectRows) -> Result<ObjectTrends, StageError> {
        let batch = &object.batch;
        let (a, b) = (text(batch, 3)?, text(batch, 4)?);
        let t = cast(batch.column(5), &DataType::Int64)?;
        let t = t.as_primitive::<Int64Type>();
        let v = cast(batch.column(6), &DataType::Float64)?;
        let v = v.as_primitive::<Float64Type>();
        let mut index: HashMap<(&str, &str), usize> = HashMap::new();
        let mut trends: Vec<Trend> = Vec::new();
        let mut present: Vec<Vec<bool>> = Vec::new();
        for r in 0..batch.num_rows() {
            if a.is_null(r) || b.is_null(r) || t.is_null(r) {
                return Err(StageError::Input(format!(
                    "object '{}': a trends row has no a, b or t",
                    object.id
                )));
            }
            let key = (a.value(r), b.value(r));
            let slot = *index.entry(key).or_insert_with(|| {
                trends.push(Trend {
                    a: key.0.to_string(),
                    b: key.1.to_string(),
                    values: Vec::new(),
                    rows: Vec::new(),
                });
                present.push(Vec::new());
                trends.len() - 1
            });
            let step = t.value(r);
            let i = usize::try_from(step).ok().filter(|&s| s >= 1).ok_or_else(|| {
                StageError::Input(format!(
                    "object '{}': pair {},{} has t = {step}; t is 1-based",
                    object.id, key.0, key.1
                ))
            })? - 1;
            let (trend, seen) = (&mut trends[slot], &mut present[slot]);
            if trend.values.len() <= i {
                trend.values.resize(i + 1, None);
                seen.resize(i + 1, false);
            }
            if seen[i] {
                return Err(StageError::Input(format!(
                    "object '{}': pair {},{} has two rows at t = {step}",
                    object.id, key.0, key.1
                )));
            }
            seen[i] = true;
            trend.values[i] = (!v.is_null(r)).then(|| v.value(r)).filter(|x| x.is_finite());
            trend.rows.push(r);
        }
        Ok(ObjectTrends { object, trends })
    }
}

impl Iterator for TrendObjects {
    type Item = Result<ObjectTrends, StageError>;

    fn next(&mut self) -> Option<Self::Item> {
        let object = match self.objects.next()? {
            Ok(o) => o,
            Err(e) => return Some(Err(e)),
        };
        let trends = Self::decode(object);
        if trends.is_err() {
            self.objects.failed = true;
        }
        Some(trends)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{Int64Array, RecordBatchIterator, StringArray};
    use arrow::datatypes::{Field, Schema};

    use super::*;

    #[test]
    fn objects_split_across_batches_are_joined() {
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("v", DataType::Int64, false),
        ]));
        let batch = |ids: &[&str], v: &[i64]| {
            RecordBatch::try_new(
                schema.clone(),
                vec![
                    Arc::new(StringArray::from(ids.to_vec())),
                    Arc::new(Int64Array::from(v.to_vec())),
                ],
            )
            .expect("batch")
        };
        let input = vec![
            batch(&["a", "a", "b"], &[1, 2, 3]),
            batch(&["b", "b"], &[4, 5]),
            batch(&["b", "c"], &[6, 7]),
        ];
        let reader: BatchReader =
            Box::new(RecordBatchIterator::new(input.into_iter().map(Ok), schema.clone()));
        let out: Vec<RecordBatch> =
            WholeObjects::new(reader).collect::<Result<_, _>>().expect("reads");
        let sizes: Vec<usize> = out.iter().map(RecordBatch::num_rows).collect();
        assert_eq!(sizes, vec![2, 4, 1], "a | b b b b | c");
        assert_eq!(object_ranges(&out[1]).expect("ranges"), vec![(0, 4)]);
    }

    fn panel_reader(batches: Vec<RecordBatch>) -> BatchReader {
        let schema = batches[0].schema();
        Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), schema))
    }

    fn panel(objects: &[crate::panel::RecordedObject]) -> RecordBatch {
        let sensors = [SensorMeta::continuous("x"), SensorMeta::discrete("g", ["open", "shut"])];
        let mut b = crate::panel::PanelBatchBuilder::new(&sensors);
        objects.iter().for_each(|o| b.push(o));
        b.finish()
    }

    fn object(id: &str, t: Vec<f64>) -> crate::panel::RecordedObject {
        let n = t.len();
        crate::panel::RecordedObject {
            id: id.into(),
            label: "lift".into(),
            split: Some(Split::Test),
            t,
            series: vec![
                Series::Continuous((0..n).map(|i| i as f64).collect()),
                Series::Discrete((0..n).map(|i| (i % 2 == 0).then_some(1)).collect()),
            ],
        }
    }

    #[test]
    fn panel_objects_come_back_whole_across_batches() {
        let objects = vec![object("a", vec![0.0, 1.0, 1.0]), object("b", vec![0.0, 2.0])];
        let batch = panel(&objects);
        let reader = panel_reader(vec![batch.slice(0, 2), batch.slice(2, 0), batch.slice(2, 3)]);
        let got: Vec<_> =
            PanelObjects::new(reader).expect("a panel").collect::<Result<_, _>>().expect("reads");
        assert_eq!(got, objects, "readings, missing states and splits survive the round trip");
    }

    #[test]
    fn id_fingerprints_are_stable_and_tell_ids_apart() {
        assert_eq!(fingerprint("o17"), fingerprint("o17"));
        // Ids of one and of several 8-byte words, a byte apart, and the empty id.
        let ids: Vec<String> = (0..200_000)
            .map(|i| format!("o{i}"))
            .chain((0..1000).map(|i| format!("robot-7/day-2026-12-15/take-{i:05}")))
            .chain(["".to_string(), "a".to_string(), "a\0".to_string()])
            .collect();
        let distinct: HashSet<u128> = ids.iter().map(|id| fingerprint(id)).collect();
        assert_eq!(distinct.len(), ids.len());
    }

    #[test]
    fn panel_errors_name_the_object() {
        let err = |batch: RecordBatch| {
            PanelObjects::new(panel_reader(vec![batch]))
                .expect("a panel")
                .find_map(Result::err)
                .expect("an error")
                .to_string()
        };
        let e = err(panel(&[object("a", vec![0.0, 2.0, 1.0])]));
        assert!(e.contains("object 'a': t goes back from 2 to 1"), "{e}");
        let e =
            err(panel(&[object("a", vec![0.0]), object("b", vec![0.0]), object("a", vec![1.0])]));
        assert!(e.contains("object 'a' appears again"), "{e}");
        // A state the sensor does not declare.
        let batch = panel(&[object("a", vec![0.0])]);
        let mut columns = batch.columns().to_vec();
        columns[5] = Arc::new(StringArray::from(vec!["ajar"]));
        let e = err(RecordBatch::try_new(batch.schema(), columns).expect("batch"));
        assert!(e.contains("object 'a': sensor 'g' holds 'ajar'"), "{e}");
    }

    #[test]
    fn objects_before_an_error_in_a_batch_come_first_whole_or_batched() {
        let objects = vec![
            object("a", vec![0.0, 1.0]),
            object("b", vec![0.0, 2.0, 1.0]),
            object("c", vec![0.0]),
        ];
        let reader = || panel_reader(vec![panel(&objects)]);
        let mut one = PanelObjects::new(reader()).expect("a panel");
        assert_eq!(one.next().expect("a").expect("a reads"), objects[0]);
        let e = one.next().expect("b").expect_err("b goes back in t").to_string();
        assert!(e.contains("object 'b': t goes back from 2 to 1 at reading 3"), "{e}");
        assert!(one.next().is_none(), "the reader ends after an error");

        let mut batched = PanelObjects::new(reader()).expect("a panel");
        let batch = batched.next_batch().expect("a batch").expect("reads");
        assert_eq!(batch.objects().len(), 1);
        let a = batch.objects()[0];
        assert_eq!((batch.id(&a), batch.label(&a), a.split), ("a", "lift", Some(Split::Test)));
        assert_eq!(batch.t(&a), &[0.0, 1.0]);
        assert_eq!(batch.continuous(0, &a), Some(&[0.0, 1.0][..]));
        assert_eq!(batch.discrete(1, &a), Some(&[Some(1), None][..]));
        assert_eq!(batch.object(0), objects[0]);
        assert!(batched.next_batch().expect("the error").is_err());
        assert!(batched.next_batch().is_none());
    }

    /// A trends row: object, "a,b", t, value.
    type TrendRow<'a> = (&'a str, &'a str, i64, Option<f64>);

    #[test]
    fn trend_objects_take_any_row_order_and_refuse_repeats() {
        let schema = crate::metadata::trends_schema();
        let trends = |rows: &[TrendRow<'_>]| {
            let col = |f: &dyn Fn(&TrendRow<'_>) -> String| {
                Arc::new(StringArray::from(rows.iter().map(f).collect::<Vec<_>>()))
                    as arrow::array::ArrayRef
            };
            RecordBatch::try_new(
                schema.clone(),
                vec![
                    col(&|r| r.0.to_string()),
                    col(&|_| "c".into()),
                    col(&|_| "train".into()),
                    col(&|r| r.1.split(',').next().unwrap_or("").to_string()),
                    col(&|r| r.1.split(',').nth(1).unwrap_or("").to_string()),
                    Arc::new(Int64Array::from(rows.iter().map(|r| r.2).collect::<Vec<_>>())),
                    Arc::new(arrow::array::Float64Array::from(
                        rows.iter().map(|r| r.3).collect::<Vec<_>>(),
                    )),
                ],
            )
            .expect("batch")
        };
        // t by t (the dFr miner's order), one value missing.
        let batch = trends(&[
            ("o", "x,y", 1, Some(0.5)),
            ("o", "x,z", 1, None),
            ("o", "x,y", 2, Some(-1.0)),
            ("o", "x,z", 2, Some(2.0)),
            ("p", "x,y", 2, Some(3.0)),
        ]);
        let got: Vec<ObjectTrends> = TrendObjects::new(panel_reader(vec![batch]))
            .expect("trends")
            .collect::<Result<_, _>>()
            .expect("reads");
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].trends[0].values, vec![Some(0.5), Some(-1.0)]);
        assert_eq!(got[0].trends[1].values, vec![None, Some(2.0)]);
        assert_eq!(got[0].trends[1].rows, vec![1, 3]);
        assert_eq!(got[1].trends[0].values, vec![None, Some(3.0)], "a t it lacks is missing");
        assert!(got[0].object.is_train());
        let err = |rows: &[TrendRow<'_>]| {
            TrendObjects::new(panel_reader(vec![trends(rows)]))
                .expect("trends")
                .find_map(Result::err)
                .expect("an error")
                .to_string()
        };
        let e = err(&[("o", "x,y", 1, None), ("o", "x,y", 1, Some(1.0))]);
        assert!(e.contains("object 'o': pair x,y has two rows at t = 1"), "{e}");
        let e = err(&[("o", "x,y", 0, None)]);
        assert!(e.contains("t = 0; t is 1-based"), "{e}");
    }
}
