//! Resampling each object to T time points (DESIGN.md 2.1). The resampler lives in the plugin
//! SDK (`dfr_plugin_sdk::resample`) so that the normaliser plugin needs only the SDK; this
//! module re-exports it for the host's callers (`dfr mine`'s dry run, the pipeline checks).

pub use dfr_plugin_sdk::resample::*;
