//! Peaks and summaries of mined trends (DESIGN.md 2.6): the "points of covariance" analysts
//! ask about.
//!
//! A trend is one (object, pair)'s dFr values over t = 1 … T−1. Its peak is
//! `argmax_t |dFr_t|` (the first on ties) with its signed value; its local peaks are the t whose
//! |dFr_t| is above both neighbours' (one neighbour at the ends) and at least a threshold. A
//! class-level trend is the mean trend of a (class, pair) over the class's objects, with its own
//! peak and a support: the share of the class's objects whose own peak is at the same t.

use std::collections::HashMap;

use serde::Serialize;

pub use dfr_plugin_sdk::TrendSummary;
use dfr_plugin_sdk::{CompactValues, TrendsLayout};

/// The mean trend of a (class, pair) with its peak and support.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassTrend {
    /// The mean dFr at each t (1-based index t − 1), `None` where no object has a value.
    pub mean: Vec<Option<f64>>,
    /// The mean trend's peak t.
    pub peak_t: Option<usize>,
    /// The mean trend's value there.
    pub peak_value: Option<f64>,
    /// The share of the class's objects whose own peak is at `peak_t`.
    pub support: f64,
    /// How many objects the class has for this pair.
    pub objects: usize,
}

/// Accumulates the objects' trends of one (class, pair): per t the sum and count of the values,
/// and how many objects peak there (a histogram, not a list, so memory does not grow with the
/// number of objects).
#[derive(Debug, Clone, Default)]
pub struct ClassTrendBuilder {
    sums: Vec<f64>,
    counts: Vec<usize>,
    peaks_at: Vec<usize>,
    objects: usize,
}

impl ClassTrendBuilder {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one object's trend.
    pub fn add(&mut self, values: &[Option<f64>]) {
        self.add_summarised(values, TrendSummary::of(values, f64::INFINITY).peak_t);
    }

    /// Adds one object's trend whose peak t is already known.
    fn add_summarised(&mut self, values: &[Option<f64>], peak_t: Option<usize>) {
        self.add_by(values.len(), |i| values[i], peak_t);
    }

    /// Adds one object's trend whose value at t = i + 1 is `value(i)` (for `i < len`) and whose
    /// peak t is already known: a compact row's values read in place.
    #[inline]
    fn add_by(&mut self, len: usize, value: impl Fn(usize) -> Option<f64>, peak_t: Option<usize>) {
        if self.sums.len() < len {
            self.sums.resize(len, 0.0);
            self.counts.resize(len, 0);
        }
        for i in 0..len {
            if let Some(v) = value(i) {
                self.sums[i] += v;
                self.counts[i] += 1;
            }
        }
        self.objects += 1;
        if let Some(t) = peak_t {
            if self.peaks_at.len() < t {
                self.peaks_at.resize(t, 0);
            }
            self.peaks_at[t - 1] += 1;
        }
    }

    /// Adds one object's trend whose every value is present (`values[t − 1]`) and whose peak
    /// t is already known: the collector's fast path, the same sums in the same order as
    /// [`ClassTrendBuilder::add`].
    #[inline]
    fn add_present(&mut self, values: &[f64], peak_t: Option<usize>) {
        let len = values.len();
        if self.sums.len() < len {
            self.sums.resize(len, 0.0);
            self.counts.resize(len, 0);
        }
        for ((sum, count), &v) in self.sums.iter_mut().zip(self.counts.iter_mut()).zip(values) {
            *sum += v;
            *count += 1;
        }
        self.objects += 1;
        if let Some(t) = peak_t {
            if self.peaks_at.len() < t {
                self.peaks_at.resize(t, 0);
            }
            self.peaks_at[t - 1] += 1;
        }
    }

    /// The class-level trend.
    pub fn finish(&self) -> ClassTrend {
        let mean: Vec<Option<f64>> = self
            .sums
            .iter()
            .zip(&self.counts)
            .map(|(&s, &c)| (c > 0).then(|| s / c as f64))
            .collect();
        let summary = TrendSummary::of(&mean, f64::INFINITY);
        let objects = self.objects;
        let agree = summary.peak_t.and_then(|t| self.peaks_at.get(t - 1)).copied().unwrap_or(0);
        ClassTrend {
            peak_t: summary.peak_t,
            peak_value: summary.peak_value,
            support: if objects == 0 { 0.0 } else { agree as f64 / objects as f64 },
            objects,
            mean,
        }
    }
}

/// One (object, pair) trend's summary, with its identity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectTrend {
    /// The object.
    pub object_id: String,
    /// Its class.
    pub class: String,
    /// The pair's first sensor.
    pub a: String,
    /// The pair's second sensor.
    pub b: String,
    /// The summary.
    #[serde(flatten)]
    pub summary: TrendSummary,
}

/// One (class, pair)'s class-level trend, with its identity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassPairTrend {
    /// The class.
    pub class: String,
    /// The pair's first sensor.
    pub a: String,
    /// The pair's second sensor.
    pub b: String,
    /// The class-level trend.
    #[serde(flatten)]
    pub trend: ClassTrend,
}

/// One (object, pair) trend's summary as the collector hands it on: borrowed, so that handing
/// on millions of them allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectTrendRef<'a> {
    /// The object.
    pub object_id: &'a str,
    /// Its class.
    pub class: &'a str,
    /// The pair's first sensor.
    pub a: &'a str,
    /// The pair's second sensor.
    pub b: &'a str,
    /// The summary.
    pub summary: &'a TrendSummary,
}

