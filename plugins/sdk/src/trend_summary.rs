//! The summary of one trend (DESIGN.md 2.6): its peak (`argmax_t |dFr_t|`, the first on ties)
//! with its signed value, mean, largest magnitude, spread and local peaks. It lives in the SDK
//! so that the host's trend store and any plugin (the `summary` feature stage) read a trend
//! the same way.

use serde::Serialize;

/// What analysts read off one trend.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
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
        let mut summary = TrendSummary::default();
        summary.summarise(values, local_threshold);
        summary
    }

    /// [`TrendSummary::of`] into `self`, reusing its list of local peaks: for summarising
    /// millions of trends one after another without an allocation each.
    pub fn summarise(&mut self, values: &[Option<f64>], local_threshold: f64) {
        self.summarise_by(values.len(), |i| values[i], local_threshold);
    }

    /// [`TrendSummary::summarise`] of the trend whose value at t = i + 1 is `value(i)`, for
    /// `i < len`: for trends read in place (a compact trends row's slice of a list,
    /// [`crate::TrendValues`]) without copying them into a `Vec<Option<f64>>` first. The same
    /// operations in the same order, so the same bits.
    #[inline]
    pub fn summarise_by(
        &mut self,
        len: usize,
        value: impl Fn(usize) -> Option<f64>,
        local_threshold: f64,
    ) {
        let mut peak: Option<(usize, f64)> = None;
        let (mut sum, mut sum_sq, mut n) = (0.0, 0.0, 0usize);
        self.local_peaks.clear();
        let mut left: Option<f64> = None; // |dFr| one step back
        let mut here = if len > 0 { value(0).map(f64::abs) } else { None };
        for i in 0..len {
            let v = value(i);
            let right = if i + 1 < len { value(i + 1).map(f64::abs) } else { None };
            if let (Some(v), Some(magnitude)) = (v, here) {
                if peak.is_none_or(|(_, p)| magnitude > p.abs()) {
                    peak = Some((i + 1, v));
                }
                sum += v;
                sum_sq += v * v;
                n += 1;
                if magnitude >= local_threshold
                    && left.is_none_or(|l| magnitude > l)
                    && right.is_none_or(|r| magnitude > r)
                    && (left.is_some() || right.is_some())
                {
                    self.local_peaks.push(i + 1);
                }
            }
            left = here;
            here = right;
        }
        let mean = (n > 0).then(|| sum / n as f64);
        self.peak_t = peak.map(|(t, _)| t);
        self.peak_value = peak.map(|(_, v)| v);
        self.mean = mean;
        self.max_abs = peak.map(|(_, v)| v.abs());
        self.std = mean.map(|m| (sum_sq / n as f64 - m * m).max(0.0).sqrt());
    }

    /// [`TrendSummary::summarise`] of a trend whose every value is present (`values[t − 1]`):
    /// the collector's fast path for a compact row without nulls, one pass over a slice with
    /// no `Option` per value. The same operations in the same order as
    /// [`TrendSummary::summarise_by`], so the same bits (a unit test compares the two).
    #[inline]
    pub fn summarise_present(&mut self, values: &[f64], local_threshold: f64) {
        // T = 10 (the default) gives trends of 9 values: a copy of the body for that length,
        // which the compiler unrolls.
        match <&[f64; 9]>::try_from(values) {
            Ok(nine) => self.present_body(nine, local_threshold),
            Err(_) => self.present_body(values, local_threshold),
        }
    }

    /// [`TrendSummary::summarise_present`]'s body, inlined into each copy.
    #[inline(always)]
    fn present_body(&mut self, values: &[f64], local_threshold: f64) {
        self.local_peaks.clear();
        let len = values.len();
        let Some(&first) = values.first() else {
            self.peak_t = None;
            self.peak_value = None;
            self.mean = None;
            self.max_abs = None;
            self.std = None;
            return;
        };
        // The sums and the peak in one loop with nothing else in it (no push, so no spill of
        // the running sums): the first largest magnitude, as `summarise_by` keeps it.
        let (mut peak_i, mut peak_m) = (0usize, first.abs());
        let (mut sum, mut sum_sq) = (0.0, 0.0);
        for (i, &v) in values.iter().enumerate() {
            sum += v;
            sum_sq += v * v;
            let magnitude = v.abs();
            if magnitude > peak_m {
                (peak_i, peak_m) = (i, magnitude);
            }
        }
        // Local peaks: above both neighbours (one at the ends) and the threshold; a trend of
        // one value has none. Up to 64 values they are found without a branch per value (a
        // missing neighbour is −∞, which every magnitude is above), as a bit mask, then listed.
        if len > 1 && len <= 64 {
            let (mut mask, mut left, mut here) = (0u64, f64::NEG_INFINITY, first.abs());
            for i in 0..len {
                let right = if i + 1 < len { values[i + 1].abs() } else { f64::NEG_INFINITY };
                let peak = (here >= local_threshold) & (here > left) & (here > right);
                mask |= u64::from(peak) << i;
                (left, here) = (here, right);
            }
            while mask != 0 {
                self.local_peaks.push(mask.trailing_zeros() as usize + 1);
                mask &= mask - 1;
            }
        } else if len > 1 {
            let magnitude = |i: usize| values[i].abs();
            for i in 0..len {
                let here = magnitude(i);
                if here >= local_threshold
                    && (i == 0 || here > magnitude(i - 1))
                    && (i + 1 == len || here > magnitude(i + 1))
                {
                    self.local_peaks.push(i + 1);
                }
            }
        }
        let peak_v = values[peak_i];
        let mean = sum / len as f64;
        self.peak_t = Some(peak_i + 1);
        self.peak_value = Some(peak_v);
        self.mean = Some(mean);
        self.max_abs = Some(peak_v.abs());
        self.std = Some((sum_sq / len as f64 - mean * mean).max(0.0).sqrt());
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
    fn a_reused_summary_keeps_nothing_of_the_trend_before() {
        let first = [Some(0.3), Some(0.1), Some(0.6), Some(0.2), Some(0.25), Some(0.05)];
        let second = [None, Some(-0.2), Some(0.1)];
        let mut reused = TrendSummary::of(&first, 0.0);
        reused.summarise(&second, 0.0);
        assert_eq!(reused, TrendSummary::of(&second, 0.0));
        reused.summarise(&[None, None], 0.0);
        assert_eq!(reused, TrendSummary::default());
    }

    #[test]
    fn a_trend_without_missing_values_summarises_the_same_bits_either_way() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut fast = TrendSummary::default();
        for len in (0..14).chain([63, 64, 65, 130]) {
            for round in 0..300 {
                // Ties (repeated magnitudes, a plateau, zeros) as well as random values.
                let values: Vec<f64> = (0..len)
                    .map(|i| match round % 4 {
                        0 => next(),
                        1 => [0.5, -0.5, 0.25, 0.5][i % 4],
                        2 => 0.0,
                        3 if i == 1 => f64::NAN,
                        _ => (next() * 4.0).round() / 4.0,
                    })
                    .collect();
                let wrapped: Vec<Option<f64>> = values.iter().map(|&v| Some(v)).collect();
                for threshold in [0.0, 0.3, f64::INFINITY] {
                    fast.summarise_present(&values, threshold);
                    let want = TrendSummary::of(&wrapped, threshold);
                    // Debug prints each f64 in its shortest round-trip form: same text, same bits.
                    assert_eq!(format!("{fast:?}"), format!("{want:?}"), "{values:?}");
                }
            }
        }
    }

    #[test]
    fn std_is_the_population_standard_deviation() {
        let s = TrendSummary::of(&[Some(1.0), Some(3.0)], 0.0);
        assert_eq!(s.std, Some(1.0));
    }
}
