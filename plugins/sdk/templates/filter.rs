//! `{{name}}`: a dfr filter (trends in, trends out), made by `dfr plugins new`.
//!
//! It keeps the trends (object, pair) whose largest |value| reaches `theta` and drops the rest.
//! Replace [`{{type}}::keeps`] with your own rule; the SDK reads each object's trends.

use std::collections::VecDeque;

use dfr_plugin_sdk::abi::ABI_VERSION;
use dfr_plugin_sdk::arrow::array::{BooleanArray, RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::compute::filter_record_batch;
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, FromParams, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError,
    StageKind, TableKind, TrendObjects,
};

/// The parameters, each declared once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// The smallest largest |value| a kept trend has.
    pub theta: f64,
}

impl FromParams for Settings {
    fn specs() -> Vec<ParamSpec> {
        vec![ParamSpec::new("theta", ParamType::Float, json!(0.1), "keep trends whose max |value| reaches θ")
            .range(Some(0.0), None)]
    }

    fn from_params(params: &Params) -> Result<Self, StageError> {
        Ok(Settings { theta: params.f64("theta")? })
    }
}

/// The filter.
#[derive(Debug, Clone, Copy)]
pub struct {{type}} {
    settings: Settings,
}

impl {{type}} {
    /// Whether a trend with these values (by t, `None` missing) is kept.
    pub fn keeps(&self, values: &[Option<f64>]) -> bool {
        values.iter().flatten().any(|v| v.abs() >= self.settings.theta)
    }
}

impl Stage for {{type}} {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: ABI_VERSION,
            name: "{{name}}".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind: StageKind::Filter,
            description: "keeps the trends whose largest |value| reaches theta".into(),
            input: TableKind::Trends,
            output: TableKind::Trends,
            fitted: false,
            parameters: Settings::specs(),
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok({{type}} { settings: params.read()? })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        let objects = TrendObjects::new(input)?;
        Ok(Box::new(Kept { schema: objects.schema(), objects, filter: *self, ready: VecDeque::new() }))
    }
}

/// The output stream: each object's rows of the kept trends.
struct Kept {
    objects: TrendObjects,
    schema: SchemaRef,
    filter: {{type}},
    ready: VecDeque<RecordBatch>,
}

impl Iterator for Kept {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let object = match self.objects.next()? {
            Ok(o) => o,
            Err(e) => return Some(Err(e.into())),
        };
        let mut mask = vec![false; object.object.batch.num_rows()];
        for trend in object.trends.iter().filter(|t| self.filter.keeps(&t.values)) {
            trend.rows.iter().for_each(|&r| mask[r] = true);
        }
        self.ready.clear();
        Some(filter_record_batch(&object.object.batch, &BooleanArray::from(mask)))
    }
}

impl RecordBatchReader for Kept {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

dfr_plugin_sdk::export_plugin!({{type}});

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trend_is_kept_when_its_largest_magnitude_reaches_theta() {
        let f = {{type}}::new(Params::of::<{{type}}>(json!({"theta": 0.5})).expect("valid")).expect("new");
        assert!(f.keeps(&[Some(0.1), Some(-0.6)]));
        assert!(!f.keeps(&[Some(0.4), None]));
        assert!(!f.keeps(&[None]));
    }
}
