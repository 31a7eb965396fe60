//! The plugin host: loads stage libraries with libloading through the one versioned C entry
//! point of `dfr-plugin-sdk`, validates parameters before a plugin sees them and output schemas
//! before the host uses them, and finds plugins on the search path.

mod conformance;
mod discovery;
mod error;
pub mod isolated;
mod library;

pub use conformance::{CheckResult, check_plugin};
pub use discovery::{
    Discovery, FoundPlugin, RefusedPlugin, SearchDir, SearchOrigin, ShadowedPlugin, is_plugin_file,
    plugin_name_of, search_path,
};
pub use error::HostError;
pub use isolated::IsolatedStage;
pub use library::{PluginLibrary, PluginOutput, StageInstance, file_sha256};
