//! Integrity (issue #14): a file of the workspace changed on disk is never used. 64 flipped
//! bytes in the middle of a dataset's data page stop `mine`, `train`, `experiment`,
//! `plugins run` and `run` with exit 1 and a message naming the file and `dfr doctor` (no run is
//! recorded done); flipped bytes in a run's `trends.parquet` or `summaries.parquet` stop
//! `trends --level object` and `plot`; `doctor --json` names each damaged file. A catalog with
//! 200 damaged bytes is reported by `doctor --json` as JSON, and `import` and `mine` refuse to
//! write to it, leaving it byte for byte as it was.

use std::path::{Path, PathBuf};

use parquet::file::reader::{FileReader, SerializedFileReader};
use serde_json::Value;

use crate::util::{TestDir, plugin_build_dir, test_dataset};

/// Flips 64 bytes in the middle of the data pages of the largest column chunk of the Parquet
/// file `path` — a data page, far from the footer — keeping its size.
fn damage_a_data_page(path: &Path) {
    let reader = SerializedFileReader::new(std::fs::File::open(path).expect("open"))
        .expect("a Parquet file");
    let (start, len) = reader
        .metadata()
        .row_groups()
        .iter()
        .flat_map(|g| g.columns().iter())
        .map(|c| {
            let data = c.data_page_offset() as u64;
            let (chunk, chunk_len) = c.byte_range();
            (data, chunk + chunk_len - data)
        })
        .max_by_key(|&(_, len)| len)
        .expect("a column chunk");
    assert!(len > 256, "{}: the largest data pages hold {len} bytes", path.display());
    let mut bytes = std::fs::read(path).expect("read");
    let at = (start + len / 2) as usize - 32;
    for b in &mut bytes[at..at + 64] {
        *b ^= 0xa5;
    }
    std::fs::write(path, &bytes).expect("write");
}

/// The one Parquet file of dataset `name`.
fn dataset_file(t: &TestDir, name: &str) -> PathBuf {
    let sql = format!("SELECT file FROM datasets WHERE name = '{name}'");
    let rows = t.dfr().args(["sql", &sql, "--json"]).json();
    t.workspace().join(rows[0]["file"].as_str().expect("the dataset's file"))
}

/// The file names `doctor --json` reports problems with (its subjects), and the report.
fn doctor(t: &TestDir) -> (Vec<String>, Value) {
    let out = t.dfr().args(["doctor", "--json"]).output();
    assert_eq!(out.status.code(), Some(1), "doctor finds problems");
    let report: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("doctor --json prints JSON ({e}): {}", String::from_utf8_lossy(&out.stdout))
    });
    assert_eq!(report["healthy"], false, "{report}");
    let subjects = report["problems"]
        .as_array()
        .expect("problems")
        .iter()
        .map(|p| format!("{} {}", p["subject"].as_str().unwrap_or(""), p["detail"]))
        .collect();
    (subjects, report)
}

fn file_name(path: &Path) -> String {
    path.file_name().expect("a name").to_string_lossy().into_owned()
}

/// The runs' statuses and errors.
fn runs(t: &TestDir) -> Vec<(String, String)> {
    let list = t.dfr().args(["runs", "--json"]).json();
    list.as_array()
        .expect("runs")
        .iter()
        .map(|r| {
            (
                r["status"].as_str().unwrap_or_default().to_string(),
                r["error"].as_str().unwrap_or_default().to_string(),
            )
        })
        .collect()
}

#[test]
fn a_damaged_dataset_page_stops_every_command_that_reads_it() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    let file = dataset_file(&t, "mira");
    damage_a_data_page(&file);
    let pipeline = t.write(
        "normalise.toml",
        "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\nmode = \"whole\"\n",
    );
    let out = t.path();
    let commands: Vec<(&str, Vec<String>)> = vec![
        ("mine", vec!["mine".into(), "mira".into()]),
        (
            "train",
            vec![
                "train".into(),
                "mira".into(),
                "--features".into(),
                "raw".into(),
                "--epochs".into(),
                "5".into(),
                "--model".into(),
                out.join("model.json").display().to_string(),
            ],
        ),
        (
            "experiment",
            ["experiment", "mira", "--reps", "2", "--features", "raw", "--epochs", "5"]
                .map(String::from)
                .to_vec(),
        ),
        (
            "plugins run",
            vec![
                "plugins".into(),
                "run".into(),
                "normalise".into(),
                "mira".into(),
                "--set".into(),
                "mode=whole".into(),
                "--out".into(),
                out.join("normalised.parquet").display().to_string(),
            ],
        ),
        (
            "run",
            vec![
                "run".into(),
                pipeline.display().to_string(),
                "--out".into(),
                out.join("output.csv").display().to_string(),
            ],
        ),
    ];
    for (name, args) in &commands {
        let err = t.dfr().args(args).fails();
        assert!(
            err.contains(&file_name(&file)) && err.contains("dfr doctor"),
            "{name}: the error names the file and dfr doctor:\n{err}"
        );
    }
    for written in ["model.json", "normalised.parquet", "output.csv"] {
        assert!(!out.join(written).exists(), "{written} is not written from damaged data");
    }
    for (status, error) in runs(&t) {
        assert_ne!(status, "done", "no run is recorded done");
        assert!(error.contains("dfr doctor"), "a failed run says why: {error}");
    }
    let (subjects, report) = doctor(&t);
    assert!(subjects.iter().any(|s| s.contains(&file_name(&file))), "{report}");
}

