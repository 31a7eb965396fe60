//! One-nearest-neighbour classification under dynamic time warping, on plain arrays.
//!
//! - **Distance**: multivariate *dependent* DTW as aeon's `dtw_distance` computes it: the cost
//!   of matching reading i of x with reading j of y is the squared Euclidean distance across
//!   channels `Σ_c (x[i][c] − y[j][c])²`, and DTW is the smallest sum of costs over warping paths
//!   from (0, 0) to (n − 1, n − 1) (no square root).
//! - **Window**: a Sakoe–Chiba band of radius r readings, `|i − j| ≤ r`, with
//!   `r = ⌊share · n⌋` for a window given as a share of the length n (share 0: the squared
//!   Euclidean distance).
//! - **Pruning**: LB_Keogh — the squared distance of x to the envelope (running minimum and
//!   maximum over `[j − r, j + r]`, per channel) of y — never exceeds DTW(x, y) under the same
//!   window. Candidates are visited in increasing bound; one whose bound exceeds the best
//!   distance so far is skipped, and DTW itself stops once a whole row of its table exceeds it
//!   (early abandoning). The result is exactly the brute-force nearest neighbour, ties going
//!   to the training series that comes first.
//! - **Window choice**: leave-one-out cross-validation on the training series over a grid of
//!   shares; the share with the most correct leave-one-out predictions wins, the smallest on
//!   ties.
//!
//! A series is time-major: `values[t · channels + c]`.

use rayon::prelude::*;

/// The band radius in readings for a window share of series of `length` readings:
/// `⌊share · length⌋` (a hair of tolerance so that 0.15 · 20 is 3), at most `length − 1`.
pub fn radius(share: f64, length: usize) -> usize {
    ((share * length as f64 + 1e-9).floor() as usize).min(length.saturating_sub(1))
}

/// The cost of matching reading i of `x` with reading j of `y`.
#[inline]
fn cost(x: &[f64], y: &[f64], i: usize, j: usize, channels: usize) -> f64 {
    let (a, b) = (&x[i * channels..][..channels], &y[j * channels..][..channels]);
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum()
}

/// DTW between two series of equal length under a band of `radius`, or infinity as soon as the
/// distance is known to exceed `cutoff` (pass infinity for the exact distance always).
pub fn dtw(x: &[f64], y: &[f64], channels: usize, radius: usize, cutoff: f64) -> f64 {
    let n = x.len() / channels.max(1);
    if n == 0 || y.len() != x.len() {
        return if n == 0 && y.is_empty() { 0.0 } else { f64::INFINITY };
    }
    // Two rows of the cumulative table, index j + 1 (slot 0 is the left border).
    let mut previous = vec![f64::INFINITY; n + 1];
    let mut current = vec![f64::INFINITY; n + 1];
    previous[0] = 0.0;
    for i in 0..n {
        let lo = i.saturating_sub(radius);
        let hi = (i + radius).min(n - 1);
        current.iter_mut().for_each(|v| *v = f64::INFINITY);
        let mut row_min = f64::INFINITY;
        for j in lo..=hi {
            let best = previous[j].min(previous[j + 1]).min(current[j]);
            let value = cost(x, y, i, j, channels) + best;
            current[j + 1] = value;
            row_min = row_min.min(value);
        }
        if row_min > cutoff {
            return f64::INFINITY;
        }
        // Only the first row starts from the corner.
        previous[0] = f64::INFINITY;
        std::mem::swap(&mut previous, &mut current);
    }
    previous[n]
}

/// The LB_Keogh envelope of a series: per reading and channel, the largest and smallest value
/// within `radius` readings.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    /// Running maxima, time-major like the series.
    pub upper: Vec<f64>,
    /// Running minima.
    pub lower: Vec<f64>,
}

/// The envelope of `y` for a band of `radius`.
pub fn envelope(y: &[f64], channels: usize, radius: usize) -> Envelope {
    let n = y.len() / channels.max(1);
    let mut upper = vec![f64::NEG_INFINITY; y.len()];
    let mut lower = vec![f64::INFINITY; y.len()];
    for j in 0..n {
        for k in j.saturating_sub(radius)..=(j + radius).min(n.saturating_sub(1)) {
            for c in 0..channels {
                let v = y[k * channels + c];
                upper[j * channels + c] = upper[j * channels + c].max(v);
                lower[j * channels + c] = lower[j * channels + c].min(v);
            }
        }
    }
    Envelope { upper, lower }
}

/// LB_Keogh of `x` against the envelope of another series: the squared distance of each value
/// to its interval `[lower, upper]`, summed.
pub fn lb_keogh(x: &[f64], envelope: &Envelope) -> f64 {
    x.iter()
        .zip(envelope.upper.iter().zip(&envelope.lower))
        .map(|(&v, (&u, &l))| {
            if v > u {
                (v - u) * (v - u)
            } else if v < l {
                (l - v) * (l - v)
            } else {
                0.0
            }
        })
        .sum()
}

