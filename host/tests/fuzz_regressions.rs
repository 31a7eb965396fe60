//! Regression tests for what the fuzzers found (`fuzz/`; docs/reliability.md, "Fuzzing").
//!
//! Every file under `tests/fixtures/fuzz/<target>/` is an input that once crashed, hung or
//! broke a promise; it is imported (`pipeline/`: parsed) here with the checks of the fuzz
//! harness, `fuzz/src/lib.rs`: an error names the file (and a line of it), and a file that
//! opens streams every object it counted without an error. A sidecar `<file>.expect` holds the
//! fragments, one per line, that the error must contain; `ok` as its first line means the file
//! must import.

use std::path::{Path, PathBuf};

use dfr_core::sources::{self, Format, ImportOptions};
use dfr_core::{SensorKind, Series, SourceError};
use dfr_host::pipeline_file::PipelineFile;

/// The fixtures of one target, sorted, without their sidecars (none while its fuzzer has found
/// nothing: the folder may be absent).
fn fixtures(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/fuzz").join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .map(|entry| entry.expect("a folder entry").path())
        .filter(|p| p.is_file() && p.extension().is_none_or(|e| e != "expect"))
        .collect();
    files.sort();
    files
}

/// What the sidecar of `file` expects: `None` (anything clean), `Some(None)` (the file
/// imports) or `Some(Some(fragments))` (an error holding each fragment).
fn expectation(file: &Path) -> Option<Option<Vec<String>>> {
    let mut sidecar = file.as_os_str().to_owned();
    sidecar.push(".expect");
    let text = std::fs::read_to_string(PathBuf::from(sidecar)).ok()?;
    let lines: Vec<String> =
        text.lines().map(str::trim).filter(|l| !l.is_empty()).map(String::from).collect();
    Some(if lines.first().is_some_and(|l| l == "ok") { None } else { Some(lines) })
}

/// Imports `file` as `format` and checks the harness's promises; returns the error's message.
fn import(file: &Path, format: Format) -> Result<usize, String> {
    let data = std::fs::read(file).expect("read the fixture");
    let mut source = match sources::open(file, Some(format), &ImportOptions::default()) {
        Ok(source) => source,
        Err(error) => {
            let message = error.to_string();
            assert!(message.contains(&file.display().to_string()), "names the file: {message}");
            if let SourceError::Invalid { location, .. } = &error
                && let Some(line) = location.line
            {
                let lines = data.split(|&b| b == b'\n').count() as u64;
                assert!((1..=lines).contains(&line), "line {line} of {lines}: {message}");
            }
            return Err(message);
        }
    };
    let sensors = source.sensors().to_vec();
    let mut objects = 0;
    while let Some(object) =
        source.next_object().unwrap_or_else(|e| panic!("validated, then failed: {e}"))
    {
        objects += 1;
        let len = object.t.len();
        assert!(len > 0 && object.t.windows(2).all(|w| w[0] < w[1]), "{object:?}");
        let mut readings = 0;
        for (series, sensor) in object.series.iter().zip(&sensors) {
            match (series, &sensor.kind) {
                (Series::Continuous(v), SensorKind::Continuous) => {
                    assert_eq!(v.len(), len);
                    assert!(v.iter().all(|x| !x.is_infinite()));
                    readings += v.iter().filter(|x| x.is_finite()).count();
                }
                (Series::Discrete(v), SensorKind::Discrete { states }) => {
                    assert_eq!(v.len(), len);
                    assert!(v.iter().flatten().all(|&s| (s as usize) < states.len()));
                    readings += v.iter().flatten().count();
                }
                other => panic!("a series of the wrong kind: {other:?}"),
            }
        }
        assert!(readings > 0, "object '{}' is empty", object.id);
    }
    assert_eq!(source.object_count(), Some(objects), "counted when opened vs streamed");
    Ok(objects)
}

/// Checks every fixture of `target` imported as `format`.
fn importer_fixtures(target: &str, format: Format) {
    for file in fixtures(target) {
        let outcome = import(&file, format);
        match (expectation(&file), outcome) {
            (None, _) | (Some(None), Ok(_)) => {}
            (Some(None), Err(message)) => panic!("{} must import: {message}", file.display()),
            (Some(Some(_)), Ok(_)) => panic!("{} must be refused", file.display()),
            (Some(Some(fragments)), Err(message)) => {
                for fragment in fragments {
                    assert!(message.contains(&fragment), "lacks {fragment:?}: {message}");
                }
            }
        }
    }
}

#[test]
fn csv_fixtures() {
    importer_fixtures("csv", Format::Csv);
}

#[test]
fn ts_fixtures() {
    importer_fixtures("ts", Format::Ts);
}

#[test]
fn arff_fixtures() {
    importer_fixtures("arff", Format::Arff);
}

#[test]
fn parquet_fixtures() {
    importer_fixtures("parquet", Format::Parquet);
}

#[test]
fn pipeline_fixtures() {
    for file in fixtures("pipeline") {
        let bytes = std::fs::read(&file).expect("read the fixture");
        let text = String::from_utf8_lossy(&bytes);
        let lines = (text.matches('\n').count() + 1) as u64;
        let outcome = PipelineFile::parse(&file, &text);
        if let Err(e) = &outcome {
            let message = e.to_string();
            assert!(message.contains(&file.display().to_string()), "names the file: {message}");
            assert!(e.line().is_some_and(|l| (1..=lines).contains(&l)), "{message}");
        }
        match (expectation(&file), outcome) {
            (None, _) | (Some(None), Ok(_)) => {}
            (Some(None), Err(e)) => panic!("{} must parse: {e}", file.display()),
            (Some(Some(_)), Ok(_)) => panic!("{} must be refused", file.display()),
            (Some(Some(fragments)), Err(e)) => {
                let message = e.to_string();
                for fragment in fragments {
                    assert!(message.contains(&fragment), "lacks {fragment:?}: {message}");
                }
            }
        }
    }
}

/// Found by reading, not by the fuzzer (its inputs are a few kilobytes): the header's
/// duplicate-name check compared every column with every one before it, so a 900 kB header of
/// 100 000 columns took a minute to check. It is now a set; this header of 200 000 columns
/// would take minutes with the old check.
#[test]
fn a_header_of_200_000_columns_is_checked_at_once() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("wide.csv");
    let mut header: Vec<String> = ["object_id", "label", "t"].map(String::from).to_vec();
    header.extend((0..200_000).map(|i| format!("s{i}")));
    header.push("s7".into());
    std::fs::write(&path, format!("{}\n", header.join(","))).expect("write");
    let error = sources::open(&path, None, &ImportOptions::default()).err().expect("refused");
    let message = error.to_string();
    assert!(message.contains("wide.csv:1") && message.contains("'s7' twice"), "{message}");
}
