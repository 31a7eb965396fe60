//! The ridge classifier's hyper-parameters, in the manner of linfa: a [`RidgeParams`] builder
//! whose [`check`](RidgeParams::check) returns the validated [`RidgeValidParams`] the algorithm
//! runs with.
//!
//! Defaults follow scikit-learn's `RidgeClassifierCV` as a study would set it: the penalty α
//! chosen from 13 values log-spaced over 10⁻³ … 10³ (`np.logspace(-3, 3, 13)`); scikit-learn's
//! own default grid is (0.1, 1, 10).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::errors::RidgeError;

/// The default grid, in the syntax of the `alphas` parameter.
pub const DEFAULT_ALPHAS: &str = "logspace(-3, 3, 13)";

/// The most penalties a grid may hold: each costs one pass over `n × min(n, p)` values.
pub const MAX_ALPHAS: usize = 1000;

/// What the score columns of the predictions hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scores {
    /// (d + 1) / 2 for each class's decision value d: the ridge fit of the class's 0/1
    /// indicator (the one-hot target the study's MSE and boundary accuracy compare with).
    Indicator,
    /// The raw decision value d, a fit of the ±1 target (scikit-learn's `decision_function`).
    Decision,
}

impl Scores {
    /// Every choice, by name.
    pub const NAMES: [&'static str; 2] = ["indicator", "decision"];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Scores::Indicator => "indicator",
            Scores::Decision => "decision",
        }
    }

    /// The score of a decision value.
    #[inline]
    pub fn of(self, decision: f64) -> f64 {
        match self {
            Scores::Indicator => (decision + 1.0) / 2.0,
            Scores::Decision => decision,
        }
    }
}

impl fmt::Display for Scores {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scores {
    type Err = RidgeError;

    fn from_str(s: &str) -> Result<Self, RidgeError> {
        match s {
            "indicator" => Ok(Scores::Indicator),
            "decision" => Ok(Scores::Decision),
            other => Err(RidgeError::InvalidParameter {
                name: "scores",
                reason: format!("'{other}' is not one of {}", Scores::NAMES.join(", ")),
            }),
        }
    }
}

/// Reads the `alphas` parameter: comma-separated penalties (`"0.1, 1, 10"`) or
/// `logspace(a, b, k)`, the k values 10^a … 10^b log-spaced as numpy's `logspace` (k ≥ 2, or
/// k = 1 for 10^a alone). Every penalty must be finite and above 0; at most [`MAX_ALPHAS`].
pub fn parse_alphas(text: &str) -> Result<Vec<f64>, RidgeError> {
    let bad = |reason: String| RidgeError::InvalidParameter { name: "alphas", reason };
    let t = text.trim();
    let alphas: Vec<f64> =
        if let Some(inner) = t.strip_prefix("logspace(").and_then(|r| r.strip_suffix(')')) {
            let parts: Vec<&str> = inner.split(',').map(str::trim).collect();
            let [a, b, k] = parts.as_slice() else {
                return Err(bad(format!("'{t}': logspace takes (start, stop, count)")));
            };
            let number = |s: &str| {
                s.parse::<f64>().ok().filter(|x| x.is_finite() && x.abs() <= 300.0).ok_or_else(
                    || bad(format!("'{s}' in '{t}' is not an exponent from −300 to 300")),
                )
            };
            let (a, b) = (number(a)?, number(b)?);
            let k: usize =
                k.parse().ok().filter(|k| (1..=MAX_ALPHAS).contains(k)).ok_or_else(|| {
                    bad(format!("'{k}' in '{t}' is not a count from 1 to {MAX_ALPHAS}"))
                })?;
            if k == 1 {
                vec![10f64.powf(a)]
            } else {
                (0..k).map(|i| 10f64.powf(a + (b - a) * i as f64 / (k - 1) as f64)).collect()
            }
        } else {
            t.split(',')
                .map(|s| {
                    let s = s.trim();
                    s.parse::<f64>().map_err(|_| {
                        bad(format!(
                            "'{s}' is not a number; give comma-separated penalties such as \
                         \"0.1, 1, 10\" or logspace(-3, 3, 13)"
                        ))
                    })
                })
                .collect::<Result<_, _>>()?
        };
    if alphas.len() > MAX_ALPHAS {
        return Err(bad(format!("{} penalties, more than {MAX_ALPHAS}", alphas.len())));
    }
    if let Some(a) = alphas.iter().find(|a| !(a.is_finite() && **a > 0.0)) {
        return Err(bad(format!("the penalty {a} must be finite and above 0")));
    }
    Ok(alphas)
}

/// The hyper-parameters as a user sets them; [`check`](Self::check) validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct RidgeParams {
    alphas: String,
    scores: Scores,
}

impl Default for RidgeParams {
    fn default() -> Self {
        RidgeParams { alphas: DEFAULT_ALPHAS.into(), scores: Scores::Indicator }
    }
}

impl RidgeParams {
    /// The defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// The grid of penalties, in the syntax of [`parse_alphas`].
    pub fn alphas(mut self, alphas: &str) -> Self {
        self.alphas = alphas.to_string();
        self
    }

    /// What the score columns hold.
    pub fn scores(mut self, scores: Scores) -> Self {
        self.scores = scores;
        self
    }

    /// Validates the parameters.
    pub fn check(&self) -> Result<RidgeValidParams, RidgeError> {
        Ok(RidgeValidParams { alphas: parse_alphas(&self.alphas)?, scores: self.scores })
    }
}

/// Checked hyper-parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct RidgeValidParams {
    alphas: Vec<f64>,
    scores: Scores,
}

impl RidgeValidParams {
    /// The penalties to choose from (at least one, each finite and above 0).
    pub fn alphas(&self) -> &[f64] {
        &self.alphas
    }

    /// What the score columns hold.
    pub fn scores(&self) -> Scores {
        self.scores
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_grid_is_numpys_logspace() {
        let a = parse_alphas(DEFAULT_ALPHAS).expect("default");
        // np.logspace(-3, 3, 13)
        assert_eq!(a.len(), 13);
        for (i, x) in a.iter().enumerate() {
            let expected = 10f64.powf(-3.0 + 0.5 * i as f64);
            assert!((x - expected).abs() <= 1e-15 * expected, "{i}: {x}");
        }
        assert_eq!(a[6], 1.0);
        assert_eq!(parse_alphas(" 0.1, 1,10 ").expect("list"), vec![0.1, 1.0, 10.0]);
        assert_eq!(parse_alphas("logspace(2, 2, 1)").expect("one"), vec![100.0]);
    }

    #[test]
    fn bad_grids_are_refused_naming_the_parameter() {
        for bad in
            ["", "0", "-1", "1,x", "inf", "logspace(1,2)", "logspace(1,2,0)", "logspace(a,2,3)"]
        {
            let e = parse_alphas(bad).expect_err(bad).to_string();
            assert!(e.contains("alphas"), "{bad}: {e}");
        }
        assert!("raw".parse::<Scores>().is_err());
        assert_eq!(Scores::Indicator.of(1.0), 1.0);
        assert_eq!(Scores::Indicator.of(-1.0), 0.0);
    }
}
