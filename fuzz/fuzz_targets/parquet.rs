#![no_main]
//! Fuzzes the parquet parser; see `dfr_fuzz::parquet` for what is checked.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dfr_fuzz::parquet(data));
