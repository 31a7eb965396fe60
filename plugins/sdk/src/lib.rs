//! The dfr plugin SDK: the C ABI ([`abi`]), plugin metadata and parameter schemas
//! ([`metadata`]), the [`Stage`] trait a plugin author implements, and [`export_plugin!`],
//! which turns a `Stage` into a shared library's one C entry point.
//!
//! ```ignore
//! struct MyMiner { /* … */ }
//! impl dfr_plugin_sdk::Stage for MyMiner { /* metadata, new, apply */ }
//! dfr_plugin_sdk::export_plugin!(MyMiner);
//! ```
//!
//! Build the crate as a `cdylib` with `panic = "unwind"` (the default); the library's file name
//! must start with `dfr_plugin_` (`libdfr_plugin_mine.so`) for the host to consider it.

pub mod abi;
pub mod evaluation;
pub mod export;
pub mod metadata;
mod objects;
mod stage;
mod trend_summary;

pub use arrow;
pub use metadata::{
    ParamSpec, ParamType, PluginMetadata, StageKind, TableKind, features_schema, trends_schema,
};
pub use objects::{WholeObjects, object_ranges};
pub use serde_json;
pub use stage::{BatchReader, Params, Stage, StageError, train_rows};
pub use trend_summary::TrendSummary;

/// The prefix of every plugin library's file name, after the platform's `lib`.
pub const LIBRARY_PREFIX: &str = "dfr_plugin_";
