//! The stock PCA baseline stage (DESIGN.md 2.7): a *features* table in, a *features* table
//! out (`object_id, label, split, pc1 … pck`).
//!
//! `fit` learns the training means, optional scales and principal axes from the rows whose
//! `split` is `train`; `apply` projects every row (all splits), imputing a missing feature
//! with its training mean. The fitted state is JSON, documented in [`state`]; a host reads it
//! with [`parse_state`] to report explained variance and loadings.
//!
//! - [`hyperparams`]: `PcaParams::check()` → `PcaValidParams`, the only parameters the
//!   algorithm accepts;
//! - [`algorithm`]: the fit and projection on plain `faer` matrices;
//! - [`errors`]: what goes wrong;
//! - this module: the Stage glue between Arrow batches and matrices.

pub mod algorithm;
pub mod errors;
pub mod hyperparams;
pub mod state;

use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    Array, ArrayRef, AsArray, Float64Array, RecordBatch, RecordBatchReader,
};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{
    DataType, Field, Float32Type, Float64Type, Schema, SchemaRef,
};
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind, train_rows,
};
use faer::Mat;

pub use crate::algorithm::Pca;
pub use crate::errors::PcaError;
pub use crate::hyperparams::{PcaParams, PcaValidParams, Retain};
pub use crate::state::{PcaState, component_names, parse_state};

/// The key columns every features table starts with.
const KEYS: usize = 3;

/// The PCA stage.
#[derive(Debug)]
pub struct PcaStage {
    params: PcaValidParams,
    fitted: Option<Fitted>,
}

#[derive(Debug, Clone)]
struct Fitted {
    state: PcaState,
    model: Pca,
}

impl PcaStage {
    /// A stage with these parameters.
    pub fn with_params(params: PcaValidParams) -> Self {
        PcaStage { params, fitted: None }
    }

    /// The fitted state, once fitted or loaded.
    pub fn state(&self) -> Option<&PcaState> {
        self.fitted.as_ref().map(|f| &f.state)
    }
}

fn is_float(d: &DataType) -> bool {
    matches!(d, DataType::Float64 | DataType::Float32)
}

/// The feature column names of a features table, or why it is not one PCA can read.
fn feature_names(schema: &Schema) -> Result<Vec<String>, StageError> {
    let fields = schema.fields();
    if let Err(message) = TableKind::Features.check_schema(schema) {
        // The key columns are right when the check passes on them alone: then say what is
        // wrong with the features in PCA's words.
        let keys = Schema::new(
            fields
                .iter()
                .take(KEYS)
                .cloned()
                .chain([Arc::new(Field::new("f", DataType::Float64, true))])
                .collect::<Vec<_>>(),
        );
        if TableKind::Features.check_schema(&keys).is_ok() {
            if fields.len() == KEYS {
                return Err(PcaError::NoFeatures.into());
            }
            if let Some(f) = fields[KEYS..].iter().find(|f| !is_float(f.data_type())) {
                return Err(PcaError::NonFloatColumn {
                    name: f.name().clone(),
                    data_type: f.data_type().to_string(),
                }
                .into());
            }
        }
        return Err(StageError::Input(message));
    }
    Ok(fields[KEYS..].iter().map(|f| f.name().clone()).collect())
}

/// Up to a few names, quoted, then how many more.
fn name_list(names: &[&str]) -> String {
    const SHOWN: usize = 5;
    let mut text =
        names.iter().take(SHOWN).map(|n| format!("'{n}'")).collect::<Vec<_>>().join(", ");
    if names.len() > SHOWN {
        text.push_str(&format!(" and {} more", names.len() - SHOWN));
    }
    text
}

