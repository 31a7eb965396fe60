//! `{{name}}`: a dfr classifier (features in, predictions out), made by `dfr plugins new`.
//!
//! It learns the classes of the training rows and predicts the most frequent one for every
//! row, with a score per class (its share of the training rows): the baseline any classifier
//! must beat. Replace [`Model::fit`] and [`Model::scores`] with your own method.

use std::collections::BTreeMap;
use std::sync::Arc;

use dfr_plugin_sdk::abi::ABI_VERSION;
use dfr_plugin_sdk::arrow::array::{
    ArrayRef, AsArray, Float64Builder, RecordBatch, RecordBatchIterator, StringArray,
};
use dfr_plugin_sdk::arrow::compute::cast;
use dfr_plugin_sdk::arrow::datatypes::{DataType, Field, Schema};
use dfr_plugin_sdk::serde_json;
use dfr_plugin_sdk::{
    BatchReader, Params, PluginMetadata, Stage, StageError, StageKind, TableKind, train_rows,
};

/// What the classifier learns: the training share of each class, by class name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Model {
    /// Classes and their share of the training rows, sorted by class.
    pub shares: BTreeMap<String, f64>,
}

impl Model {
    /// Learns from the labels of the training rows.
    pub fn fit<'a>(labels: impl IntoIterator<Item = &'a str>) -> Result<Model, StageError> {
        let mut counts: BTreeMap<String, f64> = BTreeMap::new();
        let mut n = 0.0;
        for label in labels {
            *counts.entry(label.to_string()).or_default() += 1.0;
            n += 1.0;
        }
        if n == 0.0 {
            return Err(StageError::Input("no rows have split = train to fit on".into()));
        }
        counts.values_mut().for_each(|c| *c /= n);
        Ok(Model { shares: counts })
    }

    /// A row's score per class (in class order).
    pub fn scores(&self) -> Vec<f64> {
        self.shares.values().copied().collect()
    }

    /// The predicted class: the highest score, the first class on ties.
    pub fn predicted(&self) -> &str {
        let mut best: Option<(&str, f64)> = None;
        for (class, &share) in &self.shares {
            if best.is_none_or(|(_, b)| share > b) {
                best = Some((class, share));
            }
        }
        best.map_or("", |(c, _)| c)
    }
}

/// The classifier stage.
#[derive(Debug, Default)]
pub struct {{type}} {
    model: Option<Model>,
}

fn labels(batch: &RecordBatch) -> Result<StringArray, StageError> {
    Ok(cast(batch.column(1), &DataType::Utf8)?.as_string::<i32>().clone())
}

impl Stage for {{type}} {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: ABI_VERSION,
            name: "{{name}}".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Classifier,
            description: "predicts the most frequent training class".into(),
            input: TableKind::Features,
            output: TableKind::Predictions,
            fitted: true,
            parameters: Vec::new(),
        }
    }

    fn new(_params: Params) -> Result<Self, StageError> {
        Ok({{type}}::default())
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        TableKind::Features.check_schema(&input.schema()).map_err(StageError::Input)?;
        let mut train = Vec::new();
        for batch in input {
            let rows = train_rows(&batch?)?;
            let l = labels(&rows)?;
            train.extend(l.iter().flatten().map(str::to_string));
        }
        let model = Model::fit(train.iter().map(String::as_str))?;
        let state = serde_json::to_vec(&model.shares).map_err(|e| StageError::InvalidArgument(e.to_string()))?;
        self.model = Some(model);
        Ok(state)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let shares = serde_json::from_slice(state)
            .map_err(|e| StageError::InvalidArgument(format!("not a {{name}} state: {e}")))?;
        self.model = Some(Model { shares });
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        TableKind::Features.check_schema(&input.schema()).map_err(StageError::Input)?;
        let model = self.model.clone().ok_or_else(|| {
            StageError::InvalidArgument("fit the classifier (or load its state) before apply".into())
        })?;
        let mut fields = vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("label", DataType::Utf8, false),
            Field::new("split", DataType::Utf8, true),
            Field::new("predicted", DataType::Utf8, false),
        ];
        fields.extend(model.shares.keys().map(|c| Field::new(c, DataType::Float64, true)));
        let schema = Arc::new(Schema::new(fields));
        let out_schema = schema.clone();
        let batches = input.map(move |batch| {
            let batch = batch?;
            let n = batch.num_rows();
            let mut columns: Vec<ArrayRef> = (0..3)
                .map(|i| cast(batch.column(i), &DataType::Utf8))
                .collect::<Result<_, _>>()?;
            columns.push(Arc::new(StringArray::from(vec![model.predicted(); n])));
            for score in model.scores() {
                let mut b = Float64Builder::with_capacity(n);
                (0..n).for_each(|_| b.append_value(score));
                columns.push(Arc::new(b.finish()));
            }
            RecordBatch::try_new(out_schema.clone(), columns)
        });
        Ok(Box::new(RecordBatchIterator::new(batches, schema)))
    }
}

dfr_plugin_sdk::export_plugin!({{type}});

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_most_frequent_training_class_is_predicted() {
        let model = Model::fit(["put", "lift", "lift"]).expect("fits");
        assert_eq!(model.predicted(), "lift");
        assert_eq!(model.scores(), vec![2.0 / 3.0, 1.0 / 3.0]);
        assert!(Model::fit([]).is_err());
    }
}
