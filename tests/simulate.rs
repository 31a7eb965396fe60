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
