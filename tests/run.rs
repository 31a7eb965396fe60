//! `dfr run PIPELINE.toml`: pipelines of any plugins (the third-party example too) from a TOML
//! file, recorded in the catalog; bad pipelines refused with the line to fix, writing nothing.

use std::path::{Path, PathBuf};

use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::util::{TestDir, assert_unchanged, plugin_build_dir};

/// The repository's `examples/` folder.
fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// The rows of `dfr sql QUERY --json`.
fn sql(t: &TestDir, query: &str) -> Vec<Value> {
    match t.dfr().args(["sql", query, "--json"]).json() {
        Value::Array(rows) => rows,
        other => panic!("not an array: {other}"),
    }
}

/// A small dataset with known readings: four objects of two classes, three continuous
/// sensors, five readings each (x_i = o + i, y_i = (o·i) mod 7, z_i = i²).
fn tiny_csv() -> (String, Vec<[[f64; 3]; 5]>) {
    let mut text = String::from("object_id,label,t,x,y,z\n");
    let mut objects = Vec::new();
    for o in 0..4 {
        let mut readings = [[0.0; 3]; 5];
        for (i, r) in readings.iter_mut().enumerate() {
            let (of, i_f) = (o as f64, i as f64);
            *r = [of + i_f, ((o * i) % 7) as f64, i_f * i_f];
            text.push_str(&format!(
                "o{o},{},{i},{},{},{}\n",
                if o % 2 == 0 { "even" } else { "odd" },
                r[0],
                r[1],
                r[2]
            ));
        }
        objects.push(readings);
    }
    (text, objects)
}

