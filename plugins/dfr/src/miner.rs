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
//!
//! [`mine_object`] is the hot path the stage and the benchmarks use: it keeps the logarithms of
//! two consecutive time points (2·V values) instead of the `d` of every pair, and for every
//! pairs (the default) walks them as V − 1 contiguous runs `(a, a+1 … V−1)`, so that each dFr
//! value is `|ln x_a − ln x_b|` at t+1 minus the same at t — two subtractions, two absolute
//! values and one more subtraction over slices the compiler vectorises. The values are bit for
//! bit those of [`PairSweep`] (the same operations in the same order). [`mine_dense`] runs it
//! over a dense panel on every core.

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

    /// Whether these are exactly [`Pairs::all`] of `sensors` columns, in that order: then
    /// [`mine_object`] reads each sensor's partners as one contiguous slice.
    pub fn is_all(&self, sensors: usize) -> bool {
        self.len() == sensors * sensors.saturating_sub(1) / 2
            && (0..sensors)
                .flat_map(|a| (a + 1..sensors).map(move |b| (a, b)))
                .zip(self.a.iter().zip(&self.b))
                .all(|((a, b), (&x, &y))| a == x && b == y)
    }

    /// The largest column index a pair names, plus one (0 without pairs): the panel needs at
    /// least this many sensors.
    pub fn sensors_needed(&self) -> usize {
        self.b.iter().chain(&self.a).max().map_or(0, |m| m + 1)
    }
}

/// `ln(x + ε)` for every reading of one time point; missing (non-finite) readings give NaN, so
/// that every dFr value that needs them is NaN too.
#[inline]
pub fn log_row(readings: &[f64], epsilon: f64, logs: &mut [f64]) {
    for (l, &x) in logs.iter_mut().zip(readings) {
        *l = if x.is_finite() { (x + epsilon).ln() } else { f64::NAN };
    }
}

/// The dFr values between two consecutive time points from their logs `prev` (t) and `cur`
/// (t + 1), one per pair in `out`: `|cur_a − cur_b| − |prev_a − prev_b|`.
#[inline]
pub fn pair_row(prev: &[f64], cur: &[f64], pairs: &Pairs, all: bool, out: &mut [f64]) {
    if all {
        let sensors = prev.len().min(cur.len());
        let mut k = 0;
        for a in 0..sensors.saturating_sub(1) {
            let (pa, ca) = (prev[a], cur[a]);
            let n = sensors - a - 1;
            let runs =
                out[k..k + n].iter_mut().zip(&prev[a + 1..sensors]).zip(&cur[a + 1..sensors]);
            for ((o, &pb), &cb) in runs {
                *o = (ca - cb).abs() - (pa - pb).abs();
            }
            k += n;
        }
    } else {
        for ((o, &a), &b) in out.iter_mut().zip(&pairs.a).zip(&pairs.b) {
            *o = (cur[a] - cur[b]).abs() - (prev[a] - prev[b]).abs();
        }
    }
}

/// Scratch for [`mine_object`]: the logs of two time points.
#[derive(Debug, Clone, Default)]
pub struct ObjectScratch {
    prev: Vec<f64>,
    cur: Vec<f64>,
}

/// Mines one object: `readings` is its T time points of `sensors` values each (row-major,
/// T × sensors; NaN or infinite is missing), `out` receives (T − 1) × pairs dFr values in sweep
/// order (by t, then pair), NaN where a reading either side is missing. One sweep in time
/// order, holding the logs of two time points; `all` is `pairs.is_all(sensors)`, computed
/// once by the caller.
pub fn mine_object(
    readings: &[f64],
    sensors: usize,
    pairs: &Pairs,
    all: bool,
    epsilon: f64,
    scratch: &mut ObjectScratch,
    out: &mut [f64],
) {
    if sensors == 0 || pairs.is_empty() {
        return;
    }
    scratch.prev.resize(sensors, 0.0);
    scratch.cur.resize(sensors, 0.0);
    let mut rows = readings.chunks_exact(sensors);
    let Some(first) = rows.next() else { return };
    log_row(first, epsilon, &mut scratch.prev);
    for (row, out) in rows.zip(out.chunks_exact_mut(pairs.len())) {
        log_row(row, epsilon, &mut scratch.cur);
        pair_row(&scratch.prev, &scratch.cur, pairs, all, out);
        std::mem::swap(&mut scratch.prev, &mut scratch.cur);
    }
}

/// The shape of a dense panel: every object has the same number of time points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DenseShape {
    /// Objects.
    pub objects: usize,
    /// Time points per object (T).
    pub timepoints: usize,
    /// Sensors per time point (V).
    pub sensors: usize,
}

impl DenseShape {
    /// Readings in the panel: objects × T × V.
    pub fn readings(&self) -> usize {
        self.objects * self.timepoints * self.sensors
    }

    /// dFr values the panel gives for `pairs`: objects × (T − 1) × pairs.
    pub fn values(&self, pairs: &Pairs) -> usize {
        self.objects * self.timepoints.saturating_sub(1) * pairs.len()
    }
}

