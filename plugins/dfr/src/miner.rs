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
//! [`mine_object`] is the hot path the stage and the benchmarks use (`benches/mine.rs`, and
//! docs/performance.md for the figures). Per object it:
//!
//! 1. takes the logs of all its readings in one vectorised loop ([`ln_eps`]: fdlibm's `log`
//!    without branches, within 1 ulp of the C library's);
//! 2. sweeps its time points in order, and for each one writes the row of dFr values
//!    `|ln x_a − ln x_b|` at t+1 minus the same at t — two subtractions, two absolute values and
//!    one more subtraction per value, in blocks of 8: with AVX-512 and at most 16 sensors, each
//!    block gathers its pairs' logs from two registers with permutes; otherwise every pairs
//!    (the default) are V − 1 contiguous runs `(a, a+1 … V−1)` covered by whole blocks.
//!
//! It is compiled three times — AVX-512, AVX2 and the baseline — and the widest the CPU has is
//! used; every copy gives bit for bit the values of [`PairSweep`] (the same operations in the
//! same order), which the tests check. [`mine_dense`] runs it over a dense panel on every core.
//! At the shapes the output is the limit: mining writes its values at 1–2× the time a
//! plain write of as many f64 takes.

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

/// The logarithm `ln(x + ε)` of one reading, as every path of the miner takes it; a missing
/// (non-finite) reading, or `x + ε ≤ 0`, gives NaN (so that every dFr value needing it is
/// missing too).
///
/// For `x + ε` a positive normal number (always, for readings in [0, 1] and ε ≥ 1e-12) this is
/// fdlibm's `__ieee754_log` (Sun, 1993; the algorithm of musl's and FreeBSD's `log`, error
/// below 1 ulp) written branch-free, so that [`mine_object`] evaluates it on whole vectors of
/// readings — the same operations in the same order, so a vector lane and this scalar give the
/// same bits. Elsewhere it falls back to [`f64::ln`].
#[inline]
pub fn ln_eps(x: f64, epsilon: f64) -> f64 {
    let y = x + epsilon;
    if !x.is_finite() {
        f64::NAN
    } else if fast_ln_domain(y) {
        fast_ln(y)
    } else if y > 0.0 {
        y.ln()
    } else {
        f64::NAN
    }
}

/// The smallest positive normal f64, as bits.
const MIN_NORMAL_BITS: u64 = 0x0010_0000_0000_0000;
/// +∞, as bits.
const INFINITY_BITS: u64 = 0x7ff0_0000_0000_0000;

/// Whether `y` is a positive, normal, finite number: the domain of [`fast_ln`].
#[inline(always)]
fn fast_ln_domain(y: f64) -> bool {
    y.to_bits().wrapping_sub(MIN_NORMAL_BITS) < INFINITY_BITS - MIN_NORMAL_BITS
}

/// fdlibm's `log` for a positive normal `y`, without branches: `y = 2^k · (1 + f)` with
/// `1 + f` in [√2/2, √2), `s = f / (2 + f)`, and `ln(1 + f) = f − f²/2 + s·(f²/2 + R(s²))`.
/// `k` becomes a double through the exponent bits (exact, and needs no integer-to-float
/// conversion, which AVX2 lacks).
#[inline(always)]
fn fast_ln(y: f64) -> f64 {
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const LG1: f64 = f64::from_bits(0x3fe5_5555_5555_5593);
    const LG2: f64 = f64::from_bits(0x3fd9_9999_9997_fa04);
    const LG3: f64 = f64::from_bits(0x3fd2_4924_9422_9359);
    const LG4: f64 = f64::from_bits(0x3fcc_71c5_1d8e_78af);
    const LG5: f64 = f64::from_bits(0x3fc7_4664_96cb_03de);
    const LG6: f64 = f64::from_bits(0x3fc3_9a09_d078_c69f);
    const LG7: f64 = f64::from_bits(0x3fc2_f112_df3e_5244);
    /// 2^52 + 1024: `k + 1024` added to 2^52's bits gives 2^52 + 1024 + k.
    const K_BIAS: f64 = 4_503_599_627_371_520.0;
    let bits = y.to_bits();
    let mantissa = bits & 0x000f_ffff_ffff_ffff;
    // i is 2^52 when the mantissa is at least √2 − 1: then halve it into [√2/2, 1).
    let i = (mantissa + 0x0009_5f64_0000_0000) & 0x0010_0000_0000_0000;
    let m = f64::from_bits(mantissa | (i ^ 0x3ff0_0000_0000_0000));
    // (bits >> 52) − 1023 + (i >> 52) is k; + 1024 keeps it positive.
    let dk = f64::from_bits(0x4330_0000_0000_0000 + (bits >> 52) + 1 + (i >> 52)) - K_BIAS;
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    dk * LN2_HI - ((hfsq - (s * (hfsq + r) + dk * LN2_LO)) - f)
}

