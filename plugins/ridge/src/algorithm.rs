//! The ridge classifier on plain matrices (no Arrow): scikit-learn's `RidgeClassifierCV` with
//! standardised features.
//!
//! - The features are standardised with the training mean and population standard deviation
//!   (a constant feature gets the scale 1): `z = (x − μ) / σ`, so z's columns are centred.
//! - Each class k has the one-vs-rest target `y_k ∈ {−1, +1}` (+1 for the class's objects); the
//!   intercept is fitted and not penalised, which on centred z is the mean of y_k, and the
//!   coefficients minimise `‖y_k − ȳ_k − z w_k‖² + α‖w_k‖²`, so `w_k = (zᵀz + αI)⁻¹ zᵀ(y_k − ȳ_k)`.
//! - α is chosen from the grid by efficient leave-one-out (Rifkin & Lippert 2007, "Notes on
//!   regularized least squares"; scikit-learn's `_RidgeGCV`): with one decomposition
//!   `z zᵀ = U diag(s²) Uᵀ` — the thin SVD `z = U S Vᵀ` when there are more objects than
//!   features (n > p), else the eigendecomposition of the n × n Gram matrix `z zᵀ` — the hat
//!   matrix of α is `H = 11ᵀ/n + U diag(s² / (s² + α)) Uᵀ` and the leave-one-out residual of
//!   object i is `e_i = (y_i − ŷ_i) / (1 − H_ii)`, for every α at the cost of a product. The α
//!   with the least squared leave-one-out error summed over objects and classes wins (the
//!   smallest on ties, as scikit-learn's strict comparison).
//! - The decision value of class k is `d_k = z·w_k + ȳ_k`; the predicted class is the largest.
//!
//! Every linear-algebra call is in this file: ndarray's products, and faer's SVD and symmetric
//! eigendecomposition in [`thin_svd`] and [`symmetric_eigen`].

use dfr_plugin_sdk::classifier_table::Standardiser;
use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{ComputeEigenvectors, self_adjoint_evd, self_adjoint_evd_scratch};
use faer::linalg::svd::{ComputeSvdVectors, svd, svd_scratch};
use faer::{Mat, Par};
use ndarray::{Array1, Array2, ArrayView2, Axis};

use crate::errors::RidgeError;
use crate::hyperparams::RidgeValidParams;

type Result<T> = std::result::Result<T, RidgeError>;

/// A fitted ridge classifier: the standardisation and one linear function per class.
#[derive(Debug, Clone, PartialEq)]
pub struct Ridge {
    /// The training mean and scale of each feature.
    pub standardiser: Standardiser,
    /// `p × K`: column k is class k's coefficients on the standardised features.
    pub coef: Array2<f64>,
    /// Class k's intercept (the mean of its ±1 target over the training objects).
    pub intercept: Array1<f64>,
}

/// How α was chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct AlphaChoice {
    /// The penalty chosen.
    pub alpha: f64,
    /// For each α of the grid, in order, the squared leave-one-out error summed over the
    /// objects and classes.
    pub loo_sse: Vec<f64>,
}

/// The one-vs-rest targets: `n × K`, +1 where the object is of class k, −1 elsewhere.
pub fn signed_targets(targets: &[usize], classes: usize) -> Array2<f64> {
    Array2::from_shape_fn(
        (targets.len(), classes),
        |(i, k)| if targets[i] == k { 1.0 } else { -1.0 },
    )
}

/// The thin SVD `z = U S Vᵀ`: `(U n × r, s, V p × r)` with r = min(n, p).
fn thin_svd(z: ArrayView2<'_, f64>) -> Result<(Array2<f64>, Vec<f64>, Array2<f64>)> {
    let (n, p) = z.dim();
    let r = n.min(p);
    let a = Mat::<f64>::from_fn(n, p, |i, j| z[[i, j]]);
    let mut u = Mat::<f64>::zeros(n, r);
    let mut v = Mat::<f64>::zeros(p, r);
    let mut s = Diag::<f64>::zeros(r);
    let par = Par::Seq;
    let mut buffer = MemBuffer::new(svd_scratch::<f64>(
        n,
        p,
        ComputeSvdVectors::Thin,
        ComputeSvdVectors::Thin,
        par,
        Default::default(),
    ));
    svd(
        a.as_ref(),
        s.as_mut(),
        Some(u.as_mut()),
        Some(v.as_mut()),
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|_| RidgeError::Numerical("the SVD of the training matrix did not converge".into()))?;
    let s = s.column_vector();
    Ok((
        Array2::from_shape_fn((n, r), |(i, j)| u[(i, j)]),
        (0..r).map(|j| s[j]).collect(),
        Array2::from_shape_fn((p, r), |(i, j)| v[(i, j)]),
    ))
}

