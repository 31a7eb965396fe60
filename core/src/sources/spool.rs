//! Reading an import's input exactly once.
//!
//! Every importer reads its input twice: a first pass validates all of it, a second streams the
//! objects (so that memory holds one object, never the dataset). A pipe, a FIFO or standard
//! input cannot be read twice — the second pass found nothing and stored 0 objects — and a
//! regular file can be replaced or rewritten between the passes, so that the second pass stores
//! bytes the first never checked.
//!
//! So an import first copies its input, in one sequential read, to a private temporary file in
//! the workspace (the *spool*), and both passes read that copy: what is stored is by
//! construction what was validated, whatever happens to the input meanwhile. The spool is named
//! as every temporary file dfr writes in a workspace (`.dfr-<pid>-spool-….tmp`), so that a
//! process killed while it exists leaves a file `dfr doctor` reports and the next process
//! removes; it is removed when the [`Spool`] is dropped, on success and on error alike.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorMeta, Split};
use crate::sources::{Format, ImportOptions, PanelRows, PanelSource, open_format, ts};

/// The file name meaning standard input.
pub const STDIN: &str = "-";

/// How messages name standard input.
const STDIN_NAME: &str = "stdin";

/// Bytes copied per read.
const CHUNK: usize = 1 << 20;

/// An input copied once into a private temporary file.
#[derive(Debug)]
pub struct Spool {
    /// The copy; `None` only while being dropped.
    temp: Option<tempfile::TempPath>,
    /// How messages name the input: the path the user gave, or `stdin`.
    name: PathBuf,
    /// The bytes copied.
    bytes: u64,
    /// The folders made to hold the copy, deepest first: removed again when left empty, so an
    /// import refused before it writes anything leaves no workspace behind.
    created: Vec<PathBuf>,
}

impl Spool {
    /// Copies `input` (a path, or [`STDIN`]) into a temporary file in `dir`, creating `dir` if
    /// needed. Fails, naming the input, if it cannot be read or holds no byte at all.
    pub fn read(input: &Path, dir: &Path) -> Result<Spool, SourceError> {
        let name = display_name(input);
        let read_err = |source| SourceError::Io { path: name.clone(), source };
        let write_err = |source| SourceError::Io { path: dir.to_path_buf(), source };
        let mut reader: Reader = if input == Path::new(STDIN) {
            Reader::Stdin(std::io::stdin().lock())
        } else {
            Reader::File(File::open(input).map_err(read_err)?)
        };
        let created = create_folders(dir).map_err(write_err)?;
        // Built before the copy so that the folders go again if anything below fails.
        let mut spool = Spool { temp: None, name: name.clone(), bytes: 0, created };
        let prefix = crate::atomic::temporary_prefix("spool");
        let mut temp = tempfile::Builder::new()
            .prefix(&prefix)
            .suffix(".tmp")
            .tempfile_in(dir)
            .map_err(write_err)?;
        // A regular file is copied by the kernel (`copy_file_range`), not through this
        // process's memory (in a profile of `dfr import` of a 67 MB Parquet file, the copy
        // through the buffer was the importing thread's largest item). Should it fail, the
        // copy starts again through a buffer, whose errors say which side failed.
        if let Some(file) = regular_file(input, &mut reader) {
            match std::io::copy(file, temp.as_file_mut()) {
                Ok(n) => {
                    spool.bytes = n;
                    return spool.finish(temp, write_err);
                }
                Err(_) => {
                    use std::io::Seek;
                    file.rewind().map_err(read_err)?;
                    temp.as_file_mut().set_len(0).map_err(write_err)?;
                    temp.as_file_mut().rewind().map_err(write_err)?;
                }
            }
        }
        let mut buf = vec![0u8; CHUNK];
        loop {
            let n = match reader.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(read_err(e)),
            };
            temp.write_all(&buf[..n]).map_err(write_err)?;
            spool.bytes += n as u64;
        }
        spool.finish(temp, write_err)
    }

    /// Ends the copy into `temp`: flushed, kept, refused when empty.
    fn finish(
        mut self,
        mut temp: tempfile::NamedTempFile,
        write_err: impl Fn(std::io::Error) -> SourceError,
    ) -> Result<Spool, SourceError> {
        temp.flush().map_err(write_err)?;
        self.temp = Some(temp.into_temp_path());
        crate::fault::point("import:spooled");
        if self.bytes == 0 {
            return Err(SourceError::invalid(
                Location::file(&self.name),
                "the input is empty (0 bytes): there is nothing to import",
            ));
        }
        Ok(self)
    }

    /// The copy, for the importers to read (as often as they need).
    pub fn path(&self) -> &Path {
        self.temp.as_deref().unwrap_or(Path::new(""))
    }

    /// How messages name the input.
    pub fn name(&self) -> &Path {
        &self.name
    }

    /// The input's size in bytes.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// `error`, from reading the copy, naming the input instead of the copy.
    pub fn rename_error(&self, error: SourceError) -> SourceError {
        let rename = |path: PathBuf| if path == self.path() { self.name.clone() } else { path };
        match error {
            SourceError::Invalid { location, message } => SourceError::Invalid {
                location: Location { file: rename(location.file), ..location },
                message: self.rename_text(&message),
            },
            SourceError::Io { path, source } => SourceError::Io { path: rename(path), source },
            SourceError::Parquet { path, source } => {
                SourceError::Parquet { path: rename(path), source }
            }
            SourceError::Arrow { path, source } => {
                SourceError::Arrow { path: rename(path), source }
            }
            other @ SourceError::Parameter(_) => other,
        }
    }

    /// `text` with the copy's path replaced by the input's name.
    fn rename_text(&self, text: &str) -> String {
        let copy = self.path().display().to_string();
        if copy.is_empty() {
            return text.to_string();
        }
        text.replace(&copy, &self.name.display().to_string())
    }
}

