//! Peaks and summaries of mined trends (DESIGN.md 2.6): the "points of covariance" analysts
//! ask about.
//!
//! A trend is one (object, pair)'s dFr values over t = 1 … T−1. Its peak is
//! `argmax_t |dFr_t|` (the first on ties) with its signed value; its local peaks are the t whose
//! |dFr_t| is above both neighbours' (one neighbour at the ends) and at least a threshold. A
//! class-level trend is the mean trend of a (class, pair) over the class's objects, with its own
//! peak and a support: the share of the class's objects whose own peak is at the same t.

use serde::Serialize;

/// What analysts read off one trend.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrendSummary {
    /// The peak's t (1-based), `None` when every value is missing.
    pub peak_t: Option<usize>,
    /// dFr at the peak (signed).
    pub peak_value: Option<f64>,
    /// Mean dFr over the present values (signed).
    pub mean: Option<f64>,
    /// Largest |dFr|.
    pub max_abs: Option<f64>,
    /// Standard deviation of dFr over the present values (population, ddof = 0).
    pub std: Option<f64>,
    /// Local peaks (1-based t), in time order.
    pub local_peaks: Vec<usize>,
}

impl TrendSummary {
    /// Summarises a trend whose values are `values[t − 1]` (missing values are skipped);
    /// local peaks must reach `local_threshold` in magnitude.
    pub fn of(values: &[Option<f64>], local_threshold: f64) -> TrendSummary {
        let mut peak: Option<(usize, f64)> = None;
        let (mut sum, mut sum_sq, mut n) = (0.0, 0.0, 0usize);
        for (i, v) in values.iter().enumerate() {
            let Some(v) = *v else { continue };
            if peak.is_none_or(|(_, p)| v.abs() > p.abs()) {
                peak = Some((i + 1, v));
            }
            sum += v;
            sum_sq += v * v;
            n += 1;
        }
        let mean = (n > 0).then(|| sum / n as f64);
        let std = mean.map(|m| (sum_sq / n as f64 - m * m).max(0.0).sqrt());
        let magnitude = |i: usize| values.get(i).copied().flatten().map(f64::abs);
        let local_peaks = (0..values.len())
            .filter(|&i| {
                let Some(here) = magnitude(i) else { return false };
                let left = if i == 0 { None } else { magnitude(i - 1) };
                let right = magnitude(i + 1);
                here >= local_threshold
                    && left.is_none_or(|l| here > l)
                    && right.is_none_or(|r| here > r)
                    && (left.is_some() || right.is_some())
            })
            .map(|i| i + 1)
            .collect();
        TrendSummary {
            peak_t: peak.map(|(t, _)| t),
            peak_value: peak.map(|(_, v)| v),
            mean,
            max_abs: peak.map(|(_, v)| v.abs()),
            std,
            local_peaks,
        }
    }
}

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
    fn peak_is_the_largest_magnitude_first_on_ties() {
        let s = TrendSummary::of(&[Some(0.1), Some(-0.5), Some(0.5), None], 0.0);
        assert_eq!((s.peak_t, s.peak_value), (Some(2), Some(-0.5)));
        assert_eq!(s.max_abs, Some(0.5));
        assert!((s.mean.unwrap_or(0.0) - 0.1 / 3.0).abs() < 1e-12);
        let all_missing = TrendSummary::of(&[None, None], 0.0);
        assert_eq!((all_missing.peak_t, all_missing.mean), (None, None));
    }

    #[test]
    fn local_peaks_are_above_both_neighbours_and_the_threshold() {
        let v = [Some(0.3), Some(0.1), Some(0.6), Some(0.2), Some(0.25), Some(0.05)];
        assert_eq!(TrendSummary::of(&v, 0.0).local_peaks, vec![1, 3, 5]);
        assert_eq!(TrendSummary::of(&v, 0.28).local_peaks, vec![1, 3]);
        // A plateau is no peak; a missing neighbour is no comparison.
        let plateau = [Some(0.5), Some(0.5), None, Some(0.4)];
        assert_eq!(TrendSummary::of(&plateau, 0.0).local_peaks, Vec::<usize>::new());
    }

    #[test]
    fn std_is_the_population_standard_deviation() {
        let s = TrendSummary::of(&[Some(1.0), Some(3.0)], 0.0);
        assert_eq!(s.std, Some(1.0));
    }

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
