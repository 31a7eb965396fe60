//! Tables crossing to Python as Arrow, through the Arrow PyCapsule interface: a [`Table`]
//! exports its record batches with `__arrow_c_stream__` (so `pyarrow.table(t)`,
//! `polars.DataFrame(t)` and anything else that reads the interface take it without copying),
//! and [`read_stream`] takes any object that exports one (a pyarrow table, a polars DataFrame,
//! a pandas DataFrame through pyarrow). Rows the library returns as JSON (the catalog's
//! listings, class-level trends, a study's results) become columns by [`from_json_rows`],
//! with the same values the CLI's `--json` prints.

use std::ffi::CStr;
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, BooleanBuilder, Float64Builder, Int64Builder, ListBuilder, RecordBatch,
    RecordBatchIterator, RecordBatchReader, StringBuilder,
};
use arrow::compute::cast;
use arrow::datatypes::{DataType, Field, Float64Type, Schema, SchemaRef};
use arrow::ffi_stream::{FFI_ArrowArrayStream, RecordBatchStreamReader};
use numpy::ndarray::Array2;
use numpy::{PyArray2, ToPyArray};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyCapsule, PyCapsuleMethods};
use serde_json::Value;

/// The capsule name the Arrow PyCapsule interface gives a stream.
const STREAM_CAPSULE: &CStr = c"arrow_array_stream";

/// An Arrow table held by the library: record batches that Python reads through
/// `__arrow_c_stream__` without copying.
#[pyclass(module = "dfr._native", frozen)]
#[derive(Debug)]
pub struct Table {
    schema: SchemaRef,
    batches: Vec<RecordBatch>,
}

impl Table {
    /// Reads a whole stream into a table.
    pub fn read(
        reader: Box<dyn RecordBatchReader + Send>,
    ) -> Result<Table, arrow::error::ArrowError> {
        let schema = reader.schema();
        let batches = reader.collect::<Result<Vec<_>, _>>()?;
        Ok(Table { schema, batches })
    }

    /// The batches, as a stream.
    pub fn stream(&self) -> Box<dyn RecordBatchReader + Send> {
        Box::new(RecordBatchIterator::new(
            self.batches.clone().into_iter().map(Ok),
            self.schema.clone(),
        ))
    }
}

#[pymethods]
impl Table {
    /// Exports the table as an Arrow C stream (the Arrow PyCapsule interface). A requested
    /// schema is not honoured: the table is given as it is.
    #[pyo3(signature = (requested_schema=None))]
    fn __arrow_c_stream__<'py>(
        &self,
        py: Python<'py>,
        requested_schema: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyCapsule>> {
        let _ = requested_schema;
        let stream = FFI_ArrowArrayStream::new(self.stream());
        PyCapsule::new_with_value(py, stream, STREAM_CAPSULE)
    }

    /// The number of rows.
    #[getter]
    fn num_rows(&self) -> usize {
        self.batches.iter().map(RecordBatch::num_rows).sum()
    }

    /// The column names, in order.
    #[getter]
    fn column_names(&self) -> Vec<String> {
        self.schema.fields().iter().map(|f| f.name().clone()).collect()
    }

    fn __len__(&self) -> usize {
        self.num_rows()
    }

    fn __repr__(&self) -> String {
        let columns: Vec<String> = self
            .schema
            .fields()
            .iter()
            .map(|f| format!("{}: {}", f.name(), f.data_type()))
            .collect();
        format!("dfr.Table({} rows; {})", self.num_rows(), columns.join(", "))
    }

