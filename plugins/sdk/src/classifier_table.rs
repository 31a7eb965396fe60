//! The tables of a classifier whose model works on a plain matrix (ridge, logistic): the
//! training set read from a *features* table, and the *predictions* table written from a score
//! per class — one piece of glue, so that every such classifier reads and writes its tables the
//! same way.
//!
//! - In: `object_id, label, split, <feature…>` (float columns). A null or non-finite feature
//!   value is imputed as 0 ("no change" for dFr features), as the MLP does. The model is fitted
//!   on the rows whose `split` is `train` ([`train_rows`]).
//! - Out: `object_id, label, split, predicted, <score per class…>`, the score columns named by
//!   the class labels in sorted order, `predicted` the class of the largest score (the first on
//!   ties; a NaN score never wins), one output batch per input batch — the layout the MLP writes.
//!
//! Matrices cross as row-major `Vec<f64>` (`rows × columns`), so the SDK depends on no
//! linear-algebra crate.

use std::collections::BTreeSet;
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, Float64Array, RecordBatch, RecordBatchReader, StringArray,
};
use arrow::compute::cast;
use arrow::datatypes::{DataType, Field, Float64Type, Schema, SchemaRef};
use arrow::error::ArrowError;

use crate::metadata::TableKind;
use crate::stage::{BatchReader, StageError, train_rows};

/// The key columns a features table starts with, copied to the predictions table.
pub const KEY_COLUMNS: [&str; 3] = ["object_id", "label", "split"];

/// Names a class may not have: they are the other columns of the predictions table.
const RESERVED: [&str; 4] = ["object_id", "label", "split", "predicted"];

/// The feature column names of a features table (everything after the key columns), after
/// checking it is one; `who` names the classifier in the message ("the ridge classifier").
pub fn feature_columns(schema: &Schema, who: &str) -> Result<Vec<String>, StageError> {
    TableKind::Features
        .check_schema(schema)
        .map_err(|m| StageError::Input(format!("{who} reads a features table: {m}")))?;
    Ok(schema.fields()[KEY_COLUMNS.len()..].iter().map(|f| f.name().clone()).collect())
}

/// The feature columns of `batch` (the `features` columns after the keys) as a row-major
/// `rows × features` matrix; a null or non-finite value becomes 0.
pub fn feature_values(batch: &RecordBatch, features: usize) -> Result<Vec<f64>, ArrowError> {
    let rows = batch.num_rows();
    let mut x = vec![0.0; rows * features];
    for j in 0..features {
        let column = batch.column(KEY_COLUMNS.len() + j);
        let column = if column.data_type() == &DataType::Float64 {
            column.clone()
        } else {
            cast(column, &DataType::Float64)?
        };
        let values = column.as_primitive::<Float64Type>();
        for (i, &v) in values.values().iter().enumerate() {
            if v.is_finite() && values.is_valid(i) {
                x[i * features + j] = v;
            }
        }
    }
    Ok(x)
}

/// Standardisation as scikit-learn's `StandardScaler`: each feature's mean and population
/// standard deviation (ddof 0) over the training rows; a constant feature gets the scale 1, so
/// it standardises to 0 rather than to a division by zero.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardiser {
    /// Each feature's training mean.
    pub mean: Vec<f64>,
    /// Each feature's training standard deviation (1 for a constant feature).
    pub scale: Vec<f64>,
}

impl Standardiser {
    /// Fitted on a row-major `rows × features` matrix (two passes: the mean, then the squared
    /// deviations from it, as numpy does).
    pub fn fit(values: &[f64], features: usize) -> Standardiser {
        let rows = values.len().checked_div(features).unwrap_or(0);
        let mut mean = vec![0.0; features];
        for row in values.chunks_exact(features.max(1)) {
            for (m, v) in mean.iter_mut().zip(row) {
                *m += v;
            }
        }
        let n = rows.max(1) as f64;
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0; features];
        for row in values.chunks_exact(features.max(1)) {
            for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (v - m) * (v - m);
            }
        }
        let scale = var
            .iter()
            .zip(&mean)
            .map(|(s, m)| {
                let sd = (s / n).sqrt();
                // A feature whose spread is rounding noise on its mean is constant.
                if sd.is_finite() && sd > 1e-12 * m.abs().max(f64::MIN_POSITIVE) { sd } else { 1.0 }
            })
            .collect();
        Standardiser { mean, scale }
    }

    /// Standardises a row-major matrix of the same features in place: `(x − mean) / scale`.
    pub fn apply(&self, values: &mut [f64]) {
        let features = self.mean.len().max(1);
        for row in values.chunks_exact_mut(features) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
                *v = (*v - m) / s;
            }
        }
    }
}

