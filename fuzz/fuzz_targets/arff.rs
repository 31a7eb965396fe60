#![no_main]
//! Fuzzes the arff parser; see `dfr_fuzz::arff` for what is checked.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dfr_fuzz::arff(data));
