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
    /// Starts writing `path` (a temporary `.dfr-<pid>-out-*.tmp` file in the same folder, mode
    /// 0644).
    pub fn create(path: &Path) -> io::Result<Self> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let mut builder = tempfile::Builder::new();
        let prefix = temporary_prefix("out");
        builder.prefix(&prefix).suffix(".tmp");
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

/// The prefix of every temporary file dfr writes in a workspace: `.dfr-<pid>-<what>-`. The pid
/// lets a later process tell a killed writer's leftovers (safe to remove) from a live writer's
/// work in progress (which must be left alone).
pub fn temporary_prefix(what: &str) -> String {
    format!(".dfr-{}-{what}-", std::process::id())
}

/// The pid of the process that wrote `file_name`, if it is one of dfr's temporary files.
pub fn temporary_owner(file_name: &str) -> Option<u32> {
    let rest = file_name.strip_prefix(".dfr-")?;
    let (pid, _) = rest.split_once('-')?;
    if !file_name.ends_with(".tmp") {
        return None;
    }
    pid.parse().ok()
}

/// Whether process `pid` is alive on this machine (`true` when it cannot be told, so that
/// nothing of a possibly live process is ever removed).
pub fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = i32::try_from(pid) else { return true };
        // SAFETY: signal 0 only checks that the process exists and may be signalled.
        let status = unsafe { libc::kill(pid, 0) };
        status == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_names_carry_their_writers_pid() {
        let name = format!("{}abc123.tmp", temporary_prefix("out"));
        assert_eq!(temporary_owner(&name), Some(std::process::id()));
        assert_eq!(temporary_owner(".dfr-12-import-x.parquet.tmp"), Some(12));
        assert_eq!(temporary_owner("mira-0123.parquet"), None);
        assert_eq!(temporary_owner(".dfr-12-import-x.parquet"), None, "not a temporary file");
        assert!(process_alive(std::process::id()));
    }

    #[test]
    fn a_dead_process_is_seen_dead() {
        let mut child = std::process::Command::new("true").spawn().expect("spawn");
        let pid = child.id();
        child.wait().expect("wait");
        assert!(!process_alive(pid), "process {pid} has ended and been reaped");
    }

    #[test]
    fn an_uncommitted_file_leaves_nothing() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("out.csv");
        {
            let file = AtomicFile::create(&path).expect("create");
            std::io::Write::write_all(&mut file.file(), b"half").expect("write");
        }
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(dir.path()).expect("list").count(), 0);
    }
}
