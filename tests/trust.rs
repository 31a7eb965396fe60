//! What dfr trusts (issue #14, second round): `dfr sql` only reads and creates no file, and a
//! plugin loads only from a path no other user can change; a shadowing copy, a plugin whose
//! checksum is not the model's, and a refused library are each said on stderr.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::{
    TestDir, assert_unchanged, built_library, plugin_build_dir, snapshot, test_dataset,
};

#[test]
fn sql_refuses_every_write_and_leaves_no_file_behind() {
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let ws = t.workspace();
    let before = snapshot(t.path());
    let x = t.path().join("x.db");
    let into_runs = ws.join("runs").join("2");
    let cases = [
        (format!("VACUUM INTO '{}'", x.display()), "VACUUM"),
        (format!("VACUUM INTO '{}'", into_runs.display()), "VACUUM"),
        ("VACUUM".to_string(), "VACUUM"),
        (format!("ATTACH '{}' AS y", t.path().join("y.db").display()), "ATTACH"),
        ("CREATE TABLE z (a)".to_string(), "schema"),
        ("CREATE TEMP TABLE z (a)".to_string(), "sqlite_temp_master"),
        ("INSERT INTO runs (kind) VALUES ('x')".to_string(), "INSERT into table 'runs'"),
        ("DELETE FROM datasets".to_string(), "DELETE from table 'datasets'"),
        ("UPDATE runs SET kind = 'x'".to_string(), "UPDATE of table 'runs'"),
        ("DROP TABLE runs".to_string(), "schema"),
        ("PRAGMA journal_mode=DELETE".to_string(), "PRAGMA journal_mode = DELETE"),
        ("PRAGMA user_version = 7".to_string(), "PRAGMA user_version = 7"),
        ("SELECT load_extension('libz')".to_string(), "load_extension()"),
        ("SELECT 1; DELETE FROM runs".to_string(), "DELETE"),
    ];
    for (sql, why) in &cases {
        let err = t.dfr().args(["sql", sql]).fails();
        assert!(err.contains("read-only") && err.contains(why), "{sql}: {err}");
        assert_unchanged(&before, &snapshot(t.path()), sql);
    }
    // A query that fails in SQLite itself leaves nothing behind either.
    let err = t.dfr().args(["sql", "SELECT * FROM nope"]).fails();
    assert!(err.contains("no such table: nope"), "{err}");
    assert_unchanged(&before, &snapshot(t.path()), "a failed query");
    assert!(!x.exists() && !into_runs.exists());
    // Reads still work: tables, the pragmas that report, a recursive CTE, JSON operators.
    let rows = t.dfr().args(["sql", "SELECT count(*) AS n FROM datasets", "--json"]).json();
    assert_eq!(rows[0]["n"], 1);
    let rows = t.dfr().args(["sql", "PRAGMA integrity_check", "--json"]).json();
    assert_eq!(rows[0]["integrity_check"], "ok");
    let rows = t
        .dfr()
        .args(["sql", "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c WHERE x < 5) SELECT sum(x) AS s, '{\"a\":2}' ->> 'a' AS a FROM c", "--json"])
        .json();
    assert_eq!((rows[0]["s"].as_i64(), rows[0]["a"].as_i64()), (Some(15), Some(2)));
    assert_unchanged(&before, &snapshot(t.path()), "reads");
}

