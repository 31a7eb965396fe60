//! The evaluation protocol's data side (DESIGN.md 2.10): stratified random train/test splits,
//! seeded, applied to a panel stream by rewriting its `split` column, and the pivots that turn
//! panels and trends into one feature row per object for a classifier.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, Float64Builder, RecordBatch, RecordBatchReader, StringArray,
    StringBuilder,
};
use arrow::compute::cast;
use arrow::datatypes::{DataType, Float64Type, SchemaRef};
use arrow::error::ArrowError;
use dfr_plugin_sdk::{BatchReader, WholeObjects, object_ranges};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use dfr_core::panel::Split;

/// Why a split cannot be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SplitError {
    /// One class only: nothing to tell apart.
    #[error("the dataset has a single class ('{0}'); a classifier needs at least two")]
    SingleClass(String),
    /// A class too small to be in both parts.
    #[error(
        "class '{class}' has {objects} object(s); a stratified train/test split needs at least 2 \
         per class"
    )]
    TooFew {
        /// The class.
        class: String,
        /// Its objects.
        objects: usize,
    },
    /// A class with fewer objects than folds.
    #[error(
        "class '{class}' has {objects} object(s); stratified {k}-fold cross-validation needs at \
         least {k} per class (use fewer folds)"
    )]
    TooFewForFolds {
        /// The class.
        class: String,
        /// Its objects.
        objects: usize,
        /// The folds asked for.
        k: usize,
    },
    /// Fewer than two folds.
    #[error("cross-validation needs at least 2 folds, got {0}")]
    Folds(usize),
    /// The test share is not in (0, 1).
    #[error("the test share must be between 0 and 1 (exclusive), got {0}")]
    Share(String),
}

/// A stratified random split: in each class, a share `test_share` of the objects (rounded, at
/// least one, and leaving at least one for training) goes to test, chosen by a ChaCha8 stream
/// seeded with `seed` — the same seed gives the same split on every machine.
pub fn stratified_split(
    objects: &[(String, String)],
    test_share: f64,
    seed: u64,
) -> Result<HashMap<String, Split>, SplitError> {
    if !(test_share > 0.0 && test_share < 1.0) {
        return Err(SplitError::Share(test_share.to_string()));
    }
    let mut by_class: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (id, label) in objects {
        by_class.entry(label.as_str()).or_default().push(id.as_str());
    }
    if by_class.len() == 1 {
        let class = by_class.keys().next().map(|c| c.to_string()).unwrap_or_default();
        return Err(SplitError::SingleClass(class));
    }
    if let Some((class, ids)) = by_class.iter().find(|(_, ids)| ids.len() < 2) {
        return Err(SplitError::TooFew { class: class.to_string(), objects: ids.len() });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut split = HashMap::with_capacity(objects.len());
    for ids in by_class.values_mut() {
        ids.shuffle(&mut rng);
        let n = ids.len();
        let test = ((n as f64 * test_share).round() as usize).clamp(1, n - 1);
        for (i, id) in ids.iter().enumerate() {
            split.insert(id.to_string(), if i < test { Split::Test } else { Split::Train });
        }
    }
    Ok(split)
}

/// Stratified k-fold: `k` splits in which every object is in exactly one test part. Each
/// class's objects are shuffled by a ChaCha8 stream seeded with `seed`, then dealt to the folds
/// in turn, the deal continuing from one class to the next, so that every fold holds each class's
/// objects to within one and the folds' sizes differ by at most one. Every class needs at least
/// `k` objects (else some fold's test part would miss it and its training part would hold all).
pub fn stratified_folds(
    objects: &[(String, String)],
    k: usize,
    seed: u64,
) -> Result<Vec<HashMap<String, Split>>, SplitError> {
    if k < 2 {
        return Err(SplitError::Folds(k));
    }
    let mut by_class: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (id, label) in objects {
        by_class.entry(label.as_str()).or_default().push(id.as_str());
    }
    if by_class.len() == 1 {
        let class = by_class.keys().next().map(|c| c.to_string()).unwrap_or_default();
        return Err(SplitError::SingleClass(class));
    }
    if let Some((class, ids)) = by_class.iter().find(|(_, ids)| ids.len() < k) {
        return Err(SplitError::TooFewForFolds { class: class.to_string(), objects: ids.len(), k });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut fold_of: Vec<(&str, usize)> = Vec::with_capacity(objects.len());
    let mut next = 0;
    for ids in by_class.values_mut() {
        ids.shuffle(&mut rng);
        for id in ids.iter() {
            fold_of.push((id, next));
            next = (next + 1) % k;
        }
    }
    Ok((0..k)
        .map(|fold| {
            fold_of
                .iter()
                .map(|&(id, f)| {
                    (id.to_string(), if f == fold { Split::Test } else { Split::Train })
                })
                .collect()
        })
        .collect())
}

/// A panel (or any table whose first three columns are `object_id, label, split`) with its
/// split column rewritten from a split map; objects not in the map get null.
pub struct WithSplit {
    input: BatchReader,
    split: Arc<HashMap<String, Split>>,
}

impl std::fmt::Debug for WithSplit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WithSplit").field("objects", &self.split.len()).finish()
    }
}

