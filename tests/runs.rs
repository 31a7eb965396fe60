//! `dfr runs` lists what was run; `dfr trends` and `dfr plot` check a query against the run
//! (an unknown class, sensor, pair or t is an error listing what the run has) and take the run
//! of a mining pipeline (`dfr run examples/mine-mira.toml`) as they take a `dfr mine` run.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::{TestDir, plugin_build_dir};

/// The repository's mining pipeline: normalise (T = 10, pick, whole) → dfr (ε = 0.01), the
/// defaults of `dfr mine`, on the dataset `mira`.
fn mine_pipeline() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/mine-mira.toml")
}

/// A workspace with `dfr simulate mira --reps 4` (its dataset is `mira`, as the example's).
fn mira() -> TestDir {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "4"]).ok();
    t
}

fn array(value: Value) -> Vec<Value> {
    match value {
        Value::Array(rows) => rows,
        other => panic!("not a JSON array: {other}"),
    }
}

/// The names under `key` of `dfr show mira --json` (`class_counts` → `label`, `sensor_list` →
/// `name`).
fn names_of(t: &TestDir, key: &str, field: &str) -> Vec<String> {
    let detail = t.dfr().args(["show", "mira", "--json"]).json();
    let list = detail[key].as_array().cloned().unwrap_or_default();
    let names: Vec<String> =
        list.iter().filter_map(|c| c[field].as_str().map(str::to_string)).collect();
    assert!(names.len() > 2, "{key}: {detail}");
    names
}

#[test]
fn runs_lists_every_run_with_its_kind_dataset_plugins_and_status() {
    plugin_build_dir();
    let t = TestDir::new();
    // No workspace: an empty list, and none is created.
    assert_eq!(array(t.dfr().args(["runs", "--json"]).json()), Vec::<Value>::new());
    assert!(!t.workspace().exists(), "a read-only command creates no workspace");
    t.dfr().args(["simulate", "mira", "--reps", "4"]).ok();
    assert!(array(t.dfr().args(["runs", "--json"]).json()).is_empty());

    let mined = t.dfr().args(["mine", "mira", "--timepoints", "8", "--json"]).json();
    let piped = t.dfr().arg("run").arg(mine_pipeline()).arg("--json").json();
    let late = t.write(
        "late.toml",
        "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\nmode = \"whole\"\n[[stage]]\nplugin = \"dfr\"\npairs = [\"lift_m,nose\"]\n",
    );
    t.dfr().arg("run").arg(&late).fails();

    let runs = array(t.dfr().args(["runs", "--json"]).json());
    assert_eq!(runs.len(), 3, "{runs:?}");
    let ids: Vec<Option<i64>> = runs.iter().map(|r| r["id"].as_i64()).collect();
    assert_eq!(ids, [mined["run"].as_i64(), piped["run"].as_i64(), Some(3)]);
    for (r, (kind, status, output)) in runs.iter().zip([
        ("mine", "done", Value::from("trends")),
        ("pipeline", "done", Value::from("trends")),
        ("pipeline", "failed", Value::Null),
    ]) {
        assert_eq!(r["kind"], kind, "{r}");
        assert_eq!(r["dataset"], "mira", "{r}");
        assert_eq!(r["status"], status, "{r}");
        assert_eq!(r["output"], output, "{r}");
        let plugins: Vec<&str> = r["plugins"]
            .as_array()
            .map(|p| p.iter().filter_map(|p| p["name"].as_str()).collect())
            .unwrap_or_default();
        assert_eq!(plugins, ["normalise", "dfr"], "{r}");
        assert!(r["plugins"][0]["version"].as_str().is_some_and(|v| !v.is_empty()), "{r}");
        assert!(r["created"].as_str().is_some_and(|c| c.starts_with("20")), "{r}");
        let seconds = r["duration_seconds"].as_f64().unwrap_or(-1.0);
        assert!((0.0..600.0).contains(&seconds), "{r}");
    }
    // The parameters each stage ran with: the mine's T = 8, the example's T = 10.
    assert_eq!(runs[0]["parameters"][0]["params"]["timepoints"], 8, "{}", runs[0]);
    assert_eq!(runs[1]["parameters"][0]["params"]["timepoints"], 10, "{}", runs[1]);
    assert_eq!(runs[1]["parameters"][1]["params"]["epsilon"], 0.01, "{}", runs[1]);
    assert!(runs[2]["error"].as_str().is_some_and(|e| e.contains("nose")), "{}", runs[2]);

    let text = t.dfr().args(["runs"]).ok();
    for expected in ["mine", "pipeline", "failed", "normalise", "timepoints=8", "epsilon=0.01"] {
        assert!(text.contains(expected), "{expected} in:\n{text}");
    }
}

