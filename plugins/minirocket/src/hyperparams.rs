//! MiniRocket's hyperparameters, checked once: [`MiniRocketParams`] is what a caller sets,
//! [`MiniRocketValidParams`] what [`MiniRocketParams::check`] returns and the only thing the
//! algorithm accepts.

use crate::algorithm::{KERNEL_LENGTH, NUM_KERNELS};
use crate::errors::MiniRocketError;

/// The most features asked for (84 kernels × 119 047 ≈ 10 million per object is already far
/// beyond any use; the bound keeps a typo from allocating terabytes).
pub const MAX_FEATURES: usize = 10_000_000;

/// The longest common length `length` may ask for.
pub const MAX_LENGTH: usize = 1_000_000;

/// Checked hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MiniRocketValidParams {
    num_features: usize,
    max_dilations_per_kernel: usize,
    length: Option<usize>,
    seed: u64,
}

impl MiniRocketValidParams {
    /// Features asked for; the transform makes `84 · ⌊num_features / 84⌋` of them.
    pub fn num_features(&self) -> usize {
        self.num_features
    }

    /// Features per kernel: `⌊num_features / 84⌋`.
    pub fn features_per_kernel(&self) -> usize {
        self.num_features / NUM_KERNELS
    }

    /// The most dilations per kernel (32 in the paper).
    pub fn max_dilations_per_kernel(&self) -> usize {
        self.max_dilations_per_kernel
    }

    /// The common length every object is resampled to; `None`: the longest fitted object's.
    pub fn length(&self) -> Option<usize> {
        self.length
    }

    /// The seed of the channel combinations and of the examples the biases come from.
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

/// Hyperparameters as a caller sets them; defaults as the paper and aeon's
/// `MiniRocketMultivariate`: 10 000 features, at most 32 dilations per kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MiniRocketParams {
    num_features: usize,
    max_dilations_per_kernel: usize,
    length: usize,
    seed: u64,
}

impl Default for MiniRocketParams {
    fn default() -> Self {
        MiniRocketParams { num_features: 10_000, max_dilations_per_kernel: 32, length: 0, seed: 0 }
    }
}

impl MiniRocketParams {
    /// The defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// Features asked for (at least 84; rounded down to a multiple of 84).
    pub fn num_features(mut self, n: usize) -> Self {
        self.num_features = n;
        self
    }

    /// The most dilations per kernel (at least 1).
    pub fn max_dilations_per_kernel(mut self, n: usize) -> Self {
        self.max_dilations_per_kernel = n;
        self
    }

    /// The common length (0: the longest fitted object's; else at least 9).
    pub fn length(mut self, n: usize) -> Self {
        self.length = n;
        self
    }

    /// The seed.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Checks the values.
    pub fn check(&self) -> Result<MiniRocketValidParams, MiniRocketError> {
        let bad = |name, reason: String| Err(MiniRocketError::InvalidParameter { name, reason });
        if !(NUM_KERNELS..=MAX_FEATURES).contains(&self.num_features) {
            return bad(
                "num_features",
                format!(
                    "{} is outside {NUM_KERNELS}..={MAX_FEATURES} (one feature per kernel at \
                     least)",
                    self.num_features
                ),
            );
        }
        if self.max_dilations_per_kernel == 0 {
            return bad("max_dilations_per_kernel", "must be at least 1".into());
        }
        let length = match self.length {
            0 => None,
            n if (KERNEL_LENGTH..=MAX_LENGTH).contains(&n) => Some(n),
            n => {
                return bad(
                    "length",
                    format!(
                        "{n} must be 0 (the longest object) or in {KERNEL_LENGTH}..={MAX_LENGTH}"
                    ),
                );
            }
        };
        Ok(MiniRocketValidParams {
            num_features: self.num_features,
            max_dilations_per_kernel: self.max_dilations_per_kernel,
            length,
            seed: self.seed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_bad_values_are_named() {
        let p = MiniRocketParams::new().check().expect("defaults");
        assert_eq!((p.num_features(), p.features_per_kernel()), (10_000, 119));
        assert_eq!((p.max_dilations_per_kernel(), p.length()), (32, None));
        for (params, name) in [
            (MiniRocketParams::new().num_features(83), "num_features"),
            (MiniRocketParams::new().max_dilations_per_kernel(0), "max_dilations_per_kernel"),
            (MiniRocketParams::new().length(8), "length"),
        ] {
            let e = params.check().expect_err("invalid");
            assert!(e.to_string().contains(&format!("'{name}'")), "{e}");
        }
        assert_eq!(MiniRocketParams::new().length(9).check().expect("9").length(), Some(9));
    }
}