#[test]
fn a_pipeline_with_a_third_party_plugin_runs_and_is_recorded() {
    plugin_build_dir();
    let t = TestDir::new();
    let (csv, objects) = tiny_csv();
    let data = t.write("tiny.csv", csv);
    t.dfr().args(["import", "--name", "tiny"]).arg(&data).ok();
    let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "myplugins");
    let pipeline = t.write(
        "lag.toml",
        r#"# normalise every reading over all objects, then the example miner
dataset = "tiny"

[[stage]]
plugin = "normalise"
timepoints = 0
mode = "whole"

[[stage]]
plugin = "lagdiff"
lag = 2
pairs = ["x,y"]
"#,
    );
    let out = t.path().join("lag.csv");
    let report = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .arg("run")
        .arg(&pipeline)
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .json();
    assert_eq!(report["status"], "done", "{report}");
    let run = report["run"].as_i64().expect("a run id");
    let installed = t.plugin_file("lagdiff", "myplugins");
    let sha = hex::encode(Sha256::digest(std::fs::read(&installed).expect("the plugin file")));
    let stage = &report["stages"][1];
    assert_eq!(stage["name"], "lagdiff");
    assert_eq!(stage["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(stage["sha256"], sha, "the file from the plugin folder ran: {report}");
    assert_eq!(stage["params"]["lag"], 2);
    assert!(stage["seconds"].is_number());
    // 4 objects × 1 pair × (5 − 2) values.
    assert_eq!(report["outputs"]["rows"], 12, "{report}");

    let rows = sql(
        &t,
        &format!(
            "SELECT kind, status, dataset, plugins, parameters, pipeline FROM runs WHERE id = {run}"
        ),
    );
    assert_eq!(rows.len(), 1);
    let row = &rows[0];
    assert_eq!((row["kind"].as_str(), row["status"].as_str()), (Some("pipeline"), Some("done")));
    assert_eq!(row["dataset"], "tiny");
    assert_eq!(row["pipeline"].as_str(), std::fs::read_to_string(&pipeline).ok().as_deref());
    let plugins: Value =
        serde_json::from_str(row["plugins"].as_str().expect("text")).expect("json");
    let lagdiff = plugins
        .as_array()
        .and_then(|p| p.iter().find(|p| p["name"] == "lagdiff"))
        .unwrap_or_else(|| panic!("lagdiff in {plugins}"));
    assert_eq!(lagdiff["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(lagdiff["sha256"], sha);
    assert!(lagdiff["path"].as_str().is_some_and(|p| p.contains("myplugins")), "{lagdiff}");
    let params: Value =
        serde_json::from_str(row["parameters"].as_str().expect("text")).expect("json");
    assert_eq!(params[0]["params"]["mode"], "whole", "resolved parameters: {params}");
    assert_eq!(params[0]["params"]["resample"], "pick", "defaults are recorded too: {params}");

    // The run's own copy and --out hold the same table.
    let stored = t.workspace().join(format!("runs/{run}/output.parquet"));
    assert!(stored.is_file(), "{} is written", stored.display());
    let text = std::fs::read_to_string(&out).expect("--out");
    assert_eq!(text.lines().next(), Some("object_id,label,split,a,b,t,dfr"));
    assert_eq!(text.lines().count(), 13);

    // One value by hand: object o3, pair (x, y), t = 1, lag 2, after min-max over all objects.
    let range = |s: usize| {
        let values = objects.iter().flat_map(|o| o.iter().map(move |r| r[s]));
        let (lo, hi) = values.fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        hi - lo
    };
    let o3 = &objects[3];
    let expected = (o3[2][0] - o3[0][0]) / range(0) - (o3[2][1] - o3[0][1]) / range(1);
    let line =
        text.lines().find(|l| l.starts_with("o3,odd,train,x,y,1,")).expect("o3's first value");
    let got: f64 = line.rsplit(',').next().and_then(|v| v.parse().ok()).expect("a number");
    assert!((got - expected).abs() < 1e-12, "{got} vs {expected}");
}

#[test]
fn a_classification_pipeline_records_its_test_metrics() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "3"]).ok();
    let pipeline = t.write(
        "classify.toml",
        r#"dataset = "mira"
seed = 1

[split]
test_share = 0.25

[[stage]]
plugin = "normalise"
timepoints = 6

[[stage]]
plugin = "dfr"

[[stage]]
plugin = "filter"
mode = "select"
theta = 0.05

[[stage]]
plugin = "mlp"
hidden = "12"
epochs = 40
"#,
    );
    let out = t.path().join("predictions.csv");
    let report = t.dfr().arg("run").arg(&pipeline).arg("--out").arg(&out).arg("--json").json();
    let run = report["run"].as_i64().expect("a run id");
    let names: Vec<&str> = report["stages"]
        .as_array()
        .expect("stages")
        .iter()
        .filter_map(|s| s["name"].as_str())
        .collect();
    assert_eq!(names, ["normalise", "dfr", "filter", "mlp"]);
    assert_eq!(report["stages"][3]["params"]["seed"], 1, "the pipeline's seed reaches the MLP");
    assert_eq!(report["outputs"]["kind"], "predictions");
    assert_eq!(report["outputs"]["test_objects"], 14, "one of each class's 3 recordings");

    let recorded =
        sql(&t, &format!("SELECT name, value FROM run_metrics WHERE run_id = {run} ORDER BY name"));
    let recorded: Vec<(String, f64)> = recorded
        .iter()
        .map(|r| {
            (r["name"].as_str().unwrap_or("").to_string(), r["value"].as_f64().unwrap_or(-1.0))
        })
        .collect();
    let metric_names: Vec<&str> = recorded.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(metric_names, ["accuracy", "boundary_0.1", "boundary_0.2", "mse"]);
    for (name, value) in &recorded {
        assert!((0.0..=1.0).contains(value), "{name} = {value}");
        assert_eq!(report["metrics"][name].as_f64(), Some(*value), "{name} printed as recorded");
    }
    let seed = sql(&t, &format!("SELECT seed, status FROM runs WHERE id = {run}"));
    assert_eq!((seed[0]["seed"].as_i64(), seed[0]["status"].as_str()), (Some(1), Some("done")));

    // The recorded accuracy is that of the written predictions on their test rows.
    let text = std::fs::read_to_string(&out).expect("--out");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    assert_eq!(header[..4], ["object_id", "label", "split", "predicted"]);
    assert_eq!(header.len(), 4 + 14, "one score per class");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 42, "every object is predicted");
    let test: Vec<&Vec<&str>> = rows.iter().filter(|r| r[2] == "test").collect();
    assert_eq!(test.len(), 14);
    let correct = test.iter().filter(|r| r[1] == r[3]).count();
    let accuracy = recorded.iter().find(|(n, _)| n == "accuracy").map(|(_, v)| *v);
    assert_eq!(accuracy, Some(correct as f64 / 14.0));
}

