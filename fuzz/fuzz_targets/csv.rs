#![no_main]
//! Fuzzes the csv parser; see `dfr_fuzz::csv` for what is checked.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dfr_fuzz::csv(data));