/// Objects per parallel task of [`mine_dense`]: enough work per task to hide the scheduling,
/// small enough that both cores stay busy to the end.
const DENSE_TASK_OBJECTS: usize = 256;

/// Mines a dense panel (`panel`: objects × T × V readings, row-major) into `out` (objects ×
/// (T − 1) × pairs, row-major: the order of the trends table), every object on whichever core
/// is free (rayon). Errors when the slices do not have the shape's lengths or a pair names a
/// sensor the panel lacks.
pub fn mine_dense(
    panel: &[f64],
    shape: DenseShape,
    pairs: &Pairs,
    epsilon: f64,
    out: &mut [f64],
) -> Result<(), String> {
    use rayon::prelude::*;
    if panel.len() != shape.readings() {
        return Err(format!(
            "the panel holds {} readings, not {} × {} × {} = {}",
            panel.len(),
            shape.objects,
            shape.timepoints,
            shape.sensors,
            shape.readings()
        ));
    }
    if out.len() != shape.values(pairs) {
        return Err(format!(
            "the output holds {} values, not {} objects × {} × {} pairs",
            out.len(),
            shape.objects,
            shape.timepoints.saturating_sub(1),
            pairs.len()
        ));
    }
    if pairs.sensors_needed() > shape.sensors {
        return Err(format!("a pair names sensor {} of {}", pairs.sensors_needed(), shape.sensors));
    }
    let per_in = shape.timepoints * shape.sensors;
    let per_out = shape.timepoints.saturating_sub(1) * pairs.len();
    if per_in == 0 || per_out == 0 {
        return Ok(());
    }
    let all = pairs.is_all(shape.sensors);
    panel
        .par_chunks(per_in * DENSE_TASK_OBJECTS)
        .zip(out.par_chunks_mut(per_out * DENSE_TASK_OBJECTS))
        .for_each_init(ObjectScratch::default, |scratch, (input, output)| {
            for (readings, out) in input.chunks_exact(per_in).zip(output.chunks_exact_mut(per_out))
            {
                mine_object(readings, shape.sensors, pairs, all, epsilon, scratch, out);
            }
        });
    Ok(())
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

    /// A deterministic panel of `objects` × `t` × `v` readings in [0, 1], with a few missing.
    fn panel(objects: usize, t: usize, v: usize) -> Vec<f64> {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        (0..objects * t * v)
            .map(|i| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                if i % 97 == 5 { f64::NAN } else { (state >> 11) as f64 / (1u64 << 53) as f64 }
            })
            .collect()
    }

    fn sweep_object(readings: &[f64], v: usize, pairs: &Pairs, eps: f64) -> Vec<f64> {
        let mut sweep = PairSweep::new(pairs.clone(), v, eps);
        let mut out = Vec::new();
        for row in readings.chunks(v) {
            if let Some(values) = sweep.push(row) {
                out.extend_from_slice(values);
            }
        }
        out
    }

    #[test]
    fn the_fast_path_is_bit_identical_to_the_sweep() {
        let (t, v, eps) = (7, 6, 0.01);
        let data = panel(3, t, v);
        for pairs in [Pairs::all(v), Pairs::from_indices(&[(4, 1), (0, 5), (2, 3)])] {
            let all = pairs.is_all(v);
            let mut scratch = ObjectScratch::default();
            let mut missing = 0;
            for readings in data.chunks(t * v) {
                let mut out = vec![0.0; (t - 1) * pairs.len()];
                mine_object(readings, v, &pairs, all, eps, &mut scratch, &mut out);
                let want = sweep_object(readings, v, &pairs, eps);
                assert_eq!(out.len(), want.len());
                for (a, b) in out.iter().zip(&want) {
                    assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{a} {b}");
                }
                missing += out.iter().filter(|x| x.is_nan()).count();
            }
            assert!(missing > 0, "the panel has missing readings");
        }
        assert!(Pairs::all(v).is_all(v));
        assert!(!Pairs::all(v).is_all(v + 1));
        assert!(!Pairs::from_indices(&[(0, 1)]).is_all(3));
    }

    #[test]
    fn dense_mining_matches_object_by_object_and_checks_shapes() {
        let shape = DenseShape { objects: 600, timepoints: 5, sensors: 4 };
        let data = panel(shape.objects, shape.timepoints, shape.sensors);
        let pairs = Pairs::all(4);
        let mut out = vec![0.0; shape.values(&pairs)];
        mine_dense(&data, shape, &pairs, 0.05, &mut out).expect("shapes agree");
        let per_in = shape.timepoints * shape.sensors;
        for (o, got) in out.chunks(4 * pairs.len()).enumerate() {
            let want = sweep_object(&data[o * per_in..(o + 1) * per_in], 4, &pairs, 0.05);
            for (a, b) in got.iter().zip(&want) {
                assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
            }
        }
        assert!(mine_dense(&data[1..], shape, &pairs, 0.05, &mut out).is_err());
        assert!(mine_dense(&data, shape, &pairs, 0.05, &mut out[1..]).is_err());
        let far = Pairs::from_indices(&[(0, 9)]);
        let mut short = vec![0.0; shape.values(&far)];
        assert!(mine_dense(&data, shape, &far, 0.05, &mut short).is_err());
    }
}
