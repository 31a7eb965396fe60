//! Significance tests for comparative studies: Nadeau and Bengio's corrected resampled t-test
//! between two feature sets over the repetitions of one dataset (the test Weka's Experimenter
//! uses), and Friedman's test with the Nemenyi post-hoc over several datasets (Demšar 2006).

use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor, StudentsT};

/// A paired t-test's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TTest {
    /// Mean difference (first minus second).
    pub mean_difference: f64,
    /// The t statistic.
    pub t: f64,
    /// Degrees of freedom (repetitions − 1).
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
}

/// The corrected resampled t-test of paired scores `a[j]`, `b[j]` from k repetitions of a
/// random split with `n_test` test and `n_train` training objects: the variance of the
/// differences is inflated by `1/k + n_test/n_train`, because repetitions share training data
/// and the plain paired t-test's type I error is far above its nominal level. `None` with fewer
/// than two repetitions.
pub fn corrected_resampled_t_test(
    a: &[f64],
    b: &[f64],
    n_test: usize,
    n_train: usize,
) -> Option<TTest> {
    let k = a.len().min(b.len());
    if k < 2 || n_train == 0 {
        return None;
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let mean = d.iter().sum::<f64>() / k as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (k - 1) as f64;
    let df = (k - 1) as f64;
    let scale = (1.0 / k as f64 + n_test as f64 / n_train as f64) * var;
    let (t, p) = if scale > 0.0 {
        let t = mean / scale.sqrt();
        let dist = StudentsT::new(0.0, 1.0, df).ok()?;
        (t, (2.0 * (1.0 - dist.cdf(t.abs()))).clamp(0.0, 1.0))
    } else if mean == 0.0 {
        (0.0, 1.0)
    } else {
        (mean.signum() * f64::INFINITY, 0.0)
    };
    Some(TTest { mean_difference: mean, t, df, p })
}

/// Ranks of scores where higher is better: 1 for the best, ties sharing their mean rank.
pub fn ranks(scores: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&i, &j| scores[j].total_cmp(&scores[i]));
    let mut ranks = vec![0.0; scores.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && scores[order[end]] == scores[order[start]] {
            end += 1;
        }
        let rank = (start + 1 + end) as f64 / 2.0;
        for &i in &order[start..end] {
            ranks[i] = rank;
        }
        start = end;
    }
    ranks
}

/// Friedman's test over N datasets × k methods, with the Nemenyi critical difference.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Friedman {
    /// Each method's average rank (1 is best).
    pub average_ranks: Vec<f64>,
    /// Friedman's χ²_F.
    pub chi_square: f64,
    /// Its p-value (χ² with k − 1 degrees of freedom).
    pub p_chi_square: f64,
    /// Iman and Davenport's F_F, less conservative than χ²_F.
    pub f: f64,
    /// Its p-value (F with k − 1 and (k − 1)(N − 1) degrees of freedom).
    pub p_f: f64,
    /// The Nemenyi critical difference at α = 0.05: two methods differ when their average
    /// ranks differ by at least this much. `None` beyond the tabulated 10 methods.
    pub critical_difference: Option<f64>,
}

/// The Nemenyi test's q at α = 0.05 for k = 2 … 10 methods (Demšar 2006, Table 5a: the
/// studentized range statistic divided by √2).
const NEMENYI_Q_05: [f64; 9] = [1.960, 2.343, 2.569, 2.728, 2.850, 2.949, 3.031, 3.102, 3.164];

