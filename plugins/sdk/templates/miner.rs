//! `{{name}}`: a dfr miner (panel in, trends out), made by `dfr plugins new`.
//!
//! For every pair of numeric sensors (a, b), a before b in column order, and every object, it
//! writes at each reading t = 1 … L the scaled difference `scale · (x_t − y_t)` of the two
//! readings. Replace [`{{type}}::value`] (and the parameters) with your own method; the SDK
//! reads the objects, enumerates the pairs and builds the trends table.

use std::collections::VecDeque;

use dfr_plugin_sdk::abi::ABI_VERSION;
use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::panel::{Series, Split};
use dfr_plugin_sdk::serde_json::{Value, json};
use dfr_plugin_sdk::{
    BatchReader, FromParams, Keys, PanelObjects, ParamSpec, ParamType, Params, PluginMetadata,
    SensorPairs, Stage, StageError, StageKind, TableKind, TrendsBuilder, trends_schema,
};

/// The parameters, each declared once: the schema the host checks, and the typed values.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The factor applied to every value.
    pub scale: f64,
    /// The pairs to mine (`None`: every pair of numeric sensors).
    pub pairs: Option<Vec<(String, String)>>,
}

impl FromParams for Settings {
    fn specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::new("scale", ParamType::Float, json!(1.0), "factor applied to every value")
                .range(Some(0.0), None),
            ParamSpec::new("pairs", ParamType::List, Value::Null, "mine only these pairs, each \"a,b\""),
        ]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        Ok(Settings { scale: params.f64("scale")?, pairs: params.pairs("pairs")? })
    }
}

/// The miner.
#[derive(Debug)]
pub struct {{type}} {
    settings: Settings,
}

impl {{type}} {
    /// The value of a pair at one reading: `scale · (x − y)`; NaN (a missing reading) is
    /// written null.
    pub fn value(&self, x: f64, y: f64) -> f64 {
        self.settings.scale * (x - y)
    }
}

impl Stage for {{type}} {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: ABI_VERSION,
            name: "{{name}}".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Miner,
            description: "scaled difference of each sensor pair at every reading".into(),
            input: TableKind::Panel,
            output: TableKind::Trends,
            fitted: false,
            parameters: Settings::specs(),
        }
    }

    fn value_column() -> Option<&'static str> {
        Some("{{name}}")
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok({{type}} { settings: params.read()? })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let pairs = SensorPairs::resolve(&input.schema(), "pairs", self.settings.pairs.as_deref())?;
        let objects = PanelObjects::new(input)?;
        let miner = {{type}} { settings: self.settings.clone() };
        Ok(Box::new(Trends { objects: Some(objects), pairs, miner, out: TrendsBuilder::new(), ready: VecDeque::new() }))
    }
}

/// The output stream: one object at a time, a batch cut whenever enough rows are gathered.
struct Trends {
    objects: Option<PanelObjects>,
    pairs: SensorPairs,
    miner: {{type}},
    out: TrendsBuilder,
    ready: VecDeque<RecordBatch>,
}

impl Trends {
    fn step(&mut self) -> Result<(), ArrowError> {
        let Some(objects) = self.objects.as_mut() else { return Ok(()) };
        let Some(object) = objects.next() else {
            self.objects = None;
            if self.out.rows() > 0 {
                self.ready.push_back(self.out.finish()?);
            }
            return Ok(());
        };
        let object = object?;
        let keys = Keys { id: &object.id, label: &object.label, split: object.split.map(Split::as_str) };
        for p in 0..self.pairs.pairs.len() {
            let (i, j) = self.pairs.pairs[p];
            if let (Series::Continuous(x), Series::Continuous(y)) = (&object.series[i], &object.series[j]) {
                let values: Vec<f64> = x.iter().zip(y).map(|(&x, &y)| self.miner.value(x, y)).collect();
                let (a, b) = self.pairs.names(p);
                self.out.trend(keys, a, b, &values);
            }
        }
        if self.out.is_full() {
            self.ready.push_back(self.out.finish()?);
        }
        Ok(())
    }
}

impl Iterator for Trends {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(batch) = self.ready.pop_front() {
                return Some(Ok(batch));
            }
            self.objects.as_ref()?;
            if let Err(e) = self.step() {
                self.objects = None;
                return Some(Err(e));
            }
        }
    }
}

impl RecordBatchReader for Trends {
    fn schema(&self) -> SchemaRef {
        trends_schema()
    }
}

dfr_plugin_sdk::export_plugin!({{type}});

#[cfg(test)]
mod tests {
    use dfr_plugin_sdk::arrow::array::{Array, AsArray, RecordBatchIterator};
    use dfr_plugin_sdk::arrow::datatypes::{Float64Type, Int64Type};
    use dfr_plugin_sdk::panel::{PanelBatchBuilder, RecordedObject, SensorMeta};

    use super::*;

    #[test]
    fn every_pair_gets_the_scaled_difference_at_every_reading() {
        let sensors = [SensorMeta::continuous("x"), SensorMeta::continuous("y")];
        let mut panel = PanelBatchBuilder::new(&sensors);
        panel.push(&RecordedObject {
            id: "o1".into(),
            label: "lift".into(),
            split: Some(Split::Train),
            t: vec![0.0, 1.0, 2.0],
            series: vec![
                Series::Continuous(vec![1.0, 2.0, f64::NAN]),
                Series::Continuous(vec![0.5, 0.0, 1.0]),
            ],
        });
        let batch = panel.finish();
        let input: BatchReader = Box::new(RecordBatchIterator::new([Ok(batch)], panel.schema()));
        let mut miner = {{type}}::new(Params::of::<{{type}}>(json!({"scale": 2.0})).expect("valid")).expect("new");
        let out: Vec<RecordBatch> = miner.apply(input).expect("apply").collect::<Result<_, _>>().expect("reads");
        let trends = &out[0];
        TableKind::Trends.check_schema(&trends.schema()).expect("a trends table");
        let t = trends.column(5).as_primitive::<Int64Type>();
        let v = trends.column(6).as_primitive::<Float64Type>();
        assert_eq!(t.values().to_vec(), vec![1, 2, 3]);
        assert_eq!((v.value(0), v.value(1), v.is_null(2)), (1.0, 4.0, true));
    }
}
