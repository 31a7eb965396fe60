//! Datasets: importing a file (or standard input) into the workspace, simulating the MIRA robot
//! and importing its recordings (or writing them to a long CSV), and listing and showing what
//! the workspace holds. The input is read once and validated in the workspace's spool before
//! the workspace is opened for writing, so bad input writes nothing (not even the catalog).

use std::path::{Path, PathBuf};
use std::time::Instant;

use dfr_core::PanelSource;
use dfr_core::simulator::{MiraConfig, MiraSimulator};
use dfr_core::sources::csv::write_long_csv;
use dfr_core::sources::{self, Format, ImportOptions};
use dfr_store::{
    DatasetDetail, DatasetSummary, ImportOutcome, OutputFormat, Workspace, check_dataset_name,
    check_output_file,
};
use serde_json::{Value, json};

use crate::error::{Context as _, Result, bail};
use crate::progress::Progress;

/// What to import: a file, or standard input (`-`, then `format` is needed).
#[derive(Debug, Clone)]
pub struct ImportRequest {
    /// The file, or `-` for standard input.
    pub file: PathBuf,
    /// The dataset's name; `None`: the file name without its extension.
    pub name: Option<String>,
    /// The file's format; `None`: from its extension.
    pub format: Option<Format>,
    /// Replace a dataset of the same name that holds other content.
    pub replace: bool,
    /// The columns to read and the discrete sensors declared.
    pub options: ImportOptions,
}

/// Every input format, in the order a front end lists them.
pub const FORMATS: [Format; 4] = [Format::Csv, Format::Parquet, Format::Ts, Format::Arff];

/// The format named `name` ([`Format::name`]: `csv`, `parquet`, `ts`, `arff`).
pub fn format_named(name: &str) -> Result<Format> {
    FORMATS.into_iter().find(|f| f.name() == name).with_context(|| {
        let names: Vec<&str> = FORMATS.iter().map(|f| f.name()).collect();
        format!("unknown format '{name}' (formats: {})", names.join(", "))
    })
}

/// How messages name an input: `stdin` for `-`.
pub fn shown_name(file: &Path) -> String {
    if file == Path::new(sources::spool::STDIN) {
        "stdin".to_string()
    } else {
        file.display().to_string()
    }
}

/// The dataset name of an import: the one given, else the file name without its extension
/// (standard input has none, so the name must be given).
pub fn dataset_name(file: &Path, name: Option<&str>) -> Result<String> {
    if let Some(name) = name {
        check_dataset_name(name)?;
        return Ok(name.to_string());
    }
    if file == Path::new(sources::spool::STDIN) {
        bail!("standard input has no file name to make a dataset name from; pass --name NAME");
    }
    let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
    if check_dataset_name(stem).is_err() {
        bail!(
            "cannot make a dataset name from the file name '{}'; pass --name NAME",
            file.display()
        );
    }
    Ok(stem.to_string())
}

/// Imports `request.file` into the workspace at `root`: reads the input once into the
/// workspace's spool and validates that copy, then (only then) opens the workspace, creating
/// it if missing, and stores the dataset.
pub async fn import_file(
    root: &Path,
    request: &ImportRequest,
    progress: &dyn Progress,
) -> Result<ImportOutcome> {
    let name = dataset_name(&request.file, request.name.as_deref())?;
    // Before anything is read: standard input has no extension to tell the format by.
    let format = sources::format_of(&request.file, request.format)?;
    let shown = shown_name(&request.file);
    progress.step(&format!("reading {shown} ({})", format.name()));
    let started = Instant::now();
    progress.start(&format!("checking {shown}"), None, "");
    let opened = sources::open_once(
        &request.file,
        Some(format),
        &request.options,
        &Workspace::spool_folder(root),
    );
    progress.finish();
    let mut source = opened?;
    progress.step(&format!(
        "validated {shown}: {} objects, {} sensors in {:.2} s",
        source.object_count().map_or("?".to_string(), |n| n.to_string()),
        source.sensors().len(),
        started.elapsed().as_secs_f64()
    ));
    let ws = Workspace::open_or_create(root).await?;
    let outcome =
        import_source(&ws, source.as_mut(), &name, format.name(), request.replace, progress).await;
    ws.close().await;
    outcome
}

