//! The crate template of `dfr plugins new` (being written).
