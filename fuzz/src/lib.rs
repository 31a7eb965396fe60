//! Shared harness of the fuzz targets: an input is written to a file (the importers read files
//! twice — a validating pass, then a streaming one that seeks back to the data — so the real
//! path is the one fuzzed), imported, and the result checked against what the importers
//! promise. Any panic, in dfr or in these checks, is a finding.
//!
//! The promises checked:
//! - bad input is an error (never a panic, hang or unbounded allocation) whose message names
//!   the file, and a line that exists in it when it names one;
//! - a file that opens streams to the end without an error, yields exactly the objects it
//!   counted, with unique ids, times finite and strictly increasing, every series as long as
//!   the times, no infinite reading, states within the sensor's states, and at least one
//!   reading per object (an empty object is refused when the file is opened).

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use dfr_core::error::SourceError;
use dfr_core::sources::{self, DiscreteDeclaration, Format, ImportOptions};
use dfr_core::{SensorKind, Series};

/// The folder of the input files: in memory (`/dev/shm`) where there is one.
fn folder() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let shm = Path::new("/dev/shm");
        let base = if shm.is_dir() { shm.to_path_buf() } else { std::env::temp_dir() };
        let dir = base.join("dfr-fuzz");
        std::fs::create_dir_all(&dir).expect("create the fuzz input folder");
        dir
    })
}

/// An input written to a file of its own (this process's, so that `-fork`/`-jobs` workers do
/// not share one), removed when dropped.
struct InputFile(PathBuf);

impl InputFile {
    /// Writes `data` to `<pid>-<name>`: `name` keeps what the importer reads from a file name
    /// (`_TRAIN.ts`).
    fn new(name: &str, data: &[u8]) -> Self {
        let path = folder().join(format!("{}-{name}", std::process::id()));
        std::fs::write(&path, data).expect("write the fuzz input");
        InputFile(path)
    }
}

impl Drop for InputFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The number of lines of `data`, as a line reader counts them (a last line without a line
/// ending counts; an empty file has none).
fn line_count(data: &[u8]) -> u64 {
    let newlines = data.iter().filter(|&&b| b == b'\n').count() as u64;
    newlines + u64::from(data.last().is_some_and(|&b| b != b'\n'))
}

/// Checks an error: it names the file, and a line of it when it names one.
fn check_error(error: &SourceError, path: &Path, data: &[u8], format: Format) {
    let message = error.to_string();
    let name = path.to_string_lossy();
    assert!(message.contains(name.as_ref()), "the error does not name the file: {message}");
    if let SourceError::Invalid { location, .. } = error
        && let Some(line) = location.line
    {
        assert!(line >= 1, "line 0 in: {message}");
        // A header error may point just past the last line ("the file ends without …").
        let lines = line_count(data).max(1);
        assert!(line <= lines, "line {line} of a {lines}-line {format:?} file in: {message}");
    }
    assert!(!matches!(error, SourceError::Io { .. }), "an I/O error on a readable file: {message}");
}

/// Imports `data` saved as `name` with `options` and checks every promise.
pub fn import(data: &[u8], name: &str, format: Format, options: &ImportOptions) {
    let file = InputFile::new(name, data);
    let path = file.0.as_path();
    let mut source = match sources::open(path, Some(format), options) {
        Ok(source) => source,
        Err(error) => return check_error(&error, path, data, format),
    };
    let sensors = source.sensors().to_vec();
    assert!(!sensors.is_empty(), "a source without sensors");
    let names: HashSet<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names.len(), sensors.len(), "sensor names repeat: {sensors:?}");
    let expected = source.object_count();
    let mut ids = HashSet::new();
    loop {
        let object = match source.next_object() {
            Ok(Some(object)) => object,
            Ok(None) => break,
            Err(e) => panic!("a file that validated fails while streaming: {e}"),
        };
        assert!(ids.insert(object.id.clone()), "object id '{}' repeats", object.id);
        assert!(!object.label.is_empty(), "object '{}' has an empty label", object.id);
        let len = object.t.len();
        assert!(len > 0, "object '{}' has no readings", object.id);
        assert!(object.t.iter().all(|t| t.is_finite()), "object '{}': t {:?}", object.id, object.t);
        assert!(
            object.t.windows(2).all(|w| w[0] < w[1]),
            "object '{}': t not increasing: {:?}",
            object.id,
            object.t
        );
        assert_eq!(object.series.len(), sensors.len(), "object '{}'", object.id);
        let mut readings = 0usize;
        for (series, sensor) in object.series.iter().zip(&sensors) {
            match (series, &sensor.kind) {
                (Series::Continuous(v), SensorKind::Continuous) => {
                    assert_eq!(v.len(), len, "object '{}' sensor '{}'", object.id, sensor.name);
                    assert!(
                        v.iter().all(|x| !x.is_infinite()),
                        "object '{}' sensor '{}': an infinite reading",
                        object.id,
                        sensor.name
                    );
                    readings += v.iter().filter(|x| x.is_finite()).count();
                }
                (Series::Discrete(v), SensorKind::Discrete { states }) => {
                    assert_eq!(v.len(), len, "object '{}' sensor '{}'", object.id, sensor.name);
                    assert!(
                        v.iter().flatten().all(|&s| (s as usize) < states.len()),
                        "object '{}' sensor '{}': a state out of range",
                        object.id,
                        sensor.name
                    );
                    readings += v.iter().flatten().count();
                }
                (series, kind) => panic!("series {series:?} for a sensor of kind {kind:?}"),
            }
        }
        assert!(readings > 0, "object '{}' has no readings: an empty object", object.id);
    }
    if let Some(expected) = expected {
        assert_eq!(ids.len(), expected, "objects counted when opened vs streamed");
    }
}

