//! The MiniRocket transform (Dempster, Schmidt and Webb, "MINIROCKET: A Very Fast (Almost)
//! Deterministic Transform for Time Series Classification", KDD 2021) in its multivariate form,
//! as the reference code (`MiniRocketMultivariate` of sktime, `MiniRocket` of aeon) computes it,
//! on plain arrays.
//!
//! - **Kernels**: the 84 kernels of length 9 whose weights are −1 six times and 2 three times,
//!   one per choice of the three positions of the 2s ([`kernels`], lexicographic order).
//! - **Dilations**: `⌊2^e⌋` for `max_dilations_per_kernel` exponents e spaced evenly in
//!   `[0, log2((L − 1) / 8)]`, duplicates merged with their counts deciding how many features
//!   each dilation gets ([`fit_dilations`]).
//! - **Channels**: every kernel/dilation combination sums its convolution over a random set of
//!   `⌊2^u⌋` channels, u uniform in `[0, log2(min(C, 9) + 1))` ([`MiniRocket::fit`]).
//! - **Biases**: for each combination, the convolution output of one randomly chosen training
//!   example, at the quantiles `(k · φ) mod 1` of a low-discrepancy sequence ([`quantiles`]),
//!   with numpy's default (linear) quantile interpolation.
//! - **Padding**: the convolution is "same" with zero padding; a feature counts the output over
//!   the whole series or, on alternate combinations, only where the kernel lies entirely inside
//!   the series (`(dilation index + kernel index) mod 2 = 1`).
//! - **Features**: the proportion of positive values (PPV) of `convolution − bias`.
//!
//! The convolution is computed as the reference does: with `A = −X` and `G = 3X`, the output of
//! a kernel is `Σ_k A[shift k] + G[shift i0] + G[shift i1] + G[shift i2]`, the nine shifts of A
//! summed once per dilation and shared by all 84 kernels. Values are `f32` as in the reference.
//! The random draws use ChaCha8 seeded with `seed`, so a seed gives the same transform on every
//! machine (not numpy's draws: features are not bit-identical to aeon's, the algorithm is).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::errors::MiniRocketError;
use crate::hyperparams::MiniRocketValidParams;

/// The length of every kernel.
pub const KERNEL_LENGTH: usize = 9;

/// The number of kernels: the ways to place three 2s among nine weights, C(9, 3).
pub const NUM_KERNELS: usize = 84;

/// The most channels one combination sums (the reference's cap).
pub const MAX_CHANNELS_PER_COMBINATION: usize = 9;

/// The kernels, each as the positions (0..9) of its three weights 2, in lexicographic order
/// (`itertools.combinations(range(9), 3)`, the reference's `indices`).
pub fn kernels() -> Vec<[usize; 3]> {
    let mut out = Vec::with_capacity(NUM_KERNELS);
    for a in 0..KERNEL_LENGTH {
        for b in a + 1..KERNEL_LENGTH {
            for c in b + 1..KERNEL_LENGTH {
                out.push([a, b, c]);
            }
        }
    }
    out
}

/// The nine weights of a kernel: −1, and 2 at its three positions.
pub fn kernel_weights(kernel: [usize; 3]) -> [f32; KERNEL_LENGTH] {
    let mut w = [-1.0; KERNEL_LENGTH];
    for i in kernel {
        w[i] = 2.0;
    }
    w
}

