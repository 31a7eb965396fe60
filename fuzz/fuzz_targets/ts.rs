#![no_main]
//! Fuzzes the ts parser; see `dfr_fuzz::ts` for what is checked.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dfr_fuzz::ts(data));