impl Drop for Spool {
    fn drop(&mut self) {
        // The copy first, then the folders made for it, if nothing else is in them now.
        drop(self.temp.take());
        for dir in &self.created {
            if std::fs::remove_dir(dir).is_err() {
                break;
            }
        }
    }
}

/// What a spool copies: standard input or a file.
enum Reader {
    Stdin(std::io::StdinLock<'static>),
    File(File),
}

impl Read for Reader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Reader::Stdin(r) => r.read(buf),
            Reader::File(f) => f.read(buf),
        }
    }
}

/// The input's file, when it is a regular one (not a pipe, a FIFO or a device).
fn regular_file<'r>(input: &Path, reader: &'r mut Reader) -> Option<&'r mut File> {
    match reader {
        Reader::File(f) if input != Path::new(STDIN) && f.metadata().is_ok_and(|m| m.is_file()) => {
            Some(f)
        }
        _ => None,
    }
}

/// How messages name `input`.
fn display_name(input: &Path) -> PathBuf {
    if input == Path::new(STDIN) { PathBuf::from(STDIN_NAME) } else { input.to_path_buf() }
}

/// Creates `dir` and its missing ancestors; returns those it made, deepest first.
fn create_folders(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut missing = Vec::new();
    let mut at = Some(dir);
    while let Some(d) = at {
        if d.as_os_str().is_empty() || d.exists() {
            break;
        }
        missing.push(d.to_path_buf());
        at = d.parent();
    }
    std::fs::create_dir_all(dir)?;
    Ok(missing)
}

/// A source reading a spooled input: it keeps the copy alive while it streams, names the
/// input (not the copy) in its errors and origin, and gives `.ts`/ARFF objects the split the
/// input's file name says (`…_TRAIN.ts`), as the importer would have read it from the name.
pub struct SpooledSource {
    inner: Box<dyn PanelSource>,
    /// The split every object gets when its own record has none.
    split: Option<Split>,
    /// Dropped after `inner`, which may still hold the copy open.
    spool: Spool,
}

impl std::fmt::Debug for SpooledSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpooledSource")
            .field("origin", &self.origin())
            .field("split", &self.split)
            .field("spool", &self.spool)
            .finish()
    }
}

impl SpooledSource {
    /// Reads `input` once into a spool in `dir` and opens it as `format`, validating all of it.
    pub fn open(
        input: &Path,
        format: Format,
        options: &ImportOptions,
        dir: &Path,
    ) -> Result<Self, SourceError> {
        let spool = Spool::read(input, dir)?;
        let inner =
            open_format(spool.path(), format, options).map_err(|e| spool.rename_error(e))?;
        let split = match format {
            Format::Ts | Format::Arff => ts::split_from_file_name(spool.name(), format.name()),
            Format::Csv | Format::Parquet => None,
        };
        Ok(SpooledSource { inner, split, spool })
    }

    /// The input's size in bytes.
    pub fn bytes(&self) -> u64 {
        self.spool.bytes()
    }
}

impl PanelSource for SpooledSource {
    fn sensors(&self) -> &[SensorMeta] {
        self.inner.sensors()
    }