/// Imports `data` as a long CSV, with the default options or with sensor `g` declared discrete
/// (states from the data, or in a declared order), chosen by the input's length so that every
/// input is imported once (each import opens the file twice with a 1 MiB buffer, which is
/// what costs under the address sanitizer).
pub fn csv(data: &[u8]) {
    let declaration = match data.len() % 3 {
        0 => None,
        1 => Some("g"),
        _ => Some("g:open,closed"),
    };
    let options = ImportOptions {
        discrete: declaration
            .map(|d| DiscreteDeclaration::parse(d).expect("a valid declaration"))
            .into_iter()
            .collect(),
        ..ImportOptions::default()
    };
    import(data, "fuzz.csv", Format::Csv, &options);
}

/// Imports `data` as a `.ts` file.
pub fn ts(data: &[u8]) {
    import(data, "fuzz_TRAIN.ts", Format::Ts, &ImportOptions::default());
}

/// Imports `data` as an ARFF file.
pub fn arff(data: &[u8]) {
    import(data, "fuzz_TEST.arff", Format::Arff, &ImportOptions::default());
}

/// Imports `data` as a Parquet file.
pub fn parquet(data: &[u8]) {
    import(data, "fuzz.parquet", Format::Parquet, &ImportOptions::default());
}

/// Parses `data` as a pipeline file (the parsing layer: the stages are not looked up among
/// plugins, which `resolve` does) and checks that an error names the file and a line of it.
pub fn pipeline(data: &[u8]) {
    use dfr_host::pipeline_file::PipelineFile;
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.toml");
    let lines = (text.matches('\n').count() + 1) as u64;
    match PipelineFile::parse(path, text) {
        Err(error) => {
            let message = error.to_string();
            assert!(message.contains("fuzz.toml"), "the error does not name the file: {message}");
            let line = error.line().unwrap_or_else(|| panic!("no line in: {message}"));
            assert!((1..=lines).contains(&line), "line {line} of {lines} in: {message}");
        }
        Ok(file) => {
            assert!(!file.dataset().trim().is_empty());
            assert!(!file.stages().is_empty());
            for stage in file.stages() {
                assert!((1..=lines).contains(&stage.line), "stage line {}", stage.line);
                assert!((1..=lines).contains(&stage.plugin_line));
                assert!(stage.params.iter().all(|p| (1..=lines).contains(&p.line)));
                // What a failing stage's message is matched against.
                let message = format!("plugin '{}': parameter 'x' is wrong", stage.plugin);
                let (position, _, location) = file.locate(&message).expect("the stage is found");
                assert!(position >= 1 && location.line.is_some_and(|l| l <= lines));
            }
            let objects: Vec<(String, String)> =
                (0..6).map(|i| (format!("o{i}"), ["a", "b"][i % 2].to_string())).collect();
            match file.split_map(&objects) {
                Ok(Some(map)) => assert_eq!(map.len(), objects.len()),
                Ok(None) => {}
                Err(e) => assert!(e.line().is_some_and(|l| l <= lines), "{e}"),
            }
            let _ = file.split().to_json();
        }
    }
}
