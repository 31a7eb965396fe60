//! A plugin built for another ABI version (99): the host must refuse it, naming both versions.

use dfr_plugin_sdk::abi::DfrPluginTable;
use dfr_plugin_sdk::{
    BatchReader, Params, PluginMetadata, Stage, StageError, StageKind, TableKind,
};

struct Future;

impl Stage for Future {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: 99,
            name: "future".into(),
            version: "9.0.0".into(),
            kind: StageKind::Miner,
            description: "speaks a future ABI".into(),
            input: TableKind::Panel,
            output: TableKind::Trends,
            fitted: false,
            parameters: vec![],
        }
    }
    fn new(_: Params) -> Result<Self, StageError> {
        Ok(Future)
    }
    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        Ok(input)
    }
}

unsafe extern "C" fn metadata() -> *const std::ffi::c_char {
    c"{}".as_ptr()
}

/// The entry point, with a table that claims ABI version 99.
#[unsafe(no_mangle)]
pub extern "C" fn dfr_plugin_entry() -> *const DfrPluginTable {
    static TABLE: DfrPluginTable = DfrPluginTable {
        abi_version: 99,
        struct_size: size_of::<DfrPluginTable>() as u32,
        metadata,
        create: dfr_plugin_sdk::export::create::<Future>,
        fit: dfr_plugin_sdk::export::fit::<Future>,
        load_state: dfr_plugin_sdk::export::load_state::<Future>,
        apply: dfr_plugin_sdk::export::apply::<Future>,
        destroy: dfr_plugin_sdk::export::destroy::<Future>,
    };
    &TABLE
}
