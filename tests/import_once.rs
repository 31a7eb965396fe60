//! `dfr import` reads its input once (issue #14): standard input, `/dev/stdin`, `<(command)` and
//! FIFOs import as the file does; an empty input is refused and never replaces a dataset; the
//! bytes stored are the bytes validated, even when the input changes between the importer's two
//! passes; two `import --replace` of one name at once leave one dataset and no orphan file.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::util::{TestDir, assert_unchanged, dataset, test_dataset};

/// A small valid long CSV, and the same with one reading made infinite (which import refuses).
const GOOD: &str = "object_id,label,t,v\na,x,0,1.5\na,x,1,2\nb,y,0,3\n";
const BAD: &str = "object_id,label,t,v\na,x,0,inf\na,x,1,2\nb,y,0,3\n";

/// Runs `dfr` with `input` written to its standard input (a pipe) by another thread.
fn piped(t: &TestDir, args: &[&str], input: Vec<u8>) -> Output {
    let mut cmd = t.dfr().args(args).into_command();
    cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("start dfr");
    let mut stdin = child.stdin.take().expect("stdin");
    let writer = std::thread::spawn(move || {
        // dfr may refuse before reading (a broken pipe then is no failure of the test).
        let _ = stdin.write_all(&input);
    });
    let out = child.wait_with_output().expect("wait for dfr");
    writer.join().expect("writer thread");
    out
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn assert_ok(out: &Output, what: &str) -> String {
    assert!(out.status.success(), "{what}: {}\n{}", out.status, stderr(out));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Asserts a clean refusal (exit 1, an `error:` line, no panic); returns stderr.
fn assert_refused(out: &Output, what: &str) -> String {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(1), "{what}: {err}");
    assert!(err.starts_with("error: ") && !err.contains("panicked"), "{what}: {err}");
    err
}

fn content_hash(t: &TestDir, name: &str) -> Value {
    let list = t.dfr().args(["datasets", "--json"]).json();
    dataset(&list, name)["content_hash"].clone()
}

/// The files of `datasets/`, hidden ones included.
fn dataset_files(t: &TestDir) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(t.workspace().join("datasets"))
        .map(|d| d.filter_map(Result::ok).map(|e| e.file_name().to_string_lossy().into()).collect())
        .unwrap_or_default();
    names.sort();
    names
}

fn assert_healthy(t: &TestDir, what: &str) {
    let report = t.dfr().args(["doctor", "--json"]).json();
    assert_eq!(report["healthy"], true, "{what}: {report}");
    assert_eq!(report["problems"], serde_json::json!([]), "{what}: {report}");
}

#[test]
fn standard_input_a_pipe_and_dev_stdin_import_as_the_file_does() {
    let t = TestDir::new();
    let file = test_dataset("BasicMotions.csv");
    let bytes = std::fs::read(&file).expect("read the dataset");
    t.dfr().args(["import"]).arg(&file).ok();
    let reference = content_hash(&t, "BasicMotions");

    let out = piped(&t, &["import", "-", "--format", "csv", "--name", "BM"], bytes.clone());
    let text = assert_ok(&out, "import -");
    assert!(text.contains("imported dataset 'BM': 80 objects"), "{text}");
    assert_eq!(content_hash(&t, "BM"), reference, "stdin stores what the file holds");
    let show = t.dfr().args(["show", "BM", "--json"]).json();
    assert_eq!(show["origin"], "csv file stdin", "{show}");

    let out = piped(&t, &["import", "/dev/stdin", "--format", "csv", "--name", "BM2"], bytes);
    let text = assert_ok(&out, "import /dev/stdin");
    assert!(text.contains("imported dataset 'BM2': 80 objects"), "{text}");
    assert_eq!(content_hash(&t, "BM2"), reference);

    // `<(cat file)`: a pipe under /dev/fd, named by the shell.
    let script = "exec \"$0\" --workspace \"$1\" import <(cat \"$2\") --format csv --name BM3";
    let out = std::process::Command::new("bash")
        .args(["-c", script, env!("CARGO_BIN_EXE_dfr")])
        .arg(t.workspace())
        .arg(&file)
        .output()
        .expect("run bash");
    let text = assert_ok(&out, "import <(cat file)");
    assert!(text.contains("imported dataset 'BM3': 80 objects"), "{text}");
    assert_eq!(content_hash(&t, "BM3"), reference);

    // Each copy of the input is gone: four dataset files, no temporary one.
    let files = dataset_files(&t);
    assert_eq!(files.len(), 4, "{files:?}");
    assert!(files.iter().all(|f| !f.starts_with('.')), "{files:?}");
    assert_healthy(&t, "after the imports");
}

