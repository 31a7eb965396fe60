//! The test harness: a temporary folder per test, and a builder for running the real `dfr`
//! binary in it (after ripgrep's `tests/util.rs`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use tempfile::TempDir;

/// A temporary folder holding a test's files and its workspace.
pub struct TestDir {
    dir: TempDir,
}

impl TestDir {
    /// A new empty folder.
    pub fn new() -> Self {
        TestDir { dir: tempfile::tempdir().expect("create a temporary folder") }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// The workspace folder the commands use (not created until a command writes).
    pub fn workspace(&self) -> PathBuf {
        self.dir.path().join("ws")
    }

    /// Writes a fixture file and returns its path.
    pub fn write(&self, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let path = self.dir.path().join(name);
        std::fs::write(&path, contents).expect("write a fixture");
        path
    }

    /// A `dfr` command with `--workspace` set to this folder's workspace.
    pub fn dfr(&self) -> TestCommand {
        self.dfr_bare().arg("--workspace").arg(self.workspace())
    }

    /// A `dfr` command run in this folder, with no `--workspace` and a clean environment.
    pub fn dfr_bare(&self) -> TestCommand {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_dfr"));
        cmd.current_dir(self.dir.path())
            .env_remove("DFR_WORKSPACE")
            .env_remove("DFR_PLUGIN_PATH")
            .env_remove("DFR_LOG");
        TestCommand { cmd }
    }

    /// Every file and folder under the workspace with its bytes (folders map to nothing).
    pub fn snapshot(&self) -> BTreeMap<PathBuf, Option<Vec<u8>>> {
        snapshot(&self.workspace())
    }
}

/// Every file and folder under `root`, with file contents.
pub fn snapshot(root: &Path) -> BTreeMap<PathBuf, Option<Vec<u8>>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries {
            let path = entry.expect("read a folder entry").path();
            let rel = path.strip_prefix(root).expect("under root").to_path_buf();
            if path.is_dir() {
                out.insert(rel, None);
                stack.push(path);
            } else {
                out.insert(rel, Some(std::fs::read(&path).expect("read a file")));
            }
        }
    }
    out
}

/// A workspace snapshot.
pub type Snapshot = BTreeMap<PathBuf, Option<Vec<u8>>>;

/// Fails, naming the paths that differ, unless two snapshots are identical.
pub fn assert_unchanged(before: &Snapshot, after: &Snapshot, what: &str) {
    let mut differ: Vec<String> = Vec::new();
    for (path, content) in before {
        match after.get(path) {
            None => differ.push(format!("removed {}", path.display())),
            Some(c) if c != content => differ.push(format!("changed {}", path.display())),
            _ => {}
        }
    }
    for path in after.keys().filter(|p| !before.contains_key(*p)) {
        differ.push(format!("added {}", path.display()));
    }
    assert!(differ.is_empty(), "{what}: {}", differ.join(", "));
}

/// A command line being built.
pub struct TestCommand {
    cmd: Command,
}

impl TestCommand {
    /// Adds arguments.
    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<std::ffi::OsStr>,
    {
        self.cmd.args(args);
        self
    }

    /// Adds one argument.
    pub fn arg(mut self, arg: impl AsRef<std::ffi::OsStr>) -> Self {
        self.cmd.arg(arg);
        self
    }

    /// Sets an environment variable for the command.
    pub fn env(mut self, key: &str, value: impl AsRef<std::ffi::OsStr>) -> Self {
        self.cmd.env(key, value);
        self
    }

    /// The command itself, for a test that wires its standard streams its own way.
    pub fn into_command(self) -> Command {
        self.cmd
    }

    /// Starts it without waiting (stdout and stderr captured).
    pub fn spawn(mut self) -> std::process::Child {
        self.cmd
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start dfr")
    }

    /// Runs it.
    pub fn output(mut self) -> Output {
        self.cmd.output().expect("run dfr")
    }

    /// Runs it, expecting success; returns stdout.
    pub fn ok(self) -> String {
        let description = format!("{:?}", self.cmd);
        let out = self.output();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{description} failed with {}:\n{stderr}", out.status);
        String::from_utf8(out.stdout).expect("stdout is UTF-8")
    }

    /// Runs it, expecting failure with a clean error (exit code 1, no panic); returns stderr.
    pub fn fails(self) -> String {
        let description = format!("{:?}", self.cmd);
        let out = self.output();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(!out.status.success(), "{description} succeeded but should have failed");
        assert_eq!(out.status.code(), Some(1), "{description}: exit code, stderr:\n{stderr}");
        assert!(!stderr.contains("panicked at"), "{description} panicked:\n{stderr}");
        assert!(stderr.starts_with("error: "), "{description}: stderr:\n{stderr}");
        stderr
    }

    /// Runs it, expecting success and JSON on stdout.
    pub fn json(self) -> Value {
        let stdout = self.ok();
        serde_json::from_str(&stdout)
            .unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{stdout}"))
    }
}

/// A public dataset shipped in `tests/data/` (its README says where each came from).
pub fn test_dataset(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data").join(name);
    assert!(path.is_file(), "the test dataset {} is missing", path.display());
    path
}

/// The dataset named `name` in `dfr datasets --json` output.
pub fn dataset<'a>(list: &'a Value, name: &str) -> &'a Value {
    list.as_array()
        .and_then(|a| a.iter().find(|d| d["name"] == name))
        .unwrap_or_else(|| panic!("no dataset '{name}' in {list}"))
}

/// Builds every plugin library once per test run (`cargo test` builds no cdylib by itself), up
/// to date with the sources, and
/// returns the folder they are in: the `dfr` executable's, where the host finds the stock ones.
pub fn plugin_build_dir() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let exe = Path::new(env!("CARGO_BIN_EXE_dfr"));
        let dir = exe.parent().expect("the binary has a folder").to_path_buf();
        let mut cmd = Command::new(env!("CARGO"));
        cmd.arg("build").current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        // The whole workspace, as `cargo test --workspace` resolves it: building a subset of
        // packages would unify features differently and rebuild shared dependencies each time.
        cmd.arg("--workspace");
        let out = cmd.output().expect("run cargo build for the plugins");
        assert!(
            out.status.success(),
            "building the plugins failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
}

/// The built library of crate `lib_name` (e.g. `dfr_testplugin_panics`).
pub fn built_library(lib_name: &str) -> PathBuf {
    let file =
        format!("{}{lib_name}{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let path = plugin_build_dir().join(file);
    assert!(path.is_file(), "{} was not built", path.display());
    path
}

impl TestDir {
    /// Copies a built library into `folder` (under this test's folder) as the plugin file
    /// `<lib>dfr_plugin_<plugin_name>.<so>`; returns the folder.
    pub fn install_plugin(&self, lib_name: &str, plugin_name: &str, folder: &str) -> PathBuf {
        let dir = self.path().join(folder);
        std::fs::create_dir_all(&dir).expect("create the plugin folder");
        let file = format!(
            "{}dfr_plugin_{plugin_name}{}",
            std::env::consts::DLL_PREFIX,
            std::env::consts::DLL_SUFFIX
        );
        std::fs::copy(built_library(lib_name), dir.join(file)).expect("copy the plugin");
        dir
    }

    /// The path a plugin file of this name would have in `folder`.
    pub fn plugin_file(&self, plugin_name: &str, folder: &str) -> PathBuf {
        self.path().join(folder).join(format!(
            "{}dfr_plugin_{plugin_name}{}",
            std::env::consts::DLL_PREFIX,
            std::env::consts::DLL_SUFFIX
        ))
    }
}