/// Lanes of the kernels' blocks: one AVX-512 register, two AVX2 ones.
const LANES: usize = 8;

/// One block of the all-pairs kernel: sensor `a` against the `LANES` sensors from `b`, written
/// at `k` in a time point's row of pairs.
#[derive(Debug, Clone, Copy)]
struct Block {
    a: usize,
    b: usize,
    k: usize,
}

/// Scratch for [`mine_object`]: the logs of one object's readings (padded by a block), the
/// block plan of all pairs of V sensors, and one padded row of output.
#[derive(Debug, Clone, Default)]
pub struct ObjectScratch {
    logs: Vec<f64>,
    last: Vec<f64>,
    blocks: Vec<Block>,
    blocks_for: usize,
    /// For at most 16 sensors, each block of 8 pairs as the sensor indices of its a's and its
    /// b's (see `small_avx512`).
    small: Vec<([i64; LANES], [i64; LANES])>,
}

impl ObjectScratch {
    fn size(&mut self, readings: usize, sensors: usize, pairs: usize) {
        if self.logs.len() < readings + 2 * LANES {
            self.logs.resize(readings + 2 * LANES, 0.0);
        }
        if self.last.len() != pairs + LANES {
            self.last = vec![0.0; pairs + LANES];
        }
        if self.blocks_for != sensors {
            // Sensor a's partners a+1 … V−1 are one run of the logs and of the row of pairs;
            // it is covered by whole blocks, the last one reaching past the run's end.
            self.blocks.clear();
            let mut k = 0;
            for a in 0..sensors.saturating_sub(1) {
                let n = sensors - a - 1;
                self.blocks.extend((0..n).step_by(LANES).map(|i| Block {
                    a,
                    b: a + 1 + i,
                    k: k + i,
                }));
                k += n;
            }
            let all: Vec<(i64, i64)> = (0..sensors)
                .flat_map(|a| (a + 1..sensors).map(move |b| (a as i64, b as i64)))
                .collect();
            self.small = all
                .chunks(LANES)
                .map(|c| {
                    let (mut a, mut b) = ([0; LANES], [0; LANES]);
                    for (j, &(x, y)) in c.iter().enumerate() {
                        (a[j], b[j]) = (x, y);
                    }
                    (a, b)
                })
                .collect();
            self.blocks_for = sensors;
        }
    }
}

/// `ln_eps` of every reading of an object, in one loop the compiler vectorises; if any reading
/// is outside the fast domain (a missing one), the object goes through the scalar [`ln_eps`],
/// which gives the same bits where both apply.
#[inline(always)]
fn log_all(readings: &[f64], epsilon: f64, logs: &mut [f64]) {
    let logs = &mut logs[..readings.len()];
    let fast = readings.iter().fold(true, |ok, &x| ok & fast_ln_domain(x + epsilon));
    if fast {
        for (l, &x) in logs.iter_mut().zip(readings) {
            *l = fast_ln(x + epsilon);
        }
    } else {
        for (l, &x) in logs.iter_mut().zip(readings) {
            *l = ln_eps(x, epsilon);
        }
    }
}