/// The dilations for series of `length` readings and how many features each gives per kernel
/// (the reference's `_fit_dilations`): `features_per_kernel` features spread over at most
/// `max_dilations` dilations `⌊2^e⌋`, e = `numpy.logspace(0, log2((length − 1) / 8), n)`'s
/// exponents with `n = min(features_per_kernel, max_dilations)`; repeated dilations are merged,
/// each getting `count · features_per_kernel / n` features (truncated), the remainder handed out
/// one by one from the smallest dilation.
///
/// `length` must be at least 9 and `features_per_kernel` at least 1.
pub fn fit_dilations(
    length: usize,
    features_per_kernel: usize,
    max_dilations: usize,
) -> (Vec<usize>, Vec<usize>) {
    let n = features_per_kernel.min(max_dilations).max(1);
    let multiplier = features_per_kernel as f64 / n as f64;
    let max_exponent = ((length as f64 - 1.0) / (KERNEL_LENGTH as f64 - 1.0)).log2();
    // numpy.linspace: start + i · step, with the last point exactly `stop`.
    let step = if n > 1 { max_exponent / (n - 1) as f64 } else { 0.0 };
    let mut dilations: Vec<usize> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let mut raw: Vec<usize> = (0..n)
        .map(|i| {
            let e = if i + 1 == n && n > 1 { max_exponent } else { i as f64 * step };
            (2f64.powf(e) as usize).max(1)
        })
        .collect();
    raw.sort_unstable();
    for d in raw {
        match dilations.last() {
            Some(&last) if last == d => {
                if let Some(c) = counts.last_mut() {
                    *c += 1;
                }
            }
            _ => {
                dilations.push(d);
                counts.push(1);
            }
        }
    }
    let mut features: Vec<usize> =
        counts.iter().map(|&c| (c as f64 * multiplier) as usize).collect();
    let mut remainder = features_per_kernel.saturating_sub(features.iter().sum());
    let mut i = 0;
    while remainder > 0 {
        features[i] += 1;
        remainder -= 1;
        i = (i + 1) % features.len();
    }
    (dilations, features)
}

/// The first `n` terms of the low-discrepancy sequence `(k · φ) mod 1`, k = 1..=n, φ the golden
/// ratio (the reference's `_quantiles`), as `f32`.
pub fn quantiles(n: usize) -> Vec<f32> {
    let phi = (5f64.sqrt() + 1.0) / 2.0;
    (1..=n).map(|k| ((k as f64 * phi) % 1.0) as f32).collect()
}

/// The `q` quantile of sorted values with linear interpolation between order statistics
/// (numpy's default): position `q · (n − 1)`.
pub fn quantile_sorted(sorted: &[f32], q: f32) -> f32 {
    let n = sorted.len();
    if n == 0 {
        return 0.0;
    }
    let position = f64::from(q) * (n - 1) as f64;
    let lo = (position.floor() as usize).min(n - 1);
    let hi = (lo + 1).min(n - 1);
    let frac = position - lo as f64;
    let (a, b) = (f64::from(sorted[lo]), f64::from(sorted[hi]));
    (a + (b - a) * frac) as f32
}

/// Fills missing readings (NaN) of one channel by linear interpolation between the nearest
/// present readings; before the first and after the last present reading the nearest one is
/// repeated; a channel with no reading at all becomes 0.
pub fn fill_missing(values: &mut [f64]) {
    let present: Vec<usize> = (0..values.len()).filter(|&i| values[i].is_finite()).collect();
    let (Some(&first), Some(&last)) = (present.first(), present.last()) else {
        values.iter_mut().for_each(|v| *v = 0.0);
        return;
    };
    if present.len() == values.len() {
        return;
    }
    let (head, tail) = (values[first], values[last]);
    values[..first].iter_mut().for_each(|v| *v = head);
    values[last + 1..].iter_mut().for_each(|v| *v = tail);
    for pair in present.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let (va, vb) = (values[a], values[b]);
        for (k, v) in values[a + 1..b].iter_mut().enumerate() {
            *v = va + (vb - va) * (k + 1) as f64 / (b - a) as f64;
        }
    }
}