/// The eigendecomposition of the symmetric `g` (from its lower triangle): `(Q, λ)` with
/// `g = Q diag(λ) Qᵀ`.
fn symmetric_eigen(g: ArrayView2<'_, f64>) -> Result<(Array2<f64>, Vec<f64>)> {
    let n = g.nrows();
    let a = Mat::<f64>::from_fn(n, n, |i, j| g[[i, j]]);
    let mut q = Mat::<f64>::zeros(n, n);
    let mut values = Diag::<f64>::zeros(n);
    let par = Par::Seq;
    let mut buffer = MemBuffer::new(self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        par,
        Default::default(),
    ));
    self_adjoint_evd(
        a.as_ref(),
        values.as_mut(),
        Some(q.as_mut()),
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|_| {
        RidgeError::Numerical("the eigendecomposition of the Gram matrix did not converge".into())
    })?;
    let values = values.column_vector();
    Ok((Array2::from_shape_fn((n, n), |(i, j)| q[(i, j)]), (0..n).map(|j| values[j]).collect()))
}

/// The decomposition of a centred design `z` that serves every α: `z zᵀ = U diag(s²) Uᵀ`.
#[derive(Debug, Clone)]
pub struct Spectrum {
    /// `n × r`, orthonormal columns.
    u: Array2<f64>,
    /// The r squared singular values (eigenvalues of `z zᵀ`), ≥ 0.
    s2: Vec<f64>,
    /// `Uᵀ(y − ȳ)`, `r × K`.
    uty: Array2<f64>,
    /// The right singular vectors (`p × r`) when the SVD route was taken; `None` for the Gram
    /// route, whose coefficients come from `zᵀ` instead.
    v: Option<Array2<f64>>,
    /// On the Gram route, the eigenvector closest to the constant direction `1/√n` (the null
    /// direction centring leaves, which the unpenalised intercept fits entirely).
    intercept_dim: Option<usize>,
}

impl Spectrum {
    /// Decomposes `z` (`n × p`, centred columns) and projects the centred targets `yc`: by the
    /// thin SVD when n > p, else by the eigendecomposition of the Gram matrix `z zᵀ`.
    pub fn new(z: ArrayView2<'_, f64>, yc: ArrayView2<'_, f64>) -> Result<Spectrum> {
        let (n, p) = z.dim();
        let (u, s2, v) = if n > p {
            let (u, s, v) = thin_svd(z)?;
            (u, s.iter().map(|s| s * s).collect(), Some(v))
        } else {
            let (q, lambda) = symmetric_eigen(z.dot(&z.t()).view())?;
            // Rounding leaves the null space's eigenvalues slightly negative; they are 0.
            (q, lambda.into_iter().map(|l| l.max(0.0)).collect(), None)
        };
        let uty = u.t().dot(&yc);
        // As scikit-learn's `_find_smallest_angle`: the column with the largest |Σ_i U_ik|.
        let intercept_dim = v.is_none().then(|| {
            let sums: Vec<f64> = u.columns().into_iter().map(|c| c.sum().abs()).collect();
            (0..sums.len()).max_by(|&a, &b| sums[a].total_cmp(&sums[b])).unwrap_or(0)
        });
        Ok(Spectrum { u, s2, uty, v, intercept_dim })
    }

    /// Whether the SVD route was taken (n > p).
    pub fn is_svd(&self) -> bool {
        self.v.is_some()
    }

    /// The leave-one-out residuals of every object and class for the penalty `alpha`
    /// (`n × K`): `(y − ŷ) / (1 − diag H)`. An object whose leverage rounds to 1 gets an
    /// infinite residual, so that the α is not chosen.
    ///
    /// On the Gram route U is a full basis, so `I − H = Σ_k u_k u_kᵀ · α / (s²_k + α)` over
    /// every direction but the intercept's: both the residuals and `1 − H_ii` are computed as
    /// such sums of positive terms (as scikit-learn's `_solve_eigen_gram`), not as `1 − H_ii`,
    /// which loses the digits that matter when n ≤ p and a small α leaves every H_ii near 1.
    /// On the SVD route (n > p) U spans only z's columns and `H_ii = 1/n + Σ_k U_ik² s²_k /
    /// (s²_k + α)`.
    pub fn loo_residuals(&self, yc: ArrayView2<'_, f64>, alpha: f64) -> Array2<f64> {
        let n = self.u.nrows();
        let (mut residuals, denominators): (Array2<f64>, Vec<f64>) = match self.intercept_dim {
            Some(k0) => {
                let keep: Array1<f64> = self
                    .s2
                    .iter()
                    .enumerate()
                    .map(|(k, s2)| if k == k0 { 0.0 } else { alpha / (s2 + alpha) })
                    .collect();
                let residuals = self.u.dot(&(&self.uty * &keep.view().insert_axis(Axis(1))));
                let denominators = self
                    .u
                    .rows()
                    .into_iter()
                    .map(|row| row.iter().zip(&keep).map(|(u, d)| u * u * d).sum())
                    .collect();
                (residuals, denominators)
            }
            None => {
                let shrink: Array1<f64> = self.s2.iter().map(|s2| s2 / (s2 + alpha)).collect();
                let fitted = self.u.dot(&(&self.uty * &shrink.view().insert_axis(Axis(1))));
                let denominators = self
                    .u
                    .rows()
                    .into_iter()
                    .map(|row| {
                        1.0 - 1.0 / n as f64
                            - row.iter().zip(&shrink).map(|(u, d)| u * u * d).sum::<f64>()
                    })
                    .collect();
                (&yc - &fitted, denominators)
            }
        };
        for (mut row, denominator) in residuals.axis_iter_mut(Axis(0)).zip(denominators) {
            if denominator > 0.0 {
                row.mapv_inplace(|e| e / denominator);
            } else {
                row.fill(f64::INFINITY);
            }
        }
        residuals
    }