/// One time point's dFr values: `prev` and `cur` are the logs of time points t and t + 1
/// (each running at least a block past its V values), `row` receives one value per pair and
/// must have a block of room past them.
///
/// For all pairs the row is written in [`Block`]s: a block writes a few values past the end of
/// its run, which the next block overwrites (and past the last run, into the room), so no run
/// needs a scalar remainder and the loop has the same trip count at every time point.
#[inline(always)]
fn dfr_row(prev: &[f64], cur: &[f64], pairs: &Pairs, blocks: Option<&[Block]>, row: &mut [f64]) {
    match blocks {
        Some(blocks) => {
            for &Block { a, b, k } in blocks {
                let (pa, ca) = (prev[a], cur[a]);
                let pb: &[f64; LANES] = match prev[b..b + LANES].try_into() {
                    Ok(x) => x,
                    Err(_) => continue,
                };
                let cb: &[f64; LANES] = match cur[b..b + LANES].try_into() {
                    Ok(x) => x,
                    Err(_) => continue,
                };
                let out: &mut [f64; LANES] = match (&mut row[k..k + LANES]).try_into() {
                    Ok(x) => x,
                    Err(_) => continue,
                };
                for j in 0..LANES {
                    out[j] = (ca - cb[j]).abs() - (pa - pb[j]).abs();
                }
            }
        }
        None => {
            for ((o, &a), &b) in row.iter_mut().zip(&pairs.a).zip(&pairs.b) {
                *o = (cur[a] - cur[b]).abs() - (prev[a] - prev[b]).abs();
            }
        }
    }
}

/// [`mine_object`]'s body, inlined into one copy per instruction set.
#[inline(always)]
fn mine_object_body(
    readings: &[f64],
    sensors: usize,
    pairs: &Pairs,
    all: bool,
    epsilon: f64,
    s: &mut ObjectScratch,
    out: &mut [f64],
) {
    let p = pairs.len();
    let points = (readings.len() / sensors).min(out.len() / p + 1);
    if points < 2 {
        return;
    }
    log_all(&readings[..points * sensors], epsilon, &mut s.logs);
    let blocks = all.then_some(&s.blocks[..]);
    let logs = &s.logs;
    // Every row but the last has the next row as its room when a row is at least a block
    // long; the others are written to scratch and copied.
    let direct = if p >= LANES { points - 2 } else { 0 };
    for t in 1..=direct {
        let (prev, cur) = (&logs[(t - 1) * sensors..], &logs[t * sensors..]);
        dfr_row(prev, cur, pairs, blocks, &mut out[(t - 1) * p..]);
    }
    for t in direct + 1..points {
        dfr_row(&logs[(t - 1) * sensors..], &logs[t * sensors..], pairs, blocks, &mut s.last);
        out[(t - 1) * p..t * p].copy_from_slice(&s.last[..p]);
    }
}

