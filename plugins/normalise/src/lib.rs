//! The stock normaliser (DESIGN.md 2.1–2.3): resamples each object to T points, encodes
//! discrete sensors as `(i + 0.5) / k`, and min-max scales continuous sensors to [0, 1] with
//! the minimum and maximum fitted on the training rows (or on all rows in `whole` mode), applied
//! with clipping; a constant sensor maps to 0. Its fitted state is the per-sensor range.

use std::sync::Arc;

use dfr_plugin_sdk::arrow::array::{
    ArrayRef, Float64Array, RecordBatch, RecordBatchReader, StringBuilder,
};
use dfr_plugin_sdk::arrow::buffer::{BooleanBuffer, NullBuffer};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::output::BATCH_ROWS;
use dfr_plugin_sdk::panel::{
    PanelBatch, PanelSpan, RecordedObject, SensorKind, SensorMeta, Series, Split, panel_schema,
};
use dfr_plugin_sdk::resample::{MAX_TIMEPOINTS, ResampleMode, ResamplePlan, Resampler};
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, FromParams, PanelObjects, ParamSpec, ParamType, Params, PluginMetadata, Stage,
    StageError, StageKind, TableKind,
};
use serde::{Deserialize, Serialize};

/// The range of one continuous sensor (None for discrete sensors, which are encoded instead).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Range {
    /// Smallest value seen when fitting.
    pub min: f64,
    /// Largest value seen when fitting.
    pub max: f64,
}

impl Range {
    /// `x` scaled to [0, 1] and clipped; a constant sensor maps to 0.
    pub fn scale(&self, x: f64) -> f64 {
        if !x.is_finite() {
            return f64::NAN;
        }
        if self.max.partial_cmp(&self.min) != Some(std::cmp::Ordering::Greater) {
            return 0.0;
        }
        let span = self.max - self.min;
        let share = if span.is_finite() {
            (x - self.min) / span
        } else {
            // Readings near ±f64::MAX: the span overflows, but half of it does not (halving is
            // exact), and the share is the same.
            (x / 2.0 - self.min / 2.0) / (self.max / 2.0 - self.min / 2.0)
        };
        share.clamp(0.0, 1.0)
    }
}

/// The fitted state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormaliserState {
    /// One entry per sensor, in column order: its name and, for continuous ones, the range.
    pub sensors: Vec<(String, Option<Range>)>,
}

/// Whether ranges are fitted on the training rows or on every row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitOn {
    /// Rows whose split is `train` (what a classifier's protocol needs).
    Train,
    /// All rows (the paper's setting for mining without a classifier).
    Whole,
}

/// The normaliser stage.
#[derive(Debug)]
pub struct Normaliser {
    resampler: Option<Resampler>,
    fit_on: FitOn,
    state: Option<NormaliserState>,
}

/// The normaliser's parameters, each declared once (see [`FromParams`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormaliseParams {
    /// The resampler (`None`: `timepoints = 0`, every reading kept).
    pub resampler: Option<Resampler>,
    /// Where the ranges are fitted.
    pub fit_on: FitOn,
}

impl FromParams for NormaliseParams {
    fn specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::new(
                "timepoints",
                ParamType::Int,
                json!(10),
                &format!(
                    "T, points per object: 2 to the longest object's readings, at most \
                     {MAX_TIMEPOINTS} (0: keep every reading)"
                ),
            )
            .range(Some(0.0), Some(MAX_TIMEPOINTS as f64)),
            ParamSpec::new(
                "resample",
                ParamType::String,
                json!("pick"),
                "how the T points are taken",
            )
            .choices(&["pick", "interpolate", "mean"]),
            ParamSpec::new(
                "mode",
                ParamType::String,
                json!("train"),
                "fit the ranges on the train rows or on all rows",
            )
            .choices(&["train", "whole"]),
        ]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        let mode: ResampleMode = params.parse("resample")?;
        let resampler = match params.usize("timepoints")? {
            0 => None,
            t => Some(Resampler::new(t, mode)?),
        };
        let fit_on = if params.str("mode")? == "whole" { FitOn::Whole } else { FitOn::Train };
        Ok(NormaliseParams { resampler, fit_on })
    }
}

