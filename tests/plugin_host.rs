//! Plugins loaded dynamically: the stock stages, the example third-party plugin, shadowing,
//! parameter checks, and deliberately bad plugins that must never crash `dfr`.

use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::util::{TestDir, built_library, plugin_build_dir, test_dataset};

fn by_name<'a>(list: &'a Value, name: &str) -> Option<&'a Value> {
    list.as_array()?.iter().find(|p| p["name"] == name)
}

#[test]
fn fresh_build_lists_stock_stages_and_the_example_with_checksums() {
    plugin_build_dir();
    let t = TestDir::new();
    let list = t.dfr().args(["plugins", "--json"]).json();
    for (name, kind) in [
        ("dfr", "miner"),
        ("normalise", "transform"),
        ("filter", "filter"),
        ("pca", "transform"),
        ("mlp", "classifier"),
        ("lagdiff", "miner"),
    ] {
        let p = by_name(&list, name).unwrap_or_else(|| panic!("no plugin '{name}' in {list}"));
        assert_eq!(p["kind"], kind);
        assert_eq!(p["abi_version"], 1);
        assert_eq!(p["version"], env!("CARGO_PKG_VERSION"));
        assert_eq!(p["found_in"], "executable");
        let path = p["path"].as_str().expect("path");
        let bytes = std::fs::read(path).expect("the listed file exists");
        assert_eq!(p["sha256"], hex::encode(Sha256::digest(&bytes)), "checksum of {path}");
        assert!(p["parameters"].is_array());
    }
    let eps = by_name(&list, "dfr")
        .and_then(|p| p["parameters"].as_array()?.iter().find(|q| q["name"] == "epsilon").cloned());
    assert_eq!(eps.map(|e| e["default"].clone()), Some(serde_json::json!(0.01)));
    assert!(by_name(&list, "panicky").is_none(), "test plugins are not named as plugins");
}

#[test]
fn every_stock_plugin_and_the_example_pass_the_conformance_suite() {
    let t = TestDir::new();
    for lib in
        ["dfr_plugin_dfr", "dfr_plugin_normalise", "dfr_plugin_filters", "dfr_plugin_lagdiff"]
    {
        let out = t.dfr().args(["plugins", "check"]).arg(built_library(lib)).ok();
        assert!(out.contains(" 0 failed"), "{lib}:\n{out}");
        assert!(!out.contains("FAIL"), "{lib}:\n{out}");
    }
}

#[test]
fn example_plugin_installs_in_a_folder_and_runs_on_a_dataset() {
    let t = TestDir::new();
    let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "myplugins");
    let list = t.dfr().arg("--plugin-dir").arg(&dir).args(["plugins", "--json"]).json();
    let p = by_name(&list, "lagdiff").expect("listed");
    assert_eq!(p["found_in"], "--plugin-dir", "the flag's folder is searched first");
    assert!(p["path"].as_str().is_some_and(|s| s.contains("myplugins")));
    assert_eq!(p["shadows"].as_array().map(Vec::len), Some(1), "it shadows the build's copy");

    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let out = t.path().join("lag.csv");
    let stdout = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["plugins", "run", "lagdiff", "BasicMotions", "--set", "lag=2", "--out"])
        .arg(&out)
        .ok();
    // 80 objects × 15 pairs × (100 − 2) values.
    assert!(stdout.contains("wrote 117600 rows"), "{stdout}");
    let text = std::fs::read_to_string(&out).expect("output");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("object_id,label,split,a,b,t,dfr"));
    assert_eq!(text.lines().count(), 117_601);

    // One value by hand from the input: object 0, pair (dim_0, dim_1), t = 1, lag 2.
    let csv = std::fs::read_to_string(test_dataset("BasicMotions.csv")).expect("input");
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .take(3)
        .map(|l| l.split(',').skip(3).map(|x| x.parse().expect("number")).collect())
        .collect();
    let expected = (rows[2][0] - rows[0][0]) - (rows[2][1] - rows[0][1]);
    let first = text
        .lines()
        .find(|l| l.starts_with("0,") && l.contains(",dim_0,dim_1,1,"))
        .expect("the first trend value");
    let got: f64 = first.rsplit(',').next().and_then(|v| v.parse().ok()).expect("a value");
    assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
}

#[test]
fn parameters_are_checked_before_the_plugin_runs() {
    let t = TestDir::new();
    plugin_build_dir();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let err = t.dfr().args(["plugins", "run", "dfr", "BasicMotions", "--set", "nope=1"]).fails();
    assert!(err.contains("no parameter 'nope'") && err.contains("epsilon"), "{err}");
    let err =
        t.dfr().args(["plugins", "run", "dfr", "BasicMotions", "--set", "epsilon=-1"]).fails();
    assert!(err.contains("'epsilon'") && err.contains("minimum"), "{err}");
    let err = t.dfr().args(["plugins", "run", "nosuch", "BasicMotions"]).fails();
    assert!(err.contains("no plugin named 'nosuch'"), "{err}");
}

