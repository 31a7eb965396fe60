//! The panel model (shared by the host and every plugin): objects (one recorded action instance each) with a class label, V sensors and a
//! time series per sensor, and its Arrow form `object_id, label, split, t, <sensor…>`.
//!
//! In memory an object is a [`RecordedObject`]: its readings in time order, one [`Series`] per
//! sensor. On disk and across plugin boundaries it is Arrow (one row per reading), with each
//! sensor's metadata (kind and ordered states) in the Arrow field metadata so that a Parquet file
//! carries everything needed to read it back.

use std::collections::HashMap;
use std::fmt;
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, Float64Array, Float64Builder, RecordBatch, StringBuilder,
};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use serde::{Deserialize, Serialize};

/// Column holding the object's identifier.
pub const OBJECT_ID: &str = "object_id";
/// Column holding the object's class label.
pub const LABEL: &str = "label";
/// Column holding the object's split (`train`, `test`, or null when not yet assigned).
pub const SPLIT: &str = "split";
/// Column holding the reading's time (as recorded; readings are kept in increasing `t`).
pub const T: &str = "t";

/// The columns every panel starts with, before its sensors.
pub const KEY_COLUMNS: [&str; 4] = [OBJECT_ID, LABEL, SPLIT, T];

/// Arrow field-metadata key naming a sensor's kind (`continuous` or `discrete`).
pub const META_KIND: &str = "dfr.kind";
/// Arrow field-metadata key holding a discrete sensor's ordered states as a JSON array.
pub const META_STATES: &str = "dfr.states";
/// Arrow schema-metadata key naming the table kind (`panel`, `trends`, `features`, …).
pub const META_TABLE: &str = "dfr.table";

/// Whether a sensor reads a quantity or one of a few states.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum SensorKind {
    /// A real-valued reading (a wheel velocity, a height, a distance).
    Continuous,
    /// One of `states`, in their declared order (the order the discrete encoding uses).
    Discrete {
        /// The states, in order.
        states: Vec<String>,
    },
}

impl SensorKind {
    /// `continuous` or `discrete`, as the catalog and the Arrow metadata spell it.
    pub fn name(&self) -> &'static str {
        match self {
            SensorKind::Continuous => "continuous",
            SensorKind::Discrete { .. } => "discrete",
        }
    }

    /// The ordered states of a discrete sensor, `None` for a continuous one.
    pub fn states(&self) -> Option<&[String]> {
        match self {
            SensorKind::Continuous => None,
            SensorKind::Discrete { states } => Some(states),
        }
    }
}

/// One sensor: its column name and kind.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensorMeta {
    /// The column name.
    pub name: String,
    /// Continuous or discrete with its states.
    #[serde(flatten)]
    pub kind: SensorKind,
}

impl SensorMeta {
    /// A continuous sensor.
    pub fn continuous(name: impl Into<String>) -> Self {
        SensorMeta { name: name.into(), kind: SensorKind::Continuous }
    }

    /// A discrete sensor with its ordered states.
    pub fn discrete<S: Into<String>>(
        name: impl Into<String>,
        states: impl IntoIterator<Item = S>,
    ) -> Self {
        SensorMeta {
            name: name.into(),
            kind: SensorKind::Discrete { states: states.into_iter().map(Into::into).collect() },
        }
    }

    /// The Arrow field of this sensor in a panel, with its kind and states as metadata.
    pub fn arrow_field(&self) -> Field {
        let mut meta = HashMap::from([(META_KIND.to_string(), self.kind.name().to_string())]);
        let data_type = match &self.kind {
            SensorKind::Continuous => DataType::Float64,
            SensorKind::Discrete { states } => {
                let json = serde_json::to_string(states).unwrap_or_else(|_| "[]".to_string());
                meta.insert(META_STATES.to_string(), json);
                DataType::Utf8
            }
        };
        Field::new(&self.name, data_type, true).with_metadata(meta)
    }
}

/// Which part of a protocol an object belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Fitted stages learn from these objects.
    Train,
    /// Held out: fitted stages are only applied to these.
    Test,
}

impl Split {
    /// `train` or `test`.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }

