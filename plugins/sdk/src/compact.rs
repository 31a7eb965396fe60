//! The compact trends layout (docs/plugins.md, "The compact trends layout"): one row per
//! (object, pair) — `object_id, label, split, a, b, values`, `values` a list of Float64 whose
//! item i is the value at t = i + 1 (a null item: no value there) — beside the long layout of
//! one row per value (`object_id, label, split, a, b, t, dfr`).
//!
//! Why it exists: the long layout repeats five strings on every value. For the 100 000 × 12 × 10
//! panel of issue #17 that is 59.4 M rows a miner builds with strings and a collector parses
//! back into ids; the compact layout carries the same values in 6.6 M rows, each name once per
//! trend. A miner offers it by declaring the parameter [`LAYOUT_PARAM`] with the choices `long`
//! and `compact` ([`TrendsLayout::param_spec`], default `long`); a host that reads the compact
//! layout (`dfr mine`) asks for it, everything else gets the long layout, and
//! [`long_trends`] is the one conversion from compact to long for readers that want rows.
//!
//! `values` is a `List`, not a `FixedSizeList`: a stream's schema is fixed before its first
//! batch, and a miner does not know then how many values every object's trends will have (with
//! `--timepoints all` objects differ). Readers also accept `LargeList` and `FixedSizeList` of
//! Float64 or Float32.

use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, Float64Array, Int64Array, RecordBatch, RecordBatchIterator,
    UInt64Array,
};
use arrow::buffer::{NullBuffer, OffsetBuffer};
use arrow::compute::{cast, take};
use arrow::datatypes::{DataType, Field, Float64Type, Schema, SchemaRef};
use arrow::error::ArrowError;
use serde_json::json;

use crate::metadata::{ParamSpec, ParamType, PluginMetadata, trend_key_fields, trends_schema};
use crate::stage::{BatchReader, Params, StageError};

/// The parameter by which a miner offers the compact layout (choices `long`, `compact`).
pub const LAYOUT_PARAM: &str = "layout";

/// The name of the compact layout's list column.
pub const VALUES_COLUMN: &str = "values";

/// Which of the two trends layouts a table or a stream has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrendsLayout {
    /// One row per value: `object_id, label, split, a, b, t, dfr`.
    #[default]
    Long,
    /// One row per (object, pair): `object_id, label, split, a, b, values`.
    Compact,
}

impl TrendsLayout {
    /// The layout's name, as the [`LAYOUT_PARAM`] parameter takes it.
    pub fn name(self) -> &'static str {
        match self {
            TrendsLayout::Long => "long",
            TrendsLayout::Compact => "compact",
        }
    }

    /// The parameter a miner declares to offer the compact layout: `layout`, a string of
    /// `long` (the default) or `compact`.
    pub fn param_spec() -> ParamSpec {
        ParamSpec::new(
            LAYOUT_PARAM,
            ParamType::String,
            json!("long"),
            "the trends layout written: long (one row per value) or compact (one row per \
             object and pair, the values as a list); dfr mine asks for compact",
        )
        .choices(&["long", "compact"])
    }

    /// The layout a stage was asked for: its [`LAYOUT_PARAM`] parameter, `long` when absent.
    pub fn from_params(params: &Params) -> Result<Self, StageError> {
        match params.values().get(LAYOUT_PARAM) {
            None => Ok(TrendsLayout::Long),
            Some(_) => match params.str(LAYOUT_PARAM)? {
                "long" => Ok(TrendsLayout::Long),
                "compact" => Ok(TrendsLayout::Compact),
                other => Err(StageError::InvalidArgument(format!(
                    "parameter '{LAYOUT_PARAM}' is '{other}'; it must be long or compact"
                ))),
            },
        }
    }

    /// Whether a plugin offers the compact layout: it writes trends and declares
    /// [`LAYOUT_PARAM`] as a string whose choices include `compact`.
    pub fn declared_by(metadata: &PluginMetadata) -> bool {
        metadata.output == crate::TableKind::Trends
            && metadata.parameters.iter().any(|p| {
                p.name == LAYOUT_PARAM
                    && p.ty == ParamType::String
                    && p.choices.iter().any(|c| c == "compact")
            })
    }

    /// The layout of a trends schema: compact when its sixth column is [`VALUES_COLUMN`], else
    /// long (whether it is a valid trends table is `TableKind::Trends.check_schema`'s to say).
    pub fn of_schema(schema: &Schema) -> TrendsLayout {
        match schema.fields().get(5) {
            Some(f) if f.name() == VALUES_COLUMN => TrendsLayout::Compact,
            _ => TrendsLayout::Long,
        }
    }
}

