//! `dfr train` and `dfr predict`: a whole pipeline of plugins (normalise → dfr → filter →
//! pivot → mlp) fitted on a stratified split, saved, and used to classify new recordings.

use crate::util::{TestDir, plugin_build_dir, shared_dataset};

#[test]
fn a_dfr_pipeline_on_basic_motions_beats_chance_and_is_reproducible() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(shared_dataset("BasicMotions.csv")).ok();
    let model = t.path().join("bm.json");
    let train = |m: &std::path::Path| {
        t.dfr()
            .args(["train", "BasicMotions", "--features", "dfr", "--json", "--model"])
            .arg(m)
            .json()
    };
    let report = train(&model);
    let test = &report["test"];
    assert_eq!(test["objects"], 20, "25 % of each class of 20 is held out: {report}");
    let accuracy = test["accuracy"].as_f64().expect("accuracy");
    assert!(accuracy >= 0.45, "4 classes: chance is 25 %, got {accuracy}");
    for key in ["boundary_01", "boundary_02", "mse"] {
        assert!(test[key].is_number(), "{key} in {report}");
    }
    let again = train(&t.path().join("bm2.json"));
    assert_eq!(again["test"], report["test"], "the same seed gives the same model and scores");
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&model).expect("model")).expect("json");
    let plugins: Vec<&str> = saved["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .map(|s| s["plugin"].as_str().or(s["pivot"].as_str()).unwrap_or(""))
        .collect();
    assert_eq!(plugins, ["normalise", "dfr", "filter", "trends", "mlp"]);
}

#[test]
fn a_saved_model_classifies_new_recordings() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "6"]).ok();
    let model = t.path().join("mira.json");
    let report = t
        .dfr()
        .args(["train", "mira", "--features", "raw", "--epochs", "300", "--json", "--model"])
        .arg(&model)
        .json();
    assert!(report["test"]["accuracy"].as_f64().is_some_and(|a| a > 1.0 / 14.0), "{report}");

    // New recordings: another seed of the simulator, as a CSV file.
    let fresh = t.path().join("new.csv");
    t.dfr().args(["simulate", "mira", "--reps", "1", "--seed", "7", "--out"]).arg(&fresh).ok();
    let predictions = t.dfr().args(["predict"]).arg(&model).arg(&fresh).arg("--json").json();
    let rows = predictions.as_array().expect("array");
    assert_eq!(rows.len(), 14, "one prediction per recording");
    let classes = report["classes"].as_array().expect("classes");
    for row in rows {
        assert!(classes.contains(&row["predicted"]), "{row}");
        let scores = row["scores"].as_object().expect("scores");
        assert_eq!(scores.len(), 14);
        assert!(scores.values().all(|s| s.as_f64().is_some_and(|x| (0.0..=1.0).contains(&x))));
    }
    let correct = rows.iter().filter(|r| r["predicted"] == r["label"]).count();
    assert!(correct >= 2, "well above one in fourteen by chance: {correct}");
}

#[test]
fn bad_models_and_files_are_refused() {
    plugin_build_dir();
    let t = TestDir::new();
    let junk = t.write("junk.json", "{\"format\": \"something else\"}");
    let data = t.write("d.csv", "object_id,label,t,v\n1,x,0,1\n");
    let err = t.dfr().args(["predict"]).arg(&junk).arg(&data).fails();
    assert!(err.contains("junk.json"), "{err}");
    let err = t.dfr().args(["predict"]).arg(t.path().join("missing.json")).arg(&data).fails();
    assert!(err.contains("missing.json"), "{err}");
    let one_class = t.write("one.csv", "object_id,label,t,v\n1,x,0,1\n2,x,0,2\n3,x,0,3\n");
    t.dfr().args(["import"]).arg(&one_class).ok();
    let err = t.dfr().args(["train", "one", "--model"]).arg(t.path().join("m.json")).fails();
    assert!(err.contains("single class ('x')"), "{err}");
    assert!(!t.path().join("m.json").exists());
}

#[test]
fn experiment_reports_every_key_of_the_contract_reproducibly() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(shared_dataset("BasicMotions.csv")).ok();
    let run = || {
        t.dfr()
            .args(["experiment", "BasicMotions", "--reps", "2", "--epochs", "60", "--json"])
            .json()
    };
    let report = run();
    assert_eq!(report["dataset"], "BasicMotions");
    assert_eq!(report["reps"], 2);
    for set in ["raw", "pca", "dfr"] {
        let r = &report["results"][set];
        for key in [
            "accuracy_mean",
            "accuracy_std",
            "boundary_0.1_mean",
            "boundary_0.2_mean",
            "mse_mean",
            "inputs",
            "hidden",
            "seconds",
        ] {
            assert!(r[key].is_number(), "{set}.{key} in {r}");
        }
        assert_eq!(r["repetitions"].as_array().map(Vec::len), Some(2));
    }
    // The paper's ratios: raw has 6 sensors × 10 points = 60 inputs and half as many hidden.
    assert_eq!(report["results"]["raw"]["inputs"], 60.0);
    assert_eq!(report["results"]["raw"]["hidden"], 30.0);
    let again = run();
    for set in ["raw", "pca", "dfr"] {
        assert_eq!(
            again["results"][set]["accuracy_mean"], report["results"][set]["accuracy_mean"],
            "{set}: the same seeds give the same numbers"
        );
        assert_eq!(again["results"][set]["mse_mean"], report["results"][set]["mse_mean"]);
    }
}
