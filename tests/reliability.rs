//! Crash safety and concurrency (DESIGN.md 5): `dfr` killed with SIGKILL between the steps of an
//! import and of a run leaves no half dataset or trend file visible and a sound catalog, the
//! interrupted run is marked failed, and the same command then succeeds; several `dfr`
//! processes on one workspace at once all succeed; `dfr doctor` reports what is wrong.

use std::path::Path;
use std::time::Duration;

use serde_json::Value;

use crate::util::{TestDir, plugin_build_dir, test_dataset};

/// The catalog's `PRAGMA integrity_check`, through `dfr sql`.
fn integrity(t: &TestDir) -> Value {
    t.dfr().args(["sql", "PRAGMA integrity_check", "--json"]).json()
}

fn assert_sound(t: &TestDir, what: &str) {
    let check = integrity(t);
    assert_eq!(check[0]["integrity_check"], "ok", "{what}: {check}");
}

/// The names of the workspace's datasets.
fn dataset_names(t: &TestDir) -> Vec<String> {
    let list = t.dfr().args(["datasets", "--json"]).json();
    list.as_array()
        .map(|a| a.iter().filter_map(|d| d["name"].as_str().map(String::from)).collect())
        .unwrap_or_default()
}

/// Files of `dir` that are not hidden (a reader's view: temporaries are dot-files).
fn visible_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.starts_with('.'))
                .collect()
        })
        .unwrap_or_default()
}

/// A process killed by SIGKILL.
fn killed(out: &std::process::Output) -> bool {
    use std::os::unix::process::ExitStatusExt;
    out.status.signal() == Some(9)
}

#[test]
fn an_import_killed_at_any_step_leaves_no_half_dataset_and_can_be_redone() {
    let t = TestDir::new();
    let data = test_dataset("BasicMotions.csv");
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    for point in ["import:written", "import:renamed"] {
        let out = t.dfr().args(["import"]).arg(&data).env("DFR_FAULT", point).output();
        assert!(killed(&out), "{point}: the fault point kills the process: {:?}", out.status);
        let hidden: Vec<String> = std::fs::read_dir(t.workspace().join("datasets"))
            .expect("datasets/")
            .filter_map(Result::ok)
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(".dfr-") && n.ends_with(".tmp"))
            .collect();
        if point == "import:written" {
            // The dataset's temporary file, and the copy of the input the import reads.
            assert_eq!(hidden.len(), 2, "killed while its temporary files existed: {hidden:?}");
            assert!(hidden.iter().any(|n| n.contains("-spool-")), "{hidden:?}");
        }
        assert_eq!(dataset_names(&t), ["mira"], "{point}: no half dataset is listed");
        assert_sound(&t, point);
        // The next process removed the dead writer's temporary file.
        for name in &hidden {
            assert!(!t.workspace().join("datasets").join(name).exists(), "{name} is removed");
        }
        // What is visible in datasets/ is named by the catalog, except a file renamed into
        // place just before the kill, whose commit never happened: doctor reports it.
        let named = t.dfr().args(["sql", "SELECT file FROM datasets", "--json"]).json();
        let named: Vec<String> = named
            .as_array()
            .map(|a| a.iter().filter_map(|n| n["file"].as_str().map(String::from)).collect())
            .unwrap_or_default();
        let orphans: Vec<String> = visible_files(&t.workspace().join("datasets"))
            .into_iter()
            .filter(|f| !named.iter().any(|n| n.ends_with(f.as_str())))
            .collect();
        let report = t.dfr().args(["doctor", "--json"]).output();
        let report: Value = serde_json::from_slice(&report.stdout).expect("doctor prints JSON");
        assert_eq!(report["integrity"][0], "ok");
        let kinds: Vec<&str> = report["problems"]
            .as_array()
            .map(|p| p.iter().filter_map(|x| x["kind"].as_str()).collect())
            .unwrap_or_default();
        if point == "import:written" {
            assert!(orphans.is_empty(), "{point}: {orphans:?}");
            assert!(kinds.is_empty(), "{point}: {report}");
        } else {
            assert_eq!(orphans.len(), 1, "{point}: {orphans:?}");
            assert_eq!(kinds, ["orphan_file"], "{point}: doctor names it: {report}");
        }
        // The same command then succeeds, and leaves the workspace healthy.
        let again = t.dfr().args(["import"]).arg(&data).ok();
        assert!(again.contains("imported dataset 'BasicMotions': 80 objects"), "{again}");
        let report = t.dfr().args(["doctor", "--json"]).json();
        assert_eq!(report["healthy"], true, "{point}: after the re-import: {report}");
        std::fs::remove_dir_all(t.workspace()).expect("reset");
        t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    }
}

