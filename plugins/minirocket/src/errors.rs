//! What can go wrong when fitting or applying MiniRocket, and how it reaches the host.

use dfr_plugin_sdk::StageError;
use dfr_plugin_sdk::arrow::error::ArrowError;

/// A MiniRocket error: a bad parameter, an input it cannot read, or a malformed state.
#[derive(Debug, thiserror::Error)]
pub enum MiniRocketError {
    /// A hyperparameter outside its range.
    #[error("parameter '{name}': {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The input is not a panel MiniRocket can read.
    #[error("{0}")]
    Input(String),
    /// A sensor column holds text (a discrete sensor).
    #[error(
        "sensor '{0}' is discrete (text); MiniRocket convolves numbers: put the normaliser \
         (which encodes discrete sensors) before minirocket"
    )]
    DiscreteSensor(String),
    /// No object has `split = train`.
    #[error(
        "no rows have split = train to fit MiniRocket on (the input has {0} objects; its \
         biases are fitted on the training objects only)"
    )]
    NoTrainObjects(usize),
    /// The common length is below the kernel length.
    #[error(
        "MiniRocket needs series of at least 9 readings (its kernels have length 9); the longest \
         object has {0}: set the parameter 'length' to 9 or more to resample the objects up"
    )]
    TooShort(usize),
    /// An object or channel set differs from what was fitted.
    #[error("{0}")]
    Mismatch(String),
    /// Bytes that are not a MiniRocket state, or parts that do not fit together.
    #[error("not a MiniRocket state: {0}")]
    InvalidState(String),
    /// An Arrow operation failed.
    #[error(transparent)]
    Arrow(#[from] ArrowError),
}

impl From<MiniRocketError> for StageError {
    fn from(e: MiniRocketError) -> Self {
        match e {
            MiniRocketError::InvalidParameter { .. } | MiniRocketError::InvalidState(_) => {
                StageError::InvalidArgument(e.to_string())
            }
            MiniRocketError::Arrow(e) => StageError::Arrow(e),
            _ => StageError::Input(e.to_string()),
        }
    }
}