impl ObjectTrendRef<'_> {
    /// An owned copy.
    pub fn to_owned(&self) -> ObjectTrend {
        ObjectTrend {
            object_id: self.object_id.to_string(),
            class: self.class.to_string(),
            a: self.a.to_string(),
            b: self.b.to_string(),
            summary: self.summary.clone(),
        }
    }
}

impl ObjectTrend {
    /// A borrowed view.
    pub fn as_ref(&self) -> ObjectTrendRef<'_> {
        ObjectTrendRef {
            object_id: &self.object_id,
            class: &self.class,
            a: &self.a,
            b: &self.b,
            summary: &self.summary,
        }
    }
}

/// Where a [`TrendCollector`] hands each object's per-pair summaries, as soon as the object's
/// trends have streamed past. The store's sorted Parquet writer is one; a `Vec` is another (for
/// tests and small data). Handing them on, rather than collecting them, is what keeps mining's
/// memory independent of the number of objects.
pub trait ObjectTrendSink {
    /// Why the sink could not take a summary (a disk error, say).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Takes one (object, pair) summary.
    fn accept(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), Self::Error>;
}

/// Collects every summary in memory: for tests and small data only.
impl ObjectTrendSink for Vec<ObjectTrend> {
    type Error = std::convert::Infallible;

    fn accept(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), Self::Error> {
        self.push(trend.to_owned());
        Ok(())
    }
}

/// Whether two short texts are equal: a byte loop the compiler inlines, rather than a call to
/// `memcmp` for every row of a stream (names and ids are a few bytes; longer ones take `==`).
#[inline]
fn same_text(x: &[u8], y: &[u8]) -> bool {
    if x.len() != y.len() {
        return false;
    }
    if x.len() > 32 {
        return x == y;
    }
    x.iter().zip(y).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
}

/// Dense ids (0, 1, …, in order of first appearance) for sensor pairs by name, looked up by
/// `&str` without allocating. Streams name a pair on every row, so the common cases are fast.
///
/// Ids are given in order of first appearance, so the cycle in which a miner repeats its pairs
/// (at every t, or object after object) is the ids 0, 1, 2, …: a row's pair is nearly always
/// the id after the previous row's, or the previous row's again, checked by comparing the
/// names rather than hashing them. The names are also kept end to end in id order
/// ([`PairIndex::cycle_matches`]), so that a block of rows naming pairs `k, k + 1, …` is
/// recognised by comparing its bytes once instead of row by row.
#[derive(Debug, Default)]
pub struct PairIndex {
    names: Vec<(String, String)>,
    ids: HashMap<String, HashMap<String, usize>>,
    last: usize,
    /// The `a` names, then the `b` names, of ids 0, 1, … end to end, and where each ends
    /// (`ends[0] = 0`, `ends[id + 1]` the end of `id`'s name).
    a_bytes: Vec<u8>,
    a_ends: Vec<usize>,
    b_bytes: Vec<u8>,
    b_ends: Vec<usize>,
}

impl PairIndex {
    /// An empty index.
    pub fn new() -> Self {
        Self::default()
    }

    /// The names of pair `id`.
    pub fn names(&self, id: usize) -> (&str, &str) {
        let (a, b) = &self.names[id];
        (a, b)
    }

    /// How many pairs have ids.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether no pair has an id yet.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    #[inline]
    fn is(&self, id: usize, a: &str, b: &str) -> bool {
        let (x, y) = &self.names[id];
        same_text(x.as_bytes(), a.as_bytes()) && same_text(y.as_bytes(), b.as_bytes())
    }

    /// The id of the pair (a, b), registering it when new.
    #[inline]
    pub fn of(&mut self, a: &str, b: &str) -> usize {
        let n = self.names.len();
        if n > 0 {
            let next = if self.last + 1 == n { 0 } else { self.last + 1 };
            if self.is(next, a, b) {
                self.last = next;
                return next;
            }
            if self.is(self.last, a, b) {
                return self.last;
            }
        }
        self.of_slow(a, b)
    }

    /// [`PairIndex::of`] by hashing, registering the pair when new.
    #[cold]
    fn of_slow(&mut self, a: &str, b: &str) -> usize {
        let id = match self.ids.get(a).and_then(|partners| partners.get(b)) {
            Some(&id) => id,
            None => {
                let id = self.names.len();
                self.names.push((a.to_string(), b.to_string()));
                self.ids.entry(a.to_string()).or_default().insert(b.to_string(), id);
                if self.a_ends.is_empty() {
                    self.a_ends.push(0);
                    self.b_ends.push(0);
                }
                self.a_bytes.extend_from_slice(a.as_bytes());
                self.a_ends.push(self.a_bytes.len());
                self.b_bytes.extend_from_slice(b.as_bytes());
                self.b_ends.push(self.b_bytes.len());
                id
            }
        };
        self.last = id;
        id
    }