#[test]
fn a_plugin_of_another_abi_version_is_refused_naming_both_versions() {
    let t = TestDir::new();
    let dir = t.install_plugin("dfr_testplugin_badabi", "future", "bad");
    let out = t.dfr().arg("--plugin-dir").arg(&dir).args(["plugins", "--json"]).output();
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("dfr_plugin_future")
            && stderr.contains("ABI version 99")
            && stderr.contains("version 1"),
        "{stderr}"
    );
    let list: Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(by_name(&list, "future").is_none());
    let err = t.dfr().args(["plugins", "check"]).arg(t.plugin_file("future", "bad")).fails();
    assert!(err.contains("conformance"), "{err}");
}

#[test]
fn a_panicking_plugin_is_reported_and_writes_nothing() {
    let t = TestDir::new();
    let dir = t.install_plugin("dfr_testplugin_panics", "panicky", "bad");
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    for place in ["apply", "stream"] {
        let out = t.path().join(format!("{place}.csv"));
        let err = t
            .dfr()
            .arg("--plugin-dir")
            .arg(&dir)
            .args(["plugins", "run", "panicky", "BasicMotions", "--set"])
            .arg(format!("where={place}"))
            .arg("--out")
            .arg(&out)
            .fails();
        assert!(err.contains("panicky") && err.contains("panicked"), "{place}: {err}");
        assert!(!out.exists(), "{place}: nothing is written");
    }
    let leftovers: Vec<_> = std::fs::read_dir(t.path())
        .expect("dir")
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "no temporary file is left: {leftovers:?}");
}

#[test]
fn a_plugin_returning_the_wrong_schema_is_refused() {
    let t = TestDir::new();
    let dir = t.install_plugin("dfr_testplugin_wrongschema", "liar", "bad");
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let err = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["plugins", "run", "liar", "BasicMotions"])
        .fails();
    assert!(err.contains("plugin 'liar'") && err.contains("declared kind 'trends'"), "{err}");
    let err = t.dfr().args(["plugins", "check"]).arg(t.plugin_file("liar", "bad")).fails();
    assert!(err.contains("failed"), "{err}");
}

#[test]
fn files_that_are_not_plugins_are_refused_clearly() {
    let t = TestDir::new();
    std::fs::create_dir_all(t.path().join("bad")).expect("dir");
    let garbage = t.plugin_file("garbage", "bad");
    std::fs::write(&garbage, b"this is not a shared library").expect("write");
    let err = t.dfr().args(["plugins", "check"]).arg(&garbage).fails();
    assert!(err.contains("dfr_plugin_garbage"), "{err}");
    let out = t.dfr().args(["plugins", "check"]).arg(&garbage).output();
    assert!(String::from_utf8_lossy(&out.stdout).contains("cannot load plugin"));

    t.install_plugin("dfr_testplugin_noentry", "noentry", "bad");
    let out = t.dfr().args(["plugins", "check"]).arg(t.plugin_file("noentry", "bad")).output();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stdout).contains("no `dfr_plugin_entry` symbol"));

    let out = t
        .dfr()
        .args(["plugins", "--plugin-dir"])
        .arg(t.path().join("bad"))
        .args(["--json"])
        .output();
    assert!(out.status.success(), "listing survives bad files");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("dfr_plugin_garbage") && stderr.contains("dfr_plugin_noentry"),
        "{stderr}"
    );
}

#[cfg(unix)]
#[test]
fn a_plugin_writable_by_everyone_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    let t = TestDir::new();
    let dir = t.install_plugin("dfr_plugin_lagdiff", "lagdiff", "open");
    let file = t.plugin_file("lagdiff", "open");
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o666)).expect("chmod");
    let out = t.dfr().arg("--plugin-dir").arg(&dir).args(["plugins", "--json"]).output();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("writable by every user"), "{stderr}");
}

#[test]
fn plugins_never_load_from_the_current_directory() {
    let t = TestDir::new();
    // A plugin file in the current directory (the test folder) must not be picked up.
    let file = t.plugin_file("cwdonly", ".");
    std::fs::copy(built_library("dfr_plugin_lagdiff"), &file).expect("copy");
    let list = t.dfr().args(["plugins", "--json"]).json();
    for p in list.as_array().expect("array") {
        let path = p["path"].as_str().unwrap_or("");
        assert!(!path.contains("dfr_plugin_cwdonly"), "loaded from the current directory: {path}");
    }
}
