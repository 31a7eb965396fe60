//! Between Arrow features tables and ndarray matrices.

use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{Array, ArrayRef, AsArray, RecordBatch, StringArray};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Float64Type, Schema};
use ndarray::Array2;

use crate::errors::MlpError;

/// The key columns a features table starts with.
pub const KEY_COLUMNS: [&str; 3] = ["object_id", "label", "split"];

fn is_text(d: &DataType) -> bool {
    matches!(d, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View)
}

/// The feature column names of a features table (everything after the key columns), after
/// checking that the keys are there and the features are floats.
pub fn feature_names(schema: &Schema) -> Result<Vec<String>, MlpError> {
    let fields = schema.fields();
    for (i, key) in KEY_COLUMNS.iter().enumerate() {
        match fields.get(i) {
            Some(f) if f.name() == key && is_text(f.data_type()) => {}
            Some(f) => {
                return Err(MlpError::KeyColumns(format!(
                    "column {} is '{}' of type {}, but a features table has '{key}' (text) there",
                    i + 1,
                    f.name(),
                    f.data_type()
                )));
            }
            None => {
                return Err(MlpError::KeyColumns(format!(
                    "the table has {} columns; a features table starts with object_id, label, \
                     split",
                    fields.len()
                )));
            }
        }
    }
    let features = &fields[KEY_COLUMNS.len()..];
    if features.is_empty() {
        return Err(MlpError::NoFeatures);
    }
    if let Some(f) =
        features.iter().find(|f| !matches!(f.data_type(), DataType::Float64 | DataType::Float32))
    {
        return Err(MlpError::NonFloatFeature {
            name: f.name().clone(),
            data_type: f.data_type().to_string(),
        });
    }
    Ok(features.iter().map(|f| f.name().clone()).collect())
}

/// Column `index` of `batch` as Utf8 text.
pub fn text_column(batch: &RecordBatch, index: usize) -> Result<StringArray, MlpError> {
    let column = batch.column(index);
    let column = if column.data_type() == &DataType::Utf8 {
        column.clone()
    } else {
        cast(column, &DataType::Utf8)?
    };
    Ok(column.as_string::<i32>().clone())
}

/// `batch` with its `split` column as Utf8, which [`dfr_plugin_sdk::train_rows`] reads.
pub fn with_utf8_split(batch: RecordBatch) -> Result<RecordBatch, MlpError> {
    let index = KEY_COLUMNS.len() - 1;
    if batch.column(index).data_type() == &DataType::Utf8 {
        return Ok(batch);
    }
    let mut columns: Vec<ArrayRef> = batch.columns().to_vec();
    columns[index] = Arc::new(text_column(&batch, index)?);
    let mut fields: Vec<_> = batch.schema().fields().iter().map(|f| f.as_ref().clone()).collect();
    fields[index] = fields[index].clone().with_data_type(DataType::Utf8);
    Ok(RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)?)
}

/// The feature columns of `batch` (the `features` columns after the keys) as an objects ×
/// features matrix; a null or non-finite value is imputed as 0 ("no change" for dFr features).
pub fn feature_matrix(batch: &RecordBatch, features: usize) -> Result<Array2<f64>, MlpError> {
    let rows = batch.num_rows();
    let mut x = Array2::zeros((rows, features));
    for j in 0..features {
        let column = batch.column(KEY_COLUMNS.len() + j);
        let column = if column.data_type() == &DataType::Float64 {
            column.clone()
        } else {
            cast(column, &DataType::Float64)?
        };
        let values = column.as_primitive::<Float64Type>();
        for (target, (i, &v)) in x.column_mut(j).iter_mut().zip(values.values().iter().enumerate())
        {
            if v.is_finite() && values.is_valid(i) {
                *target = v;
            }
        }
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use dfr_plugin_sdk::arrow::array::{Float32Array, Float64Array, LargeStringArray};
    use dfr_plugin_sdk::arrow::datatypes::Field;

    use super::*;

    #[test]
    fn missing_and_non_finite_values_become_zero() {
        let schema = Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("split", DataType::LargeUtf8, true),
            Field::new("f", DataType::Float64, true),
            Field::new("g", DataType::Float32, true),
        ]);
        let batch = RecordBatch::try_new(
            Arc::new(schema),
            vec![
                Arc::new(StringArray::from(vec!["o1", "o2"])),
                Arc::new(StringArray::from(vec!["x", "y"])),
                Arc::new(LargeStringArray::from(vec![Some("train"), None])),
                Arc::new(Float64Array::from(vec![None, Some(f64::NAN)])),
                Arc::new(Float32Array::from(vec![Some(0.5), Some(2.0)])),
            ],
        )
        .expect("batch");
        assert_eq!(feature_names(&batch.schema()).expect("names"), vec!["f", "g"]);
        let x = feature_matrix(&batch, 2).expect("matrix");
        assert_eq!(x, ndarray::array![[0.0, 0.5], [0.0, 2.0]]);
        let batch = with_utf8_split(batch).expect("cast");
        let train = dfr_plugin_sdk::train_rows(&batch).expect("train rows");
        assert_eq!(train.num_rows(), 1);
    }
}
