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
    assert!(out.contains("the paper's Table I"), "{out}");
    assert!(out.contains("│ dFr results       240      166      81.4"), "{out}");
    // The Table I analogue: one row per feature set, raw with the paper's 120 inputs / 60 hidden.
    let raw = out.lines().find(|l| l.contains("│ raw ")).expect("a raw row");
    assert!(raw.contains(" 120 ") && raw.contains(" 60 "), "{raw}");
    assert!(out.lines().any(|l| l.contains("│ summary ")), "{out}");
    let dir = t.path().join("dfr-demo");
    for file in ["lift.svg", "put.svg", "lift-objects.svg", "report/report.md"] {
        assert!(dir.join(file).is_file(), "{file} written");
    }
    let lift = std::fs::read_to_string(dir.join("lift.svg")).expect("svg");
    assert!(lift.contains("t="), "peaks are labelled");
    // A second demo replaces its own folder, and reuses the imported dataset.
    let again = t.dfr().args(["demo", "--reps", "1", "--epochs", "2", "--features", "raw"]).ok();
    assert!(again.contains("already"), "the second import is a no-op:\n{again}");
}