    /// One column (text, integers or floats) as a list, `None` where missing.
    fn column<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Vec<Bound<'py, PyAny>>> {
        column_values(py, self, name)
    }

    /// The columns from `skip` on as one float64 matrix (rows × columns; a missing value is
    /// NaN): a feature matrix without its `object_id` and `label` columns, for scikit-learn.
    #[pyo3(signature = (skip=2))]
    fn to_numpy<'py>(&self, py: Python<'py>, skip: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let columns = self.schema.fields().len().saturating_sub(skip);
        let mut matrix = Array2::<f64>::from_elem((self.num_rows(), columns), f64::NAN);
        let mut row0 = 0;
        for batch in &self.batches {
            for c in 0..columns {
                let field = self.schema.field(c + skip);
                let column = cast(batch.column(c + skip), &DataType::Float64).map_err(|e| {
                    PyTypeError::new_err(format!("column '{}' is not numeric: {e}", field.name()))
                })?;
                let values =
                    column.as_any().downcast_ref::<arrow::array::PrimitiveArray<Float64Type>>();
                let Some(values) = values else {
                    return Err(PyTypeError::new_err(format!(
                        "column '{}' is not numeric",
                        field.name()
                    )));
                };
                for r in 0..values.len() {
                    if values.is_valid(r) {
                        matrix[[row0 + r, c]] = values.value(r);
                    }
                }
            }
            row0 += batch.num_rows();
        }
        Ok(matrix.to_pyarray(py))
    }
}

/// One column's values as Python objects (text, integers or floats; `None` where missing).
fn column_values<'py>(
    py: Python<'py>,
    table: &Table,
    name: &str,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    use arrow::array::AsArray;
    use arrow::datatypes::Int64Type;

    let Some(index) = table.schema.fields().iter().position(|f| f.name() == name) else {
        return Err(pyo3::exceptions::PyKeyError::new_err(format!(
            "no column '{name}' (columns: {})",
            table.column_names().join(", ")
        )));
    };
    let data_type = table.schema.field(index).data_type().clone();
    let target = match &data_type {
        DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View | DataType::Dictionary(..) => {
            DataType::Utf8
        }
        t if t.is_integer() => DataType::Int64,
        t if t.is_floating() => DataType::Float64,
        other => {
            return Err(PyTypeError::new_err(format!(
                "column '{name}' is {other}: read it with pyarrow or polars"
            )));
        }
    };
    let mut out = Vec::with_capacity(table.num_rows());
    for batch in &table.batches {
        let column =
            cast(batch.column(index), &target).map_err(|e| PyTypeError::new_err(e.to_string()))?;
        for r in 0..column.len() {
            let value = if column.is_null(r) {
                py.None().into_bound(py)
            } else {
                match target {
                    DataType::Utf8 => {
                        column.as_string::<i32>().value(r).into_pyobject(py)?.into_any()
                    }
                    DataType::Int64 => {
                        column.as_primitive::<Int64Type>().value(r).into_pyobject(py)?.into_any()
                    }
                    _ => {
                        column.as_primitive::<Float64Type>().value(r).into_pyobject(py)?.into_any()
                    }
                }
            };
            out.push(value);
        }
    }
    Ok(out)
}

/// Reads any object that exports an Arrow C stream (`__arrow_c_stream__`): a pyarrow table, a
/// polars DataFrame, a [`Table`]. A pandas DataFrame is converted with pyarrow first (when
/// pyarrow is installed).
pub fn read_stream(obj: &Bound<'_, PyAny>) -> PyResult<Box<dyn RecordBatchReader + Send>> {
    let py = obj.py();
    let exporter = if obj.hasattr("__arrow_c_stream__")? {
        obj.clone()
    } else if is_pandas(obj)? {
        let pyarrow = py.import("pyarrow").map_err(|_| {
            PyTypeError::new_err("importing a pandas DataFrame needs pyarrow (pip install pyarrow)")
        })?;
        pyarrow.getattr("Table")?.call_method1("from_pandas", (obj,))?
    } else {
        return Err(PyTypeError::new_err(format!(
            "expected a table exporting the Arrow PyCapsule interface (__arrow_c_stream__: a \
             pyarrow Table, a polars or pandas DataFrame), got {}",
            obj.get_type().name()?
        )));
    };
    let capsule = exporter.call_method0("__arrow_c_stream__")?;
    let capsule = capsule
        .cast_into::<PyCapsule>()
        .map_err(|_| PyTypeError::new_err("__arrow_c_stream__ did not return a PyCapsule"))?;
    let pointer = capsule.pointer_checked(Some(STREAM_CAPSULE))?;
    // SAFETY: the capsule is named `arrow_array_stream`, so by the Arrow PyCapsule interface it
    // holds a valid `ArrowArrayStream`; `from_raw` moves the stream out and leaves a released
    // one behind, which the capsule's destructor then ignores.
    let reader = unsafe { RecordBatchStreamReader::from_raw(pointer.as_ptr().cast()) }
        .map_err(|e| PyValueError::new_err(format!("cannot read the Arrow stream: {e}")))?;
    Ok(Box::new(reader))
}

