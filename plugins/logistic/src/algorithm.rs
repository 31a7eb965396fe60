//! Logistic regression on plain matrices (no Arrow): scikit-learn's `LogisticRegression`
//! (`penalty="l2"`, `solver="lbfgs"`) on standardised features.
//!
//! - The features are standardised with the training mean and population standard deviation
//!   (a constant feature gets the scale 1), as scikit-learn's `StandardScaler`.
//! - K > 2 classes: the multinomial (softmax) model, one coefficient vector `w_k` and intercept
//!   `b_k` per class, `P(k | z) = exp(z·w_k + b_k) / Σ_j exp(z·w_j + b_j)`. K = 2: the binomial
//!   model scikit-learn fits for two classes, one vector `w` for the second class against the
//!   first (`P(2 | z) = σ(z·w + b)`), which is the softmax with the first class's logit fixed at 0.
//! - The loss is scikit-learn's: the mean log-loss plus `‖W‖² / (2 C n)` (the intercepts are
//!   not penalised) — the same minimiser as `C · Σ_i log-loss_i + ½‖W‖²`.
//! - It is minimised from zero by L-BFGS (Nocedal 1980; Liu & Nocedal 1989) with the last
//!   [`MEMORY`] corrections (scipy's `maxcor`) and a line search satisfying the strong Wolfe
//!   conditions (Nocedal & Wright 2006, algorithms 3.5 and 3.6, cubic interpolation). It stops
//!   as scipy's L-BFGS-B does for scikit-learn: when every gradient component is within ±tol
//!   (`gtol`), when the loss falls by less than 64·ε relative (`ftol`), or after `max_iter`
//!   iterations (then it is reported as not converged).
//!
//! Every linear-algebra call is in this file (ndarray's products).

use dfr_plugin_sdk::classifier_table::Standardiser;
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis, s};

use crate::errors::LogisticError;
use crate::hyperparams::LogisticValidParams;

type Result<T> = std::result::Result<T, LogisticError>;

/// Corrections L-BFGS keeps (scipy's default `maxcor`).
pub const MEMORY: usize = 10;

/// scipy's `ftol` as scikit-learn sets it: 64 machine epsilons.
pub const FTOL: f64 = 64.0 * f64::EPSILON;

/// The Armijo (sufficient decrease) constant of the line search.
const C1: f64 = 1e-4;

/// The curvature constant of the strong Wolfe conditions (0.9, as usual for quasi-Newton).
const C2: f64 = 0.9;

/// Function and gradient evaluations one line search may make (scipy's `maxls` for
/// scikit-learn is 50).
const MAX_LINE_SEARCH: usize = 50;

/// A fitted logistic regression.
#[derive(Debug, Clone, PartialEq)]
pub struct Logistic {
    /// The training mean and scale of each feature.
    pub standardiser: Standardiser,
    /// `p × c` coefficients on the standardised features, `c` = K for K > 2 classes, 1 for 2
    /// (the second class against the first).
    pub coef: Array2<f64>,
    /// The `c` intercepts.
    pub intercept: Array1<f64>,
    /// The number of classes K.
    pub classes: usize,
}

/// How the optimiser ended.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// L-BFGS iterations made.
    pub iterations: usize,
    /// Loss and gradient evaluations.
    pub evaluations: usize,
    /// The loss at the end (mean log-loss plus the penalty).
    pub loss: f64,
    /// The largest gradient component at the end.
    pub gradient_norm: f64,
    /// Whether a stopping test held (`gtol` or `ftol`) before `max_iter`.
    pub converged: bool,
    /// Which one: `gtol`, `ftol`, `max_iter` or `line_search` (no step decreased the loss).
    pub stop: &'static str,
}

/// The number of parametrised columns for K classes: K, or 1 for the binomial model.
pub fn columns(classes: usize) -> usize {
    if classes == 2 { 1 } else { classes }
}

/// The class probabilities (`n × K`) of logits for the parametrised columns (`n × c`).
fn probabilities(logits: ArrayView2<'_, f64>, classes: usize) -> Array2<f64> {
    let n = logits.nrows();
    let mut p = Array2::zeros((n, classes));
    let offset = classes - logits.ncols();
    for (i, row) in logits.axis_iter(Axis(0)).enumerate() {
        let mut out = p.row_mut(i);
        out.slice_mut(s![offset..]).assign(&row);
        let max = out.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        out.mapv_inplace(|v| (v - max).exp());
        let total = out.sum();
        out.mapv_inplace(|v| v / total);
    }
    p
}

