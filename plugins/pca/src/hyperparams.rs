//! PCA hyperparameters, checked once: [`PcaParams`] is what a caller sets, [`PcaValidParams`]
//! what [`PcaParams::check`] returns and the only thing the algorithm accepts, so the algorithm
//! never sees an invalid value (the linfa pattern).

use crate::errors::{PcaError, Result};

/// How many principal components to keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Retain {
    /// Exactly this many (at least 1), capped at `min(n_train − 1, p)`.
    Components(usize),
    /// The smallest number whose cumulative explained-variance ratio reaches this share,
    /// in (0, 1].
    Variance(f64),
}

/// Checked hyperparameters, made by [`PcaParams::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcaValidParams {
    retain: Retain,
    scale: bool,
}

impl PcaValidParams {
    /// How many components are kept.
    pub fn retain(&self) -> Retain {
        self.retain
    }

    /// Whether centred columns are divided by their training standard deviation.
    pub fn scale(&self) -> bool {
        self.scale
    }
}

/// PCA hyperparameters as set by a caller; defaults: `components = 0` (choose by variance),
/// `variance = 0.95`, `scale = false`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcaParams {
    components: usize,
    variance: f64,
    scale: bool,
}

impl Default for PcaParams {
    fn default() -> Self {
        PcaParams { components: 0, variance: 0.95, scale: false }
    }
}

impl PcaParams {
    /// The defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// Keep this many components; 0 chooses by [`variance`](Self::variance).
    pub fn components(mut self, components: usize) -> Self {
        self.components = components;
        self
    }

    /// With `components = 0`: keep the smallest k whose cumulative explained-variance ratio is
    /// at least this share, in (0, 1].
    pub fn variance(mut self, variance: f64) -> Self {
        self.variance = variance;
        self
    }

    /// Divide each centred column by its training standard deviation (`n − 1` denominator, so
    /// PCA works on the correlation matrix); a column with zero spread is left unscaled.
    pub fn scale(mut self, scale: bool) -> Self {
        self.scale = scale;
        self
    }

    /// Checks the values, returning the parameters the algorithm takes.
    ///
    /// `variance` must be in (0, 1] even when `components` is set, so a typo is caught
    /// whichever mode is in use.
    pub fn check(&self) -> Result<PcaValidParams> {
        if !(self.variance > 0.0 && self.variance <= 1.0) {
            return Err(PcaError::InvalidVariance(self.variance));
        }
        let retain = match self.components {
            0 => Retain::Variance(self.variance),
            k => Retain::Components(k),
        };
        Ok(PcaValidParams { retain, scale: self.scale })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_choose_by_variance() {
        let p = PcaParams::new().check().expect("defaults are valid");
        assert_eq!(p.retain(), Retain::Variance(0.95));
        assert!(!p.scale());
        let p = PcaParams::new().components(3).scale(true).check().expect("valid");
        assert_eq!(p.retain(), Retain::Components(3));
        assert!(p.scale());
        let p = PcaParams::new().variance(1.0).check().expect("1 is allowed");
        assert_eq!(p.retain(), Retain::Variance(1.0));
    }

    #[test]
    fn variance_outside_zero_one_is_refused() {
        for v in [0.0, -0.1, 1.000001, f64::NAN, f64::INFINITY] {
            let e = PcaParams::new().variance(v).check().expect_err("invalid");
            assert!(matches!(e, PcaError::InvalidVariance(_)), "{v}: {e}");
            assert!(e.to_string().contains("(0, 1]"), "{e}");
        }
    }
}