#[test]
fn an_import_killed_at_random_moments_never_shows_half_a_dataset() {
    let t = TestDir::new();
    let csv = t.path().join("mira.csv");
    t.dfr().args(["simulate", "mira", "--reps", "20", "--out"]).arg(&csv).ok();
    t.dfr().args(["simulate", "mira", "--reps", "2", "--name", "small"]).ok();
    for delay_ms in [5u64, 30, 80, 160, 300] {
        let mut child = t.dfr().args(["import"]).arg(&csv).spawn();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill();
        let _ = child.wait();
        let names = dataset_names(&t);
        assert_sound(&t, &format!("killed after {delay_ms} ms"));
        if names.contains(&"mira".to_string()) {
            // Killed after its commit: then it is whole.
            let list = t.dfr().args(["datasets", "--json"]).json();
            let mira =
                list.as_array().and_then(|a| a.iter().find(|d| d["name"] == "mira")).cloned();
            assert_eq!(mira.map(|m| m["objects"].clone()), Some(280.into()), "{delay_ms} ms");
        }
        let out = t.dfr().args(["import"]).arg(&csv).ok();
        assert!(out.contains("'mira'"), "{out}");
        let report = t.dfr().args(["doctor", "--json"]).output();
        let report: Value = serde_json::from_slice(&report.stdout).expect("doctor prints JSON");
        let kinds: Vec<&str> = report["problems"]
            .as_array()
            .map(|p| p.iter().filter_map(|x| x["kind"].as_str()).collect())
            .unwrap_or_default();
        assert!(
            kinds.iter().all(|k| *k == "orphan_file"),
            "only a renamed-but-uncommitted file may be left: {report}"
        );
        // Start each round from the small dataset only.
        std::fs::remove_dir_all(t.workspace()).expect("reset");
        t.dfr().args(["simulate", "mira", "--reps", "2", "--name", "small"]).ok();
    }
}

#[test]
fn a_run_killed_mid_way_is_marked_failed_and_the_same_command_succeeds() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    for (point, id) in [("mine:started", 1), ("run:finishing", 3)] {
        // --force: the same command mines again rather than reusing the earlier run.
        let out = t
            .dfr()
            .args(["mine", "BasicMotions", "--json", "--force"])
            .env("DFR_FAULT", point)
            .output();
        assert!(killed(&out), "{point}: {:?}", out.status);
        assert_sound(&t, point);
        // The next process to open the workspace sees that the run's process has ended and
        // marks it failed; its trends are not visible.
        let err = t.dfr().args(["trends", &id.to_string()]).fails();
        assert!(err.contains(&format!("run {id} is a mine run with status failed")), "{err}");
        assert!(err.contains("interrupted: process"), "{point}: {err}");
        let report = t.dfr().args(["doctor", "--json"]).json();
        assert_eq!(report["healthy"], true, "{point}: {report}");
        // Mining again succeeds.
        let done = t.dfr().args(["mine", "BasicMotions", "--json", "--force"]).json();
        let status = t
            .dfr()
            .args(["sql", &format!("SELECT status, error FROM runs WHERE id = {id}"), "--json"])
            .json();
        assert_eq!(status[0]["status"], "failed", "{point}: {status}");
        assert!(status[0]["error"].as_str().is_some_and(|e| e.contains("interrupted")));
        let rows = t.dfr().args(["trends", &done["run"].to_string(), "--json"]).json();
        assert!(rows.as_array().is_some_and(|r| !r.is_empty()), "the new run's trends are there");
        let report = t.dfr().args(["doctor", "--json"]).json();
        assert_eq!(report["healthy"], true, "{point}: {report}");
        // Run ids stay in step: the killed run's id is not reused.
        assert_eq!(done["run"].as_i64(), Some(id + 1));
    }
}