/// The ranges being fitted, one object at a time, in input order (the order matters for
/// nothing but is kept: every fit sees the values as the same sequence of `min`/`max` steps).
struct Fitting {
    fit_on: FitOn,
    ranges: Vec<Option<Range>>,
    any: bool,
    longest: usize,
}

impl Fitting {
    fn new(fit_on: FitOn, sensors: usize) -> Self {
        Fitting { fit_on, ranges: vec![None; sensors], any: false, longest: 0 }
    }

    /// Whether an object of `len` readings and split `split` is fitted on (it counts towards
    /// the longest object either way).
    fn takes(&mut self, len: usize, split: Option<Split>) -> bool {
        self.longest = self.longest.max(len);
        if self.fit_on == FitOn::Train && split != Some(Split::Train) {
            return false;
        }
        self.any = true;
        true
    }

    /// One (resampled) value of continuous sensor `k`.
    fn value(range: &mut Option<Range>, x: f64) {
        if x.is_finite() {
            let r = range.get_or_insert(Range { min: x, max: x });
            r.min = r.min.min(x);
            r.max = r.max.max(x);
        }
    }

    /// The state, once every object is seen: T checked against the longest object, and an
    /// error if nothing was fitted on.
    fn finish(
        self,
        sensors: &[SensorMeta],
        resampler: Option<&Resampler>,
    ) -> Result<NormaliserState, StageError> {
        // T is checked against the data here, where the data is first seen: beyond the
        // longest object it would only repeat readings.
        if let Some(r) = resampler
            && self.any
        {
            r.check_longest(self.longest, "the input")?;
        }
        if !self.any {
            return Err(StageError::Input(match self.fit_on {
                FitOn::Train => "no rows have split = train to fit on (use mode = \"whole\" to fit on every row)".into(),
                FitOn::Whole => "the input has no objects to fit on".into(),
            }));
        }
        Ok(NormaliserState {
            sensors: sensors
                .iter()
                .zip(self.ranges)
                .map(|(s, r)| {
                    let r = match s.kind {
                        SensorKind::Continuous => Some(r.unwrap_or(Range { min: 0.0, max: 0.0 })),
                        SensorKind::Discrete { .. } => None,
                    };
                    (s.name.clone(), r)
                })
                .collect(),
        })
    }
}

/// The resampling plan of the last object length seen (the objects of a panel mostly share
/// one length, or come in runs of one).
struct Plans {
    resampler: Resampler,
    last: Option<ResamplePlan>,
}

impl Plans {
    /// The plan for an object of `len` readings (`id`, with `sensors` sensors, for the error
    /// when the plan's memory cannot be had).
    fn get(&mut self, len: usize, id: &str, sensors: usize) -> Result<&ResamplePlan, StageError> {
        if self.last.as_ref().is_none_or(|p| p.len() != len) {
            let t = self.resampler.timepoints();
            let plan = self.resampler.plan(len).map_err(|e| {
                StageError::InvalidArgument(format!(
                    "object '{id}': cannot hold {t} time points × {sensors} sensors in memory \
                     ({e}); use a smaller timepoints"
                ))
            })?;
            self.last = Some(plan);
        }
        self.last.as_ref().ok_or_else(|| StageError::InvalidArgument("no plan".into()))
    }
}

impl Normaliser {
    fn resample(&self, object: RecordedObject) -> Result<RecordedObject, StageError> {
        match &self.resampler {
            Some(r) => r.resample(&object),
            None => Ok(object),
        }
    }

