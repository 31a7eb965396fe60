//! The linear classifiers `ridge` and `logistic` (issue #16): listed, conformant, and the last
//! stage of a dFr pipeline on the simulated robot, with their scores checked row by row.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::{TestDir, plugin_build_dir};

/// The built library of a stock plugin.
fn library(name: &str) -> PathBuf {
    plugin_build_dir().join(format!("lib{name}.so"))
}

/// The paper's pipeline (normalise → dFr → threshold selection) with `classifier` last.
fn pipeline(classifier: &str) -> String {
    format!(
        r#"dataset = "mira"
seed = 0

[split]
test_share = 0.25

[[stage]]
plugin = "normalise"
timepoints = 10
mode = "train"

[[stage]]
plugin = "dfr"
epsilon = 0.01

[[stage]]
plugin = "filter"
mode = "select"
method = "threshold"
theta = 0.05
share = 0.5

[[stage]]
{classifier}
"#
    )
}

/// A predictions CSV: the header, then each row's cells (no quoting: the simulator's names and
/// labels have no commas).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("the predictions");
    let mut lines = text.lines();
    let split = |l: &str| l.split(',').map(str::to_string).collect::<Vec<_>>();
    let header = split(lines.next().expect("a header"));
    assert!(!text.contains('"'), "no quoted cells expected");
    (header, lines.map(split).collect())
}

/// Runs `classifier` last on the simulated robot; returns the run's report and its predictions.
fn run(t: &TestDir, name: &str, classifier: &str) -> (Value, Vec<String>, Vec<Vec<String>>) {
    let file = t.write(&format!("{name}.toml"), pipeline(classifier));
    let out = t.path().join(format!("{name}.csv"));
    let report = t.dfr().arg("run").arg(&file).arg("--out").arg(&out).arg("--json").json();
    assert_eq!(report["status"], "done", "{report}");
    let (header, rows) = read_csv(&out);
    (report, header, rows)
}

#[test]
fn ridge_and_logistic_are_listed_and_pass_the_conformance_suite() {
    let t = TestDir::new();
    plugin_build_dir();
    let list = t.dfr().args(["plugins", "--json"]).json();
    for (name, lib) in [("ridge", "dfr_plugin_ridge"), ("logistic", "dfr_plugin_logistic")] {
        let p = list
            .as_array()
            .and_then(|a| a.iter().find(|p| p["name"] == name))
            .unwrap_or_else(|| panic!("{name} listed in {list}"));
        assert_eq!(
            (p["kind"].as_str(), p["input"].as_str(), p["output"].as_str(), p["fitted"].as_bool()),
            (Some("classifier"), Some("features"), Some("predictions"), Some(true)),
            "{p}"
        );
        let out = t.dfr().args(["plugins", "check"]).arg(library(lib)).ok();
        assert!(out.contains(" 0 failed") && !out.contains("FAIL"), "{lib}:\n{out}");
    }
    let ridge = list.as_array().and_then(|a| a.iter().find(|p| p["name"] == "ridge")).cloned();
    let alphas = ridge
        .and_then(|r| r["parameters"].as_array()?.iter().find(|q| q["name"] == "alphas").cloned());
    assert_eq!(
        alphas.map(|a| a["default"].clone()),
        Some(serde_json::json!("logspace(-3, 3, 13)"))
    );
}

#[test]
fn ridge_and_logistic_classify_the_simulated_robot_after_dfr() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "6"]).ok();
    let classes = 14;
    let chance = 1.0 / classes as f64;
    for (name, stage) in [
        ("ridge", "plugin = \"ridge\"".to_string()),
        ("logistic", "plugin = \"logistic\"\nC = 1.0\nmax_iter = 100".to_string()),
    ] {
        let (report, header, rows) = run(&t, name, &stage);
        let outputs = &report["outputs"];
        assert_eq!(outputs["kind"], "predictions", "{report}");
        assert_eq!(outputs["steps"][4], name, "{report}");
        assert_eq!(
            (outputs["objects"].as_u64(), outputs["test_objects"].as_u64()),
            (Some(84), Some(28))
        );
        let accuracy = report["metrics"]["accuracy"].as_f64().expect("test accuracy");
        // 28 test objects of 14 classes: chance is 1/14; the MLP's example reaches 0.46.
        assert!(accuracy > 4.0 * chance, "{name}: test accuracy {accuracy} ({report})");
        assert_eq!(&header[..4], ["object_id", "label", "split", "predicted"]);
        assert_eq!(header.len(), 4 + classes, "{header:?}");
        let mut sorted = header[4..].to_vec();
        sorted.sort();
        assert_eq!(sorted, header[4..], "score columns are the sorted classes");
        assert_eq!(rows.len(), 84);
        let mut correct = 0;
        for row in &rows {
            let scores: Vec<f64> = row[4..].iter().map(|v| v.parse().expect("a score")).collect();
            // The predicted class is the largest score.
            let best =
                (0..classes).max_by(|&a, &b| scores[a].total_cmp(&scores[b])).expect("a class");
            assert_eq!(row[3], header[4 + best], "{name}: {row:?}");
            // Logistic: probabilities. Ridge: the fits of the 0/1 indicators, which sum to 1
            // (the fit of the sum, a constant, is exact) but may leave [0, 1].
            let sum: f64 = scores.iter().sum();
            assert!((sum - 1.0).abs() < 1e-9, "{name}: scores sum to {sum}: {row:?}");
            if name == "logistic" {
                assert!(scores.iter().all(|s| (0.0..=1.0).contains(s)), "{row:?}");
            }
            if row[2] == "test" && row[1] == row[3] {
                correct += 1;
            }
        }
        assert!((correct as f64 / 28.0 - accuracy).abs() < 1e-12, "the report's accuracy");
    }
    // Raw decision values on request: the same predictions, scores of the ±1 targets (d = 2s − 1).
    let (_, _, indicator) = run(&t, "ridge2", "plugin = \"ridge\"");
    let (_, _, decision) = run(&t, "ridge3", "plugin = \"ridge\"\nscores = \"decision\"");
    for (a, b) in indicator.iter().zip(&decision) {
        assert_eq!(a[..4], b[..4]);
        for (s, d) in a[4..].iter().zip(&b[4..]) {
            let (s, d): (f64, f64) = (s.parse().expect("score"), d.parse().expect("score"));
            assert!((2.0 * s - 1.0 - d).abs() < 1e-9, "{s} vs {d}");
        }
    }
}

#[test]
fn bad_parameters_are_refused_naming_them() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    for (name, stage, expect) in [
        ("c0", "plugin = \"logistic\"\nC = 0.0", "parameter 'C'"),
        ("alphas", "plugin = \"ridge\"\nalphas = \"0, 1\"", "alphas"),
        ("grid", "plugin = \"ridge\"\nalphas = \"logspace(1, 2)\"", "logspace"),
    ] {
        let file = t.write(&format!("{name}.toml"), pipeline(stage));
        let err = t.dfr().arg("run").arg(&file).fails();
        assert!(err.contains(expect), "{name}: {err}");
    }
}