/// Training series ready for nearest-neighbour search under one band radius.
#[derive(Debug, Clone)]
pub struct Neighbours<'a> {
    series: &'a [Vec<f64>],
    channels: usize,
    radius: usize,
    envelopes: Vec<Envelope>,
}

impl<'a> Neighbours<'a> {
    /// Envelopes of every training series for `radius`.
    pub fn new(series: &'a [Vec<f64>], channels: usize, radius: usize) -> Self {
        let envelopes = series.par_iter().map(|s| envelope(s, channels, radius)).collect();
        Neighbours { series, channels, radius, envelopes }
    }

    /// The nearest training series to `query` (its index and DTW distance), leaving out
    /// `exclude`; `None` when there is no other series.
    pub fn nearest(&self, query: &[f64], exclude: Option<usize>) -> Option<(usize, f64)> {
        let mut order: Vec<(f64, usize)> = (0..self.series.len())
            .filter(|&i| Some(i) != exclude)
            .map(|i| (lb_keogh(query, &self.envelopes[i]), i))
            .collect();
        order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut best: Option<(usize, f64)> = None;
        for (bound, i) in order {
            if let Some((b, d)) = best
                && (bound > d || (bound == d && i > b))
            {
                if bound > d {
                    break;
                }
                continue;
            }
            let cutoff = best.map_or(f64::INFINITY, |(_, d)| d);
            let d = dtw(query, &self.series[i], self.channels, self.radius, cutoff);
            let better = match best {
                None => true,
                Some((b, bd)) => d < bd || (d == bd && i < b),
            };
            if better {
                best = Some((i, d));
            }
        }
        best
    }
}

/// The leave-one-out accuracy of 1-NN under `radius` on labelled training series.
pub fn leave_one_out_accuracy(
    series: &[Vec<f64>],
    labels: &[usize],
    channels: usize,
    radius: usize,
) -> f64 {
    if series.len() < 2 {
        return 0.0;
    }
    let neighbours = Neighbours::new(series, channels, radius);
    let correct: usize = (0..series.len())
        .into_par_iter()
        .map(|i| match neighbours.nearest(&series[i], Some(i)) {
            Some((j, _)) => usize::from(labels[j] == labels[i]),
            None => 0,
        })
        .sum();
    correct as f64 / series.len() as f64
}