/// Whether `ty` is a type the compact layout's `values` column may have: a list (`List`,
/// `LargeList` or `FixedSizeList`) of Float64 or Float32.
pub fn is_values_type(ty: &DataType) -> bool {
    let float = |f: &Field| matches!(f.data_type(), DataType::Float64 | DataType::Float32);
    match ty {
        DataType::List(f) | DataType::LargeList(f) | DataType::FixedSizeList(f, _) => float(f),
        _ => false,
    }
}

/// The type of the `values` column as the SDK writes it: a list of nullable Float64.
pub fn values_type() -> DataType {
    DataType::List(Arc::new(Field::new_list_field(DataType::Float64, true)))
}

/// The schema of a compact trends table: `object_id, label, split, a, b, values`, tagged
/// `dfr.table = trends` and `dfr.layout = compact`.
pub fn compact_trends_schema() -> SchemaRef {
    let mut fields = trend_key_fields();
    fields.push(Field::new(VALUES_COLUMN, values_type(), false));
    let metadata = std::collections::HashMap::from([
        ("dfr.table".to_string(), "trends".to_string()),
        ("dfr.layout".to_string(), "compact".to_string()),
    ]);
    Arc::new(Schema::new(fields).with_metadata(metadata))
}

/// A compact batch's `values` column, read in place: each row's trend as a slice of the list's
/// values and their validity, without copying.
#[derive(Debug, Clone)]
pub struct CompactValues {
    offsets: OffsetBuffer<i32>,
    rows: Option<NullBuffer>,
    values: Float64Array,
}

/// One trend of a compact row: its values at t = 1 … [`TrendValues::len`].
#[derive(Debug, Clone, Copy)]
pub struct TrendValues<'a> {
    values: &'a [f64],
    nulls: Option<&'a NullBuffer>,
    offset: usize,
}

impl<'a> TrendValues<'a> {
    /// How many steps the trend has.
    #[inline]
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether it has none.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The value at t = i + 1, `None` where the item is null.
    #[inline]
    pub fn get(&self, i: usize) -> Option<f64> {
        match self.nulls {
            Some(n) if n.is_null(self.offset + i) => None,
            _ => Some(self.values[i]),
        }
    }

    /// The values at t = 1 … [`TrendValues::len`] as one slice when none of them is missing
    /// (the common case, read without an `Option` per value), else `None`.
    #[inline]
    pub fn present(&self) -> Option<&'a [f64]> {
        match self.nulls {
            Some(n) if (0..self.values.len()).any(|i| n.is_null(self.offset + i)) => None,
            _ => Some(self.values),
        }
    }
}

impl CompactValues {
    /// Reads a `values` column (any type [`is_values_type`] accepts; cast to a list of Float64
    /// unless it is one already).
    pub fn of(column: &ArrayRef) -> Result<Self, ArrowError> {
        if !is_values_type(column.data_type()) {
            return Err(ArrowError::InvalidArgumentError(format!(
                "the compact trends column '{VALUES_COLUMN}' is {}, not a list of floats",
                column.data_type()
            )));
        }
        let column = match column.data_type() {
            DataType::List(f) if f.data_type() == &DataType::Float64 => column.clone(),
            _ => cast(column, &values_type())?,
        };
        let list = column.as_list::<i32>();
        let values = list.values().as_primitive::<Float64Type>().clone();
        Ok(CompactValues { offsets: list.offsets().clone(), rows: list.nulls().cloned(), values })
    }

    /// The trend of row `r` (a null list is a trend without steps).
    #[inline]
    pub fn trend(&self, r: usize) -> TrendValues<'_> {
        let (start, end) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
        let end = if self.rows.as_ref().is_some_and(|n| n.is_null(r)) { start } else { end };
        TrendValues {
            values: &self.values.values()[start..end],
            nulls: self.values.nulls(),
            offset: start,
        }
    }

    /// Whether every row of `start..end` has at least one step (no null list, no empty one):
    /// from the offsets alone.
    #[inline]
    pub fn steps_in_every_row(&self, start: usize, end: usize) -> bool {
        let no_null_rows = match &self.rows {
            None => true,
            Some(n) => (start..end).all(|r| n.is_valid(r)),
        };
        no_null_rows && self.offsets[start..=end].windows(2).all(|w| w[1] > w[0])
    }

    /// Where row `r`'s values start in [`CompactValues::values`].
    fn start(&self, r: usize) -> usize {
        self.offsets[r] as usize
    }

    /// All rows' values, end to end.
    fn values(&self) -> &Float64Array {
        &self.values
    }
}

