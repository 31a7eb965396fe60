//! Feedback on the command line (issue #13, item 5): `-v` says what each step of a long
//! command did, log lines carry no colour codes into a pipe, a reader that closes the pipe
//! early (`| head`) ends `dfr` quietly — exit 0, no panic, no hang — even with `-vv` logging
//! into the same pipe, and `dfr completions` / `dfr man` print what shells and `man` read.

use std::io::{BufRead as _, BufReader, Read as _};
use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::util::{TestCommand, TestDir, plugin_build_dir};

/// Far longer than any of these commands takes; only a hang reaches it.
const HANG: Duration = Duration::from_secs(120);

/// How the reader of the pipe stops reading.
#[derive(Clone, Copy, Debug)]
enum Reader {
    /// After this many lines (`| head -N`).
    Lines(usize),
    /// After this many bytes (`| head -c N`).
    Bytes(usize),
}

/// Runs `cmd` with stdout and stderr on one pipe (`2>&1 | head`, or stdout alone when
/// `with_stderr` is false), stops reading as `reader` says and closes the pipe, then waits for
/// `dfr` to end. Returns what was read and the exit status; fails on a hang.
fn through_head(
    cmd: TestCommand,
    with_stderr: bool,
    reader: Reader,
) -> (String, std::process::ExitStatus) {
    let (pipe_out, pipe_in) = std::io::pipe().expect("a pipe");
    let mut cmd = cmd.into_command();
    cmd.stdin(Stdio::null()).stdout(pipe_in.try_clone().expect("clone the pipe"));
    if with_stderr {
        cmd.stderr(pipe_in);
    } else {
        cmd.stderr(Stdio::null());
        drop(pipe_in);
    }
    let description = format!("{cmd:?}");
    let mut child = cmd.spawn().expect("start dfr");
    // The command holds our copies of the write end: drop them so that EOF can come.
    drop(cmd);
    let mut read = String::new();
    let mut pipe = BufReader::new(pipe_out);
    match reader {
        Reader::Lines(n) => {
            for _ in 0..n {
                let mut line = String::new();
                if pipe.read_line(&mut line).unwrap_or(0) == 0 {
                    break;
                }
                read.push_str(&line);
            }
        }
        Reader::Bytes(n) => {
            let mut buf = vec![0; n];
            let got = pipe.read(&mut buf).unwrap_or(0);
            read.push_str(&String::from_utf8_lossy(&buf[..got]));
        }
    }
    drop(pipe);
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for dfr") {
            break status;
        }
        if started.elapsed() > HANG {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{description} hung after its reader closed the pipe (read: {read:?})");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    (read, status)
}

/// A workspace with the simulated robot imported and mined (run 1).
fn mined() -> TestDir {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "1"]).ok();
    t.dfr().args(["mine", "mira"]).ok();
    t
}

#[test]
fn a_reader_closing_the_pipe_early_ends_dfr_quietly_even_with_debug_logs_in_it() {
    let t = mined();
    // The old failures (a panic with 101, or a catalog worker thread dead on a log line and
    // the main thread waiting on it forever) depended on which thread wrote first after the
    // pipe closed: each case runs several times.
    let cases: [(&[&str], bool, Reader); 5] = [
        (&["-vv", "datasets"], true, Reader::Lines(1)),
        (&["-vv", "trends", "1"], true, Reader::Lines(2)),
        (&["-vv", "trends", "1", "--level", "object"], true, Reader::Lines(2)),
        (&["datasets", "--json"], false, Reader::Bytes(10)),
        (&["trends", "1", "--json"], false, Reader::Bytes(10)),
    ];
    for (args, with_stderr, reader) in cases {
        for attempt in 0..8 {
            let (read, status) = through_head(t.dfr().args(args), with_stderr, reader);
            assert!(!read.is_empty(), "{args:?}: something was printed before the pipe closed");
            assert!(
                status.success(),
                "{args:?} (attempt {attempt}): ends with exit 0 when its reader goes, got {status}"
            );
        }
    }
    // The workspace is still sound and the run still there afterwards.
    let runs = t.dfr().args(["sql", "SELECT status FROM runs WHERE id = 1", "--json"]).json();
    assert_eq!(runs[0]["status"], "done", "{runs}");
}

