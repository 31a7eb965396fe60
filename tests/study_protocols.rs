//! `dfr experiment --cv K` (stratified k-fold) and the report's prediction files in tsml-eval's
//! classifier results format, parsed here by the format's spec (tsml-eval 0.6's
//! `load_classifier_results`; `bench/tsml_check.py` loads them with tsml-eval itself).

use std::collections::BTreeMap;

use crate::util::{TestDir, test_dataset};

fn basic_motions() -> TestDir {
    let t = TestDir::new();
    t.dfr().arg("import").arg(test_dataset("BasicMotions.csv")).ok();
    t
}

#[test]
fn cv_folds_partition_the_objects_and_are_reported_per_fold() {
    let t = basic_motions();
    let out = t
        .dfr()
        .args(["experiment", "BasicMotions", "--cv", "4", "--features", "raw,summary"])
        .args(["--epochs", "20", "--json"])
        .json();
    assert_eq!(out["protocol"]["kind"], "cv");
    assert_eq!(out["protocol"]["folds"], 4);
    assert_eq!((out["train_objects"].as_u64(), out["test_objects"].as_u64()), (Some(60), Some(20)));
    let raw = &out["results"]["raw"];
    assert!(raw.get("repetitions").is_none(), "k-fold results are per fold: {raw}");
    let folds = raw["folds"].as_array().expect("folds");
    assert_eq!(folds.len(), 4);
    let mut tested: BTreeMap<String, usize> = BTreeMap::new();
    for (i, fold) in folds.iter().enumerate() {
        assert_eq!(fold["fold"], i as u64);
        let ids = fold["test_objects"].as_array().expect("test objects");
        assert_eq!(ids.len(), 20, "80 objects, 4 classes of 20: 20 per fold");
        for id in ids {
            *tested.entry(id.as_str().expect("id").to_string()).or_default() += 1;
        }
    }
    assert_eq!(tested.len(), 80, "every object is tested");
    assert!(tested.values().all(|&n| n == 1), "each object in exactly one test fold");
    let accuracies: Vec<f64> = folds.iter().map(|f| f["accuracy"].as_f64().expect("acc")).collect();
    let mean = accuracies.iter().sum::<f64>() / 4.0;
    assert!((raw["accuracy_mean"].as_f64().expect("mean") - mean).abs() < 1e-12);
    // The paired test over folds: the corrected t-test with n_test / n_train = 1 / (K − 1)
    // and K − 1 degrees of freedom.
    let summary: Vec<f64> = out["results"]["summary"]["folds"]
        .as_array()
        .expect("summary's folds")
        .iter()
        .map(|f| f["accuracy"].as_f64().expect("acc"))
        .collect();
    let d: Vec<f64> = accuracies.iter().zip(&summary).map(|(a, b)| a - b).collect();
    let md = d.iter().sum::<f64>() / 4.0;
    let var = d.iter().map(|x| (x - md).powi(2)).sum::<f64>() / 3.0;
    let test = &out["t_tests"][0];
    assert_eq!((test["a"].as_str(), test["b"].as_str()), (Some("raw"), Some("summary")));
    assert_eq!(test["df"].as_f64(), Some(3.0));
    assert!((test["mean_difference"].as_f64().expect("d") - md).abs() < 1e-12);
    if var > 0.0 {
        let t = md / ((0.25 + 1.0 / 3.0) * var).sqrt();
        assert!((test["t"].as_f64().expect("t") - t).abs() < 1e-9, "{test} vs t = {t}");
    }

    let again = t
        .dfr()
        .args(["experiment", "BasicMotions", "--cv", "4", "--features", "raw", "--epochs", "20"])
        .arg("--json")
        .json();
    assert_eq!(again["results"]["raw"]["folds"][2]["test_objects"], folds[2]["test_objects"]);

    let err =
        t.dfr().args(["experiment", "BasicMotions", "--cv", "21", "--features", "raw"]).fails();
    assert!(err.contains("21-fold") && err.contains("20 object(s)"), "{err}");
    let err =
        t.dfr().args(["experiment", "BasicMotions", "--cv", "1", "--features", "raw"]).fails();
    assert!(err.contains("at least 2 folds"), "{err}");
}