/// Every pair of at most 16 sensors with AVX-512: a time point's logs fit in two registers, so
/// each block of 8 pairs gathers its a's and b's from them with one permute each
/// (`vpermt2pd`) and no run is cut short — 66 pairs of 12 sensors are 9 full blocks, where the
/// runs of [`Block`]s need 14. The arithmetic is that of [`dfr_row`], so the bits are too.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl")]
fn small_avx512(
    readings: &[f64],
    sensors: usize,
    pairs: usize,
    epsilon: f64,
    s: &mut ObjectScratch,
    out: &mut [f64],
) {
    use std::arch::x86_64::{
        __m512d, _mm512_abs_pd, _mm512_loadu_epi64, _mm512_loadu_pd, _mm512_permutex2var_pd,
        _mm512_setzero_si512, _mm512_storeu_pd, _mm512_sub_pd,
    };
    let points = (readings.len() / sensors).min(out.len() / pairs + 1);
    if points < 2 {
        return;
    }
    log_all(&readings[..points * sensors], epsilon, &mut s.logs);
    let logs = &s.logs;
    // The logs of time point t: two registers (16 values; the padding keeps them in bounds).
    let row = |t: usize| -> (__m512d, __m512d) {
        let lo = &logs[t * sensors..t * sensors + LANES];
        let hi = &logs[t * sensors + LANES..t * sensors + 2 * LANES];
        // SAFETY: each slice holds 8 values.
        unsafe { (_mm512_loadu_pd(lo.as_ptr()), _mm512_loadu_pd(hi.as_ptr())) }
    };
    // At most 16 sensors: at most 120 pairs, 15 blocks, kept on the stack.
    let zero = _mm512_setzero_si512();
    let mut index = [(zero, zero); 15];
    for (slot, (a, b)) in index.iter_mut().zip(&s.small) {
        // SAFETY: each array holds 8 values.
        *slot = unsafe { (_mm512_loadu_epi64(a.as_ptr()), _mm512_loadu_epi64(b.as_ptr())) };
    }
    let index = &index[..s.small.len().min(15)];
    let (mut p0, mut p1) = row(0);
    for t in 1..points {
        let (c0, c1) = row(t);
        // Rows but the last are written in place, their last block reaching into the next
        // row (written after); the last row goes through scratch.
        let last = t + 1 == points;
        let dst: &mut [f64] = if last { &mut s.last } else { &mut out[(t - 1) * pairs..] };
        for (k, &(ia, ib)) in index.iter().enumerate() {
            let ca = _mm512_permutex2var_pd(c0, ia, c1);
            let cb = _mm512_permutex2var_pd(c0, ib, c1);
            let pa = _mm512_permutex2var_pd(p0, ia, p1);
            let pb = _mm512_permutex2var_pd(p0, ib, p1);
            let v = _mm512_sub_pd(
                _mm512_abs_pd(_mm512_sub_pd(ca, cb)),
                _mm512_abs_pd(_mm512_sub_pd(pa, pb)),
            );
            let slot = &mut dst[k * LANES..k * LANES + LANES];
            // SAFETY: the slot holds 8 values.
            unsafe { _mm512_storeu_pd(slot.as_mut_ptr(), v) };
        }
        if last {
            out[(t - 1) * pairs..t * pairs].copy_from_slice(&s.last[..pairs]);
        }
        (p0, p1) = (c0, c1);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl")]
fn mine_object_avx512(
    readings: &[f64],
    sensors: usize,
    pairs: &Pairs,
    all: bool,
    epsilon: f64,
    s: &mut ObjectScratch,
    out: &mut [f64],
) {
    mine_object_body(readings, sensors, pairs, all, epsilon, s, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn mine_object_avx2(
    readings: &[f64],
    sensors: usize,
    pairs: &Pairs,
    all: bool,
    epsilon: f64,
    s: &mut ObjectScratch,
    out: &mut [f64],
) {
    mine_object_body(readings, sensors, pairs, all, epsilon, s, out);
}

/// Mines one object: `readings` is its T time points of `sensors` values each (row-major,
/// T × sensors; NaN or infinite is missing), `out` receives (T − 1) × pairs dFr values in sweep
/// order (by t, then pair), NaN where a reading either side is missing — bit for bit the values
/// of [`PairSweep`]. One sweep in time order over the object's logs (as many as its readings),
/// holding two time points' distances;
/// `all` is `pairs.is_all(sensors)`, computed once by the caller. Compiled for AVX-512 and
/// AVX2 too, and the widest the CPU has is used.
pub fn mine_object(
    readings: &[f64],
    sensors: usize,
    pairs: &Pairs,
    all: bool,
    epsilon: f64,
    scratch: &mut ObjectScratch,
    out: &mut [f64],
) {
    if sensors == 0 || pairs.is_empty() || pairs.sensors_needed() > sensors {
        return;
    }
    scratch.size(readings.len(), sensors, pairs.len());
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx512vl")
        {
            if all && (2..=2 * LANES).contains(&sensors) && pairs.len() >= LANES {
                // SAFETY: the CPU has the features the function is compiled for.
                return unsafe {
                    small_avx512(readings, sensors, pairs.len(), epsilon, scratch, out)
                };
            }
            // SAFETY: as above.
            return unsafe {
                mine_object_avx512(readings, sensors, pairs, all, epsilon, scratch, out)
            };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            return unsafe {
                mine_object_avx2(readings, sensors, pairs, all, epsilon, scratch, out)
            };
        }
    }
    mine_object_body(readings, sensors, pairs, all, epsilon, scratch, out);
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
            *l = ln_eps(x, eps);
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

    fn same_bits(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!(x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()), "{x} vs {y}");
        }
    }

    #[test]
    fn the_fast_path_is_bit_identical_to_the_sweep() {
        let (t, eps) = (7, 0.01);
        for v in [2, 6, 13, 64] {
            let data = panel(3, t, v);
            for pairs in [Pairs::all(v), Pairs::from_indices(&[(v - 1, 1), (0, v - 1), (0, 1)])] {
                let all = pairs.is_all(v);
                let mut scratch = ObjectScratch::default();
                let mut missing = 0;
                for readings in data.chunks(t * v) {
                    let want = sweep_object(readings, v, &pairs, eps);
                    let mut out = vec![0.0; (t - 1) * pairs.len()];
                    mine_object(readings, v, &pairs, all, eps, &mut scratch, &mut out);
                    same_bits(&out, &want);
                    // Every instruction set this CPU has gives the same bits.
                    let mut plain = vec![0.0; out.len()];
                    mine_object_body(readings, v, &pairs, all, eps, &mut scratch, &mut plain);
                    same_bits(&plain, &want);
                    #[cfg(target_arch = "x86_64")]
                    if std::arch::is_x86_feature_detected!("avx2") {
                        let mut wide = vec![0.0; out.len()];
                        // SAFETY: the CPU has AVX2.
                        unsafe {
                            mine_object_avx2(readings, v, &pairs, all, eps, &mut scratch, &mut wide)
                        };
                        same_bits(&wide, &want);
                    }
                    missing += out.iter().filter(|x| x.is_nan()).count();
                }
                assert!(v < 6 || !all || missing > 0, "the panel has missing readings");
            }
        }
        assert!(Pairs::all(6).is_all(6));
        assert!(!Pairs::all(6).is_all(7));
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

    /// The distance in units in the last place between two finite numbers of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn the_fast_logarithm_is_within_one_ulp_of_the_library() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut worst = 0;
        for i in 0..200_000u64 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            // Readings in [0, 1], and numbers spread over many binades.
            let x = if i % 2 == 0 {
                (state >> 11) as f64 / (1u64 << 53) as f64
            } else {
                f64::from_bits((state >> 2) & 0x7fef_ffff_ffff_ffff).max(1e-300)
            };
            for eps in [0.01, 1e-12, 0.0] {
                let (got, want) = (ln_eps(x, eps), (x + eps).ln());
                if want == 0.0 {
                    assert_eq!(got, 0.0);
                    continue;
                }
                worst = worst.max(ulps(got, want));
            }
        }
        assert!(worst <= 1, "worst error {worst} ulp");
        // Exact where the logarithm is exact, and the edges of the domain.
        assert_eq!(ln_eps(1.0, 0.0), 0.0);
        assert_eq!(ln_eps(0.99, 0.01), 0.0);
        assert_eq!(ln_eps(3.0, 1.0), 4f64.ln());
        assert!(ln_eps(f64::NAN, 0.01).is_nan());
        assert!(ln_eps(f64::INFINITY, 0.01).is_nan());
        assert!(ln_eps(-1.0, 0.01).is_nan());
        assert!(ln_eps(0.0, 0.0).is_nan(), "ln 0 is no reading's value");
        assert_eq!(ln_eps(5e-324, 0.0), (5e-324f64).ln(), "subnormals take the library's path");
        // An object with a missing reading gives the scalar's bits for every reading.
        let x = [0.1, f64::NAN, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];
        let mut out = [0.0; 9];
        log_all(&x, 0.01, &mut out);
        for (o, &x) in out.iter().zip(&x) {
            let want = ln_eps(x, 0.01);
            assert!(o.to_bits() == want.to_bits() || (o.is_nan() && want.is_nan()));
        }
    }
}