/// Column `index` of `batch` as Utf8 text.
fn text_column(batch: &RecordBatch, index: usize) -> Result<StringArray, ArrowError> {
    let column = batch.column(index);
    let column = if column.data_type() == &DataType::Utf8 {
        column.clone()
    } else {
        cast(column, &DataType::Utf8)?
    };
    Ok(column.as_string::<i32>().clone())
}

/// The training rows of a features table, ready for a model.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSet {
    /// The feature columns, in order.
    pub features: Vec<String>,
    /// The class labels of the training rows, sorted, distinct (at least 2).
    pub classes: Vec<String>,
    /// Each training row's class, an index into `classes`.
    pub targets: Vec<usize>,
    /// The row-major `targets.len() × features.len()` matrix, missing values as 0.
    pub values: Vec<f64>,
}

impl TrainingSet {
    /// The number of training rows.
    pub fn rows(&self) -> usize {
        self.targets.len()
    }

    /// Reads the rows whose split is `train` from a features table. Refused, naming `who`: a
    /// table that is not a features table, no training row, a training row without a label
    /// (naming the object), a single class, and a class named like a predictions column.
    pub fn read(input: BatchReader, who: &str) -> Result<TrainingSet, StageError> {
        let features = feature_columns(&input.schema(), who)?;
        let mut values = Vec::new();
        let mut labels: Vec<String> = Vec::new();
        for batch in input {
            let train = train_rows(&batch?)?;
            if train.num_rows() == 0 {
                continue;
            }
            let ids = text_column(&train, 0)?;
            for (id, label) in ids.iter().zip(&text_column(&train, 1)?) {
                let label = label.ok_or_else(|| {
                    StageError::Input(format!(
                        "training object '{}' has no label",
                        id.unwrap_or("(no object_id)")
                    ))
                })?;
                labels.push(label.to_string());
            }
            values.extend(feature_values(&train, features.len())?);
        }
        let classes: Vec<String> =
            labels.iter().cloned().collect::<BTreeSet<_>>().into_iter().collect();
        match classes.as_slice() {
            [] => {
                return Err(StageError::Input(format!(
                    "no rows have split = train to fit {who} on"
                )));
            }
            [only] => {
                return Err(StageError::Input(format!(
                    "every training row has the class '{only}'; {who} needs at least 2 classes \
                     to learn from"
                )));
            }
            _ => {}
        }
        if let Some(c) = classes.iter().find(|c| RESERVED.contains(&c.as_str())) {
            return Err(StageError::Input(format!(
                "the class label '{c}' is also the name of a column of the predictions table; \
                 rename the class"
            )));
        }
        let targets = labels.iter().map(|l| classes.binary_search(l).unwrap_or_default()).collect();
        Ok(TrainingSet { features, classes, targets, values })
    }
}

/// Checks that an input to `apply` has exactly the feature columns the model was fitted on;
/// the message names the first column that differs.
pub fn check_same_features(
    fitted: &[String],
    given: &[String],
    who: &str,
) -> Result<(), StageError> {
    if fitted == given {
        return Ok(());
    }
    let detail = match given.iter().zip(fitted).position(|(a, b)| a != b) {
        Some(i) => format!(
            "feature column {} is '{}', {who} was fitted with '{}' there",
            i + 1,
            given[i],
            fitted[i]
        ),
        None => format!(
            "the input has {} feature columns, {who} was fitted on {}",
            given.len(),
            fitted.len()
        ),
    };
    Err(StageError::Input(format!("the input's feature columns do not match: {detail}")))
}

