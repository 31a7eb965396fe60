//! Errors from reading and generating panels.

use std::fmt;
use std::path::PathBuf;

/// Where in an input a problem is: a file, and a line or an object in it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file (or a source's name, such as `mira simulator`).
    pub file: PathBuf,
    /// The 1-based line, where the format has lines.
    pub line: Option<u64>,
    /// The object, where the problem is one object's.
    pub object: Option<String>,
}

impl Location {
    /// The whole file.
    pub fn file(file: impl Into<PathBuf>) -> Self {
        Location { file: file.into(), line: None, object: None }
    }

    /// A line of the file.
    pub fn line(file: impl Into<PathBuf>, line: u64) -> Self {
        Location { file: file.into(), line: Some(line), object: None }
    }

    /// An object of the file.
    pub fn object(file: impl Into<PathBuf>, object: impl Into<String>) -> Self {
        Location { file: file.into(), line: None, object: Some(object.into()) }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(object) = &self.object {
            write!(f, ": object '{object}'")?;
        }
        Ok(())
    }
}

/// Why a panel could not be read, resampled or generated.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The input's content is wrong; the message says what and the location where.
    #[error("{location}: {message}")]
    Invalid {
        /// Where.
        location: Location,
        /// What is wrong, in the user's terms.
        message: String,
    },
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The Parquet file could not be decoded.
    #[error("{}: not a readable Parquet file: {source}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: parquet::errors::ParquetError,
    },
    /// An Arrow operation on the file's data failed.
    #[error("{}: {source}", path.display())]
    Arrow {
        /// The file.
        path: PathBuf,
        /// The Arrow error.
        #[source]
        source: arrow::error::ArrowError,
    },
    /// A parameter given by the user is out of range.
    #[error("{0}")]
    Parameter(String),
}

impl SourceError {
    /// An invalid-content error at `location`.
    pub fn invalid(location: Location, message: impl Into<String>) -> Self {
        SourceError::Invalid { location, message: message.into() }
    }
}
