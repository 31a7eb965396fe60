//! `dfr train` and `dfr predict`: a whole pipeline of plugins (normalise → dfr → filter →
//! pivot → mlp) fitted on a stratified split, saved, and used to classify new recordings.

use crate::util::{TestDir, plugin_build_dir, test_dataset};

#[test]
fn a_dfr_pipeline_on_basic_motions_beats_chance_and_is_reproducible() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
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

/// Every feature set of the study.
const SETS: [&str; 6] = ["raw", "pca", "dfr", "dfr+raw", "summary", "summary+raw"];

#[test]
fn experiment_reports_every_feature_set_with_every_key_of_the_contract_reproducibly() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let run = || {
        t.dfr()
            .args(["experiment", "BasicMotions", "--reps", "3", "--epochs", "40", "--json"])
            .json()
    };
    let report = run();
    assert_eq!(report["dataset"], "BasicMotions");
    assert_eq!(report["reps"], 3);
    for set in SETS {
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
        assert_eq!(r["repetitions"].as_array().map(Vec::len), Some(3));
        let classes = r["class_accuracy"].as_object().expect("per-class accuracy");
        assert_eq!(classes.len(), 4, "{set}: one entry per class");
    }
    let results = &report["results"];
    // The paper's ratios: raw has 6 sensors × 10 points = 60 inputs and half as many hidden.
    assert_eq!(results["raw"]["inputs"], 60.0);
    assert_eq!(results["raw"]["hidden"], 30.0);
    // Summaries: 15 pairs × (mean, max |dFr|, sd, peak t) = 60 inputs, 0.7 × 60 hidden.
    assert_eq!(results["summary"]["inputs"], 60.0);
    assert_eq!(results["summary"]["hidden"], 42.0);
    assert_eq!(results["summary+raw"]["inputs"], 120.0);
    // dfr+raw is each repetition's selected dFr features beside the 60 readings.
    let layers = |set: &str, i: usize| -> Vec<u64> {
        results[set]["repetitions"]
            .as_array()
            .expect("reps")
            .iter()
            .map(|r| r["layers"][i].as_u64().expect("size"))
            .collect()
    };
    let dfr: Vec<u64> = layers("dfr", 0).iter().map(|n| n + 60).collect();
    assert_eq!(layers("dfr+raw", 0), dfr);

    // The corrected resampled t-test, recomputed here from the repetitions' accuracies:
    // 20 test and 60 training objects per split.
    let accuracy = |set: &str| -> Vec<f64> {
        results[set]["repetitions"]
            .as_array()
            .expect("reps")
            .iter()
            .map(|r| r["accuracy"].as_f64().expect("accuracy"))
            .collect()
    };
    let tests = report["t_tests"].as_array().expect("t-tests");
    assert_eq!(tests.len(), 15, "every two of six feature sets");
    let raw_dfr = tests.iter().find(|x| x["a"] == "raw" && x["b"] == "dfr").expect("raw vs dfr");
    let d: Vec<f64> = accuracy("raw").iter().zip(accuracy("dfr")).map(|(a, b)| a - b).collect();
    let mean = d.iter().sum::<f64>() / 3.0;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 2.0;
    assert!((raw_dfr["mean_difference"].as_f64().expect("diff") - mean).abs() < 1e-12);
    if var > 0.0 {
        let t_stat = mean / ((1.0 / 3.0 + 20.0 / 60.0) * var).sqrt();
        assert!((raw_dfr["t"].as_f64().expect("t") - t_stat).abs() < 1e-9, "{raw_dfr}");
    }
    let p = raw_dfr["p"].as_f64().expect("p");
    assert!((0.0..=1.0).contains(&p));

    let again = run();
    for set in SETS {
        for key in ["accuracy_mean", "mse_mean", "boundary_0.2_mean"] {
            assert_eq!(
                again["results"][set][key], report["results"][set][key],
                "{set}.{key}: the same seeds give the same numbers"
            );
        }
    }
}

