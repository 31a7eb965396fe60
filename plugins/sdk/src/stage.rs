//! The trait a plugin author implements: a plain Rust stage, exported through the C ABI by
//! [`export_plugin!`](crate::export_plugin).

use arrow::array::{AsArray, BooleanArray, RecordBatch, RecordBatchReader};
use arrow::compute::filter_record_batch;
use arrow::error::ArrowError;
use serde_json::{Map, Value};

use crate::metadata::{ParamSpec, PluginMetadata};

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

/// A stage's stream error as the Arrow error a stream returns: an Arrow error as it is, a
/// stage's own error wrapped (the host shows its message).
impl From<StageError> for ArrowError {
    fn from(e: StageError) -> Self {
        match e {
            StageError::Arrow(e) => e,
            other => ArrowError::ExternalError(Box::new(other)),
        }
    }
}

/// Parameters read into a typed struct: a plugin declares each parameter once, in
/// [`specs`](FromParams::specs) (name, type, default, range, description: the schema its
/// metadata publishes and the host checks), and reads the checked, defaulted values typed in
/// [`from_params`](FromParams::from_params), with no check or default of its own.
///
/// ```ignore
/// struct Knobs { lag: usize }
/// impl FromParams for Knobs {
///     fn specs() -> Vec<ParamSpec> {
///         vec![ParamSpec::new("lag", ParamType::Int, json!(1), "readings apart").range(Some(1.0), None)]
///     }
///     fn from_params(p: &Params) -> Result<Self, StageError> {
///         Ok(Knobs { lag: p.usize("lag")? })
///     }
/// }
/// ```
pub trait FromParams: Sized {
    /// The parameters' schema, each parameter once.
    fn specs() -> Vec<ParamSpec>;

    /// The typed parameters from resolved ones (checked against [`specs`](Self::specs), with
    /// the defaults filled in).
    fn from_params(params: &Params) -> Result<Self, StageError>;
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

    /// `given` resolved as the host resolves them for stage `S`: checked against its schema,
    /// defaults filled in (an unknown name, a wrong type, a value out of range is an
    /// `InvalidArgument`). For callers that create a stage directly, as unit tests do.
    pub fn of<S: Stage>(given: Value) -> Result<Params, StageError> {
        let given = match given {
            Value::Object(map) => map,
            Value::Null => Map::new(),
            other => {
                return Err(StageError::InvalidArgument(format!(
                    "parameters must be a JSON object, got {other}"
                )));
            }
        };
        let values = S::metadata().resolve_params(&given).map_err(StageError::InvalidArgument)?;
        Ok(Params { values })
    }

    /// The parameters read into `T` (see [`FromParams`]).
    pub fn read<T: FromParams>(&self) -> Result<T, StageError> {
        T::from_params(self)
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

    /// A whole number that is not negative (an `int` parameter with `min` 0 or more).
    pub fn usize(&self, name: &str) -> Result<usize, StageError> {
        self.get(name, "a whole number ≥ 0", |v| v.as_u64().and_then(|n| usize::try_from(n).ok()))
    }

    /// A text parsed by `FromStr` (a `string` parameter with `choices`, read as an enum).
    pub fn parse<T>(&self, name: &str) -> Result<T, StageError>
    where
        T: std::str::FromStr,
        T::Err: std::fmt::Display,
    {
        let text = self.str(name)?;
        text.parse().map_err(|e| StageError::InvalidArgument(format!("parameter '{name}': {e}")))
    }

    /// A `pairs` list parsed by [`parse_pairs`](crate::pairs::parse_pairs), if given.
    pub fn pairs(&self, name: &str) -> Result<Option<Vec<(String, String)>>, StageError> {
        self.list(name).map(|list| crate::pairs::parse_pairs(name, &list)).transpose()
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

    /// What the values of this miner's trends are called (the metadata JSON's `value_column`,
    /// the label of counts, tables and plots); `None`, the default, means `dfr`. Letters,
    /// digits, `_` or `-`.
    fn value_column() -> Option<&'static str> {
        None
    }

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
