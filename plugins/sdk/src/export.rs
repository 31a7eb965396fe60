//! The plugin side of the ABI: generic `extern "C"` functions over a [`Stage`], which
//! [`export_plugin!`](crate::export_plugin) puts in the library's static table.
//!
//! Every entry point runs inside `catch_unwind`: a panic becomes a [`STATUS_PANIC`] error with
//! the panic's message and poisons the plugin (every later call is refused with
//! [`STATUS_POISONED`]), so no unwind ever crosses into the host. Output readers are wrapped in
//! [`PanicSafeReader`] before they become C streams, because `FFI_ArrowArrayStream`'s callbacks
//! do not catch panics themselves.

use std::ffi::{CStr, CString, c_char, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

use arrow::array::{RecordBatch, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use arrow::ffi_stream::{FFI_ArrowArrayStream, RecordBatchStreamReader};
use serde_json::{Map, Value};

use crate::abi::{
    ABI_VERSION, DfrBytes, DfrError, STATUS_ERROR, STATUS_INVALID_ARGUMENT, STATUS_OK,
    STATUS_PANIC, STATUS_POISONED,
};
use crate::stage::{BatchReader, Params, Stage, StageError};

/// Set once any entry point of this library panicked; each library links its own copy.
static POISONED: AtomicBool = AtomicBool::new(false);

/// The message of a caught panic.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".to_string()
    }
}

unsafe extern "C" fn release_error(err: *mut DfrError) {
    if err.is_null() {
        return;
    }
    // SAFETY: `err` was filled by `set_error` below, so `message` came from `CString::into_raw`.
    unsafe {
        let err = &mut *err;
        if !err.message.is_null() {
            drop(CString::from_raw(err.message));
        }
        err.message = std::ptr::null_mut();
        err.release = None;
    }
}

/// Fills the host's error struct (if it gave one) with a status and message.
fn set_error(err: *mut DfrError, status: i32, message: &str) -> i32 {
    if !err.is_null() {
        let text = CString::new(message.replace('\0', " ")).unwrap_or_default();
        // SAFETY: the host passes a valid, writable `DfrError` (or null, checked above).
        unsafe {
            err.write(DfrError {
                abi_version: ABI_VERSION,
                struct_size: size_of::<DfrError>() as u32,
                status,
                message: text.into_raw(),
                release: Some(release_error),
            });
        }
    }
    status
}

thread_local! {
    /// Where the last panic on this thread happened, recorded by the quiet hook.
    static PANIC_LOCATION: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Replaces this library's panic hook (each plugin links its own std) with one that records the
/// location instead of printing to the user's terminal: the panic reaches the user as the
/// host's error message, once.
fn install_quiet_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            let location = info.location().map(|l| format!("{}:{}", l.file(), l.line()));
            PANIC_LOCATION.with(|p| *p.borrow_mut() = location);
        }));
    });
}

/// The message of a panic caught on this thread, with its location when recorded.
fn describe_panic(payload: &(dyn std::any::Any + Send)) -> String {
    let message = panic_message(payload);
    match PANIC_LOCATION.with(|p| p.borrow_mut().take()) {
        Some(location) => format!("{message} (at {location})"),
        None => message,
    }
}

/// Runs `body` with panics caught and poisoning applied.
fn guard(err: *mut DfrError, body: impl FnOnce() -> Result<(), StageError>) -> i32 {
    install_quiet_hook();
    if POISONED.load(Ordering::SeqCst) {
        return set_error(err, STATUS_POISONED, "the plugin is poisoned by an earlier panic");
    }
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => STATUS_OK,
        Ok(Err(StageError::InvalidArgument(m))) => set_error(err, STATUS_INVALID_ARGUMENT, &m),
        Ok(Err(e)) => set_error(err, STATUS_ERROR, &e.to_string()),
        Err(payload) => {
            POISONED.store(true, Ordering::SeqCst);
            let message = format!("the plugin panicked: {}", describe_panic(payload.as_ref()));
            set_error(err, STATUS_PANIC, &message)
        }
    }
}

/// The metadata JSON, computed once per library.
///
/// # Safety
/// Called by the host through the table; `cell` is the library's own static.
pub unsafe fn metadata_json<S: Stage>(cell: &'static OnceLock<CString>) -> *const c_char {
    cell.get_or_init(|| {
        let json = catch_unwind(metadata_value::<S>)
            .ok()
            .and_then(Result::ok)
            .and_then(|v| serde_json::to_string(&v).ok())
            .unwrap_or_else(|| "{}".to_string());
        CString::new(json).unwrap_or_default()
    })
    .as_ptr()
}