impl WithSplit {
    /// Wraps `input`.
    pub fn new(input: BatchReader, split: Arc<HashMap<String, Split>>) -> Self {
        WithSplit { input, split }
    }
}

impl Iterator for WithSplit {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = match self.input.next()? {
            Ok(b) => b,
            Err(e) => return Some(Err(e)),
        };
        Some((|| {
            let ids = cast(batch.column(0), &DataType::Utf8)?;
            let ids = ids.as_string::<i32>();
            let split: StringArray =
                (0..ids.len()).map(|i| self.split.get(ids.value(i)).map(|s| s.as_str())).collect();
            let mut columns = batch.columns().to_vec();
            columns[2] = Arc::new(split);
            RecordBatch::try_new(batch.schema(), columns)
        })())
    }
}

impl RecordBatchReader for WithSplit {
    fn schema(&self) -> SchemaRef {
        self.input.schema()
    }
}

/// Which long table a pivot reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PivotKind {
    /// A (normalised) panel: one feature per sensor and time point, `sensor|t<k>` (k = 0 …
    /// T−1, the reading's position in the object).
    Panel,
    /// Trends: one feature per pair and t, `a|b|t<t>` (the trend's own t, 1 … T−1 for dFr).
    Trends,
}

/// One feature row per object from a long table. The feature columns are those of the first
/// object, in its row order; every object must have the same (a different shape is an error
/// naming the object: resample to a fixed number of time points first).
pub struct Pivot {
    kind: PivotKind,
    objects: WholeObjects,
    names: Option<Vec<String>>,
    schema: Option<SchemaRef>,
    first: Option<RecordBatch>,
}

impl std::fmt::Debug for Pivot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pivot").field("kind", &self.kind).finish()
    }
}

impl Pivot {
    /// Pivots `input`; reads the first batch to learn the feature columns. Trends in the compact
    /// layout are read as long rows (the SDK's `long_trends`).
    pub fn new(kind: PivotKind, input: BatchReader) -> Result<Self, ArrowError> {
        let input = match kind {
            PivotKind::Trends => dfr_plugin_sdk::long_trends(input),
            PivotKind::Panel => input,
        };
        let in_schema = input.schema();
        let mut pivot = Pivot {
            kind,
            objects: WholeObjects::new(input),
            names: None,
            schema: None,
            first: None,
        };
        match pivot.objects.next() {
            Some(batch) => {
                let batch = batch?;
                let (start, end) = object_ranges(&batch)?.first().copied().unwrap_or((0, 0));
                let names = pivot.feature_names(&batch, start, end)?;
                pivot.schema = Some(features_schema(&names));
                pivot.names = Some(names);
                pivot.first = Some(batch);
            }
            None => {
                // An empty input: an empty features table with no feature columns known; give
                // one placeholder so that the schema is a valid features table.
                let _ = in_schema;
                pivot.schema = Some(features_schema(&["none".to_string()]));
                pivot.names = Some(vec!["none".to_string()]);
            }
        }
        Ok(pivot)
    }

