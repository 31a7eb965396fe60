//! The stock normaliser (DESIGN.md 2.1–2.3): resamples each object to T points, encodes
//! discrete sensors as `(i + 0.5) / k`, and min-max scales continuous sensors to [0, 1] with
//! the minimum and maximum fitted on the training rows (or on all rows in `whole` mode), applied
//! with clipping; a constant sensor maps to 0. Its fitted state is the per-sensor range.

use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::output::BATCH_ROWS;
use dfr_plugin_sdk::panel::{
    PanelBatchBuilder, RecordedObject, SensorKind, SensorMeta, Series, Split,
};
use dfr_plugin_sdk::resample::{MAX_TIMEPOINTS, ResampleMode, Resampler};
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
        let mut ranges: Vec<Option<Range>> = vec![None; sensors.len()];
        let mut any = false;
        let mut longest = 0;
        for object in objects {
            let object = object?;
            longest = longest.max(object.len());
            if self.fit_on == FitOn::Train && object.split != Some(Split::Train) {
                continue;
            }
            any = true;
            let object = self.resample(object)?;
            for (range, series) in ranges.iter_mut().zip(&object.series) {
                if let Series::Continuous(v) = series {
                    for &x in v.iter().filter(|x| x.is_finite()) {
                        let r = range.get_or_insert(Range { min: x, max: x });
                        r.min = r.min.min(x);
                        r.max = r.max.max(x);
                    }
                }
            }
        }
        // T is checked against the data here, where the data is first seen: beyond the
        // longest object it would only repeat readings.
        if let Some(r) = &self.resampler
            && any
        {
            r.check_longest(longest, "the input")?;
        }
        if !any {
            return Err(StageError::Input(match self.fit_on {
                FitOn::Train => "no rows have split = train to fit on (use mode = \"whole\" to fit on every row)".into(),
                FitOn::Whole => "the input has no objects to fit on".into(),
            }));
        }
        let state = NormaliserState {
            sensors: sensors
                .iter()
                .zip(ranges)
                .map(|(s, r)| {
                    let r = match s.kind {
                        SensorKind::Continuous => Some(r.unwrap_or(Range { min: 0.0, max: 0.0 })),
                        SensorKind::Discrete { .. } => None,
                    };
                    (s.name.clone(), r)
                })
                .collect(),
        };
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
        let mut object = self.resample(object)?;
        object.series = object
            .series
            .into_iter()
            .zip(sensors)
            .zip(&state.sensors)
            .map(|((series, sensor), (_, range))| match (series, &sensor.kind, range) {
                (Series::Continuous(v), _, Some(r)) => {
                    Series::Continuous(v.into_iter().map(|x| r.scale(x)).collect())
                }
                (Series::Discrete(v), SensorKind::Discrete { states }, _) => {
                    let k = states.len().max(1) as f64;
                    Series::Continuous(
                        v.into_iter()
                            .map(|s| s.map_or(f64::NAN, |i| (i as f64 + 0.5) / k))
                            .collect(),
                    )
                }
                (Series::Continuous(v), _, None) => Series::Continuous(v),
                (Series::Discrete(v), SensorKind::Continuous, _) => {
                    Series::Continuous(v.into_iter().map(|_| f64::NAN).collect())
                }
            })
            .collect();
        Ok(object)
    }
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
        let objects = PanelObjects::new(input)?;
        objects.require_declared_states()?;
        let sensors = objects.sensors().to_vec();
        let state = self.fit_objects(&sensors, objects)?;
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
        let builder = PanelBatchBuilder::new(&out_sensors);
        Ok(Box::new(NormalisedStream {
            normaliser: Normaliser {
                resampler: self.resampler,
                fit_on: self.fit_on,
                state: self.state.clone(),
            },
            source,
            sensors,
            schema: builder.schema(),
            builder,
            done: false,
        }))
    }
}

struct NormalisedStream {
    normaliser: Normaliser,
    source: PanelObjects,
    sensors: Vec<SensorMeta>,
    builder: PanelBatchBuilder,
    schema: SchemaRef,
    done: bool,
}

impl Iterator for NormalisedStream {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done && self.builder.rows() < BATCH_ROWS {
            let object = self.source.next().transpose().and_then(|object| {
                object.map(|o| self.normaliser.normalise(&self.sensors, o)).transpose()
            });
            match object {
                Ok(Some(o)) => self.builder.push(&o),
                Ok(None) => self.done = true,
                Err(e) => {
                    self.done = true;
                    return Some(Err(e.into()));
                }
            }
        }
        if self.builder.rows() == 0 {
            return None;
        }
        Some(Ok(self.builder.finish()))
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
}
