//! Resampling each object to T time points (DESIGN.md 2.1).
