//! The trait a plugin author implements: a plain Rust stage, exported through the C ABI by
//! [`export_plugin!`](crate::export_plugin).

use arrow::array::{AsArray, BooleanArray, RecordBatch, RecordBatchReader};
use arrow::compute::filter_record_batch;
use arrow::error::ArrowError;
use serde_json::{Map, Value};

use crate::metadata::PluginMetadata;

/// A stream of record batches, as a stage reads and writes them.
pub type BatchReader = Box<dyn RecordBatchReader + Send>;

/// An error a stage reports; the host shows it with the plugin's name.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The parameters or the fitted state are unusable.
    #[error("{0}")]
    InvalidArgument(String),
    /// The input is not what the stage can work on.
    #[error("{0}")]
    Input(String),
    /// An Arrow operation failed.
    #[error(transparent)]
    Arrow(#[from] ArrowError),
}

/// The resolved parameters a stage is created with (checked against its schema, with defaults).
#[derive(Debug, Clone, Default)]
pub struct Params {
    values: Map<String, Value>,
}

impl Params {
    /// Parameters from a JSON object.
    pub fn new(values: Map<String, Value>) -> Self {
        Params { values }
    }

    /// All of them.
    pub fn values(&self) -> &Map<String, Value> {
        &self.values
    }

    /// The value of `name` read by `read`, or an error saying whether it is missing or of
    /// another type than `what`.
    fn get<'a, T>(
        &'a self,
        name: &str,
        what: &str,
        read: impl Fn(&'a Value) -> Option<T>,
    ) -> Result<T, StageError> {
        match self.values.get(name) {
            None => Err(StageError::InvalidArgument(format!("parameter '{name}' is missing"))),
            Some(v) => read(v).ok_or_else(|| {
                StageError::InvalidArgument(format!("parameter '{name}' must be {what}, got {v}"))
            }),
        }
    }

    /// A number.
    pub fn f64(&self, name: &str) -> Result<f64, StageError> {
        self.get(name, "a number", Value::as_f64)
    }

    /// A whole number.
    pub fn i64(&self, name: &str) -> Result<i64, StageError> {
        self.get(name, "a whole number", Value::as_i64)
    }

    /// A flag.
    pub fn bool(&self, name: &str) -> Result<bool, StageError> {
        self.get(name, "true or false", Value::as_bool)
    }

    /// A text.
    pub fn str(&self, name: &str) -> Result<&str, StageError> {
        self.get(name, "a text", Value::as_str)
    }

    /// A list of texts, if given.
    pub fn list(&self, name: &str) -> Option<Vec<String>> {
        self.values
            .get(name)
            .and_then(Value::as_array)
            .map(|a| a.iter().filter_map(Value::as_str).map(str::to_string).collect())
    }
}

/// A pipeline stage.
///
/// `fit` sees the whole input and learns from the rows whose `split` is `train` (see
/// [`train_rows`]); `apply` transforms every row. A stateless stage keeps the default `fit` and
/// `load_state`. Return errors rather than panicking; a panic is caught at the boundary, turned
/// into an error, and poisons the plugin.
pub trait Stage: Send + Sized + 'static {
    /// What the stage is, its table kinds and parameters.
    fn metadata() -> PluginMetadata;

    /// Creates the stage from resolved parameters.
    fn new(params: Params) -> Result<Self, StageError>;

    /// Learns from the training rows of `input`; returns the state to save.
    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        drop(input);
        Ok(Vec::new())
    }

    /// Restores state that `fit` returned.
    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let _ = state;
        Ok(())
    }

    /// Transforms `input` into the stage's output kind.
    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError>;
}

/// The rows of `batch` whose `split` column is `train`.
pub fn train_rows(batch: &RecordBatch) -> Result<RecordBatch, StageError> {
    let split = batch
        .column_by_name("split")
        .ok_or_else(|| StageError::Input("the table has no 'split' column".into()))?;
    // Any text type the table kinds accept (Utf8, LargeUtf8, Utf8View) reads the same.
    let split = arrow::compute::cast(split, &arrow::datatypes::DataType::Utf8)
        .map_err(|_| StageError::Input("the 'split' column is not text".into()))?;
    let split = split.as_string::<i32>();
    let mask: BooleanArray = split.iter().map(|s| Some(s == Some("train"))).collect();
    Ok(filter_record_batch(batch, &mask)?)
}