#[test]
fn an_empty_input_is_refused_and_never_replaces_a_dataset() {
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let before = t.snapshot();
    for input in ["-", "/dev/stdin"] {
        let args = ["import", input, "--format", "csv", "--name", "BasicMotions", "--replace"];
        let out = piped(&t, &args, Vec::new());
        let err = assert_refused(&out, input);
        assert!(err.contains("is empty"), "{input}: {err}");
        assert!(!err.contains("replaced"), "{input}: {err}");
        assert_unchanged(&before, &t.snapshot(), "an empty input leaves the old dataset");
    }
    // A header and no rows, or blank lines: refused too, nothing replaced.
    for text in ["object_id,label,t,dim_0\n", "\n\n"] {
        let args = ["import", "-", "--format", "csv", "--name", "BasicMotions", "--replace"];
        let err = assert_refused(&piped(&t, &args, text.into()), text);
        assert!(err.contains("stdin"), "the error names the input: {err}");
        assert_unchanged(&before, &t.snapshot(), "an input without rows leaves the old dataset");
    }
    let empty = t.write("empty.csv", "");
    let err = t.dfr().args(["import", "--name", "BasicMotions", "--replace"]).arg(&empty).fails();
    assert!(err.contains("empty.csv") && err.contains("is empty"), "{err}");
    assert_unchanged(&before, &t.snapshot(), "an empty file leaves the old dataset");
}

#[test]
fn standard_input_needs_a_format_and_a_name_and_bad_input_writes_nothing() {
    let t = TestDir::new();
    let out = piped(&t, &["import", "-", "--name", "S"], GOOD.into());
    let err = assert_refused(&out, "no --format");
    assert!(err.contains("standard input") && err.contains("--format"), "{err}");
    let out = piped(&t, &["import", "-", "--format", "csv"], GOOD.into());
    let err = assert_refused(&out, "no --name");
    assert!(err.contains("--name"), "{err}");
    let out = piped(&t, &["import", "-", "--format", "csv", "--name", "S"], BAD.into());
    let err = assert_refused(&out, "inf");
    assert!(err.contains("stdin:2") && err.contains("not a finite number"), "{err}");
    assert!(!err.contains(".dfr-"), "the error names the input, not its copy: {err}");
    assert!(!t.workspace().exists(), "a refused import into no workspace creates none");
}

/// Makes a FIFO at `path`.
fn mkfifo(path: &Path) {
    let made = std::process::Command::new("mkfifo").arg(path).status().expect("run mkfifo");
    assert!(made.success(), "mkfifo {}", path.display());
}

/// Waits until no process has the FIFO open for reading (an open for writing that does not
/// wait then fails with ENXIO), so that the next writer's text cannot join the first reader's.
fn wait_until_no_reader(fifo: &Path) {
    use std::os::unix::fs::OpenOptionsExt;
    let started = Instant::now();
    loop {
        match std::fs::OpenOptions::new().write(true).custom_flags(libc::O_NONBLOCK).open(fifo) {
            Err(e) if e.raw_os_error() == Some(libc::ENXIO) => return,
            Err(e) => panic!("open {}: {e}", fifo.display()),
            Ok(_) => {}
        }
        assert!(started.elapsed() < Duration::from_secs(30), "the reader never closed");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn an_input_that_changes_between_the_passes_is_stored_as_validated() {
    let t = TestDir::new();
    let good = t.write("good.csv", GOOD);
    t.dfr().args(["import", "--name", "G"]).arg(&good).ok();
    let reference = content_hash(&t, "G");

    // A FIFO whose writer hands the valid text to the first reader to open it and the text
    // with `inf` to the next: an importer that opened its input again for a second pass would
    // store the second text unchecked (an `inf` became a missing reading).
    let fifo: PathBuf = t.path().join("input");
    mkfifo(&fifo);
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            std::fs::write(&fifo, GOOD).expect("first writer");
            wait_until_no_reader(&fifo);
            std::fs::write(&fifo, BAD).expect("second writer");
        })
    };
    let out = t.dfr().args(["import", "--format", "csv", "--name", "F"]).arg(&fifo).output();
    let text = assert_ok(&out, "import a FIFO");
    assert!(text.contains("imported dataset 'F': 2 objects"), "{text}");
    assert_eq!(content_hash(&t, "F"), reference, "the FIFO is read once, as validated");
    // The second text was waiting: dfr never opened the FIFO again. Take it to end the writer.
    let mut rest = String::new();
    std::fs::File::open(&fifo).and_then(|mut f| f.read_to_string(&mut rest)).expect("read");
    assert_eq!(rest, BAD);
    writer.join().expect("writer thread");
    assert_healthy(&t, "after the FIFO import");
}

