//! Re-grouping a stream of long tables (panel or trends rows, sorted by object) so that every
//! batch holds whole objects: stages that work per object (miners, filters) can then process a
//! batch's objects independently — in parallel — without state across batches.

use arrow::array::{AsArray, RecordBatch};
use arrow::compute::{cast, concat_batches};
use arrow::datatypes::DataType;
use arrow::error::ArrowError;

use crate::BatchReader;

/// Batches of whole objects from a stream whose first column is `object_id` and whose rows are
/// grouped by object. An object split across input batches is joined; memory holds at most one
/// input batch plus one object.
pub struct WholeObjects {
    input: BatchReader,
    pending: Option<RecordBatch>,
    done: bool,
}

impl std::fmt::Debug for WholeObjects {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WholeObjects").field("done", &self.done).finish()
    }
}

impl WholeObjects {
    /// Wraps `input`.
    pub fn new(input: BatchReader) -> Self {
        WholeObjects { input, pending: None, done: false }
    }
}

impl Iterator for WholeObjects {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.done {
                return self.pending.take().map(Ok);
            }
            match self.input.next() {
                None => self.done = true,
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(batch)) if batch.num_rows() == 0 => {}
                Some(Ok(batch)) => {
                    let joined = match self.pending.take() {
                        Some(p) => match concat_batches(&batch.schema(), [&p, &batch]) {
                            Ok(j) => j,
                            Err(e) => return Some(Err(e)),
                        },
                        None => batch,
                    };
                    // Keep the last object back: it may continue in the next batch.
                    let ids = match cast(joined.column(0), &DataType::Utf8) {
                        Ok(ids) => ids,
                        Err(e) => return Some(Err(e)),
                    };
                    let ids = ids.as_string::<i32>();
                    let last = ids.value(joined.num_rows() - 1);
                    let mut cut = joined.num_rows();
                    while cut > 0 && ids.value(cut - 1) == last {
                        cut -= 1;
                    }
                    if cut == 0 {
                        self.pending = Some(joined);
                        continue;
                    }
                    self.pending = Some(joined.slice(cut, joined.num_rows() - cut));
                    return Some(Ok(joined.slice(0, cut)));
                }
            }
        }
    }
}

/// The row ranges `(start, end)` of the objects of a batch (runs of equal `object_id`).
pub fn object_ranges(batch: &RecordBatch) -> Result<Vec<(usize, usize)>, ArrowError> {
    let ids = cast(batch.column(0), &DataType::Utf8)?;
    let ids = ids.as_string::<i32>();
    let mut ranges = Vec::new();
    let mut start = 0;
    while start < batch.num_rows() {
        let mut end = start + 1;
        while end < batch.num_rows() && ids.value(end) == ids.value(start) {
            end += 1;
        }
        ranges.push((start, end));
        start = end;
    }
    Ok(ranges)
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{Int64Array, RecordBatchIterator, StringArray};
    use arrow::datatypes::{Field, Schema};

    use super::*;

    #[test]
    fn objects_split_across_batches_are_joined() {
        let schema = Arc::new(Schema::new(vec![
            Field::new("object_id", DataType::Utf8, false),
            Field::new("v", DataType::Int64, false),
        ]));
        let batch = |ids: &[&str], v: &[i64]| {
            RecordBatch::try_new(
                schema.clone(),
                vec![
                    Arc::new(StringArray::from(ids.to_vec())),
                    Arc::new(Int64Array::from(v.to_vec())),
                ],
            )
            .expect("batch")
        };
        let input = vec![
            batch(&["a", "a", "b"], &[1, 2, 3]),
            batch(&["b", "b"], &[4, 5]),
            batch(&["b", "c"], &[6, 7]),
        ];
        let reader: BatchReader =
            Box::new(RecordBatchIterator::new(input.into_iter().map(Ok), schema.clone()));
        let out: Vec<RecordBatch> =
            WholeObjects::new(reader).collect::<Result<_, _>>().expect("reads");
        let sizes: Vec<usize> = out.iter().map(RecordBatch::num_rows).collect();
        assert_eq!(sizes, vec![2, 4, 1], "a | b b b b | c");
        assert_eq!(object_ranges(&out[1]).expect("ranges"), vec![(0, 4)]);
    }
}
