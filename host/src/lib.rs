//! dfr's plugin host and pipeline engine: loading stage libraries through the SDK's C ABI
//! (discovery, checks, isolation in a worker process), chaining stages into fitted pipelines,
//! pipeline files, and the evaluation protocol's data side (splits and pivots).
//!
//! It sits above `dfr-core` (the panel model, resampling, importers) and below the application
//! library: nothing here knows about the workspace or the CLI (docs/architecture.md).

pub mod evaluation;
pub mod pipeline;
pub mod pipeline_file;
pub mod plugin_host;
pub mod protocol;