#[test]
fn several_processes_import_and_mine_one_workspace_at_once() {
    plugin_build_dir();
    let t = TestDir::new();
    let csv = t.path().join("mira.csv");
    t.dfr().args(["simulate", "mira", "--reps", "3", "--out"]).arg(&csv).ok();
    for processes in [2usize, 8] {
        // A fresh workspace each time: the first writers also race to create the catalog.
        let _ = std::fs::remove_dir_all(t.workspace());
        let children: Vec<_> = (0..processes)
            .map(|i| {
                let name = format!("m{i}");
                t.dfr().args(["import"]).arg(&csv).args(["--name", &name]).spawn()
            })
            .collect();
        for (i, child) in children.into_iter().enumerate() {
            let out = child.wait_with_output().expect("wait");
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success(), "{processes} importers: #{i} failed: {stderr}");
        }
        let mut names = dataset_names(&t);
        names.sort();
        let mut expected: Vec<String> = (0..processes).map(|i| format!("m{i}")).collect();
        expected.sort();
        assert_eq!(names, expected, "{processes} importers");
        // Then as many mining runs at once (with one more import beside them).
        let mut children: Vec<_> = (0..processes)
            .map(|i| t.dfr().args(["mine", &format!("m{i}"), "--json"]).spawn())
            .collect();
        children.push(t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).spawn());
        let mut runs = Vec::new();
        for (i, child) in children.into_iter().enumerate() {
            let out = child.wait_with_output().expect("wait");
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success(), "{processes} miners: #{i} failed: {stderr}");
            if i < processes {
                let report: Value = serde_json::from_slice(&out.stdout).expect("JSON");
                runs.push(report["run"].as_i64().expect("run id"));
            }
        }
        runs.sort();
        runs.dedup();
        assert_eq!(runs.len(), processes, "every run has its own id");
        let report = t.dfr().args(["doctor", "--json"]).json();
        assert_eq!(report["healthy"], true, "{processes} processes: {report}");
        assert_eq!(report["runs_checked"], processes);
    }
}

#[test]
fn doctor_reports_a_changed_or_missing_dataset_file() {
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    t.dfr().args(["doctor"]).ok();
    let files = t.dfr().args(["sql", "SELECT file FROM datasets", "--json"]).json();
    let file = t.workspace().join(files[0]["file"].as_str().expect("file"));
    let mut bytes = std::fs::read(&file).expect("read");
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&file, &bytes).expect("write");
    std::fs::write(t.workspace().join("datasets/stray.parquet"), b"x").expect("write");
    let err = t.dfr().args(["doctor"]).fails();
    assert!(err.contains("problem(s) found"), "{err}");
    let report = t.dfr().args(["doctor", "--json"]).output();
    let report: Value = serde_json::from_slice(&report.stdout).expect("JSON");
    let kinds: Vec<&str> = report["problems"]
        .as_array()
        .map(|p| p.iter().filter_map(|x| x["kind"].as_str()).collect())
        .unwrap_or_default();
    assert!(kinds.contains(&"file_mismatch"), "{report}");
    assert!(kinds.contains(&"orphan_file"), "{report}");
    std::fs::remove_file(&file).expect("remove");
    let report = t.dfr().args(["doctor", "--json"]).output();
    let report: Value = serde_json::from_slice(&report.stdout).expect("JSON");
    assert!(
        report["problems"]
            .as_array()
            .is_some_and(|p| p.iter().any(|x| x["kind"] == "missing_file"))
    );
}

#[cfg(unix)]
#[test]
fn a_plugin_in_a_folder_everyone_may_write_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    plugin_build_dir();
    let t = TestDir::new();
    let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "shared");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).expect("chmod");
    let out = t.dfr().arg("--plugin-dir").arg(&dir).args(["plugins", "--json"]).output();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("writable by every user"), "{stderr}");
    let list: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert!(
        list.as_array().is_some_and(|a| a.iter().all(|p| p["found_in"] != "flag")),
        "nothing is loaded from it: {list}"
    );
}

#[test]
fn dataset_names_cannot_leave_the_workspace() {
    let t = TestDir::new();
    let good = t.write("good.csv", "object_id,label,t,v\n1,x,0,1\n2,y,0,2\n");
    t.dfr().args(["import", "--name", "ok"]).arg(&good).ok();
    let before = t.snapshot();
    for name in ["../escape", "/tmp/absolute", "a/b", "..", ".hidden", "x\\y"] {
        let err = t.dfr().args(["import", "--name", name]).arg(&good).fails();
        assert!(err.contains("dataset name"), "{name}: {err}");
        let err = t.dfr().args(["simulate", "mira", "--reps", "2", "--name", name]).fails();
        assert!(err.contains("dataset name"), "{name}: {err}");
    }
    crate::util::assert_unchanged(&before, &t.snapshot(), "refused names");
    assert!(!t.path().join("escape").exists() && !std::path::Path::new("/tmp/absolute").exists());
}