    /// Whether rows `start..end` of the text columns `a` and `b` name the pairs `first`,
    /// `first + 1`, … in that order: the rows' bytes and lengths compared with the ids' names
    /// in one pass, not row by row.
    fn cycle_matches(
        &self,
        a: &arrow::array::StringArray,
        b: &arrow::array::StringArray,
        start: usize,
        end: usize,
        first: usize,
    ) -> bool {
        let len = end - start;
        if first + len > self.names.len() {
            return false;
        }
        let same = |column: &arrow::array::StringArray, bytes: &[u8], ends: &[usize]| {
            let offsets = &column.value_offsets()[start..=end];
            let ends = &ends[first..=first + len];
            let (base, ours) = (offsets[0] as usize, ends[0]);
            offsets.iter().zip(ends).all(|(&o, &e)| (o as usize).wrapping_sub(base) == e - ours)
                && column.value_data().get(base..offsets[len] as usize)
                    == bytes.get(ours..ends[len])
        };
        same(a, &self.a_bytes, &self.a_ends) && same(b, &self.b_bytes, &self.b_ends)
    }
}

/// Dense ids (0, 1, …, in order of first appearance) for names such as classes, looked up by
/// `&str` without allocating. Streams repeat a name over many rows, so the last name asked for
/// is compared first.
#[derive(Debug, Default)]
pub struct NameIndex {
    names: Vec<String>,
    ids: HashMap<String, usize>,
    last: Option<usize>,
}

impl NameIndex {
    /// An empty index.
    pub fn new() -> Self {
        Self::default()
    }

    /// The id of `name`, registering it when new.
    #[inline]
    pub fn of(&mut self, name: &str) -> usize {
        if let Some(last) = self.last
            && same_text(self.names[last].as_bytes(), name.as_bytes())
        {
            return last;
        }
        let id = match self.ids.get(name) {
            Some(&id) => id,
            None => {
                let id = self.names.len();
                self.names.push(name.to_string());
                self.ids.insert(name.to_string(), id);
                id
            }
        };
        self.last = Some(id);
        id
    }

    /// The names, by id.
    pub fn names(&self) -> &[String] {
        &self.names
    }
}

/// The object whose trends are streaming past.
#[derive(Debug)]
struct CurrentObject {
    id: String,
    class: usize,
}

/// A compact trends batch's columns, as the collector reads them: the key columns as plain
/// strings and the trends' lists.
struct CompactRows {
    ids: arrow::array::StringArray,
    labels: arrow::array::StringArray,
    a: arrow::array::StringArray,
    b: arrow::array::StringArray,
    lists: CompactValues,
}

/// Summarises a trends stream (rows grouped by object, in any t and pair order within an
/// object; either trends layout, docs/plugins.md) as it streams past: each object's per-pair summaries go to the sink `S` as the object
/// completes, and per-(class, pair) accumulators build the class-level trends. Memory holds one
/// object's trends plus one accumulator per (class, pair), whatever the number of objects.
///
/// Pairs and classes are given dense ids as they first appear, so a row costs a few short
/// string comparisons and no hashing or allocation. A compact row (one per object and pair) is
/// a whole trend: its pair is looked up once, and its values are summarised where they lie in
/// the batch's list, with the same arithmetic as the long path's (so the same bits).
#[derive(Debug)]
pub struct TrendCollector<S> {
    local_threshold: f64,
    pairs: PairIndex,
    classes: NameIndex,
    /// By class id, then pair id.
    builders: Vec<Vec<ClassTrendBuilder>>,
    current: Option<CurrentObject>,
    /// The current object's trend values by pair id (index t − 1), and the pair ids it has so
    /// far in the order they first appeared (long rows), or whose compact row it had.
    values: Vec<Vec<Option<f64>>>,
    present: Vec<usize>,
    handed: Vec<usize>,
    in_object: Vec<bool>,
    /// `Some(k)` while the current object's compact rows have been exactly the pairs 0 … k − 1
    /// in that order (the cycle's fast path, which marks nothing in `in_object`); `None` once
    /// one of its rows went row by row.
    on_cycle: Option<usize>,
    objects: u64,
    /// The summary being handed on (reused from trend to trend).
    summary: TrendSummary,
    sink: S,
}

impl<S: ObjectTrendSink> TrendCollector<S> {
    /// A collector whose local peaks must reach `local_threshold` in magnitude, handing object
    /// summaries to `sink`.
    pub fn new(local_threshold: f64, sink: S) -> Self {
        TrendCollector {
            local_threshold,
            pairs: PairIndex::new(),
            classes: NameIndex::new(),
            builders: Vec::new(),
            current: None,
            values: Vec::new(),
            present: Vec::new(),
            handed: Vec::new(),
            in_object: Vec::new(),
            on_cycle: Some(0),
            objects: 0,
            summary: TrendSummary::default(),
            sink,
        }
    }

