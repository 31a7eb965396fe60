//! A shared library without the dfr entry symbol.

/// Some other exported function.
#[unsafe(no_mangle)]
pub extern "C" fn not_a_dfr_plugin() -> i32 {
    42
}