/// Friedman's test of `scores[dataset][method]` (higher is better). `None` with fewer than two
/// datasets or methods, or rows of unequal length.
pub fn friedman(scores: &[Vec<f64>]) -> Option<Friedman> {
    let n = scores.len();
    let k = scores.first()?.len();
    if n < 2 || k < 2 || scores.iter().any(|row| row.len() != k) {
        return None;
    }
    let mut average_ranks = vec![0.0; k];
    for row in scores {
        for (sum, r) in average_ranks.iter_mut().zip(ranks(row)) {
            *sum += r / n as f64;
        }
    }
    let (nf, kf) = (n as f64, k as f64);
    let sum_sq: f64 = average_ranks.iter().map(|r| r * r).sum();
    let chi_square = 12.0 * nf / (kf * (kf + 1.0)) * (sum_sq - kf * (kf + 1.0).powi(2) / 4.0);
    let p_chi_square = ChiSquared::new(kf - 1.0).ok().map_or(1.0, |d| 1.0 - d.cdf(chi_square));
    let denominator = nf * (kf - 1.0) - chi_square;
    let f = if denominator > 0.0 { (nf - 1.0) * chi_square / denominator } else { f64::INFINITY };
    let p_f = if f.is_finite() {
        FisherSnedecor::new(kf - 1.0, (kf - 1.0) * (nf - 1.0)).ok().map_or(1.0, |d| 1.0 - d.cdf(f))
    } else {
        0.0
    };
    let critical_difference =
        NEMENYI_Q_05.get(k - 2).map(|q| q * (kf * (kf + 1.0) / (6.0 * nf)).sqrt());
    Some(Friedman { average_ranks, chi_square, p_chi_square, f, p_f, critical_difference })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corrected_t_test_inflates_the_variance() {
        let a = [0.80, 0.82, 0.78, 0.85, 0.81];
        let b = [0.75, 0.80, 0.74, 0.79, 0.78];
        let t = corrected_resampled_t_test(&a, &b, 25, 75).expect("test");
        // d = 0.05, 0.02, 0.04, 0.06, 0.03: mean 0.04, sample variance 0.00025.
        assert!((t.mean_difference - 0.04).abs() < 1e-12);
        let expected = 0.04 / ((0.2 + 25.0 / 75.0) * 0.00025f64).sqrt();
        assert!((t.t - expected).abs() < 1e-9, "{} vs {expected}", t.t);
        assert_eq!(t.df, 4.0);
        // t ≈ 3.464 with 4 df: two-sided p ≈ 0.0257 (tables: t_0.975,4 = 2.776, t_0.99,4 = 3.747).
        assert!(t.p > 0.02 && t.p < 0.05, "p = {}", t.p);
        let same = corrected_resampled_t_test(&a, &a, 25, 75).expect("test");
        assert_eq!((same.t, same.p), (0.0, 1.0));
        assert!(corrected_resampled_t_test(&a[..1], &b[..1], 25, 75).is_none());
    }

    #[test]
    fn ranks_give_ties_their_mean_rank() {
        assert_eq!(ranks(&[0.9, 0.5, 0.9, 0.1]), vec![1.5, 3.0, 1.5, 4.0]);
    }

    #[test]
    fn friedman_matches_a_hand_computation() {
        // Three methods on four datasets; method 0 always best, 1 and 2 alternate.
        let scores = vec![
            vec![0.9, 0.8, 0.7],
            vec![0.9, 0.7, 0.8],
            vec![0.9, 0.8, 0.7],
            vec![0.9, 0.7, 0.8],
        ];
        let f = friedman(&scores).expect("test");
        assert_eq!(f.average_ranks, vec![1.0, 2.5, 2.5]);
        // χ² = 12·4/(3·4) · (1 + 6.25 + 6.25 − 3·16/4) = 4 · 1.5 = 6.
        assert!((f.chi_square - 6.0).abs() < 1e-12);
        // χ² with 2 df: p = exp(−3).
        assert!((f.p_chi_square - (-3.0f64).exp()).abs() < 1e-9);
        // F_F = 3·6 / (4·2 − 6) = 9.
        assert!((f.f - 9.0).abs() < 1e-12);
        let cd = 2.343 * (3.0 * 4.0 / 24.0f64).sqrt();
        assert!((f.critical_difference.unwrap_or(0.0) - cd).abs() < 1e-12);
        assert!(friedman(&scores[..1]).is_none());
    }
}
