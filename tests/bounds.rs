//! Sizes are bounded, nothing aborts (issue #14): every size a user or a file gives — T, epochs,
//! hidden units, a model's T — is checked against what the data can need before anything is
//! allocated, and a diverging MLP or a θ that keeps no pair is an error that says so. Each
//! refused command exits 1 with a clear message (never SIGABRT, never a panic), answers at once,
//! and leaves the workspace byte-identical.
//!
//! The commands run with their address space limited ([`MEMORY_LIMIT`]), so that a regression
//! — an allocation sized by the unchecked value — fails fast here (an abort, a signal) instead
//! of swapping the machine.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::Path;
use std::time::{Duration, Instant};

use crate::util::{TestCommand, TestDir, assert_unchanged, test_dataset};

/// The address space a refused command may use: far above what dfr needs for these datasets
/// (its plugins, two malloc arenas, a few threads), far below the gigabytes an unchecked size
/// asks for.
const MEMORY_LIMIT: u64 = 2 << 30;

/// How long a refusal may take: the checks come before any work (a debug build, a busy machine).
const AT_ONCE: Duration = Duration::from_secs(20);

/// Runs `cmd` under [`MEMORY_LIMIT`]; it must fail with exit code 1 — not a signal (SIGABRT is
/// what a failed allocation ends in), not a panic — within [`AT_ONCE`], with an error naming
/// each of `expect`. Returns stderr.
fn refused(cmd: TestCommand, expect: &[&str]) -> String {
    let mut cmd = cmd.into_command();
    // SAFETY: between fork and exec only setrlimit runs, which is async-signal-safe, and
    // nothing is allocated.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: MEMORY_LIMIT, rlim_max: MEMORY_LIMIT };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let description = format!("{cmd:?}");
    let started = Instant::now();
    let out = cmd.output().expect("run dfr");
    let seconds = started.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.signal(), None, "{description} was killed by a signal:\n{stderr}");
    assert_eq!(out.status.code(), Some(1), "{description}: exit code, stderr:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{description} panicked:\n{stderr}");
    assert!(stderr.starts_with("error: "), "{description}: stderr:\n{stderr}");
    for e in expect {
        assert!(stderr.contains(e), "{description}: the error does not say '{e}':\n{stderr}");
    }
    assert!(seconds < AT_ONCE, "{description} took {seconds:?} to refuse");
    stderr
}

/// A workspace with BasicMotions (80 objects of 100 readings, 6 sensors) and a small mira.
fn workspace() -> TestDir {
    let t = TestDir::new();
    t.dfr().arg("import").arg(test_dataset("BasicMotions.csv")).ok();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    t
}

#[test]
fn sizes_beyond_what_the_data_can_need_are_refused_at_once_and_change_nothing() {
    let t = workspace();
    let before = t.snapshot();
    let mine = |args: &[&str]| t.dfr().args(["mine", "BasicMotions"]).args(args);
    for dry in [&[][..], &["--dry-run"][..]] {
        refused(
            mine(&["--timepoints", "10000000000"]).args(dry),
            &["--timepoints", "timepoints is 10000000000, above the limit of 1000000"],
        );
        // Within the limit but beyond the data: BasicMotions' objects have 100 readings.
        refused(
            mine(&["--timepoints", "101"]).args(dry),
            &["timepoints is 101", "longest object of dataset 'BasicMotions' has 100 readings"],
        );
    }
    // Used to grow to 6 GB resampling every object to 1e8 points for the counts.
    refused(mine(&["--timepoints", "100000000", "--dry-run"]), &["above the limit of 1000000"]);
    let train = |args: &[&str]| {
        t.dfr()
            .args(["train", "BasicMotions", "--features", "raw", "--model"])
            .arg(t.path().join("m.json"))
            .args(args)
    };
    refused(train(&["--epochs", "10000000000"]), &["'epochs' is 10000000000", "maximum 1000000"]);
    refused(
        train(&["--hidden", "1000000000"]),
        &["'hidden'", "1000000000 units", "limit of 100000000 weights"],
    );
    refused(train(&["--hidden", "20000,20000"]), &["'hidden'", "limit of 100000000"]);
    refused(
        train(&["--timepoints", "10000000000"]),
        &["'timepoints' is 10000000000", "maximum 1000000"],
    );
    refused(train(&["--timepoints", "101"]), &["timepoints is 101", "has 100 readings"]);
    assert!(!t.path().join("m.json").exists(), "no model is written");
    assert_unchanged(&before, &t.snapshot(), "refused commands");

    // At the bound, the dry run answers with eq. 6's counts, computed point by point.
    let report =
        t.dfr().args(["mine", "BasicMotions", "--timepoints", "100", "--dry-run", "--json"]).json();
    assert_eq!(report["objects"], 80);
    assert_eq!(report["dfr_values"], 80 * 15 * 99, "objects × pairs × (T − 1): {report}");
    assert_eq!(report["ratios"], 80 * 100 * 15, "objects × T × V(V − 1)/2: {report}");
    // And it agrees with what mining counts.
    for resample in ["pick", "interpolate", "mean"] {
        let args = ["mine", "mira", "--timepoints", "7", "--resample", resample, "--json"];
        let dry = t.dfr().args(args).arg("--dry-run").json();
        let mined = t.dfr().args(args).json();
        for key in ["objects", "ratios", "dfr_values"] {
            assert_eq!(dry[key], mined[key], "{resample} {key}: {dry} against {mined}");
        }
    }
}

