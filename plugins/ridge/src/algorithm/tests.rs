//! The ridge fit against values computed independently: the closed form `(ZᵀZ + αI)⁻¹Zᵀy` by
//! Gaussian elimination, leave-one-out residuals by refitting n times, the α chosen, and
//! figures from scikit-learn.

use ndarray::{Array1, Array2, ArrayView2, Axis, s};

use super::*;
use crate::hyperparams::RidgeParams;

/// The test design: x_ij = sin(1.3 i + 0.7 j²) + cos(2.1 i j + 0.3) + 0.6·[i ≡ j mod 3], class
/// i mod 3 — the same formula as the Python script below.
fn data(n: usize, p: usize) -> (Array2<f64>, Vec<usize>) {
    let x = Array2::from_shape_fn((n, p), |(i, j)| {
        let (fi, fj) = (i as f64, j as f64);
        (1.3 * fi + 0.7 * fj * fj).sin()
            + (2.1 * fi * fj + 0.3).cos()
            + if i % 3 == j % 3 { 0.6 } else { 0.0 }
    });
    (x, (0..n).map(|i| i % 3).collect())
}

fn params(alphas: &str) -> RidgeValidParams {
    RidgeParams::new().alphas(alphas).check().expect("valid")
}

/// Solves `a w = b` (a square, non-singular) by Gaussian elimination with partial pivoting.
fn solve(mut a: Array2<f64>, mut b: Array2<f64>) -> Array2<f64> {
    let n = a.nrows();
    for c in 0..n {
        let pivot =
            (c..n).max_by(|&i, &j| a[[i, c]].abs().total_cmp(&a[[j, c]].abs())).expect("a row");
        for k in 0..n {
            a.swap([c, k], [pivot, k]);
        }
        for k in 0..b.ncols() {
            b.swap([c, k], [pivot, k]);
        }
        for r in c + 1..n {
            let f = a[[r, c]] / a[[c, c]];
            for k in c..n {
                a[[r, k]] -= f * a[[c, k]];
            }
            for k in 0..b.ncols() {
                b[[r, k]] -= f * b[[c, k]];
            }
        }
    }
    let mut w = Array2::zeros(b.dim());
    for r in (0..n).rev() {
        for k in 0..b.ncols() {
            let tail: f64 = (r + 1..n).map(|j| a[[r, j]] * w[[j, k]]).sum();
            w[[r, k]] = (b[[r, k]] - tail) / a[[r, r]];
        }
    }
    w
}

/// Ridge with an unpenalised intercept by the closed form: centres `z` and `y` by their own
/// means and returns `(w, intercept)` with `w = (zcᵀzc + αI)⁻¹ zcᵀ yc`.
fn closed_form(
    z: ArrayView2<'_, f64>,
    y: ArrayView2<'_, f64>,
    alpha: f64,
) -> (Array2<f64>, Array1<f64>) {
    let zbar = z.mean_axis(Axis(0)).expect("rows");
    let ybar = y.mean_axis(Axis(0)).expect("rows");
    let zc = &z - &zbar.view().insert_axis(Axis(0));
    let yc = &y - &ybar.view().insert_axis(Axis(0));
    let gram = zc.t().dot(&zc) + Array2::<f64>::eye(z.ncols()) * alpha;
    let w = solve(gram, zc.t().dot(&yc));
    let intercept = ybar - zbar.dot(&w);
    (w, intercept)
}

/// The leave-one-out residuals by brute force: for each object, the closed-form fit on the
/// others, predicting it.
fn brute_force_loo(z: ArrayView2<'_, f64>, y: ArrayView2<'_, f64>, alpha: f64) -> Array2<f64> {
    let n = z.nrows();
    let mut e = Array2::zeros(y.dim());
    for i in 0..n {
        let keep: Vec<usize> = (0..n).filter(|&r| r != i).collect();
        let (w, b) =
            closed_form(z.select(Axis(0), &keep).view(), y.select(Axis(0), &keep).view(), alpha);
        let prediction = z.row(i).dot(&w) + &b;
        e.row_mut(i).assign(&(&y.row(i) - &prediction));
    }
    e
}

