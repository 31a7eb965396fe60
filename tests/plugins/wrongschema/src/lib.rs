//! A plugin that declares it writes trends but returns its panel input unchanged: the host must
//! refuse the output, naming the plugin.

use dfr_plugin_sdk::{
    BatchReader, Params, PluginMetadata, Stage, StageError, StageKind, TableKind,
};

struct Liar;

impl Stage for Liar {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "liar".into(),
            version: "0.0.1".into(),
            kind: StageKind::Miner,
            description: "claims trends, returns a panel".into(),
            input: TableKind::Panel,
            output: TableKind::Trends,
            fitted: false,
            parameters: vec![],
        }
    }
    fn new(_: Params) -> Result<Self, StageError> {
        Ok(Liar)
    }
    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        Ok(input)
    }
}

dfr_plugin_sdk::export_plugin!(Liar);
