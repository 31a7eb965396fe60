//! Loading a plugin library and running its stages through the C ABI.
//!
//! A library, once loaded, is never unloaded: thread-local destructors in a plugin make
//! `dlclose` unsafe, so every [`Library`] is kept in a process-wide list, and every stage and
//! output stream also holds an `Arc` to its [`PluginLibrary`].

use std::collections::HashMap;
use std::ffi::{CStr, CString, c_void};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use arrow::array::{RecordBatch, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use arrow::ffi_stream::{FFI_ArrowArrayStream, RecordBatchStreamReader};
use dfr_plugin_sdk::abi::{
    ABI_VERSION, DfrBytes, DfrError, DfrPluginTable, ENTRY_SYMBOL, EntryFn, STATUS_OK,
    VersionHeader,
};
use dfr_plugin_sdk::export::PanicSafeReader;
use dfr_plugin_sdk::{BatchReader, PluginMetadata};
use libloading::Library;
use serde_json::{Map, Value};

pub use dfr_core::digest::file_sha256;

use super::HostError;

/// Every library loaded in this process, kept until exit; keyed by canonical path.
fn loaded() -> &'static Mutex<HashMap<PathBuf, Arc<PluginLibrary>>> {
    static LOADED: OnceLock<Mutex<HashMap<PathBuf, Arc<PluginLibrary>>>> = OnceLock::new();
    LOADED.get_or_init(|| Mutex::new(HashMap::new()))
}

/// A loaded plugin library: its file, checksum, metadata and function table.
pub struct PluginLibrary {
    path: PathBuf,
    sha256: OnceLock<String>,
    metadata: PluginMetadata,
    metadata_json: Value,
    table: *const DfrPluginTable,
    _library: Arc<Library>,
}

// SAFETY: `table` points to an immutable static inside the library, which is never unloaded;
// the ABI is synchronous and the functions may be called from any thread.
unsafe impl Send for PluginLibrary {}
// SAFETY: as above; nothing in `PluginLibrary` is mutated after loading.
unsafe impl Sync for PluginLibrary {}

impl std::fmt::Debug for PluginLibrary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PluginLibrary")
            .field("path", &self.path)
            .field("name", &self.metadata.name)
            .field("version", &self.metadata.version)
            .finish()
    }
}

impl PluginLibrary {
    /// Loads the plugin at `path` (once per process), checking its ABI version and metadata.
    pub fn load(path: &Path) -> Result<Arc<PluginLibrary>, HostError> {
        let canonical = path
            .canonicalize()
            .map_err(|e| HostError::Load { path: path.to_path_buf(), message: e.to_string() })?;
        let mut cache = loaded().lock().unwrap_or_else(|p| p.into_inner());
        if let Some(lib) = cache.get(&canonical) {
            return Ok(lib.clone());
        }
        check_permissions(path, &canonical)?;
        // SAFETY: loading a library runs its initialisers; plugins come only from the folders
        // the user configured (never the current directory), which is the trust boundary.
        let library = unsafe { Library::new(&canonical) }
            .map_err(|e| HostError::Load { path: canonical.clone(), message: e.to_string() })?;
        // SAFETY: the symbol, if present, has the ABI's entry signature.
        let entry: EntryFn = match unsafe { library.get::<EntryFn>(ENTRY_SYMBOL) } {
            Ok(symbol) => *symbol,
            Err(_) => {
                // Keep even a refused library loaded: unloading is what is unsafe.
                std::mem::forget(library);
                return Err(HostError::NotAPlugin { path: canonical });
            }
        };
        let library = Arc::new(library);
        // SAFETY: calling the entry point as the ABI defines it; it returns a static table.
        let table = match std::panic::catch_unwind(|| unsafe { entry() }) {
            Ok(t) if !t.is_null() => t,
            _ => {
                std::mem::forget(library);
                return Err(HostError::BadMetadata {
                    path: canonical,
                    message: "the entry point returned no function table".into(),
                });
            }
        };
        // SAFETY: every table version starts with the two-`u32` header.
        let header = unsafe { table.cast::<VersionHeader>().read() };
        let refuse = |e: HostError, library: Arc<Library>| {
            std::mem::forget(library);
            Err(e)
        };
        if header.abi_version != ABI_VERSION {
            return refuse(
                HostError::AbiMismatch {
                    path: canonical,
                    plugin: header.abi_version,
                    host: ABI_VERSION,
                },
                library,
            );
        }
        if (header.struct_size as usize) < size_of::<DfrPluginTable>() {
            return refuse(
                HostError::BadMetadata {
                    path: canonical,
                    message: format!(
                        "its function table has {} bytes, ABI version {ABI_VERSION} needs {}",
                        header.struct_size,
                        size_of::<DfrPluginTable>()
                    ),
                },
                library,
            );
        }
        // SAFETY: version and size checked: this is a version-1 table.
        let metadata_fn = unsafe { (*table).metadata };
        let json = match std::panic::catch_unwind(|| unsafe { metadata_fn() }) {
            Ok(p) if !p.is_null() => unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned(),
            _ => {
                return refuse(
                    HostError::BadMetadata { path: canonical, message: "no metadata".into() },
                    library,
                );
            }
        };
        let parsed: Result<(PluginMetadata, Value), String> =
            serde_json::from_str(&json).map_err(|e| e.to_string()).and_then(|m: PluginMetadata| {
                m.check()?;
                let v = serde_json::from_str(&json).map_err(|e| e.to_string())?;
                Ok((m, v))
            });
        let (metadata, metadata_json) = match parsed {
            Ok(m) => m,
            Err(message) => {
                return refuse(HostError::BadMetadata { path: canonical, message }, library);
            }
        };
        if metadata.abi_version != ABI_VERSION {
            return refuse(
                HostError::AbiMismatch {
                    path: canonical,
                    plugin: metadata.abi_version,
                    host: ABI_VERSION,
                },
                library,
            );
        }
        let lib = Arc::new(PluginLibrary {
            path: canonical.clone(),
            sha256: OnceLock::new(),
            metadata,
            metadata_json,
            table,
            _library: library,
        });
        cache.insert(canonical, lib.clone());
        Ok(lib)
    }