#[test]
fn experiment_report_holds_tables_predictions_and_plots() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let dir = t.path().join("study");
    let out = t
        .dfr()
        .args(["experiment", "BasicMotions", "--reps", "2", "--epochs", "20"])
        .args(["--features", "raw,dfr+raw", "--report"])
        .arg(&dir)
        .ok();
    assert!(out.contains("accuracy per class"), "{out}");
    assert!(out.contains("corrected resampled t-test"), "{out}");
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let json: serde_json::Value = serde_json::from_str(&read("results.json")).expect("json");
    assert_eq!(json["dataset"], "BasicMotions");
    let csv = read("summary.csv");
    assert_eq!(csv.lines().count(), 3, "a header and one row per feature set:\n{csv}");
    assert!(csv.lines().nth(1).is_some_and(|l| l.starts_with("BasicMotions,raw,60.0,30.0,2,")));
    assert!(read("report.md").contains("| raw | 60 | 30 |"));
    // tsml-eval's layout: three header lines, then one line per test object.
    let seed1 = read("predictions/BasicMotions/dfr+raw/testResample1.csv");
    let lines: Vec<&str> = seed1.lines().collect();
    assert!(lines[0].starts_with("BasicMotions,MLP-dfr+raw,TEST,1,MILLISECONDS"), "{}", lines[0]);
    let params: serde_json::Value = serde_json::from_str(lines[1]).expect("parameters are JSON");
    let classes = params["classes"].as_array().expect("classes").len();
    assert_eq!(classes, 4);
    assert_eq!(lines.len(), 3 + 20, "20 test objects");
    let accuracy: f64 = lines[2].split(',').next().and_then(|a| a.parse().ok()).expect("accuracy");
    let rows = &lines[3..];
    let correct = rows
        .iter()
        .filter(|l| {
            let f: Vec<&str> = l.split(',').collect();
            f[0] == f[1]
        })
        .count();
    assert!((accuracy - correct as f64 / 20.0).abs() < 1e-12, "line 3 is the rows' accuracy");
    for row in rows {
        let fields: Vec<&str> = row.split(',').collect();
        // true, predicted, '', the probabilities, then '', prediction time, '', the object's id
        // (tsml-eval's classifier results format; tests/study_protocols.rs checks it whole).
        assert_eq!(fields.len(), 3 + classes + 4, "{row}");
        let scores: Vec<f64> =
            fields[3..3 + classes].iter().map(|x| x.parse().expect("score")).collect();
        assert!(scores.iter().all(|s| (0.0..=1.0).contains(s)));
    }
    for plot in ["plots/accuracy-BasicMotions.svg", "plots/confusion-BasicMotions-raw.svg"] {
        assert!(read(plot).starts_with("<svg"), "{plot} is an SVG");
    }
    // A second study into the same folder is refused before any work.
    let err =
        t.dfr().args(["experiment", "BasicMotions", "--reps", "1", "--report"]).arg(&dir).fails();
    assert!(err.contains("not empty"), "{err}");
}

#[test]
fn a_hidden_sweep_picks_by_an_inner_validation_split() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let report = t
        .dfr()
        .args(["experiment", "BasicMotions", "--reps", "2", "--epochs", "20", "--features", "raw"])
        .args(["--hidden", "2", "--hidden", "0.5i", "--json"])
        .json();
    for rep in report["results"]["raw"]["repetitions"].as_array().expect("reps") {
        let sweep = rep["sweep"].as_array().expect("sweep");
        assert_eq!(sweep.len(), 2, "{rep}");
        let best = sweep
            .iter()
            .max_by(|a, b| {
                let v = |x: &serde_json::Value| x["validation_accuracy"].as_f64().unwrap_or(0.0);
                v(a).total_cmp(&v(b))
            })
            .expect("a candidate");
        let scores: Vec<f64> =
            sweep.iter().map(|c| c["validation_accuracy"].as_f64().unwrap_or(0.0)).collect();
        if scores[0] != scores[1] {
            assert_eq!(rep["hidden_spec"], best["hidden"], "the better candidate is kept: {rep}");
        }
        let hidden = rep["layers"][1].as_u64().expect("hidden");
        assert!(hidden == 2 || hidden == 30, "{rep}");
    }
}