    /// Fits the ranges on `objects`, a panel's objects with these sensors.
    pub fn fit_objects(
        &mut self,
        sensors: &[SensorMeta],
        objects: impl IntoIterator<Item = Result<RecordedObject, StageError>>,
    ) -> Result<NormaliserState, StageError> {
        let mut fitting = Fitting::new(self.fit_on, sensors.len());
        for object in objects {
            let object = object?;
            if !fitting.takes(object.len(), object.split) {
                continue;
            }
            let object = self.resample(object)?;
            for (range, series) in fitting.ranges.iter_mut().zip(&object.series) {
                if let Series::Continuous(v) = series {
                    v.iter().for_each(|&x| Fitting::value(range, x));
                }
            }
        }
        let state = fitting.finish(sensors, self.resampler.as_ref())?;
        self.state = Some(state.clone());
        Ok(state)
    }

    /// Fits the ranges on a panel's objects read batch by batch: the same ranges as
    /// [`fit_objects`](Self::fit_objects) on the same objects, bit for bit, without an
    /// allocation per object (each object's T points are taken from the batch's columns
    /// through one resampling plan per object length).
    pub fn fit_batches(
        &mut self,
        sensors: &[SensorMeta],
        mut batches: impl FnMut() -> Option<Result<PanelBatch, StageError>>,
    ) -> Result<NormaliserState, StageError> {
        let mut fitting = Fitting::new(self.fit_on, sensors.len());
        let mut plans = self.resampler.map(|resampler| Plans { resampler, last: None });
        while let Some(batch) = batches() {
            let batch = batch?;
            for span in batch.objects() {
                if !fitting.takes(span.len(), span.split) {
                    continue;
                }
                let plan = match plans.as_mut() {
                    Some(plans) => Some(plans.get(span.len(), batch.id(span), sensors.len())?),
                    None => None,
                };
                for (k, range) in fitting.ranges.iter_mut().enumerate() {
                    let Some(v) = batch.continuous(k, span) else { continue };
                    match plan {
                        Some(plan) => plan.each_continuous(v, |x| Fitting::value(range, x)),
                        None => v.iter().for_each(|&x| Fitting::value(range, x)),
                    }
                }
            }
        }
        let state = fitting.finish(sensors, self.resampler.as_ref())?;
        self.state = Some(state.clone());
        Ok(state)
    }

    /// One object normalised: resampled, discrete sensors encoded, continuous ones scaled.
    pub fn normalise(
        &self,
        sensors: &[SensorMeta],
        object: RecordedObject,
    ) -> Result<RecordedObject, StageError> {
        let state = self
            .state
            .as_ref()
            .ok_or_else(|| StageError::InvalidArgument("the normaliser is not fitted".into()))?;
        let encodings = encodings(sensors, state);
        let mut object = self.resample(object)?;
        object.series = object
            .series
            .into_iter()
            .zip(&encodings)
            .map(|(series, encoding)| {
                Series::Continuous(match series {
                    Series::Continuous(v) => v.into_iter().map(|x| encoding.value(x)).collect(),
                    Series::Discrete(v) => v.into_iter().map(|s| encoding.state(s)).collect(),
                })
            })
            .collect();
        Ok(object)
    }
}

/// How one sensor's readings become normalised values.
#[derive(Debug, Clone, Copy)]
enum Encoding {
    /// A continuous sensor scaled into its fitted range.
    Scale(Range),
    /// A continuous sensor without a range (kept as read).
    Keep,
    /// A discrete sensor of `k` states: state i is `(i + 0.5) / k` (a continuous reading of
    /// it, which a panel never holds, is scaled if the state has a range, else kept).
    States(f64, Option<Range>),
}

impl Encoding {
    /// A continuous reading, normalised.
    fn value(self, x: f64) -> f64 {
        match self {
            Encoding::Scale(r) | Encoding::States(_, Some(r)) => r.scale(x),
            Encoding::Keep | Encoding::States(_, None) => x,
        }
    }

    /// A discrete reading, normalised (missing where a continuous one is declared).
    fn state(self, s: Option<u32>) -> f64 {
        match self {
            Encoding::States(k, _) => s.map_or(f64::NAN, |i| (i as f64 + 0.5) / k),
            _ => f64::NAN,
        }
    }
}

