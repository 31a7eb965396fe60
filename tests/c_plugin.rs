//! A plugin written in C against `plugins/sdk/include/dfr_plugin.h`: compiled with the system's
//! C compiler into a shared library, it is listed, passes the conformance suite and runs in a
//! pipeline, where passing the panel through leaves the mined trends unchanged.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::util::TestDir;

/// The C compiler: `$CC`, else `cc`, `gcc` or `clang`, whichever runs.
fn c_compiler() -> Option<String> {
    let candidates =
        std::env::var("CC").into_iter().chain(["cc", "gcc", "clang"].map(String::from));
    candidates
        .into_iter()
        .find(|cc| Command::new(cc).arg("--version").output().is_ok_and(|o| o.status.success()))
}

/// Compiles the pass-through plugin into `dir/libdfr_plugin_cpass.so`; `None` without a compiler.
fn build_c_plugin(dir: &Path) -> Option<PathBuf> {
    let Some(cc) = c_compiler() else {
        eprintln!("skipped: no C compiler found (set CC)");
        return None;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let source = root.join("tests/data/c_plugin/passthrough.c");
    let include = root.join("plugins/sdk/include");
    std::fs::create_dir_all(dir).expect("plugin folder");
    let lib = dir.join(format!(
        "{}dfr_plugin_cpass{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    let out = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC", "-o"])
        .arg(&lib)
        .arg("-I")
        .arg(&include)
        .arg(&source)
        .output()
        .expect("run the C compiler");
    assert!(out.status.success(), "{cc} failed: {}", String::from_utf8_lossy(&out.stderr));
    Some(lib)
}

#[test]
fn a_c_plugin_built_from_the_header_is_listed_checked_and_runs_in_a_pipeline() {
    let t = TestDir::new();
    let dir = t.path().join("cplugins");
    let Some(lib) = build_c_plugin(&dir) else { return };

    let list = t.dfr().arg("--plugin-dir").arg(&dir).args(["plugins", "--json"]).json();
    let found = list.as_array().and_then(|l| l.iter().find(|p| p["name"] == "cpass")).cloned();
    let found = found.unwrap_or_else(|| panic!("cpass is listed: {list}"));
    assert_eq!(found["kind"], "transform");
    assert_eq!(found["found_in"], "--plugin-dir");

    let check = t.dfr().args(["plugins", "check"]).arg(&lib).arg("--json").json();
    let checks = check.as_array().expect("a list of checks");
    assert!(!checks.is_empty() && checks.iter().all(|c| c["passed"] == true), "{check}");

    // The same pipeline with and without the C stage gives the same trends.
    t.dfr().args(["simulate", "mira", "--reps", "1"]).ok();
    let pipeline = |with_c: bool| {
        let c = if with_c { "[[stage]]\nplugin = \"cpass\"\nnote = \"hello\"\n\n" } else { "" };
        format!(
            "dataset = \"mira\"\n\n[[stage]]\nplugin = \"normalise\"\nmode = \"whole\"\n\n{c}\
             [[stage]]\nplugin = \"dfr\"\npairs = [\"lift_m,grip_mm\"]\n"
        )
    };
    let run = |name: &str, with_c: bool| {
        let file = t.write(&format!("{name}.toml"), pipeline(with_c));
        let out = t.path().join(format!("{name}.csv"));
        let report = t
            .dfr()
            .arg("--plugin-dir")
            .arg(&dir)
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .arg("--json")
            .json();
        assert_eq!(report["status"], "done", "{report}");
        (report, std::fs::read_to_string(&out).expect("the trends"))
    };
    let (report, with_c) = run("with_c", true);
    assert_eq!(report["stages"][1]["name"], "cpass", "{report}");
    assert_eq!(report["stages"][1]["params"]["note"], "hello", "{report}");
    let (_, without) = run("without", false);
    assert!(with_c.lines().count() > 100, "{} rows", with_c.lines().count());
    assert_eq!(with_c, without, "passing the panel through changes nothing");
}