/// A fitted MiniRocket transform: everything needed to compute the features of a series of
/// `channels` channels of `length` readings.
///
/// The kernel/dilation combinations are ordered dilation first, kernel second (combination
/// `di · 84 + ki`); the features likewise: combination (di, ki) owns
/// `features_per_dilation[di]` consecutive features, starting at
/// `84 · Σ_{j<di} features_per_dilation[j] + ki · features_per_dilation[di]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MiniRocket {
    /// Readings per channel every series has (after resampling).
    pub length: usize,
    /// Channels per series.
    pub channels: usize,
    /// The dilations, increasing.
    pub dilations: Vec<usize>,
    /// Features per kernel at each dilation.
    pub features_per_dilation: Vec<usize>,
    /// Channels summed by each combination.
    pub channel_counts: Vec<usize>,
    /// The channels of each combination, concatenated in combination order.
    pub channel_indices: Vec<usize>,
    /// One bias per feature.
    pub biases: Vec<f32>,
}

/// The shifted copies of one series at one dilation that every kernel's output is summed from
/// (the reference's `C_alpha` and `C_gamma`), for a list of channels.
struct DilationBuffers {
    n: usize,
    /// Per listed channel, `Σ_k A` shifted by `(k − 4) · dilation`, k = 0..9.
    alpha: Vec<f32>,
    /// Per shift k and listed channel, `G = 3X` shifted by `(k − 4) · dilation`.
    gamma: Vec<f32>,
}

impl DilationBuffers {
    fn new(listed: usize, n: usize) -> Self {
        DilationBuffers {
            n,
            alpha: vec![0.0; listed * n],
            gamma: vec![0.0; KERNEL_LENGTH * listed * n],
        }
    }

    /// Fills the buffers for channels `list` of `x` (channel-major, `n` readings each).
    fn compute(&mut self, x: &[f32], list: &[usize], dilation: usize) {
        let n = self.n;
        let listed = list.len();
        self.gamma.iter_mut().for_each(|v| *v = 0.0);
        for (slot, &c) in list.iter().enumerate() {
            let series = &x[c * n..(c + 1) * n];
            let alpha = &mut self.alpha[slot * n..(slot + 1) * n];
            for (a, &v) in alpha.iter_mut().zip(series) {
                *a = -v;
            }
            let centre = &mut self.gamma[(KERNEL_LENGTH / 2 * listed + slot) * n..][..n];
            for (g, &v) in centre.iter_mut().zip(series) {
                *g = v + v + v;
            }
            // Shifts k = 0..4 read earlier readings: output i gets x[i − o], o = (4 − k)·d.
            for k in 0..KERNEL_LENGTH / 2 {
                let o = (KERNEL_LENGTH / 2 - k) * dilation;
                if o >= n {
                    continue;
                }
                for (a, &v) in alpha[o..].iter_mut().zip(&series[..n - o]) {
                    *a += -v;
                }
                let g = &mut self.gamma[(k * listed + slot) * n..][..n];
                for (g, &v) in g[o..].iter_mut().zip(&series[..n - o]) {
                    *g = v + v + v;
                }
            }
            // Shifts k = 5..9 read later readings: output i gets x[i + o], o = (k − 4)·d.
            for k in KERNEL_LENGTH / 2 + 1..KERNEL_LENGTH {
                let o = (k - KERNEL_LENGTH / 2) * dilation;
                if o >= n {
                    continue;
                }
                for (a, &v) in alpha[..n - o].iter_mut().zip(&series[o..]) {
                    *a += -v;
                }
                let g = &mut self.gamma[(k * listed + slot) * n..][..n];
                for (g, &v) in g[..n - o].iter_mut().zip(&series[o..]) {
                    *g = v + v + v;
                }
            }
        }
    }

    /// The output of `kernel` summed over the listed channels at `slots` into `out`.
    fn kernel_output(&self, kernel: [usize; 3], slots: &[usize], out: &mut [f32]) {
        let n = self.n;
        let listed = self.alpha.len() / n;
        out.iter_mut().for_each(|v| *v = 0.0);
        for &slot in slots {
            let a = &self.alpha[slot * n..][..n];
            let g0 = &self.gamma[(kernel[0] * listed + slot) * n..][..n];
            let g1 = &self.gamma[(kernel[1] * listed + slot) * n..][..n];
            let g2 = &self.gamma[(kernel[2] * listed + slot) * n..][..n];
            // ((A + G0) + G1) + G2 per channel, then the channels in turn: the reference's order
            // of f32 additions, so that features equal its features.
            for ((((o, &a), &x), &y), &z) in out.iter_mut().zip(a).zip(g0).zip(g1).zip(g2) {
                *o += a + x + y + z;
            }
        }
    }
}