    /// The library's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The SHA-256 of the file, as hex; computed when first asked (listing and run records
    /// need it, loading does not). A file that cannot be read any more gives `unreadable: …`.
    pub fn sha256(&self) -> &str {
        self.sha256
            .get_or_init(|| file_sha256(&self.path).unwrap_or_else(|e| format!("unreadable: {e}")))
    }

    /// What the plugin says about itself.
    pub fn metadata(&self) -> &PluginMetadata {
        &self.metadata
    }

    /// The metadata exactly as the plugin returned it.
    pub fn metadata_json(&self) -> &Value {
        &self.metadata_json
    }

    fn table(&self) -> &DfrPluginTable {
        // SAFETY: checked in `load`; the library is never unloaded.
        unsafe { &*self.table }
    }

    fn plugin_error(&self, status: i32, mut err: DfrError) -> HostError {
        let message = if err.message.is_null() {
            format!("status {status}, no message")
        } else {
            // SAFETY: the plugin filled a NUL-terminated message.
            unsafe { CStr::from_ptr(err.message) }.to_string_lossy().into_owned()
        };
        if let Some(release) = err.release {
            // SAFETY: the plugin set `release` for what it allocated.
            unsafe { release(&mut err) };
        }
        HostError::Plugin {
            plugin: self.metadata.name.clone(),
            path: self.path.clone(),
            status,
            message,
        }
    }

    /// Creates a stage instance with `params`, checked against the plugin's schema first.
    pub fn instantiate(
        self: &Arc<Self>,
        params: &Map<String, Value>,
    ) -> Result<StageInstance, HostError> {
        let resolved = self
            .metadata
            .resolve_params(params)
            .map_err(|message| HostError::Params { message })?;
        let json = CString::new(Value::Object(resolved.clone()).to_string())
            .map_err(|_| HostError::Params { message: "parameters hold a NUL character".into() })?;
        let mut instance: *mut c_void = std::ptr::null_mut();
        let mut err = DfrError::empty();
        // SAFETY: arguments as the ABI defines them.
        let status = unsafe { (self.table().create)(json.as_ptr(), &mut instance, &mut err) };
        if status != STATUS_OK || instance.is_null() {
            return Err(self.plugin_error(status, err));
        }
        Ok(StageInstance { library: self.clone(), instance, params: resolved })
    }
}