#[test]
fn bad_pipelines_name_the_line_and_leave_the_workspace_unchanged() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    let before = t.snapshot();
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "unknown stage",
            "dataset = \"mira\"\n\n[[stage]]\nplugin = \"normalise\"\n\n[[stage]]\nplugin = \"nosuch\"\n",
            &["bad.toml:7:", "stage 2", "no plugin named 'nosuch'", "normalise", "lagdiff"],
        ),
        (
            "unknown parameter",
            "dataset = \"mira\"\n[[stage]]\nplugin = \"dfr\"\nepsilon = 0.1\nepsilonn = 0.2\n",
            &["bad.toml:5:", "no parameter 'epsilonn'", "epsilon, pairs"],
        ),
        (
            "parameter out of range",
            "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\n[[stage]]\nplugin = \"dfr\"\n\nepsilon = -1\n",
            &["bad.toml:7:", "stage 2", "'epsilon'", "below its minimum"],
        ),
        (
            "parameter of the wrong type",
            "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\ntimepoints = \"ten\"\n",
            &["bad.toml:4:", "'timepoints'", "type"],
        ),
        (
            "a value the plugin itself refuses",
            "dataset = \"mira\"\n[[stage]]\nplugin = \"mlp\"\nepochs = 3\nhidden = \"lots\"\n",
            &["bad.toml:5:", "'hidden'"],
        ),
        (
            "kind mismatch",
            "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\n[[stage]]\nplugin = \"mlp\"\n\n# mining predictions?\n[[stage]]\nplugin = \"dfr\"\n",
            &[
                "bad.toml:8:",
                "stage 3 ('dfr') reads panel tables",
                "stage 2 ('mlp') gives it predictions",
            ],
        ),
        (
            "invalid TOML",
            "dataset = \"mira\"\n[[stage]]\nplugin = \"dfr\"\nepsilon = 0.01\ntheta = \n",
            &["bad.toml:5:", "invalid pipeline"],
        ),
        (
            "an unknown key",
            "dataset = \"mira\"\nsede = 3\n[[stage]]\nplugin = \"dfr\"\n",
            &["bad.toml:2:", "unknown field `sede`"],
        ),
        ("no dataset", "[[stage]]\nplugin = \"dfr\"\n", &["bad.toml:1:", "names no dataset"]),
        (
            "an unknown dataset",
            "\ndataset = \"mirra\"\n[[stage]]\nplugin = \"dfr\"\n",
            &["bad.toml:2:", "'mirra'", "mira"],
        ),
        (
            "a stage without a plugin",
            "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\n[[stage]]\nepsilon = 0.1\n",
            &["bad.toml:4:", "stage 2 has no `plugin`"],
        ),
        (
            "a split key of another method",
            "dataset = \"mira\"\n[split]\ntest_share = 0.25\nmethod = \"dataset\"\n[[stage]]\nplugin = \"dfr\"\n",
            &["bad.toml:3:", "test_share", "stratified"],
        ),
        (
            "a split the dataset does not have",
            "dataset = \"mira\"\n[split]\nmethod = \"dataset\"\n[[stage]]\nplugin = \"dfr\"\n",
            &["bad.toml:2:", "split = train"],
        ),
    ];
    let out = t.path().join("never.csv");
    for (what, text, expected) in cases {
        let file = t.write("bad.toml", text);
        let err = t.dfr().arg("run").arg(&file).arg("--out").arg(&out).arg("--json").fails();
        for fragment in *expected {
            assert!(err.contains(fragment), "{what}: message lacks {fragment:?}:\n{err}");
        }
        assert_unchanged(&before, &t.snapshot(), what);
        assert!(!out.exists(), "{what}: --out must not be written");
    }
    assert_eq!(sql(&t, "SELECT count(*) AS n FROM runs")[0]["n"], 0);
}

#[test]
fn a_run_that_fails_on_the_data_is_recorded_as_failed_naming_the_line() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    // `pairs` is checked against the dataset's sensors only when the data arrives.
    let file = t.write(
        "late.toml",
        "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\nmode = \"whole\"\n[[stage]]\nplugin = \"dfr\"\npairs = [\"lift_m,nose\"]\n",
    );
    let err = t.dfr().arg("run").arg(&file).fails();
    assert!(err.contains("late.toml:7: stage 2 ('dfr')"), "the line of `pairs`: {err}");
    assert!(err.contains("nose"), "{err}");
    let runs = sql(&t, "SELECT id, status, error FROM runs");
    assert_eq!(runs.len(), 1);
    assert_eq!(runs[0]["status"], "failed");
    assert!(runs[0]["error"].as_str().is_some_and(|e| e.contains("nose")), "{runs:?}");
    assert!(!t.workspace().join("runs/1").exists(), "a failed run keeps no partial output");
}

#[test]
fn the_shipped_examples_are_valid_and_the_mining_one_runs() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    let before = t.snapshot();
    let mut names = Vec::new();
    for entry in std::fs::read_dir(examples()).expect("examples/") {
        let path = entry.expect("an entry").path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let plan = t.dfr().arg("run").arg(&path).args(["--check", "--json"]).json();
        assert_eq!(plan["valid"], true, "{}: {plan}", path.display());
        names.push(path.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string());
    }
    names.sort();
    for expected in ["classify-mira-dfr.toml", "lagdiff.toml", "mine-mira.toml"] {
        assert!(names.iter().any(|n| n == expected), "{expected} in {names:?}");
    }
    assert_unchanged(&before, &t.snapshot(), "--check writes nothing");

    let report = t.dfr().arg("run").arg(examples().join("mine-mira.toml")).arg("--json").json();
    // 28 objects × 66 pairs of 12 sensors × 9 values.
    assert_eq!(report["outputs"]["rows"], 28 * 66 * 9, "{report}");
    assert_eq!(report["outputs"]["kind"], "trends");
    assert_eq!(report["metrics"], serde_json::json!({}), "mining has no test metrics");
}
