//! The plugins found on the search path, described for every front end: each plugin's
//! metadata (name, version, kind, ABI, tables in and out, parameters with their defaults and
//! ranges), where it was found, its checksum and the copies of the same name it shadows; and a
//! new plugin crate written from the SDK's template (`dfr plugins new`).

use std::path::{Path, PathBuf};

use dfr_host::plugin_host::{CheckResult, Discovery, check_plugin, search_path};
use dfr_plugin_sdk::StageKind;
use dfr_plugin_sdk::template::{NewPlugin, sdk_dir};
use serde_json::{Value, json};

use crate::error::{Context as _, Result, bail};

/// The environment variable of plugin folders searched after the folders given.
pub const PLUGIN_PATH_VAR: &str = "DFR_PLUGIN_PATH";

/// The plugins on the search path: the folders given (`--plugin-dir`), then `DFR_PLUGIN_PATH`,
/// the workspace's `plugins/` folder, and the running program's folder (where the stock
/// plugins are installed beside `dfr`).
pub fn discover(folders: &[PathBuf], workspace: &Path) -> Discovery {
    let exe_dir = std::env::current_exe().ok().and_then(|p| p.parent().map(PathBuf::from));
    discover_with(folders, workspace, exe_dir)
}

/// The same search with `installed` in place of the running program's folder: a front end
/// that is not the `dfr` executable (the Python package) names the folder its stock plugins
/// are installed in, or none.
pub fn discover_with(
    folders: &[PathBuf],
    workspace: &Path,
    installed: Option<PathBuf>,
) -> Discovery {
    let dirs = search_path(folders, std::env::var_os(PLUGIN_PATH_VAR), Some(workspace), installed);
    Discovery::search(&dirs)
}

/// One JSON object per plugin found, in search-path order (what `dfr plugins --json` prints).
pub fn listing(found: &Discovery) -> Vec<Value> {
    found
        .plugins
        .iter()
        .map(|p| {
            let m = p.library.metadata();
            let shadows: Vec<String> = found
                .shadowed
                .iter()
                .filter(|s| s.name == m.name)
                .map(|s| s.path.display().to_string())
                .collect();
            json!({
                "name": m.name,
                "version": m.version,
                "kind": m.kind,
                "abi_version": m.abi_version,
                "description": m.description,
                "input": m.input,
                "output": m.output,
                "fitted": m.fitted,
                "path": p.library.path().display().to_string(),
                "found_in": p.origin.name(),
                "sha256": p.library.sha256(),
                "parameters": m.parameters,
                "shadows": shadows,
            })
        })
        .collect()
}

/// What a search turned up that a user should hear of beside the listing: each file refused
/// (with why), then each plugin shadowed by an earlier one of the same name.
pub fn warnings(found: &Discovery) -> Vec<String> {
    let refused = found.refused.iter().map(ToString::to_string);
    let shadowed = found.shadowed.iter().map(|s| {
        format!("plugin '{}' at {} is shadowed by {}", s.name, s.path.display(), s.by.display())
    });
    refused.chain(shadowed).collect()
}

/// A plugin's parameters in one line, each `name=default` (or `name` when it has no default):
/// what a listing shows of them.
pub fn parameters_line(metadata: &dfr_plugin_sdk::PluginMetadata) -> String {
    let params: Vec<String> =
        metadata
            .parameters
            .iter()
            .map(|q| {
                if q.default.is_null() {
                    q.name.clone()
                } else {
                    format!("{}={}", q.name, q.default)
                }
            })
            .collect();
    params.join(" ")
}

/// The conformance suite run on the plugin library `file` (`dfr plugins check`): every check's
/// result, and how many failed.
pub fn check(file: &Path) -> (Vec<CheckResult>, usize) {
    let results = check_plugin(file);
    let failed = results.iter().filter(|r| !r.passed).count();
    (results, failed)
}

/// The kinds of stage the SDK's template writes, by name (`dfr plugins new --kind`).
pub const TEMPLATE_KINDS: [StageKind; 4] =
    [StageKind::Miner, StageKind::Filter, StageKind::Transform, StageKind::Classifier];

/// What [`new_plugin`] wrote.
#[derive(Debug, Clone)]
pub struct NewCrate {
    /// The crate's folder.
    pub dir: PathBuf,
    /// The files written.
    pub files: Vec<PathBuf>,
    /// The library `cargo build --release` makes, under `target/release/`.
    pub library_file: String,
}

/// Writes a new plugin crate `name` of kind `kind` (one of [`TEMPLATE_KINDS`], by name) into
/// `out` (default `./NAME`; created, and must be empty), depending by path on the SDK at `sdk`
/// (default: the SDK this program was built from), which must be a crate.
pub fn new_plugin(
    name: &str,
    kind: &str,
    out: Option<&Path>,
    sdk: Option<&Path>,
) -> Result<NewCrate> {
    let Some(kind) = TEMPLATE_KINDS.into_iter().find(|k| k.name() == kind) else {
        let names: Vec<&str> = TEMPLATE_KINDS.iter().map(|k| k.name()).collect();
        bail!("--kind '{kind}': the template writes {}", names.join(", "));
    };
    let sdk = sdk.map_or_else(sdk_dir, Path::to_path_buf);
    let sdk = std::fs::canonicalize(&sdk)
        .with_context(|| format!("--sdk {}: no SDK there", sdk.display()))?;
    if !sdk.join("Cargo.toml").is_file() {
        bail!("--sdk {}: no Cargo.toml there", sdk.display());
    }
    let plugin = NewPlugin::new(name, kind, &sdk)?;
    let dir = out.map_or_else(|| PathBuf::from(name), Path::to_path_buf);
    let files = plugin.write(&dir)?;
    Ok(NewCrate { dir, files, library_file: plugin.library_file() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_no_plugin_fails_the_suite() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let file = dir.path().join("libdfr_plugin_fake.so");
        std::fs::write(&file, b"not a library").expect("a file");
        let (results, failed) = check(&file);
        assert!(failed >= 1 && failed <= results.len(), "{results:?}");
        assert_eq!(failed, results.iter().filter(|r| !r.passed).count());
    }

    #[test]
    fn a_new_crate_is_written_against_the_sdk_it_names() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let out = dir.path().join("corr");
        let made = new_plugin("corr", "miner", Some(&out), None).expect("written");
        assert_eq!(made.dir, out);
        assert!(made.library_file.contains("dfr_plugin_corr"), "{}", made.library_file);
        let cargo = std::fs::read_to_string(out.join("Cargo.toml")).expect("a Cargo.toml");
        let sdk = std::fs::canonicalize(sdk_dir()).expect("the SDK");
        assert!(cargo.contains(&sdk.display().to_string()), "depends on the SDK by path: {cargo}");
        assert!(made.files.iter().any(|f| f.ends_with("src/lib.rs")));

        let e = new_plugin("x", "miner", Some(&out), None).expect_err("not empty");
        assert!(e.to_string().contains("not empty"), "{e}");
        let e = new_plugin("y", "sorter", Some(&dir.path().join("y")), None).expect_err("kind");
        assert!(e.to_string().contains("miner, filter, transform, classifier"), "{e}");
        let e = new_plugin("z", "miner", None, Some(dir.path())).expect_err("no SDK");
        assert!(e.to_string().contains("no Cargo.toml there"), "{e}");
        let e = new_plugin("w", "miner", None, Some(&dir.path().join("nope"))).expect_err("none");
        assert!(e.to_string().contains("no SDK there"), "{e}");
    }
}
