//! `dfr demo`: the whole study on the embedded simulator, from an empty folder.

use crate::util::{TestDir, plugin_build_dir};

#[test]
fn demo_runs_the_whole_study_and_prints_the_table_beside_the_papers() {
    plugin_build_dir();
    let t = TestDir::new();
    // A short study (the default is 10 repetitions of 500 epochs); every step still runs.
    let out = t
        .dfr()
        .args(["demo", "--reps", "1", "--epochs", "5", "--features", "raw,dfr,summary"])
        .ok();
    for step in ["1/5", "2/5", "3/5", "4/5", "5/5"] {
        assert!(out.contains(step), "step {step} missing:\n{out}");
    }
    assert!(out.contains("imported dataset 'mira': 280 objects, 12 sensors, 14 classes"), "{out}");
    assert!(out.contains("$ dfr trends 1 --peak-at 6 --class lift"), "{out}");
    // The mission's question has answers: lift's (lift_m, gripper) trend peaks at t = 6 (the
    // paper's Fig. 3), printed with its support.
    let query = out.split("$ dfr trends 1 --peak-at 6 --class lift").nth(1).expect("the query");
    let row = query
        .lines()
        .take_while(|l| !l.starts_with('$'))
        .find(|l| l.contains(" lift_m ") && l.contains(" gripper "))
        .unwrap_or_else(|| panic!("no (lift_m, gripper) row at t = 6:\n{query}"));
    let cells: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(cells[4], "6", "{row}");
    let support: f64 = cells[6].parse().expect("a support");
    assert!(support > 0.0 && support <= 1.0, "{row}");
    assert!(out.contains("the paper's Table I"), "{out}");
    assert!(out.contains("│ dFr results       240      166      81.4"), "{out}");
    // The Table I analogue: one row per feature set, raw with the paper's 120 inputs / 60 hidden.
    let raw = out.lines().find(|l| l.contains("│ raw ")).expect("a raw row");
    assert!(raw.contains(" 120 ") && raw.contains(" 60 "), "{raw}");
    assert!(out.lines().any(|l| l.contains("│ summary ")), "{out}");
    let dir = t.path().join("dfr-demo");
    for file in ["lift.png", "put.png", "lift-objects.png", "report/report.md"] {
        assert!(dir.join(file).is_file(), "{file} written");
    }
    let lift = std::fs::read(dir.join("lift.png")).expect("png");
    assert!(lift.starts_with(b"\x89PNG"), "lift.png is a PNG");
    assert!(out.contains("what to try next"), "{out}");
    // A second demo replaces its own folder, and reuses the imported dataset.
    let again = t.dfr().args(["demo", "--reps", "1", "--epochs", "2", "--features", "raw"]).ok();
    assert!(again.contains("already"), "the second import is a no-op:\n{again}");
}
