//! The PCA fit and projection on plain `faer` matrices (no Arrow).
//!
//! Matrices are `n × p`: one row per object, one column per feature. A non-finite entry (NaN,
//! ±∞) marks a **missing value**: fitting imputes it with the column's mean over its finite
//! training values (so after centring it is exactly 0), and projecting imputes it with that
//! same training mean.
//!
//! The principal axes come from faer's maintained decompositions, chosen by shape the way
//! scikit-learn's `covariance_eigh` / `full` solvers are:
//! - `n ≥ p`: the `p × p` covariance `ZᵀZ / (n − 1)` (one parallel matrix product) and its
//!   self-adjoint eigendecomposition;
//! - `n < p`: the thin SVD of the centred `n × p` matrix `Z`, explained variance `σ² / (n − 1)`.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{ComputeEigenvectors, self_adjoint_evd, self_adjoint_evd_scratch};
use faer::linalg::matmul::matmul;
use faer::linalg::svd::{ComputeSvdVectors, svd, svd_scratch};
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par, get_global_parallelism};

use crate::errors::{PcaError, Result};
use crate::hyperparams::{PcaValidParams, Retain};

/// The cumulative explained-variance ratio may fall short of a requested share by this much
/// (rounding) and still count as reaching it, so that `variance = 1` keeps every component
/// that carries variance rather than failing on the last ulp.
const SHARE_TOLERANCE: f64 = 1e-12;

/// A fitted PCA model: training means, optional scales and the `k` retained principal axes.
#[derive(Debug, Clone)]
pub struct Pca {
    means: Vec<f64>,
    scales: Option<Vec<f64>>,
    /// `p × k`: column `c` holds the loadings of component `c + 1` (unit length).
    loadings: Mat<f64>,
    explained_variance: Vec<f64>,
    explained_variance_ratio: Vec<f64>,
    n_samples: usize,
}

/// The mean of the finite values of a column (0 if it has none). A column whose finite values
/// are all equal gets exactly that value, so its deviations are exactly 0 (a rounded mean
/// would turn a constant column into noise that scaling then blows up).
fn column_mean(values: &[f64]) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &v in values.iter().filter(|v| v.is_finite()) {
        sum += v;
        count += 1;
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if count == 0 {
        return 0.0;
    }
    if lo == hi {
        return lo;
    }
    let mean = sum / count as f64;
    // One correcting pass (as numpy's two-pass mean does in effect): removes most rounding.
    let correction: f64 = values.iter().filter(|v| v.is_finite()).map(|v| v - mean).sum::<f64>();
    mean + correction / count as f64
}

/// Work (multiply-adds, roughly `min(n, p)² · max(n, p)`) below which a decomposition runs on
/// one thread: measured on 60 × 135 (0.6 ms on one thread, 1.4 ms on two) and 210 × 240.
const PARALLEL_WORK: usize = 4_000_000;

/// The parallelism for a fit of `n` rows and `p` features: one thread for small problems, else
/// faer's global setting (rayon, every core).
fn parallelism(n: usize, p: usize) -> Par {
    let (lo, hi) = (n.min(p), n.max(p));
    if lo.saturating_mul(lo).saturating_mul(hi) < PARALLEL_WORK {
        Par::Seq
    } else {
        get_global_parallelism()
    }
}

/// The eigenvalues (nondecreasing) and eigenvectors (columns) of the symmetric `c`, from its
/// lower triangle.
fn eigh(c: MatRef<'_, f64>, par: Par) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = c.nrows();
    let mut u = Mat::<f64>::zeros(n, n);
    let mut values = Diag::<f64>::zeros(n);
    let mut buffer = MemBuffer::new(self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        par,
        Default::default(),
    ));
    self_adjoint_evd(
        c,
        values.as_mut(),
        Some(u.as_mut()),
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|_| PcaError::NoConvergence("eigendecomposition of the covariance"))?;
    let values = values.column_vector();
    Ok(((0..n).map(|i| values[i]).collect(), u))
}

/// The singular values (nonincreasing) and right singular vectors (`p × min(n, p)`) of `z`;
/// the left ones are not computed.
fn right_singular(z: MatRef<'_, f64>, par: Par) -> Result<(Vec<f64>, Mat<f64>)> {
    let (n, p) = z.shape();
    let k = n.min(p);
    let mut v = Mat::<f64>::zeros(p, k);
    let mut sigma = Diag::<f64>::zeros(k);
    let mut buffer = MemBuffer::new(svd_scratch::<f64>(
        n,
        p,
        ComputeSvdVectors::No,
        ComputeSvdVectors::Thin,
        par,
        Default::default(),
    ));
    svd(
        z,
        sigma.as_mut(),
        None,
        Some(v.as_mut()),
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|_| PcaError::NoConvergence("SVD"))?;
    let sigma = sigma.column_vector();
    Ok(((0..k).map(|i| sigma[i]).collect(), v))
}

