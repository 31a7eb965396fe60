//! Simulated robots, for the embedded demo and for tests that need no download.

pub mod mira;
pub mod session;

pub use mira::{MiraConfig, MiraSimulator};
pub use session::{MiraSession, SessionConfig, TrueSegment};