/// `dfr plugins --json` with `dir` first on the search path: (the list, stderr).
fn listing(t: &TestDir, dir: &Path) -> (Value, String) {
    let out = t.dfr().arg("--plugin-dir").arg(dir).args(["plugins", "--json"]).output();
    assert!(out.status.success(), "the listing survives refused plugins");
    let list = serde_json::from_slice(&out.stdout).expect("JSON");
    (list, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Whether the listing took a plugin from under `dir`.
fn loaded_from(list: &Value, dir: &Path) -> bool {
    let dir = dir.to_string_lossy();
    list.as_array()
        .expect("array")
        .iter()
        .any(|p| p["path"].as_str().is_some_and(|s| s.starts_with(&*dir)))
}

#[cfg(unix)]
#[test]
fn a_plugin_any_other_user_could_replace_is_refused_naming_the_path() {
    use std::os::unix::fs::PermissionsExt;
    let mode = |p: &Path, m: u32| {
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(m)).expect("chmod")
    };
    let t = TestDir::new();

    // Its own folder is group-writable.
    let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "group");
    mode(&dir, 0o775);
    let (list, stderr) = listing(&t, &dir);
    assert!(!loaded_from(&list, &dir), "{list}");
    assert!(
        stderr.contains(&format!("the folder {} is writable by its group", dir.display()))
            && stderr.contains("chmod go-w"),
        "{stderr}"
    );

    // A folder above it is writable by every user, without the sticky bit.
    let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "open/inner");
    let open = t.path().join("open");
    mode(&open, 0o777);
    let (list, stderr) = listing(&t, &dir);
    assert!(!loaded_from(&list, &dir), "{list}");
    assert!(
        stderr.contains(&format!("the folder {} is writable by every user", open.display())),
        "{stderr}"
    );
    // The same folder with the sticky bit and owned by root (like /tmp) is accepted when all
    // below it is the user's — which is how every test's plugin folder under /tmp loads.
    mode(&open, 0o1777);
    let owned_by_root = std::fs::metadata(&open).map(|m| {
        use std::os::unix::fs::MetadataExt;
        m.uid() == 0
    });
    if owned_by_root.unwrap_or(false) {
        let (list, stderr) = listing(&t, &dir);
        assert!(loaded_from(&list, &dir), "{stderr}");
    }

    // A file owned by another user in a sticky, world-writable folder: needs root to make.
    let root = std::process::Command::new("id").arg("-u").output().map(|o| o.stdout == b"0\n");
    if root.unwrap_or(false) {
        let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "sticky");
        mode(&dir, 0o1777);
        let file = t.plugin_file("lagdiff", "sticky");
        std::os::unix::fs::chown(&file, Some(65534), Some(65534)).expect("chown nobody");
        let (list, stderr) = listing(&t, &dir);
        assert!(!loaded_from(&list, &dir), "{list}");
        assert!(
            stderr.contains(&file.display().to_string())
                && stderr.contains("the file is owned by user 65534, neither root nor you"),
            "{stderr}"
        );
    } else {
        eprintln!("skipped: a file owned by another user needs root to create");
    }
}

