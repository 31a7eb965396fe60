//! The classifier's hyperparameters, checked once: [`KnnDtwParams`] is what a caller sets,
//! [`KnnDtwValidParams`] what [`KnnDtwParams::check`] returns and the only thing the algorithm
//! accepts.

use crate::errors::KnnDtwError;

/// Checked hyperparameters.
#[derive(Debug, Clone, PartialEq)]
pub struct KnnDtwValidParams {
    windows: Vec<f64>,
}

impl KnnDtwValidParams {
    /// The Sakoe–Chiba windows tried, as shares of the series length, increasing; one window
    /// means no cross-validation.
    pub fn windows(&self) -> &[f64] {
        &self.windows
    }
}

/// Hyperparameters as a caller sets them. Defaults: the window chosen by leave-one-out
/// cross-validation among 0 %, 5 %, …, 20 % of the length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnnDtwParams {
    window: Option<f64>,
    max_window: f64,
    window_step: f64,
}

impl Default for KnnDtwParams {
    fn default() -> Self {
        KnnDtwParams { window: None, max_window: 0.2, window_step: 0.05 }
    }
}

impl KnnDtwParams {
    /// The defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// A fixed window (a share of the length in [0, 1]) instead of cross-validation.
    pub fn window(mut self, window: Option<f64>) -> Self {
        self.window = window;
        self
    }

    /// The largest window of the cross-validation grid, in [0, 1].
    pub fn max_window(mut self, share: f64) -> Self {
        self.max_window = share;
        self
    }

    /// The grid's step, in (0, 1].
    pub fn window_step(mut self, share: f64) -> Self {
        self.window_step = share;
        self
    }

    /// Checks the values and builds the grid `0, step, 2·step, … ≤ max_window`.
    pub fn check(&self) -> Result<KnnDtwValidParams, KnnDtwError> {
        let bad = |name, value: f64, range: &str| {
            Err(KnnDtwError::InvalidParameter {
                name,
                reason: format!("{value} is outside {range}"),
            })
        };
        if let Some(w) = self.window {
            if !(0.0..=1.0).contains(&w) {
                return bad("window", w, "[0, 1]");
            }
            return Ok(KnnDtwValidParams { windows: vec![w] });
        }
        if !(0.0..=1.0).contains(&self.max_window) {
            return bad("max_window", self.max_window, "[0, 1]");
        }
        if !(self.window_step > 0.0 && self.window_step <= 1.0) {
            return bad("window_step", self.window_step, "(0, 1]");
        }
        let steps = (self.max_window / self.window_step + 1e-9).floor() as usize;
        let windows = (0..=steps).map(|k| k as f64 * self.window_step).collect();
        Ok(KnnDtwValidParams { windows })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_grid_is_0_to_20_percent_by_5() {
        let p = KnnDtwParams::new().check().expect("defaults");
        let expect = [0.0, 0.05, 0.1, 0.15, 0.2];
        assert_eq!(p.windows().len(), 5);
        for (a, b) in p.windows().iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        let fixed = KnnDtwParams::new().window(Some(0.1)).check().expect("fixed");
        assert_eq!(fixed.windows(), [0.1]);
        assert!(KnnDtwParams::new().window(Some(1.5)).check().is_err());
        let e = KnnDtwParams::new().window_step(0.0).check().expect_err("bad step");
        assert!(e.to_string().contains("'window_step'"), "{e}");
    }
}