    fn feature_names(
        &self,
        batch: &RecordBatch,
        start: usize,
        end: usize,
    ) -> Result<Vec<String>, ArrowError> {
        match self.kind {
            PivotKind::Panel => {
                let schema = batch.schema();
                let sensors: Vec<&str> =
                    schema.fields()[4..].iter().map(|f| f.name().as_str()).collect();
                Ok((0..end - start)
                    .flat_map(|t| sensors.iter().map(move |s| format!("{s}|t{t}")))
                    .collect())
            }
            PivotKind::Trends => {
                let a = cast(batch.column(3), &DataType::Utf8)?;
                let b = cast(batch.column(4), &DataType::Utf8)?;
                let t = cast(batch.column(5), &DataType::Int64)?;
                let (a, b) = (a.as_string::<i32>(), b.as_string::<i32>());
                let t = t.as_primitive::<arrow::datatypes::Int64Type>();
                Ok((start..end)
                    .map(|r| format!("{}|{}|t{}", a.value(r), b.value(r), t.value(r)))
                    .collect())
            }
        }
    }

    fn pivot_batch(&self, batch: &RecordBatch) -> Result<RecordBatch, ArrowError> {
        let names = self.names.as_deref().unwrap_or(&[]);
        let schema = self.schema.clone().unwrap_or_else(|| features_schema(names));
        let ranges = object_ranges(batch)?;
        let text = |i: usize| -> Result<StringArray, ArrowError> {
            Ok(cast(batch.column(i), &DataType::Utf8)?.as_string::<i32>().clone())
        };
        let (ids, labels, splits) = (text(0)?, text(1)?, text(2)?);
        let mut id_b = StringBuilder::new();
        let mut label_b = StringBuilder::new();
        let mut split_b = StringBuilder::new();
        let mut features: Vec<Float64Builder> =
            names.iter().map(|_| Float64Builder::new()).collect();
        let values: Vec<ArrayRef> = match self.kind {
            PivotKind::Panel => (4..batch.num_columns())
                .map(|i| cast(batch.column(i), &DataType::Float64))
                .collect::<Result<_, _>>()?,
            PivotKind::Trends => vec![cast(batch.column(6), &DataType::Float64)?],
        };
        for (start, end) in ranges {
            let id = ids.value(start);
            let width = values.len();
            let count = (end - start) * width;
            if count != names.len() {
                return Err(ArrowError::InvalidArgumentError(format!(
                    "object '{id}' has {count} feature values but the first object has {}: \
                     resample every object to the same number of time points",
                    names.len()
                )));
            }
            id_b.append_value(id);
            label_b.append_value(labels.value(start));
            split_b.append_option((!splits.is_null(start)).then(|| splits.value(start)));
            let mut k = 0;
            for r in start..end {
                for column in &values {
                    let column = column.as_primitive::<Float64Type>();
                    let v = (!column.is_null(r)).then(|| column.value(r)).filter(|v| v.is_finite());
                    features[k].append_option(v);
                    k += 1;
                }
            }
        }
        let mut columns: Vec<ArrayRef> =
            vec![Arc::new(id_b.finish()), Arc::new(label_b.finish()), Arc::new(split_b.finish())];
        columns.extend(features.iter_mut().map(|b| Arc::new(b.finish()) as ArrayRef));
        RecordBatch::try_new(schema, columns)
    }
}

/// A features schema with these feature columns (the SDK's, which plugins use too).
pub use dfr_plugin_sdk::features_schema;