    /// Observes one trends batch, in either layout: long (`object_id, label, split, a, b, t,
    /// dfr`) or compact (`object_id, label, split, a, b, values`). A sink's error comes back as
    /// an [`ArrowError::ExternalError`](arrow::error::ArrowError::ExternalError), so the stream
    /// that carries the batches can report it.
    pub fn observe(
        &mut self,
        batch: &arrow::array::RecordBatch,
    ) -> Result<(), arrow::error::ArrowError> {
        if TrendsLayout::of_schema(&batch.schema()) == TrendsLayout::Compact {
            return self.observe_compact(batch);
        }
        use arrow::array::{Array, AsArray};
        use arrow::compute::cast;
        use arrow::datatypes::{DataType, Float64Type, Int64Type};
        let text = |i: usize| -> Result<arrow::array::StringArray, arrow::error::ArrowError> {
            Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
        };
        let (ids, labels, a, b) = (text(0)?, text(1)?, text(3)?, text(4)?);
        let t = cast(batch.column(5), &DataType::Int64)?;
        let t = t.as_primitive::<Int64Type>();
        let dfr = cast(batch.column(6), &DataType::Float64)?;
        let dfr = dfr.as_primitive::<Float64Type>();
        for r in 0..batch.num_rows() {
            let id = ids.value(r);
            self.enter_object(id, labels.value(r))
                .map_err(|e| arrow::error::ArrowError::ExternalError(e.into()))?;
            let pair = self.pairs.of(a.value(r), b.value(r));
            if self.values.len() <= pair {
                self.values.resize_with(pair + 1, Vec::new);
                self.in_object.resize(pair + 1, false);
            }
            let values = &mut self.values[pair];
            if !self.in_object[pair] {
                self.in_object[pair] = true;
                self.present.push(pair);
                values.clear();
            }
            let index = (t.value(r).max(1) - 1) as usize;
            if values.len() <= index {
                values.resize(index + 1, None);
            }
            values[index] = (!dfr.is_null(r)).then(|| dfr.value(r));
        }
        Ok(())
    }

    /// A compact batch: each row is one (object, pair)'s whole trend, summarised and handed to
    /// the sink at once, in row order (the order the long path hands an object's pairs in: that
    /// of their first rows). A pair given twice for one object is an error naming them.
    ///
    /// The batch is read a run of rows of one object at a time. When the run's rows name the
    /// pairs that follow on from the object's rows so far in the pairs' cycle (ids `k, k + 1,
    /// …`; the stock miner writes every object's pairs in one order) and every trend in it has
    /// steps, the run's `a` and `b` bytes are compared with the cycle's once
    /// ([`PairIndex::cycle_matches`]) and its rows need no per-row lookup; trends without
    /// missing values are summarised from their slice of the list
    /// ([`TrendSummary::summarise_present`]). Anything else — another order, a pair not seen
    /// before, a repeated pair, an empty trend — goes row by row, as before.
    fn observe_compact(
        &mut self,
        batch: &arrow::array::RecordBatch,
    ) -> Result<(), arrow::error::ArrowError> {
        use arrow::array::AsArray;
        use arrow::compute::cast;
        use arrow::datatypes::DataType;
        use arrow::error::ArrowError;
        let text = |i: usize| -> Result<arrow::array::StringArray, ArrowError> {
            Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
        };
        let rows = CompactRows {
            ids: text(0)?,
            labels: text(1)?,
            a: text(3)?,
            b: text(4)?,
            lists: CompactValues::of(batch.column(5))?,
        };
        let ids = &rows.ids;
        let n = batch.num_rows();
        let mut start = 0;
        while start < n {
            let id = ids.value(start).as_bytes();
            let mut end = start + 1;
            while end < n && same_text(ids.value(end).as_bytes(), id) {
                end += 1;
            }
            self.observe_object_rows(&rows, start, end)?;
            start = end;
        }
        Ok(())
    }

    /// Rows `start..end` of a compact batch, all of one object id: on the cycle's fast path when
    /// they follow it, else row by row.
    fn observe_object_rows(
        &mut self,
        rows: &CompactRows,
        start: usize,
        end: usize,
    ) -> Result<(), arrow::error::ArrowError> {
        let CompactRows { ids, labels, a, b, lists } = rows;
        let external = |e: S::Error| arrow::error::ArrowError::ExternalError(e.into());
        let fast = lists.steps_in_every_row(start, end) && {
            let continues = self.current.as_ref().is_some_and(|c| c.id == ids.value(start));
            let next = if continues { self.on_cycle } else { Some(0) };
            next.is_some_and(|k| self.pairs.cycle_matches(a, b, start, end, k))
        };
        if !fast {
            for r in start..end {
                self.observe_compact_row(rows, r)?;
            }
            return Ok(());
        }
        let id = ids.value(start);
        self.enter_object(id, labels.value(start)).map_err(external)?;
        let Some(object) = &self.current else { return Ok(()) };
        let first = self.on_cycle.unwrap_or(0);
        let pairs = first + (end - start);
        self.on_cycle = Some(pairs);
        let builders = &mut self.builders[object.class];
        if builders.len() < pairs {
            builders.resize_with(pairs, ClassTrendBuilder::new);
        }
        let class = &self.classes.names()[object.class];
        for (r, pair) in (start..end).zip(first..) {
            let trend = lists.trend(r);
            let summary = &mut self.summary;
            match trend.present() {
                Some(values) => {
                    summary.summarise_present(values, self.local_threshold);
                    builders[pair].add_present(values, summary.peak_t);
                }
                None => {
                    summary.summarise_by(trend.len(), |i| trend.get(i), self.local_threshold);
                    builders[pair].add_by(trend.len(), |i| trend.get(i), summary.peak_t);
                }
            }
            let (x, y) = &self.pairs.names[pair];
            self.sink
                .accept(ObjectTrendRef { object_id: &object.id, class, a: x, b: y, summary })
                .map_err(external)?;
        }
        Ok(())
    }