#[test]
fn verbose_logs_one_plain_line_per_step_on_stderr() {
    plugin_build_dir();
    let t = TestDir::new();
    let data = t.write(
        "robots.csv",
        "object_id,label,t,x,y\n\
         a,up,0,1,2\na,up,1,2,3\na,up,2,3,5\n\
         b,down,0,3,1\nb,down,1,2,1\nb,down,2,1,0\n\
         c,up,0,1,1\nc,up,1,3,2\nc,up,2,4,4\n",
    );

    // Quiet by default: only the result, on stdout.
    let out = t.dfr().args(["import"]).arg(&data).output();
    assert!(out.status.success());
    assert!(out.stderr.is_empty(), "no log without -v: {}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("imported dataset 'robots'"));

    let out = t.dfr().args(["-v", "import", "--name", "again"]).arg(&data).output();
    assert!(out.status.success());
    let log = String::from_utf8(out.stderr).expect("UTF-8");
    assert!(!log.contains("\x1b["), "no colour codes into a pipe:\n{log}");
    let info: Vec<&str> = log.lines().filter(|l| l.contains(" INFO ")).collect();
    for step in ["reading ", "validated ", "stored dataset 'again'"] {
        assert!(info.iter().any(|l| l.contains(step)), "a line for '{step}' in:\n{log}");
    }
    assert!(info.iter().any(|l| l.contains("3 objects, 2 sensors")), "counts:\n{log}");
    assert!(info.iter().any(|l| l.contains("3 objects, 9 readings")), "counts:\n{log}");
    // NO_COLOR changes nothing off a terminal, and nothing is coloured with it anywhere.
    let out = t.dfr().args(["-v", "datasets"]).env("NO_COLOR", "1").output();
    assert!(!String::from_utf8_lossy(&out.stderr).contains("\x1b["));

    let out = t.dfr().args(["-v", "mine", "again", "--timepoints", "3"]).output();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let log = String::from_utf8(out.stderr).expect("UTF-8");
    assert!(!log.contains("\x1b["), "no colour codes into a pipe:\n{log}");
    for step in [
        "fitted the normalise stage on 'again'",
        "mining 3 objects × 1 pairs × 3 time points",
        "(6 trend rows summarised,",
        "summaries.parquet (",
    ] {
        assert!(log.lines().any(|l| l.contains(" INFO ") && l.contains(step)), "'{step}':\n{log}");
    }
}

#[test]
fn verbose_experiment_logs_each_finished_fit() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "2"]).ok();
    let out = t
        .dfr()
        .args(["-v", "experiment", "mira", "--reps", "2", "--features", "raw,pca"])
        .args(["--epochs", "20", "--json"])
        .output();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let log = String::from_utf8(out.stderr).expect("UTF-8");
    let study: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    for set in ["raw", "pca"] {
        for seed in 0..2 {
            let line = log
                .lines()
                .find(|l| l.contains(&format!("fitted {set} seed {seed} (")))
                .unwrap_or_else(|| panic!("a line for {set} seed {seed}:\n{log}"));
            // The line's accuracy is that repetition's, as the JSON reports it.
            let accuracy = study["results"][set]["repetitions"][seed]["accuracy"]
                .as_f64()
                .expect("a repetition's accuracy");
            assert!(
                line.contains(&format!("accuracy {:.1} %", 100.0 * accuracy)),
                "{line} vs {accuracy}"
            );
            assert!(line.contains(" of 4)"), "{line}");
        }
    }
    assert!(!log.contains("\x1b["), "no colour codes into a pipe:\n{log}");
}

#[test]
fn completions_and_the_man_page_are_printed_for_shells_and_man() {
    let t = TestDir::new();
    let bash = t.dfr_bare().args(["completions", "bash"]).ok();
    assert!(bash.contains("_dfr()") && bash.contains("complete -F _dfr"), "{bash}");
    // Every subcommand can be completed, the new ones too.
    for sub in ["import", "mine", "trends", "experiment", "completions"] {
        assert!(bash.contains(sub), "bash completes '{sub}'");
    }
    let zsh = t.dfr_bare().args(["completions", "zsh"]).ok();
    assert!(zsh.starts_with("#compdef dfr"), "{}", &zsh[..zsh.len().min(200)]);
    let fish = t.dfr_bare().args(["completions", "fish"]).ok();
    assert!(fish.contains("complete -c dfr"), "{}", &fish[..fish.len().min(200)]);
    let err = t.dfr_bare().args(["completions", "tcsh"]).output();
    assert_eq!(err.status.code(), Some(2), "an unknown shell is a usage error");

    let man = t.dfr_bare().arg("man").ok();
    assert!(man.contains(".TH dfr 1"), "{}", &man[..man.len().min(300)]);
    assert!(man.contains("experiment") && man.contains("\\-\\-workspace"), "subcommands, options");
    // Nothing is written anywhere: no workspace appears.
    assert!(!t.workspace().exists() && !t.path().join("dfr-workspace").exists());
    // A completion script cut short by its reader is not an error either.
    let (read, status) =
        through_head(t.dfr_bare().args(["completions", "bash"]), true, Reader::Lines(1));
    assert!(read.starts_with("_dfr()") && status.success(), "{read:?} {status}");
}