fn is_pandas(obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    let module: String = obj.get_type().getattr("__module__")?.extract()?;
    Ok(module.starts_with("pandas"))
}

/// The type a column of JSON values takes: the narrowest that holds every value.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Null,
    Bool,
    Int,
    Float,
    Text,
    Floats,
    Json,
}

fn kind_of(value: &Value) -> Kind {
    match value {
        Value::Null => Kind::Null,
        Value::Bool(_) => Kind::Bool,
        Value::Number(n) if n.is_i64() => Kind::Int,
        Value::Number(_) => Kind::Float,
        Value::String(_) => Kind::Text,
        Value::Array(items) if items.iter().all(|v| v.is_number() || v.is_null()) => Kind::Floats,
        _ => Kind::Json,
    }
}

fn widen(a: Kind, b: Kind) -> Kind {
    use Kind::*;
    match (a, b) {
        (x, y) if x == y => x,
        (Null, x) | (x, Null) => x,
        (Int, Float) | (Float, Int) => Float,
        _ => Json,
    }
}

/// Rows of JSON objects as one table: a column per key (the keys of `first` that occur, in
/// that order, then the others in the order first seen), typed by its values (integers,
/// floats, text, booleans, lists of numbers; anything else as JSON text), a key a row lacks
/// being null there.
pub fn from_json_rows(rows: &[Value], first: &[&str]) -> Result<Table, arrow::error::ArrowError> {
    let mut names: Vec<String> = first
        .iter()
        .filter(|k| rows.iter().any(|r| r.get(**k).is_some()))
        .map(|k| k.to_string())
        .collect();
    for row in rows {
        if let Some(object) = row.as_object() {
            for key in object.keys() {
                if !names.contains(key) {
                    names.push(key.clone());
                }
            }
        }
    }
    let mut fields = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    for name in &names {
        let values: Vec<&Value> =
            rows.iter().map(|r| r.get(name).unwrap_or(&Value::Null)).collect();
        let kind = values.iter().fold(Kind::Null, |k, v| widen(k, kind_of(v)));
        let (data_type, array): (DataType, ArrayRef) = match kind {
            Kind::Bool => {
                let mut b = BooleanBuilder::new();
                values.iter().for_each(|v| b.append_option(v.as_bool()));
                (DataType::Boolean, Arc::new(b.finish()))
            }
            Kind::Int => {
                let mut b = Int64Builder::new();
                values.iter().for_each(|v| b.append_option(v.as_i64()));
                (DataType::Int64, Arc::new(b.finish()))
            }
            Kind::Float => {
                let mut b = Float64Builder::new();
                values.iter().for_each(|v| b.append_option(v.as_f64()));
                (DataType::Float64, Arc::new(b.finish()))
            }
            Kind::Floats => {
                let mut b = ListBuilder::new(Float64Builder::new());
                for v in &values {
                    match v.as_array() {
                        Some(items) => {
                            items.iter().for_each(|x| b.values().append_option(x.as_f64()));
                            b.append(true);
                        }
                        None => b.append(false),
                    }
                }
                let array = b.finish();
                (array.data_type().clone(), Arc::new(array))
            }
            Kind::Null | Kind::Text | Kind::Json => {
                let mut b = StringBuilder::new();
                for v in &values {
                    match v {
                        Value::Null => b.append_null(),
                        Value::String(s) => b.append_value(s),
                        other => b.append_value(other.to_string()),
                    }
                }
                (DataType::Utf8, Arc::new(b.finish()))
            }
        };
        fields.push(Field::new(name, data_type, true));
        columns.push(array);
    }
    let schema = Arc::new(Schema::new(fields));
    let batches = if names.is_empty() {
        Vec::new()
    } else {
        vec![RecordBatch::try_new(schema.clone(), columns)?]
    };
    Ok(Table { schema, batches })
}
