//! The comparison plugins of issue #16 on real data: MiniRocket (a panel → features transform)
//! and 1-NN DTW (a classifier reading the pivoted panel) pass the conformance suite, are listed
//! by `dfr plugins`, and classify BasicMotions (80 objects, 6 channels, 100 readings) in `dfr
//! run` pipelines on a stratified split, as aeon's MiniRocket and DTW-1NN do on the same data.

use serde_json::Value;

use crate::util::{TestDir, built_library, plugin_build_dir, test_dataset};

/// A workspace with BasicMotions imported.
fn basic_motions() -> TestDir {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().arg("import").arg(test_dataset("BasicMotions.csv")).ok();
    t
}

/// `dfr run` on a pipeline over BasicMotions with these stages; the JSON report and the
/// predictions file's rows (header first).
fn run(t: &TestDir, name: &str, stages: &str) -> (Value, Vec<Vec<String>>) {
    let pipeline = t.write(
        &format!("{name}.toml"),
        format!("dataset = \"BasicMotions\"\nseed = 0\n\n[split]\ntest_share = 0.25\n\n{stages}"),
    );
    let out = t.path().join(format!("{name}.csv"));
    let report = t.dfr().arg("run").arg(&pipeline).arg("--out").arg(&out).arg("--json").json();
    let text = std::fs::read_to_string(&out).expect("the predictions file");
    let rows = text.lines().map(|l| l.split(',').map(str::to_string).collect()).collect();
    (report, rows)
}

/// The share of test rows whose prediction is the label.
fn test_accuracy(rows: &[Vec<String>]) -> (f64, usize) {
    let test: Vec<&Vec<String>> = rows[1..].iter().filter(|r| r[2] == "test").collect();
    let correct = test.iter().filter(|r| r[1] == r[3]).count();
    (correct as f64 / test.len() as f64, test.len())
}

#[test]
fn both_plugins_pass_the_conformance_suite_and_are_listed() {
    let t = TestDir::new();
    for lib in ["dfr_plugin_minirocket", "dfr_plugin_knn_dtw"] {
        let out = t.dfr().args(["plugins", "check"]).arg(built_library(lib)).ok();
        assert!(out.contains("10 passed, 0 failed"), "{lib}:\n{out}");
    }
    let list = t.dfr().args(["plugins", "--json"]).json();
    let find = |name: &str| {
        list.as_array()
            .and_then(|a| a.iter().find(|p| p["name"] == name))
            .unwrap_or_else(|| panic!("{name} listed in {list}"))
            .clone()
    };
    let mr = find("minirocket");
    assert_eq!((mr["kind"].as_str(), mr["input"].as_str()), (Some("transform"), Some("panel")));
    assert_eq!((mr["output"].as_str(), mr["fitted"].as_bool()), (Some("features"), Some(true)));
    let dtw = find("knn-dtw");
    assert_eq!(dtw["kind"], "classifier");
    assert_eq!(
        (dtw["input"].as_str(), dtw["output"].as_str()),
        (Some("features"), Some("predictions"))
    );
}

#[test]
fn minirocket_then_an_mlp_classifies_basic_motions() {
    let t = basic_motions();
    // The paper's 10 000 features (9 996: a multiple of 84) on the raw readings, then a small
    // MLP trained with Adam. aeon's MiniRocket + ridge scores 1.00 on such splits; this
    // pipeline scored 1.00 on this split when written; 0.9 leaves room for another platform's
    // floating point without letting a broken transform (chance is 0.25) through.
    let (report, rows) = run(
        &t,
        "minirocket",
        r#"[[stage]]
plugin = "minirocket"

[[stage]]
plugin = "mlp"
hidden = "16"
activation = "relu"
optimizer = "adam"
learning_rate = 0.0005
epochs = 200
batch_size = 4
"#,
    );
    let names: Vec<&str> = report["stages"]
        .as_array()
        .expect("stages")
        .iter()
        .filter_map(|s| s["name"].as_str())
        .collect();
    assert_eq!(names, ["minirocket", "mlp"]);
    assert_eq!(report["stages"][0]["params"]["seed"], 0, "the pipeline's seed reaches minirocket");
    assert_eq!(report["stages"][0]["params"]["num_features"], 10_000);
    assert_eq!(report["outputs"]["test_objects"], 20, "5 of each class's 20");
    let (accuracy, tested) = test_accuracy(&rows);
    assert_eq!(tested, 20);
    assert!(accuracy >= 0.9, "MiniRocket → MLP test accuracy {accuracy}");
    assert_eq!(report["metrics"]["accuracy"].as_f64(), Some(accuracy), "recorded as written");
}