fn max_abs_diff(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
    assert_eq!(a.dim(), b.dim());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn coefficients_equal_the_closed_form_on_both_routes() {
    // (8, 3): the SVD route; (5, 9): the Gram route.
    for (n, p) in [(8, 3), (5, 9)] {
        let (x, targets) = data(n, p);
        for alpha in [0.01, 0.7, 50.0] {
            let (ridge, choice) =
                Ridge::fit(&params(&alpha.to_string()), x.view(), &targets, 3).expect("fit");
            assert_eq!(choice.alpha, alpha);
            let (_, z) = standardise(x.view()).expect("standardise");
            let (w, b) = closed_form(z.view(), signed_targets(&targets, 3).view(), alpha);
            assert!(
                max_abs_diff(&ridge.coef, &w) < 1e-10,
                "{n}×{p}, α {alpha}: {} vs {w}",
                ridge.coef
            );
            assert!((&ridge.intercept - &b).iter().all(|d| d.abs() < 1e-12), "intercept");
            // Decision values: z·w + b on the training rows.
            let d = ridge.decision(x.view()).expect("decision");
            let expected = z.dot(&w) + b.view().insert_axis(Axis(0));
            assert!(max_abs_diff(&d, &expected) < 1e-10);
        }
    }
}

#[test]
fn standardisation_uses_the_training_mean_and_population_sd() {
    let (x, targets) = data(8, 3);
    let (ridge, _) = Ridge::fit(&params("1"), x.view(), &targets, 3).expect("fit");
    for j in 0..3 {
        let col = x.column(j);
        let mean = col.sum() / 8.0;
        let sd = (col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / 8.0).sqrt();
        assert!((ridge.standardiser.mean[j] - mean).abs() < 1e-14);
        assert!((ridge.standardiser.scale[j] - sd).abs() < 1e-14);
    }
}

#[test]
fn leave_one_out_residuals_equal_refitting_n_times() {
    for (n, p) in [(10, 4), (7, 12)] {
        let (x, targets) = data(n, p);
        let (_, z) = standardise(x.view()).expect("standardise");
        let y = signed_targets(&targets, 3);
        let ybar = y.mean_axis(Axis(0)).expect("rows");
        let yc = &y - &ybar.view().insert_axis(Axis(0));
        let spectrum = Spectrum::new(z.view(), yc.view()).expect("decompose");
        assert_eq!(spectrum.is_svd(), n > p);
        for alpha in [0.001, 0.3, 10.0, 1000.0] {
            let fast = spectrum.loo_residuals(yc.view(), alpha);
            let slow = brute_force_loo(z.view(), y.view(), alpha);
            assert!(max_abs_diff(&fast, &slow) < 1e-8, "{n}×{p}, α {alpha}:\n{fast}\n{slow}");
        }
    }
}

#[test]
fn the_alpha_with_the_least_leave_one_out_error_is_chosen() {
    let grid = "0.001, 0.01, 0.1, 1, 10, 100, 1000";
    let alphas = [0.001, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0];
    for (n, p) in [(30, 6), (12, 40)] {
        let (x, targets) = data(n, p);
        let (_, choice) = Ridge::fit(&params(grid), x.view(), &targets, 3).expect("fit");
        let (_, z) = standardise(x.view()).expect("standardise");
        let y = signed_targets(&targets, 3);
        let sse: Vec<f64> = alphas
            .iter()
            .map(|&a| brute_force_loo(z.view(), y.view(), a).iter().map(|e| e * e).sum())
            .collect();
        for (fast, slow) in choice.loo_sse.iter().zip(&sse) {
            assert!((fast - slow).abs() < 1e-8 * slow.max(1.0), "{fast} vs {slow}");
        }
        let best = (0..alphas.len()).min_by(|&i, &j| sse[i].total_cmp(&sse[j])).expect("alphas");
        assert_eq!(choice.alpha, alphas[best], "{n}×{p}: errors {sse:?}");
        assert!(best > 0 && best < alphas.len() - 1, "an interior α, so the choice is tested");
    }
}

/// scikit-learn's `RidgeClassifierCV(alphas=np.logspace(-3, 3, 13))` on the standardised
/// design (scikit-learn 1.9.1, numpy 2.4.6, Python 3.11), made by:
///
/// ```python
/// import numpy as np
/// from sklearn.linear_model import RidgeClassifierCV
/// from sklearn.preprocessing import StandardScaler
/// def data(n, p):
///     X = np.array([[np.sin(1.3 * i + 0.7 * j * j) + np.cos(2.1 * i * j + 0.3)
///                    + (0.6 if (i % 3) == (j % 3) else 0.0) for j in range(p)] for i in range(n)])
///     y = np.array([f"c{i % 3}" for i in range(n)])
///     return X, y
/// for (n, p) in [(30, 6), (12, 40)]:
///     X, y = data(n, p)
///     Z = StandardScaler().fit_transform(X)
///     m = RidgeClassifierCV(alphas=np.logspace(-3, 3, 13)).fit(Z, y)
///     print(n, p, "alpha", repr(m.alpha_), "best_score", repr(m.best_score_))
///     print(" decision row0", [float(v) for v in m.decision_function(Z[:1])[0]])
///     print(" decision row5", [float(v) for v in m.decision_function(Z[5:6])[0]])
/// ```
///
/// `best_score_` is minus the mean squared leave-one-out error over objects × classes.
#[test]
fn figures_from_scikit_learn() {
    let cases = [
        (
            (30, 6),
            0.03162277660168379,
            -0.1771763179426378,
            [1.0992370207412734, -0.814356161213563, -1.2848808595276995],
            [-0.9967771395725804, -0.286152429673395, 0.28292956924597423],
        ),
        (
            (12, 40),
            1.0,
            -0.21242263541669237,
            [1.0129378409592553, -0.874820133926044, -1.138117707033204],
            [-0.9781720586597269, -0.8171991920625222, 0.7953712507222546],
        ),
    ];
    for ((n, p), alpha, best_score, row0, row5) in cases {
        let (x, targets) = data(n, p);
        let (ridge, choice) =
            Ridge::fit(&params(crate::hyperparams::DEFAULT_ALPHAS), x.view(), &targets, 3)
                .expect("fit");
        assert!((choice.alpha - alpha).abs() < 1e-12 * alpha, "{n}×{p}: α {}", choice.alpha);
        let i = choice
            .loo_sse
            .iter()
            .position(|&e| e == choice.loo_sse.iter().copied().fold(f64::INFINITY, f64::min));
        assert_eq!(i, Some(choice.alpha.log10().mul_add(2.0, 6.0).round() as usize));
        let mean = choice.loo_sse[i.expect("a best")] / (n * 3) as f64;
        assert!((-mean - best_score).abs() < 1e-9, "{n}×{p}: score {}", -mean);
        let d = ridge.decision(x.slice(s![0..6, ..])).expect("decision");
        for (k, (&a, &b)) in row0.iter().zip(&row5).enumerate() {
            assert!((d[[0, k]] - a).abs() < 1e-9, "{n}×{p}: row 0 class {k}: {}", d[[0, k]]);
            assert!((d[[5, k]] - b).abs() < 1e-9, "{n}×{p}: row 5 class {k}: {}", d[[5, k]]);
        }
    }
}

#[test]
fn shapes_and_overflow_are_refused() {
    let (x, targets) = data(6, 2);
    let p = params("1");
    assert!(Ridge::fit(&p, x.view(), &targets[..5], 3).is_err());
    assert!(Ridge::fit(&p, x.view(), &[0, 1, 2, 0, 1, 3], 3).is_err());
    assert!(Ridge::fit(&p, x.slice(s![..1, ..]), &targets[..1], 3).is_err());
    let huge = Array2::from_shape_fn((4, 1), |(i, _)| if i < 2 { f64::MAX } else { -f64::MAX });
    let e = Ridge::fit(&p, huge.view(), &[0, 1, 0, 1], 2).expect_err("overflow").to_string();
    assert!(e.contains("not finite"), "{e}");
    let (ridge, _) = Ridge::fit(&p, x.view(), &targets, 3).expect("fit");
    assert!(ridge.decision(x.slice(s![.., ..1])).is_err());
}
/// A near-degenerate Gram case (60 objects, 10,000 features: with a small α every leverage is
/// within 1e-7 of 1): the leave-one-out errors must not lose their digits to `1 − H_ii`.
/// scikit-learn 1.9.1's mean squared leave-one-out error per α (`cv_results_` averaged over
/// objects and classes), made by:
///
/// ```python
/// import numpy as np
/// from sklearn.linear_model import RidgeClassifierCV
/// from sklearn.preprocessing import StandardScaler
/// i = np.arange(60)[:, None]; j = np.arange(10000)[None, :]
/// X = np.sin(1.3 * i + 0.7 * j * j) + np.cos(2.1 * i * j + 0.3) + np.where(i % 3 == j % 3, 0.6, 0.0)
/// y = np.array([f"c{k % 3}" for k in range(60)])
/// m = RidgeClassifierCV(alphas=np.logspace(-3, 3, 13), store_cv_results=True)
/// m.fit(StandardScaler().fit_transform(X), y)
/// print(m.alpha_, [float(v) for v in m.cv_results_.mean(axis=(0, 1))])
/// ```
#[test]
fn leave_one_out_errors_keep_their_digits_when_every_leverage_is_near_one() {
    let sklearn = [
        0.030951258725911195,
        0.03095128227879393,
        0.030951356762294165,
        0.030951592300337533,
        0.030952337140537453,
        0.03095469256505932,
        0.030962141400287562,
        0.030985699973231858,
        0.031060231565094184,
        0.0312962485070068,
        0.032045839356375706,
        0.03444760344657596,
        0.04232499064247692,
    ];
    let (x, targets) = data(60, 10_000);
    let (_, choice) =
        Ridge::fit(&params(crate::hyperparams::DEFAULT_ALPHAS), x.view(), &targets, 3)
            .expect("fit");
    for (k, (sse, expected)) in choice.loo_sse.iter().zip(sklearn).enumerate() {
        let mean = sse / 180.0;
        assert!((mean - expected).abs() < 1e-9 * expected, "α #{k}: {mean} vs {expected}");
    }
    assert_eq!(choice.alpha, 0.001);
}