/// How many values a trends batch holds: its rows for the long layout, the items of its lists
/// for the compact one (the rows the long layout would have).
pub fn trend_values(batch: &RecordBatch) -> usize {
    match TrendsLayout::of_schema(&batch.schema()) {
        TrendsLayout::Long => batch.num_rows(),
        TrendsLayout::Compact => CompactValues::of(batch.column(5))
            .map(|v| match &v.rows {
                // Without null lists, the items are the span of the offsets.
                None => (v.offsets.last() - v.offsets.first()).max(0) as usize,
                Some(_) => (0..batch.num_rows()).map(|r| v.trend(r).len()).sum(),
            })
            .unwrap_or(0),
    }
}

/// A compact trends batch as the long layout's rows (schema [`trends_schema`]): each object's
/// rows t by t, the pairs in the batch's row order at each t — the order the dFr miner writes
/// the long layout in — and a null item as a row with a null value. An object whose rows span
/// two batches stays one contiguous run of rows, its pairs split between the two parts.
pub fn compact_to_long(batch: &RecordBatch) -> Result<RecordBatch, ArrowError> {
    if batch.num_columns() != 6 {
        return Err(ArrowError::InvalidArgumentError(format!(
            "a compact trends batch has 6 columns, this one has {}",
            batch.num_columns()
        )));
    }
    let lists = CompactValues::of(batch.column(5))?;
    let text = |i: usize| cast(batch.column(i), &DataType::Utf8);
    let ids = text(0)?;
    let id = ids.as_string::<i32>();
    let n = batch.num_rows();
    let (mut rows, mut items, mut steps) = (Vec::new(), Vec::new(), Vec::new());
    let mut start = 0;
    while start < n {
        let mut end = start + 1;
        while end < n && id.is_valid(end) == id.is_valid(start) && id.value(end) == id.value(start)
        {
            end += 1;
        }
        let longest = (start..end).map(|r| lists.trend(r).len()).max().unwrap_or(0);
        for step in 0..longest {
            for r in start..end {
                if step < lists.trend(r).len() {
                    rows.push(r as u64);
                    items.push((lists.start(r) + step) as u64);
                    steps.push(step as i64 + 1);
                }
            }
        }
        start = end;
    }
    let rows = UInt64Array::from(rows);
    let keys = [ids, text(1)?, text(2)?, text(3)?, text(4)?];
    let mut columns =
        keys.iter().map(|k| take(k.as_ref(), &rows, None)).collect::<Result<Vec<_>, _>>()?;
    columns.push(Arc::new(Int64Array::from(steps)));
    columns.push(take(lists.values(), &UInt64Array::from(items), None)?);
    RecordBatch::try_new(trends_schema(), columns)
}

/// A trends stream in the long layout: a long stream as it is, a compact one converted batch by
/// batch ([`compact_to_long`]). The one conversion every reader that wants rows uses (`dfr mine
/// --out`, recomputed trends, the SDK's [`TrendObjects`](crate::TrendObjects), the host's pivot).
pub fn long_trends(input: BatchReader) -> BatchReader {
    if TrendsLayout::of_schema(&input.schema()) == TrendsLayout::Long {
        return input;
    }
    let batches = input.map(|b| b.and_then(|b| compact_to_long(&b)));
    Box::new(RecordBatchIterator::new(batches, trends_schema()))
}

#[cfg(test)]
mod tests {
    use arrow::array::{ListArray, StringArray};
    use arrow::datatypes::Int64Type;

    use super::*;

