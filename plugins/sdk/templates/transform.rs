//! `{{name}}`: a dfr transform (panel in, panel out), made by `dfr plugins new`.
//!
//! It multiplies every continuous reading by `factor` and passes discrete sensors through.
//! Replace [`{{type}}::transform`] with your own; the SDK reads the objects and builds the panel.

use dfr_plugin_sdk::abi::ABI_VERSION;
use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::panel::{PanelBatchBuilder, RecordedObject, Series};
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, FromParams, PanelObjects, ParamSpec, ParamType, Params, PluginMetadata, Stage,
    StageError, StageKind, TableKind,
};

/// Objects per output batch.
const OBJECTS_PER_BATCH: usize = 256;

/// The parameters, each declared once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// The factor applied to continuous readings.
    pub factor: f64,
}

impl FromParams for Settings {
    fn specs() -> Vec<ParamSpec> {
        vec![ParamSpec::new("factor", ParamType::Float, json!(1.0), "factor applied to continuous readings")]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        Ok(Settings { factor: params.f64("factor")? })
    }
}

/// The transform.
#[derive(Debug, Clone, Copy)]
pub struct {{type}} {
    settings: Settings,
}

impl {{type}} {
    /// One object transformed.
    pub fn transform(&self, mut object: RecordedObject) -> RecordedObject {
        for series in &mut object.series {
            if let Series::Continuous(v) = series {
                v.iter_mut().for_each(|x| *x *= self.settings.factor);
            }
        }
        object
    }
}

impl Stage for {{type}} {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: ABI_VERSION,
            name: "{{name}}".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Transform,
            description: "multiplies continuous readings by a factor".into(),
            input: TableKind::Panel,
            output: TableKind::Panel,
            fitted: false,
            parameters: Settings::specs(),
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok({{type}} { settings: params.read()? })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let objects = PanelObjects::new(input)?;
        let builder = PanelBatchBuilder::new(objects.sensors());
        Ok(Box::new(Transformed { objects, builder, stage: *self }))
    }
}

/// The output stream.
struct Transformed {
    objects: PanelObjects,
    builder: PanelBatchBuilder,
    stage: {{type}},
}

impl Iterator for Transformed {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        for _ in 0..OBJECTS_PER_BATCH {
            match self.objects.next() {
                Some(Ok(object)) => self.builder.push(&self.stage.transform(object)),
                Some(Err(e)) => return Some(Err(e.into())),
                None => break,
            }
        }
        (self.builder.rows() > 0).then(|| Ok(self.builder.finish()))
    }
}

impl RecordBatchReader for Transformed {
    fn schema(&self) -> SchemaRef {
        self.builder.schema()
    }
}

dfr_plugin_sdk::export_plugin!({{type}});

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn continuous_readings_are_scaled() {
        let stage = {{type}}::new(Params::of::<{{type}}>(json!({"factor": 2.0})).expect("valid")).expect("new");
        let object = RecordedObject {
            id: "o".into(),
            label: "c".into(),
            split: None,
            t: vec![0.0, 1.0],
            series: vec![Series::Continuous(vec![1.0, -0.5]), Series::Discrete(vec![Some(0), None])],
        };
        let out = stage.transform(object);
        assert_eq!(out.series[0], Series::Continuous(vec![2.0, -1.0]));
        assert_eq!(out.series[1], Series::Discrete(vec![Some(0), None]));
    }
}