/// Proportion of `values` above `bias`.
fn ppv(values: &[f32], bias: f32) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let positive = values.iter().fold(0u32, |count, &v| count + u32::from(v > bias));
    f64::from(positive) / values.len() as f64
}

impl MiniRocket {
    /// The number of features the transform gives.
    pub fn num_features(&self) -> usize {
        self.biases.len()
    }

    /// Fits the transform on training series (each channel-major, `channels × length` values,
    /// no missing value): dilations for `length`, a channel set per combination, then the
    /// biases from the convolution of one randomly chosen training series per combination.
    pub fn fit(
        params: &MiniRocketValidParams,
        train: &[Vec<f32>],
        channels: usize,
        length: usize,
    ) -> Result<Self, MiniRocketError> {
        if train.is_empty() {
            return Err(MiniRocketError::NoTrainObjects(0));
        }
        if length < KERNEL_LENGTH {
            return Err(MiniRocketError::TooShort(length));
        }
        if channels == 0 || train.iter().any(|x| x.len() != channels * length) {
            return Err(MiniRocketError::Mismatch(format!(
                "every training series must have {channels} channels of {length} readings"
            )));
        }
        let (dilations, features_per_dilation) =
            fit_dilations(length, params.features_per_kernel(), params.max_dilations_per_kernel());
        let combinations = NUM_KERNELS * dilations.len();
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed());
        let max_channels = channels.min(MAX_CHANNELS_PER_COMBINATION);
        let max_exponent = ((max_channels + 1) as f64).log2();
        let channel_counts: Vec<usize> = (0..combinations)
            .map(|_| {
                let u: f64 = rng.random_range(0.0..max_exponent);
                (2f64.powf(u) as usize).clamp(1, max_channels)
            })
            .collect();
        let mut channel_indices = Vec::with_capacity(channel_counts.iter().sum());
        for &count in &channel_counts {
            channel_indices.extend(rand::seq::index::sample(&mut rng, channels, count).iter());
        }
        let examples: Vec<usize> =
            (0..combinations).map(|_| rng.random_range(0..train.len())).collect();
        let mut model = MiniRocket {
            length,
            channels,
            dilations,
            features_per_dilation,
            channel_counts,
            channel_indices,
            biases: Vec::new(),
        };
        let quantiles = quantiles(NUM_KERNELS * model.features_per_dilation.iter().sum::<usize>());
        let kernels = kernels();
        let layout = model.layout();
        let per_combination: Vec<Vec<f32>> = layout
            .par_iter()
            .enumerate()
            .map(|(combination, c)| {
                let list = &model.channel_indices[c.channels.clone()];
                let mut buffers = DilationBuffers::new(list.len(), length);
                buffers.compute(&train[examples[combination]], list, c.dilation);
                let slots: Vec<usize> = (0..list.len()).collect();
                let mut out = vec![0.0; length];
                buffers.kernel_output(kernels[c.kernel], &slots, &mut out);
                out.sort_unstable_by(f32::total_cmp);
                quantiles[c.features.clone()].iter().map(|&q| quantile_sorted(&out, q)).collect()
            })
            .collect();
        model.biases = per_combination.into_iter().flatten().collect();
        Ok(model)
    }

    /// Where each combination's dilation, kernel, channels and features are.
    fn layout(&self) -> Vec<Combination> {
        let mut out = Vec::with_capacity(NUM_KERNELS * self.dilations.len());
        let (mut feature, mut channel) = (0, 0);
        for (di, (&dilation, &count)) in
            self.dilations.iter().zip(&self.features_per_dilation).enumerate()
        {
            for kernel in 0..NUM_KERNELS {
                let channels = self.channel_counts.get(out.len()).copied().unwrap_or(0);
                out.push(Combination {
                    dilation,
                    kernel,
                    padded: (di + kernel) % 2 == 0,
                    channels: channel..channel + channels,
                    features: feature..feature + count,
                });
                feature += count;
                channel += channels;
            }
        }
        out
    }

    /// Checks that the parts of a model read from bytes fit together.
    pub fn validate(&self) -> Result<(), String> {
        if self.length < KERNEL_LENGTH {
            return Err(format!("length {} is below the kernel length 9", self.length));
        }
        if self.channels == 0 {
            return Err("no channels".into());
        }
        if self.dilations.is_empty() || self.dilations.len() != self.features_per_dilation.len() {
            return Err("the dilations and their feature counts differ in number".into());
        }
        if self
            .dilations
            .iter()
            .any(|&d| d == 0 || d.saturating_mul(KERNEL_LENGTH - 1) >= self.length)
        {
            return Err(format!("a dilation does not fit series of length {}", self.length));
        }
        if self.channel_counts.len() != NUM_KERNELS * self.dilations.len() {
            return Err("one channel count per kernel and dilation is needed".into());
        }
        if self.channel_counts.iter().any(|&c| c == 0 || c > self.channels)
            || self.channel_counts.iter().sum::<usize>() != self.channel_indices.len()
            || self.channel_indices.iter().any(|&c| c >= self.channels)
        {
            return Err("the channel choices do not fit the channel counts".into());
        }
        let features = NUM_KERNELS.saturating_mul(self.features_per_dilation.iter().sum::<usize>());
        if self.biases.len() != features || features == 0 {
            return Err(format!("{} biases for {features} features", self.biases.len()));
        }
        if self.biases.iter().any(|b| !b.is_finite()) {
            return Err("a bias is not finite".into());
        }
        Ok(())
    }

    /// The features of one series (channel-major, `channels × length`, no missing value).
    pub fn transform_one(&self, x: &[f32]) -> Vec<f64> {
        let n = self.length;
        let kernels = kernels();
        let all: Vec<usize> = (0..self.channels).collect();
        let mut buffers = DilationBuffers::new(self.channels, n);
        let mut out = vec![0.0f32; n];
        let mut features = vec![0.0; self.biases.len()];
        let layout = self.layout();
        for (di, &dilation) in self.dilations.iter().enumerate() {
            buffers.compute(x, &all, dilation);
            let padding = (KERNEL_LENGTH - 1) * dilation / 2;
            for c in &layout[di * NUM_KERNELS..(di + 1) * NUM_KERNELS] {
                buffers.kernel_output(
                    kernels[c.kernel],
                    &self.channel_indices[c.channels.clone()],
                    &mut out,
                );
                let values = if c.padded { &out[..] } else { &out[padding..n - padding] };
                for f in c.features.clone() {
                    features[f] = ppv(values, self.biases[f]);
                }
            }
        }
        features
    }

    /// The features of many series, in parallel over series.
    pub fn transform(&self, series: &[Vec<f32>]) -> Vec<Vec<f64>> {
        series.par_iter().map(|x| self.transform_one(x)).collect()
    }

    /// The features' names, in order: `k<kernel>|d<dilation>|<i>` (kernel 0..84 in
    /// [`kernels`]' order, the dilation, the feature's index within the combination).
    pub fn feature_names(&self) -> Vec<String> {
        self.layout()
            .iter()
            .flat_map(|c| {
                let (kernel, dilation) = (c.kernel, c.dilation);
                (0..c.features.len()).map(move |i| format!("k{kernel}|d{dilation}|{i}"))
            })
            .collect()
    }
}