    /// One compact row, looked up and checked on its own.
    fn observe_compact_row(
        &mut self,
        rows: &CompactRows,
        r: usize,
    ) -> Result<(), arrow::error::ArrowError> {
        let CompactRows { ids, labels, a, b, lists } = rows;
        use arrow::error::ArrowError;
        let external = |e: S::Error| ArrowError::ExternalError(e.into());
        // A trend without steps is a pair without rows in the long layout: nothing to see.
        let trend = lists.trend(r);
        if trend.is_empty() {
            return Ok(());
        }
        let id = ids.value(r);
        self.enter_object(id, labels.value(r)).map_err(external)?;
        let pair = self.pairs.of(a.value(r), b.value(r));
        if self.in_object.len() <= pair {
            self.values.resize_with(pair + 1, Vec::new);
            self.in_object.resize(pair + 1, false);
        }
        // The pairs handed on the cycle's fast path are marked now that a row of the object is
        // not on it (the rest of the object goes row by row).
        if let Some(k) = self.on_cycle.take() {
            for p in 0..k {
                self.in_object[p] = true;
                self.handed.push(p);
            }
        }
        if self.in_object[pair] {
            let (x, y) = self.pairs.names(pair);
            return Err(ArrowError::InvalidArgumentError(format!(
                "object '{id}': pair {x},{y} has two compact trends rows"
            )));
        }
        self.in_object[pair] = true;
        self.handed.push(pair);
        let Some(object) = &self.current else { return Ok(()) };
        let summary = &mut self.summary;
        summary.summarise_by(trend.len(), |i| trend.get(i), self.local_threshold);
        let builders = &mut self.builders[object.class];
        if builders.len() <= pair {
            builders.resize_with(pair + 1, ClassTrendBuilder::new);
        }
        builders[pair].add_by(trend.len(), |i| trend.get(i), summary.peak_t);
        let (x, y) = &self.pairs.names[pair];
        self.sink
            .accept(ObjectTrendRef {
                object_id: &object.id,
                class: &self.classes.names()[object.class],
                a: x,
                b: y,
                summary,
            })
            .map_err(external)?;
        Ok(())
    }

    /// The objects seen so far (the last one perhaps still incomplete).
    pub fn objects(&self) -> u64 {
        self.objects
    }

    fn class_id(&mut self, class: &str) -> usize {
        let id = self.classes.of(class);
        if self.builders.len() <= id {
            self.builders.resize_with(id + 1, Vec::new);
        }
        id
    }

    /// Makes `id` (of class `label`) the current object: when it is not already, the one
    /// before is ended (summarised and handed on) and the new one counted.
    fn enter_object(&mut self, id: &str, label: &str) -> Result<(), S::Error> {
        if self.current.as_ref().is_none_or(|c| c.id != id) {
            self.end_object()?;
            let class = self.class_id(label);
            self.objects += 1;
            self.current = Some(CurrentObject { id: id.to_string(), class });
        }
        Ok(())
    }

    /// Summarises the object that just completed and hands its summaries to the sink.
    fn end_object(&mut self) -> Result<(), S::Error> {
        self.on_cycle = Some(0);
        let Some(object) = self.current.take() else { return Ok(()) };
        for &pair in &self.handed {
            self.in_object[pair] = false;
        }
        self.handed.clear();
        let builders = &mut self.builders[object.class];
        let summary = &mut self.summary;
        for &pair in &self.present {
            self.in_object[pair] = false;
            let values = &self.values[pair];
            summary.summarise(values, self.local_threshold);
            if builders.len() <= pair {
                builders.resize_with(pair + 1, ClassTrendBuilder::new);
            }
            builders[pair].add_summarised(values, summary.peak_t);
            let (a, b) = &self.pairs.names[pair];
            self.sink.accept(ObjectTrendRef {
                object_id: &object.id,
                class: &self.classes.names()[object.class],
                a,
                b,
                summary,
            })?;
        }
        self.present.clear();
        Ok(())
    }

