//! The MLP's errors, and how they become the SDK's [`StageError`].

use dfr_plugin_sdk::StageError;
use dfr_plugin_sdk::arrow::error::ArrowError;

/// Everything that can go wrong in checking parameters, fitting, applying and evaluating.
#[derive(Debug, thiserror::Error)]
pub enum MlpError {
    /// A hyper-parameter is out of its range or unreadable.
    #[error("parameter '{name}': {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// `fit` saw no row whose split is `train`.
    #[error("no rows have split = train to fit the MLP on")]
    NoTrainRows,
    /// The training rows have one class only.
    #[error(
        "every training row has the class '{0}'; the MLP needs at least 2 classes to learn from"
    )]
    SingleClass(String),
    /// The input has only the key columns.
    #[error(
        "the input has no feature columns (a features table is object_id, label, split, then at \
         least one float column)"
    )]
    NoFeatures,
    /// A feature column is not a float column.
    #[error("feature column '{name}' has type {data_type}; the MLP's inputs must be floats")]
    NonFloatFeature {
        /// The column.
        name: String,
        /// Its type.
        data_type: String,
    },
    /// One of the first three columns is not the key column a features table has there.
    #[error("{0}")]
    KeyColumns(String),
    /// A training row has a null label.
    #[error("training object '{0}' has no label")]
    MissingLabel(String),
    /// A class label would collide with a column of the predictions table.
    #[error(
        "the class label '{0}' is also the name of a key column of the predictions table; \
         rename the class"
    )]
    ReservedClass(String),
    /// `apply` before `fit` or `load_state`.
    #[error("the MLP must be fitted (or its state loaded) before apply")]
    NotFitted,
    /// The state bytes are not a usable MLP state.
    #[error("not an MLP state: {0}")]
    BadState(String),
    /// Matrices whose shapes do not fit together (in the algorithm or the metrics).
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// An Arrow operation failed.
    #[error(transparent)]
    Arrow(#[from] ArrowError),
}

impl From<MlpError> for StageError {
    fn from(e: MlpError) -> Self {
        match e {
            MlpError::InvalidParameter { .. } | MlpError::BadState(_) | MlpError::NotFitted => {
                StageError::InvalidArgument(e.to_string())
            }
            MlpError::Arrow(a) => StageError::Arrow(a),
            other => StageError::Input(other.to_string()),
        }
    }
}
