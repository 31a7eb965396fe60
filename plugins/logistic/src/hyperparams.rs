//! The logistic regression's hyper-parameters, in the manner of linfa: a [`LogisticParams`]
//! builder whose [`check`](LogisticParams::check) returns the validated
//! [`LogisticValidParams`] the algorithm runs with. Defaults are scikit-learn's
//! `LogisticRegression`: C = 1, at most 100 L-BFGS iterations, tolerance 1e-4.

use crate::errors::LogisticError;

/// The most iterations a fit may run: far beyond any real fit, low enough that a typo is
/// caught before it runs for hours.
pub const MAX_ITER: usize = 1_000_000;

/// The hyper-parameters as a user sets them; [`check`](Self::check) validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct LogisticParams {
    c: f64,
    max_iter: usize,
    tol: f64,
}

impl Default for LogisticParams {
    fn default() -> Self {
        LogisticParams { c: 1.0, max_iter: 100, tol: 1e-4 }
    }
}

impl LogisticParams {
    /// scikit-learn's defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// The inverse penalty C (> 0): the loss is `C · Σ_i log-loss_i + ½‖W‖²`.
    pub fn c(mut self, c: f64) -> Self {
        self.c = c;
        self
    }

    /// The most L-BFGS iterations (1 to [`MAX_ITER`]).
    pub fn max_iter(mut self, max_iter: usize) -> Self {
        self.max_iter = max_iter;
        self
    }

    /// The fit stops once every component of the gradient of the mean loss is within ±tol
    /// (> 0; scipy's `gtol`, as scikit-learn passes it).
    pub fn tol(mut self, tol: f64) -> Self {
        self.tol = tol;
        self
    }

    /// Validates the parameters.
    pub fn check(&self) -> Result<LogisticValidParams, LogisticError> {
        let bad =
            |name: &'static str, reason: String| LogisticError::InvalidParameter { name, reason };
        if !(self.c.is_finite() && self.c > 0.0) {
            return Err(bad("C", format!("{} must be finite and above 0", self.c)));
        }
        if !(1..=MAX_ITER).contains(&self.max_iter) {
            return Err(bad("max_iter", format!("{} must be from 1 to {MAX_ITER}", self.max_iter)));
        }
        if !(self.tol.is_finite() && self.tol > 0.0) {
            return Err(bad("tol", format!("{} must be finite and above 0", self.tol)));
        }
        Ok(LogisticValidParams { c: self.c, max_iter: self.max_iter, tol: self.tol })
    }
}

/// Checked hyper-parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct LogisticValidParams {
    c: f64,
    max_iter: usize,
    tol: f64,
}

impl LogisticValidParams {
    /// The inverse penalty.
    pub fn c(&self) -> f64 {
        self.c
    }

    /// The most iterations.
    pub fn max_iter(&self) -> usize {
        self.max_iter
    }

    /// The gradient tolerance.
    pub fn tol(&self) -> f64 {
        self.tol
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_values_are_refused_naming_the_parameter() {
        assert!(LogisticParams::new().check().is_ok());
        let e = |p: LogisticParams| p.check().expect_err("invalid").to_string();
        assert!(e(LogisticParams::new().c(0.0)).contains("'C'"));
        assert!(e(LogisticParams::new().c(f64::INFINITY)).contains("'C'"));
        assert!(e(LogisticParams::new().max_iter(0)).contains("max_iter"));
        assert!(e(LogisticParams::new().max_iter(MAX_ITER + 1)).contains("max_iter"));
        assert!(e(LogisticParams::new().tol(0.0)).contains("tol"));
    }
}