/// The window share with the best leave-one-out accuracy (the smallest on ties), with every
/// share's accuracy; a single share is returned without cross-validation (accuracy `None`).
pub fn choose_window(
    series: &[Vec<f64>],
    labels: &[usize],
    channels: usize,
    length: usize,
    shares: &[f64],
) -> (f64, Vec<(f64, Option<f64>)>) {
    if let [only] = shares {
        return (*only, vec![(*only, None)]);
    }
    let mut scores = Vec::with_capacity(shares.len());
    let mut best = (shares.first().copied().unwrap_or(0.0), f64::NEG_INFINITY);
    for &share in shares {
        let accuracy = leave_one_out_accuracy(series, labels, channels, radius(share, length));
        if accuracy > best.1 {
            best = (share, accuracy);
        }
        scores.push((share, Some(accuracy)));
    }
    (best.0, scores)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// DTW by the full table, band by a mask: the definition, without pruning.
    fn brute_dtw(x: &[f64], y: &[f64], channels: usize, radius: usize) -> f64 {
        let n = x.len() / channels;
        let mut d = vec![vec![f64::INFINITY; n]; n];
        for i in 0..n {
            for j in 0..n {
                if i.abs_diff(j) > radius {
                    continue;
                }
                let c: f64 = (0..channels)
                    .map(|k| (x[i * channels + k] - y[j * channels + k]).powi(2))
                    .sum();
                let before = match (i, j) {
                    (0, 0) => 0.0,
                    (0, _) => d[0][j - 1],
                    (_, 0) => d[i - 1][0],
                    _ => d[i - 1][j - 1].min(d[i - 1][j]).min(d[i][j - 1]),
                };
                d[i][j] = c + before;
            }
        }
        d[n - 1][n - 1]
    }

    /// A small deterministic pseudo-random sequence (no dependency).
    fn noise(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect()
    }

    #[test]
    fn dtw_equals_the_hand_computed_table() {
        // x = 0 0 1 2, y = 0 1 2 2; squared costs, then the cumulative table by hand:
        //        y: 0  1  2  2
        //   x=0     0  1  5  9
        //   x=0     0  1  5  9
        //   x=1     1  0  1  2
        //   x=2     5  1  0  0     → DTW = 0 (full window)
        // With r = 1 the cells (0,2) (0,3) (1,3) (2,0) (3,0) (3,1) are out of the band and the
        // table's last cell is still 0; with r = 0 it is the squared Euclidean distance
        // 0 + 1 + 1 + 0 = 2.
        let x = [0.0, 0.0, 1.0, 2.0];
        let y = [0.0, 1.0, 2.0, 2.0];
        assert_eq!(dtw(&x, &y, 1, 3, f64::INFINITY), 0.0);
        assert_eq!(dtw(&x, &y, 1, 1, f64::INFINITY), 0.0);
        assert_eq!(dtw(&x, &y, 1, 0, f64::INFINITY), 2.0);
        // x = 0 0 0 3, y = 3 0 0 0: the 3s cannot meet; DTW = 9 + 9 = 18 at any window... except
        // that warping lets x's first 0 wait: full window, path (0,0) 9, then zeros, (3,3) 9.
        assert_eq!(dtw(&[0.0, 0.0, 0.0, 3.0], &[3.0, 0.0, 0.0, 0.0], 1, 3, f64::INFINITY), 18.0);
        // Two channels, dependent: costs (x_i − y_j)² summed over channels:
        //   x = (0,0) (1,1), y = (0,1) (1,1): c00 = 1, c01 = 2, c10 = 1, c11 = 0;
        //   D00 = 1, D01 = 3, D10 = 2, D11 = 0 + min(1, 3, 2) = 1.
        assert_eq!(dtw(&[0.0, 0.0, 1.0, 1.0], &[0.0, 1.0, 1.0, 1.0], 2, 1, f64::INFINITY), 1.0);
    }

    #[test]
    fn dtw_matches_the_definition_and_lb_keogh_bounds_it() {
        for seed in 0..40 {
            let channels = 1 + (seed as usize % 3);
            let n = 5 + (seed as usize % 11);
            let x = noise(seed, n * channels);
            let y = noise(seed + 1000, n * channels);
            for r in [0, 1, 2, n / 4, n] {
                let d = dtw(&x, &y, channels, r, f64::INFINITY);
                let b = brute_dtw(&x, &y, channels, r);
                assert!((d - b).abs() < 1e-12, "seed {seed} r {r}: {d} vs {b}");
                let lb = lb_keogh(&x, &envelope(&y, channels, r));
                assert!(lb <= d + 1e-12, "seed {seed} r {r}: LB_Keogh {lb} > DTW {d}");
                // Early abandoning: a cutoff below the distance gives infinity or the distance.
                let cut = dtw(&x, &y, channels, r, d * 0.5);
                assert!(cut.is_infinite() || cut == d);
                assert_eq!(dtw(&x, &y, channels, r, d), d, "a cutoff at the distance keeps it");
            }
        }
    }

    #[test]
    fn pruned_search_finds_the_brute_force_neighbour() {
        let channels = 2;
        let n = 12;
        let train: Vec<Vec<f64>> = (0..25).map(|s| noise(s, n * channels)).collect();
        for q in 0..10 {
            let query = noise(500 + q, n * channels);
            for r in [0, 2, 5] {
                let found = Neighbours::new(&train, channels, r).nearest(&query, None);
                let brute = (0..train.len())
                    .map(|i| (i, brute_dtw(&query, &train[i], channels, r)))
                    .fold(None, |best: Option<(usize, f64)>, (i, d)| match best {
                        Some((_, bd)) if bd <= d => best,
                        _ => Some((i, d)),
                    });
                let (fi, fd) = found.expect("a neighbour");
                let (bi, bd) = brute.expect("a neighbour");
                assert_eq!(fi, bi, "query {q} r {r}");
                assert!((fd - bd).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn cross_validation_picks_the_smallest_window_that_aligns_shifted_peaks() {
        // Length 20; class 0 has a peak (+1) and class 1 a dip (−1), each at positions 3, 6,
        // 9, 12, 15. Without warping every pair of different positions is 2 apart, whatever
        // the class; a band of radius 3 aligns neighbouring positions of the same class (0
        // apart), so 15 % of 20 is the smallest share of the grid that gets leave-one-out
        // right for every series.
        let n = 20;
        let mut series = Vec::new();
        let mut labels = Vec::new();
        for (class, sign) in [(0usize, 1.0), (1, -1.0)] {
            for p in [3, 6, 9, 12, 15] {
                let mut s = vec![0.0; n];
                s[p] = sign;
                series.push(s);
                labels.push(class);
            }
        }
        let shares = [0.0, 0.05, 0.1, 0.15, 0.2];
        let (chosen, scores) = choose_window(&series, &labels, 1, n, &shares);
        assert_eq!(chosen, 0.15, "{scores:?}");
        assert_eq!(scores[3].1, Some(1.0));
        assert_eq!(scores[4].1, Some(1.0));
        assert!(scores[0].1.expect("scored") < 1.0);
        assert_eq!(radius(0.15, 20), 3);
        assert_eq!(choose_window(&series, &labels, 1, n, &[0.1]), (0.1, vec![(0.1, None)]));
    }
}