/// The index of the largest value, the first on ties (NaN never wins).
pub fn argmax(values: &[f64]) -> usize {
    let mut best = 0;
    let mut best_value = f64::NEG_INFINITY;
    for (j, &v) in values.iter().enumerate() {
        if v > best_value {
            best = j;
            best_value = v;
        }
    }
    best
}

/// Scores a row-major `rows × features` matrix: returns the row-major `rows × classes` scores.
pub type Scorer = Box<dyn FnMut(&[f64], usize) -> Result<Vec<f64>, String> + Send>;

/// The predictions table of `input` (a features table with the fitted feature columns, already
/// checked): each batch's feature matrix goes through `score`, one output batch per input batch.
pub fn predictions(input: BatchReader, classes: Vec<String>, score: Scorer) -> BatchReader {
    let in_schema = input.schema();
    let features = in_schema.fields().len().saturating_sub(KEY_COLUMNS.len());
    let mut fields: Vec<Field> =
        in_schema.fields().iter().take(KEY_COLUMNS.len()).map(|f| f.as_ref().clone()).collect();
    fields.push(Field::new("predicted", DataType::Utf8, false));
    fields.extend(classes.iter().map(|c| Field::new(c, DataType::Float64, false)));
    let schema = Arc::new(Schema::new(fields));
    Box::new(PredictionStream { input, classes, features, score, schema })
}

/// Predictions, one output batch per input batch.
struct PredictionStream {
    input: BatchReader,
    classes: Vec<String>,
    features: usize,
    score: Scorer,
    schema: SchemaRef,
}

impl PredictionStream {
    fn predict(&mut self, batch: &RecordBatch) -> Result<RecordBatch, ArrowError> {
        let rows = batch.num_rows();
        let k = self.classes.len();
        let x = feature_values(batch, self.features)?;
        let scores = (self.score)(&x, rows).map_err(|m| ArrowError::ExternalError(m.into()))?;
        if scores.len() != rows * k {
            return Err(ArrowError::ComputeError(format!(
                "the model scored {} values for {rows} rows of {k} classes",
                scores.len()
            )));
        }
        let predicted: StringArray = (0..rows)
            .map(|i| Some(self.classes[argmax(&scores[i * k..(i + 1) * k])].as_str()))
            .collect();
        let mut columns: Vec<ArrayRef> = batch.columns()[..KEY_COLUMNS.len()].to_vec();
        columns.push(Arc::new(predicted));
        for j in 0..k {
            columns.push(Arc::new(Float64Array::from_iter_values(
                (0..rows).map(|i| scores[i * k + j]),
            )));
        }
        RecordBatch::try_new(self.schema.clone(), columns)
    }
}

impl Iterator for PredictionStream {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = self.input.next()?;
        Some(batch.and_then(|b| self.predict(&b)))
    }
}

impl RecordBatchReader for PredictionStream {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

#[cfg(test)]
mod tests {
    use arrow::array::{Float32Array, LargeStringArray, RecordBatchIterator};

    use super::*;