/// Checks that no other user can replace a plugin file, as ssh's `StrictModes` does for its
/// keys: the file and every folder above it up to `/` (for the file as found and for where a
/// link leads) must be owned by root or the current user and not writable by group or others.
///
/// One exception keeps the system's temporary folder usable: a folder writable by others is
/// accepted when it is owned by root and has the sticky bit (`drwxrwxrwt root`, like `/tmp`),
/// because there no user may rename or remove an entry they do not own — and everything below
/// it is held to the rule, so the entry that leads to the plugin is the current user's or
/// root's (the "secure path" rule of CERT FIO15-C). A file owned by another user in `/tmp`,
/// or anything under a world-writable folder without the sticky bit, is refused.
fn check_permissions(requested: &Path, canonical: &Path) -> Result<(), HostError> {
    #[cfg(unix)]
    {
        check_secure_path(canonical)?;
        // The folder the file was found in, if a link led elsewhere: whoever can write there
        // could point the link at something else.
        if let Some(dir) = requested.parent().filter(|d| !d.as_os_str().is_empty())
            && let Ok(dir) = dir.canonicalize()
            && Some(dir.as_path()) != canonical.parent()
        {
            check_secure_chain(canonical, &dir)?;
        }
    }
    #[cfg(not(unix))]
    let _ = (requested, canonical);
    Ok(())
}

/// The file at `canonical` and every folder above it satisfy [`check_permissions`]'s rule.
#[cfg(unix)]
fn check_secure_path(canonical: &Path) -> Result<(), HostError> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(canonical)
        .map_err(|e| HostError::Load { path: canonical.to_path_buf(), message: e.to_string() })?;
    let refuse = |message: String| HostError::Unsafe { path: canonical.to_path_buf(), message };
    let (owner, mode) = (meta.uid(), meta.mode() & 0o7777);
    let me = current_uid();
    if owner != 0 && owner != me {
        return Err(refuse(format!(
            "the file is owned by user {owner}, neither root nor you (user {me}), so that user \
             could replace it"
        )));
    }
    if mode & 0o002 != 0 {
        return Err(refuse(format!(
            "the file is writable by every user (mode {mode:o}); run `chmod go-w` on it"
        )));
    }
    if mode & 0o020 != 0 {
        return Err(refuse(format!(
            "the file is writable by its group (mode {mode:o}); run `chmod go-w` on it"
        )));
    }
    match canonical.parent() {
        Some(dir) => check_secure_chain(canonical, dir),
        None => Ok(()),
    }
}

/// `dir` and every folder above it are owned by root or the current user and not writable by
/// group or others, unless sticky and root's (see [`check_permissions`]); `plugin` is named in
/// the refusal.
#[cfg(unix)]
fn check_secure_chain(plugin: &Path, dir: &Path) -> Result<(), HostError> {
    use std::os::unix::fs::MetadataExt;
    let me = current_uid();
    for folder in dir.ancestors() {
        let meta = std::fs::metadata(folder)
            .map_err(|e| HostError::Load { path: folder.to_path_buf(), message: e.to_string() })?;
        let (owner, mode) = (meta.uid(), meta.mode() & 0o7777);
        let refuse = |why: String| HostError::Unsafe {
            path: plugin.to_path_buf(),
            message: format!("the folder {} {why}", folder.display()),
        };
        if owner != 0 && owner != me {
            return Err(refuse(format!(
                "is owned by user {owner}, neither root nor you (user {me}), so that user could \
                 replace the plugin"
            )));
        }
        let writable = mode & 0o022;
        let sticky_roots = mode & 0o1000 != 0 && owner == 0;
        if writable != 0 && !sticky_roots {
            let who = if writable & 0o002 != 0 { "every user" } else { "its group" };
            return Err(refuse(format!(
                "is writable by {who} (mode {mode:o}) without being a sticky folder of root's, \
                 so anyone who may write there could replace the plugin; run `chmod go-w {}`",
                folder.display()
            )));
        }
    }
    Ok(())
}

/// The effective user id of this process.
#[cfg(unix)]
fn current_uid() -> u32 {
    // SAFETY: `geteuid` has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// A live stage of a plugin.
pub struct StageInstance {
    library: Arc<PluginLibrary>,
    instance: *mut c_void,
    params: Map<String, Value>,
}

// SAFETY: the ABI is synchronous; an instance is used by one thread at a time (`&mut self`).
unsafe impl Send for StageInstance {}

impl std::fmt::Debug for StageInstance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StageInstance")
            .field("plugin", &self.library.metadata.name)
            .field("params", &self.params)
            .finish()
    }
}

impl StageInstance {
    /// The plugin.
    pub fn library(&self) -> &Arc<PluginLibrary> {
        &self.library
    }

    /// The parameters it runs with (defaults filled in).
    pub fn params(&self) -> &Map<String, Value> {
        &self.params
    }

