//! `dfr serve`: the real server on a free loopback port over a workspace with a mined run and a
//! study report. Every API endpoint's answer is checked against the CLI's `--json` (the same
//! rows), bad parameters against the CLI's errors (a 400 with the same message), the workspace
//! is unchanged afterwards, and the pages are loaded in headless Chromium and checked through
//! their DOM (and screenshotted: `DFR_SERVE_SCREENSHOTS=DIR` keeps the pictures).

use std::collections::BTreeMap;
use std::io::{BufRead as _, BufReader, Read as _, Write as _};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::Duration;

use serde_json::Value;

use crate::util::{TestDir, assert_unchanged, plugin_build_dir};

/// A running `dfr serve`, stopped (SIGTERM, then waited for) when dropped.
struct Server {
    child: Child,
    addr: String,
}

impl Server {
    /// Starts `dfr serve --port 0 ARGS…` and reads its address from the first line it prints.
    fn start(t: &TestDir, args: &[&str]) -> Server {
        let mut child = t.dfr().args(["serve", "--port", "0"]).args(args).spawn();
        let mut first = String::new();
        let stdout = child.stdout.take().expect("piped stdout");
        BufReader::new(stdout).read_line(&mut first).expect("read the first line");
        let Some(addr) = first.trim().strip_prefix("listening on http://") else {
            let mut stderr = String::new();
            child.stderr.take().expect("piped").read_to_string(&mut stderr).expect("read");
            let _ = child.wait();
            panic!("dfr serve printed {first:?}; stderr:\n{stderr}");
        };
        assert!(addr.starts_with("127.0.0.1:"), "bound to loopback by default: {addr}");
        Server { addr: addr.to_string(), child }
    }

    /// GET `path`: the status and the body.
    fn get(&self, path: &str) -> (u16, String) {
        self.request("GET", path)
    }

    fn request(&self, method: &str, path: &str) -> (u16, String) {
        let mut stream = TcpStream::connect(&self.addr).expect("connect to dfr serve");
        stream.set_read_timeout(Some(Duration::from_secs(60))).expect("a timeout");
        write!(stream, "{method} {path} HTTP/1.0\r\nHost: {}\r\n\r\n", self.addr).expect("send");
        let mut raw = Vec::new();
        stream.read_to_end(&mut raw).expect("read the answer");
        let text = String::from_utf8(raw).expect("UTF-8");
        let (head, body) = text.split_once("\r\n\r\n").expect("headers and body");
        let status = head.split(' ').nth(1).and_then(|s| s.parse().ok()).expect("a status");
        (status, body.to_string())
    }

    /// GET `path`, expecting 200 and JSON.
    fn json(&self, path: &str) -> Value {
        let (status, body) = self.get(path);
        assert_eq!(status, 200, "GET {path}: {body}");
        serde_json::from_str(&body).unwrap_or_else(|e| panic!("GET {path}: not JSON ({e}): {body}"))
    }

    /// GET `path`, expecting `status` and `{"error": …}`; returns the message.
    fn refused(&self, path: &str, status: u16) -> String {
        let (got, body) = self.get(path);
        assert_eq!(got, status, "GET {path}: {body}");
        let v: Value = serde_json::from_str(&body).expect("a JSON error");
        v["error"].as_str().expect("an error message").to_string()
    }

    /// Stops the server as a user would (SIGTERM): it closes the catalog and exits 0.
    fn stop(mut self) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let status = self.child.wait().expect("wait for dfr serve");
        assert!(status.success(), "dfr serve ended with {status}");
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A workspace with `dfr simulate mira --reps 4` mined (run 1), and a study report of it in
/// `study1` beside the workspace.
fn explored() -> TestDir {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "4"]).ok();
    t.dfr().args(["mine", "mira"]).ok();
    let report = t.path().join("study1");
    t.dfr()
        .args(["experiment", "mira", "--reps", "2", "--features", "raw,dfr", "--report"])
        .arg(&report)
        .ok();
    t
}