impl Pca {
    /// Fits PCA on the rows of `x` (`n × p`, non-finite = missing): imputes, centres, scales
    /// if asked, decomposes, keeps `k` components and makes each component's largest-magnitude
    /// loading positive (ties: the first), so the output is deterministic.
    ///
    /// `k` is `Retain::Components(c)` capped at `min(n − 1, p)` (at least 1), or the smallest k
    /// whose cumulative explained-variance ratio reaches `Retain::Variance(share)`. When the
    /// training rows do not vary at all, every ratio is 0 and `k` is 1 in variance mode.
    pub fn fit(params: &PcaValidParams, x: MatRef<'_, f64>) -> Result<Pca> {
        let (n, p) = x.shape();
        if p == 0 {
            return Err(PcaError::NoFeatures);
        }
        if n < 2 {
            return Err(PcaError::TooFewSamples(n));
        }
        let denom = (n - 1) as f64;
        let mut z = Mat::<f64>::zeros(n, p);
        let mut means = Vec::with_capacity(p);
        let mut scales = params.scale().then(|| Vec::with_capacity(p));
        let mut total_variance = 0.0;
        for j in 0..p {
            let dst = z.col_as_slice_mut(j);
            dst.iter_mut().zip(x.col(j).iter()).for_each(|(d, &v)| *d = v);
            let mean = column_mean(dst);
            if !mean.is_finite() {
                return Err(PcaError::NonFinite("a column mean"));
            }
            for d in dst.iter_mut() {
                *d = if d.is_finite() { *d - mean } else { 0.0 };
            }
            let mut variance = dst.iter().map(|d| d * d).sum::<f64>() / denom;
            if let Some(scales) = scales.as_mut() {
                let sd = variance.sqrt();
                let s = if sd > 0.0 { sd } else { 1.0 };
                if s != 1.0 {
                    dst.iter_mut().for_each(|d| *d /= s);
                    variance = dst.iter().map(|d| d * d).sum::<f64>() / denom;
                }
                scales.push(s);
            }
            total_variance += variance;
            means.push(mean);
        }
        if !total_variance.is_finite() {
            return Err(PcaError::NonFinite("the total variance"));
        }

        let par = parallelism(n, p);
        // Explained variance per axis, nonincreasing, and the axes as columns.
        let (variances, axes): (Vec<f64>, Mat<f64>) = if p <= 2 * n {
            let mut covariance = Mat::<f64>::zeros(p, p);
            matmul(
                covariance.as_mut(),
                Accum::Replace,
                z.transpose(),
                z.as_ref(),
                1.0 / denom,
                par,
            );
            let (values, u) = eigh(covariance.as_ref(), par)?;
            // faer sorts eigenvalues nondecreasing: reverse. Rounding can leave the null
            // space's eigenvalues slightly negative; they are 0.
            let variances = values.iter().rev().map(|v| v.max(0.0)).collect();
            (variances, Mat::from_fn(p, p, |r, c| u[(r, p - 1 - c)]))
        } else {
            let (sigma, v) = right_singular(z.as_ref(), par)?;
            (sigma.iter().map(|s| s * s / denom).collect(), v)
        };

        let available = (n - 1).min(p).min(variances.len());
        let ratio = |v: f64| if total_variance > 0.0 { v / total_variance } else { 0.0 };
        let k = match params.retain() {
            Retain::Components(c) => c.clamp(1, available),
            Retain::Variance(_) if total_variance <= 0.0 => 1,
            Retain::Variance(share) => {
                let mut cumulative = 0.0;
                let mut k = available;
                for (i, &v) in variances[..available].iter().enumerate() {
                    cumulative += ratio(v);
                    if cumulative >= share - SHARE_TOLERANCE {
                        k = i + 1;
                        break;
                    }
                }
                k
            }
        };

        let mut loadings = axes.subcols(0, k).to_owned();
        for c in 0..k {
            let axis = loadings.col_as_slice_mut(c);
            let mut largest = 0;
            for (i, v) in axis.iter().enumerate() {
                if v.abs() > axis[largest].abs() {
                    largest = i;
                }
            }
            if axis[largest] < 0.0 {
                axis.iter_mut().for_each(|v| *v = -*v);
            }
            if axis.iter().any(|v| !v.is_finite()) {
                return Err(PcaError::NonFinite("a loading"));
            }
        }
        let explained_variance = variances[..k].to_vec();
        let explained_variance_ratio = explained_variance.iter().map(|&v| ratio(v)).collect();
        Ok(Pca {
            means,
            scales,
            loadings,
            explained_variance,
            explained_variance_ratio,
            n_samples: n,
        })
    }

