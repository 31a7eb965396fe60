//! A plugin that panics — in `apply` itself, or while its output stream is read — so the host's
//! tests can prove the panic is caught at the boundary and reported, naming the plugin.

use dfr_plugin_sdk::arrow::array::{RecordBatch, RecordBatchReader};
use dfr_plugin_sdk::arrow::datatypes::SchemaRef;
use dfr_plugin_sdk::arrow::error::ArrowError;
use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind,
};

struct Panicky {
    in_stream: bool,
}

struct PanickingStream(SchemaRef);

impl Iterator for PanickingStream {
    type Item = Result<RecordBatch, ArrowError>;
    fn next(&mut self) -> Option<Self::Item> {
        panic!("deliberate panic while streaming");
    }
}

impl RecordBatchReader for PanickingStream {
    fn schema(&self) -> SchemaRef {
        self.0.clone()
    }
}

impl Stage for Panicky {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "panicky".into(),
            version: "0.0.1".into(),
            kind: StageKind::Transform,
            description: "panics on purpose".into(),
            input: TableKind::Panel,
            output: TableKind::Panel,
            fitted: false,
            parameters: vec![
                ParamSpec::new("where", ParamType::String, json!("apply"), "where to panic")
                    .choices(&["apply", "stream"]),
            ],
        }
    }
    fn new(params: Params) -> Result<Self, StageError> {
        Ok(Panicky { in_stream: params.str("where")? == "stream" })
    }
    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        if self.in_stream {
            return Ok(Box::new(PanickingStream(input.schema())));
        }
        panic!("deliberate panic in apply");
    }
}

dfr_plugin_sdk::export_plugin!(Panicky);