/// One tsml-eval results file, checked line by line against the format.
fn check_tsml_file(path: &std::path::Path, dataset: &str, classes: usize) -> (f64, usize) {
    let text = std::fs::read_to_string(path).expect("read");
    let lines: Vec<&str> = text.lines().collect();
    let first: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(&first[..5], &[dataset, first[1], "TEST", first[3], "MILLISECONDS"], "{path:?}");
    assert!(first[3].parse::<u64>().is_ok(), "resample id: {}", lines[0]);
    serde_json::from_str::<serde_json::Value>(lines[1]).expect("line 2 is the parameters' JSON");
    let third: Vec<&str> = lines[2].split(',').collect();
    assert_eq!(third.len(), 9, "accuracy, 4 timings/memory, n_classes, 3 train-estimate fields");
    let accuracy: f64 = third[0].parse().expect("accuracy");
    for i in [1, 2, 3, 4, 7, 8] {
        third[i].parse::<f64>().unwrap_or_else(|_| panic!("field {i} of {}", lines[2]));
    }
    assert_eq!(third[5].parse::<usize>().ok(), Some(classes), "n_classes: {}", lines[2]);
    let cases = &lines[3..];
    let mut right = 0;
    for line in cases {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 7 + classes, "true, predicted, '', k probabilities, '', time, '', id");
        let (truth, predicted): (usize, usize) =
            (f[0].parse().expect("true index"), f[1].parse().expect("predicted index"));
        assert!(truth < classes && predicted < classes, "{line}");
        assert_eq!(f[2], "");
        let p: Vec<f64> = f[3..3 + classes].iter().map(|x| x.parse().expect("prob")).collect();
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9, "probabilities sum to 1: {line}");
        assert!(p.iter().all(|&x| (0.0..=1.0).contains(&x)), "{line}");
        let argmax = (0..classes).fold(0, |b, k| if p[k] > p[b] { k } else { b });
        assert!((p[argmax] - p[predicted]).abs() < 1e-12, "the prediction is the argmax: {line}");
        assert_eq!(f[3 + classes], "");
        f[4 + classes].parse::<f64>().expect("prediction time");
        assert!(!f[6 + classes].is_empty(), "the object's id as the description: {line}");
        right += usize::from(truth == predicted);
    }
    assert!((accuracy - right as f64 / cases.len() as f64).abs() < 1e-12, "{path:?}");
    (accuracy, cases.len())
}

#[test]
fn report_predictions_follow_the_tsml_eval_results_format() {
    let t = basic_motions();
    let report = t.path().join("report");
    let out = t
        .dfr()
        .args(["experiment", "BasicMotions", "--reps", "2", "--features", "raw,summary"])
        .args(["--epochs", "30", "--json", "--report"])
        .arg(&report)
        .json();
    let test_objects = out["test_objects"].as_u64().expect("test objects") as usize;
    for method in ["raw", "summary"] {
        for seed in 0..2 {
            let path =
                report.join(format!("predictions/BasicMotions/{method}/testResample{seed}.csv"));
            let (accuracy, cases) = check_tsml_file(&path, "BasicMotions", 4);
            assert_eq!(cases, test_objects, "one line per test object");
            let json = &out["results"][method]["repetitions"][seed];
            assert_eq!(json["accuracy"].as_f64(), Some(accuracy), "{method} seed {seed}");
        }
    }
    // k-fold: one file per fold, together one line per object.
    let report = t.path().join("report-cv");
    t.dfr()
        .args(["experiment", "BasicMotions", "--cv", "4", "--features", "raw", "--epochs", "20"])
        .arg("--report")
        .arg(&report)
        .ok();
    let cases: usize = (0..4)
        .map(|fold| {
            let path = report.join(format!("predictions/BasicMotions/raw/testResample{fold}.csv"));
            check_tsml_file(&path, "BasicMotions", 4).1
        })
        .sum();
    assert_eq!(cases, 80);
}

/// The study's JSON with the wall-clock figures (`seconds`, which differ run to run) taken out.
fn without_timings(mut v: serde_json::Value) -> serde_json::Value {
    match &mut v {
        serde_json::Value::Object(map) => {
            map.remove("seconds");
            for value in map.values_mut() {
                *value = without_timings(value.take());
            }
        }
        serde_json::Value::Array(items) => {
            for value in items.iter_mut() {
                *value = without_timings(value.take());
            }
        }
        _ => {}
    }
    v
}

/// The fits of a study run in parallel (rayon), each with its repetition's seed: the results —
/// every accuracy, confusion matrix, layer size and t-test — are the same whether one thread
/// or three run them, with early stopping on (its validation share is drawn from the seed too).
#[test]
fn a_study_gives_the_same_results_whatever_the_thread_count() {
    let t = basic_motions();
    let run = |threads: &str| {
        let out = t
            .dfr()
            .env("RAYON_NUM_THREADS", threads)
            .args(["experiment", "BasicMotions", "--reps", "3", "--features", "raw,summary,pca"])
            .args(["--epochs", "60", "--set", "early_stopping=true", "--json"])
            .json();
        without_timings(out)
    };
    let one = run("1");
    let accuracies: Vec<f64> = one["results"]["summary"]["repetitions"]
        .as_array()
        .expect("repetitions")
        .iter()
        .map(|r| r["accuracy"].as_f64().expect("accuracy"))
        .collect();
    assert_eq!(accuracies.len(), 3);
    assert!(accuracies.iter().all(|a| *a > 0.25), "above chance on 4 classes: {accuracies:?}");
    assert_eq!(run("3"), one, "three threads");
    assert_eq!(run("2"), one, "two threads");
}

/// Early stopping's parameters are checked before any fit: a share outside (0, 1) is refused
/// naming the parameter, exit 1, and nothing is written.
#[test]
fn a_bad_validation_share_is_refused_before_the_study() {
    let t = basic_motions();
    let report = t.path().join("report");
    for share in ["0", "1", "1.5"] {
        let e = t
            .dfr()
            .args(["experiment", "BasicMotions", "--reps", "2", "--features", "raw"])
            .args(["--set", "early_stopping=true", "--set"])
            .arg(format!("validation_fraction={share}"))
            .arg("--report")
            .arg(&report)
            .fails();
        assert!(e.contains("validation_fraction"), "{share}: {e}");
        assert!(!report.exists(), "nothing written for {share}");
    }
}