    /// A model from its parts (as a saved state holds them), checked for consistent shapes
    /// and finite values. `components` is `k × p` (row `c`: the loadings of component `c + 1`).
    pub fn from_parts(
        means: Vec<f64>,
        scales: Option<Vec<f64>>,
        components: MatRef<'_, f64>,
        explained_variance: Vec<f64>,
        explained_variance_ratio: Vec<f64>,
        n_samples: usize,
    ) -> Result<Pca> {
        let bad = |m: String| Err(PcaError::InvalidState(m));
        let p = means.len();
        let k = components.nrows();
        if p == 0 {
            return bad("it has no features".into());
        }
        if k == 0 {
            return bad("it has no components".into());
        }
        if components.ncols() != p {
            return bad(format!(
                "the components have {} loadings each, but there are {p} means",
                components.ncols()
            ));
        }
        if let Some(s) = &scales {
            if s.len() != p {
                return bad(format!("{} scales for {p} features", s.len()));
            }
            if s.iter().any(|&s| !(s.is_finite() && s > 0.0)) {
                return bad("a scale is not a positive number".into());
            }
        }
        if explained_variance.len() != k || explained_variance_ratio.len() != k {
            return bad(format!(
                "{k} components but {} explained variances and {} ratios",
                explained_variance.len(),
                explained_variance_ratio.len()
            ));
        }
        let finite = means.iter().chain(&explained_variance).chain(&explained_variance_ratio);
        if finite.clone().any(|v| !v.is_finite())
            || (0..k).any(|c| components.row(c).iter().any(|v| !v.is_finite()))
        {
            return bad("a value is not a finite number".into());
        }
        Ok(Pca {
            means,
            scales,
            loadings: components.transpose().to_owned(),
            explained_variance,
            explained_variance_ratio,
            n_samples,
        })
    }

    /// Projects the rows of `x` (`n × p`, non-finite = missing) onto the components: `n × k`
    /// scores.
    pub fn transform(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let mut z = x.to_owned();
        self.transform_in_place(z.as_mut())
    }

    /// As [`transform`](Self::transform), overwriting `x` with its imputed, centred (and
    /// scaled) values instead of copying it.
    pub fn transform_in_place(&self, mut x: MatMut<'_, f64>) -> Result<Mat<f64>> {
        let p = self.n_features();
        if x.ncols() != p {
            return Err(PcaError::FeatureCountMismatch { expected: p, got: x.ncols() });
        }
        for j in 0..p {
            let mean = self.means[j];
            let scale = self.scales.as_ref().map_or(1.0, |s| s[j]);
            for v in x.rb_mut().col_mut(j).iter_mut() {
                *v = if v.is_finite() { (*v - mean) / scale } else { 0.0 };
            }
        }
        let mut scores = Mat::<f64>::zeros(x.nrows(), self.n_components());
        matmul(
            scores.as_mut(),
            Accum::Replace,
            x.rb(),
            self.loadings.as_ref(),
            1.0,
            get_global_parallelism(),
        );
        Ok(scores)
    }

    /// `p`, the number of features.
    pub fn n_features(&self) -> usize {
        self.means.len()
    }

    /// `k`, the number of components kept.
    pub fn n_components(&self) -> usize {
        self.loadings.ncols()
    }

    /// The number of training rows the model was fitted on (0 if unknown).
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    /// The training mean of each feature (what a missing value is imputed with).
    pub fn means(&self) -> &[f64] {
        &self.means
    }

    /// The divisor of each centred feature, if scaling: its training standard deviation, or 1
    /// for a feature without spread.
    pub fn scales(&self) -> Option<&[f64]> {
        self.scales.as_deref()
    }