/// The CLI's error for `args` without its `error: ` prefix.
fn cli_error(t: &TestDir, args: &[&str]) -> String {
    let stderr = t.dfr().args(args).fails();
    stderr.trim().strip_prefix("error: ").expect("an error line").to_string()
}

fn rows(v: &Value) -> &Vec<Value> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}"))
}

#[test]
fn the_api_answers_what_the_cli_prints_and_refuses_what_it_refuses() {
    let t = explored();
    let before = t.snapshot();
    let study = t.path().join("study1").display().to_string();
    let server = Server::start(&t, &["--report", &study]);

    // Listings: the same rows as the CLI's --json.
    assert_eq!(server.json("/api/datasets"), t.dfr().args(["datasets", "--json"]).json());
    assert_eq!(server.json("/api/datasets/mira"), t.dfr().args(["show", "mira", "--json"]).json());
    let runs = t.dfr().args(["runs", "--json"]).json();
    assert_eq!(server.json("/api/runs"), runs);
    assert_eq!(server.json("/api/runs/1"), runs[0]);
    assert_eq!(runs[0]["output"], "trends");

    // Trend queries: each the same rows as `dfr trends 1 … --json`.
    let all = t.dfr().args(["trends", "1", "--json"]).json();
    assert_eq!(rows(&all).len(), 14 * 66, "14 classes × 66 pairs");
    let strongest = &rows(&all)[0];
    let (class, a, b) = (
        strongest["class"].as_str().expect("a class"),
        strongest["a"].as_str().expect("a"),
        strongest["b"].as_str().expect("b"),
    );
    let peak = strongest["peak_t"].as_i64().expect("a peak");
    let pair = format!("{a},{b}");
    let peak_text = peak.to_string();
    let reversed = format!("{b},{a}");
    let queries: Vec<(String, Vec<&str>)> = vec![
        (String::new(), vec![]),
        ("?class=&peak_at=&pair=&top=&min_support=&level=".to_string(), vec![]),
        (format!("?class={class}&peak_at={peak}"), vec!["--class", class, "--peak-at", &peak_text]),
        (format!("?pair={pair}"), vec!["--pair", &pair]),
        (format!("?pair={b},{a}&top=3"), vec!["--pair", &reversed, "--top", "3"]),
        (
            format!("?class={class}&top=5&min_support=0.5"),
            vec!["--class", class, "--top", "5", "--min-support", "0.5"],
        ),
        (
            format!("?level=object&class={class}&pair={pair}"),
            vec!["--level", "object", "--class", class, "--pair", &pair],
        ),
        (
            format!("?level=object&peak_at={peak}&top=7"),
            vec!["--level", "object", "--peak-at", &peak_text, "--top", "7"],
        ),
    ];
    for (query, args) in &queries {
        let cli = t.dfr().args(["trends", "1", "--json"]).args(args).json();
        assert!(!rows(&cli).is_empty(), "{args:?} finds trends");
        assert_eq!(server.json(&format!("/api/runs/1/trends{query}")), cli, "{query}");
    }

    // The peak map: per (class, t), the pairs whose class trend peaks there and their support.
    let map = server.json("/api/runs/1/peaks");
    let mut expected: BTreeMap<(String, i64), (i64, f64)> = BTreeMap::new();
    for r in rows(&all) {
        let Some(t) = r["peak_t"].as_i64() else { continue };
        let key = (r["class"].as_str().expect("class").to_string(), t);
        let cell = expected.entry(key).or_default();
        cell.0 += 1;
        cell.1 += r["support"].as_f64().expect("support");
    }
    let cells = rows(&map["cells"]);
    assert_eq!(cells.len(), expected.len());
    for c in cells {
        let key = (c["class"].as_str().expect("class").to_string(), c["t"].as_i64().expect("t"));
        let (pairs, weight) = expected[&key];
        assert_eq!(c["pairs"].as_i64(), Some(pairs), "{key:?}");
        assert!((c["weight"].as_f64().expect("weight") - weight).abs() < 1e-9, "{key:?}");
    }
    let classes: Vec<&str> = rows(&map["classes"]).iter().filter_map(Value::as_str).collect();
    assert_eq!(classes.len(), 14);
    assert!(classes.contains(&class));
    assert_eq!(map["last_t"], 9, "T = 10 time points: t = 1…9");
    assert_eq!(map["value_label"], "dFr");

    // One pair's object trends: each object's curve peaks where its summary says.
    let curves = server.json(&format!("/api/runs/1/curves?pair={b},{a}&class={class}"));
    assert_eq!((curves["a"].as_str(), curves["b"].as_str()), (Some(a), Some(b)), "as stored");
    let summaries = t
        .dfr()
        .args(["trends", "1", "--level", "object", "--class", class, "--pair", &pair, "--json"])
        .json();
    let curve_list = rows(&curves["curves"]);
    assert_eq!(curve_list.len(), rows(&summaries).len());
    assert_eq!(curve_list.len(), 4, "--reps 4: four objects per class");
    for s in rows(&summaries) {
        let c = curve_list.iter().find(|c| c["object_id"] == s["object_id"]).expect("its curve");
        let values: Vec<f64> =
            rows(&c["values"]).iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect();
        let (at, v) = values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .fold((0, 0.0f64), |best, (i, v)| if v.abs() > best.1.abs() { (i, *v) } else { best });
        assert_eq!(Some(at as i64 + 1), s["peak_t"].as_i64(), "{}", s["object_id"]);
        assert!((v - s["peak_value"].as_f64().expect("a value")).abs() < 1e-12);
    }
    let limited = server.json(&format!("/api/runs/1/curves?pair={pair}&limit=1"));
    assert_eq!(rows(&limited["curves"]).len(), 14, "one per class");
    assert_eq!(limited["objects"], 56);
    assert_eq!(limited["truncated"], true);

    // An object: its raw readings (as the simulator wrote them) beside its trend.
    let object = curve_list[0]["object_id"].as_str().expect("an id");
    let view = server.json(&format!("/api/runs/1/objects/{object}?pair={pair}"));
    assert_eq!(view["class"], class);
    assert_eq!(view["dataset"], "mira");
    assert_eq!(view["trends"][0], curve_list[0]["values"]);
    assert_eq!(view["pairs"], serde_json::json!([pair]));
    let csv = t.path().join("mira.csv");
    t.dfr().args(["simulate", "mira", "--reps", "4", "--out"]).arg(&csv).ok();
    let text = std::fs::read_to_string(&csv).expect("the CSV");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let mine: Vec<Vec<&str>> =
        lines.map(|l| l.split(',').collect::<Vec<_>>()).filter(|r| r[0] == object).collect();
    assert_eq!(rows(&view["t"]).len(), mine.len(), "one reading per row of the CSV");
    let mut compared = 0;
    for sensor in rows(&view["sensors"]).iter().filter(|s| s["kind"] == "continuous") {
        let col = header.iter().position(|h| *h == sensor["sensor"]).expect("its column");
        for (row, v) in mine.iter().zip(rows(&sensor["values"])) {
            match (row[col].parse::<f64>(), v.as_f64()) {
                (Ok(x), Some(y)) => assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0)),
                (Err(_), None) => {}
                other => panic!("{}: {other:?}", sensor["sensor"]),
            }
            compared += 1;
        }
    }
    assert!(compared > 50, "compared {compared} readings");
    let every = server.json(&format!("/api/runs/1/objects/{object}"));
    assert_eq!(rows(&every["pairs"]).len(), 66, "every pair of the run");

    // The study report the workspace holds.
    let reports = server.json("/api/reports");
    assert_eq!(rows(&reports).len(), 1);
    assert_eq!(reports[0]["name"], "study1");
    let report = server.json("/api/reports/study1");
    let dir = t.path().join("study1");
    let results: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("results.json")).expect("results.json"),
    )
    .expect("JSON");
    assert_eq!(report["results"], results);
    assert!(results["results"]["dfr"]["accuracy_mean"].is_number(), "{results}");
    assert_eq!(
        report["markdown"].as_str(),
        Some(std::fs::read_to_string(dir.join("report.md")).expect("report.md").as_str())
    );
    let figure = rows(&report["figures"])[0].as_str().expect("a figure").to_string();
    let (status, svg) = server.get(&format!("/api/reports/study1/figures/{figure}"));
    assert_eq!(status, 200);
    assert_eq!(svg, std::fs::read_to_string(dir.join("plots").join(&figure)).expect("the figure"));

    // Refusals: the CLI's messages, as a 400; unknown paths a 404; nothing but GET.
    for (query, args) in [
        ("?class=nosuch", vec!["--class", "nosuch"]),
        ("?pair=lift_m,nosuch", vec!["--pair", "lift_m,nosuch"]),
        ("?pair=lift_m", vec!["--pair", "lift_m"]),
        ("?peak_at=60", vec!["--peak-at", "60"]),
    ] {
        let mut cli = vec!["trends", "1"];
        cli.extend(args);
        let message = server.refused(&format!("/api/runs/1/trends{query}"), 400);
        assert_eq!(message, cli_error(&t, &cli), "{query}");
    }
    assert_eq!(server.refused("/api/runs/99/trends", 400), cli_error(&t, &["trends", "99"]));
    assert_eq!(server.refused("/api/runs/99/peaks", 400), cli_error(&t, &["trends", "99"]));
    let e = server.refused("/api/runs/1/trends?peak_at=six", 400);
    assert_eq!(e, "peak_at 'six': not an integer");
    let e = server.refused("/api/runs/1/trends?level=pair", 400);
    assert_eq!(e, "level 'pair': class or object");
    let e = server.refused("/api/runs/1/trends?clas=lift", 400);
    assert!(e.starts_with("unknown parameter 'clas' (parameters: class, peak_at"), "{e}");
    assert_eq!(server.refused("/api/runs/one/peaks", 400), "run id 'one' is not a number");
    assert_eq!(server.refused("/api/runs/1/curves", 400), "give pair=A,B");
    let e = server.refused("/api/runs/1/objects/nosuch", 400);
    assert_eq!(e, "run 1: its dataset 'mira' has no object 'nosuch'");
    assert!(server.refused("/api/datasets/nosuch", 400).contains("no dataset named 'nosuch'"));
    // Names are compared with listings, never made into paths.
    let e = server.refused("/api/reports/..%2Fcatalog.sqlite", 400);
    assert_eq!(e, "no report '../catalog.sqlite' (reports: study1)");
    let e = server.refused("/api/reports/study1/figures/..%2F..%2Fcatalog.sqlite", 400);
    assert!(e.starts_with("report 'study1' has no figure '../../catalog.sqlite'"), "{e}");
    assert_eq!(server.refused("/api/nosuch", 404), "no endpoint /api/nosuch");
    assert_eq!(server.get("/catalog.sqlite").0, 404);
    assert_eq!(server.get("/assets/../catalog.sqlite").0, 404);
    assert_eq!(server.request("POST", "/api/runs").0, 405);
    assert_eq!(server.request("DELETE", "/api/runs/1").0, 405);

    // The embedded assets.
    let (status, js) = server.get("/assets/app.js");
    assert_eq!(status, 200);
    assert!(js.contains("async function peakPage"));

    // Read-only: the workspace is as it was.
    server.stop();
    assert_unchanged(&before, &t.snapshot(), "dfr serve");
}