/// Stores a validated source as dataset `name` (`format` is what the catalog records as its
/// origin's format).
pub async fn import_source(
    ws: &Workspace,
    source: &mut dyn PanelSource,
    name: &str,
    format: &str,
    replace: bool,
    progress: &dyn Progress,
) -> Result<ImportOutcome> {
    let started = Instant::now();
    progress.start(
        &format!("importing {name}"),
        source.object_count().map(|n| n as u64),
        "objects",
    );
    let outcome = ws.import(source, name, format, replace, &mut |n| progress.advance(n)).await;
    progress.finish();
    let outcome = outcome?;
    let d = summary(&outcome);
    progress.step(&format!(
        "stored dataset '{}': {} objects, {} readings in {} ({:.2} s)",
        d.name,
        d.objects,
        d.readings,
        d.file,
        started.elapsed().as_secs_f64()
    ));
    Ok(outcome)
}

/// The dataset an import left in the catalog, whatever it did.
pub fn summary(outcome: &ImportOutcome) -> &DatasetSummary {
    let (ImportOutcome::Imported(d) | ImportOutcome::Replaced(d) | ImportOutcome::Unchanged(d)) =
        outcome;
    d
}

/// Simulates the MIRA robot (`config`) and imports its recordings as dataset `name` into the
/// workspace at `root` (created if missing).
pub async fn simulate_mira(
    root: &Path,
    config: MiraConfig,
    name: &str,
    replace: bool,
    progress: &dyn Progress,
) -> Result<ImportOutcome> {
    let mut simulator = MiraSimulator::new(config)?;
    check_dataset_name(name)?;
    let ws = Workspace::open_or_create(root).await?;
    let outcome = import_source(&ws, &mut simulator, name, "simulator", replace, progress).await;
    ws.close().await;
    outcome
}

/// Simulates the MIRA robot and writes its recordings to the long CSV `out` instead of
/// importing them (`out` is refused inside the workspace at `root`, and when it exists unless
/// `force`). Returns how many recordings were written.
pub fn simulate_mira_to_csv(
    root: &Path,
    config: MiraConfig,
    out: &Path,
    force: bool,
    progress: &dyn Progress,
) -> Result<u64> {
    check_output_file(out, OutputFormat::LongCsv, root, force)?;
    let mut simulator = MiraSimulator::new(config)?;
    progress.start(
        &format!("writing {}", out.display()),
        simulator.object_count().map(|n| n as u64),
        "objects",
    );
    let written = write_long_csv(&mut simulator, out, &mut |n| progress.advance(n));
    progress.finish();
    Ok(written?)
}

/// The datasets of the workspace at `root`, by name (none when it has no catalog: listing
/// never creates a workspace).
pub async fn list(root: &Path) -> Result<Vec<DatasetSummary>> {
    let Some(ws) = Workspace::open_existing(root).await? else {
        return Ok(Vec::new());
    };
    let found = ws.datasets().await;
    ws.close().await;
    Ok(found?)
}

/// One dataset of the workspace at `root`: its catalog row, sensors and class counts.
pub async fn show(root: &Path, name: &str) -> Result<DatasetDetail> {
    let Some(ws) = Workspace::open_existing(root).await? else {
        bail!("no dataset named '{name}': workspace {} has no catalog yet", root.display());
    };
    let detail = ws.detail(name).await;
    ws.close().await;
    Ok(detail?)
}

