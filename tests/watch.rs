//! `dfr watch`: live recognition of a simulated continuous session, scored against its truth;
//! a loopback TCP stream with a malformed line; streams by recording id; bad input.

use std::io::Write as _;
use std::net::TcpListener;

use serde_json::Value;

use crate::util::TestDir;

/// One true action of a session's truth file.
struct Truth {
    start_t: f64,
    end_t: f64,
    action: String,
}

fn read_truth(text: &str) -> Vec<Truth> {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("start_t,end_t,action"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 3, "{l}");
            Truth {
                start_t: f[0].parse().expect("start_t"),
                end_t: f[1].parse().expect("end_t"),
                action: f[2].to_string(),
            }
        })
        .collect()
}

fn decisions(stdout: &str) -> Vec<Value> {
    stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect()
}

fn num(d: &Value, key: &str) -> f64 {
    d[key].as_f64().unwrap_or_else(|| panic!("{key} is not a number: {d}"))
}

/// The share of true actions whose longest-overlapping decision names them, and the mean and
/// largest delay from such an action's end to its decision — computed here, apart from dfr's
/// own scoring.
fn score(truth: &[Truth], decided: &[Value]) -> (f64, f64, f64) {
    let mut delays = Vec::new();
    for action in truth {
        let overlap =
            |d: &Value| num(d, "end_t").min(action.end_t) - num(d, "start_t").max(action.start_t);
        let best = decided
            .iter()
            .filter(|d| overlap(d) >= 0.0)
            .max_by(|a, b| overlap(a).total_cmp(&overlap(b)));
        if let Some(d) = best
            && d["action"] == action.action.as_str()
        {
            delays.push(num(d, "decided_t") - action.end_t);
        }
    }
    let correct = delays.len() as f64 / truth.len() as f64;
    let mean = delays.iter().sum::<f64>() / delays.len().max(1) as f64;
    let max = delays.iter().copied().fold(0.0, f64::max);
    (correct, mean, max)
}

#[test]
fn watch_names_the_actions_of_a_simulated_session_as_they_end() {
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira"]).ok();
    let model = t.path().join("m.json");
    t.dfr().args(["train", "mira", "--features", "dfr", "--model"]).arg(&model).ok();
    let (session, truth) = (t.path().join("s.csv"), t.path().join("truth.csv"));
    let played = t
        .dfr()
        .args(["simulate", "mira", "--stream", "--actions", "120", "--seed", "7", "--out"])
        .arg(&session)
        .arg("--truth")
        .arg(&truth)
        .ok();
    assert!(played.contains("played 120 actions"), "{played}");
    let truth = read_truth(&std::fs::read_to_string(&truth).expect("truth"));
    assert_eq!(truth.len(), 120);
    for pair in truth.windows(2) {
        assert!(pair[0].end_t < pair[1].start_t, "segments in order, apart");
    }

    let stdout =
        t.dfr().args(["watch"]).arg(&model).arg("--input").arg(&session).arg("--json").ok();
    let decided = decisions(&stdout);
    assert!((100..=180).contains(&decided.len()), "{} decisions for 120 actions", decided.len());
    for d in &decided {
        for key in ["start_t", "end_t", "decided_t", "score"] {
            num(d, key);
        }
        assert!(d["action"].is_string() && d["sure"].is_boolean(), "{d}");
        let scores = d["scores"].as_object().expect("scores");
        assert_eq!(scores.len(), 14);
        let best = scores.values().filter_map(Value::as_f64).fold(f64::MIN, f64::max);
        assert_eq!(num(d, "score"), best, "the action is the best-scored class: {d}");
        let others_low = scores
            .iter()
            .filter(|(c, _)| *c != d["action"].as_str().unwrap_or(""))
            .all(|(_, x)| x.as_f64().unwrap_or(1.0) <= 0.2);
        assert_eq!(d["sure"], num(d, "score") >= 0.8 && others_low, "b = 0.2: {d}");
        assert!(num(d, "decided_t") >= num(d, "end_t"), "decided after its window: {d}");
    }
    for pair in decided.windows(2) {
        assert!(num(&pair[1], "start_t") > num(&pair[0], "end_t"), "windows do not overlap");
    }
    let (correct, mean_delay, max_delay) = score(&truth, &decided);
    println!(
        "auto: {:.1} % named, delay {mean_delay:.2} s mean, {max_delay:.2} s max",
        100.0 * correct
    );
    // The model names 78 % of the session's actions cut at their true bounds; chance is 7 %.
    assert!(correct >= 0.55, "{:.1} % of the actions named correctly", 100.0 * correct);
    // An action is decided when the next one starts: after its idle gap (at most 1 s).
    assert!(mean_delay <= 1.0 && max_delay <= 2.0, "delay {mean_delay} s mean, {max_delay} s max");

    // The same readings through standard input give the same decisions.
    let bytes = std::fs::read(&session).expect("session");
    let mut child =
        t.dfr().args(["watch"]).arg(&model).args(["--json", "--input", "-"]).into_command();
    child.stdin(std::process::Stdio::piped()).stdout(std::process::Stdio::piped());
    let mut child = child.spawn().expect("start dfr watch");
    let mut stdin = child.stdin.take().expect("stdin");
    // Written from another thread while this one reads the decisions, so that neither pipe
    // fills up waiting for the other.
    let writer = std::thread::spawn(move || stdin.write_all(&bytes).expect("write readings"));
    let out = child.wait_with_output().expect("dfr watch ends");
    writer.join().expect("the writer ends");
    assert!(out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stdout), stdout, "stdin and file agree");

    // A fixed window cuts every N readings, whatever the actions.
    let text = std::fs::read_to_string(&session).expect("session");
    let readings = text.lines().count() - 1;
    let fixed = decisions(
        &t.dfr()
            .args(["watch"])
            .arg(&model)
            .arg("--input")
            .arg(&session)
            .args(["--json", "--window", "40"])
            .ok(),
    );
    assert_eq!(fixed.len(), readings / 40 + usize::from(readings % 40 >= 2));
    assert!(fixed[..fixed.len() - 1].iter().all(|d| d["readings"] == 40 && d["cut"] == "full"));
    let (fixed_correct, _, _) = score(&truth, &fixed);
    println!("window 40: {:.1} % named", 100.0 * fixed_correct);
    assert!(fixed_correct < correct, "auto {correct} beats a fixed window {fixed_correct}");
}

