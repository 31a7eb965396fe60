//! Any miner in every verb (issue #15): a third-party miner plugin (the example `lagdiff`,
//! installed as a team would) mines a recorded run that `trends` and `plot` read, labelled with
//! its name; a file of stages joins the study beside the stock feature sets; `--classifier`
//! keys the results `FEATURES/CLASSIFIER`; a parameter the miner does not declare is refused.

use crate::util::{TestDir, test_dataset};

/// A workspace with BasicMotions imported as `bm` and lagdiff installed in `team/`.
fn setup() -> (TestDir, std::path::PathBuf) {
    let t = TestDir::new();
    let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "team");
    t.dfr().args(["import", "--name", "bm"]).arg(test_dataset("BasicMotions.csv")).ok();
    (t, dir)
}

#[test]
fn a_third_party_miner_stores_a_run_that_trends_and_plot_read() {
    let (t, dir) = setup();
    let mined = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["mine", "bm", "--miner", "lagdiff", "--set", "lag=2", "--json"])
        .json();
    let run = mined["run"].as_i64().expect("a run id");
    assert_eq!(mined["miner"]["name"], "lagdiff");
    assert_eq!(mined["value_label"], "lagdiff");
    assert_eq!(mined["miner"]["params"]["lag"], 2);
    assert!(mined["miner"]["sha256"].as_str().is_some_and(|s| s.len() == 64), "{mined}");
    // 80 objects × 15 pairs × (T = 10 − lag 2) values.
    assert_eq!(mined["rows"], 80 * 15 * 8, "{mined}");
    assert!(mined.get("epsilon").is_none(), "no dummy epsilon: {mined}");

    // The run records the miner's name, version and checksum.
    let runs = t.dfr().args(["runs", "--json"]).json();
    let recorded =
        runs.as_array().and_then(|r| r.iter().find(|x| x["id"] == run)).expect("the run is listed");
    assert_eq!(recorded["status"], "done");
    assert!(recorded.to_string().contains("lagdiff"), "{recorded}");

    let top = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["trends", &run.to_string(), "--class", "Running", "--top", "3", "--json"])
        .json();
    let rows = top.as_array().expect("an array");
    assert_eq!(rows.len(), 3);
    for row in rows {
        assert_eq!(row["class"], "Running");
        let t_peak = row["peak_t"].as_i64().expect("a peak");
        assert!((1..=8).contains(&t_peak), "lagdiff's t runs 1 … T − lag: {row}");
    }
    // Strongest first.
    let magnitude = |r: &serde_json::Value| r["peak_value"].as_f64().expect("a value").abs();
    assert!(magnitude(&rows[0]) >= magnitude(&rows[2]));

    let png = t.path().join("x.png");
    let said = t
        .dfr()
        .args(["plot", &run.to_string(), "--class", "Running", "--top", "3", "--out"])
        .arg(&png)
        .ok();
    assert!(said.contains("3 lines of lagdiff"), "labelled with the miner: {said}");
    let bytes = std::fs::read(&png).expect("the figure");
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    let svg = t.path().join("x.svg");
    t.dfr()
        .args(["plot", &run.to_string(), "--class", "Running", "--top", "3", "--out"])
        .arg(&svg)
        .ok();
    let text = std::fs::read_to_string(&svg).expect("the SVG");
    assert!(text.contains("covariance in lagdiff"), "the axis names the miner");
    assert!(!text.contains("dFr"), "nothing says dFr");
}

#[test]
fn a_parameter_the_miner_does_not_declare_is_an_error() {
    // The build's own copy (an installed one would warn that it shadows it, before the error).
    let (t, _) = setup();
    let err = t.dfr().args(["mine", "bm", "--miner", "lagdiff", "--epsilon", "0.1"]).fails();
    assert!(err.contains("plugin 'lagdiff' has no parameter 'epsilon'"), "{err}");
    let runs = t.dfr().args(["runs", "--json"]).json();
    assert_eq!(runs.as_array().map(Vec::len), Some(0), "nothing recorded");
    // A plugin that is not a miner is refused for mining.
    let err = t.dfr().args(["mine", "bm", "--miner", "mlp"]).fails();
    assert!(err.contains("not trends"), "{err}");
}

#[test]
fn a_file_of_stages_joins_the_study_and_classifiers_key_the_results() {
    let (t, dir) = setup();
    let lag = t.path().join("lag.toml");
    std::fs::write(
        &lag,
        "[[stage]]\nplugin = \"normalise\"\nmode = \"train\"\n\n[[stage]]\nplugin = \"lagdiff\"\nlag = 2\n",
    )
    .expect("write the stages");
    let features = format!("raw,lag={}", lag.display());
    let study = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["experiment", "bm", "--features", &features, "--reps", "2", "--epochs", "20"])
        .arg("--json")
        .json();
    let results = study["results"].as_object().expect("results");
    assert_eq!(results.keys().collect::<Vec<_>>(), ["lag", "raw"], "{study}");
    for (name, r) in results {
        let accuracy = r["accuracy_mean"].as_f64().expect("accuracy");
        assert!((0.0..=1.0).contains(&accuracy), "{name}: {r}");
        assert_eq!(r["repetitions"].as_array().map(Vec::len), Some(2), "{name}");
    }
    // lag's inputs: 15 pairs × 8 values; raw's: 6 sensors × 10 points.
    assert_eq!(results["lag"]["inputs"], 120.0, "{study}");
    assert_eq!(results["raw"]["inputs"], 60.0, "{study}");
    assert_eq!(study["t_tests"][0]["a"], "raw");

    let keyed = t
        .dfr()
        .args(["experiment", "bm", "--features", "raw", "--classifier", "mlp", "--reps", "2"])
        .args(["--epochs", "20", "--json"])
        .json();
    let keys: Vec<&String> = keyed["results"].as_object().expect("results").keys().collect();
    assert_eq!(keys, ["raw/mlp"], "{keyed}");

    // A stage file that names a dataset is refused, naming the file and line.
    let bad = t.path().join("bad.toml");
    std::fs::write(&bad, "dataset = \"bm\"\n[[stage]]\nplugin = \"normalise\"\n").expect("write");
    let err = t
        .dfr()
        .args(["experiment", "bm", "--features"])
        .arg(format!("bad={}", bad.display()))
        .fails();
    assert!(err.contains("bad.toml:1") && err.contains("[[stage]] tables only"), "{err}");
}