/// Each sensor's encoding under `state`.
fn encodings(sensors: &[SensorMeta], state: &NormaliserState) -> Vec<Encoding> {
    sensors
        .iter()
        .zip(&state.sensors)
        .map(|(sensor, (_, range))| match (&sensor.kind, range) {
            (SensorKind::Discrete { states }, r) => {
                Encoding::States(states.len().max(1) as f64, *r)
            }
            (SensorKind::Continuous, Some(r)) => Encoding::Scale(*r),
            (SensorKind::Continuous, None) => Encoding::Keep,
        })
        .collect()
}

impl Stage for Normaliser {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "normalise".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Transform,
            description: "resample to T points, encode discrete sensors (i + 0.5) / k, min-max \
                          scale continuous sensors fitted on the training rows"
                .into(),
            input: TableKind::Panel,
            output: TableKind::Panel,
            fitted: true,
            parameters: NormaliseParams::specs(),
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        let NormaliseParams { resampler, fit_on } = params.read()?;
        Ok(Normaliser { resampler, fit_on, state: None })
    }

    fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, StageError> {
        let mut objects = PanelObjects::new(input)?;
        objects.require_declared_states()?;
        let sensors = objects.sensors().to_vec();
        let state = self.fit_batches(&sensors, || objects.next_batch())?;
        serde_json::to_vec(&state).map_err(|e| StageError::InvalidArgument(e.to_string()))
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), StageError> {
        let state: NormaliserState = serde_json::from_slice(state)
            .map_err(|e| StageError::InvalidArgument(format!("not a normaliser state: {e}")))?;
        self.state = Some(state);
        Ok(())
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let source = PanelObjects::new(input)?;
        source.require_declared_states()?;
        let sensors = source.sensors().to_vec();
        let state = self.state.as_ref().ok_or_else(|| {
            StageError::InvalidArgument(
                "the normaliser must be fitted (or its state loaded) before apply".into(),
            )
        })?;
        let names: Vec<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
        let fitted: Vec<&str> = state.sensors.iter().map(|(n, _)| n.as_str()).collect();
        if names != fitted {
            return Err(StageError::Input(format!(
                "the input's sensors ({}) are not those the normaliser was fitted on ({})",
                names.join(", "),
                fitted.join(", ")
            )));
        }
        let out_sensors: Vec<SensorMeta> =
            sensors.iter().map(|s| SensorMeta::continuous(&s.name)).collect();
        Ok(Box::new(NormalisedStream {
            encodings: encodings(&sensors, state),
            plans: self.resampler.map(|resampler| Plans { resampler, last: None }),
            source,
            current: None,
            schema: panel_schema(&out_sensors),
            out: Columns::new(sensors.len()),
            states: Vec::new(),
            done: false,
        }))
    }
}

/// The normalised panel, batch by batch: each input batch's objects are resampled and
/// encoded column by column into the output's columns (no allocation per object), and a
/// batch is cut once it holds [`BATCH_ROWS`] rows, at an object's end — the batches
/// [`PanelBatchBuilder`](dfr_plugin_sdk::panel::PanelBatchBuilder) would make of the same
/// objects normalised one by one ([`Normaliser::normalise`]), value for value and null for null.
struct NormalisedStream {
    encodings: Vec<Encoding>,
    /// `None`: every reading is kept (T = 0).
    plans: Option<Plans>,
    source: PanelObjects,
    /// The input batch being normalised and its next object.
    current: Option<(PanelBatch, usize)>,
    schema: SchemaRef,
    out: Columns,
    /// Working memory for one discrete sensor's resampled states.
    states: Vec<Option<u32>>,
    done: bool,
}

/// The output batch being built.
struct Columns {
    object_id: StringBuilder,
    label: StringBuilder,
    split: StringBuilder,
    t: Vec<f64>,
    /// Per sensor: its values, 0 under a null (as Arrow's builder writes them), and whether
    /// each is valid (finite).
    values: Vec<(Vec<f64>, Vec<bool>)>,
    rows: usize,
}