/// Checks that the input's features are the fitted ones, by name and order.
fn check_same_features(fitted: &[String], given: &[String]) -> Result<(), StageError> {
    if fitted == given {
        return Ok(());
    }
    let missing: Vec<&str> =
        fitted.iter().filter(|f| !given.contains(f)).map(String::as_str).collect();
    let extra: Vec<&str> =
        given.iter().filter(|g| !fitted.contains(g)).map(String::as_str).collect();
    let head = format!(
        "the input's feature columns are not those PCA was fitted on ({} fitted, {} in the input)",
        fitted.len(),
        given.len()
    );
    let mut parts = Vec::new();
    if !missing.is_empty() {
        parts.push(format!("missing {}", name_list(&missing)));
    }
    if !extra.is_empty() {
        parts.push(format!("not fitted on {}", name_list(&extra)));
    }
    if parts.is_empty() {
        // Same names, different order or repetitions: name the first position that differs.
        let i = fitted.iter().zip(given).position(|(f, g)| f != g).unwrap_or(fitted.len());
        parts.push(match (fitted.get(i), given.get(i)) {
            (Some(f), Some(g)) => format!(
                "column {} is '{g}' where the fitted order has '{f}' (reorder the columns)",
                KEYS + i + 1
            ),
            (Some(f), None) => format!("the input ends before '{f}'"),
            (None, Some(g)) => format!("the input repeats '{g}' as column {}", KEYS + i + 1),
            (None, None) => "they differ".into(),
        });
    }
    Err(StageError::Input(format!("{head}: {}", parts.join("; "))))
}

/// Writes a float column into `dst` (one slot per row), missing and non-finite values as NaN.
fn fill(dst: &mut [f64], array: &ArrayRef, name: &str) -> Result<(), StageError> {
    debug_assert_eq!(dst.len(), array.len());
    match array.data_type() {
        DataType::Float64 => {
            dst.copy_from_slice(array.as_primitive::<Float64Type>().values());
        }
        DataType::Float32 => {
            let values = array.as_primitive::<Float32Type>().values();
            dst.iter_mut().zip(values.iter()).for_each(|(d, &v)| *d = f64::from(v));
        }
        other => {
            return Err(PcaError::NonFloatColumn {
                name: name.to_string(),
                data_type: other.to_string(),
            }
            .into());
        }
    }
    if let Some(nulls) = array.logical_nulls().filter(|n| n.null_count() > 0) {
        for i in nulls.iter().enumerate().filter(|(_, valid)| !valid).map(|(i, _)| i) {
            dst[i] = f64::NAN;
        }
    }
    Ok(())
}

/// The training rows of a batch (`train_rows` reads Utf8 splits; other text types are cast).
fn training_part(batch: &RecordBatch) -> Result<RecordBatch, StageError> {
    let split = KEYS - 1;
    if batch.num_columns() <= split || batch.column(split).data_type() == &DataType::Utf8 {
        return train_rows(batch);
    }
    let mut columns = batch.columns().to_vec();
    columns[split] = cast(&columns[split], &DataType::Utf8)?;
    let mut fields: Vec<Field> =
        batch.schema().fields().iter().map(|f| f.as_ref().clone()).collect();
    fields[split] = fields[split].clone().with_data_type(DataType::Utf8);
    train_rows(&RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)?)
}

fn output_schema(input: &Schema, k: usize) -> SchemaRef {
    let fields = input.fields().iter().take(KEYS).cloned().chain(
        component_names(k).into_iter().map(|n| Arc::new(Field::new(n, DataType::Float64, false))),
    );
    Arc::new(Schema::new(fields.collect::<Vec<_>>()))
}

