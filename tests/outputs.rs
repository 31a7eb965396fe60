//! Every path a command writes is checked before any work (issue #14): an output flag onto the
//! workspace's own files (the catalog, a dataset's file, a run's file — also through a link or a
//! relative path), onto an existing file without `--force`, into a missing folder or with the
//! wrong extension is refused with exit 1, naming the path and why, and leaves the workspace
//! and the existing file byte for byte as they were. With `--force` an existing file outside
//! the workspace is replaced.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use crate::util::{TestCommand, TestDir, assert_unchanged, plugin_build_dir};

/// A workspace with the simulated MIRA dataset (2 recordings per action) and one mining run,
/// and a pipeline file that normalises it.
fn workspace() -> TestDir {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    t.dfr().args(["mine", "mira"]).ok();
    t.write(
        "normalise.toml",
        "dataset = \"mira\"\n[[stage]]\nplugin = \"normalise\"\nmode = \"whole\"\n",
    );
    t
}

/// The one Parquet file of the dataset `mira`.
fn dataset_file(t: &TestDir) -> PathBuf {
    let dir = t.workspace().join("datasets");
    std::fs::read_dir(&dir)
        .expect("datasets/")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "parquet"))
        .expect("the dataset's file")
}

/// A command that writes a file: its words before the path, the flag, and the extension its
/// format takes.
struct Writer {
    name: &'static str,
    words: Vec<OsString>,
    flag: &'static str,
    extension: &'static str,
}

impl Writer {
    fn new(name: &'static str, words: &[&str], flag: &'static str, ext: &'static str) -> Self {
        Writer { name, words: words.iter().map(OsString::from).collect(), flag, extension: ext }
    }

    /// The command writing `path` (with `--force` if asked).
    fn onto(&self, t: &TestDir, path: &Path, force: bool) -> TestCommand {
        let cmd = t.dfr().args(&self.words).arg(self.flag).arg(path);
        if force { cmd.arg("--force") } else { cmd }
    }
}

/// Every command that writes a file the user names.
fn writers(t: &TestDir) -> Vec<Writer> {
    let pipeline = t.path().join("normalise.toml");
    let mut run = Writer::new("run", &["run"], "--out", "csv");
    run.words.push(pipeline.into_os_string());
    vec![
        Writer::new(
            "train",
            &["train", "mira", "--features", "raw", "--epochs", "5"],
            "--model",
            "json",
        ),
        Writer::new("simulate", &["simulate", "mira", "--reps", "1"], "--out", "csv"),
        Writer::new("mine", &["mine", "mira"], "--out", "csv"),
        Writer::new(
            "plugins run",
            &["plugins", "run", "normalise", "mira", "--set", "mode=whole"],
            "--out",
            "parquet",
        ),
        run,
        Writer::new("plot", &["plot", "1", "--pair", "lift_m,gripper"], "--out", "svg"),
    ]
}

#[test]
fn no_output_flag_writes_into_the_workspace() {
    let t = workspace();
    std::os::unix::fs::symlink(t.workspace(), t.path().join("link")).expect("a link to ws");
    let ws = t.workspace();
    let targets = [
        ws.join("catalog.sqlite"),
        dataset_file(&t),
        ws.join("runs/1/trends.parquet"),
        ws.join("runs/1/new.csv"),
        ws.join("datasets/../catalog.sqlite"),
        t.path().join("link/catalog.sqlite"),
    ];
    let before = t.snapshot();
    for w in writers(&t) {
        for target in &targets {
            for force in [false, true] {
                let err = w.onto(&t, target, force).fails();
                let what = format!("{} {} {} (force {force})", w.name, w.flag, target.display());
                assert!(
                    err.contains(&format!("refusing to write {}", target.display())),
                    "{what}: names the path: {err}"
                );
                assert!(err.contains("inside the workspace"), "{what}: says why: {err}");
                assert_unchanged(&before, &t.snapshot(), &what);
            }
        }
    }
    // The workspace still works: nothing was overwritten.
    t.dfr().args(["doctor"]).ok();
}

#[test]
fn a_relative_or_linked_workspace_is_protected_too() {
    let t = workspace();
    std::os::unix::fs::symlink("ws", t.path().join("link")).expect("a relative link to ws");
    let before = t.snapshot();
    // `--workspace ws` and `--out ws/…`, both relative to the current folder; the workspace
    // named through the link and the output through its real name, and the other way round.
    for (workspace, out) in [
        ("ws", "ws/catalog.sqlite"),
        ("link", "ws/catalog.sqlite"),
        ("ws", "link/catalog.sqlite"),
        ("./ws/../link", "ws/runs/1/trends.parquet"),
    ] {
        let err = t
            .dfr_bare()
            .args(["--workspace", workspace, "mine", "mira", "--force", "--out", out])
            .fails();
        assert!(err.contains(&format!("refusing to write {out}")), "{workspace} {out}: {err}");
        assert!(err.contains(&format!("inside the workspace {workspace}")), "{err}");
        assert_unchanged(&before, &t.snapshot(), &format!("--workspace {workspace} --out {out}"));
    }
    let err =
        t.dfr_bare().args(["--workspace", "ws", "mine", "mira", "--out", "link/x.csv"]).fails();
    let real = t.path().canonicalize().expect("canonical").join("ws/x.csv");
    assert!(err.contains(&format!("it leads to {}", real.display())), "where it leads: {err}");
}