/// A quick model: raw features of 3 recordings per action, a few epochs.
fn quick_model(t: &TestDir) -> std::path::PathBuf {
    t.dfr().args(["simulate", "mira", "--reps", "3"]).ok();
    let model = t.path().join("m.json");
    t.dfr()
        .args(["train", "mira", "--features", "raw", "--epochs", "5", "--model"])
        .arg(&model)
        .ok();
    model
}

#[test]
fn watch_reads_a_loopback_tcp_stream_and_skips_a_malformed_line() {
    let t = TestDir::new();
    let model = quick_model(&t);
    let (session, truth) = (t.path().join("s.csv"), t.path().join("truth.csv"));
    t.dfr()
        .args(["simulate", "mira", "--stream", "--actions", "3", "--out"])
        .arg(&session)
        .arg("--truth")
        .arg(&truth)
        .ok();
    let text = std::fs::read_to_string(&session).expect("session");
    let lines: Vec<&str> = text.lines().take(61).collect();
    assert_eq!(lines.len(), 61, "a header and 60 readings");

    let listener = TcpListener::bind("127.0.0.1:0").expect("bind a loopback port");
    let port = listener.local_addr().expect("address").port();
    let child = t
        .dfr()
        .args(["watch"])
        .arg(&model)
        .args(["--json", "--window", "20", "--input", &format!("tcp://127.0.0.1:{port}")])
        .spawn();
    let (mut socket, _) = listener.accept().expect("dfr watch connects");
    for (i, line) in lines.iter().enumerate() {
        writeln!(socket, "{line}").expect("send");
        if i == 30 {
            // Line 32 of the stream: a reading cut short.
            writeln!(socket, "3.05,0.1,0.2").expect("send");
        }
        if i == 40 {
            // Line 43: bytes that are no text.
            socket.write_all(b"\xff\xfe,1\n").expect("send");
        }
    }
    drop(socket);
    let out = child.wait_with_output().expect("dfr watch ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("line 32: 3 fields, the header has 13 (skipped)"), "{stderr}");
    assert!(stderr.contains("line 43: not UTF-8 text (skipped)"), "{stderr}");
    assert!(stderr.contains("60 readings (2 lines skipped): 3 decisions"), "{stderr}");
    let decided = decisions(&String::from_utf8_lossy(&out.stdout));
    let spans: Vec<(f64, f64)> =
        decided.iter().map(|d| (num(d, "start_t"), num(d, "end_t"))).collect();
    assert_eq!(spans, [(0.0, 1.9), (2.0, 3.9), (4.0, 5.9)], "the stream went on past the bad line");
}

#[test]
fn watch_keeps_one_stream_per_recording_id() {
    let t = TestDir::new();
    let model = quick_model(&t);
    let recordings = t.path().join("r.csv");
    // 70 recordings: more than the 64 streams kept at once, so the oldest are decided as new
    // ones come.
    t.dfr().args(["simulate", "mira", "--reps", "5", "--seed", "9", "--out"]).arg(&recordings).ok();
    let stdout = t
        .dfr()
        .args(["watch"])
        .arg(&model)
        .arg("--input")
        .arg(&recordings)
        .args(["--json", "--window", "1000"])
        .ok();
    let decided = decisions(&stdout);
    let streams: Vec<&str> = decided.iter().filter_map(|d| d["stream"].as_str()).collect();
    assert_eq!(streams.len(), 70, "{stdout}");
    assert_eq!(streams[0], "turn_left-00");
    assert_eq!(streams[13], "touch-00");
    assert_eq!(streams[69], "touch-04");
    assert!(decided.iter().all(|d| d["cut"] == "end" && num(d, "start_t") == 0.0));
    // Each recording's window is the recording: dfr predict's pipeline gives the same scores.
    let predicted = t
        .dfr()
        .args(["predict"])
        .arg(&model)
        .arg(&recordings)
        .args(["--discrete=gripper:open,closed", "--discrete=ir_beam:clear,blocked"])
        .args(["--discrete=touch:none,contact", "--json"])
        .json();
    let predicted = predicted.as_array().expect("an array");
    assert_eq!(predicted.len(), 70);
    for (d, p) in decided.iter().zip(predicted) {
        assert_eq!(d["stream"], p["object_id"]);
        assert_eq!(d["action"], p["predicted"]);
        assert_eq!(d["scores"], p["scores"], "{}", p["object_id"]);
    }
}

#[test]
fn watch_refuses_what_the_model_cannot_read() {
    let t = TestDir::new();
    let model = quick_model(&t);
    let bad = t.write("bad.csv", "t,wheel_left_mps\n0,0.1\n");
    let e = t.dfr().args(["watch"]).arg(&model).arg("--input").arg(&bad).fails();
    assert!(e.contains("line 1: the model reads sensor 'wheel_right_mps'"), "{e}");
    for window in ["1", "x"] {
        let e =
            t.dfr().args(["watch"]).arg(&model).args(["--input", "-", "--window", window]).fails();
        assert!(e.contains("--window"), "{e}");
    }
    let e = t.dfr().args(["watch"]).arg(&model).args(["--input", "tcp://192.0.2.1:7000"]).fails();
    assert!(e.contains("loopback"), "{e}");
    // A reader that stops after the first decision ends dfr watch quietly.
    let (session, truth) = (t.path().join("s.csv"), t.path().join("truth.csv"));
    t.dfr()
        .args(["simulate", "mira", "--stream", "--actions", "40", "--out"])
        .arg(&session)
        .arg("--truth")
        .arg(&truth)
        .ok();
    let mut child =
        t.dfr().args(["watch"]).arg(&model).arg("--input").arg(&session).arg("--json").spawn();
    let mut first = String::new();
    let stdout = child.stdout.take().expect("stdout");
    std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut first).expect("a line");
    assert!(first.contains("\"action\""), "{first}");
    let out = child.wait_with_output().expect("dfr watch ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !stderr.contains("error"), "{stderr}");

    let e = t.dfr().args(["simulate", "mira", "--stream", "--out", "-"]).fails();
    assert!(e.contains("--truth"), "{e}");
    assert!(!t.path().join("-").exists());
}