impl Columns {
    fn new(sensors: usize) -> Self {
        let mut columns = Columns {
            object_id: StringBuilder::new(),
            label: StringBuilder::new(),
            split: StringBuilder::new(),
            t: Vec::new(),
            values: (0..sensors).map(|_| (Vec::new(), Vec::new())).collect(),
            rows: 0,
        };
        columns.reserve();
        columns
    }

    /// Room for a batch's rows (a batch ends past [`BATCH_ROWS`] by at most one object; a
    /// longer one grows the columns once more).
    fn reserve(&mut self) {
        let rows = BATCH_ROWS + BATCH_ROWS / 8;
        self.t.reserve(rows);
        for (values, valid) in &mut self.values {
            values.reserve(rows);
            valid.reserve(rows);
        }
    }

    /// Appends `x` to sensor column `values` (null unless finite).
    fn push(values: &mut (Vec<f64>, Vec<bool>), x: f64) {
        let finite = x.is_finite();
        values.0.push(if finite { x } else { 0.0 });
        values.1.push(finite);
    }

    /// The columns as a batch of `schema`; the columns are empty afterwards.
    fn finish(&mut self, schema: &SchemaRef) -> Result<RecordBatch, ArrowError> {
        let mut arrays: Vec<ArrayRef> = vec![
            Arc::new(self.object_id.finish()),
            Arc::new(self.label.finish()),
            Arc::new(self.split.finish()),
            Arc::new(Float64Array::from(std::mem::take(&mut self.t))),
        ];
        for (values, valid) in &mut self.values {
            let valid = std::mem::take(valid);
            let nulls =
                valid.iter().any(|v| !v).then(|| NullBuffer::new(BooleanBuffer::from(valid)));
            arrays.push(Arc::new(Float64Array::new(std::mem::take(values).into(), nulls)));
        }
        self.rows = 0;
        self.reserve();
        RecordBatch::try_new(schema.clone(), arrays)
    }
}

impl NormalisedStream {
    /// Normalises object `span` of `batch` into the output columns.
    fn object(&mut self, batch: &PanelBatch, span: &PanelSpan) -> Result<(), StageError> {
        let out = &mut self.out;
        let id = batch.id(span);
        let plan = match self.plans.as_mut() {
            Some(plans) => Some(plans.get(span.len(), id, self.encodings.len())?),
            None => None,
        };
        let rows = plan.map_or(span.len(), ResamplePlan::timepoints);
        let (label, split) = (batch.label(span), span.split.map(Split::as_str));
        for _ in 0..rows {
            out.object_id.append_value(id);
            out.label.append_value(label);
            out.split.append_option(split);
        }
        match plan {
            Some(_) => out.t.extend((0..rows).map(|j| j as f64)),
            None => out.t.extend_from_slice(batch.t(span)),
        }
        for (k, (encoding, column)) in self.encodings.iter().zip(&mut out.values).enumerate() {
            if let Some(v) = batch.continuous(k, span) {
                match plan {
                    Some(plan) => {
                        plan.each_continuous(v, |x| Columns::push(column, encoding.value(x)));
                    }
                    None => v.iter().for_each(|&x| Columns::push(column, encoding.value(x))),
                }
            } else if let Some(v) = batch.discrete(k, span) {
                let v = match plan {
                    Some(plan) => {
                        self.states.clear();
                        plan.discrete(v, &mut self.states);
                        &self.states[..]
                    }
                    None => v,
                };
                v.iter().for_each(|&s| Columns::push(column, encoding.state(s)));
            }
        }
        out.rows += rows;
        Ok(())
    }