#[test]
fn trends_and_plot_refuse_what_the_run_does_not_have_listing_what_it_has() {
    let t = mira();
    let run = t.dfr().args(["mine", "mira", "--json"]).json()["run"].to_string();
    let classes = names_of(&t, "class_counts", "label");
    let sensors = names_of(&t, "sensor_list", "name");

    let err = t.dfr().args(["trends", &run, "--class", "nosuch"]).fails();
    assert!(err.contains("no class 'nosuch'"), "{err}");
    for class in &classes {
        assert!(err.contains(class.as_str()), "the classes, {class} too: {err}");
    }
    let err = t.dfr().args(["trends", &run, "--pair", "lift_m,nosuch"]).fails();
    assert!(err.contains("no sensor 'nosuch'"), "{err}");
    for sensor in &sensors {
        assert!(err.contains(sensor.as_str()), "the sensors, {sensor} too: {err}");
    }
    let err = t.dfr().args(["trends", &run, "--pair", "lift_m,lift_m"]).fails();
    assert!(err.contains("no pair lift_m,lift_m"), "{err}");
    // T = 10: dFr at t = 1 … 9.
    for t_asked in ["60", "0", "10"] {
        let err = t.dfr().args(["trends", &run, "--peak-at", t_asked]).fails();
        assert!(err.contains(&format!("no peak at t = {t_asked}")), "{err}");
        assert!(err.contains("t = 1…9"), "the valid range: {err}");
    }
    let err = t.dfr().args(["trends", &run, "--level", "object", "--class", "nosuch"]).fails();
    assert!(err.contains("no class 'nosuch'"), "object level too: {err}");
    assert!(t.dfr().args(["trends", &run, "--peak-at", "9"]).output().status.success());

    // A valid question without an answer: a (class, pair) has one peak, so not at another t.
    let rows = array(t.dfr().args(["trends", &run, "--json"]).json());
    assert_eq!(rows.len(), classes.len() * 66, "every class × the 66 pairs of 12 sensors");
    let row = &rows[0];
    let text = |key: &str| row[key].as_str().unwrap_or_default().to_string();
    let (class, pair) = (text("class"), format!("{},{}", text("a"), text("b")));
    let other = if row["peak_t"] == 1 { "2" } else { "1" };
    let asked = ["trends", &run, "--class", &class, "--pair", &pair, "--peak-at", other];
    assert_eq!(t.dfr().args(asked).ok().trim(), "no trends match");
    assert!(array(t.dfr().args(asked).arg("--json").json()).is_empty());

    // A pair of two sensors the run has, which it did not mine.
    let some = t
        .dfr()
        .args(["mine", "mira", "--pair", "lift_m,gripper", "--pair", "sonar_m,grip_mm", "--json"])
        .json();
    let some = some["run"].to_string();
    let err = t.dfr().args(["trends", &some, "--pair", "lift_m,sonar_m"]).fails();
    assert!(err.contains("no pair lift_m,sonar_m (pairs: "), "{err}");
    assert!(err.contains("gripper") && err.contains("grip_mm"), "the pairs it has: {err}");
    let err = t.dfr().args(["trends", &some, "--pair", "lift_m,ir_beam"]).fails();
    assert!(err.contains("no sensor 'ir_beam'"), "{err}");
    assert_eq!(array(t.dfr().args(["trends", &some, "--json"]).json()).len(), 2 * classes.len());

    // `dfr plot` checks the same, before drawing anything.
    let svg = t.path().join("x.svg");
    let plot = |args: &[&str]| t.dfr().arg("plot").arg(&run).args(args).arg("--out").arg(&svg);
    let err = plot(&["--pair", "lift_m,nosuch"]).fails();
    assert!(err.contains("no sensor 'nosuch'") && err.contains("gripper"), "{err}");
    let err = plot(&["--pair", "lift_m,gripper", "--class", "nosuch"]).fails();
    assert!(err.contains("no class 'nosuch'") && err.contains("lift"), "{err}");
    let err = plot(&["--class", "nosuch", "--top", "3"]).fails();
    assert!(err.contains("no class 'nosuch'"), "{err}");
    assert!(!svg.exists(), "nothing drawn");
}

