//! The ridge classifier's errors, and how they become the SDK's [`StageError`].

use dfr_plugin_sdk::StageError;

/// Everything that can go wrong in checking parameters, fitting and loading a state.
#[derive(Debug, thiserror::Error)]
pub enum RidgeError {
    /// A hyper-parameter is out of its range or unreadable.
    #[error("parameter '{name}': {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A matrix or target list whose shape does not fit the others.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// The decomposition did not converge, or the training values overflow.
    #[error("the ridge fit failed: {0}")]
    Numerical(String),
    /// `apply` before `fit` or `load_state`.
    #[error("the ridge classifier must be fitted (or its state loaded) before apply")]
    NotFitted,
    /// The state bytes are not a usable ridge state.
    #[error("not a ridge classifier state: {0}")]
    BadState(String),
}

impl From<RidgeError> for StageError {
    fn from(e: RidgeError) -> Self {
        match e {
            RidgeError::InvalidParameter { .. }
            | RidgeError::BadState(_)
            | RidgeError::NotFitted => StageError::InvalidArgument(e.to_string()),
            other => StageError::Input(other.to_string()),
        }
    }
}
