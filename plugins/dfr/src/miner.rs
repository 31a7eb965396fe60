//! The dFr miner's algorithm (DESIGN.md 2.4), free of Arrow and FFI so that it is unit-tested
//! and benchmarked on its own.
//!
//! For a pair (a, b) at time point t the ratio is `r_t = (min(x, y) + ε) / (max(x, y) + ε)` and
//! `dFr_t = ln(r_t / r_{t+1})`. Since ln is monotone, `ln r_t = −|ln(x + ε) − ln(y + ε)|`, so
//! per time point the miner takes V logarithms and then, per pair, one subtraction and an
//! absolute value: `dFr_t = d_{t+1} − d_t` with `d_t = |ln(x_t + ε) − ln(y_t + ε)|`.
//!
//! The sweep is single and in time order: [`PairSweep`] holds the `d` of the previous time point
//! and of the current one — two vectors of one value per pair — whatever T and however many
//! objects.

/// Which sensors form the pairs, by column index (a before b).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pairs {
    a: Vec<usize>,
    b: Vec<usize>,
}

impl Pairs {
    /// Every pair (a, b) with a before b among `sensors` columns.
    pub fn all(sensors: usize) -> Self {
        let mut pairs = Pairs { a: Vec::new(), b: Vec::new() };
        for a in 0..sensors {
            for b in a + 1..sensors {
                pairs.a.push(a);
                pairs.b.push(b);
            }
        }
        pairs
    }

    /// The given pairs; each must have a ≠ b (they are put in column order).
    pub fn from_indices(pairs: &[(usize, usize)]) -> Self {
        let (a, b) = pairs.iter().map(|&(x, y)| (x.min(y), x.max(y))).unzip();
        Pairs { a, b }
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.a.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.a.is_empty()
    }

    /// The pair at `i`, as column indices.
    pub fn get(&self, i: usize) -> (usize, usize) {
        (self.a[i], self.b[i])
    }
}

/// The eq. 6 counts for one object: ratios `Σ_t v_t(v_t − 1)/2` over the time points (v_t the
/// sensors present at t) and dFr values `pairs × (T − 1)`.
pub fn count(present_per_t: &[usize], pairs: usize) -> (u64, u64) {
    let ratios = present_per_t.iter().map(|&v| (v * v.saturating_sub(1) / 2) as u64).sum();
    let values = (pairs * present_per_t.len().saturating_sub(1)) as u64;
    (ratios, values)
}

/// The state of a sweep over one object's time points.
#[derive(Debug, Clone)]
pub struct PairSweep {
    epsilon: f64,
    pairs: Pairs,
    logs: Vec<f64>,
    prev: Vec<f64>,
    cur: Vec<f64>,
    seen: usize,
}

impl PairSweep {
    /// A sweep over `pairs` with ε = `epsilon`.
    pub fn new(pairs: Pairs, sensors: usize, epsilon: f64) -> Self {
        let n = pairs.len();
        PairSweep {
            epsilon,
            pairs,
            logs: vec![0.0; sensors],
            prev: vec![f64::NAN; n],
            cur: vec![f64::NAN; n],
            seen: 0,
        }
    }

    /// The pairs.
    pub fn pairs(&self) -> &Pairs {
        &self.pairs
    }

    /// How many ratio values the sweep holds (two time points' worth): the single-sweep
    /// property is that this never depends on T or on the number of objects.
    pub fn retained_ratios(&self) -> usize {
        self.prev.len() + self.cur.len()
    }

    /// Starts a new object.
    pub fn reset(&mut self) {
        self.seen = 0;
    }