#[test]
fn an_existing_file_is_kept_unless_forced() {
    let t = workspace();
    let before = t.snapshot();
    for w in writers(&t) {
        let old = t.write(&format!("old.{}", w.extension), "precious\n");
        let err = w.onto(&t, &old, false).fails();
        assert!(err.contains(&format!("refusing to write {}", old.display())), "{}: {err}", w.name);
        assert!(err.contains("it exists (pass --force to replace it)"), "{}: {err}", w.name);
        assert_eq!(std::fs::read(&old).expect("old"), b"precious\n", "{}: kept", w.name);
        assert_unchanged(&before, &t.snapshot(), w.name);
    }
    // With --force, each replaces it with its output (the workspace gains runs, as it should).
    for w in writers(&t) {
        let old = t.write(&format!("old.{}", w.extension), "precious\n");
        w.onto(&t, &old, true).ok();
        let bytes = std::fs::read(&old).expect("written");
        assert_ne!(bytes, b"precious\n", "{}: replaced", w.name);
        let text = String::from_utf8_lossy(&bytes);
        match w.extension {
            "json" => assert!(text.contains("\"format\""), "{}: a model: {text:.80}", w.name),
            "csv" => assert!(text.starts_with("object_id,label,"), "{}: {text:.80}", w.name),
            "parquet" => assert_eq!(&bytes[..4], b"PAR1", "{}: a Parquet file", w.name),
            "svg" => assert!(text.contains("<svg"), "{}: a figure", w.name),
            other => panic!("no check for .{other}"),
        }
    }
}

#[test]
fn a_missing_folder_or_a_wrong_extension_is_refused_before_any_work() {
    let t = workspace();
    let before = t.snapshot();
    std::fs::write(t.path().join("plain"), "a file").expect("a file");
    for w in writers(&t) {
        let missing = t.path().join(format!("nowhere/out.{}", w.extension));
        let err = w.onto(&t, &missing, false).fails();
        let folder = t.path().join("nowhere");
        assert!(
            err.contains(&format!("its folder {} does not exist", folder.display())),
            "{}: {err}",
            w.name
        );
        assert!(!folder.exists(), "{}: the folder is not created", w.name);

        let under_file = t.path().join(format!("plain/out.{}", w.extension));
        let err = w.onto(&t, &under_file, false).fails();
        assert!(err.contains("plain is not a folder"), "{}: {err}", w.name);

        let wrong = t.path().join("out.sqlite");
        let err = w.onto(&t, &wrong, true).fails();
        assert!(err.contains("the file must end in ."), "{}: {err}", w.name);
        assert!(!wrong.exists(), "{}: nothing written", w.name);

        let folder_target = t.path().join(format!("dir.{}", w.extension));
        std::fs::create_dir_all(&folder_target).expect("a folder");
        let err = w.onto(&t, &folder_target, true).fails();
        assert!(err.contains("it is a folder"), "{}: even --force: {err}", w.name);
        assert_unchanged(&before, &t.snapshot(), w.name);
    }
    // A device is never replaced, even with --force (renaming over it would remove it).
    std::os::unix::fs::symlink("/dev/null", t.path().join("null.csv")).expect("link");
    let err =
        t.dfr().args(["mine", "mira", "--force", "--out"]).arg(t.path().join("null.csv")).fails();
    assert!(err.contains("not a regular file"), "{err}");
    assert!(Path::new("/dev/null").exists());
    // Each extension is the format's: a table is not a model, a model is not a figure.
    let err = t.dfr().args(["simulate", "mira", "--out"]).arg(t.path().join("s.parquet")).fails();
    assert!(err.contains("must end in .csv"), "{err}");
    let err = t.dfr().args(["train", "mira", "--model"]).arg(t.path().join("m.csv")).fails();
    assert!(err.contains("must end in .json"), "{err}");
    let err =
        t.dfr().args(["plot", "1", "--pair", "a,b", "--out"]).arg(t.path().join("p.csv")).fails();
    assert!(err.contains("must end in .svg or .png"), "{err}");
    assert_unchanged(&before, &t.snapshot(), "extensions");
}

#[test]
fn report_and_demo_folders_stay_outside_the_workspace() {
    let t = workspace();
    let before = t.snapshot();
    let ws = t.workspace();
    let experiment = |dir: &Path| {
        t.dfr()
            .args(["experiment", "mira", "--reps", "1", "--epochs", "2", "--features", "raw"])
            .arg("--report")
            .arg(dir)
    };
    let demo = |dir: &Path| t.dfr().args(["demo", "--reps", "1", "--out"]).arg(dir);
    for dir in [ws.clone(), ws.join("runs"), ws.join("report"), ws.join("catalog.sqlite")] {
        for (name, cmd) in [("experiment", experiment(&dir)), ("demo", demo(&dir))] {
            let err = cmd.fails();
            assert!(err.contains(&format!("refusing to write {}", dir.display())), "{name}: {err}");
            assert!(err.contains("inside the workspace"), "{name} {}: {err}", dir.display());
            assert_unchanged(&before, &t.snapshot(), name);
        }
    }
    // A folder around the workspace: a demo replaces its folder whole.
    for (name, cmd) in [("experiment", experiment(t.path())), ("demo", demo(t.path()))] {
        let err = cmd.fails();
        assert!(err.contains("the workspace") && err.contains("is inside it"), "{name}: {err}");
        assert_unchanged(&before, &t.snapshot(), name);
    }
    let file = t.write("report.txt", "a file");
    let err = experiment(&file).fails();
    assert!(err.contains("it is a file, not a folder"), "{err}");
    assert_eq!(std::fs::read(&file).expect("kept"), b"a file");
}