#[test]
fn a_shadowing_copy_warns_naming_both_files_each_time_it_is_used() {
    let stock = plugin_build_dir()
        .canonicalize()
        .expect("build dir")
        .join(built_library("dfr_plugin_dfr").file_name().expect("a file name"));
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let dir = t.install_plugin("dfr_plugin_dfr", "dfr", "mine");
    let copy = t.plugin_file("dfr", "mine");
    for _ in 0..2 {
        let out = t.dfr().arg("--plugin-dir").arg(&dir).args(["mine", "BasicMotions"]).output();
        assert!(out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        let warning =
            format!("plugin 'dfr': using {}, which shadows {}", copy.display(), stock.display());
        assert_eq!(stderr.matches(&warning).count(), 1, "once per command:\n{stderr}");
    }
    // Without the copy, no warning.
    let out = t.dfr().args(["mine", "BasicMotions"]).output();
    assert!(!String::from_utf8_lossy(&out.stderr).contains("shadows"));
}

/// The name of the first plugin step of a saved model's steps (nested in joins too).
fn first_plugin(steps: &Value) -> Option<String> {
    match steps {
        Value::Array(list) => list.iter().find_map(first_plugin),
        Value::Object(map) => match map.get("plugin") {
            Some(Value::String(name)) => Some(name.clone()),
            _ => map.values().find_map(first_plugin),
        },
        _ => None,
    }
}

/// Sets the recorded checksum of every step of plugin `name`.
fn set_checksum(steps: &mut Value, name: &str, sha256: &str) {
    match steps {
        Value::Array(list) => list.iter_mut().for_each(|s| set_checksum(s, name, sha256)),
        Value::Object(map) if map.get("plugin").is_some_and(|p| p == name) => {
            map.insert("sha256".into(), Value::String(sha256.into()));
        }
        Value::Object(map) => map.values_mut().for_each(|v| set_checksum(v, name, sha256)),
        _ => {}
    }
}

#[test]
fn predict_warns_once_when_a_plugin_is_not_the_file_the_model_was_made_with() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    let fresh = t.path().join("fresh.csv");
    t.dfr().args(["simulate", "mira", "--reps", "1", "--seed", "7", "--out"]).arg(&fresh).ok();
    let model = t.path().join("m.json");
    t.dfr()
        .args(["train", "mira", "--features", "raw", "--epochs", "5", "--test-share", "0.5"])
        .arg("--model")
        .arg(&model)
        .ok();
    let out = t.dfr().arg("predict").arg(&model).arg(&fresh).output();
    assert!(out.status.success());
    assert!(!String::from_utf8_lossy(&out.stderr).contains("differs"), "same files: no warning");

    let mut saved: Value =
        serde_json::from_slice(&std::fs::read(&model).expect("model")).expect("JSON");
    let name = first_plugin(&saved["steps"]).expect("a plugin step");
    // Every step of that plugin: the warning is still said once.
    set_checksum(&mut saved["steps"], &name, &("feedfacefeed".repeat(5) + "feed"));
    std::fs::write(&model, serde_json::to_vec(&saved).expect("JSON")).expect("write");
    let out = t.dfr().arg("predict").arg(&model).arg(&fresh).output();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let list = t.dfr().args(["plugins", "--json"]).json();
    let plugin = list
        .as_array()
        .and_then(|l| l.iter().find(|p| p["name"] == name.as_str()))
        .expect("the plugin is listed");
    let path = plugin["path"].as_str().expect("path");
    let sha = &plugin["sha256"].as_str().expect("sha")[..12];
    assert_eq!(
        stderr.matches("differs from the one the model was made with").count(),
        1,
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("plugin '{name}'"))
            && stderr.contains(path)
            && stderr.contains(&format!("sha256 {sha}…"))
            && stderr.contains("recorded feedfacefeed…"),
        "{stderr}"
    );
}

#[test]
fn a_refused_library_of_the_name_asked_for_says_why() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let dir = t.install_plugin("dfr_testplugin_badabi", "future", "bad");
    let pipeline =
        t.write("future.toml", "dataset = \"BasicMotions\"\n\n[[stage]]\nplugin = \"future\"\n");
    let before = t.snapshot();
    let err = t.dfr().arg("--plugin-dir").arg(&dir).arg("run").arg(&pipeline).fails();
    let file = t.plugin_file("future", "bad");
    assert!(
        err.contains(&format!("no usable plugin named 'future': {} was refused", file.display()))
            && err.contains("ABI version 99, this dfr speaks 1"),
        "{err}"
    );
    assert_unchanged(&before, &t.snapshot(), "a refused plugin runs nothing");
    let err = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["plugins", "run", "future", "BasicMotions"])
        .fails();
    assert!(err.contains("no usable plugin named 'future'"), "{err}");

    // Wrongly named libraries are listed as refused, not skipped in silence, and asking for
    // one by the name it was meant to have says so.
    let named: PathBuf = dir.join(format!("lagged{}", std::env::consts::DLL_SUFFIX));
    std::fs::copy(built_library("dfr_plugin_lagdiff"), &named).expect("copy");
    let text = dir.join("dfr_plugin_notes.txt");
    std::fs::write(&text, "not a library").expect("write");
    let out = t.dfr().arg("--plugin-dir").arg(&dir).arg("plugins").output();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    for (path, why) in [
        (&named, "a shared library not named as a plugin"),
        (&text, "not a shared library, and not named as a plugin"),
        (&file, "ABI version 99"),
    ] {
        let name = path.file_name().expect("name").to_string_lossy().into_owned();
        assert!(
            stdout.lines().any(|l| l.contains(&name) && l.contains(why)),
            "{name} refused with why:\n{stdout}"
        );
    }
    let err = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["plugins", "run", "lagged", "BasicMotions"])
        .fails();
    assert!(
        err.contains(&format!("{} was refused", named.display()))
            && err.contains("libdfr_plugin_lagged"),
        "{err}"
    );
}