impl Iterator for Pivot {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let batch = match self.first.take() {
            Some(b) => b,
            None => match self.objects.next()? {
                Ok(b) => b,
                Err(e) => return Some(Err(e)),
            },
        };
        Some(self.pivot_batch(&batch))
    }
}

impl RecordBatchReader for Pivot {
    fn schema(&self) -> SchemaRef {
        self.schema.clone().unwrap_or_else(|| features_schema(&[]))
    }
}

/// Features tables joined side by side: one row per object with every input's feature columns,
/// in input order (a name seen before gets the input's position appended, `name#2`). The inputs
/// must list the same objects in the same order — branches over one stream do — and a
/// disagreement is an error naming both objects.
pub struct ConcatFeatures {
    inputs: Vec<BatchReader>,
    pending: Vec<Option<(RecordBatch, usize)>>,
    schema: SchemaRef,
}

impl std::fmt::Debug for ConcatFeatures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ConcatFeatures").field("inputs", &self.inputs.len()).finish()
    }
}

impl ConcatFeatures {
    /// Joins `inputs` (features tables).
    pub fn new(inputs: Vec<BatchReader>) -> Result<Self, ArrowError> {
        let mut names: Vec<String> = Vec::new();
        for (i, input) in inputs.iter().enumerate() {
            let schema = input.schema();
            if schema.fields().len() < 3 {
                return Err(ArrowError::InvalidArgumentError(format!(
                    "joined input {} is not a features table",
                    i + 1
                )));
            }
            for field in &schema.fields()[3..] {
                let name = if names.contains(field.name()) {
                    format!("{}#{}", field.name(), i + 1)
                } else {
                    field.name().clone()
                };
                names.push(name);
            }
        }
        let pending = inputs.iter().map(|_| None).collect();
        Ok(ConcatFeatures { inputs, pending, schema: features_schema(&names) })
    }

    /// Rows left in input `i`'s pending batch, reading its next batch when it has none;
    /// `None` when the input has ended.
    fn fill(&mut self, i: usize) -> Result<Option<usize>, ArrowError> {
        loop {
            if let Some((batch, offset)) = &self.pending[i]
                && *offset < batch.num_rows()
            {
                return Ok(Some(batch.num_rows() - offset));
            }
            match self.inputs[i].next() {
                None => return Ok(None),
                Some(batch) => self.pending[i] = Some((batch?, 0)),
            }
        }
    }

    fn join(&mut self) -> Result<Option<RecordBatch>, ArrowError> {
        let mut rows = usize::MAX;
        let mut ended = Vec::new();
        for i in 0..self.inputs.len() {
            match self.fill(i)? {
                Some(n) => rows = rows.min(n),
                None => ended.push(i),
            }
        }
        if ended.len() == self.inputs.len() {
            return Ok(None);
        }
        if let Some(&i) = ended.first() {
            return Err(ArrowError::InvalidArgumentError(format!(
                "joined input {} ended before the others: the branches disagree on the objects",
                i + 1
            )));
        }
        let slices: Vec<RecordBatch> = self
            .pending
            .iter_mut()
            .filter_map(|p| p.as_mut())
            .map(|(batch, offset)| {
                let slice = batch.slice(*offset, rows);
                *offset += rows;
                slice
            })
            .collect();
        let ids: Vec<ArrayRef> =
            slices.iter().map(|b| cast(b.column(0), &DataType::Utf8)).collect::<Result<_, _>>()?;
        let first = ids[0].as_string::<i32>();
        for other in &ids[1..] {
            let other = other.as_string::<i32>();
            if let Some(r) = (0..rows).find(|&r| first.value(r) != other.value(r)) {
                return Err(ArrowError::InvalidArgumentError(format!(
                    "the joined branches disagree on the objects: '{}' beside '{}'",
                    first.value(r),
                    other.value(r)
                )));
            }
        }
        let mut columns: Vec<ArrayRef> = vec![
            ids[0].clone(),
            cast(slices[0].column(1), &DataType::Utf8)?,
            cast(slices[0].column(2), &DataType::Utf8)?,
        ];
        for slice in &slices {
            for column in &slice.columns()[3..] {
                columns.push(cast(column, &DataType::Float64)?);
            }
        }
        RecordBatch::try_new(self.schema.clone(), columns).map(Some)
    }
}