    /// Hands the last object to the sink; returns the sink (to be finished by its owner) and
    /// the class-level trends, ordered by class, then pair.
    pub fn finish(mut self) -> Result<(S, Vec<ClassPairTrend>), S::Error> {
        self.end_object()?;
        let mut classes: Vec<ClassPairTrend> = Vec::new();
        for (class, builders) in self.builders.iter().enumerate() {
            for (pair, builder) in builders.iter().enumerate() {
                if builder.objects == 0 {
                    continue;
                }
                let (a, b) = &self.pairs.names[pair];
                classes.push(ClassPairTrend {
                    class: self.classes.names()[class].clone(),
                    a: a.clone(),
                    b: b.clone(),
                    trend: builder.finish(),
                });
            }
        }
        classes.sort_by(|x, y| (&x.class, &x.a, &x.b).cmp(&(&y.class, &y.a, &y.b)));
        Ok((self.sink, classes))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_trend_means_objects_and_counts_support() {
        let mut b = ClassTrendBuilder::new();
        b.add(&[Some(0.1), Some(0.9), Some(0.0)]); // peaks at 2
        b.add(&[Some(0.1), Some(0.7), Some(0.2)]); // peaks at 2
        b.add(&[Some(0.8), Some(0.1), None]); // peaks at 1
        let c = b.finish();
        assert_eq!(c.objects, 3);
        assert_eq!(c.peak_t, Some(2));
        assert!((c.peak_value.unwrap_or(0.0) - 1.7 / 3.0).abs() < 1e-12);
        assert!((c.support - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(c.mean[2], Some(0.1), "a missing value is left out of the mean");
    }

    /// One row of a trends batch: object, label, a, b, t, dFr.
    type TrendRow<'a> = (&'a str, &'a str, &'a str, &'a str, i64, Option<f64>);

    /// The key columns both trends layouts start with — `object_id, label, split` (none), `a`,
    /// `b` — of rows named `[object, label, a, b]`.
    fn key_columns(names: impl Iterator<Item = [&'static str; 4]>) -> Vec<arrow::array::ArrayRef> {
        use std::sync::Arc;

        use arrow::array::StringArray;
        let names: Vec<[&str; 4]> = names.collect();
        let text = |column: usize| {
            Arc::new(StringArray::from(names.iter().map(|r| r[column]).collect::<Vec<_>>()))
                as arrow::array::ArrayRef
        };
        let no_split = Arc::new(StringArray::from(vec![None::<&str>; names.len()]));
        vec![text(0), text(1), no_split, text(2), text(3)]
    }

    /// A trends batch in the miner's layout, one row per (object, pair, t).
    fn batch(rows: &[TrendRow<'static>]) -> arrow::array::RecordBatch {
        use std::sync::Arc;

        use arrow::array::{Float64Array, Int64Array, RecordBatch};
        let mut columns = key_columns(rows.iter().map(|r| [r.0, r.1, r.2, r.3]));
        columns.push(Arc::new(Int64Array::from(rows.iter().map(|r| r.4).collect::<Vec<_>>())));
        columns.push(Arc::new(Float64Array::from(rows.iter().map(|r| r.5).collect::<Vec<_>>())));
        RecordBatch::try_new(dfr_plugin_sdk::trends_schema(), columns).expect("a valid batch")
    }

    #[test]
    fn collector_hands_each_object_to_the_sink_as_it_completes() {
        let mut c = TrendCollector::new(0.0, Vec::new());
        c.observe(&batch(&[
            ("o1", "x", "p", "q", 1, Some(0.1)),
            ("o1", "x", "p", "q", 2, Some(-0.4)),
        ]))
        .expect("observes");
        assert!(c.sink.is_empty(), "o1 may continue in the next batch");
        c.observe(&batch(&[("o1", "x", "p", "q", 3, Some(0.2)), ("o2", "x", "p", "q", 1, None)]))
            .expect("observes");
        assert_eq!(c.sink.len(), 1, "o1 completed when o2 began");
        assert_eq!(c.sink[0].summary.peak_t, Some(2));
        assert_eq!(c.sink[0].summary.local_peaks, vec![2]);
        let (objects, classes) = c.finish().expect("finishes");
        assert_eq!(objects.len(), 2);
        assert_eq!(objects[1].summary.peak_t, None, "o2 has no value");
        assert_eq!(classes.len(), 1);
        assert_eq!(classes[0].trend.objects, 2);
    }

    #[test]
    fn names_get_ids_in_order_of_first_appearance_and_keep_them() {
        let mut index = NameIndex::new();
        let ids: Vec<usize> =
            ["lift", "lift", "put", "lift", "drop", "put"].iter().map(|n| index.of(n)).collect();
        assert_eq!(ids, [0, 0, 1, 0, 2, 1]);
        assert_eq!(index.names(), ["lift", "put", "drop"]);
        let mut pairs = PairIndex::new();
        let ids: Vec<usize> = [("a", "b"), ("a", "c"), ("a", "b"), ("b", "c"), ("a", "c")]
            .iter()
            .map(|(x, y)| pairs.of(x, y))
            .collect();
        assert_eq!(ids, [0, 1, 0, 2, 1]);
        assert_eq!(pairs.names(2), ("b", "c"));
    }

    /// A panel of 12 sensors whose objects have these lengths: values in [0, 1], every 37th
    /// reading missing, two classes, every third object without a split.
    fn panel(lengths: &[usize]) -> arrow::array::RecordBatch {
        use dfr_plugin_sdk::panel::{PanelBatchBuilder, RecordedObject, SensorMeta, Series, Split};
        let meta: Vec<SensorMeta> =
            (0..12).map(|i| SensorMeta::continuous(format!("s{i}"))).collect();
        let mut builder = PanelBatchBuilder::new(&meta);
        let mut k = 0u64;
        for (o, &len) in lengths.iter().enumerate() {
            let series = (0..12)
                .map(|_| {
                    Series::Continuous(
                        (0..len)
                            .map(|_| {
                                k += 1;
                                if k % 37 == 5 { f64::NAN } else { ((k * 53) % 97) as f64 / 96.0 }
                            })
                            .collect(),
                    )
                })
                .collect();
            builder.push(&RecordedObject {
                id: format!("object-{o}"),
                label: ["lift", "put", "push"][o % 3].into(),
                split: (o % 3 != 0).then_some(Split::Train),
                t: (0..len).map(|i| i as f64).collect(),
                series,
            });
        }
        builder.finish()
    }

    /// The stock dFr miner's output for `panel` in `layout`, cut into batches of `rows` rows
    /// (so that objects span batches).
    fn mined(
        panel: &arrow::array::RecordBatch,
        layout: &str,
        rows: usize,
    ) -> Vec<arrow::array::RecordBatch> {
        use arrow::array::RecordBatchIterator;
        use dfr_plugin_dfr::DfrMiner;
        use dfr_plugin_sdk::serde_json::json;
        use dfr_plugin_sdk::{BatchReader, Params, Stage};
        let params = Params::of::<DfrMiner>(json!({"layout": layout})).expect("parameters");
        let mut miner = DfrMiner::new(params).expect("a miner");
        let input: BatchReader =
            Box::new(RecordBatchIterator::new([Ok(panel.clone())], panel.schema()));
        let mut out = Vec::new();
        for batch in miner.apply(input).expect("mines") {
            let batch = batch.expect("a batch");
            let mut at = 0;
            while at < batch.num_rows() {
                let n = rows.min(batch.num_rows() - at);
                out.push(batch.slice(at, n));
                at += n;
            }
        }
        out
    }

    fn collected(batches: &[arrow::array::RecordBatch]) -> (Vec<ObjectTrend>, Vec<ClassPairTrend>) {
        let mut c = TrendCollector::new(0.05, Vec::new());
        for b in batches {
            c.observe(b).expect("observes");
        }
        c.finish().expect("finishes")
    }

    #[test]
    fn the_compact_layout_gives_the_long_layouts_summaries_and_class_trends_bit_for_bit() {
        let mut lengths = vec![10; 700];
        (lengths[2], lengths[9], lengths[10], lengths[11]) = (1, 2, 6, 14);
        let panel = panel(&lengths);
        let (long_objects, long_classes) = collected(&mined(&panel, "long", 1000));
        let (objects, classes) = collected(&mined(&panel, "compact", 25));
        assert_eq!(long_objects.len(), 699 * 66, "every object but the one-reading one");
        assert_eq!(classes.len(), 3 * 66);
        assert!(long_objects.iter().any(|o| o.summary.peak_t.is_some() && o.summary.std.is_some()));
        assert!(long_objects.iter().any(|o| o.summary.local_peaks.len() > 1));
        // Debug prints every f64 in its shortest round-trip form: equal text, equal bits.
        assert_eq!(format!("{objects:?}"), format!("{long_objects:?}"));
        assert_eq!(format!("{classes:?}"), format!("{long_classes:?}"));
    }

    #[test]
    fn a_pair_twice_in_one_objects_compact_rows_is_refused() {
        let panel = panel(&[4]);
        let batches = mined(&panel, "compact", 1000);
        let twice =
            arrow::compute::concat_batches(&batches[0].schema(), [&batches[0], &batches[0]])
                .expect("concatenated");
        let mut c = TrendCollector::new(0.0, Vec::new());
        let e = c.observe(&twice).expect_err("the same pair twice");
        assert!(e.to_string().contains("object 'object-0': pair s0,s1 has two"), "{e}");
    }

    #[test]
    fn a_compact_batch_is_collected_as_its_long_rows_are() {
        use std::sync::Arc;

        use arrow::array::{ListArray, RecordBatch, StringArray};
        use arrow::datatypes::Float64Type;
        let text = |v: &[&str]| Arc::new(StringArray::from(v.to_vec())) as arrow::array::ArrayRef;
        // o1 has a short trend with a missing value and an empty one; o2 and o3 only empty ones.
        let values = ListArray::from_iter_primitive::<Float64Type, _, _>([
            Some(vec![Some(0.1), None, Some(-0.7)]),
            Some(vec![]),
            Some(vec![Some(0.4)]),
            Some(vec![]),
            Some(vec![]),
        ]);
        let batch = RecordBatch::try_new(
            dfr_plugin_sdk::compact_trends_schema(),
            vec![
                text(&["o1", "o1", "o1", "o2", "o3"]),
                text(&["x", "x", "x", "y", "y"]),
                Arc::new(StringArray::from(vec![None::<&str>; 5])),
                text(&["p", "p", "q", "p", "p"]),
                text(&["q", "r", "r", "q", "q"]),
                Arc::new(values),
            ],
        )
        .expect("a compact batch");
        let long = dfr_plugin_sdk::compact_to_long(&batch).expect("long rows");
        let (objects, classes) = collected(std::slice::from_ref(&batch));
        assert_eq!(objects.len(), 2, "empty trends are no trends");
        assert_eq!(format!("{:?}", (objects, classes)), format!("{:?}", collected(&[long])));
    }

    /// One compact row: object, label, a, b and the trend's values.
    type CompactRow<'a> = (&'a str, &'a str, &'a str, &'a str, Vec<Option<f64>>);

    /// A compact trends batch of these rows (no split).
    fn compact(rows: &[CompactRow<'static>]) -> arrow::array::RecordBatch {
        use std::sync::Arc;

        use arrow::array::{ListArray, RecordBatch};
        use arrow::datatypes::Float64Type;
        let mut columns = key_columns(rows.iter().map(|r| [r.0, r.1, r.2, r.3]));
        columns.push(Arc::new(ListArray::from_iter_primitive::<Float64Type, _, _>(
            rows.iter().map(|r| Some(r.4.clone())),
        )));
        RecordBatch::try_new(dfr_plugin_sdk::compact_trends_schema(), columns)
            .expect("a compact batch")
    }

    /// The summaries and class trends of compact batches, and of the same batches as long rows:
    /// the fast paths must give what the long path gives.
    fn both_ways(batches: &[arrow::array::RecordBatch]) {
        let long: Vec<_> = batches
            .iter()
            .map(|b| dfr_plugin_sdk::compact_to_long(b).expect("long rows"))
            .collect();
        let (objects, classes) = collected(batches);
        let (long_objects, long_classes) = collected(&long);
        assert_eq!(format!("{objects:?}"), format!("{long_objects:?}"));
        assert_eq!(format!("{classes:?}"), format!("{long_classes:?}"));
    }

    #[test]
    fn the_pairs_cycle_fast_path_gives_the_row_by_row_answer_wherever_the_cycle_breaks() {
        let v = |x: f64| vec![Some(x), Some(-2.0 * x), Some(0.5 * x), Some(x * x)];
        let gap = |x: f64| vec![Some(x), None, Some(0.5 * x)];
        // The first object sets the cycle (p,q), (p,r), (q,r); the others follow it, leave a
        // pair out, take them in another order, carry missing values or a shorter trend, and
        // continue across batches at every point of the cycle.
        let rows: Vec<CompactRow<'_>> = vec![
            ("o1", "x", "p", "q", v(0.1)),
            ("o1", "x", "p", "r", v(0.2)),
            ("o1", "x", "q", "r", v(0.3)),
            ("o2", "y", "p", "q", v(0.4)),
            ("o2", "y", "p", "r", gap(0.5)),
            ("o2", "y", "q", "r", v(0.6)),
            ("o3", "x", "p", "q", v(0.7)),
            ("o3", "x", "q", "r", v(0.8)),
            ("o4", "x", "p", "r", v(0.9)),
            ("o4", "x", "p", "q", v(1.0)),
            ("o4", "x", "q", "r", v(1.1)),
            ("o5", "y", "p", "q", vec![Some(0.3)]),
            ("o5", "y", "p", "r", v(1.2)),
            ("o5", "y", "q", "r", vec![]),
            ("o6", "y", "p", "q", v(1.3)),
            ("o6", "y", "p", "r", v(1.4)),
            ("o6", "y", "q", "r", v(1.5)),
            ("o7", "x", "p", "q", v(1.6)),
            ("o7", "x", "p", "r", v(1.7)),
            ("o7", "x", "q", "r", v(1.8)),
        ];
        for size in 1..=rows.len() {
            let batches: Vec<_> = rows.chunks(size).map(compact).collect();
            both_ways(&batches);
        }
        let (objects, _) = collected(&[compact(&rows)]);
        assert_eq!(objects.len(), 19, "o3 has two pairs and o5's empty trend is none");
        assert_eq!(objects[4].summary.peak_t, Some(1), "o2's trend with a gap");
        assert_eq!(objects[4].summary.mean, Some(0.375), "o2's gap is left out");
    }

    #[test]
    fn a_pair_repeated_after_the_cycles_fast_path_is_refused() {
        let v = vec![Some(0.1), Some(0.2)];
        let first: Vec<CompactRow<'_>> =
            vec![("o1", "x", "p", "q", v.clone()), ("o1", "x", "p", "r", v.clone())];
        // o2 follows the cycle in the first batch, then repeats (p,q) in the next.
        let second: Vec<CompactRow<'_>> =
            vec![("o2", "x", "p", "q", v.clone()), ("o2", "x", "p", "r", v.clone())];
        let third: Vec<CompactRow<'_>> = vec![("o2", "x", "p", "q", v.clone())];
        let mut c = TrendCollector::new(0.0, Vec::new());
        c.observe(&compact(&first)).expect("o1");
        c.observe(&compact(&second)).expect("o2 on the cycle");
        let e = c.observe(&compact(&third)).expect_err("(p,q) twice for o2");
        assert!(e.to_string().contains("object 'o2': pair p,q has two"), "{e}");
        // Within one batch too, and for objects whose ids differ only in their last byte.
        let mut c = TrendCollector::new(0.0, Vec::new());
        let rows: Vec<CompactRow<'_>> = vec![
            ("oa", "x", "p", "q", v.clone()),
            ("oa", "x", "p", "r", v.clone()),
            ("ob", "x", "p", "q", v.clone()),
            ("ob", "x", "p", "r", v.clone()),
            ("ob", "x", "p", "q", v.clone()),
        ];
        let e = c.observe(&compact(&rows)).expect_err("(p,q) twice for ob");
        assert!(e.to_string().contains("object 'ob': pair p,q has two"), "{e}");
        assert_eq!(c.sink.len(), 4, "oa and ob's first two rows were handed on");
    }

    #[test]
    fn short_texts_compare_by_every_byte() {
        assert!(same_text(b"object-17", b"object-17"));
        assert!(!same_text(b"object-17", b"object-18"));
        assert!(!same_text(b"object-1", b"object-17"));
        assert!(same_text(b"", b""));
        let long = "x".repeat(40);
        assert!(same_text(long.as_bytes(), long.as_bytes()));
        assert!(!same_text(long.as_bytes(), "y".repeat(40).as_bytes()));
    }

    /// A sink that refuses everything.
    struct Full;

    impl ObjectTrendSink for Full {
        type Error = std::io::Error;

        fn accept(&mut self, _: ObjectTrendRef<'_>) -> Result<(), Self::Error> {
            Err(std::io::Error::other("disk full"))
        }
    }

    #[test]
    fn a_sink_error_stops_the_stream() {
        let mut c = TrendCollector::new(0.0, Full);
        let rows = [("o1", "x", "p", "q", 1, Some(0.1)), ("o2", "x", "p", "q", 1, Some(0.1))];
        let e = c.observe(&batch(&rows)).expect_err("the sink refuses o1");
        assert!(e.to_string().contains("disk full"), "{e}");
    }
}