/// The metadata JSON of stage `S`: its [`PluginMetadata`](crate::PluginMetadata) with the
/// [`value_column`](crate::VALUE_COLUMN_KEY) it names, if any.
pub fn metadata_value<S: Stage>() -> Result<Value, serde_json::Error> {
    let mut value = serde_json::to_value(S::metadata())?;
    if let (Some(name), Value::Object(map)) = (S::value_column(), &mut value) {
        map.insert(crate::VALUE_COLUMN_KEY.to_string(), Value::String(name.to_string()));
    }
    Ok(value)
}

/// `create` for stage `S`.
///
/// # Safety
/// `params` is a NUL-terminated string and `out` a writable pointer, as the ABI says.
pub unsafe extern "C" fn create<S: Stage>(
    params: *const c_char,
    out: *mut *mut c_void,
    err: *mut DfrError,
) -> i32 {
    guard(err, || {
        if params.is_null() || out.is_null() {
            return Err(StageError::InvalidArgument("create: null argument".into()));
        }
        // SAFETY: the host passes a NUL-terminated string.
        let text = unsafe { CStr::from_ptr(params) }
            .to_str()
            .map_err(|_| StageError::InvalidArgument("parameters are not UTF-8".into()))?;
        let values: Map<String, Value> = serde_json::from_str(text).map_err(|e| {
            StageError::InvalidArgument(format!("parameters are not a JSON object: {e}"))
        })?;
        // The host has checked them already; checking again here fills in the defaults for
        // any caller and keeps `Stage::new` from ever seeing an invalid value.
        let values = S::metadata().resolve_params(&values).map_err(StageError::InvalidArgument)?;
        let stage = S::new(Params::new(values))?;
        // SAFETY: `out` is writable (checked non-null).
        unsafe { out.write(Box::into_raw(Box::new(stage)).cast()) };
        Ok(())
    })
}

/// Takes ownership of the host's input stream.
///
/// # Safety
/// `input` points to a valid, unreleased stream.
unsafe fn take_input(input: *mut FFI_ArrowArrayStream) -> Result<BatchReader, StageError> {
    if input.is_null() {
        return Err(StageError::InvalidArgument("null input stream".into()));
    }
    // SAFETY: guaranteed by the caller; `from_raw` moves the stream out, leaving it released.
    let reader = unsafe { RecordBatchStreamReader::from_raw(input) }?;
    Ok(Box::new(reader))
}

/// `fit` for stage `S`.
///
/// # Safety
/// `instance` came from `create::<S>`; the pointers are valid, as the ABI says.
pub unsafe extern "C" fn fit<S: Stage>(
    instance: *mut c_void,
    input: *mut FFI_ArrowArrayStream,
    state: *mut DfrBytes,
    err: *mut DfrError,
) -> i32 {
    guard(err, || {
        if instance.is_null() || state.is_null() {
            return Err(StageError::InvalidArgument("fit: null argument".into()));
        }
        // SAFETY: `instance` is a live `S` made by `create::<S>`.
        let stage = unsafe { &mut *instance.cast::<S>() };
        let reader = unsafe { take_input(input) }?;
        let bytes = stage.fit(reader)?.into_boxed_slice();
        let len = bytes.len();
        let data = Box::into_raw(bytes).cast::<u8>();
        // SAFETY: `state` is writable (checked non-null).
        unsafe {
            state.write(DfrBytes {
                abi_version: ABI_VERSION,
                struct_size: size_of::<DfrBytes>() as u32,
                data,
                len,
                release: Some(release_bytes),
            });
        }
        Ok(())
    })
}

unsafe extern "C" fn release_bytes(bytes: *mut DfrBytes) {
    if bytes.is_null() {
        return;
    }
    // SAFETY: filled by `fit` above from a boxed slice of exactly `len` bytes.
    unsafe {
        let b = &mut *bytes;
        if !b.data.is_null() {
            drop(Box::from_raw(std::ptr::slice_from_raw_parts_mut(b.data, b.len)));
        }
        b.data = std::ptr::null_mut();
        b.len = 0;
        b.release = None;
    }
}

/// `load_state` for stage `S`.
///
/// # Safety
/// `instance` came from `create::<S>`; `data` holds `len` readable bytes.
pub unsafe extern "C" fn load_state<S: Stage>(
    instance: *mut c_void,
    data: *const u8,
    len: usize,
    err: *mut DfrError,
) -> i32 {
    guard(err, || {
        if instance.is_null() || (data.is_null() && len > 0) {
            return Err(StageError::InvalidArgument("load_state: null argument".into()));
        }
        // SAFETY: as documented.
        let stage = unsafe { &mut *instance.cast::<S>() };
        let bytes =
            if len == 0 { &[][..] } else { unsafe { std::slice::from_raw_parts(data, len) } };
        stage.load_state(bytes)
    })
}