impl Iterator for ConcatFeatures {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.join().transpose()
    }
}

impl RecordBatchReader for ConcatFeatures {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

#[cfg(test)]
mod tests {
    use arrow::array::{Float64Array, Int64Array, RecordBatchIterator};

    use super::*;

    fn objects(per_class: &[(&str, usize)]) -> Vec<(String, String)> {
        per_class
            .iter()
            .flat_map(|(c, n)| (0..*n).map(move |i| (format!("{c}{i}"), c.to_string())))
            .collect()
    }

    #[test]
    fn split_is_stratified_seeded_and_checked() {
        let objs = objects(&[("a", 20), ("b", 8), ("c", 2)]);
        let s = stratified_split(&objs, 0.25, 0).expect("splits");
        let tests = |c: &str| objs.iter().filter(|(id, l)| l == c && s[id] == Split::Test).count();
        assert_eq!((tests("a"), tests("b"), tests("c")), (5, 2, 1));
        assert_eq!(s, stratified_split(&objs, 0.25, 0).expect("splits"), "same seed, same split");
        assert_ne!(s, stratified_split(&objs, 0.25, 1).expect("splits"), "another seed differs");
        assert_eq!(
            stratified_split(&objects(&[("a", 5)]), 0.25, 0),
            Err(SplitError::SingleClass("a".into()))
        );
        assert!(matches!(
            stratified_split(&objects(&[("a", 5), ("b", 1)]), 0.25, 0),
            Err(SplitError::TooFew { objects: 1, .. })
        ));
    }

    #[test]
    fn folds_partition_the_objects_stratified_and_seeded() {
        let objs = objects(&[("a", 20), ("b", 9), ("c", 4)]);
        let folds = stratified_folds(&objs, 4, 7).expect("folds");
        assert_eq!(folds.len(), 4);
        for (id, _) in &objs {
            let tested = folds.iter().filter(|f| f[id] == Split::Test).count();
            assert_eq!(tested, 1, "{id} is in exactly one test part");
        }
        for f in &folds {
            assert_eq!(f.len(), objs.len(), "every object is in every fold's split");
            let tests =
                |c: &str| objs.iter().filter(|(id, l)| l == c && f[id] == Split::Test).count();
            assert_eq!(tests("a"), 5, "20 of a over 4 folds");
            assert!((2..=3).contains(&tests("b")), "9 of b over 4 folds: 2 or 3 each");
            assert_eq!(tests("c"), 1, "4 of c over 4 folds");
            let size = f.values().filter(|&&s| s == Split::Test).count();
            assert!((8..=9).contains(&size), "33 objects in 4 folds: 8 or 9 each, got {size}");
        }
        assert_eq!(folds, stratified_folds(&objs, 4, 7).expect("folds"), "same seed, same folds");
        assert_ne!(folds, stratified_folds(&objs, 4, 8).expect("folds"), "another seed differs");
        assert_eq!(
            stratified_folds(&objs, 5, 0),
            Err(SplitError::TooFewForFolds { class: "c".into(), objects: 4, k: 5 })
        );
        assert_eq!(stratified_folds(&objs, 1, 0), Err(SplitError::Folds(1)));
        assert_eq!(
            stratified_folds(&objects(&[("a", 5)]), 2, 0),
            Err(SplitError::SingleClass("a".into()))
        );
    }