#[test]
fn damaged_run_files_stop_trends_and_plot_and_doctor_names_them() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    t.dfr().args(["mine", "mira"]).ok();
    t.dfr().args(["doctor"]).ok();
    let run = t.workspace().join("runs/1");
    let recorded = t.dfr().args(["sql", "SELECT file, bytes FROM run_files", "--json"]).json();
    let recorded: Vec<&str> =
        recorded.as_array().expect("rows").iter().filter_map(|r| r["file"].as_str()).collect();
    // A mining run keeps its summaries and the fitted chain its trends are recomputed from.
    assert_eq!(recorded, ["runs/1/chain.json", "runs/1/summaries.parquet"]);

    damage_a_data_page(&run.join("summaries.parquet"));
    let err = t.dfr().args(["trends", "1", "--level", "object"]).fails();
    assert!(err.contains("summaries.parquet") && err.contains("dfr doctor"), "{err}");
    let chain = run.join("chain.json");
    let text = std::fs::read_to_string(&chain).expect("the chain");
    std::fs::write(&chain, text.replacen("\"whole\"", "\"train\"", 1)).expect("edit it");
    let svg = t.path().join("trend.svg");
    let err = t.dfr().args(["plot", "1", "--pair", "lift_m,gripper", "--out"]).arg(&svg).fails();
    assert!(err.contains("chain.json") && err.contains("dfr doctor"), "{err}");
    assert!(!svg.exists(), "no figure of damaged trends");

    let (subjects, report) = doctor(&t);
    for name in ["summaries.parquet", "chain.json"] {
        assert!(subjects.iter().any(|s| s.contains(&format!("runs/1/{name}"))), "{report}");
    }
    assert!(report["run_files_checked"].as_u64() >= Some(2), "{report}");
}

#[test]
fn a_damaged_catalog_is_reported_as_json_and_never_written_to() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    t.dfr()
        .args(["import"])
        .arg(test_dataset("BasicMotions.csv"))
        .args(["--name", "BasicMotions"])
        .ok();
    let catalog = t.workspace().join("catalog.sqlite");
    assert!(!t.workspace().join("catalog.sqlite-wal").exists(), "the WAL is checkpointed");
    let mut bytes = std::fs::read(&catalog).expect("read");
    let page = 4096;
    let middle = (bytes.len() / page / 2) * page;
    for (i, b) in bytes[middle..middle + 200].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(37) ^ 0x5a;
    }
    std::fs::write(&catalog, &bytes).expect("write");
    let before = t.snapshot();

    let (subjects, report) = doctor(&t);
    assert!(subjects.iter().any(|s| s.starts_with("catalog.sqlite")), "{report}");
    assert_ne!(report["integrity"], serde_json::json!(["ok"]), "{report}");

    let err = t
        .dfr()
        .args(["import"])
        .arg(test_dataset("BasicMotions.csv"))
        .args(["--name", "again"])
        .fails();
    assert!(err.contains("catalog") && err.contains("dfr doctor"), "{err}");
    let err = t.dfr().args(["mine", "mira"]).fails();
    assert!(err.contains("catalog"), "{err}");
    let after = t.snapshot();
    let catalog_of = |s: &crate::util::Snapshot| s.get(Path::new("catalog.sqlite")).cloned();
    assert_eq!(catalog_of(&before), catalog_of(&after), "the damaged catalog is not written to");
    let datasets = |s: &crate::util::Snapshot| {
        s.keys().filter(|p| p.starts_with("datasets")).cloned().collect::<Vec<_>>()
    };
    assert_eq!(datasets(&before), datasets(&after), "no dataset file is added");
}