    /// Parses `train` or `test` (any case); `None` for anything else.
    pub fn parse(text: &str) -> Option<Split> {
        match text.trim().to_ascii_lowercase().as_str() {
            "train" => Some(Split::Train),
            "test" => Some(Split::Test),
            _ => None,
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The readings of one sensor over one object's time points.
#[derive(Debug, Clone, PartialEq)]
pub enum Series {
    /// Real values; a missing reading is NaN (non-finite values are never stored as readings).
    Continuous(Vec<f64>),
    /// Indices into the sensor's states; `None` is a missing reading.
    Discrete(Vec<Option<u32>>),
}

impl Series {
    /// Number of readings.
    pub fn len(&self) -> usize {
        match self {
            Series::Continuous(v) => v.len(),
            Series::Discrete(v) => v.len(),
        }
    }

    /// Whether the series has no readings.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether reading `i` is missing.
    pub fn is_missing(&self, i: usize) -> bool {
        match self {
            Series::Continuous(v) => !v[i].is_finite(),
            Series::Discrete(v) => v[i].is_none(),
        }
    }
}

/// One recorded action instance: its identity, label, split and readings in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedObject {
    /// The object's identifier, unique within its dataset.
    pub id: String,
    /// The class label (the action).
    pub label: String,
    /// The split, when the source assigns one.
    pub split: Option<Split>,
    /// The time of each reading, strictly increasing.
    pub t: Vec<f64>,
    /// One series per sensor, in the dataset's sensor order, each as long as `t`.
    pub series: Vec<Series>,
}

impl RecordedObject {
    /// Number of readings (the object's length L).
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether the object has no readings.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

/// Where one object of a [`PanelBatch`] is: its rows `start..end` and its split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PanelSpan {
    /// Its first row in the batch.
    pub start: usize,
    /// One past its last row.
    pub end: usize,
    /// Its split, when the source assigns one.
    pub split: Option<Split>,
}

impl PanelSpan {
    /// Number of readings (the object's length L).
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// Whether the object has no readings (never, for an object read from a panel).
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// A batch of whole objects of a panel stream, decoded column by column
/// ([`PanelObjects::next_batch`](crate::PanelObjects::next_batch)): what the same objects as
/// [`RecordedObject`]s hold, as slices of the batch's columns, for stages that work on columns
/// rather than on one object at a time (the normaliser) and should not allocate per object.
#[derive(Debug, Clone)]
pub struct PanelBatch {
    /// The input batch's key columns as text.
    pub(crate) keys: crate::objects::KeyColumns,
    /// The objects, in input order.
    pub(crate) spans: Vec<PanelSpan>,
    /// The time of every row of the objects.
    pub(crate) t: Vec<f64>,
    /// Per sensor, the readings of every row of the objects (indexed by row, as the spans).
    pub(crate) series: Vec<Series>,
}

impl PanelBatch {
    /// The objects, in input order.
    pub fn objects(&self) -> &[PanelSpan] {
        &self.spans
    }

    /// The number of rows of its objects.
    pub fn rows(&self) -> usize {
        self.spans.iter().map(PanelSpan::len).sum()
    }

    /// The identifier of `object` (one of [`objects`](Self::objects)).
    pub fn id(&self, object: &PanelSpan) -> &str {
        self.keys.ids.value(object.start)
    }

    /// The class label of `object`.
    pub fn label(&self, object: &PanelSpan) -> &str {
        self.keys.labels.value(object.start)
    }

    /// The times of `object`'s readings, in order.
    pub fn t(&self, object: &PanelSpan) -> &[f64] {
        &self.t[object.start..object.end]
    }

    /// The readings of continuous sensor `sensor` (its index among the sensors) for `object`
    /// (NaN: missing); `None` for a discrete sensor.
    pub fn continuous(&self, sensor: usize, object: &PanelSpan) -> Option<&[f64]> {
        match self.series.get(sensor)? {
            Series::Continuous(v) => Some(&v[object.start..object.end]),
            Series::Discrete(_) => None,
        }
    }

    /// The states of discrete sensor `sensor` for `object` (`None`: missing); `None` for a
    /// continuous sensor.
    pub fn discrete(&self, sensor: usize, object: &PanelSpan) -> Option<&[Option<u32>]> {
        match self.series.get(sensor)? {
            Series::Discrete(v) => Some(&v[object.start..object.end]),
            Series::Continuous(_) => None,
        }
    }

    /// Object `index` (of [`objects`](Self::objects)) as a [`RecordedObject`].
    ///
    /// # Panics
    /// If `index` is out of range.
    pub fn object(&self, index: usize) -> RecordedObject {
        let span = self.spans[index];
        let rows = span.start..span.end;
        RecordedObject {
            id: self.id(&span).to_string(),
            label: self.label(&span).to_string(),
            split: span.split,
            t: self.t[rows.clone()].to_vec(),
            series: self
                .series
                .iter()
                .map(|s| match s {
                    Series::Continuous(v) => Series::Continuous(v[rows.clone()].to_vec()),
                    Series::Discrete(v) => Series::Discrete(v[rows.clone()].to_vec()),
                })
                .collect(),
        }
    }
}

/// The Arrow schema of a panel with these sensors.
pub fn panel_schema(sensors: &[SensorMeta]) -> SchemaRef {
    let mut fields = vec![
        Field::new(OBJECT_ID, DataType::Utf8, false),
        Field::new(LABEL, DataType::Utf8, false),
        Field::new(SPLIT, DataType::Utf8, true),
        Field::new(T, DataType::Float64, false),
    ];
    fields.extend(sensors.iter().map(SensorMeta::arrow_field));
    let meta = HashMap::from([(META_TABLE.to_string(), "panel".to_string())]);
    Arc::new(Schema::new(fields).with_metadata(meta))
}

/// Reads the sensors' metadata back from a panel schema's fields (after the key columns).
///
/// A Utf8 sensor column without `dfr.states` metadata is discrete with no declared states yet;
/// the caller collects them from the data.
pub fn sensors_from_schema(schema: &Schema) -> Result<Vec<SensorMeta>, String> {
    let mut sensors = Vec::new();
    for field in schema.fields() {
        if KEY_COLUMNS.contains(&field.name().as_str()) {
            continue;
        }
        let meta = field.metadata();
        let kind = match field.data_type() {
            DataType::Utf8
            | DataType::LargeUtf8
            | DataType::Utf8View
            | DataType::Dictionary(..) => {
                let states = match meta.get(META_STATES) {
                    Some(json) => serde_json::from_str::<Vec<String>>(json).map_err(|e| {
                        format!("column '{}': bad {META_STATES} metadata: {e}", field.name())
                    })?,
                    None => Vec::new(),
                };
                SensorKind::Discrete { states }
            }
            dt if dt.is_numeric() => SensorKind::Continuous,
            other => {
                return Err(format!(
                    "column '{}' has type {other}, which is neither numeric nor text",
                    field.name()
                ));
            }
        };
        sensors.push(SensorMeta { name: field.name().clone(), kind });
    }
    Ok(sensors)
}

/// Collects objects into panel record batches of bounded size.
#[derive(Debug)]
pub struct PanelBatchBuilder {
    schema: SchemaRef,
    sensors: Vec<SensorMeta>,
    object_id: StringBuilder,
    label: StringBuilder,
    split: StringBuilder,
    t: Float64Builder,
    columns: Vec<SensorColumnBuilder>,
    rows: usize,
}

#[derive(Debug)]
enum SensorColumnBuilder {
    Continuous(Float64Builder),
    Discrete(StringBuilder),
}

impl PanelBatchBuilder {
    /// A builder for a panel with these sensors.
    pub fn new(sensors: &[SensorMeta]) -> Self {
        let columns = sensors
            .iter()
            .map(|s| match s.kind {
                SensorKind::Continuous => SensorColumnBuilder::Continuous(Float64Builder::new()),
                SensorKind::Discrete { .. } => SensorColumnBuilder::Discrete(StringBuilder::new()),
            })
            .collect();
        PanelBatchBuilder {
            schema: panel_schema(sensors),
            sensors: sensors.to_vec(),
            object_id: StringBuilder::new(),
            label: StringBuilder::new(),
            split: StringBuilder::new(),
            t: Float64Builder::new(),
            columns,
            rows: 0,
        }
    }

    /// The schema of the batches this builder makes.
    pub fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }

    /// Rows buffered since the last [`finish`](Self::finish).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Appends every reading of `object` as a row.
    ///
    /// # Panics
    /// If the object's series do not match the builder's sensors (a programming error: sources
    /// build objects from the same sensor list).
    pub fn push(&mut self, object: &RecordedObject) {
        assert_eq!(object.series.len(), self.sensors.len(), "object has the wrong sensor count");
        let split = object.split.map(Split::as_str);
        for i in 0..object.len() {
            self.object_id.append_value(&object.id);
            self.label.append_value(&object.label);
            self.split.append_option(split);
            self.t.append_value(object.t[i]);
        }
        for ((builder, series), sensor) in
            self.columns.iter_mut().zip(&object.series).zip(&self.sensors)
        {
            match (builder, series) {
                (SensorColumnBuilder::Continuous(b), Series::Continuous(v)) => {
                    for &x in v {
                        b.append_option(x.is_finite().then_some(x));
                    }
                }
                (SensorColumnBuilder::Discrete(b), Series::Discrete(v)) => {
                    let states = sensor.kind.states().unwrap_or(&[]);
                    for x in v {
                        b.append_option(x.and_then(|i| states.get(i as usize)));
                    }
                }
                _ => panic!("series kind does not match sensor '{}'", sensor.name),
            }
        }
        self.rows += object.len();
    }

    /// The buffered rows as one batch; the builder is empty afterwards.
    pub fn finish(&mut self) -> RecordBatch {
        let mut arrays: Vec<ArrayRef> = vec![
            Arc::new(self.object_id.finish()),
            Arc::new(self.label.finish()),
            Arc::new(self.split.finish()),
            Arc::new(self.t.finish()),
        ];
        for column in &mut self.columns {
            arrays.push(match column {
                SensorColumnBuilder::Continuous(b) => Arc::new(b.finish()),
                SensorColumnBuilder::Discrete(b) => Arc::new(b.finish()),
            });
        }
        self.rows = 0;
        RecordBatch::try_new(self.schema.clone(), arrays)
            .expect("panel builder columns match the panel schema")
    }
}

/// Reads a continuous column of a batch as f64 (nulls and non-finite values become NaN).
pub fn column_as_f64(array: &dyn Array) -> Option<Vec<f64>> {
    let cast = arrow::compute::cast(array, &DataType::Float64).ok()?;
    let values: &Float64Array = cast.as_primitive_opt()?;
    Some(
        (0..values.len())
            .map(|i| if values.is_null(i) { f64::NAN } else { values.value(i) })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn object(id: &str) -> RecordedObject {
        RecordedObject {
            id: id.into(),
            label: "lift".into(),
            split: Some(Split::Train),
            t: vec![0.0, 1.0, 2.0],
            series: vec![
                Series::Continuous(vec![1.0, f64::NAN, 3.0]),
                Series::Discrete(vec![Some(1), None, Some(0)]),
            ],
        }
    }

    fn sensors() -> Vec<SensorMeta> {
        vec![SensorMeta::continuous("height"), SensorMeta::discrete("gripper", ["open", "closed"])]
    }

    #[test]
    fn builder_writes_rows_with_nulls_and_states() {
        let mut b = PanelBatchBuilder::new(&sensors());
        b.push(&object("a"));
        b.push(&object("b"));
        let batch = b.finish();
        assert_eq!(batch.num_rows(), 6);
        let height = batch.column(4).as_primitive::<arrow::datatypes::Float64Type>();
        assert!(height.is_null(1));
        assert_eq!(height.value(2), 3.0);
        let gripper = batch.column(5).as_string::<i32>();
        assert_eq!(gripper.value(0), "closed");
        assert!(gripper.is_null(1));
        assert_eq!(gripper.value(2), "open");
        let back = sensors_from_schema(&batch.schema()).expect("schema reads back");
        assert_eq!(back, sensors());
    }
}