    #[test]
    fn trends_pivot_to_one_row_per_object() {
        let schema = dfr_plugin_sdk::trends_schema();
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![
                Arc::new(StringArray::from(vec!["o1", "o1", "o2", "o2"])),
                Arc::new(StringArray::from(vec!["x", "x", "y", "y"])),
                Arc::new(StringArray::from(vec![Some("train"), Some("train"), None, None])),
                Arc::new(StringArray::from(vec!["p", "p", "p", "p"])),
                Arc::new(StringArray::from(vec!["q", "q", "q", "q"])),
                Arc::new(Int64Array::from(vec![1, 2, 1, 2])),
                Arc::new(Float64Array::from(vec![Some(0.5), None, Some(-1.0), Some(2.0)])),
            ],
        )
        .expect("batch");
        let reader: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], schema));
        let pivot = Pivot::new(PivotKind::Trends, reader).expect("pivots");
        let schema = pivot.schema();
        let out: Vec<RecordBatch> = pivot.collect::<Result<_, _>>().expect("reads");
        let out = &arrow::compute::concat_batches(&schema, &out).expect("concat");
        assert_eq!(out.num_rows(), 2);
        assert_eq!(out.schema().field(3).name(), "p|q|t1");
        assert_eq!(out.schema().field(4).name(), "p|q|t2");
        let f2 = out.column(4).as_primitive::<Float64Type>();
        assert!(f2.is_null(0), "a missing dFr stays missing");
        assert_eq!(f2.value(1), 2.0);
    }

    #[test]
    fn concat_joins_feature_columns_across_batch_boundaries() {
        let table = |ids: &[&str], name: &str, values: &[f64]| -> RecordBatch {
            RecordBatch::try_new(
                features_schema(&[name.to_string()]),
                vec![
                    Arc::new(StringArray::from(ids.to_vec())),
                    Arc::new(StringArray::from(vec!["c"; ids.len()])),
                    Arc::new(StringArray::from(vec![Some("train"); ids.len()])),
                    Arc::new(Float64Array::from(values.to_vec())),
                ],
            )
            .expect("batch")
        };
        let left: BatchReader = Box::new(RecordBatchIterator::new(
            [Ok(table(&["o1", "o2"], "x", &[1.0, 2.0])), Ok(table(&["o3"], "x", &[3.0]))],
            features_schema(&["x".to_string()]),
        ));
        let right: BatchReader = Box::new(RecordBatchIterator::new(
            [Ok(table(&["o1"], "x", &[10.0])), Ok(table(&["o2", "o3"], "x", &[20.0, 30.0]))],
            features_schema(&["x".to_string()]),
        ));
        let joined = ConcatFeatures::new(vec![left, right]).expect("joins");
        let schema = joined.schema();
        assert_eq!(schema.field(3).name(), "x");
        assert_eq!(schema.field(4).name(), "x#2", "a repeated name is told apart");
        let out: Vec<RecordBatch> = joined.collect::<Result<_, _>>().expect("reads");
        let out = arrow::compute::concat_batches(&schema, &out).expect("concat");
        let col = |c: usize| out.column(c).as_primitive::<Float64Type>().values().to_vec();
        assert_eq!((col(3), col(4)), (vec![1.0, 2.0, 3.0], vec![10.0, 20.0, 30.0]));

        let left: BatchReader = Box::new(RecordBatchIterator::new(
            [Ok(table(&["o1", "o2"], "x", &[1.0, 2.0]))],
            features_schema(&["x".to_string()]),
        ));
        let right: BatchReader = Box::new(RecordBatchIterator::new(
            [Ok(table(&["o1", "o9"], "y", &[1.0, 2.0]))],
            features_schema(&["y".to_string()]),
        ));
        let err = ConcatFeatures::new(vec![left, right])
            .expect("joins")
            .collect::<Result<Vec<_>, _>>()
            .expect_err("disagrees");
        assert!(err.to_string().contains("'o2' beside 'o9'"), "{err}");
    }
}