/// The training problem: standardised features, targets, and the penalty.
#[derive(Debug)]
pub struct Problem<'a> {
    z: ArrayView2<'a, f64>,
    targets: &'a [usize],
    classes: usize,
    /// `1 / (C n)`.
    l2: f64,
}

impl<'a> Problem<'a> {
    /// The problem on standardised `z` with these targets, K classes and C.
    pub fn new(z: ArrayView2<'a, f64>, targets: &'a [usize], classes: usize, c: f64) -> Self {
        let l2 = 1.0 / (c * z.nrows() as f64);
        Problem { z, targets, classes, l2 }
    }

    /// The length of the parameter vector: `p × c` coefficients (row-major), then `c`
    /// intercepts.
    pub fn dimension(&self) -> usize {
        (self.z.ncols() + 1) * columns(self.classes)
    }

    /// The coefficients and intercepts a parameter vector holds.
    pub fn unpack(&self, theta: &[f64]) -> (Array2<f64>, Array1<f64>) {
        let (p, c) = (self.z.ncols(), columns(self.classes));
        let w = Array2::from_shape_fn((p, c), |(j, k)| theta[j * c + k]);
        (w, Array1::from(theta[p * c..].to_vec()))
    }

    /// The loss at `theta`, its gradient written to `grad`.
    pub fn loss(&self, theta: &[f64], grad: &mut [f64]) -> f64 {
        let n = self.z.nrows() as f64;
        let (p, c) = (self.z.ncols(), columns(self.classes));
        let (w, b) = self.unpack(theta);
        let logits = self.z.dot(&w) + b.view().insert_axis(Axis(0));
        let offset = self.classes - c;
        let mut loss = 0.0;
        // The residuals P − Y on the parametrised columns.
        let mut residual = Array2::zeros(logits.dim());
        for (i, row) in logits.axis_iter(Axis(0)).enumerate() {
            // log Σ_k exp(l_k) over all K logits (the first is 0 in the binomial model).
            let full = |k: usize| if k < offset { 0.0 } else { row[k - offset] };
            let max = (0..self.classes).map(full).fold(f64::NEG_INFINITY, f64::max);
            let total: f64 = (0..self.classes).map(|k| (full(k) - max).exp()).sum();
            let log_norm = max + total.ln();
            loss += log_norm - full(self.targets[i]);
            for k in 0..c {
                let target = if self.targets[i] == k + offset { 1.0 } else { 0.0 };
                residual[[i, k]] = (row[k] - log_norm).exp() - target;
            }
        }
        let gw = self.z.t().dot(&residual) / n + &w * self.l2;
        let gb = residual.sum_axis(Axis(0)) / n;
        for (g, v) in grad.iter_mut().zip(gw.iter().chain(gb.iter())) {
            *g = *v;
        }
        debug_assert_eq!(grad.len(), (p + 1) * c);
        loss / n + 0.5 * self.l2 * w.iter().map(|v| v * v).sum::<f64>()
    }
}