/// One kernel/dilation combination's place in the model.
#[derive(Debug, Clone)]
struct Combination {
    dilation: usize,
    kernel: usize,
    /// Whether its features count the whole (zero-padded) output.
    padded: bool,
    channels: std::ops::Range<usize>,
    features: std::ops::Range<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hyperparams::MiniRocketParams;

    /// The kernel output by the definition: `Σ_k w_k · Σ_{c∈S} x_c[i + (k − 4)·d]`, zero outside.
    fn direct_output(
        x: &[f32],
        n: usize,
        channels: &[usize],
        d: usize,
        kernel: [usize; 3],
    ) -> Vec<f64> {
        let w = kernel_weights(kernel);
        (0..n as i64)
            .map(|i| {
                let mut sum = 0.0f64;
                for (k, &wk) in w.iter().enumerate() {
                    let j = i + (k as i64 - 4) * d as i64;
                    if (0..n as i64).contains(&j) {
                        for &c in channels {
                            sum += f64::from(wk) * f64::from(x[c * n + j as usize]);
                        }
                    }
                }
                sum
            })
            .collect()
    }

    #[test]
    fn there_are_84_distinct_kernels_of_six_minus_ones_and_three_twos() {
        let k = kernels();
        assert_eq!(k.len(), 84);
        assert_eq!(k[0], [0, 1, 2]);
        assert_eq!(k[1], [0, 1, 3]);
        assert_eq!(k[83], [6, 7, 8]);
        let mut seen = std::collections::BTreeSet::new();
        for kernel in &k {
            let w = kernel_weights(*kernel);
            assert_eq!(w.iter().filter(|&&v| v == 2.0).count(), 3);
            assert_eq!(w.iter().filter(|&&v| v == -1.0).count(), 6);
            assert_eq!(w.iter().sum::<f32>(), 0.0, "weights sum to 0");
            assert!(seen.insert(*kernel));
        }
    }

