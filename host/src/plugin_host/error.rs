//! Errors from loading and running plugins; each names the plugin (and its file).

use std::path::PathBuf;

/// Why a plugin could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// The file could not be opened as a shared library.
    #[error("cannot load plugin {}: {message}", path.display())]
    Load {
        /// The file.
        path: PathBuf,
        /// The loader's message.
        message: String,
    },
    /// The library has no dfr entry point.
    #[error("{} is not a dfr plugin: it has no `dfr_plugin_entry` symbol", path.display())]
    NotAPlugin {
        /// The file.
        path: PathBuf,
    },
    /// The plugin speaks another ABI version.
    #[error(
        "plugin {} speaks dfr plugin ABI version {plugin}, but this dfr speaks version {host}; \
         rebuild it against dfr-plugin-sdk with ABI version {host}",
        path.display()
    )]
    AbiMismatch {
        /// The file.
        path: PathBuf,
        /// The plugin's version.
        plugin: u32,
        /// The host's version.
        host: u32,
    },
    /// The plugin's metadata is unusable.
    #[error("plugin {}: bad metadata: {message}", path.display())]
    BadMetadata {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The plugin file is not safe to load.
    #[error("plugin {}: refused: {message}", path.display())]
    Unsafe {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The parameters do not fit the plugin's schema (reported before the plugin runs).
    #[error("{message}")]
    Params {
        /// What is wrong, naming the plugin and parameter.
        message: String,
    },
    /// A library of this name was found but refused; says which file and why.
    #[error("no usable plugin named '{name}': {} was refused: {reason}", path.display())]
    Refused {
        /// The name asked for.
        name: String,
        /// The refused file.
        path: PathBuf,
        /// Why it was refused (without the path).
        reason: String,
    },
    /// A file in a plugin folder that looks meant as a plugin but is not named as one.
    #[error("{}: {reason}", path.display())]
    Misnamed {
        /// The file.
        path: PathBuf,
        /// What is wrong with its name, and the name it needs.
        reason: String,
    },
    /// No plugin has this name.
    #[error("no plugin named '{name}' (plugins: {known})")]
    UnknownPlugin {
        /// The name asked for.
        name: String,
        /// The names found, comma-separated.
        known: String,
    },
    /// The plugin reported an error, or panicked (it is then poisoned).
    #[error("plugin '{plugin}' ({}) failed: {message}", path.display())]
    Plugin {
        /// Its name.
        plugin: String,
        /// Its file.
        path: PathBuf,
        /// The ABI status code.
        status: i32,
        /// Its message.
        message: String,
    },
    /// The plugin returned a table that is not of its declared kind.
    #[error("plugin '{plugin}' ({}) returned a table that is not of its declared kind '{kind}': {message}", path.display())]
    WrongSchema {
        /// Its name.
        plugin: String,
        /// Its file.
        path: PathBuf,
        /// The declared kind.
        kind: String,
        /// What does not match.
        message: String,
    },
    /// An isolated plugin's process failed (crashed, aborted, or refused the call).
    #[error("plugin '{plugin}' ({}): {message}", path.display())]
    Isolated {
        /// Its name.
        plugin: String,
        /// Its file.
        path: PathBuf,
        /// What happened.
        message: String,
    },
    /// Arrow could not exchange data with the plugin.
    #[error("plugin '{plugin}': {source}")]
    Arrow {
        /// Its name.
        plugin: String,
        /// The Arrow error.
        #[source]
        source: arrow::error::ArrowError,
    },
}

impl HostError {
    /// Why a library was refused, without its path (for messages that name the path already).
    pub fn reason(&self) -> String {
        match self {
            HostError::Load { message, .. } => format!("it cannot be loaded: {message}"),
            HostError::NotAPlugin { .. } => "it has no `dfr_plugin_entry` symbol".into(),
            HostError::AbiMismatch { plugin, host, .. } => {
                format!("it speaks dfr plugin ABI version {plugin}, this dfr speaks {host}")
            }
            HostError::BadMetadata { message, .. } => format!("bad metadata: {message}"),
            HostError::Unsafe { message, .. } => message.clone(),
            HostError::Misnamed { reason, .. } => reason.clone(),
            other => other.to_string(),
        }
    }

    /// The file a loading error is about, if it names one.
    pub fn path(&self) -> Option<&std::path::Path> {
        match self {
            HostError::Load { path, .. }
            | HostError::NotAPlugin { path }
            | HostError::AbiMismatch { path, .. }
            | HostError::BadMetadata { path, .. }
            | HostError::Unsafe { path, .. }
            | HostError::Misnamed { path, .. }
            | HostError::Refused { path, .. }
            | HostError::Plugin { path, .. }
            | HostError::WrongSchema { path, .. }
            | HostError::Isolated { path, .. } => Some(path),
            _ => None,
        }
    }
}
