//! The logistic regression's errors, and how they become the SDK's [`StageError`].

use dfr_plugin_sdk::StageError;

/// Everything that can go wrong in checking parameters, fitting and loading a state.
#[derive(Debug, thiserror::Error)]
pub enum LogisticError {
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
    /// The training values overflow, or the optimiser met a non-finite loss.
    #[error("the logistic fit failed: {0}")]
    Numerical(String),
    /// `apply` before `fit` or `load_state`.
    #[error("the logistic regression must be fitted (or its state loaded) before apply")]
    NotFitted,
    /// The state bytes are not a usable logistic regression state.
    #[error("not a logistic regression state: {0}")]
    BadState(String),
}

impl From<LogisticError> for StageError {
    fn from(e: LogisticError) -> Self {
        match e {
            LogisticError::InvalidParameter { .. }
            | LogisticError::BadState(_)
            | LogisticError::NotFitted => StageError::InvalidArgument(e.to_string()),
            other => StageError::Input(other.to_string()),
        }
    }
}
