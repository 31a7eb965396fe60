//! Atomic file writes: a file is written under a temporary name beside its destination and
//! renamed into place only when complete, so a reader never sees half a file and a failure (or
//! a kill) leaves at most a hidden temporary file behind.

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

use tempfile::NamedTempFile;

/// A file being written atomically to `path`. Dropped without [`commit`](Self::commit), the
/// temporary file is removed and `path` is untouched.
#[derive(Debug)]
pub struct AtomicFile {
    temp: NamedTempFile,
    path: PathBuf,
}

impl AtomicFile {
    /// Starts writing `path` (a temporary `.dfr-*.tmp` file in the same folder, mode 0644).
    pub fn create(path: &Path) -> io::Result<Self> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let mut builder = tempfile::Builder::new();
        builder.prefix(".dfr-").suffix(".tmp");
        // Output files are data, not secrets: readable as any file the user writes.
        #[cfg(unix)]
        builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
        Ok(AtomicFile { temp: builder.tempfile_in(dir)?, path: path.to_path_buf() })
    }

    /// The temporary file, to write to.
    pub fn file(&self) -> &File {
        self.temp.as_file()
    }

    /// Flushes the file to disk and renames it into place.
    pub fn commit(self) -> io::Result<()> {
        self.temp.as_file().sync_all()?;
        self.temp.persist(&self.path).map_err(|e| e.error)?;
        Ok(())
    }
}