    /// One compact row: object, a, b and the values.
    type Row<'a> = (&'a str, &'a str, &'a str, Vec<Option<f64>>);

    /// A compact batch of these rows (label `lift`, split `train`).
    fn compact(rows: &[Row<'_>]) -> RecordBatch {
        let text = |column: usize| {
            let values = rows.iter().map(|r| [r.0, r.1, r.2][column]);
            Arc::new(StringArray::from(values.collect::<Vec<_>>())) as ArrayRef
        };
        let lift = Arc::new(StringArray::from(vec!["lift"; rows.len()])) as ArrayRef;
        let values = ListArray::from_iter_primitive::<Float64Type, _, _>(
            rows.iter().map(|r| Some(r.3.clone())),
        );
        RecordBatch::try_new(
            compact_trends_schema(),
            vec![
                text(0),
                lift,
                Arc::new(StringArray::from(vec![Some("train"); rows.len()])),
                text(1),
                text(2),
                Arc::new(values),
            ],
        )
        .expect("a compact batch")
    }

    #[test]
    fn compact_rows_become_long_rows_t_by_t_per_object() {
        let batch = compact(&[
            ("o1", "x", "y", vec![Some(0.1), None, Some(0.3)]),
            ("o1", "x", "z", vec![Some(1.0), Some(2.0)]),
            ("o2", "x", "y", vec![Some(-0.5)]),
        ]);
        assert_eq!(trend_values(&batch), 6);
        assert_eq!(trend_values(&batch.slice(1, 2)), 3, "a slice counts its own items");
        let lists = CompactValues::of(batch.column(5)).expect("a values column");
        assert!(lists.steps_in_every_row(0, 3));
        let gappy = compact(&[("o1", "x", "y", vec![Some(0.1)]), ("o1", "x", "z", vec![])]);
        let lists = CompactValues::of(gappy.column(5)).expect("a values column");
        assert!(lists.steps_in_every_row(0, 1) && !lists.steps_in_every_row(0, 2));
        let long = compact_to_long(&batch).expect("converts");
        assert_eq!(long.schema(), trends_schema());
        crate::TableKind::Trends.check_schema(&long.schema()).expect("a long trends table");
        let s = |i: usize| long.column(i).as_string::<i32>().clone();
        let t = long.column(5).as_primitive::<Int64Type>();
        let v = long.column(6).as_primitive::<Float64Type>();
        let got: Vec<(String, String, i64, Option<f64>)> = (0..long.num_rows())
            .map(|r| {
                (
                    s(0).value(r).into(),
                    s(4).value(r).into(),
                    t.value(r),
                    v.is_valid(r).then(|| v.value(r)),
                )
            })
            .collect();
        let want = [
            ("o1", "y", 1, Some(0.1)),
            ("o1", "z", 1, Some(1.0)),
            ("o1", "y", 2, None),
            ("o1", "z", 2, Some(2.0)),
            ("o1", "y", 3, Some(0.3)),
            ("o2", "y", 1, Some(-0.5)),
        ];
        let want: Vec<(String, String, i64, Option<f64>)> =
            want.iter().map(|w| (w.0.into(), w.1.into(), w.2, w.3)).collect();
        assert_eq!(got, want);
        assert_eq!(s(2).value(0), "train");
    }

    #[test]
    fn a_long_stream_passes_as_it_is_and_a_compact_one_is_converted() {
        let batch = compact(&[("o1", "x", "y", vec![Some(0.1), Some(0.2)])]);
        let schema = batch.schema();
        let reader: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], schema));
        let long = long_trends(reader);
        assert_eq!(TrendsLayout::of_schema(&long.schema()), TrendsLayout::Long);
        let rows: usize = long.map(|b| b.expect("converted").num_rows()).sum();
        assert_eq!(rows, 2);
        let empty: BatchReader = Box::new(RecordBatchIterator::new(
            Vec::<Result<RecordBatch, _>>::new(),
            trends_schema(),
        ));
        assert_eq!(long_trends(empty).schema(), trends_schema());
    }

    #[test]
    fn the_layout_parameter_is_declared_once_and_read_with_long_by_default() {
        let spec = TrendsLayout::param_spec();
        spec.check(&json!("compact")).expect("compact");
        assert!(spec.check(&json!("wide")).is_err());
        assert_eq!(TrendsLayout::from_params(&Params::default()).ok(), Some(TrendsLayout::Long));
        let compact =
            Params::new(json!({"layout": "compact"}).as_object().cloned().unwrap_or_default());
        assert_eq!(TrendsLayout::from_params(&compact).ok(), Some(TrendsLayout::Compact));
        assert!(is_values_type(&values_type()));
        assert!(!is_values_type(&DataType::Float64));
    }
}