/// `apply` for stage `S`.
///
/// # Safety
/// `instance` came from `create::<S>`; the pointers are valid, as the ABI says.
pub unsafe extern "C" fn apply<S: Stage>(
    instance: *mut c_void,
    input: *mut FFI_ArrowArrayStream,
    out: *mut FFI_ArrowArrayStream,
    err: *mut DfrError,
) -> i32 {
    guard(err, || {
        if instance.is_null() || out.is_null() {
            return Err(StageError::InvalidArgument("apply: null argument".into()));
        }
        // SAFETY: as documented.
        let stage = unsafe { &mut *instance.cast::<S>() };
        let reader = unsafe { take_input(input) }?;
        let output = stage.apply(reader)?;
        let stream = FFI_ArrowArrayStream::new(Box::new(PanicSafeReader::new(output)));
        // SAFETY: `out` is writable (checked non-null).
        unsafe { out.write(stream) };
        Ok(())
    })
}

/// `destroy` for stage `S`.
///
/// # Safety
/// `instance` came from `create::<S>` and is not used again.
pub unsafe extern "C" fn destroy<S: Stage>(instance: *mut c_void) {
    if instance.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: as documented.
        drop(unsafe { Box::from_raw(instance.cast::<S>()) });
    }));
}

/// A reader whose panics become errors (and poison the plugin), for use behind a C stream.
pub struct PanicSafeReader {
    inner: Option<BatchReader>,
    schema: SchemaRef,
    poisons: bool,
}

impl std::fmt::Debug for PanicSafeReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PanicSafeReader").field("schema", &self.schema).finish()
    }
}

impl PanicSafeReader {
    /// Wraps a plugin's reader: a panic poisons the plugin.
    pub fn new(inner: BatchReader) -> Self {
        let schema = inner.schema();
        PanicSafeReader { inner: Some(inner), schema, poisons: true }
    }

    /// Wraps the host's own reader: a panic becomes an error but poisons nothing (the host's
    /// copy of this SDK must not refuse every later plugin call).
    pub fn for_host(inner: BatchReader) -> Self {
        let schema = inner.schema();
        PanicSafeReader { inner: Some(inner), schema, poisons: false }
    }
}

impl Iterator for PanicSafeReader {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.poisons && POISONED.load(Ordering::SeqCst) {
            self.inner = None;
            return Some(Err(ArrowError::ExternalError(
                "the plugin is poisoned by an earlier panic".into(),
            )));
        }
        let inner = self.inner.as_mut()?;
        match catch_unwind(AssertUnwindSafe(|| inner.next())) {
            Ok(item) => item,
            Err(payload) => {
                if self.poisons {
                    POISONED.store(true, Ordering::SeqCst);
                }
                self.inner = None;
                Some(Err(ArrowError::ExternalError(
                    format!("the plugin panicked: {}", describe_panic(payload.as_ref())).into(),
                )))
            }
        }
    }
}

impl RecordBatchReader for PanicSafeReader {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

/// Exports a [`Stage`](crate::Stage) as this library's plugin entry point `dfr_plugin_entry`.
#[macro_export]
macro_rules! export_plugin {
    ($stage:ty) => {
        #[cfg(not(panic = "unwind"))]
        compile_error!("dfr plugins must be built with panic = \"unwind\": the SDK catches panics at the boundary");

        /// The dfr plugin entry point: returns this library's static function table.
        #[unsafe(no_mangle)]
        pub extern "C" fn dfr_plugin_entry() -> *const $crate::abi::DfrPluginTable {
            unsafe extern "C" fn metadata() -> *const ::std::ffi::c_char {
                static JSON: ::std::sync::OnceLock<::std::ffi::CString> =
                    ::std::sync::OnceLock::new();
                // SAFETY: JSON is this library's own static.
                unsafe { $crate::export::metadata_json::<$stage>(&JSON) }
            }
            static TABLE: $crate::abi::DfrPluginTable = $crate::abi::DfrPluginTable {
                abi_version: $crate::abi::ABI_VERSION,
                struct_size: ::std::mem::size_of::<$crate::abi::DfrPluginTable>() as u32,
                metadata,
                create: $crate::export::create::<$stage>,
                fit: $crate::export::fit::<$stage>,
                load_state: $crate::export::load_state::<$stage>,
                apply: $crate::export::apply::<$stage>,
                destroy: $crate::export::destroy::<$stage>,
            };
            &TABLE
        }
    };
}
