//! The dfr plugin SDK: the C ABI ([`abi`], also as the C header `include/dfr_plugin.h`), plugin
//! metadata and parameter schemas ([`metadata`]) read typed through [`FromParams`], the
//! [`Stage`] trait a plugin author implements, and [`export_plugin!`], which turns a `Stage`
//! into a shared library's one C entry point. Beside them, what stages share: the panel model
//! ([`panel`]) and resampler ([`resample`]), the one reader of objects from batches
//! ([`ObjectReader`], [`PanelObjects`], [`TrendObjects`]), sensor pairs ([`pairs`]), the
//! builders of trends and features tables ([`output`]), and the crate template of
//! `dfr plugins new` ([`template`]).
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
pub mod classifier_table;
pub mod compact;
pub mod evaluation;
pub mod export;
pub mod metadata;
mod objects;
pub mod output;
pub mod pairs;
pub mod panel;
pub mod resample;
mod stage;
pub mod template;
mod trend_summary;

pub use arrow;
pub use compact::{
    CompactValues, LAYOUT_PARAM, TrendValues, TrendsLayout, compact_to_long, compact_trends_schema,
    long_trends, trend_values,
};
pub use metadata::{
    DEFAULT_VALUE_COLUMN, ParamSpec, ParamType, PluginMetadata, StageKind, TableKind,
    VALUE_COLUMN_KEY, features_schema, trends_schema, value_column,
};
pub use objects::{
    IdFingerprints, ObjectReader, ObjectRows, ObjectTrends, PanelObjects, Trend, TrendObjects,
    WholeObjects, object_ranges,
};
pub use output::{FeaturesBuilder, Keys, TrendsBuilder};
pub use pairs::{SensorPairs, parse_pair, parse_pairs};
pub use serde_json;
pub use stage::{BatchReader, FromParams, Params, Stage, StageError, train_rows};
pub use trend_summary::TrendSummary;

/// The prefix of every plugin library's file name, after the platform's `lib`.
pub const LIBRARY_PREFIX: &str = "dfr_plugin_";
