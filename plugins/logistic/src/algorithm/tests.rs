//! The logistic fit against values computed independently: the loss's gradient against finite
//! differences, a gradient ≈ 0 at the optimum found, probabilities summing to 1, and figures
//! from scikit-learn.

use ndarray::{Array2, s};

use super::*;
use crate::hyperparams::LogisticParams;

/// The test design: x_ij = sin(1.3 i + 0.7 j²) + cos(2.1 i j + 0.3) + 0.6·[i ≡ j mod k], class
/// i mod k — the same formula as the Python script below.
fn data(n: usize, p: usize, k: usize) -> (Array2<f64>, Vec<usize>) {
    let x = Array2::from_shape_fn((n, p), |(i, j)| {
        let (fi, fj) = (i as f64, j as f64);
        (1.3 * fi + 0.7 * fj * fj).sin()
            + (2.1 * fi * fj + 0.3).cos()
            + if i % k == j % k { 0.6 } else { 0.0 }
    });
    (x, (0..n).map(|i| i % k).collect())
}

/// The loss written out directly: mean over objects of −log P(y_i), plus ‖W‖² / (2 C n), with
/// P the softmax over K logits (the first fixed at 0 when K = 2).
fn direct_loss(z: &Array2<f64>, targets: &[usize], k: usize, c: f64, theta: &[f64]) -> f64 {
    let (n, p) = z.dim();
    let cols = if k == 2 { 1 } else { k };
    let mut total = 0.0;
    for i in 0..n {
        let mut logits = vec![0.0; k];
        for col in 0..cols {
            let mut l = theta[p * cols + col];
            for j in 0..p {
                l += z[[i, j]] * theta[j * cols + col];
            }
            logits[k - cols + col] = l;
        }
        let norm: f64 = logits.iter().map(|l| l.exp()).sum();
        total -= (logits[targets[i]].exp() / norm).ln();
    }
    let w2: f64 = theta[..p * cols].iter().map(|w| w * w).sum();
    total / n as f64 + w2 / (2.0 * c * n as f64)
}

/// The gradient of [`direct_loss`] by central differences.
fn numeric_gradient(
    z: &Array2<f64>,
    targets: &[usize],
    k: usize,
    c: f64,
    theta: &[f64],
) -> Vec<f64> {
    let h = 1e-6;
    (0..theta.len())
        .map(|i| {
            let (mut up, mut down) = (theta.to_vec(), theta.to_vec());
            up[i] += h;
            down[i] -= h;
            (direct_loss(z, targets, k, c, &up) - direct_loss(z, targets, k, c, &down)) / (2.0 * h)
        })
        .collect()
}

#[test]
fn the_loss_and_its_gradient_agree_with_a_direct_computation() {
    for (n, p, k) in [(12, 3, 3), (10, 4, 2)] {
        let (x, targets) = data(n, p, k);
        let (_, z) = standardise(x.view()).expect("standardise");
        let problem = Problem::new(z.view(), &targets, k, 0.5);
        let theta: Vec<f64> =
            (0..problem.dimension()).map(|i| ((i * 37 % 11) as f64 - 5.0) / 7.0).collect();
        let mut grad = vec![0.0; theta.len()];
        let loss = problem.loss(&theta, &mut grad);
        assert!((loss - direct_loss(&z, &targets, k, 0.5, &theta)).abs() < 1e-12);
        let numeric = numeric_gradient(&z, &targets, k, 0.5, &theta);
        for (a, b) in grad.iter().zip(&numeric) {
            assert!((a - b).abs() < 1e-7, "{n}×{p}, K {k}: {grad:?} vs {numeric:?}");
        }
    }
}

