//! What can go wrong when fitting or applying the 1-NN DTW classifier, and how it reaches the
//! host.

use dfr_plugin_sdk::StageError;
use dfr_plugin_sdk::arrow::error::ArrowError;

/// A knn-dtw error: a bad parameter, an input it cannot read, or a malformed state.
#[derive(Debug, thiserror::Error)]
pub enum KnnDtwError {
    /// A hyperparameter outside its range.
    #[error("parameter '{name}': {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The input is not a features table the classifier reads.
    #[error("{0}")]
    Input(String),
    /// No row has `split = train`.
    #[error("no rows have split = train to fit the 1-NN DTW classifier on")]
    NoTrainRows,
    /// A training row has no label.
    #[error("training object '{0}' has no label")]
    MissingLabel(String),
    /// A class is named like a column of the predictions table.
    #[error("class '{0}' has the name of a key column of the predictions table; rename the class")]
    ReservedClass(String),
    /// The input's columns are not those fitted on.
    #[error("{0}")]
    FeatureMismatch(String),
    /// `apply` before `fit` or `load_state`.
    #[error("the 1-NN DTW classifier must be fitted (or its state loaded) before apply")]
    NotFitted,
    /// Bytes that are not a knn-dtw state.
    #[error("not a knn-dtw state: {0}")]
    InvalidState(String),
    /// An Arrow operation failed.
    #[error(transparent)]
    Arrow(#[from] ArrowError),
}

impl From<KnnDtwError> for StageError {
    fn from(e: KnnDtwError) -> Self {
        match e {
            KnnDtwError::InvalidParameter { .. }
            | KnnDtwError::InvalidState(_)
            | KnnDtwError::NotFitted => StageError::InvalidArgument(e.to_string()),
            KnnDtwError::Arrow(e) => StageError::Arrow(e),
            _ => StageError::Input(e.to_string()),
        }
    }
}
