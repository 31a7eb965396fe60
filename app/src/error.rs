//! The application library's one error type: what went wrong in a library below (each kept
//! whole, so its message names the file, line or object), or a message of the library's own,
//! with the context each layer adds ("dataset 'mira'", "run 4 failed") in front.

use std::fmt::Display;

/// Why an application call failed.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The workspace or its catalog.
    #[error(transparent)]
    Store(Box<dfr_store::StoreError>),
    /// An output path refused before any work.
    #[error(transparent)]
    OutputPath(Box<dfr_store::OutputPathError>),
    /// A plugin could not be found, loaded or run.
    #[error(transparent)]
    Host(Box<dfr_host::plugin_host::HostError>),
    /// A chain of stages could not be planned or run.
    #[error(transparent)]
    Pipeline(Box<dfr_host::pipeline::PipelineError>),
    /// A pipeline file (or a feature set's stage file) is wrong.
    #[error(transparent)]
    PipelineFile(Box<dfr_host::pipeline_file::PipelineFileError>),
    /// A train/test split cannot be made.
    #[error(transparent)]
    Split(Box<dfr_host::protocol::SplitError>),
    /// A stage's own check (a resampler's bounds, a plugin's refusal).
    #[error(transparent)]
    Stage(Box<dfr_plugin_sdk::StageError>),
    /// A new plugin crate could not be written from the SDK's template.
    #[error(transparent)]
    Template(Box<dfr_plugin_sdk::template::TemplateError>),
    /// Input that cannot be read.
    #[error(transparent)]
    Source(Box<dfr_core::SourceError>),
    /// A table could not be read or built.
    #[error(transparent)]
    Arrow(Box<arrow::error::ArrowError>),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// JSON could not be written or read.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A request the library refuses, said in a sentence.
    #[error("{0}")]
    Invalid(String),
    /// An error with what was being done when it happened.
    #[error("{context}: {source}")]
    Context {
        /// What was being done.
        context: String,
        /// What went wrong.
        source: Box<AppError>,
    },
}

/// Each library's error, boxed: an error is returned on every path, and the largest (a
/// pipeline file's, with its location) would make every result that size.
macro_rules! boxed_from {
    ($($variant:ident: $ty:ty),* $(,)?) => {$(
        impl From<$ty> for AppError {
            fn from(e: $ty) -> Self {
                AppError::$variant(Box::new(e))
            }
        }
    )*};
}

boxed_from!(
    Store: dfr_store::StoreError,
    OutputPath: dfr_store::OutputPathError,
    Host: dfr_host::plugin_host::HostError,
    Pipeline: dfr_host::pipeline::PipelineError,
    PipelineFile: dfr_host::pipeline_file::PipelineFileError,
    Split: dfr_host::protocol::SplitError,
    Stage: dfr_plugin_sdk::StageError,
    Template: dfr_plugin_sdk::template::TemplateError,
    Source: dfr_core::SourceError,
    Arrow: arrow::error::ArrowError,
);

/// The application library's result.
pub type Result<T, E = AppError> = std::result::Result<T, E>;

impl AppError {
    /// An error of the library's own, said in a sentence.
    pub fn invalid(message: impl Into<String>) -> AppError {
        AppError::Invalid(message.into())
    }
}

impl From<String> for AppError {
    fn from(message: String) -> Self {
        AppError::Invalid(message)
    }
}

/// An error and its causes in one line, `error: cause: cause`, each cause shown only if the
/// message so far does not already say it (a library error often repeats its source's message):
/// how every front end words a failure.
pub fn message(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = String::new();
    let mut cause = Some(error);
    while let Some(e) = cause {
        let part = e.to_string();
        if !text.contains(&part) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&part);
        }
        cause = e.source();
    }
    text
}

/// Adds what was being done to an error (or to a missing value), as the message's prefix.
pub trait Context<T> {
    /// `context: error`.
    fn context(self, context: impl Display) -> Result<T>;
    /// `context(): error`, the context made only on failure.
    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<AppError>> Context<T> for std::result::Result<T, E> {
    fn context(self, context: impl Display) -> Result<T> {
        self.map_err(|e| AppError::Context {
            context: context.to_string(),
            source: Box::new(e.into()),
        })
    }

    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| AppError::Context {
            context: context().to_string(),
            source: Box::new(e.into()),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, context: impl Display) -> Result<T> {
        self.ok_or_else(|| AppError::Invalid(context.to_string()))
    }

    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T> {
        self.ok_or_else(|| AppError::Invalid(context().to_string()))
    }
}

/// Returns early with [`AppError::Invalid`] made from a format string.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::AppError::Invalid(format!($($arg)*)))
    };
}
pub(crate) use bail;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn context_comes_first_and_the_cause_is_kept() {
        let failed: std::result::Result<(), std::io::Error> =
            Err(std::io::Error::other("disk full"));
        let e = failed.context("run 4 failed").expect_err("an error");
        assert_eq!(e.to_string(), "run 4 failed: disk full");
        assert!(std::error::Error::source(&e).is_some());
        let none: Option<u8> = None;
        assert_eq!(none.context("no run 9").expect_err("an error").to_string(), "no run 9");
    }

    #[test]
    fn a_message_says_each_cause_once() {
        let failed: std::result::Result<(), std::io::Error> =
            Err(std::io::Error::other("disk full"));
        let e = failed.context("run 4 failed").expect_err("an error");
        assert_eq!(message(&e), "run 4 failed: disk full", "the cause is in the message once");
        let io = std::io::Error::other(AppError::invalid("bad header"));
        let wrapped =
            AppError::Context { context: "reading x.csv".into(), source: Box::new(io.into()) };
        assert_eq!(message(&wrapped), "reading x.csv: bad header");
    }
}
