//! Simulated robots, for the embedded demo and for tests that need no download.

pub mod mira;

pub use mira::{MiraConfig, MiraSimulator};