#[test]
fn lbfgs_minimises_a_quadratic_exactly() {
    // f(x) = Σ_i (i + 1)(x_i − i)², minimum at x_i = i.
    let f = |x: &[f64], g: &mut [f64]| {
        let mut v = 0.0;
        for (i, (xi, gi)) in x.iter().zip(g.iter_mut()).enumerate() {
            let (a, d) = ((i + 1) as f64, xi - i as f64);
            v += a * d * d;
            *gi = 2.0 * a * d;
        }
        v
    };
    let (x, report) = minimise(f, vec![0.0; 6], 100, 1e-10);
    assert!(report.converged, "{report:?}");
    for (i, xi) in x.iter().enumerate() {
        assert!((xi - i as f64).abs() < 1e-9, "{x:?}");
    }
    // Rosenbrock: a curved valley, minimum at (1, 1).
    let rosenbrock = |x: &[f64], g: &mut [f64]| {
        let (a, b) = (x[0], x[1]);
        g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
        g[1] = 200.0 * (b - a * a);
        (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
    };
    let (x, report) = minimise(rosenbrock, vec![-1.2, 1.0], 1000, 1e-8);
    assert!(report.converged, "{report:?}");
    assert!((x[0] - 1.0).abs() < 1e-6 && (x[1] - 1.0).abs() < 1e-6, "{x:?} {report:?}");
}

#[test]
fn at_the_optimum_the_gradient_vanishes_and_probabilities_sum_to_one() {
    for (n, p, k) in [(40, 5, 3), (30, 4, 2), (9, 20, 3)] {
        let (x, targets) = data(n, p, k);
        let params = LogisticParams::new().tol(1e-10).max_iter(10_000).check().expect("valid");
        let (model, report) = Logistic::fit(&params, x.view(), &targets, k).expect("fit");
        assert!(report.converged, "{n}×{p}: {report:?}");
        let (_, z) = standardise(x.view()).expect("standardise");
        let mut theta: Vec<f64> = model.coef.iter().copied().collect();
        theta.extend(model.intercept.iter());
        let g = numeric_gradient(&z, &targets, k, 1.0, &theta);
        assert!(g.iter().all(|g| g.abs() < 1e-7), "{n}×{p}: gradient {g:?}");
        let probabilities = model.probabilities(x.view()).expect("probabilities");
        assert_eq!(probabilities.dim(), (n, k));
        for row in probabilities.rows() {
            assert!(
                (row.sum() - 1.0).abs() < 1e-12 && row.iter().all(|&v| (0.0..=1.0).contains(&v))
            );
        }
    }
}

/// scikit-learn's `LogisticRegression` on the standardised design (scikit-learn 1.9.1, numpy
/// 2.4.6, scipy 1.17.1, Python 3.11), made by:
///
/// ```python
/// import numpy as np
/// from sklearn.linear_model import LogisticRegression
/// from sklearn.preprocessing import StandardScaler
/// def data(n, p, k):
///     X = np.array([[np.sin(1.3 * i + 0.7 * j * j) + np.cos(2.1 * i * j + 0.3)
///                    + (0.6 if (i % k) == (j % k) else 0.0) for j in range(p)] for i in range(n)])
///     y = np.array([i % k for i in range(n)])
///     return X, y
/// for (n, p, k, C) in [(40, 5, 3, 1.0), (30, 4, 2, 0.1)]:
///     X, y = data(n, p, k)
///     Z = StandardScaler().fit_transform(X)
///     m = LogisticRegression(C=C, tol=1e-10, max_iter=10000).fit(Z, y)
///     print(" coef", [[float(v) for v in r] for r in m.coef_])
///     print(" intercept", [float(v) for v in m.intercept_])
///     print(" proba row0", [float(v) for v in m.predict_proba(Z[:1])[0]])
///     print(" proba row7", [float(v) for v in m.predict_proba(Z[7:8])[0]])
///     d = LogisticRegression(C=C).fit(Z, y)   # the defaults: tol 1e-4, max_iter 100
///     print(" default n_iter", d.n_iter_, "proba row0", [float(v) for v in d.predict_proba(Z[:1])[0]])
/// ```
///
/// `coef_` is classes × features (one row for two classes); here it is features × columns.
#[test]
fn figures_from_scikit_learn() {
    struct Case {
        shape: (usize, usize, usize),
        c: f64,
        coef: Vec<Vec<f64>>,
        intercept: Vec<f64>,
        row0: Vec<f64>,
        row7: Vec<f64>,
        default_row0: Vec<f64>,
    }
    let cases = [
        Case {
            shape: (40, 5, 3),
            c: 1.0,
            coef: vec![
                vec![
                    0.39598488887569105,
                    0.8062557586005461,
                    1.4234473673006505,
                    0.32182743207019443,
                    0.8706476289171636,
                ],
                vec![
                    0.3706292473631727,
                    -1.28880629940127,
                    -0.2736132020004559,
                    0.2643065575776314,
                    -1.0732503160735358,
                ],
                vec![
                    -0.7666141362388639,
                    0.48255054080072324,
                    -1.1498341653001947,
                    -0.5861339896478259,
                    0.20260268715637222,
                ],
            ],
            intercept: vec![-0.26539002896021624, 0.009134669652202509, 0.2562553593080153],
            row0: vec![0.9762790115325843, 0.0098691392131255, 0.013851849254290243],
            row7: vec![0.030513919165979408, 0.43310984341465786, 0.5363762374193628],
            default_row0: vec![0.9762867972359464, 0.009890143729788678, 0.013823059034265063],
        },
        Case {
            shape: (30, 4, 2),
            c: 0.1,
            coef: vec![vec![
                -0.5159315914984545,
                0.25545816899700535,
                -0.26427584547935884,
                0.3700355577569253,
            ]],
            intercept: vec![-0.0008110123214243098],
            row0: vec![0.5888366134447127, 0.41116338655528734],
            row7: vec![0.4120539599272236, 0.5879460400727764],
            default_row0: vec![0.5888163388389301, 0.41118366116106986],
        },
    ];
    for case in cases {
        let (n, p, k) = case.shape;
        let (x, targets) = data(n, p, k);
        let tight =
            LogisticParams::new().c(case.c).tol(1e-10).max_iter(10_000).check().expect("valid");
        let (model, _) = Logistic::fit(&tight, x.view(), &targets, k).expect("fit");
        for (col, expected) in case.coef.iter().enumerate() {
            for (j, &w) in expected.iter().enumerate() {
                assert!(
                    (model.coef[[j, col]] - w).abs() < 1e-7,
                    "K {k}: coef {j},{col}: {}",
                    model.coef[[j, col]]
                );
            }
        }
        for (b, e) in model.intercept.iter().zip(&case.intercept) {
            assert!((b - e).abs() < 1e-7, "K {k}: intercept {b} vs {e}");
        }
        let probabilities = model.probabilities(x.slice(s![0..8, ..])).expect("probabilities");
        for (j, (a, b)) in case.row0.iter().zip(&case.row7).enumerate() {
            assert!((probabilities[[0, j]] - a).abs() < 1e-9, "K {k}: row 0");
            assert!((probabilities[[7, j]] - b).abs() < 1e-9, "K {k}: row 7");
        }
        // With the defaults both stop early, near the optimum: the probabilities agree to the
        // tolerance's order.
        let defaults = LogisticParams::new().c(case.c).check().expect("valid");
        let (model, report) = Logistic::fit(&defaults, x.view(), &targets, k).expect("fit");
        assert!(report.converged && report.gradient_norm <= 1e-4, "{report:?}");
        let probabilities = model.probabilities(x.slice(s![0..1, ..])).expect("probabilities");
        for (j, e) in case.default_row0.iter().enumerate() {
            assert!((probabilities[[0, j]] - e).abs() < 1e-4, "K {k}: default row 0");
        }
    }
}

#[test]
fn shapes_overflow_and_an_iteration_cap_are_reported() {
    let (x, targets) = data(6, 2, 3);
    let p = LogisticParams::new().check().expect("valid");
    assert!(Logistic::fit(&p, x.view(), &targets[..5], 3).is_err());
    assert!(Logistic::fit(&p, x.view(), &[0, 1, 2, 0, 1, 3], 3).is_err());
    let huge = Array2::from_shape_fn((4, 1), |(i, _)| if i < 2 { f64::MAX } else { -f64::MAX });
    let e = Logistic::fit(&p, huge.view(), &[0, 1, 0, 1], 2).expect_err("overflow").to_string();
    assert!(e.contains("not finite"), "{e}");
    let one = LogisticParams::new().max_iter(1).check().expect("valid");
    let (_, report) = Logistic::fit(&one, x.view(), &targets, 3).expect("fit");
    assert_eq!((report.iterations, report.converged, report.stop), (1, false, "max_iter"));
    // Separable data with a weak penalty still converges to finite weights.
    let separable = Array2::from_shape_fn((6, 1), |(i, _)| i as f64);
    let weak = LogisticParams::new().c(1e6).max_iter(1000).check().expect("valid");
    let (model, _) = Logistic::fit(&weak, separable.view(), &[0, 0, 0, 1, 1, 1], 2).expect("fit");
    assert!(model.coef.iter().all(|w| w.is_finite()));
}