/// The model file at `path` with every `"timepoints":10` (its schema's and the normaliser's)
/// replaced by `value`, written to `to`.
fn edit_timepoints(path: &Path, value: &str, to: &Path) {
    let text = std::fs::read_to_string(path).expect("read the model");
    assert!(text.contains("\"timepoints\":10"), "the model records T = 10");
    std::fs::write(to, text.replace("\"timepoints\":10", &format!("\"timepoints\":{value}")))
        .expect("write the edited model");
}

#[test]
fn a_model_whose_timepoints_is_absurd_is_refused_naming_the_file() {
    let t = workspace();
    let model = t.path().join("model.json");
    t.dfr()
        .args(["train", "BasicMotions", "--features", "raw", "--epochs", "5", "--model"])
        .arg(&model)
        .ok();
    let data = test_dataset("BasicMotions.csv");
    let before = t.snapshot();
    let edited = t.path().join("edited.json");
    edit_timepoints(&model, "1000000000000", &edited);
    refused(
        t.dfr().arg("predict").arg(&edited).arg(&data),
        &["edited.json", "timepoints 1000000000000"],
    );
    // Only the normaliser's parameter edited: refused by its range when the model is restored.
    let mut saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).expect("read")).expect("JSON");
    for step in saved["steps"].as_array_mut().expect("steps") {
        if step["plugin"] == "normalise" {
            step["params"]["timepoints"] = serde_json::json!(1_000_000_000_000u64);
        }
    }
    let stage = t.write("stage.json", saved.to_string());
    refused(
        t.dfr().arg("predict").arg(&stage).arg(&data),
        &["stage.json", "'timepoints' is 1000000000000", "maximum 1000000"],
    );
    assert_unchanged(&before, &t.snapshot(), "refused predictions");
    // The model as saved still predicts.
    t.dfr().arg("predict").arg(&model).arg(&data).ok();
}

#[test]
fn a_diverging_mlp_and_a_theta_keeping_no_pair_say_so() {
    let t = workspace();
    let before = t.snapshot();
    let model = t.path().join("m.json");
    let train =
        |args: &[&str]| t.dfr().args(["train", "BasicMotions", "--model"]).arg(&model).args(args);
    // η = 1e308 used to save weights near 1e304, "trained".
    for features in ["raw", "dfr"] {
        refused(
            train(&["--features", features, "--learning-rate", "1e308"]),
            &["learning_rate", "diverged at epoch 1", "learning rate 1e308"],
        );
    }
    // θ = 1e9 used to end in the MLP's "no rows have split = train".
    let e = refused(train(&["--theta", "1e9"]), &["θ = 1e9 keeps no pair", "largest max |dFr|"]);
    assert!(!e.contains("split = train"), "{e}");
    assert!(!model.exists(), "no model is written");
    assert_unchanged(&before, &t.snapshot(), "refused training");
}