    /// Normalises objects until the output holds [`BATCH_ROWS`] rows or the input ends.
    fn fill(&mut self) -> Result<(), StageError> {
        while !self.done && self.out.rows < BATCH_ROWS {
            if let Some((batch, next)) = self.current.take()
                && next < batch.objects().len()
            {
                let span = batch.objects()[next];
                let result = self.object(&batch, &span);
                self.current = Some((batch, next + 1));
                result?;
                continue;
            }
            match self.source.next_batch() {
                Some(batch) => self.current = Some((batch?, 0)),
                None => self.done = true,
            }
        }
        Ok(())
    }
}

impl Iterator for NormalisedStream {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Err(e) = self.fill() {
            self.done = true;
            return Some(Err(e.into()));
        }
        if self.out.rows == 0 {
            return None;
        }
        Some(self.out.finish(&self.schema))
    }
}

impl RecordBatchReader for NormalisedStream {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!(Normaliser);

#[cfg(test)]
mod tests {
    #[test]
    fn ranges_near_the_largest_double_still_scale() {
        let r = Range { min: -1e308, max: 1e308 };
        assert_eq!(r.scale(-1e308), 0.0);
        assert_eq!(r.scale(0.0), 0.5);
        assert_eq!(r.scale(1e308), 1.0);
        assert_eq!(r.scale(f64::MAX), 1.0, "clipped");
        let ordinary = Range { min: -5.0, max: -1.0 };
        assert_eq!(ordinary.scale(-3.0), 0.5);
        assert_eq!(Range { min: 2.0, max: 2.0 }.scale(2.0), 0.0, "a constant sensor maps to 0");
    }

    use super::*;
    use dfr_plugin_sdk::panel::PanelBatchBuilder;

    fn sensors() -> Vec<SensorMeta> {
        vec![SensorMeta::continuous("v"), SensorMeta::discrete("g", ["open", "half", "closed"])]
    }

    fn object(id: &str, split: Split, v: Vec<f64>, g: Vec<Option<u32>>) -> RecordedObject {
        RecordedObject {
            id: id.into(),
            label: "x".into(),
            split: Some(split),
            t: (0..v.len()).map(|i| i as f64).collect(),
            series: vec![Series::Continuous(v), Series::Discrete(g)],
        }
    }

    /// Objects as the normaliser reads them.
    fn each(
        objects: Vec<RecordedObject>,
    ) -> impl Iterator<Item = Result<RecordedObject, StageError>> {
        objects.into_iter().map(Ok)
    }

    fn normaliser(mode: &str) -> Normaliser {
        let params = json!({"timepoints": 0, "mode": mode});
        Normaliser::new(Params::of::<Normaliser>(params).expect("valid")).expect("valid")
    }