#[test]
fn the_copy_of_the_input_is_work_in_progress_then_a_leftover_the_next_process_removes() {
    let t = TestDir::new();
    t.dfr().args(["import", "--name", "G"]).arg(t.write("good.csv", GOOD)).ok();
    // An import reading a pipe that stays open: its copy is in the workspace meanwhile.
    let mut cmd = t.dfr().args(["import", "-", "--format", "csv", "--name", "P"]).into_command();
    cmd.stdin(Stdio::piped()).stdout(Stdio::null()).stderr(Stdio::null());
    let mut child = cmd.spawn().expect("start dfr");
    let mut stdin = child.stdin.take().expect("stdin");
    stdin.write_all(b"object_id,label,t,v\na,x,0,1\n").expect("write half the input");
    let spool_prefix = format!(".dfr-{}-spool-", child.id());
    let started = Instant::now();
    while !dataset_files(&t).iter().any(|f| f.starts_with(&spool_prefix)) {
        assert!(started.elapsed() < Duration::from_secs(20), "no copy: {:?}", dataset_files(&t));
        std::thread::sleep(Duration::from_millis(20));
    }
    let report = t.dfr().args(["doctor", "--json"]).json();
    let in_progress = report["in_progress"].as_array().cloned().unwrap_or_default();
    assert!(
        in_progress.iter().any(|p| p.as_str().is_some_and(|p| p.contains(&spool_prefix))),
        "doctor sees the live copy as work in progress: {report}"
    );
    assert_eq!(report["healthy"], true, "{report}");
    // Killed: the copy stays behind, and the next process to open the workspace removes it.
    child.kill().expect("kill dfr");
    child.wait().expect("wait");
    drop(stdin);
    assert!(dataset_files(&t).iter().any(|f| f.starts_with(&spool_prefix)));
    assert_healthy(&t, "after the kill");
    assert!(!dataset_files(&t).iter().any(|f| f.starts_with('.')), "{:?}", dataset_files(&t));
    assert_eq!(t.dfr().args(["datasets", "--json"]).json().as_array().map(Vec::len), Some(1));
}

#[test]
fn two_replacing_imports_of_one_name_at_once_leave_one_dataset_and_no_orphan() {
    let t = TestDir::new();
    let text = std::fs::read_to_string(test_dataset("BasicMotions.csv")).expect("read");
    // Three contents: the dataset, and two copies each with one reading changed.
    let a = t.write("a.csv", &text);
    let b = t.write("b.csv", text.replacen("0.079106", "0.079107", 1));
    let c = t.write("c.csv", text.replacen("0.079106", "0.079108", 1));
    t.dfr().args(["import", "--name", "D"]).arg(&a).ok();
    for round in 0..4 {
        let (first, second) = if round % 2 == 0 { (&b, &c) } else { (&a, &b) };
        let children: Vec<_> = [first, second]
            .into_iter()
            .map(|f| t.dfr().args(["import", "--name", "D", "--replace"]).arg(f).spawn())
            .collect();
        for child in children {
            let out = child.wait_with_output().expect("wait");
            assert_ok(&out, &format!("round {round}"));
        }
        let list = t.dfr().args(["datasets", "--json"]).json();
        let names: Vec<&str> = list
            .as_array()
            .map(|a| a.iter().filter_map(|d| d["name"].as_str()).collect())
            .unwrap_or_default();
        assert_eq!(names, ["D"], "round {round}");
        let file = dataset(&list, "D")["file"].as_str().unwrap_or_default().to_string();
        let files = dataset_files(&t);
        assert_eq!(files.len(), 1, "round {round}: one file, the catalog's {file}: {files:?}");
        assert!(file.ends_with(&files[0]), "round {round}: {file} vs {files:?}");
        assert_healthy(&t, &format!("round {round}"));
    }
}
