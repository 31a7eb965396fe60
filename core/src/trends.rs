//! Peaks and summaries of mined trends (DESIGN.md 2.6): the "points of covariance" analysts
//! ask about.
//!
//! A trend is one (object, pair)'s dFr values over t = 1 … T−1. Its peak is
//! `argmax_t |dFr_t|` (the first on ties) with its signed value; its local peaks are the t whose
//! |dFr_t| is above both neighbours' (one neighbour at the ends) and at least a threshold. A
//! class-level trend is the mean trend of a (class, pair) over the class's objects, with its own
//! peak and a support: the share of the class's objects whose own peak is at the same t.

use serde::Serialize;

pub use dfr_plugin_sdk::TrendSummary;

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

/// Accumulates the objects' trends of one (class, pair).
#[derive(Debug, Clone, Default)]
pub struct ClassTrendBuilder {
    sums: Vec<f64>,
    counts: Vec<usize>,
    peaks: Vec<Option<usize>>,
}

impl ClassTrendBuilder {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one object's trend.
    pub fn add(&mut self, values: &[Option<f64>]) {
        if self.sums.len() < values.len() {
            self.sums.resize(values.len(), 0.0);
            self.counts.resize(values.len(), 0);
        }
        for (i, v) in values.iter().enumerate() {
            if let Some(v) = v {
                self.sums[i] += v;
                self.counts[i] += 1;
            }
        }
        self.peaks.push(TrendSummary::of(values, f64::INFINITY).peak_t);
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
        let objects = self.peaks.len();
        let agree = self.peaks.iter().filter(|p| p.is_some() && **p == summary.peak_t).count();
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

/// A sensor pair by name, and a trend's values by t − 1.
type PairValues = ((String, String), Vec<Option<f64>>);

/// Collects summaries from a trends stream (rows grouped by object, in any t and pair order
/// within an object) as it streams past: per-object summaries as each object completes, and
/// per-(class, pair) accumulators for the class-level trends. Memory holds one object's trends
/// plus one accumulator per (class, pair).
#[derive(Debug, Default)]
pub struct TrendCollector {
    local_threshold: f64,
    current: Option<(String, String)>,
    values: Vec<PairValues>,
    index: std::collections::HashMap<(String, String), usize>,
    objects: Vec<ObjectTrend>,
    classes: std::collections::BTreeMap<(String, String, String), ClassTrendBuilder>,
}

impl TrendCollector {
    /// A collector whose local peaks must reach `local_threshold` in magnitude.
    pub fn new(local_threshold: f64) -> Self {
        TrendCollector { local_threshold, ..Self::default() }
    }

    /// Observes one trends batch (`object_id, label, split, a, b, t, dfr`).
    pub fn observe(
        &mut self,
        batch: &arrow::array::RecordBatch,
    ) -> Result<(), arrow::error::ArrowError> {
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
            if self.current.as_ref().is_none_or(|(id, _)| id != ids.value(r)) {
                self.end_object();
                self.current = Some((ids.value(r).to_string(), labels.value(r).to_string()));
            }
            let pair = (a.value(r).to_string(), b.value(r).to_string());
            let slot = match self.index.get(&pair) {
                Some(&i) => i,
                None => {
                    self.index.insert(pair.clone(), self.values.len());
                    self.values.push((pair, Vec::new()));
                    self.values.len() - 1
                }
            };
            let index = (t.value(r).max(1) - 1) as usize;
            let values = &mut self.values[slot].1;
            if values.len() <= index {
                values.resize(index + 1, None);
            }
            values[index] = (!dfr.is_null(r)).then(|| dfr.value(r));
        }
        Ok(())
    }

    fn end_object(&mut self) {
        let Some((id, class)) = self.current.take() else { return };
        self.index.clear();
        for ((a, b), values) in self.values.drain(..) {
            self.classes.entry((class.clone(), a.clone(), b.clone())).or_default().add(&values);
            self.objects.push(ObjectTrend {
                object_id: id.clone(),
                class: class.clone(),
                a,
                b,
                summary: TrendSummary::of(&values, self.local_threshold),
            });
        }
    }

    /// The object-level summaries (in stream order) and the class-level trends (by class, pair).
    pub fn finish(mut self) -> (Vec<ObjectTrend>, Vec<ClassPairTrend>) {
        self.end_object();
        let classes = self
            .classes
            .into_iter()
            .map(|((class, a, b), builder)| ClassPairTrend { class, a, b, trend: builder.finish() })
            .collect();
        (self.objects, classes)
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
}