    #[test]
    fn fits_on_train_rows_and_clips_the_rest() {
        let mut n = normaliser("train");
        let train = object("a", Split::Train, vec![-2.0, 2.0], vec![Some(0), Some(2)]);
        let test = object("b", Split::Test, vec![-10.0, 0.0], vec![Some(1), None]);
        let state =
            n.fit_objects(&sensors(), each(vec![train.clone(), test.clone()])).expect("fits");
        assert_eq!(
            state.sensors[0].1,
            Some(Range { min: -2.0, max: 2.0 }),
            "test rows are not seen"
        );
        let out = n.normalise(&sensors(), test).expect("normalises");
        assert_eq!(
            out.series[0],
            Series::Continuous(vec![0.0, 0.5]),
            "negative values scale; below-range clips to 0"
        );
        match &out.series[1] {
            Series::Continuous(v) => {
                assert!((v[0] - 0.5).abs() < 1e-12, "state 1 of 3 → 1.5/3");
                assert!(v[1].is_nan());
            }
            other => panic!("{other:?}"),
        }
        let out = n.normalise(&sensors(), train).expect("normalises");
        match &out.series[1] {
            Series::Continuous(v) => assert_eq!(v, &vec![0.5 / 3.0, 2.5 / 3.0]),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn constant_sensor_maps_to_zero_and_whole_mode_sees_everything() {
        let mut n = normaliser("whole");
        let a = object("a", Split::Train, vec![3.0, 3.0], vec![Some(0), Some(0)]);
        let b = object("b", Split::Test, vec![3.0, 3.0], vec![Some(0), Some(0)]);
        n.fit_objects(&sensors(), each(vec![a, b.clone()])).expect("fits");
        let out = n.normalise(&sensors(), b).expect("normalises");
        assert_eq!(out.series[0], Series::Continuous(vec![0.0, 0.0]));
    }

    #[test]
    fn t_beyond_the_longest_object_or_the_limit_is_refused() {
        let with = |t: i64| {
            let params = json!({"timepoints": t, "mode": "whole"});
            Normaliser::new(Params::of::<Normaliser>(params)?)
        };
        let e = with(10_000_000_000).expect_err("above the limit").to_string();
        assert!(e.contains("above its maximum 1000000"), "{e}");
        assert!(with(-3).is_err());
        // Objects of 2 and 3 readings: T = 3 fits, T = 4 only repeats readings.
        let objects = || {
            each(vec![
                object("a", Split::Train, vec![1.0, 2.0], vec![Some(0), Some(1)]),
                object("b", Split::Test, vec![1.0, 2.0, 3.0], vec![None, None, None]),
            ])
        };
        with(3).expect("valid").fit_objects(&sensors(), objects()).expect("T = 3 fits");
        let e = with(4)
            .expect("valid")
            .fit_objects(&sensors(), objects())
            .expect_err("T = 4")
            .to_string();
        assert!(e.contains("timepoints is 4") && e.contains("has 3 readings"), "{e}");
    }

    #[test]
    fn fit_and_apply_read_and_write_panel_batches() {
        use dfr_plugin_sdk::arrow::array::{Array, AsArray, RecordBatchIterator};
        use dfr_plugin_sdk::arrow::datatypes::Float64Type;
        let objects = [
            object("a", Split::Train, vec![-2.0, 0.0, 2.0], vec![Some(0), None, Some(2)]),
            object("b", Split::Test, vec![4.0, 1.0, -8.0], vec![Some(1), Some(1), Some(1)]),
        ];
        let batch = || {
            let mut builder = PanelBatchBuilder::new(&sensors());
            objects.iter().for_each(|o| builder.push(o));
            let batch = builder.finish();
            let schema = batch.schema();
            Box::new(RecordBatchIterator::new([Ok(batch)], schema)) as BatchReader
        };
        let mut n = normaliser("train");
        let state = n.fit(batch()).expect("fits");
        let mut restored = normaliser("train");
        restored.load_state(&state).expect("loads");
        let out: Vec<RecordBatch> =
            restored.apply(batch()).expect("applies").collect::<Result<_, _>>().expect("reads");
        assert_eq!(out.len(), 1);
        TableKind::Panel.check_schema(&out[0].schema()).expect("a panel");
        let v: Vec<f64> = out[0].column(4).as_primitive::<Float64Type>().values().to_vec();
        assert_eq!(v, vec![0.0, 0.5, 1.0, 1.0, 0.75, 0.0], "fitted on a, clipped for b");
        let g = out[0].column(5).as_primitive::<Float64Type>();
        assert_eq!((g.value(0), g.is_null(1), g.value(3)), (0.5 / 3.0, true, 1.5 / 3.0));
    }

    #[test]
    fn no_train_rows_is_an_error() {
        let mut n = normaliser("train");
        let objects = each(vec![object("b", Split::Test, vec![1.0], vec![None])]);
        let e = n.fit_objects(&sensors(), objects).expect_err("nothing to fit on");
        assert!(e.to_string().contains("split = train"), "{e}");
    }

    /// Objects of lengths 1 to 40 with missing and non-finite readings, some train, some
    /// test, some without a split.
    fn varied_objects(n: usize) -> Vec<RecordedObject> {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        (0..n)
            .map(|o| {
                let len = 1 + (next() % 40) as usize;
                let v = (0..len)
                    .map(|_| match next() % 17 {
                        0 => f64::NAN,
                        1 => f64::INFINITY,
                        2 => -0.0,
                        r => (r as f64 - 8.0) * 1.37 + (next() % 1000) as f64 / 999.0,
                    })
                    .collect();
                let g = (0..len).map(|_| (next() % 4).checked_sub(1).map(|s| s as u32)).collect();
                let split = match o % 5 {
                    0 => None,
                    1 => Some(Split::Test),
                    _ => Some(Split::Train),
                };
                RecordedObject {
                    id: format!("o{o}"),
                    label: format!("c{}", o % 3),
                    split,
                    t: (0..len).map(|i| i as f64 * 0.5).collect(),
                    series: vec![Series::Continuous(v), Series::Discrete(g)],
                }
            })
            .collect()
    }

    #[test]
    fn batches_normalise_bit_for_bit_as_objects_do() {
        use dfr_plugin_sdk::arrow::array::RecordBatchIterator;
        let objects = varied_objects(7000);
        // Input batches that cut objects, as a Parquet reader's do.
        let input = || {
            let mut builder = PanelBatchBuilder::new(&sensors());
            objects.iter().for_each(|o| builder.push(o));
            let all = builder.finish();
            let schema = all.schema();
            let batches: Vec<RecordBatch> = (0..all.num_rows())
                .step_by(997)
                .map(|at| all.slice(at, 997.min(all.num_rows() - at)))
                .collect();
            Box::new(RecordBatchIterator::new(batches.into_iter().map(Ok), schema)) as BatchReader
        };
        for (timepoints, resample) in
            [(0, "pick"), (2, "pick"), (10, "pick"), (7, "interpolate"), (10, "mean"), (33, "mean")]
        {
            for mode in ["train", "whole"] {
                let params = json!({"timepoints": timepoints, "resample": resample, "mode": mode});
                let new = || {
                    Normaliser::new(Params::of::<Normaliser>(params.clone()).expect("valid"))
                        .expect("valid")
                };
                let case = format!("T = {timepoints}, {resample}, {mode}");
                let mut by_objects = new();
                let want = by_objects
                    .fit_objects(&sensors(), objects.iter().cloned().map(Ok))
                    .expect("fits");
                let mut by_batches = new();
                let state = by_batches.fit(input()).expect("fits");
                let got: NormaliserState = serde_json::from_slice(&state).expect("a state");
                let bits = |s: &NormaliserState| {
                    s.sensors
                        .iter()
                        .map(|(_, r)| r.map(|r| (r.min.to_bits(), r.max.to_bits())))
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&got), bits(&want), "{case}");

                let out_sensors = vec![SensorMeta::continuous("v"), SensorMeta::continuous("g")];
                let mut builder = PanelBatchBuilder::new(&out_sensors);
                let mut expected = Vec::new();
                for o in &objects {
                    builder.push(&by_objects.normalise(&sensors(), o.clone()).expect("normalises"));
                    if builder.rows() >= BATCH_ROWS {
                        expected.push(builder.finish());
                    }
                }
                if builder.rows() > 0 {
                    expected.push(builder.finish());
                }
                let out: Vec<RecordBatch> = by_batches
                    .apply(input())
                    .expect("applies")
                    .collect::<Result<_, _>>()
                    .expect("reads");
                assert_eq!(out.len(), expected.len(), "{case}");
                for (a, b) in out.iter().zip(&expected) {
                    assert_eq!(a.schema(), b.schema(), "{case}");
                    for (x, y) in a.columns().iter().zip(b.columns()) {
                        assert_eq!(x.to_data(), y.to_data(), "{case}");
                        // Value bits too (to_data compares floats by value).
                        let (x, y) = (x.to_data(), y.to_data());
                        assert_eq!(x.buffers(), y.buffers(), "{case}");
                        assert_eq!(x.nulls(), y.nulls(), "{case}");
                    }
                }
            }
        }
    }
}
