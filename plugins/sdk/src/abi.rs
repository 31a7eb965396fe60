//! The C ABI between the dfr host and a plugin library, version [`ABI_VERSION`].
//!
//! A plugin library exports one symbol, [`ENTRY_SYMBOL`] (`dfr_plugin_entry`), a function taking
//! nothing and returning a pointer to a static [`DfrPluginTable`] owned by the library. Every
//! struct here starts with its ABI version and its size in bytes; later versions only add fields
//! at the end, so a host reads the two leading `u32`s of any version safely and refuses a table
//! whose version it does not speak.
//!
//! Data crosses as Arrow C streams (`FFI_ArrowArrayStream`, the Arrow C Stream Interface);
//! nothing Rust-specific does. Memory is released by whoever allocated it: a struct the plugin
//! fills carries a `release` callback, and the host only ever calls that callback.

use std::ffi::{c_char, c_void};

use arrow::ffi_stream::FFI_ArrowArrayStream;

/// The ABI version this SDK speaks.
pub const ABI_VERSION: u32 = 1;

/// The name of the one symbol every plugin library exports (NUL-terminated).
pub const ENTRY_SYMBOL: &[u8] = b"dfr_plugin_entry\0";

/// The entry point's signature.
pub type EntryFn = unsafe extern "C" fn() -> *const DfrPluginTable;

/// A call succeeded.
pub const STATUS_OK: i32 = 0;
/// The plugin reported an error (the message says what).
pub const STATUS_ERROR: i32 = 1;
/// The arguments were invalid (bad parameters, bad state bytes).
pub const STATUS_INVALID_ARGUMENT: i32 = 2;
/// The plugin panicked; it is poisoned and refuses further calls.
pub const STATUS_PANIC: i32 = 3;
/// The plugin was poisoned by an earlier panic.
pub const STATUS_POISONED: i32 = 4;

/// An error from a plugin: a status and a message the plugin allocated.
///
/// The host passes a zeroed `DfrError` (see [`DfrError::empty`]); a failing call fills it. The
/// host reads `message` and then calls `release`, which frees what the plugin allocated.
#[repr(C)]
#[derive(Debug)]
pub struct DfrError {
    /// [`ABI_VERSION`] of the side that filled it.
    pub abi_version: u32,
    /// `size_of::<DfrError>()` of the side that filled it.
    pub struct_size: u32,
    /// One of the `STATUS_*` codes.
    pub status: i32,
    /// A NUL-terminated UTF-8 message, or null.
    pub message: *mut c_char,
    /// Frees `message`; null when there is nothing to free.
    pub release: Option<unsafe extern "C" fn(*mut DfrError)>,
}

impl DfrError {
    /// An empty error for the host to pass in.
    pub fn empty() -> Self {
        DfrError {
            abi_version: ABI_VERSION,
            struct_size: size_of::<DfrError>() as u32,
            status: STATUS_OK,
            message: std::ptr::null_mut(),
            release: None,
        }
    }
}

/// A byte buffer a plugin allocated (a fitted state), freed by its `release` callback.
#[repr(C)]
#[derive(Debug)]
pub struct DfrBytes {
    /// [`ABI_VERSION`] of the side that filled it.
    pub abi_version: u32,
    /// `size_of::<DfrBytes>()` of the side that filled it.
    pub struct_size: u32,
    /// The bytes, or null when `len` is 0.
    pub data: *mut u8,
    /// Their number.
    pub len: usize,
    /// Frees `data`; null when there is nothing to free.
    pub release: Option<unsafe extern "C" fn(*mut DfrBytes)>,
}

impl DfrBytes {
    /// An empty buffer for the host to pass in.
    pub fn empty() -> Self {
        DfrBytes {
            abi_version: ABI_VERSION,
            struct_size: size_of::<DfrBytes>() as u32,
            data: std::ptr::null_mut(),
            len: 0,
            release: None,
        }
    }
}

/// The function table a plugin library exposes, version 1.
///
/// A stage's life: `create` an instance from its parameters (JSON, already validated by the
/// host against the plugin's schema); for a fitted stage, `fit` it on a stream (it learns from
/// the rows whose `split` is `train`) and keep the state bytes, or `load_state` saved bytes; then
/// `apply` it to a stream, getting a stream back; finally `destroy` the instance. An output
/// stream owns everything it needs and may outlive the instance.
#[repr(C)]
#[derive(Debug)]
pub struct DfrPluginTable {
    /// The ABI version of this table: [`ABI_VERSION`] for this layout.
    pub abi_version: u32,
    /// `size_of::<DfrPluginTable>()` as the plugin was built.
    pub struct_size: u32,
    /// The plugin's metadata as NUL-terminated JSON, valid for the life of the library.
    pub metadata: unsafe extern "C" fn() -> *const c_char,
    /// Creates an instance from NUL-terminated JSON parameters, writing it to `out`.
    pub create: unsafe extern "C" fn(
        params: *const c_char,
        out: *mut *mut c_void,
        err: *mut DfrError,
    ) -> i32,
    /// Fits an instance on `input` (taking ownership of the stream), writing its state to `state`.
    pub fit: unsafe extern "C" fn(
        instance: *mut c_void,
        input: *mut FFI_ArrowArrayStream,
        state: *mut DfrBytes,
        err: *mut DfrError,
    ) -> i32,
    /// Restores an instance's fitted state from bytes `fit` produced (the host keeps them).
    pub load_state: unsafe extern "C" fn(
        instance: *mut c_void,
        data: *const u8,
        len: usize,
        err: *mut DfrError,
    ) -> i32,
    /// Applies an instance to `input` (taking ownership), writing the result stream to `out`.
    pub apply: unsafe extern "C" fn(
        instance: *mut c_void,
        input: *mut FFI_ArrowArrayStream,
        out: *mut FFI_ArrowArrayStream,
        err: *mut DfrError,
    ) -> i32,
    /// Frees an instance.
    pub destroy: unsafe extern "C" fn(instance: *mut c_void),
}

/// The two fields every version of every table starts with.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct VersionHeader {
    /// The ABI version.
    pub abi_version: u32,
    /// The struct's size in bytes.
    pub struct_size: u32,
}
