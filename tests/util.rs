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
        assert!(!stderr.contains("panicked"), "{description} panicked:\n{stderr}");
        assert!(stderr.starts_with("error: "), "{description}: stderr:\n{stderr}");
        stderr
    }

    /// Runs it, expecting success and JSON on stdout.
    pub fn json(self) -> Value {
        let stdout = self.ok();
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{stdout}"))
    }
}

/// A public dataset from `../shared/datasets/` beside the checkout.
pub fn shared_dataset(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets").join(name);
    assert!(path.is_file(), "the shared dataset {} is missing", path.display());
    path
}

/// The dataset named `name` in `dfr datasets --json` output.
pub fn dataset<'a>(list: &'a Value, name: &str) -> &'a Value {
    list.as_array()
        .and_then(|a| a.iter().find(|d| d["name"] == name))
        .unwrap_or_else(|| panic!("no dataset '{name}' in {list}"))
}