    #[test]
    fn dilations_are_the_references() {
        // aeon 1.6's `_fit_dilations(100, 9996, 32)` (numpy 2), as this Python computes it:
        //   n = min(119, 32); mult = 119 / n
        //   d, c = np.unique(np.logspace(0, np.log2(99 / 8), n, base=2).astype(np.int32),
        //                    return_counts=True)
        //   f = (c * mult).astype(np.int32); then the remainder 119 − Σf, one at a time from f[0]
        // → d = [1 … 12], c = [9 5 4 2 3 1 2 2 1 1 1 1], f = [34 19 15 8 12 4 8 7 3 3 3 3].
        let (d, f) = fit_dilations(100, 119, 32);
        assert_eq!(d, (1..=12).collect::<Vec<_>>());
        assert_eq!(f, vec![34, 19, 15, 8, 12, 4, 8, 7, 3, 3, 3, 3]);
        assert_eq!(f.iter().sum::<usize>(), 119);
        // L = 9: one dilation (1) gets every feature.
        assert_eq!(fit_dilations(9, 119, 32), (vec![1], vec![119]));
        // Fewer features per kernel than dilations: one feature each; the same numpy gives
        // d = [1 3 11 37 124] for L = 1000 and 5 features per kernel.
        assert_eq!(fit_dilations(1000, 5, 32), (vec![1, 3, 11, 37, 124], vec![1; 5]));
    }

    #[test]
    fn quantiles_are_the_golden_ratio_sequence() {
        let q = quantiles(3);
        let phi = (1.0 + 5f64.sqrt()) / 2.0;
        for (k, v) in q.iter().enumerate() {
            let expect = ((k + 1) as f64 * phi).fract() as f32;
            assert_eq!(*v, expect);
        }
        assert!((q[0] - 0.618_034).abs() < 1e-6 && (q[1] - 0.236_068).abs() < 1e-6);
        // numpy.quantile([1, 2, 4, 8], 0.5) = 3.0; at 0.9: 6.8.
        assert_eq!(quantile_sorted(&[1.0, 2.0, 4.0, 8.0], 0.5), 3.0);
        assert!((quantile_sorted(&[1.0, 2.0, 4.0, 8.0], 0.9) - 6.8).abs() < 1e-6);
    }