    fn table(labels: Vec<Option<&str>>, splits: Vec<Option<&str>>) -> BatchReader {
        let n = labels.len();
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, true),
            Field::new("split", DataType::LargeUtf8, true),
            Field::new("f", DataType::Float64, true),
            Field::new("g", DataType::Float32, true),
        ]));
        let ids: Vec<String> = (0..n).map(|i| format!("o{i}")).collect();
        let f: Float64Array = (0..n).map(|i| if i == 1 { None } else { Some(i as f64) }).collect();
        let g: Float32Array = (0..n).map(|i| Some(if i == 2 { f32::NAN } else { 0.5 })).collect();
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![
                Arc::new(StringArray::from(ids)),
                Arc::new(StringArray::from(labels)),
                Arc::new(LargeStringArray::from(splits)),
                Arc::new(f),
                Arc::new(g),
            ],
        )
        .expect("batch");
        Box::new(RecordBatchIterator::new(vec![Ok(batch)], schema))
    }

    #[test]
    fn the_training_set_is_the_train_rows_with_missing_values_as_zero() {
        let input = table(
            vec![Some("b"), Some("a"), Some("b"), Some("a")],
            vec![Some("train"), Some("train"), Some("train"), Some("test")],
        );
        let set = TrainingSet::read(input, "the test").expect("read");
        assert_eq!(set.features, vec!["f", "g"]);
        assert_eq!(set.classes, vec!["a", "b"]);
        assert_eq!(set.targets, vec![1, 0, 1]);
        assert_eq!(set.values, vec![0.0, 0.5, 0.0, 0.5, 2.0, 0.0]);
    }

    #[test]
    fn unusable_training_sets_are_refused_with_the_reason() {
        let e = |labels, splits| {
            TrainingSet::read(table(labels, splits), "the test").expect_err("refused").to_string()
        };
        let m = e(vec![Some("a"), Some("b")], vec![Some("test"), None]);
        assert!(m.contains("no rows have split = train to fit the test"), "{m}");
        let m = e(vec![Some("a"), Some("a")], vec![Some("train"), Some("train")]);
        assert!(m.contains("'a'") && m.contains("2 classes"), "{m}");
        let m = e(vec![Some("a"), None], vec![Some("train"), Some("train")]);
        assert!(m.contains("'o1' has no label"), "{m}");
        let m = e(vec![Some("a"), Some("predicted")], vec![Some("train"), Some("train")]);
        assert!(m.contains("'predicted'"), "{m}");
    }

    #[test]
    fn predictions_name_the_largest_score_and_keep_the_keys() {
        let input =
            table(vec![Some("b"), Some("a"), Some("b")], vec![Some("train"), Some("test"), None]);
        let classes = vec!["a".to_string(), "b".to_string()];
        // Score a = f, b = 1 − f: rows f = 0, 0 (missing), 2.
        let scorer: Scorer =
            Box::new(|x, rows| Ok((0..rows).flat_map(|i| [x[i * 2], 1.0 - x[i * 2]]).collect()));
        let out: Vec<RecordBatch> =
            predictions(input, classes, scorer).collect::<Result<_, _>>().expect("predict");
        let batch = &out[0];
        let schema = batch.schema();
        let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
        assert_eq!(names, ["object_id", "label", "split", "predicted", "a", "b"]);
        assert!(TableKind::Predictions.check_schema(&batch.schema()).is_ok());
        let predicted = batch.column(3).as_string::<i32>();
        assert_eq!(predicted.iter().flatten().collect::<Vec<_>>(), ["b", "b", "a"]);
        let a = batch.column(4).as_primitive::<Float64Type>();
        assert_eq!(a.values().to_vec(), vec![0.0, 0.0, 2.0]);
        assert_eq!(argmax(&[f64::NAN, 1.0, 1.0]), 1);
    }

    #[test]
    fn standardising_uses_the_population_sd_and_leaves_constants_at_scale_one() {
        // Columns: 1, 2, 3, 4 (mean 2.5, sd √1.25) and a constant 7.
        let mut x = vec![1.0, 7.0, 2.0, 7.0, 3.0, 7.0, 4.0, 7.0];
        let s = Standardiser::fit(&x, 2);
        assert_eq!(s.mean, vec![2.5, 7.0]);
        assert!((s.scale[0] - 1.25f64.sqrt()).abs() < 1e-15);
        assert_eq!(s.scale[1], 1.0);
        s.apply(&mut x);
        assert!((x[0] + 1.5 / 1.25f64.sqrt()).abs() < 1e-15);
        assert_eq!(x[1], 0.0);
    }

    #[test]
    fn a_changed_feature_column_is_named() {
        let fitted = vec!["f".to_string(), "g".to_string()];
        let m = check_same_features(&fitted, &["f".into(), "h".into()], "the test")
            .expect_err("differs")
            .to_string();
        assert!(m.contains("feature column 2 is 'h', the test was fitted with 'g'"), "{m}");
        let m =
            check_same_features(&fitted, &["f".into()], "the test").expect_err("short").to_string();
        assert!(m.contains("1 feature columns") && m.contains("fitted on 2"), "{m}");
        assert!(check_same_features(&fitted, &fitted, "the test").is_ok());
    }
}