/// A dataset's detail as JSON: the catalog row's fields, `sensor_list` (name, kind, states)
/// and `class_counts`.
pub fn detail_json(detail: &DatasetDetail) -> Result<Value> {
    let sensors: Vec<_> = detail
        .sensor_list
        .iter()
        .map(|s| json!({"name": s.name, "kind": s.kind.name(), "states": s.kind.states()}))
        .collect();
    let mut value = serde_json::to_value(&detail.summary)?;
    if let Some(map) = value.as_object_mut() {
        map.insert("sensor_list".into(), json!(sensors));
        map.insert("class_counts".into(), serde_json::to_value(&detail.class_counts)?);
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::NoProgress;

    fn request(file: PathBuf) -> ImportRequest {
        ImportRequest {
            file,
            name: None,
            format: None,
            replace: false,
            options: ImportOptions {
                id_column: "object_id".into(),
                label_column: "label".into(),
                label_optional: false,
                time_column: "t".into(),
                split_column: "split".into(),
                discrete: Vec::new(),
            },
        }
    }

    #[test]
    fn every_format_is_found_by_its_name_and_no_other() {
        for f in FORMATS {
            assert_eq!(format_named(f.name()).expect("a format"), f);
        }
        let e = format_named("xlsx").expect_err("not a format");
        assert!(e.to_string().contains("formats: csv, parquet, ts, arff"), "{e}");
    }

    #[test]
    fn names_come_from_the_file_or_must_be_given() {
        assert_eq!(dataset_name(Path::new("/x/robot-1.csv"), None).expect("a name"), "robot-1");
        assert_eq!(dataset_name(Path::new("-"), Some("piped")).expect("a name"), "piped");
        let e = dataset_name(Path::new("-"), None).expect_err("stdin needs a name");
        assert!(e.to_string().contains("pass --name"), "{e}");
        assert!(dataset_name(Path::new("a.csv"), Some("")).is_err());
        assert_eq!(shown_name(Path::new("-")), "stdin");
    }

    #[tokio::test]
    async fn a_csv_imports_once_and_bad_input_writes_nothing() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let root = dir.path().join("ws");
        let file = dir.path().join("tiny.csv");
        std::fs::write(
            &file,
            "object_id,label,t,x,y\n1,a,0,1.0,2.0\n1,a,1,2.0,3.0\n2,b,0,5.0,1.0\n2,b,1,4.0,0.5\n",
        )
        .expect("the csv");
        let bad = dir.path().join("bad.csv");
        std::fs::write(&bad, "object_id,label,t,x\n1,a,0\n").expect("the csv");
        let e = import_file(&root, &request(bad), &NoProgress).await.expect_err("a short row");
        assert!(e.to_string().contains("bad.csv"), "the error names the file: {e}");
        assert!(!root.join("catalog.sqlite").exists(), "a failed import made no catalog");
        assert!(list(&root).await.expect("a list").is_empty());

        let outcome = import_file(&root, &request(file.clone()), &NoProgress).await;
        let ImportOutcome::Imported(d) = outcome.expect("imported") else {
            panic!("a new dataset")
        };
        assert_eq!((d.name.as_str(), d.objects, d.sensors, d.classes), ("tiny", 2, 2, 2));
        let again = import_file(&root, &request(file), &NoProgress).await.expect("unchanged");
        assert!(matches!(again, ImportOutcome::Unchanged(_)));
        let names: Vec<_> =
            list(&root).await.expect("a list").into_iter().map(|d| d.name).collect();
        assert_eq!(names, ["tiny"]);
        let detail = show(&root, "tiny").await.expect("the dataset");
        let value = detail_json(&detail).expect("json");
        assert_eq!(value["sensor_list"][1]["name"], "y");
        assert_eq!(value["class_counts"].as_array().map(Vec::len), Some(2));
        assert!(show(&root, "nope").await.is_err());
    }

    #[tokio::test]
    async fn the_simulator_imports_or_writes_a_csv() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let root = dir.path().join("ws");
        let config = MiraConfig { seed: 3, reps: 1 };
        let outcome =
            simulate_mira(&root, config, "m", false, &NoProgress).await.expect("imported");
        assert_eq!(summary(&outcome).objects, 14, "one recording of each of the 14 actions");
        let out = dir.path().join("m.csv");
        let written =
            simulate_mira_to_csv(&root, config, &out, false, &NoProgress).expect("written");
        assert_eq!(written, 14);
        assert!(simulate_mira_to_csv(&root, config, &out, false, &NoProgress).is_err());
        let zero = MiraConfig { seed: 0, reps: 0 };
        assert!(simulate_mira(&root, zero, "z", false, &NoProgress).await.is_err());
    }
}