#[test]
fn serving_refuses_what_it_must() {
    plugin_build_dir();
    let t = TestDir::new();
    let e = t.dfr().args(["serve", "--port", "0"]).fails();
    assert!(e.contains("has no catalog: nothing to serve"), "{e}");
    assert!(!t.workspace().exists(), "serving creates no workspace");
    t.dfr().args(["simulate", "mira", "--reps", "1"]).ok();
    let not_report = t.path().display().to_string();
    let e = t.dfr().args(["serve", "--port", "0", "--report", &not_report]).fails();
    assert!(e.contains("is not a study report"), "{e}");
    let e = t.dfr().args(["serve", "--port", "0", "--bind", "not-an-address"]).output();
    assert_eq!(e.status.code(), Some(2), "clap refuses it");
    // A port already taken is an error naming the address.
    let server = Server::start(&t, &[]);
    let port = server.addr.rsplit(':').next().expect("a port").to_string();
    let e = t.dfr().args(["serve", "--port", &port]).fails();
    assert!(e.contains(&format!("cannot listen on 127.0.0.1:{port}")), "{e}");
    server.stop();
}

/// Headless Chromium, as Debian packages it.
const CHROMIUM: &str = "/usr/bin/chromium";

/// Loads `url` in headless Chromium (scripts run for up to 5 s of virtual time) and returns
/// the DOM; with `screenshot` (a file and a window height), saves the page 1200 pixels wide
/// as a PNG there instead.
fn chromium(url: &str, profile: &Path, screenshot: Option<(&Path, u32)>) -> String {
    assert!(
        Path::new(CHROMIUM).is_file(),
        "{CHROMIUM} is missing: `apt-get install chromium` (.ci/run installs it)"
    );
    let mut cmd = Command::new(CHROMIUM);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--hide-scrollbars",
        "--virtual-time-budget=5000",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    match screenshot {
        Some((png, height)) => {
            cmd.arg(format!("--screenshot={}", png.display()));
            cmd.arg(format!("--window-size=1200,{height}"))
        }
        None => cmd.arg("--dump-dom"),
    };
    let out = cmd.arg(url).output().expect("run chromium");
    assert!(out.status.success(), "chromium {url}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).to_string()
}

/// How many times `needle` occurs in `text`.
fn count(text: &str, needle: &str) -> usize {
    text.matches(needle).count()
}

#[test]
fn the_pages_show_the_peak_map_and_the_trends_in_a_browser() {
    let t = explored();
    let study = t.path().join("study1").display().to_string();
    let server = Server::start(&t, &["--report", &study]);
    let base = format!("http://{}", server.addr);
    let profile = t.path().join("chromium-profile");
    let shots: PathBuf = std::env::var_os("DFR_SERVE_SCREENSHOTS")
        .map_or_else(|| t.path().join("shots"), PathBuf::from);
    std::fs::create_dir_all(&shots).expect("a folder for screenshots");
    let page = |path: &str, name: &str, height: u32| -> String {
        let url = format!("{base}{path}");
        let dom = chromium(&url, &profile, None);
        let png = shots.join(format!("serve-{name}.png"));
        chromium(&url, &profile, Some((&png, height)));
        let bytes = std::fs::read(&png).expect("a screenshot");
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000, "{name}: a picture");
        assert!(dom.contains("data-ready=\"1\""), "{path} rendered without an error:\n{dom}");
        dom
    };

    // Home: the datasets and runs the CLI lists.
    let dom = page("/", "home", 600);
    assert!(dom.contains("data-dataset=\"mira\""), "{dom}");
    assert_eq!(count(&dom, "data-run=\""), rows(&t.dfr().args(["runs", "--json"]).json()).len());
    assert!(dom.contains("href=\"/reports/study1\""));

    // The peak map, a cell chosen: 14 × 9 cells, each the count the CLI finds; the pairs listed.
    let all = t.dfr().args(["trends", "1", "--json"]).json();
    let strongest = &rows(&all)[0];
    let class = strongest["class"].as_str().expect("a class");
    let peak = strongest["peak_t"].as_i64().expect("a peak");
    let dom = page(&format!("/runs/1?class={class}&t={peak}"), "peakmap", 800);
    assert_eq!(count(&dom, "<td class=\"cell"), 14 * 9, "{dom}");
    let peaking = t
        .dfr()
        .args(["trends", "1", "--class", class, "--peak-at", &peak.to_string(), "--json"])
        .json();
    let cell =
        format!("data-class=\"{class}\" data-t=\"{peak}\" data-pairs=\"{}\"", rows(&peaking).len());
    assert!(dom.contains(&cell), "{cell} in\n{dom}");
    assert!(dom.contains("selected"), "the cell is selected");
    for r in rows(&peaking) {
        let pair = format!(
            "data-pair=\"{},{}\"",
            r["a"].as_str().expect("a"),
            r["b"].as_str().expect("b")
        );
        assert!(dom.contains(&pair), "{pair} listed");
    }
    assert_eq!(count(&dom, "data-pair=\""), rows(&peaking).len());

    // The trend view of one (class, pair): four objects' trends and the mean, its peak labelled.
    let (a, b) = (strongest["a"].as_str().expect("a"), strongest["b"].as_str().expect("b"));
    let dom = page(&format!("/runs/1/trend?class={class}&pair={a},{b}"), "trend", 640);
    assert!(dom.contains("id=\"trend\""), "{dom}");
    assert_eq!(count(&dom, "class=\"object\""), 4, "one line per object");
    assert!(dom.contains(&format!("class=\"mean\" data-name=\"{class} mean\"")), "{dom}");
    assert!(dom.contains(&format!("data-peak-t=\"{peak}\"")));
    let value = strongest["peak_value"].as_f64().expect("a value");
    assert!(dom.contains(&format!("peak t = {peak}, {value:.3}")), "the peak's label in\n{dom}");
    assert_eq!(count(&dom, "data-object=\""), 4, "a toggle per object");

    // The K strongest pairs of the class: the CLI's top 3, each its mean trend.
    let dom = page(&format!("/runs/1/trend?class={class}&top=3"), "top", 700);
    let top = t.dfr().args(["trends", "1", "--class", class, "--top", "3", "--json"]).json();
    assert_eq!(count(&dom, "class=\"mean\""), 3);
    for r in rows(&top) {
        let name = format!(
            "data-name=\"{} / {}\"",
            r["a"].as_str().expect("a"),
            r["b"].as_str().expect("b")
        );
        assert!(dom.contains(&name), "{name}");
    }

    // Compare: the pair across the 14 classes, and an object's raw readings beside its trend.
    let object = t
        .dfr()
        .args([
            "trends",
            "1",
            "--level",
            "object",
            "--class",
            class,
            "--pair",
            &format!("{a},{b}"),
            "--json",
        ])
        .json()[0]["object_id"]
        .as_str()
        .expect("an object")
        .to_string();
    let dom = page(&format!("/runs/1/compare?pair={a},{b}&object={object}"), "compare", 1500);
    assert_eq!(count(&dom, "class=\"mean\" data-name=\""), 14 + 2, "{dom}");
    assert!(dom.contains("id=\"readings\""));
    assert_eq!(count(&dom, "class=\"series\""), 12, "one chart per sensor");

    // The study report: its tables and figures.
    let dom = page("/reports/study1", "report", 1400);
    assert!(dom.contains("id=\"report\""));
    assert!(dom.contains("<table>"), "{dom}");
    assert!(dom.contains("/api/reports/study1/figures/"), "its figures");

    // A bad query shows the API's message.
    let dom = chromium(&format!("{base}/runs/1/trend?class=nosuch&top=3"), &profile, None);
    assert!(dom.contains("no class 'nosuch'"), "{dom}");
    server.stop();
}