/// The standardised copy of `x` and its standardiser, refused when a value overflows.
pub fn standardise(x: ArrayView2<'_, f64>) -> Result<(Standardiser, Array2<f64>)> {
    let mut values: Vec<f64> = x.iter().copied().collect();
    let standardiser = Standardiser::fit(&values, x.ncols());
    standardiser.apply(&mut values);
    if values.iter().any(|v| !v.is_finite()) {
        return Err(LogisticError::Numerical(
            "a standardised training value is not finite (a feature's values overflow)".into(),
        ));
    }
    let z =
        Array2::from_shape_vec(x.dim(), values).map_err(|e| LogisticError::Shape(e.to_string()))?;
    Ok((standardiser, z))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    ArrayView1::from(a).dot(&ArrayView1::from(b))
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// The L-BFGS search direction `−H g` by the two-loop recursion over the stored corrections
/// `(s, y, 1 / yᵀs)`, oldest first, with the initial Hessian `(sᵀy / yᵀy) I` of the newest.
fn direction(g: &[f64], memory: &[(Vec<f64>, Vec<f64>, f64)]) -> Vec<f64> {
    let mut q: Vec<f64> = g.to_vec();
    let mut alphas = vec![0.0; memory.len()];
    for (i, (s, y, rho)) in memory.iter().enumerate().rev() {
        let a = rho * dot(s, &q);
        alphas[i] = a;
        q.iter_mut().zip(y).for_each(|(q, y)| *q -= a * y);
    }
    if let Some((_, y, rho)) = memory.last() {
        let gamma = 1.0 / (rho * dot(y, y));
        q.iter_mut().for_each(|q| *q *= gamma);
    }
    for ((s, y, rho), a) in memory.iter().zip(&alphas) {
        let beta = rho * dot(y, &q);
        q.iter_mut().zip(s).for_each(|(q, s)| *q += (a - beta) * s);
    }
    q.iter_mut().for_each(|q| *q = -*q);
    q
}

/// A point on the search line: step, loss, directional derivative, and its parameters and
/// gradient.
#[derive(Debug, Clone)]
struct Point {
    step: f64,
    loss: f64,
    slope: f64,
    x: Vec<f64>,
    grad: Vec<f64>,
}

/// The minimiser of the cubic through `(a, fa, da)` and `(b, fb, db)`, kept inside the
/// interval away from its ends (else the midpoint).
fn cubic_step(a: &Point, b: &Point) -> f64 {
    let (lo, hi) = (a.step.min(b.step), a.step.max(b.step));
    let d1 = a.slope + b.slope - 3.0 * (a.loss - b.loss) / (a.step - b.step);
    let disc = d1 * d1 - a.slope * b.slope;
    let margin = 0.1 * (hi - lo);
    if disc >= 0.0 {
        let d2 = (b.step - a.step).signum() * disc.sqrt();
        let t = b.step - (b.step - a.step) * (b.slope + d2 - d1) / (b.slope - a.slope + 2.0 * d2);
        if t.is_finite() && t >= lo + margin && t <= hi - margin {
            return t;
        }
    }
    0.5 * (lo + hi)
}

/// A step along `d` from `x0` (loss `f0`, slope `d0 < 0`) satisfying the strong Wolfe
/// conditions, starting with `first`; `None` when none is found within [`MAX_LINE_SEARCH`]
/// evaluations that lowers the loss.
fn line_search(
    f: &mut impl FnMut(&[f64], &mut [f64]) -> f64,
    x0: &[f64],
    d: &[f64],
    f0: f64,
    d0: f64,
    first: f64,
    evaluations: &mut usize,
) -> Option<Point> {
    let mut eval = |step: f64| {
        let x: Vec<f64> = x0.iter().zip(d).map(|(x, d)| x + step * d).collect();
        let mut grad = vec![0.0; x.len()];
        let loss = f(&x, &mut grad);
        *evaluations += 1;
        let slope = dot(&grad, d);
        Point { step, loss, slope, x, grad }
    };
    let armijo = |p: &Point| p.loss <= f0 + C1 * p.step * d0;
    let curvature = |p: &Point| p.slope.abs() <= -C2 * d0;
    let origin = Point { step: 0.0, loss: f0, slope: d0, x: x0.to_vec(), grad: Vec::new() };
    let mut previous = origin;
    let mut step = first;
    let mut used = 0;
    // Bracketing (algorithm 3.5).
    let (mut lo, mut hi) = loop {
        if used == MAX_LINE_SEARCH {
            return None;
        }
        let p = eval(step);
        used += 1;
        if !p.loss.is_finite() {
            // Overshot into overflow: shrink towards the last good step.
            step = 0.5 * (previous.step + step);
            continue;
        }
        if !armijo(&p) || (used > 1 && p.loss >= previous.loss) {
            break (previous, p);
        }
        if curvature(&p) {
            return Some(p);
        }
        if p.slope >= 0.0 {
            break (p, previous);
        }
        step = 2.0 * p.step;
        previous = p;
    };
    // Zoom (algorithm 3.6): lo satisfies Armijo and has the lower loss; the interval holds a
    // strong-Wolfe step.
    while used < MAX_LINE_SEARCH {
        let p = eval(cubic_step(&lo, &hi));
        used += 1;
        if !p.loss.is_finite() || !armijo(&p) || p.loss >= lo.loss {
            hi = p;
        } else {
            if curvature(&p) {
                return Some(p);
            }
            if p.slope * (hi.step - lo.step) >= 0.0 {
                hi = lo;
            }
            lo = p;
        }
        if (hi.step - lo.step).abs() <= f64::EPSILON * lo.step.abs().max(1.0) {
            break;
        }
    }
    // No strong-Wolfe step: take the best Armijo step found, if it moved.
    (lo.step > 0.0 && lo.loss < f0).then_some(lo)
}

/// Minimises `f` (returning the loss and writing the gradient) from `x0` by L-BFGS.
pub fn minimise(
    mut f: impl FnMut(&[f64], &mut [f64]) -> f64,
    x0: Vec<f64>,
    max_iter: usize,
    tol: f64,
) -> (Vec<f64>, FitReport) {
    let mut x = x0;
    let mut grad = vec![0.0; x.len()];
    let mut loss = f(&x, &mut grad);
    let mut evaluations = 1;
    let mut memory: Vec<(Vec<f64>, Vec<f64>, f64)> = Vec::with_capacity(MEMORY);
    let mut iterations = 0;
    let report = |iterations, evaluations, loss, grad: &[f64], stop: &'static str| FitReport {
        iterations,
        evaluations,
        loss,
        gradient_norm: max_abs(grad),
        converged: matches!(stop, "gtol" | "ftol"),
        stop,
    };
    loop {
        if max_abs(&grad) <= tol {
            return (x, report(iterations, evaluations, loss, &grad, "gtol"));
        }
        if iterations == max_iter {
            return (x, report(iterations, evaluations, loss, &grad, "max_iter"));
        }
        let mut d = direction(&grad, &memory);
        let mut slope = dot(&grad, &d);
        if slope.is_nan() || slope >= 0.0 {
            // Not a descent direction (rounding in the corrections): restart from −g.
            memory.clear();
            d = grad.iter().map(|g| -g).collect();
            slope = dot(&grad, &d);
        }
        // A first step of length 1, as scipy's; then the quasi-Newton step 1.
        let first = if memory.is_empty() { 1.0 / dot(&d, &d).sqrt() } else { 1.0 };
        let Some(p) = line_search(&mut f, &x, &d, loss, slope, first, &mut evaluations) else {
            return (x, report(iterations, evaluations, loss, &grad, "line_search"));
        };
        iterations += 1;
        let s: Vec<f64> = p.x.iter().zip(&x).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = p.grad.iter().zip(&grad).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        if sy > f64::EPSILON * dot(&y, &y) {
            if memory.len() == MEMORY {
                memory.remove(0);
            }
            memory.push((s, y, 1.0 / sy));
        }
        let reduction = (loss - p.loss) / loss.abs().max(p.loss.abs()).max(1.0);
        x = p.x;
        grad = p.grad;
        loss = p.loss;
        if reduction <= FTOL {
            return (x, report(iterations, evaluations, loss, &grad, "ftol"));
        }
    }
}

