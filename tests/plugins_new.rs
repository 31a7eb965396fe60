//! `dfr plugins new`: the crate it writes builds out of the workspace against the SDK (offline),
//! passes `dfr plugins check`, and its miner is first-class in every verb: `mine --miner`,
//! `trends`, `plot`, and `experiment --features NAME=FILE.toml`.

use std::path::Path;
use std::process::Command;

use crate::util::{TestDir, plugin_build_dir};

/// `cargo build --offline` (the dev profile) in `dir` into `target`.
fn cargo_build(dir: &Path, target: &Path) {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    let out = Command::new(cargo)
        .args(["build", "--offline", "--quiet"])
        .current_dir(dir)
        .env("CARGO_TARGET_DIR", target)
        .env_remove("RUSTFLAGS")
        .output()
        .expect("run cargo");
    assert!(out.status.success(), "cargo build failed: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_new_miner_builds_out_of_the_workspace_passes_check_and_mines() {
    let t = TestDir::new();
    let crate_dir = t.path().join("it");
    let out =
        t.dfr().args(["plugins", "new", "it", "--kind", "miner", "--out"]).arg(&crate_dir).ok();
    assert!(out.contains("Cargo.toml") && out.contains("libdfr_plugin_it"), "{out}");
    let cargo_toml = std::fs::read_to_string(crate_dir.join("Cargo.toml")).expect("Cargo.toml");
    assert!(cargo_toml.contains("\n[workspace]\n"), "{cargo_toml}");
    let sdk = std::fs::canonicalize(Path::new(env!("CARGO_MANIFEST_DIR")).join("../plugins/sdk"))
        .expect("the SDK");
    assert!(cargo_toml.contains(&format!("path = \"{}\"", sdk.display())), "{cargo_toml}");
    // A second `new` into the same folder is refused, and writes nothing.
    let err =
        t.dfr().args(["plugins", "new", "it", "--kind", "miner", "--out"]).arg(&crate_dir).fails();
    assert!(err.contains("exists and is not empty"), "{err}");
    let err = t.dfr().args(["plugins", "new", "It-1", "--kind", "miner"]).fails();
    assert!(err.contains("not a usable plugin name"), "{err}");

    // A target folder beside the workspace's own, kept between test runs: the crate's
    // dependencies (arrow and the SDK's) are compiled once, not on every run (in a folder of
    // the test's own that took 15 minutes on a busy machine).
    let target = plugin_build_dir().parent().expect("target/").join("plugins-new-test");
    cargo_build(&crate_dir, &target);
    let name =
        format!("{}dfr_plugin_it{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let built = target.join("debug").join(&name);
    let check = t.dfr().args(["plugins", "check"]).arg(&built).arg("--json").json();
    let checks = check.as_array().expect("a list of checks");
    assert!(!checks.is_empty() && checks.iter().all(|c| c["passed"] == true), "{check}");

    // Installed in a folder of its own, it mines like any miner.
    let dir = t.path().join("plugins");
    std::fs::create_dir_all(&dir).expect("plugin folder");
    std::fs::copy(&built, dir.join(&name)).expect("install");
    let list = t.dfr().arg("--plugin-dir").arg(&dir).args(["plugins", "--json"]).json();
    let it = list.as_array().and_then(|l| l.iter().find(|p| p["name"] == "it")).cloned();
    assert_eq!(it.map(|p| p["kind"].clone()), Some("miner".into()), "{list}");

    t.dfr().args(["simulate", "mira", "--reps", "4"]).ok();
    let mined = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["mine", "mira", "--miner", "it", "--set", "scale=2", "--json"])
        .json();
    let run = mined["run"].to_string();
    assert!(mined["run"].is_i64(), "{mined}");
    let trends = t.dfr().arg("--plugin-dir").arg(&dir).args(["trends", &run, "--json"]).json();
    let rows = trends.as_array().expect("class-level trends");
    assert!(!rows.is_empty(), "{trends}");
    assert!(rows.iter().all(|r| r["a"].is_string() && r["b"].is_string()), "{trends}");
    let top = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["trends", &run, "--class", "lift", "--top", "3", "--json"])
        .json();
    let top = top.as_array().expect("the top 3 pairs of lift");
    assert_eq!(top.len(), 3, "{top:?}");
    assert!(top.iter().all(|r| r["class"] == "lift"), "{top:?}");
    let png = t.path().join("x.png");
    t.dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["plot", &run, "--class", "lift", "--top", "3", "--out"])
        .arg(&png)
        .ok();
    assert!(std::fs::read(&png).expect("the figure").starts_with(b"\x89PNG"), "x.png is a PNG");

    // In a study beside the stock raw features, through a stage file.
    let stages =
        t.write("it.toml", "[[stage]]\nplugin = \"normalise\"\n\n[[stage]]\nplugin = \"it\"\n");
    let study = t
        .dfr()
        .arg("--plugin-dir")
        .arg(&dir)
        .args(["experiment", "mira", "--reps", "2", "--epochs", "10", "--json", "--features"])
        .arg(format!("raw,mine={}", stages.display()))
        .json();
    let results = study["results"].as_object().expect("results");
    for set in ["raw", "mine"] {
        let acc = results.get(set).map(|r| r["accuracy_mean"].clone());
        assert!(acc.as_ref().is_some_and(|a| a.is_f64()), "{set}: {study}");
    }
}
