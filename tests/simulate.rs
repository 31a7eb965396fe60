//! The embedded MIRA simulator, through the CLI.

use crate::util::{TestDir, dataset};

#[test]
fn simulate_mira_gives_the_papers_shape() {
    let t = TestDir::new();
    let out = t.dfr().args(["simulate", "mira"]).ok();
    assert!(out.contains("imported dataset 'mira': 280 objects"), "{out}");
    let list = t.dfr().args(["datasets", "--json"]).json();
    let d = dataset(&list, "mira");
    assert_eq!(d["objects"], 280);
    assert_eq!(d["sensors"], 12);
    assert_eq!(d["classes"], 14);
    let (min, max) = (d["min_length"].as_i64().unwrap_or(0), d["max_length"].as_i64().unwrap_or(0));
    assert!(min >= 10 && min < max, "lengths vary: {min}..{max}");

    let show = t.dfr().args(["show", "mira", "--json"]).json();
    let kinds: Vec<&str> = show["sensor_list"]
        .as_array()
        .expect("sensors")
        .iter()
        .filter_map(|s| s["kind"].as_str())
        .collect();
    assert!(kinds.contains(&"continuous") && kinds.contains(&"discrete"), "{kinds:?}");
    for class in show["class_counts"].as_array().expect("classes") {
        assert_eq!(class["objects"], 20, "{class}");
    }
}

#[test]
fn simulation_is_seeded_and_round_trips_through_csv() {
    let t = TestDir::new();
    let a = t.path().join("a.csv");
    let b = t.path().join("b.csv");
    let c = t.path().join("c.csv");
    t.dfr().args(["simulate", "mira", "--reps", "3", "--out"]).arg(&a).ok();
    t.dfr().args(["simulate", "mira", "--reps", "3", "--out"]).arg(&b).ok();
    t.dfr().args(["simulate", "mira", "--reps", "3", "--seed", "1", "--out"]).arg(&c).ok();
    let (a_bytes, b_bytes, c_bytes) = (
        std::fs::read(&a).expect("read"),
        std::fs::read(&b).expect("read"),
        std::fs::read(&c).expect("read"),
    );
    assert_eq!(a_bytes, b_bytes, "the same seed gives the same recordings");
    assert_ne!(a_bytes, c_bytes, "another seed gives other recordings");
    assert!(!t.workspace().exists(), "--out writes no workspace");

    t.dfr().args(["simulate", "mira", "--reps", "3", "--name", "direct"]).ok();
    let direct = t.dfr().args(["show", "direct", "--json"]).json();
    // A CSV has no metadata: the discrete sensors' state order is declared on import.
    let declarations: Vec<String> = direct["sensor_list"]
        .as_array()
        .expect("sensors")
        .iter()
        .filter(|s| s["kind"] == "discrete")
        .map(|s| {
            let states: Vec<&str> =
                s["states"].as_array().expect("states").iter().filter_map(|x| x.as_str()).collect();
            format!("--discrete={}:{}", s["name"].as_str().unwrap_or(""), states.join(","))
        })
        .collect();
    assert!(declarations.len() >= 2, "{declarations:?}");
    t.dfr().args(["import", "--name", "viacsv"]).args(&declarations).arg(&a).ok();
    let via = t.dfr().args(["show", "viacsv", "--json"]).json();
    assert_eq!(direct["objects"], 42);
    assert_eq!(direct["content_hash"], via["content_hash"], "CSV export loses nothing");
}

#[test]
fn a_streamed_session_is_seeded_with_its_truth_and_goes_to_stdout_alike() {
    let t = TestDir::new();
    let play = |seed: &str, out: &str, truth: &str| {
        t.dfr()
            .args(["simulate", "mira", "--stream", "--actions", "20", "--seed", seed])
            .arg("--out")
            .arg(if out == "-" { "-".into() } else { t.path().join(out) })
            .arg("--truth")
            .arg(t.path().join(truth))
            .ok()
    };
    let said = play("3", "a.csv", "ta.csv");
    assert!(said.contains("played 20 actions"), "{said}");
    play("3", "b.csv", "tb.csv");
    play("4", "c.csv", "tc.csv");
    let read = |name: &str| std::fs::read_to_string(t.path().join(name)).expect("written");
    assert_eq!(read("a.csv"), read("b.csv"), "the same seed plays the same session");
    assert_eq!(read("ta.csv"), read("tb.csv"));
    assert_ne!(read("a.csv"), read("c.csv"), "another seed another");
    let stdout = play("3", "-", "td.csv");
    assert_eq!(stdout, read("a.csv"), "--out - streams the same readings");
    assert_eq!(read("td.csv"), read("ta.csv"));
    assert!(!t.workspace().exists(), "a session writes no workspace");

    let session = read("a.csv");
    let mut lines = session.lines();
    let header = lines.next().expect("a header");
    assert!(header.starts_with("t,wheel_left_mps,") && header.ends_with(",touch"), "{header}");
    let times: Vec<f64> =
        lines.map(|l| l.split(',').next().and_then(|t| t.parse().ok()).expect("a time")).collect();
    assert!(times.windows(2).all(|w| ((w[1] - w[0]) - 0.1).abs() < 1e-9), "10 Hz, no break");
    let truth = read("ta.csv");
    let rows: Vec<Vec<&str>> = truth.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 20);
    let last = times.last().copied().unwrap_or(0.0);
    for r in &rows {
        let (s, e): (f64, f64) = (r[0].parse().expect("start"), r[1].parse().expect("end"));
        assert!(s < e && e <= last + 1e-9, "{r:?}");
        let len = (e - s) * 10.0 + 1.0;
        assert!((12.0..=95.0).contains(&len), "{r:?}: an action's length in readings");
    }

    // An existing file is kept unless --force; nothing else is written.
    let before = read("ta.csv");
    let e = t
        .dfr()
        .args(["simulate", "mira", "--stream", "--seed", "9", "--out"])
        .arg(t.path().join("new.csv"))
        .arg("--truth")
        .arg(t.path().join("ta.csv"))
        .fails();
    assert!(e.contains("ta.csv"), "{e}");
    assert_eq!(read("ta.csv"), before);
    assert!(!t.path().join("new.csv").exists());
    let out = t.dfr().args(["simulate", "mira", "--stream", "--reps", "3"]).output();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "a usage error: {e}");
    assert!(e.contains("--reps"), "{e}");
}
