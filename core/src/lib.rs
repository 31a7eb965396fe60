//! dfr's core: the panel data model, resampling, the importers and the MIRA simulator.
//!
//! Everything here is plain Rust over Arrow, with no knowledge of the workspace or the CLI, so
//! that each piece is unit-tested on its own.

pub mod atomic;
pub mod digest;
pub mod error;
pub mod fault;
pub mod panel;
pub mod resample;
pub mod simulator;
pub mod sources;
pub mod trends;

pub use error::{Location, SourceError};
pub use panel::{RecordedObject, SensorKind, SensorMeta, Series, Split};
pub use sources::{Format, ImportOptions, PanelSource};