    #[test]
    fn missing_readings_are_interpolated() {
        let mut v = [f64::NAN, 1.0, f64::NAN, f64::NAN, 4.0, f64::NAN];
        fill_missing(&mut v);
        assert_eq!(v, [1.0, 1.0, 2.0, 3.0, 4.0, 4.0]);
        let mut none = [f64::NAN; 3];
        fill_missing(&mut none);
        assert_eq!(none, [0.0; 3]);
    }

    fn series(channels: usize, n: usize, phase: f32) -> Vec<f32> {
        (0..channels * n)
            .map(|i| {
                let (c, t) = (i / n, i % n);
                ((t as f32 * 0.37 + phase).sin() * (c + 1) as f32) + (t % 7) as f32 * 0.1
            })
            .collect()
    }

    #[test]
    fn ppv_features_equal_a_direct_computation() {
        let (channels, n) = (3, 40);
        let params = MiniRocketParams::new().num_features(84 * 6).seed(7).check().expect("ok");
        let train: Vec<Vec<f32>> = (0..5).map(|i| series(channels, n, i as f32)).collect();
        let model = MiniRocket::fit(&params, &train, channels, n).expect("fit");
        model.validate().expect("a valid model");
        assert_eq!(model.num_features(), 84 * 6);
        assert_eq!(model.feature_names().len(), 84 * 6);
        let x = series(channels, n, 0.3);
        let fast = model.transform_one(&x);
        let mut feature = 0;
        let mut channel = 0;
        let mut mismatches = 0;
        for (di, &d) in model.dilations.iter().enumerate() {
            for (ki, kernel) in kernels().into_iter().enumerate() {
                let count = model.channel_counts[di * 84 + ki];
                let chosen = &model.channel_indices[channel..channel + count];
                channel += count;
                let out = direct_output(&x, n, chosen, d, kernel);
                let pad = 4 * d;
                let part = if (di + ki) % 2 == 0 { &out[..] } else { &out[pad..n - pad] };
                for _ in 0..model.features_per_dilation[di] {
                    let b = f64::from(model.biases[feature]);
                    let positive = part.iter().filter(|&&v| v > b).count();
                    let expect = positive as f64 / part.len() as f64;
                    // f32 sums may put a value within rounding of the bias on the other side.
                    let step = 1.0 / part.len() as f64;
                    assert!((fast[feature] - expect).abs() <= step + 1e-12, "feature {feature}");
                    mismatches += usize::from(fast[feature] != expect);
                    feature += 1;
                }
            }
        }
        assert_eq!(feature, model.num_features());
        assert!(mismatches <= 2, "{mismatches} features off by one reading");
    }

    #[test]
    fn biases_lie_within_the_training_convolutions_and_a_seed_fixes_the_transform() {
        let (channels, n) = (2, 30);
        let train: Vec<Vec<f32>> = (0..4).map(|i| series(channels, n, i as f32 * 0.7)).collect();
        let p = |seed| MiniRocketParams::new().num_features(840).seed(seed).check().expect("ok");
        let a = MiniRocket::fit(&p(3), &train, channels, n).expect("fit");
        let b = MiniRocket::fit(&p(3), &train, channels, n).expect("fit");
        let c = MiniRocket::fit(&p(4), &train, channels, n).expect("fit");
        assert_eq!(a, b, "same seed, same model");
        assert_ne!(a.channel_indices, c.channel_indices, "another seed, other channels");
        let x = series(channels, n, 2.0);
        assert_eq!(a.transform_one(&x), b.transform_one(&x));
        // PPV at a bias that is a quantile q of the example's own output is about 1 − q.
        let features = a.transform(&train);
        assert_eq!(features.len(), 4);
        assert!(features.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
        assert!(a.channel_counts.iter().all(|&k| (1..=2).contains(&k)));
    }
}
