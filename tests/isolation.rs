//! Isolated plugins: `dfr run --isolate` (or `isolate = true` on a stage) runs each plugin in a
//! child process exchanging Arrow IPC with dfr; a plugin that crashes the process then gives an
//! error naming it, where in-process it takes dfr down.

use std::os::unix::process::ExitStatusExt;

use crate::util::{TestDir, plugin_build_dir};

/// A pipeline over the simulated robot ending in the crashing test plugin.
fn crash_pipeline(how: &str, isolate_line: &str) -> String {
    format!(
        "dataset = \"mira\"\n\n[[stage]]\nplugin = \"normalise\"\n\n[[stage]]\nplugin = \
         \"crasher\"\nhow = \"{how}\"\n{isolate_line}\n"
    )
}

#[test]
fn a_crashing_plugin_kills_dfr_in_process_but_is_an_error_naming_it_when_isolated() {
    plugin_build_dir();
    let t = TestDir::new();
    let plugins = t.install_plugin("dfr_testplugin_crashes", "crasher", "third-party");
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    let pipeline = t.write("crash.toml", crash_pipeline("segfault", ""));

    // In-process, nothing can catch a bad memory access: the process dies of SIGSEGV.
    let out = t.dfr().arg("--plugin-dir").arg(&plugins).arg("run").arg(&pipeline).output();
    assert_eq!(out.status.signal(), Some(11), "in-process: {:?}", out.status);

    // Isolated, dfr reports it and exits 1; the run is recorded as failed.
    let err = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&plugins)
        .arg("run")
        .arg(&pipeline)
        .arg("--isolate")
        .fails();
    assert!(err.contains("plugin 'crasher'"), "{err}");
    assert!(err.contains("SIGSEGV"), "{err}");
    assert!(err.contains(&plugins.display().to_string()), "names the file: {err}");

    // `isolate = true` on the stage alone does the same, here for an abort.
    let aborting = t.write("abort.toml", crash_pipeline("abort", "isolate = true"));
    let err = t.dfr().arg("--plugin-dir").arg(&plugins).arg("run").arg(&aborting).fails();
    assert!(err.contains("plugin 'crasher'") && err.contains("SIGABRT"), "{err}");

    let runs =
        t.dfr().args(["sql", "SELECT id, status, error FROM runs ORDER BY id", "--json"]).json();
    let runs = runs.as_array().expect("runs");
    assert_eq!(runs.len(), 3, "{runs:?}");
    assert_eq!(runs[0]["status"], "failed", "the killed run is marked failed by the next process");
    assert!(runs[0]["error"].as_str().is_some_and(|e| e.contains("interrupted")));
    for run in &runs[1..] {
        assert_eq!(run["status"], "failed");
        assert!(run["error"].as_str().is_some_and(|e| e.contains("crasher")), "{run}");
    }
}

#[test]
fn isolated_stages_give_the_same_output_as_in_process_ones() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    // A fitted stage (normalise, fitted on the train split) and the miner.
    let pipeline = t.write(
        "mine.toml",
        "dataset = \"mira\"\n[split]\ntest_share = 0.25\nseed = 3\n\n[[stage]]\nplugin = \
         \"normalise\"\nmode = \"train\"\n\n[[stage]]\nplugin = \"dfr\"\n",
    );
    let (inside, outside) = (t.path().join("in.csv"), t.path().join("out.csv"));
    t.dfr().args(["run"]).arg(&pipeline).arg("--out").arg(&inside).ok();
    t.dfr().args(["run"]).arg(&pipeline).args(["--isolate", "--out"]).arg(&outside).ok();
    let a = std::fs::read_to_string(&inside).expect("in-process output");
    let b = std::fs::read_to_string(&outside).expect("isolated output");
    assert!(a.lines().count() > 1000, "a real output");
    assert_eq!(a, b, "isolation changes how a stage runs, not what it computes");
}