    /// Feeds the next time point's readings (one per sensor; NaN or infinite is missing).
    /// From the second time point on, returns the dFr values of the previous time point, one
    /// per pair, NaN where a reading either side is missing.
    pub fn push(&mut self, readings: &[f64]) -> Option<&[f64]> {
        let eps = self.epsilon;
        for (l, &x) in self.logs.iter_mut().zip(readings) {
            *l = if x.is_finite() { (x + eps).ln() } else { f64::NAN };
        }
        std::mem::swap(&mut self.prev, &mut self.cur);
        let logs = &self.logs;
        for ((d, &a), &b) in self.cur.iter_mut().zip(&self.pairs.a).zip(&self.pairs.b) {
            *d = (logs[a] - logs[b]).abs();
        }
        self.seen += 1;
        if self.seen < 2 {
            return None;
        }
        // dFr_t = d_{t+1} − d_t, written over `prev` (no longer needed after this step).
        for (p, &c) in self.prev.iter_mut().zip(&self.cur) {
            *p = c - *p;
        }
        Some(&self.prev)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition, literally: ratios of min and max, then the log of their quotient.
    fn by_definition(x: &[f64], y: &[f64], eps: f64) -> Vec<f64> {
        let r: Vec<f64> =
            x.iter().zip(y).map(|(&x, &y)| (x.min(y) + eps) / (x.max(y) + eps)).collect();
        r.windows(2).map(|w| (w[0] / w[1]).ln()).collect()
    }

    fn mine(x: &[f64], y: &[f64], eps: f64) -> Vec<f64> {
        let mut sweep = PairSweep::new(Pairs::all(2), 2, eps);
        let mut out = Vec::new();
        for (&a, &b) in x.iter().zip(y) {
            if let Some(values) = sweep.push(&[a, b]) {
                out.push(values[0]);
            }
        }
        out
    }

    fn close(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-12 || (x.is_nan() && y.is_nan()), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn hand_computed_values_including_inversion() {
        // t1: x=0.2, y=0.6 → r=(0.21/0.61); t2: x=0.7, y=0.3 (inverted) → r=(0.31/0.71).
        let eps = 0.01;
        let got = mine(&[0.2, 0.7], &[0.6, 0.3], eps);
        let r1: f64 = 0.21 / 0.61;
        let r2: f64 = 0.31 / 0.71;
        close(&got, &[(r1 / r2).ln()]);
        // Growing apart is positive, coming together negative.
        assert!(mine(&[0.5, 0.5], &[0.5, 0.9], eps)[0] > 0.0);
        assert!(mine(&[0.5, 0.5], &[0.9, 0.5], eps)[0] < 0.0);
    }

    #[test]
    fn equal_values_zeros_and_constant_pairs() {
        let eps = 0.01;
        // Equal values: r = 1 at both points → 0.
        close(&mine(&[0.4, 0.8], &[0.4, 0.8], eps), &[0.0]);
        // Zeros: ε keeps the ratio finite: r1 = 0.01/0.51, r2 = 1.
        close(&mine(&[0.0, 0.0], &[0.5, 0.0], eps), &[(0.01f64 / 0.51).ln()]);
        // A constant pair: every dFr is 0.
        close(&mine(&[0.3; 5], &[0.9; 5], eps), &[0.0; 4]);
        // Agrees with the definition on a longer series.
        let x = [0.0, 0.1, 0.5, 1.0, 0.7, 0.7, 0.2];
        let y = [1.0, 0.4, 0.5, 0.2, 0.9, 0.1, 0.2];
        close(&mine(&x, &y, 0.05), &by_definition(&x, &y, 0.05));
    }

    #[test]
    fn a_missing_reading_makes_both_neighbouring_values_missing() {
        let got = mine(&[0.1, f64::NAN, 0.3, 0.4], &[0.5, 0.5, 0.5, 0.6], 0.01);
        assert!(got[0].is_nan() && got[1].is_nan());
        close(&got[2..], &by_definition(&[0.3, 0.4], &[0.5, 0.6], 0.01));
    }

    #[test]
    fn eq6_counts() {
        // 3 sensors, 4 time points, all present: 3 ratios per t, 3 pairs × 3 values.
        assert_eq!(count(&[3, 3, 3, 3], 3), (12, 9));
        // One sensor missing at t2: v = 2 there.
        assert_eq!(count(&[3, 2, 3, 3], 3), (10, 9));
        assert_eq!(count(&[], 3), (0, 0));
    }

    #[test]
    fn a_sweep_retains_two_time_points_whatever_t() {
        let mut sweep = PairSweep::new(Pairs::all(4), 4, 0.01);
        let before = sweep.retained_ratios();
        for t in 0..10_000 {
            let x = (t % 7) as f64 / 7.0;
            sweep.push(&[x, 1.0 - x, 0.5, x * x]);
        }
        assert_eq!(sweep.retained_ratios(), before);
        assert_eq!(before, 2 * 6);
    }
}