    /// The principal axes, `k × p`: row `c` holds the loadings of component `c + 1`.
    pub fn components(&self) -> MatRef<'_, f64> {
        self.loadings.transpose()
    }

    /// The loadings, `p × k` (the transpose of [`components`](Self::components)).
    pub fn loadings(&self) -> MatRef<'_, f64> {
        self.loadings.as_ref()
    }

    /// The variance of the training scores along each component (nonincreasing).
    pub fn explained_variance(&self) -> &[f64] {
        &self.explained_variance
    }

    /// Each component's share of the total training variance.
    pub fn explained_variance_ratio(&self) -> &[f64] {
        &self.explained_variance_ratio
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    use super::*;
    use crate::hyperparams::PcaParams;

    fn params(components: usize) -> PcaValidParams {
        PcaParams::new().components(components).check().expect("valid")
    }

    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        StandardNormal.sample(rng)
    }

    /// `n` samples of a 2-D Gaussian with standard deviations 3 and 1 along `u` and its normal,
    /// centred at (5, −2).
    fn two_d(n: usize, u: [f64; 2], seed: u64) -> Mat<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let w = [-u[1], u[0]];
        let mut x = Mat::zeros(n, 2);
        for i in 0..n {
            let (a, b) = (3.0 * gaussian(&mut rng), gaussian(&mut rng));
            x[(i, 0)] = 5.0 + a * u[0] + b * w[0];
            x[(i, 1)] = -2.0 + a * u[1] + b * w[1];
        }
        x
    }

    fn random(n: usize, p: usize, seed: u64) -> Mat<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Correlated columns: each one mixes the previous.
        let mut x = Mat::zeros(n, p);
        for i in 0..n {
            for j in 0..p {
                let prev = if j > 0 { x[(i, j - 1)] } else { 0.0 };
                x[(i, j)] = 0.6 * prev + (j + 1) as f64 * gaussian(&mut rng);
            }
        }
        x
    }

    /// Sample mean and variance (n − 1) of a column.
    fn moments(col: faer::ColRef<'_, f64>) -> (f64, f64) {
        let n = col.nrows() as f64;
        let mean = col.iter().sum::<f64>() / n;
        (mean, col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0))
    }

    #[test]
    fn recovers_the_axis_and_variance_ratio_of_a_known_gaussian() {
        let theta = 30f64.to_radians();
        let u = [theta.cos(), theta.sin()];
        let x = two_d(4000, u, 7);
        let pca = Pca::fit(&params(2), x.as_ref()).expect("fits");
        let c = pca.components();
        let cos = c[(0, 0)] * u[0] + c[(0, 1)] * u[1];
        assert!(cos.abs() > 0.99, "|cos| = {}", cos.abs());
        assert!(cos > 0.0, "the largest loading is positive, and u's is");
        let ratio = pca.explained_variance_ratio()[0];
        assert!((ratio - 0.9).abs() < 0.01, "ratio {ratio}");
        let ev = pca.explained_variance();
        assert!((ev[0] - 9.0).abs() < 0.5 && (ev[1] - 1.0).abs() < 0.1, "{ev:?}");
        assert!((pca.means()[0] - 5.0).abs() < 0.2 && (pca.means()[1] + 2.0).abs() < 0.2);
    }

    #[test]
    fn explained_ratios_sum_to_one_with_all_components() {
        // Tall (covariance route) and wide (SVD route).
        for (n, p) in [(60, 5), (5, 12), (9, 9)] {
            let pca = Pca::fit(&params(usize::MAX), random(n, p, 3).as_ref()).expect("fits");
            assert_eq!(pca.n_components(), (n - 1).min(p), "{n}×{p}");
            let sum: f64 = pca.explained_variance_ratio().iter().sum();
            assert!((sum - 1.0).abs() < 1e-10, "{n}×{p}: {sum}");
            let ev = pca.explained_variance();
            assert!(ev.windows(2).all(|w| w[0] >= w[1]), "nonincreasing: {ev:?}");
        }
    }

    /// Columns of the 8 × 8 Hadamard matrix are orthogonal ±1 vectors with zero mean: scaled
    /// by √w they have exactly the explained variances 8w/7, so the ratios are w / Σw.
    fn hadamard_design(weights: &[f64]) -> Mat<f64> {
        let h =
            |i: usize, j: usize| if (i & j).count_ones().is_multiple_of(2) { 1.0 } else { -1.0 };
        Mat::from_fn(8, weights.len(), |i, j| 10.0 + weights[j].sqrt() * h(i, j + 1))
    }

    #[test]
    fn variance_share_picks_the_smallest_sufficient_k() {
        // Ratios 0.6, 0.3, 0.06, 0.04: cumulative 0.6, 0.9, 0.96, 1.
        let x = hadamard_design(&[6.0, 3.0, 0.6, 0.4]);
        let k = |share: f64| {
            let p = PcaParams::new().variance(share).check().expect("valid");
            Pca::fit(&p, x.as_ref()).expect("fits").n_components()
        };
        assert_eq!(k(0.5), 1);
        assert_eq!(k(0.85), 2);
        assert_eq!(k(0.95), 3);
        assert_eq!(k(0.97), 4);
        assert_eq!(k(1.0), 4);
        let pca = Pca::fit(&params(4), x.as_ref()).expect("fits");
        let expected = [0.6, 0.3, 0.06, 0.04];
        for (r, e) in pca.explained_variance_ratio().iter().zip(expected) {
            assert!((r - e).abs() < 1e-12, "{r} vs {e}");
        }
        // Each axis is one original column, with a positive loading.
        let c = pca.components();
        for i in 0..4 {
            assert!((c[(i, i)] - 1.0).abs() < 1e-12, "{c:?}");
        }
    }

    #[test]
    fn training_scores_are_centred_with_the_explained_variances() {
        for (n, p, scale) in [(200, 6, false), (200, 6, true), (4, 7, false)] {
            let x = random(n, p, 11);
            let params = PcaParams::new().components(p).scale(scale).check().expect("valid");
            let pca = Pca::fit(&params, x.as_ref()).expect("fits");
            let scores = pca.transform(x.as_ref()).expect("projects");
            assert_eq!(scores.shape(), (n, pca.n_components()));
            for c in 0..pca.n_components() {
                let (mean, var) = moments(scores.col(c));
                let ev = pca.explained_variance()[c];
                assert!(mean.abs() < 1e-9, "{n}×{p} pc{}: mean {mean}", c + 1);
                assert!((var - ev).abs() <= 1e-9 * ev.max(1.0), "pc{}: {var} vs {ev}", c + 1);
            }
            // Uncorrelated scores.
            if scores.ncols() > 1 {
                let cross: f64 =
                    scores.col(0).iter().zip(scores.col(1).iter()).map(|(a, b)| a * b).sum();
                assert!(cross.abs() < 1e-8 * n as f64, "{cross}");
            }
        }
    }

    #[test]
    fn scaling_makes_pca_unit_free_and_leaves_constant_columns_alone() {
        let x = random(50, 3, 5);
        let mut big = x.clone();
        for i in 0..50 {
            big[(i, 1)] *= 1000.0;
        }
        let scaled = PcaParams::new().components(3).scale(true).check().expect("valid");
        let a = Pca::fit(&scaled, x.as_ref()).expect("fits");
        let b = Pca::fit(&scaled, big.as_ref()).expect("fits");
        for (u, v) in a.explained_variance().iter().zip(b.explained_variance()) {
            assert!((u - v).abs() < 1e-9, "{u} vs {v}");
        }
        let sum: f64 = a.explained_variance().iter().sum();
        assert!((sum - 3.0).abs() < 1e-9, "correlation matrix trace is p: {sum}");
        // A constant column: scale 1, zero loadings, no NaN anywhere.
        let mut with_constant = x.clone();
        for i in 0..50 {
            with_constant[(i, 2)] = 0.1;
        }
        let c = Pca::fit(&scaled, with_constant.as_ref()).expect("fits");
        assert_eq!(c.scales().expect("scaled")[2], 1.0);
        assert_eq!(c.means()[2], 0.1);
        assert!(c.components().col(2).iter().take(2).all(|v| v.abs() < 1e-12));
        assert!(c.explained_variance_ratio().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn missing_values_are_imputed_with_the_training_mean() {
        let mut x = random(30, 3, 9);
        x[(4, 1)] = f64::NAN;
        x[(7, 2)] = f64::INFINITY;
        let pca = Pca::fit(&params(2), x.as_ref()).expect("fits");
        let observed: Vec<f64> = (0..30).filter(|&i| i != 4).map(|i| x[(i, 1)]).collect();
        let mean = observed.iter().sum::<f64>() / 29.0;
        assert!((pca.means()[1] - mean).abs() < 1e-12);
        // A row with a missing value projects as if it held the mean.
        let mut row = Mat::from_fn(1, 3, |_, j| x[(4, j)]);
        let missing = pca.transform(row.as_ref()).expect("projects");
        row[(0, 1)] = pca.means()[1];
        let imputed = pca.transform(row.as_ref()).expect("projects");
        for c in 0..2 {
            assert!((missing[(0, c)] - imputed[(0, c)]).abs() < 1e-12);
        }
        // A column never observed has mean 0 and carries no variance.
        let mut blank = random(10, 2, 1);
        for i in 0..10 {
            blank[(i, 0)] = f64::NAN;
        }
        let b = Pca::fit(&params(1), blank.as_ref()).expect("fits");
        assert_eq!(b.means()[0], 0.0);
        assert!(b.components()[(0, 0)].abs() < 1e-12);
    }

    #[test]
    fn rows_without_variance_give_zero_ratios_not_nan() {
        let x = Mat::from_fn(5, 3, |_, j| j as f64);
        let pca = Pca::fit(&PcaParams::new().check().expect("valid"), x.as_ref()).expect("fits");
        assert_eq!(pca.n_components(), 1);
        assert_eq!(pca.explained_variance(), &[0.0]);
        assert_eq!(pca.explained_variance_ratio(), &[0.0]);
        let scores = pca.transform(x.as_ref()).expect("projects");
        assert!(scores.col(0).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn bad_shapes_are_errors() {
        let p = params(1);
        assert_eq!(
            Pca::fit(&p, Mat::zeros(1, 3).as_ref()).expect_err("refused"),
            PcaError::TooFewSamples(1)
        );
        assert_eq!(
            Pca::fit(&p, Mat::zeros(0, 3).as_ref()).expect_err("refused"),
            PcaError::TooFewSamples(0)
        );
        assert_eq!(
            Pca::fit(&p, Mat::zeros(5, 0).as_ref()).expect_err("refused"),
            PcaError::NoFeatures
        );
        let huge = Mat::from_fn(3, 1, |i, _| if i == 0 { f64::MAX } else { -f64::MAX });
        assert!(matches!(Pca::fit(&p, huge.as_ref()), Err(PcaError::NonFinite(_))));
        let pca = Pca::fit(&p, random(5, 3, 1).as_ref()).expect("fits");
        assert_eq!(
            pca.transform(Mat::zeros(2, 4).as_ref()).expect_err("refused"),
            PcaError::FeatureCountMismatch { expected: 3, got: 4 }
        );
    }

    #[test]
    fn parts_round_trip_and_are_checked() {
        let pca = Pca::fit(&params(2), random(20, 3, 2).as_ref()).expect("fits");
        let again = Pca::from_parts(
            pca.means().to_vec(),
            None,
            pca.components(),
            pca.explained_variance().to_vec(),
            pca.explained_variance_ratio().to_vec(),
            20,
        )
        .expect("consistent");
        let x = random(4, 3, 8);
        assert_eq!(pca.transform(x.as_ref()), again.transform(x.as_ref()));
        let wrong =
            Pca::from_parts(vec![0.0; 2], None, pca.components(), vec![1.0; 2], vec![0.5; 2], 0);
        assert!(matches!(wrong, Err(PcaError::InvalidState(_))));
        let wrong = Pca::from_parts(
            vec![0.0; 3],
            Some(vec![0.0; 3]),
            pca.components(),
            vec![1.0; 2],
            vec![0.5; 2],
            0,
        );
        assert!(matches!(wrong, Err(PcaError::InvalidState(_))));
    }

    /// Between p = n and p = 2n the covariance route serves more features than objects; it
    /// agrees with the SVD of the centred matrix, and one thread agrees with all of them.
    #[test]
    fn the_covariance_and_svd_routes_agree() {
        let (n, p) = (30, 50);
        let x = random(n, p, 21);
        let pca = Pca::fit(&params(10), x.as_ref()).expect("fits");
        let mut z = x.clone();
        for j in 0..p {
            let mean = pca.means()[j];
            for i in 0..n {
                z[(i, j)] -= mean;
            }
        }
        for par in [Par::Seq, get_global_parallelism()] {
            let (sigma, v) = right_singular(z.as_ref(), par).expect("SVD");
            for c in 0..10 {
                let ev = sigma[c] * sigma[c] / (n - 1) as f64;
                let got = pca.explained_variance()[c];
                assert!((got - ev).abs() <= 1e-9 * ev, "component {c}: {got} vs {ev}");
                let cos: f64 = (0..p).map(|r| pca.loadings()[(r, c)] * v[(r, c)]).sum();
                assert!((cos.abs() - 1.0).abs() < 1e-9, "component {c}: |cos| = {}", cos.abs());
            }
        }
        assert_eq!(parallelism(60, 135), Par::Seq);
        assert_eq!(parallelism(20_000, 200), get_global_parallelism());
    }
}