    fn object_count(&self) -> Option<usize> {
        self.inner.object_count()
    }

    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        let mut object = self.inner.next_object().map_err(|e| self.spool.rename_error(e))?;
        if let Some(o) = object.as_mut()
            && o.split.is_none()
        {
            o.split = self.split;
        }
        Ok(object)
    }

    fn origin(&self) -> String {
        self.spool.rename_text(&self.inner.origin())
    }

    fn next_rows(&mut self, min_rows: usize) -> Option<Result<Option<PanelRows>, SourceError>> {
        // Objects take the file name's split: only a source without one streams as columns.
        if self.split.is_some() {
            return None;
        }
        let rows = self.inner.next_rows(min_rows)?;
        Some(rows.map_err(|e| self.spool.rename_error(e)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::panel::Series;

    const GOOD: &str = "object_id,label,t,v\na,x,0,1\na,x,1,2\nb,y,0,3\n";
    const BAD: &str = "object_id,label,t,v\na,x,0,inf\na,x,1,2\nb,y,0,3\n";

    fn values(source: &mut dyn PanelSource) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        while let Some(o) = source.next_object().expect("streams") {
            match &o.series[0] {
                Series::Continuous(v) => out.push(v.clone()),
                other => panic!("expected continuous, got {other:?}"),
            }
        }
        out
    }

    #[test]
    fn a_file_rewritten_after_validation_does_not_reach_the_second_pass() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = dir.path().join("in.csv");
        std::fs::write(&input, GOOD).expect("write");
        let ws = dir.path().join("ws/datasets");
        let mut source = SpooledSource::open(&input, Format::Csv, &ImportOptions::default(), &ws)
            .expect("valid");
        // Between the passes, the input is rewritten in place and then replaced by a rename:
        // the second pass reads the copy the first validated.
        std::fs::write(&input, BAD).expect("rewrite");
        let other = dir.path().join("other.csv");
        std::fs::write(&other, "object_id,label,t,v\nz,q,0,inf\n").expect("write");
        std::fs::rename(&other, &input).expect("rename");
        assert_eq!(values(&mut source), [vec![1.0, 2.0], vec![3.0]]);
        assert_eq!(source.origin(), format!("csv file {}", input.display()));
        drop(source);
        assert!(!dir.path().join("ws").exists(), "the copy and the folders made for it are gone");
    }

    #[test]
    fn the_copy_is_a_workspace_temporary_and_errors_name_the_input() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = dir.path().join("in.csv");
        std::fs::write(&input, BAD).expect("write");
        let ws = dir.path().join("ws/datasets");
        let spool = Spool::read(&input, &ws).expect("copies");
        let file = spool.path().file_name().and_then(|n| n.to_str()).expect("a name");
        assert_eq!(crate::atomic::temporary_owner(file), Some(std::process::id()), "{file}");
        assert_eq!(spool.bytes(), BAD.len() as u64);
        drop(spool);
        let e = SpooledSource::open(&input, Format::Csv, &ImportOptions::default(), &ws)
            .expect_err("inf is refused")
            .to_string();
        assert!(e.starts_with(&format!("{}:2: ", input.display())), "{e}");
        assert!(!e.contains(".dfr-"), "{e}");
        assert!(!dir.path().join("ws").exists(), "the folders made for the copy are removed");
    }

    #[test]
    fn an_empty_input_is_refused_and_leaves_nothing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = dir.path().join("empty.csv");
        std::fs::write(&input, "").expect("write");
        let ws = dir.path().join("ws/datasets");
        let e = Spool::read(&input, &ws).expect_err("empty").to_string();
        assert!(e.contains("empty.csv") && e.contains("is empty"), "{e}");
        assert!(!dir.path().join("ws").exists());
        let e = Spool::read(&dir.path().join("absent.csv"), &ws).expect_err("absent").to_string();
        assert!(e.contains("absent.csv"), "{e}");
        assert!(!dir.path().join("ws").exists());
    }

    #[test]
    fn a_fifo_is_read_once() {
        let dir = tempfile::tempdir().expect("tempdir");
        let fifo = dir.path().join("pipe");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
        assert!(made.success());
        let writer = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::write(&fifo, GOOD).expect("write the fifo"))
        };
        let ws = dir.path().join("ws/datasets");
        let mut source =
            SpooledSource::open(&fifo, Format::Csv, &ImportOptions::default(), &ws).expect("valid");
        writer.join().expect("writer");
        assert_eq!(values(&mut source), [vec![1.0, 2.0], vec![3.0]]);
    }

    #[test]
    fn ts_and_arff_keep_the_split_of_the_input_file_name() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = dir.path().join("Demo_TEST.ts");
        std::fs::write(
            &input,
            "@problemName Demo\n@univariate true\n@classLabel true a b\n@data\n1,2,3:a\n4,5:b\n",
        )
        .expect("write");
        let ws = dir.path().join("ws/datasets");
        let mut source =
            SpooledSource::open(&input, Format::Ts, &ImportOptions::default(), &ws).expect("ok");
        let first = source.next_object().expect("reads").expect("an object");
        assert_eq!(first.split, Some(Split::Test));
    }
}