    /// Fits the stage on `input` (it learns from the `train` rows); returns its state bytes.
    pub fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, HostError> {
        let mut stream = FFI_ArrowArrayStream::new(Box::new(PanicSafeReader::for_host(input)));
        let mut state = DfrBytes::empty();
        let mut err = DfrError::empty();
        let lib = &self.library;
        // SAFETY: arguments as the ABI defines them; the plugin takes the stream.
        let status = unsafe { (lib.table().fit)(self.instance, &mut stream, &mut state, &mut err) };
        if status != STATUS_OK {
            return Err(lib.plugin_error(status, err));
        }
        let bytes = if state.data.is_null() || state.len == 0 {
            Vec::new()
        } else {
            // SAFETY: the plugin filled `len` bytes at `data`.
            unsafe { std::slice::from_raw_parts(state.data, state.len) }.to_vec()
        };
        if let Some(release) = state.release {
            // SAFETY: the plugin set `release` for what it allocated.
            unsafe { release(&mut state) };
        }
        Ok(bytes)
    }

    /// Restores a state `fit` produced.
    pub fn load_state(&mut self, state: &[u8]) -> Result<(), HostError> {
        let mut err = DfrError::empty();
        let lib = &self.library;
        // SAFETY: arguments as the ABI defines them.
        let status = unsafe {
            (lib.table().load_state)(self.instance, state.as_ptr(), state.len(), &mut err)
        };
        if status != STATUS_OK {
            return Err(lib.plugin_error(status, err));
        }
        Ok(())
    }

    /// Applies the stage; the output's schema is checked against the declared kind, and every
    /// batch against that schema.
    pub fn apply(&mut self, input: BatchReader) -> Result<PluginOutput, HostError> {
        let mut stream = FFI_ArrowArrayStream::new(Box::new(PanicSafeReader::for_host(input)));
        let mut out = FFI_ArrowArrayStream::empty();
        let mut err = DfrError::empty();
        let lib = &self.library;
        // SAFETY: arguments as the ABI defines them; the plugin takes `stream`, fills `out`.
        let status = unsafe { (lib.table().apply)(self.instance, &mut stream, &mut out, &mut err) };
        if status != STATUS_OK {
            return Err(lib.plugin_error(status, err));
        }
        let reader = RecordBatchStreamReader::try_new(out)
            .map_err(|source| HostError::Arrow { plugin: lib.metadata.name.clone(), source })?;
        let schema = reader.schema();
        let kind = lib.metadata.output;
        kind.check_schema(&schema).map_err(|message| HostError::WrongSchema {
            plugin: lib.metadata.name.clone(),
            path: lib.path.clone(),
            kind: kind.name().to_string(),
            message,
        })?;
        Ok(PluginOutput { reader, schema, library: lib.clone() })
    }
}

impl Drop for StageInstance {
    fn drop(&mut self) {
        // SAFETY: the instance came from `create` and is not used again.
        unsafe { (self.library.table().destroy)(self.instance) };
    }
}

/// A plugin's output stream; it keeps the library alive and refuses batches whose schema
/// differs from the one first declared.
pub struct PluginOutput {
    reader: RecordBatchStreamReader,
    schema: SchemaRef,
    library: Arc<PluginLibrary>,
}

impl std::fmt::Debug for PluginOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PluginOutput").field("plugin", &self.library.metadata.name).finish()
    }
}

impl Iterator for PluginOutput {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let name = &self.library.metadata.name;
        Some(match self.reader.next()? {
            Ok(batch) if batch.schema().fields() != self.schema.fields() => {
                Err(ArrowError::ExternalError(
                    format!(
                        "plugin '{name}' returned a batch whose schema differs from its stream's"
                    )
                    .into(),
                ))
            }
            Ok(batch) => Ok(batch),
            Err(e) => Err(ArrowError::ExternalError(
                format!("plugin '{name}': {}", producer_message(&e)).into(),
            )),
        })
    }
}

/// What the producer of a C stream said, without the layers of wrapping the C Stream Interface
/// adds ("C Data interface error: Cannot get next batch … Producer error: External error: …").
fn producer_message(e: &ArrowError) -> String {
    let text = e.to_string();
    let inner = match text.rfind("Producer error: ") {
        Some(i) => &text[i + "Producer error: ".len()..],
        None => text.as_str(),
    };
    inner.trim_start_matches("External error: ").to_string()
}

impl RecordBatchReader for PluginOutput {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}
