//! A plugin that takes the whole process down — a read through a pointer into the null page
//! (SIGSEGV), or `abort` (SIGABRT) — in `apply`, which no `catch_unwind` can stop. In-process it
//! kills `dfr`; isolated (`--isolate`), the host reports the crash naming the plugin.

use dfr_plugin_sdk::serde_json::json;
use dfr_plugin_sdk::{
    BatchReader, ParamSpec, ParamType, Params, PluginMetadata, Stage, StageError, StageKind,
    TableKind,
};

struct Crasher {
    how: String,
}

impl Stage for Crasher {
    fn metadata() -> PluginMetadata {
        PluginMetadata {
            abi_version: dfr_plugin_sdk::abi::ABI_VERSION,
            name: "crasher".into(),
            version: "0.0.1".into(),
            kind: StageKind::Transform,
            description: "crashes on purpose".into(),
            input: TableKind::Panel,
            output: TableKind::Panel,
            fitted: false,
            parameters: vec![
                ParamSpec::new("how", ParamType::String, json!("segfault"), "how to crash")
                    .choices(&["segfault", "abort", "none"]),
            ],
        }
    }

    fn new(params: Params) -> Result<Self, StageError> {
        Ok(Crasher { how: params.str("how")?.to_string() })
    }

    fn apply(&mut self, input: BatchReader) -> Result<BatchReader, StageError> {
        match self.how.as_str() {
            "segfault" => {
                // An address in the null page, hidden from the optimiser: the read faults.
                let address = std::hint::black_box(8usize) as *const u64;
                // SAFETY: none — this is the bug the isolation tests need.
                let value = unsafe { std::ptr::read_volatile(address) };
                Err(StageError::Input(format!("unreachable: read {value}")))
            }
            "abort" => std::process::abort(),
            _ => Ok(input),
        }
    }
}

dfr_plugin_sdk::export_plugin!(Crasher);