impl Logistic {
    /// Fits on the rows of `x` (`n × p`, finite) with `targets[i]` the class of row i among
    /// `classes` (≥ 2).
    pub fn fit(
        params: &LogisticValidParams,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        classes: usize,
    ) -> Result<(Logistic, FitReport)> {
        let (n, p) = x.dim();
        if n != targets.len() {
            return Err(LogisticError::Shape(format!("{n} rows but {} targets", targets.len())));
        }
        if n == 0 || p == 0 || classes < 2 {
            return Err(LogisticError::Shape(format!(
                "{n} objects, {p} features and {classes} classes (need ≥ 1, ≥ 1 and ≥ 2)"
            )));
        }
        if let Some(t) = targets.iter().find(|&&t| t >= classes) {
            return Err(LogisticError::Shape(format!("target {t} of {classes} classes")));
        }
        let (standardiser, z) = standardise(x)?;
        let problem = Problem::new(z.view(), targets, classes, params.c());
        let (theta, report) = minimise(
            |theta, grad| problem.loss(theta, grad),
            vec![0.0; problem.dimension()],
            params.max_iter(),
            params.tol(),
        );
        if !report.loss.is_finite() || theta.iter().any(|v| !v.is_finite()) {
            return Err(LogisticError::Numerical("the loss or a coefficient is not finite".into()));
        }
        let (coef, intercept) = problem.unpack(&theta);
        Ok((Logistic { standardiser, coef, intercept, classes }, report))
    }

    /// The number of features.
    pub fn features(&self) -> usize {
        self.coef.nrows()
    }

    /// The class probabilities (`rows × K`, each row summing to 1) of the rows of `x`.
    pub fn probabilities(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        if x.ncols() != self.features() {
            return Err(LogisticError::Shape(format!(
                "{} input columns for a model of {} features",
                x.ncols(),
                self.features()
            )));
        }
        let mut values: Vec<f64> = x.iter().copied().collect();
        self.standardiser.apply(&mut values);
        let z = Array2::from_shape_vec(x.dim(), values)
            .map_err(|e| LogisticError::Shape(e.to_string()))?;
        let logits = z.dot(&self.coef) + self.intercept.view().insert_axis(Axis(0));
        Ok(probabilities(logits.view(), self.classes))
    }
}

#[cfg(test)]
mod tests;
