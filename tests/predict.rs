//! `dfr predict` on new recordings: a file's sensors are matched to the model's by name and a
//! discrete sensor's states to the model's state order, so a CSV (whose reader sorts states) is
//! classified exactly as the same objects read from the workspace; the label column is optional;
//! a sensor or state the model cannot take is refused, never classified wrong in silence.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::{TestDir, dataset, plugin_build_dir};

/// Objects cut from the simulator's CSV: among them some whose first `gripper` reading is
/// `closed`, so that the CSV reader's state order (sorted: closed, open) is not the model's.
const CUT: [&str; 5] = ["lift-00", "pick-01", "put-02", "turn_left-00", "drop-03"];

/// A CSV as rows of fields (the simulator writes no quoted fields).
fn read_csv(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .expect("read the CSV")
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// Writes `rows` as CSV.
fn write_csv(t: &TestDir, name: &str, rows: &[Vec<String>]) -> PathBuf {
    let text: String = rows.iter().map(|r| r.join(",") + "\n").collect();
    t.write(name, text)
}

/// `rows` without column `name`.
fn drop_column(rows: &[Vec<String>], name: &str) -> Vec<Vec<String>> {
    let i = rows[0].iter().position(|c| c == name).expect("the column");
    rows.iter()
        .map(|r| r.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, f)| f.clone()).collect())
        .collect()
}

/// `rows` with column `name` moved to just after `object_id`.
fn move_to_front(rows: &[Vec<String>], name: &str) -> Vec<Vec<String>> {
    let i = rows[0].iter().position(|c| c == name).expect("the column");
    rows.iter()
        .map(|r| {
            let mut r = r.clone();
            let field = r.remove(i);
            r.insert(1, field);
            r
        })
        .collect()
}

/// The predictions of `predict --json`, keyed by object.
fn by_object(predictions: &Value) -> std::collections::BTreeMap<String, Value> {
    predictions
        .as_array()
        .expect("an array")
        .iter()
        .map(|r| (r["object_id"].as_str().expect("object_id").to_string(), r.clone()))
        .collect()
}

#[test]
fn a_csv_without_labels_and_with_sorted_states_is_classified_as_the_workspace_objects() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "6"]).ok();
    let all = t.path().join("all.csv");
    t.dfr().args(["simulate", "mira", "--reps", "6", "--out"]).arg(&all).ok();
    let model = t.path().join("m.json");
    t.dfr()
        .args(["train", "mira", "--features", "dfr", "--epochs", "60", "--json", "--model"])
        .arg(&model)
        .json();
    let saved: Value =
        serde_json::from_slice(&std::fs::read(&model).expect("model")).expect("json");
    let sensors = saved["schema"]["sensors"].as_array().expect("the model keeps its sensors");
    let gripper = sensors.iter().find(|s| s["name"] == "gripper").expect("gripper");
    assert_eq!(gripper["kind"], "discrete");
    assert_eq!(gripper["states"], serde_json::json!(["open", "closed"]), "the simulator's order");
    assert_eq!(saved["schema"]["timepoints"], 10);

    // The reference: the whole dataset as the workspace stores it (states in declared order).
    let list = t.dfr().args(["datasets", "--json"]).json();
    let stored = t.workspace().join(dataset(&list, "mira")["file"].as_str().expect("file"));
    let reference =
        by_object(&t.dfr().arg("predict").arg(&model).arg(&stored).arg("--json").json());
    assert_eq!(reference.len(), 84);
    assert!(
        reference.values().all(|r| r["label"].is_string()),
        "the workspace's objects are labelled"
    );

    // New recordings: a few objects of the simulator's CSV, no label column, gripper moved.
    let rows = read_csv(&all);
    let mut cut = vec![rows[0].clone()];
    cut.extend(rows[1..].iter().filter(|r| CUT.contains(&r[0].as_str())).cloned());
    let cut = move_to_front(&drop_column(&cut, "label"), "gripper");
    assert_eq!(cut[0][..3], ["object_id", "gripper", "split"]);
    let first_gripper: Vec<&str> = CUT
        .iter()
        .map(|id| cut.iter().find(|r| r[0] == *id).map(|r| r[1].as_str()).expect("cut"))
        .collect();
    assert!(first_gripper.contains(&"closed"), "some object starts closed: {first_gripper:?}");
    let fresh = write_csv(&t, "new.csv", &cut);
    let predicted = by_object(&t.dfr().arg("predict").arg(&model).arg(&fresh).arg("--json").json());
    assert_eq!(predicted.len(), CUT.len());
    for id in CUT {
        let (got, want) = (&predicted[id], &reference[id]);
        assert!(got["label"].is_null(), "no label column: the label is unknown: {got}");
        assert_eq!(got["predicted"], want["predicted"], "{id}: {got} vs {want}");
        assert_eq!(got["scores"], want["scores"], "{id}: the very same scores");
    }
    let correct =
        CUT.iter().filter(|id| reference[**id]["predicted"] == reference[**id]["label"]).count();
    assert!(correct >= 2, "the reference classifies well above chance: {correct} of {}", CUT.len());

    // The text table says how many were labelled: here none, so no accuracy.
    let text = t.dfr().arg("predict").arg(&model).arg(&fresh).ok();
    assert!(text.contains("lift-00") && !text.contains("accuracy"), "{text}");
    let text = t.dfr().arg("predict").arg(&model).arg(&all).ok();
    assert!(text.contains("accuracy over the 84 labelled of 84 objects"), "{text}");

    // A dataset still needs labels.
    let err = t.dfr().arg("import").arg(&fresh).fails();
    assert!(err.contains("no column 'label'"), "{err}");
}