    /// The coefficients for `alpha` (`p × K`): `V diag(s / (s² + α)) Uᵀyc` on the SVD route,
    /// `zᵀ U diag(1 / (s² + α)) Uᵀyc` on the Gram route.
    pub fn coefficients(&self, z: ArrayView2<'_, f64>, alpha: f64) -> Array2<f64> {
        match &self.v {
            Some(v) => {
                let d: Array1<f64> = self.s2.iter().map(|s2| s2.sqrt() / (s2 + alpha)).collect();
                v.dot(&(&self.uty * &d.view().insert_axis(Axis(1))))
            }
            None => {
                let d: Array1<f64> = self.s2.iter().map(|s2| 1.0 / (s2 + alpha)).collect();
                z.t().dot(&self.u.dot(&(&self.uty * &d.view().insert_axis(Axis(1)))))
            }
        }
    }
}

/// The standardised copy of `x` and its standardiser, refused when a value overflows.
pub fn standardise(x: ArrayView2<'_, f64>) -> Result<(Standardiser, Array2<f64>)> {
    let p = x.ncols();
    let mut values: Vec<f64> = x.iter().copied().collect();
    let standardiser = Standardiser::fit(&values, p);
    standardiser.apply(&mut values);
    if values.iter().any(|v| !v.is_finite()) {
        return Err(RidgeError::Numerical(
            "a standardised training value is not finite (a feature's values overflow)".into(),
        ));
    }
    let z =
        Array2::from_shape_vec(x.dim(), values).map_err(|e| RidgeError::Shape(e.to_string()))?;
    Ok((standardiser, z))
}

impl Ridge {
    /// Fits on the rows of `x` (`n × p`, finite) with `targets[i]` the class index of row i
    /// among `classes` (≥ 2), choosing α from `params`' grid by leave-one-out.
    pub fn fit(
        params: &RidgeValidParams,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        classes: usize,
    ) -> Result<(Ridge, AlphaChoice)> {
        let (n, p) = x.dim();
        if n != targets.len() {
            return Err(RidgeError::Shape(format!("{n} rows but {} targets", targets.len())));
        }
        if n < 2 || p == 0 || classes < 2 {
            return Err(RidgeError::Shape(format!(
                "{n} objects, {p} features and {classes} classes (need ≥ 2, ≥ 1 and ≥ 2)"
            )));
        }
        if let Some(t) = targets.iter().find(|&&t| t >= classes) {
            return Err(RidgeError::Shape(format!("target {t} of {classes} classes")));
        }
        let (standardiser, z) = standardise(x)?;
        let y = signed_targets(targets, classes);
        let ybar = y.mean_axis(Axis(0)).ok_or_else(|| RidgeError::Shape("no rows".into()))?;
        let yc = &y - &ybar.view().insert_axis(Axis(0));
        let spectrum = Spectrum::new(z.view(), yc.view())?;
        let mut best: Option<(f64, f64)> = None;
        let mut loo_sse = Vec::with_capacity(params.alphas().len());
        for &alpha in params.alphas() {
            let sse: f64 = spectrum.loo_residuals(yc.view(), alpha).iter().map(|e| e * e).sum();
            loo_sse.push(sse);
            // NaN never wins; the first of equal errors does.
            if best.is_none_or(|(_, b)| sse < b) && !sse.is_nan() {
                best = Some((alpha, sse));
            }
        }
        let alpha = best.map_or(params.alphas()[0], |(a, _)| a);
        let coef = spectrum.coefficients(z.view(), alpha);
        if coef.iter().any(|c| !c.is_finite()) {
            return Err(RidgeError::Numerical("a coefficient is not finite".into()));
        }
        Ok((Ridge { standardiser, coef, intercept: ybar }, AlphaChoice { alpha, loo_sse }))
    }

    /// The number of features.
    pub fn features(&self) -> usize {
        self.coef.nrows()
    }

    /// The decision values (`rows × K`) of the rows of `x` (`rows × p`): `z·w_k + ȳ_k`.
    pub fn decision(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        if x.ncols() != self.features() {
            return Err(RidgeError::Shape(format!(
                "{} input columns for a model of {} features",
                x.ncols(),
                self.features()
            )));
        }
        let mut values: Vec<f64> = x.iter().copied().collect();
        self.standardiser.apply(&mut values);
        let z = Array2::from_shape_vec(x.dim(), values)
            .map_err(|e| RidgeError::Shape(e.to_string()))?;
        Ok(z.dot(&self.coef) + self.intercept.view().insert_axis(Axis(0)))
    }
}

#[cfg(test)]
mod tests;