#[test]
fn several_datasets_are_ranked_with_friedman_and_nemenyi() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    t.dfr().args(["simulate", "mira", "--reps", "4"]).ok();
    let report = t
        .dfr()
        .args(["experiment", "BasicMotions", "mira", "--reps", "2", "--epochs", "10"])
        .args(["--features", "raw,pca,summary", "--json"])
        .json();
    assert_eq!(report["studies"].as_array().map(Vec::len), Some(2));
    let f = &report["friedman"];
    let ranks: Vec<f64> = f["average_ranks"]
        .as_array()
        .expect("ranks")
        .iter()
        .map(|r| r.as_f64().expect("rank"))
        .collect();
    assert_eq!(ranks.len(), 3);
    assert!((ranks.iter().sum::<f64>() - 6.0).abs() < 1e-9, "ranks of 3 sum to 6 per dataset");
    // Nemenyi at α = 0.05 with k = 3 methods on N = 2 datasets: 2.343 · √(3·4 / 12).
    assert!((f["critical_difference"].as_f64().expect("cd") - 2.343).abs() < 1e-9);
}

#[test]
fn a_joined_feature_set_saves_and_restores_as_a_model() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let model = t.path().join("joined.json");
    let report = t
        .dfr()
        .args(["train", "BasicMotions", "--features", "summary+raw", "--epochs", "50", "--json"])
        .arg("--model")
        .arg(&model)
        .json();
    let out = t
        .dfr()
        .args(["predict"])
        .arg(&model)
        .arg(test_dataset("BasicMotions.csv"))
        .args(["--json"])
        .json();
    let rows = out.as_array().expect("rows");
    assert_eq!(rows.len(), 80);
    let correct = rows.iter().filter(|r| r["label"] == r["predicted"]).count();
    assert!(correct >= 40, "the restored model classifies well above chance: {correct}/80");
    assert!(report["test"]["accuracy"].is_number());
}

/// `dfr train --set early_stopping=true`: the MLP holds out a stratified tenth of the training
/// part, stops 10 epochs after its best validation accuracy and keeps that epoch's network — the
/// saved state records it — and the same seed gives the same model.
#[test]
fn early_stopping_keeps_the_best_epoch_and_records_it_in_the_model() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let train = |m: &std::path::Path| {
        t.dfr()
            .args(["train", "BasicMotions", "--features", "summary", "--epochs", "400"])
            .args(["--set", "early_stopping=true", "--json", "--model"])
            .arg(m)
            .json()
    };
    let model = t.path().join("es.json");
    let report = train(&model);
    assert!(report["test"]["accuracy"].as_f64().is_some_and(|a| a > 0.25), "{report}");
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&model).expect("model")).expect("json");
    let mlp = saved["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .find(|s| s["plugin"] == "mlp")
        .expect("the mlp step");
    let hex = mlp["state"].as_str().expect("hex state");
    let bytes: Vec<u8> = (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).expect("hex"))
        .collect();
    let state: serde_json::Value = serde_json::from_slice(&bytes).expect("the MLP's state");
    let training = &state["training"];
    assert_eq!(training["early_stopping"], true, "{training}");
    assert_eq!(training["validation_fraction"], 0.1);
    let best = training["best_epoch"].as_u64().expect("best epoch");
    let run = training["epochs_run"].as_u64().expect("epochs run");
    assert!(run < 400, "stopped early: {training}");
    assert_eq!(run, best + 10, "10 epochs without improvement after the best: {training}");
    assert!(training["validation_accuracy"].as_f64().is_some_and(|a| (0.0..=1.0).contains(&a)));
    let again = train(&t.path().join("es2.json"));
    assert_eq!(again["test"], report["test"], "the same seed gives the same model");
}