#[test]
fn minirocket_features_are_proportions_named_by_kernel_and_dilation() {
    let t = basic_motions();
    let pipeline = t.write(
        "features.toml",
        "dataset = \"BasicMotions\"\n\n[[stage]]\nplugin = \"minirocket\"\nnum_features = 840\n",
    );
    let out = t.path().join("features.csv");
    t.dfr().arg("run").arg(&pipeline).arg("--out").arg(&out).ok();
    let text = std::fs::read_to_string(&out).expect("the features file");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    assert_eq!(header[..3], ["object_id", "label", "split"]);
    assert_eq!(header.len(), 3 + 840, "84 kernels × 10 features");
    // L = 100: dilations 1 … 12 (⌊(100 − 1) / 8⌋ = 12); kernel 0 at dilation 1 first.
    assert_eq!(header[3], "k0|d1|0");
    assert!(
        header.iter().any(|h| h.contains("|d12|")) && !header.iter().any(|h| h.contains("|d13|"))
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').skip(3).map(|v| v.parse().expect("a number")).collect())
        .collect();
    assert_eq!(rows.len(), 80);
    for row in &rows {
        // A PPV is a count of positions over 100 (padded) or 100 − 8d (unpadded).
        assert!(row.iter().all(|v| (0.0..=1.0).contains(v)));
    }
    let mean = rows.iter().flatten().sum::<f64>() / (80.0 * 840.0);
    // Biases are quantiles spread evenly over (0, 1) of the training convolutions: on average
    // about half of a series' convolution lies above them.
    assert!((0.35..0.65).contains(&mean), "mean PPV {mean}");
}

#[test]
fn dtw_after_the_normaliser_classifies_basic_motions_with_hard_scores() {
    let t = basic_motions();
    let (report, rows) = run(
        &t,
        "dtw",
        r#"[[stage]]
plugin = "normalise"
timepoints = 100

[[stage]]
plugin = "knn-dtw"
"#,
    );
    // aeon's DTW-1NN reaches 0.97 on average over 10 such splits; this split gave 0.95.
    let (accuracy, tested) = test_accuracy(&rows);
    assert_eq!(tested, 20);
    assert!(accuracy >= 0.85, "DTW-1NN test accuracy {accuracy}");
    let header = &rows[0];
    assert_eq!(header[..4], ["object_id", "label", "split", "predicted"]);
    assert_eq!(header[4..], ["Badminton", "Running", "Standing", "Walking"]);
    for row in &rows[1..] {
        let scores: Vec<f64> = row[4..].iter().map(|v| v.parse().expect("a score")).collect();
        assert_eq!(scores.iter().filter(|&&s| s == 1.0).count(), 1, "{row:?}");
        assert_eq!(scores.iter().filter(|&&s| s == 0.0).count(), 3, "{row:?}");
        let class = scores.iter().position(|&s| s == 1.0).expect("a 1");
        assert_eq!(header[4 + class], row[3], "the 1 is the predicted class");
    }
    // Hard scores: the boundary constraint holds exactly for the right predictions.
    let metrics = &report["metrics"];
    assert_eq!(metrics["boundary_0.1"], metrics["accuracy"]);
    assert_eq!(metrics["boundary_0.2"], metrics["accuracy"]);
}
