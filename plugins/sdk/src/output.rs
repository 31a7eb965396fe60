//! Builders of the tables stages write: [`TrendsBuilder`] for a miner's trends (the layout of
//! docs/plugins.md, "The trends layout") and [`FeaturesBuilder`] for a feature stage's rows.
//! Both cut batches of the stream's schema, so a stage appends rows and hands out
//! [`finish`](TrendsBuilder::finish)ed batches as they fill.

use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Builder, Int64Builder, RecordBatch, StringBuilder};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;

use crate::metadata::{features_schema, trends_schema};

/// Rows a stage gathers before it cuts a batch (a batch may exceed it by one object's rows).
pub const BATCH_ROWS: usize = 64 * 1024;

/// An object's keys, as every table kind starts with them.
#[derive(Debug, Clone, Copy)]
pub struct Keys<'a> {
    /// `object_id`.
    pub id: &'a str,
    /// `label`.
    pub label: &'a str,
    /// `split` (`None`: null).
    pub split: Option<&'a str>,
}

/// Rows of a trends table: `object_id, label, split, a, b, t, dfr`, `t` 1-based; a value that is
/// not finite (NaN from a missing reading, an overflow) is written null.
#[derive(Debug)]
pub struct TrendsBuilder {
    schema: SchemaRef,
    object_id: StringBuilder,
    label: StringBuilder,
    split: StringBuilder,
    a: StringBuilder,
    b: StringBuilder,
    t: Int64Builder,
    value: Float64Builder,
    rows: usize,
}

impl Default for TrendsBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl TrendsBuilder {
    /// An empty builder of [`trends_schema`] batches.
    pub fn new() -> Self {
        TrendsBuilder {
            schema: trends_schema(),
            object_id: StringBuilder::new(),
            label: StringBuilder::new(),
            split: StringBuilder::new(),
            a: StringBuilder::new(),
            b: StringBuilder::new(),
            t: Int64Builder::new(),
            value: Float64Builder::new(),
            rows: 0,
        }
    }

    /// The schema of the batches it makes.
    pub fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }

    /// Rows gathered since the last batch.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Whether at least [`BATCH_ROWS`] rows are gathered (time to cut a batch).
    pub fn is_full(&self) -> bool {
        self.rows >= BATCH_ROWS
    }

    /// Appends one pair's trend of one object: `values[t − 1]` at t = 1, 2, ….
    pub fn trend(&mut self, keys: Keys<'_>, a: &str, b: &str, values: &[f64]) {
        for (i, &v) in values.iter().enumerate() {
            self.row(keys, a, b, i as i64 + 1, v);
        }
    }

    /// Appends one row.
    pub fn row(&mut self, keys: Keys<'_>, a: &str, b: &str, t: i64, value: f64) {
        self.object_id.append_value(keys.id);
        self.label.append_value(keys.label);
        self.split.append_option(keys.split);
        self.a.append_value(a);
        self.b.append_value(b);
        self.t.append_value(t);
        self.value.append_option(value.is_finite().then_some(value));
        self.rows += 1;
    }

    /// The gathered rows as a batch; the builder is empty afterwards.
    pub fn finish(&mut self) -> Result<RecordBatch, ArrowError> {
        let columns: Vec<ArrayRef> = vec![
            Arc::new(self.object_id.finish()),
            Arc::new(self.label.finish()),
            Arc::new(self.split.finish()),
            Arc::new(self.a.finish()),
            Arc::new(self.b.finish()),
            Arc::new(self.t.finish()),
            Arc::new(self.value.finish()),
        ];
        self.rows = 0;
        RecordBatch::try_new(self.schema.clone(), columns)
    }
}

/// Rows of a features table: `object_id, label, split`, then one nullable float per feature.
#[derive(Debug)]
pub struct FeaturesBuilder {
    schema: SchemaRef,
    object_id: StringBuilder,
    label: StringBuilder,
    split: StringBuilder,
    features: Vec<Float64Builder>,
    rows: usize,
}

impl FeaturesBuilder {
    /// A builder for these feature columns, in order.
    pub fn new(names: &[String]) -> Self {
        FeaturesBuilder {
            schema: features_schema(names),
            object_id: StringBuilder::new(),
            label: StringBuilder::new(),
            split: StringBuilder::new(),
            features: names.iter().map(|_| Float64Builder::new()).collect(),
            rows: 0,
        }
    }

    /// The schema of the batches it makes.
    pub fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }

    /// Rows gathered since the last batch.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Appends one object's row; `values` has one entry per feature (`None`, NaN: missing).
    pub fn row(&mut self, keys: Keys<'_>, values: &[Option<f64>]) -> Result<(), ArrowError> {
        if values.len() != self.features.len() {
            return Err(ArrowError::InvalidArgumentError(format!(
                "object '{}' has {} feature values for {} features",
                keys.id,
                values.len(),
                self.features.len()
            )));
        }
        self.object_id.append_value(keys.id);
        self.label.append_value(keys.label);
        self.split.append_option(keys.split);
        for (builder, v) in self.features.iter_mut().zip(values) {
            builder.append_option(v.filter(|x| x.is_finite()));
        }
        self.rows += 1;
        Ok(())
    }

    /// The gathered rows as a batch; the builder is empty afterwards.
    pub fn finish(&mut self) -> Result<RecordBatch, ArrowError> {
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(self.object_id.finish()),
            Arc::new(self.label.finish()),
            Arc::new(self.split.finish()),
        ];
        columns.extend(self.features.iter_mut().map(|f| Arc::new(f.finish()) as ArrayRef));
        self.rows = 0;
        RecordBatch::try_new(self.schema.clone(), columns)
    }
}

#[cfg(test)]
mod tests {
    use arrow::array::{Array, AsArray};
    use arrow::datatypes::{Float64Type, Int64Type};

    use super::*;
    use crate::metadata::TableKind;

    #[test]
    fn trends_rows_are_one_based_and_non_finite_values_null() {
        let mut b = TrendsBuilder::new();
        let keys = Keys { id: "o", label: "lift", split: None };
        b.trend(keys, "x", "y", &[0.5, f64::NAN, f64::INFINITY]);
        let batch = b.finish().expect("batch");
        TableKind::Trends.check_schema(&batch.schema()).expect("a trends table");
        let t = batch.column(5).as_primitive::<Int64Type>();
        assert_eq!(t.values().to_vec(), vec![1, 2, 3]);
        let v = batch.column(6).as_primitive::<Float64Type>();
        assert_eq!((v.value(0), v.is_null(1), v.is_null(2)), (0.5, true, true));
        assert!(batch.column(2).is_null(0));
        assert_eq!(b.rows(), 0);
    }

    #[test]
    fn feature_rows_need_one_value_per_feature() {
        let mut b = FeaturesBuilder::new(&["f".into(), "g".into()]);
        let keys = Keys { id: "o", label: "c", split: Some("train") };
        b.row(keys, &[Some(1.0), Some(f64::NAN)]).expect("row");
        assert!(b.row(keys, &[Some(1.0)]).is_err());
        let batch = b.finish().expect("batch");
        TableKind::Features.check_schema(&batch.schema()).expect("a features table");
        assert!(batch.column(4).is_null(0), "NaN is written missing");
    }
}
