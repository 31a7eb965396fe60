//! What can go wrong when fitting or applying PCA.

use dfr_plugin_sdk::StageError;

/// A PCA error: an invalid hyperparameter, unusable training data, a malformed state, or a
/// failure of the linear algebra.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PcaError {
    /// `variance` is not in (0, 1].
    #[error("parameter 'variance' must be in (0, 1], got {0}")]
    InvalidVariance(f64),
    /// `components` cannot be represented (a negative number from a caller that skipped the
    /// parameter schema).
    #[error("parameter 'components' must be 0 (choose by variance) or a positive count, got {0}")]
    InvalidComponents(i64),
    /// No row of the input has `split = train`.
    #[error(
        "no rows have split = train to fit PCA on (the input has {0} rows; PCA fits on the \
         training rows only)"
    )]
    NoTrainRows(usize),
    /// Fewer than two training rows: no variance can be estimated.
    #[error("PCA needs at least 2 training rows to estimate a variance, got {0}")]
    TooFewSamples(usize),
    /// The table has no feature columns.
    #[error("PCA needs at least one feature column, the input has none")]
    NoFeatures,
    /// A feature column is not a float column.
    #[error("feature column '{name}' has type {data_type}; PCA needs float feature columns")]
    NonFloatColumn {
        /// The column's name.
        name: String,
        /// Its Arrow type, as text.
        data_type: String,
    },
    /// A matrix has a different number of columns than the model was fitted on.
    #[error("the model was fitted on {expected} features, the matrix has {got}")]
    FeatureCountMismatch {
        /// Features the model was fitted on.
        expected: usize,
        /// Columns of the matrix given.
        got: usize,
    },
    /// The training values overflow (a mean, variance or loading is not finite).
    #[error("the training features are too large to compute with: {0} is not finite")]
    NonFinite(&'static str),
    /// The SVD or eigendecomposition did not converge.
    #[error("the {0} did not converge")]
    NoConvergence(&'static str),
    /// Bytes that are not a PCA state, or a state whose parts do not fit together.
    #[error("not a PCA state: {0}")]
    InvalidState(String),
}

/// A result with a [`PcaError`].
pub type Result<T, E = PcaError> = std::result::Result<T, E>;

impl From<PcaError> for StageError {
    fn from(e: PcaError) -> Self {
        match e {
            PcaError::InvalidVariance(_)
            | PcaError::InvalidComponents(_)
            | PcaError::InvalidState(_) => StageError::InvalidArgument(e.to_string()),
            _ => StageError::Input(e.to_string()),
        }
    }
}