#[test]
fn recordings_the_model_cannot_take_are_refused_naming_the_sensor() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    let all = t.path().join("all.csv");
    t.dfr().args(["simulate", "mira", "--reps", "1", "--out"]).arg(&all).ok();
    let model = t.path().join("m.json");
    t.dfr()
        .args(["train", "mira", "--features", "raw", "--epochs", "5", "--test-share", "0.5"])
        .arg("--model")
        .arg(&model)
        .ok();
    let rows = read_csv(&all);
    let predict = |file: &Path| t.dfr().arg("predict").arg(&model).arg(file).fails();

    // An unknown state, on an object's last reading.
    let g = rows[0].iter().position(|c| c == "gripper").expect("gripper");
    let mut ajar = rows.clone();
    let last = ajar.len() - 1;
    ajar[last][g] = "ajar".into();
    let object = ajar[last][0].clone();
    let err = predict(&write_csv(&t, "ajar.csv", &ajar));
    assert!(err.contains("ajar.csv") && err.contains(&format!("object '{object}'")), "{err}");
    assert!(err.contains("sensor 'gripper' holds 'ajar'") && err.contains("open, closed"), "{err}");
    let out = t.dfr().arg("predict").arg(&model).arg(t.path().join("ajar.csv")).output();
    assert!(out.stdout.is_empty(), "the whole file is checked before anything is printed");

    let err = predict(&write_csv(&t, "missing.csv", &drop_column(&rows, "sonar_m")));
    assert!(err.contains("missing.csv") && err.contains("sensor 'sonar_m' is missing"), "{err}");

    let mut extra = rows.clone();
    for (i, r) in extra.iter_mut().enumerate() {
        r.push(if i == 0 { "humidity".into() } else { "0.5".into() });
    }
    let err = predict(&write_csv(&t, "extra.csv", &extra));
    assert!(err.contains("extra.csv") && err.contains("sensor 'humidity' is not one"), "{err}");

    // A discrete sensor coded as numbers where the model has states: another kind.
    let mut numbers = rows.clone();
    for r in &mut numbers[1..] {
        r[g] = if r[g] == "open" { "0".into() } else { "1".into() };
    }
    let numbers = write_csv(&t, "numbers.csv", &numbers);
    let err = predict(&numbers);
    assert!(
        err.contains("sensor 'gripper' is continuous here") && err.contains("discrete"),
        "{err}"
    );
    // Read as states, they are still not the model's: refused by name, not taken as open/closed.
    let err =
        t.dfr().arg("predict").arg(&model).arg(&numbers).args(["--discrete", "gripper"]).fails();
    assert!(err.contains("sensor 'gripper' holds '1', which is not one of the states"), "{err}");

    // A model saved before the schema was recorded is refused, not guessed at.
    let mut saved: Value =
        serde_json::from_slice(&std::fs::read(&model).expect("model")).expect("json");
    saved.as_object_mut().expect("an object").remove("schema");
    let older = t.write("older.json", serde_json::to_vec(&saved).expect("json"));
    let err = t.dfr().arg("predict").arg(&older).arg(&all).fails();
    assert!(err.contains("older.json") && err.contains("without the schema"), "{err}");
}