impl Stage for PcaStage {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "pca".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Transform,
            description: "principal component analysis fitted on the training rows (centred, \
                          optionally scaled): projects features onto pc1 … pck"
                .into(),
            input: TableKind::Features,
            output: TableKind::Features,
            fitted: true,
            parameters: vec![
                ParamSpec::new(
                    "components",
                    ParamType::Int,
                    json!(0),
                    "k, components to keep, capped at min(training rows − 1, features) \
                     (0: choose by variance)",
                )
                .range(Some(0.0), None),
                ParamSpec::new(
                    "variance",
                    ParamType::Float,
                    json!(0.95),
                    "with components = 0: keep the smallest k whose cumulative explained \
                     variance ratio reaches this share, in (0, 1]",
                )
                .range(Some(0.0), Some(1.0)),
                ParamSpec::new(
                    "scale",
                    ParamType::Bool,
                    json!(false),
                    "divide centred features by their training standard deviation \
                     (a feature without spread is left unscaled)",
                ),
            ],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let components = params.i64("components")?;
        let components =
            usize::try_from(components).map_err(|_| PcaError::InvalidComponents(components))?;
        let params = PcaParams::new()
            .components(components)
            .variance(params.f64("variance")?)
            .scale(params.bool("scale")?)
            .check()?;
        Ok(PcaStage::with_params(params))
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let names = feature_names(&input.schema())?;
        let p = names.len();
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); p];
        let mut rows = 0;
        for batch in input {
            let batch = batch?;
            rows += batch.num_rows();
            if batch.num_columns() != KEYS + p {
                return Err(StageError::Input(format!(
                    "a batch has {} columns, the schema {}",
                    batch.num_columns(),
                    KEYS + p
                )));
            }
            let train = training_part(&batch)?;
            let n = train.num_rows();
            for (j, column) in columns.iter_mut().enumerate() {
                let start = column.len();
                column.resize(start + n, 0.0);
                fill(&mut column[start..], train.column(KEYS + j), &names[j])?;
            }
        }
        let n = columns.first().map_or(0, Vec::len);
        if n == 0 {
            return Err(PcaError::NoTrainRows(rows).into());
        }
        let mut x = Mat::<f64>::zeros(n, p);
        for (j, column) in columns.into_iter().enumerate() {
            x.col_as_slice_mut(j).copy_from_slice(&column);
        }
        let model = Pca::fit(&self.params, x.as_ref())?;
        let bytes = PcaState::new(names, &model)?.to_bytes()?;
        // Apply with the model as the bytes describe it, not the in-memory one: JSON numbers
        // need not parse back to the last bit, and a stage that loads this state must give
        // exactly the output this one gives.
        self.load_state(&bytes)?;
        Ok(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let state = PcaState::from_bytes(state)?;
        let model = state.model()?;
        self.fitted = Some(Fitted { state, model });
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let fitted = self.fitted.as_ref().ok_or_else(|| {
            StageError::InvalidArgument(
                "PCA must be fitted (or its state loaded) before apply".into(),
            )
        })?;
        let input_schema = input.schema();
        let names = feature_names(&input_schema)?;
        check_same_features(fitted.state.feature_names(), &names)?;
        Ok(Box::new(Projection {
            schema: output_schema(&input_schema, fitted.model.n_components()),
            input,
            names,
            model: fitted.model.clone(),
            buffer: Mat::zeros(0, 0),
            failed: false,
        }))
    }
}

/// The output stream: each input batch projected as it arrives.
struct Projection {
    input: BatchReader,
    names: Vec<String>,
    model: Pca,
    schema: SchemaRef,
    /// The batch's features, reused across batches of the same size.
    buffer: Mat<f64>,
    failed: bool,
}

impl Projection {
    fn project(&mut self, batch: &RecordBatch) -> Result<RecordBatch, StageError> {
        let p = self.names.len();
        if batch.num_columns() != KEYS + p {
            return Err(StageError::Input(format!(
                "a batch has {} columns, the schema {}",
                batch.num_columns(),
                KEYS + p
            )));
        }
        let n = batch.num_rows();
        if self.buffer.shape() != (n, p) {
            self.buffer = Mat::zeros(n, p);
        }
        for (j, name) in self.names.iter().enumerate() {
            fill(self.buffer.col_as_slice_mut(j), batch.column(KEYS + j), name)?;
        }
        let scores = self.model.transform_in_place(self.buffer.as_mut())?;
        let columns =
            batch.columns()[..KEYS].iter().cloned().chain((0..scores.ncols()).map(|c| {
                Arc::new(Float64Array::from(scores.col_as_slice(c).to_vec())) as ArrayRef
            }));
        Ok(RecordBatch::try_new(self.schema.clone(), columns.collect())?)
    }
}

impl Iterator for Projection {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let result = match self.input.next()? {
            Ok(batch) => self.project(&batch).map_err(|e| match e {
                StageError::Arrow(e) => e,
                e => ArrowError::ExternalError(Box::new(e)),
            }),
            Err(e) => Err(e),
        };
        self.failed = result.is_err();
        Some(result)
    }
}

impl RecordBatchReader for Projection {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!(PcaStage);

#[cfg(test)]
mod tests;