#[test]
fn a_mining_pipeline_run_is_queried_and_plotted_like_dfr_mine() {
    let t = mira();
    let mined = t.dfr().args(["mine", "mira", "--json"]).json()["run"].to_string();
    let report = t.dfr().arg("run").arg(mine_pipeline()).arg("--json").json();
    assert_eq!(report["outputs"]["kind"], "trends", "{report}");
    let piped = report["run"].to_string();
    assert_ne!(mined, piped);

    let trends = |run: &str, args: &[&str]| {
        array(t.dfr().args(["trends", run]).args(args).arg("--json").json())
    };
    // The same parameters give the same class-level rows (values, peaks, support, objects).
    let of_mine = trends(&mined, &[]);
    assert!(of_mine.len() > 66, "{}", of_mine.len());
    assert_eq!(trends(&piped, &[]), of_mine);
    for query in
        [&["--peak-at", "6"][..], &["--class", "lift", "--top", "5"], &["--pair", "gripper,lift_m"]]
    {
        let rows = trends(&piped, query);
        assert!(!rows.is_empty(), "{query:?}");
        assert_eq!(rows, trends(&mined, query), "{query:?}");
    }
    let object = ["--level", "object", "--peak-at", "6"];
    let rows = trends(&piped, &object);
    assert!(!rows.is_empty());
    assert_eq!(rows, trends(&mined, &object), "object level");
    // Its checks too.
    let err = t.dfr().args(["trends", &piped, "--class", "nosuch"]).fails();
    assert!(err.contains("no class 'nosuch'") && err.contains("lift"), "{err}");

    // A run stored without its summaries gets them built (once) on the first query.
    let summaries = t.workspace().join("runs").join(&piped).join("summaries.parquet");
    assert!(summaries.is_file(), "dfr run stores the summaries");
    std::fs::remove_file(&summaries).expect("remove the summaries");
    assert_eq!(trends(&piped, &object), rows, "rebuilt");
    assert!(summaries.is_file());

    let svg = t.path().join("put.svg");
    let out = t
        .dfr()
        .args(["plot", &piped, "--pair", "lift_m,gripper", "--class", "put", "--out"])
        .arg(&svg)
        .ok();
    assert!(out.contains("wrote"), "{out}");
    let text = std::fs::read_to_string(&svg).expect("svg");
    assert!(text.contains("<svg") && text.contains("put mean"), "the class mean is drawn");
    let doctor = t.dfr().args(["doctor", "--json"]).json();
    assert_eq!(doctor["healthy"], true, "{doctor}");

    // A pipeline whose output is not trends has none to query.
    let features = t.write(
        "features.toml",
        "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\nmode = \"whole\"\n\
         [[stage]]\nplugin = \"dfr\"\n[[stage]]\nplugin = \"summary\"\n",
    );
    let report = t.dfr().arg("run").arg(&features).arg("--json").json();
    assert_eq!(report["outputs"]["kind"], "features", "{report}");
    let err = t.dfr().args(["trends", &report["run"].to_string()]).fails();
    assert!(err.contains("whose output is a features table"), "{err}");
    assert!(
        !t.workspace()
            .join("runs")
            .join(report["run"].to_string())
            .join("summaries.parquet")
            .exists()
    );
}
