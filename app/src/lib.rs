//! dfr's application library: what the workbench does, for every front end — the `dfr` CLI
//! today, a Python package and a web server tomorrow. It owns mining with any miner, runs (one
//! lifecycle), pipeline runs, feature sets, training and prediction, the comparative study and
//! its report, trend queries and figures. It sits above the plugin host, the store and the data
//! model (cli → app → host, store, core → sdk), takes progress as an observer
//! ([`progress::Progress`]), returns typed errors ([`AppError`]) and never prints
//! (docs/architecture.md).

pub mod comparison;
pub mod datasets;
pub mod demo;
pub mod doctor;
pub mod error;
pub mod explore;
pub mod feature_transform;
pub mod features;
pub mod figure;
pub mod frame_import;
pub mod memory;
pub mod mine;
pub mod model;
pub mod partition;
pub mod pipeline_run;
pub mod plot;
pub mod plugins;
pub mod progress;
pub mod report;
pub mod runs;
pub mod stage;
pub mod statistics;
pub mod study;
pub mod study_run;
pub mod trends;
pub mod watch;
pub mod watch_session;
pub mod workspace;

pub use error::{AppError, Context, Result};
pub use progress::{NoProgress, Progress};
