//! Scoring a classifier's predictions (DESIGN.md 2.9): the SDK's one implementation, which the
//! host's experiments and the classifier plugins share.

pub use dfr_plugin_sdk::evaluation::*;
