#![no_main]
//! Fuzzes the pipeline parser; see `dfr_fuzz::pipeline` for what is checked.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dfr_fuzz::pipeline(data));
