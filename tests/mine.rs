//! `dfr mine`: the normaliser and the dFr miner loaded as plugins, checked against the
//! definition computed independently here.

use std::collections::BTreeMap;

use crate::util::{TestDir, plugin_build_dir, test_dataset};

/// BasicMotions as objects: id → (label, readings[t][sensor]).
fn basic_motions() -> BTreeMap<String, (String, Vec<Vec<f64>>)> {
    let text = std::fs::read_to_string(test_dataset("BasicMotions.csv")).expect("read");
    let mut objects: BTreeMap<String, (String, Vec<Vec<f64>>)> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let fields: Vec<&str> = line.split(',').collect();
        let entry =
            objects.entry(fields[0].to_string()).or_insert((fields[1].to_string(), Vec::new()));
        entry.1.push(fields[3..].iter().map(|x| x.parse().expect("number")).collect());
    }
    objects
}

/// The expected trends: resample by picking round(linspace(0, L−1, T)), min-max over all
/// objects, then dFr_t = ln(r_t / r_{t+1}) with r = (min + ε) / (max + ε).
fn expected(t_points: usize, eps: f64) -> BTreeMap<(String, usize, usize, usize), f64> {
    let objects = basic_motions();
    let picked: BTreeMap<String, Vec<Vec<f64>>> = objects
        .iter()
        .map(|(id, (_, rows))| {
            let l = rows.len();
            let step = (l - 1) as f64 / (t_points - 1) as f64;
            (
                id.clone(),
                (0..t_points).map(|j| rows[(j as f64 * step).round() as usize].clone()).collect(),
            )
        })
        .collect();
    let v = 6;
    let mut lo = vec![f64::INFINITY; v];
    let mut hi = vec![f64::NEG_INFINITY; v];
    for rows in picked.values() {
        for row in rows {
            for s in 0..v {
                lo[s] = lo[s].min(row[s]);
                hi[s] = hi[s].max(row[s]);
            }
        }
    }
    let mut out = BTreeMap::new();
    for (id, rows) in &picked {
        let norm: Vec<Vec<f64>> = rows
            .iter()
            .map(|r| (0..v).map(|s| (r[s] - lo[s]) / (hi[s] - lo[s])).collect())
            .collect();
        for a in 0..v {
            for b in a + 1..v {
                let r: Vec<f64> =
                    norm.iter().map(|x| (x[a].min(x[b]) + eps) / (x[a].max(x[b]) + eps)).collect();
                for t in 0..t_points - 1 {
                    out.insert((id.clone(), a, b, t + 1), (r[t] / r[t + 1]).ln());
                }
            }
        }
    }
    out
}

#[test]
fn basic_motions_trends_match_the_definition() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let out = t.path().join("t.csv");
    let report = t
        .dfr()
        .args(["mine", "BasicMotions", "--normalise", "whole", "--json", "--out"])
        .arg(&out)
        .json();
    assert_eq!(report["objects"], 80);
    assert_eq!(report["pairs"], 15);
    assert_eq!(report["timepoints"], 10);
    assert_eq!(report["dfr_values"], 80 * 15 * 9);
    assert_eq!(report["ratios"], 80 * 10 * 15, "6 sensors present at every point: 15 ratios each");
    assert!(report["run"].as_i64().is_some_and(|r| r >= 1), "{report}");

    let text = std::fs::read_to_string(&out).expect("trends");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("object_id,label,a,b,t,dfr"));
    let want = expected(10, 0.01);
    let mut seen = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let sensor = |s: &str| s.trim_start_matches("dim_").parse::<usize>().expect("dim_N");
        let (a, b) = (sensor(f[2]), sensor(f[3]));
        assert!(a < b, "a before b: {line}");
        let key = (f[0].to_string(), a, b, f[4].parse().expect("t"));
        let got: f64 = f[5].parse().expect("value");
        let exp = want[&key];
        assert!((got - exp).abs() < 1e-9, "{line}: expected {exp}");
        seen += 1;
    }
    assert_eq!(seen, 10_800);
}

#[test]
fn dry_run_counts_without_mining_or_writing() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let before = t.snapshot();
    let report =
        t.dfr().args(["mine", "BasicMotions", "--dry-run", "--timepoints", "20", "--json"]).json();
    assert_eq!(report["dfr_values"], 80 * 15 * 19);
    assert_eq!(report["ratios"], 80 * 20 * 15);
    assert!(report["estimated_seconds"].as_f64().is_some_and(|s| s > 0.0), "{report}");
    assert!(report.get("run").is_none(), "a dry run records no run");
    crate::util::assert_unchanged(&before, &t.snapshot(), "a dry run writes nothing");
}

#[test]
fn missing_readings_shrink_the_counts_and_give_empty_values() {
    plugin_build_dir();
    let t = TestDir::new();
    let f = t.write(
        "m.csv",
        "object_id,label,t,x,y,z\na,c,0,0.0,1.0,0.5\na,c,1,0.5,,0.5\na,c,2,1.0,0.0,0.5\n",
    );
    t.dfr().args(["import"]).arg(&f).ok();
    let out = t.path().join("m-trends.csv");
    let report =
        t.dfr().args(["mine", "m", "--timepoints", "all", "--json", "--out"]).arg(&out).json();
    // v = 3, 2, 3 → ratios 3 + 1 + 3; 3 pairs × 2 values.
    assert_eq!(report["ratios"], 7);
    assert_eq!(report["dfr_values"], 6);
    let text = std::fs::read_to_string(&out).expect("trends");
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), 6);
    for row in &rows {
        let needs_y = row.contains(",y,");
        assert_eq!(
            row.ends_with(','),
            needs_y,
            "a value needing y's missing reading is empty: {row}"
        );
    }
    // x normalises to 0, 0.5, 1 and the constant z to 0: at t=1, r1 = 1 and r2 = 0.01/0.51.
    let xz1 = rows.iter().find(|r| r.contains(",x,z,1,")).expect("x,z at t=1");
    let got: f64 = xz1.rsplit(',').next().and_then(|v| v.parse().ok()).expect("value");
    let exp = (1.0f64 / (0.01 / 0.51)).ln();
    assert!((got - exp).abs() < 1e-12, "{got} vs {exp}");
}

#[test]
fn mining_errors_are_clear_and_record_nothing() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let before = t.snapshot();
    let err = t.dfr().args(["mine", "nothing"]).fails();
    assert!(err.contains("no dataset named 'nothing'") && err.contains("BasicMotions"), "{err}");
    let err = t.dfr().args(["mine", "BasicMotions", "--normalise", "train"]).fails();
    assert!(err.contains("split = train"), "{err}");
    let err = t.dfr().args(["mine", "BasicMotions", "--timepoints", "1"]).fails();
    assert!(err.contains("at least 2"), "{err}");
    let err = t.dfr().args(["mine", "BasicMotions", "--pair", "dim_0,nope"]).fails();
    assert!(err.contains("'dim_0,nope'"), "{err}");
    let err = t.dfr().args(["mine", "BasicMotions", "--epsilon", "0"]).fails();
    assert!(err.contains("epsilon"), "{err}");
    crate::util::assert_unchanged(&before, &t.snapshot(), "refused runs write nothing");
}

#[test]
fn class_level_peaks_at_t6_match_an_independent_computation() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let report = t.dfr().args(["mine", "BasicMotions", "--normalise", "whole", "--json"]).json();
    let run = report["run"].as_i64().expect("run").to_string();
    let got = t.dfr().args(["trends", &run, "--peak-at", "6", "--json"]).json();

    // Independently: the class mean trend of every (class, pair), its first argmax |mean|, and
    // the share of the class's objects whose own trend peaks at the same t.
    let labels: BTreeMap<String, String> =
        basic_motions().into_iter().map(|(id, (label, _))| (id, label)).collect();
    let values = expected(10, 0.01);
    let names = ["dim_0", "dim_1", "dim_2", "dim_3", "dim_4", "dim_5"];
    let peak = |v: &[f64]| {
        v.iter()
            .enumerate()
            .fold((0, -1.0f64), |best, (i, x)| if x.abs() > best.1 { (i, x.abs()) } else { best })
            .0
            + 1
    };
    let mut want: Vec<(String, String, String, f64)> = Vec::new();
    let classes: std::collections::BTreeSet<&String> = labels.values().collect();
    for class in classes {
        let members: Vec<&String> =
            labels.iter().filter(|(_, l)| *l == class).map(|(id, _)| id).collect();
        for a in 0..6 {
            for b in a + 1..6 {
                let trend = |id: &String| {
                    (1..10).map(|t| values[&(id.clone(), a, b, t)]).collect::<Vec<_>>()
                };
                let mean: Vec<f64> = (0..9)
                    .map(|i| {
                        members.iter().map(|id| trend(id)[i]).sum::<f64>() / members.len() as f64
                    })
                    .collect();
                if peak(&mean) == 6 {
                    let agree = members.iter().filter(|id| peak(&trend(id)) == 6).count();
                    want.push((
                        class.clone(),
                        names[a].into(),
                        names[b].into(),
                        agree as f64 / members.len() as f64,
                    ));
                }
            }
        }
    }
    let mut got_rows: Vec<(String, String, String, f64)> = got
        .as_array()
        .expect("array")
        .iter()
        .map(|r| {
            assert_eq!(r["peak_t"], 6, "{r}");
            (
                r["class"].as_str().unwrap_or("").to_string(),
                r["a"].as_str().unwrap_or("").to_string(),
                r["b"].as_str().unwrap_or("").to_string(),
                r["support"].as_f64().unwrap_or(-1.0),
            )
        })
        .collect();
    got_rows.sort_by(|x, y| (&x.0, &x.1, &x.2).cmp(&(&y.0, &y.1, &y.2)));
    assert!(!want.is_empty(), "the data has pairs peaking at t = 6");
    assert_eq!(got_rows.len(), want.len(), "got {got_rows:?}, want {want:?}");
    for (g, w) in got_rows.iter().zip(&want) {
        assert_eq!((&g.0, &g.1, &g.2), (&w.0, &w.1, &w.2));
        assert!((g.3 - w.3).abs() < 1e-12, "support of {g:?} vs {w:?}");
    }

    // Object level: every (object, pair) whose own trend peaks at 6, with its class.
    let objects =
        t.dfr().args(["trends", &run, "--level", "object", "--peak-at", "6", "--json"]).json();
    let n = values
        .keys()
        .filter(|(_, _, _, t)| *t == 1)
        .filter(|(id, a, b, _)| {
            peak(&(1..10).map(|t| values[&(id.clone(), *a, *b, t)]).collect::<Vec<_>>()) == 6
        })
        .count();
    assert_eq!(objects.as_array().map(Vec::len), Some(n));
}

#[test]
fn sql_reads_the_catalog_and_cannot_write() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    t.dfr().args(["mine", "BasicMotions"]).ok();
    let rows = t
        .dfr()
        .args(["sql", "SELECT class, count(*) AS pairs FROM class_trends WHERE run_id = 1 GROUP BY class ORDER BY class", "--json"])
        .json();
    assert_eq!(rows.as_array().map(Vec::len), Some(4));
    assert_eq!(rows[0]["class"], "Badminton");
    assert_eq!(rows[0]["pairs"], 15);
    let runs = t.dfr().args(["sql", "SELECT kind, status, dataset FROM runs", "--json"]).json();
    assert_eq!(runs[0]["status"], "done");
    let before = t.snapshot();
    for write in ["DELETE FROM datasets", "DROP TABLE runs", "INSERT INTO runs (kind) VALUES ('x')"]
    {
        let err = t.dfr().args(["sql", write]).fails();
        assert!(
            err.contains("readonly") || err.contains("read-only") || err.contains("query_only"),
            "{write}: {err}"
        );
    }
    crate::util::assert_unchanged(&before, &t.snapshot(), "dfr sql cannot write");
}

#[test]
fn plot_writes_svg_and_png_of_the_requested_size() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["simulate", "mira", "--reps", "4"]).ok();
    t.dfr().args(["mine", "mira"]).ok();
    let svg = t.path().join("put.svg");
    t.dfr()
        .args(["plot", "1", "--pair", "lift_m,gripper", "--class", "put", "--out"])
        .arg(&svg)
        .ok();
    let text = std::fs::read_to_string(&svg).expect("svg");
    assert!(text.contains("<svg") && text.contains("time") && text.contains("covariance in dFr"));
    assert!(text.contains("put mean") && text.contains("t="), "the mean line and a labelled peak");

    let png = t.path().join("top.png");
    t.dfr()
        .args([
            "plot", "1", "--class", "lift", "--top", "3", "--width", "800", "--height", "500",
            "--out",
        ])
        .arg(&png)
        .ok();
    let bytes = std::fs::read(&png).expect("png");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "a PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let width = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
    let height = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
    assert_eq!((width, height), (800, 500));

    let err = t.dfr().args(["plot", "1", "--pair", "lift_m,gripper", "--out", "x.jpg"]).fails();
    assert!(err.contains(".svg or .png"), "{err}");
    let err = t.dfr().args(["plot", "9", "--pair", "lift_m,gripper"]).fails();
    assert!(err.contains("no run 9"), "{err}");
}

#[test]
fn a_repeated_mine_reuses_its_run_unless_forced_and_recomputes_the_same_trends() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    let first_out = t.path().join("first.csv");
    let first = t.dfr().args(["mine", "BasicMotions", "--json", "--out"]).arg(&first_out).json();
    assert_eq!(first["run"], 1);
    assert!(first.get("reused").is_none(), "{first}");
    // The run keeps its summaries and fitted chain; the full trends are not stored.
    let mut files: Vec<String> = std::fs::read_dir(t.workspace().join("runs/1"))
        .expect("the run's folder")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .collect();
    files.sort();
    assert_eq!(files, ["chain.json", "summaries.parquet"]);

    // The same dataset, plugins and parameters: the stored run answers, and says so.
    let again = t.dfr().args(["mine", "BasicMotions", "--json"]).json();
    assert_eq!((again["run"].clone(), again["reused"].clone()), (1.into(), true.into()));
    assert_eq!(again["dfr_values"], first["dfr_values"]);
    let text = t.dfr().args(["mine", "BasicMotions"]).ok();
    assert!(text.contains("run 1: reused") && text.contains("--force"), "{text}");
    // Its trends asked for again are recomputed from the stored chain: the same values.
    let second_out = t.path().join("second.csv");
    let reused = t.dfr().args(["mine", "BasicMotions", "--json", "--out"]).arg(&second_out).json();
    assert_eq!(reused["run"], 1);
    let (a, b) =
        (std::fs::read(&first_out).expect("first"), std::fs::read(&second_out).expect("2"));
    assert_eq!(a.len(), b.len());
    assert!(a == b, "the recomputed trends are the mined ones, byte for byte");

    // --force mines again; another parameter is another run.
    assert_eq!(t.dfr().args(["mine", "BasicMotions", "--json", "--force"]).json()["run"], 2);
    let other = t.dfr().args(["mine", "BasicMotions", "--json", "--epsilon", "0.02"]).json();
    assert_eq!((other["run"].clone(), other.get("reused")), (3.into(), None));
    let other = t.dfr().args(["mine", "BasicMotions", "--json", "--pair", "dim_0,dim_1"]).json();
    assert_eq!(other["run"], 4);
    assert_eq!(
        t.dfr().args(["mine", "BasicMotions", "--json", "--epsilon", "0.02"]).json()["run"],
        3
    );
}

#[test]
fn a_run_whose_dataset_changed_refuses_to_recompute_its_trends() {
    plugin_build_dir();
    let t = TestDir::new();
    let rows = "object_id,label,t,x,y\na,c,0,0.0,1.0\na,c,1,0.5,0.2\na,c,2,1.0,0.0\n";
    let csv = t.write("d.csv", rows);
    t.dfr().args(["import"]).arg(&csv).ok();
    t.dfr().args(["mine", "d", "--timepoints", "all"]).ok();
    t.dfr().args(["plot", "1", "--pair", "x,y", "--out"]).arg(t.path().join("ok.svg")).ok();
    // The dataset replaced by other readings: its trends would no longer be the run's.
    t.write("d.csv", rows.replace("0.5,0.2", "0.7,0.1"));
    t.dfr().args(["import", "--replace"]).arg(&csv).ok();
    let svg = t.path().join("no.svg");
    let err = t.dfr().args(["plot", "1", "--pair", "x,y", "--out"]).arg(&svg).fails();
    assert!(err.contains("dataset 'd' has changed since it was mined"), "{err}");
    assert!(err.contains("--force"), "says how to mine it again: {err}");
    assert!(!svg.exists(), "no figure of other trends");
    let out = t.path().join("no.csv");
    // Mining again is a new run (the dataset's content differs), whose trends are recomputed.
    let again =
        t.dfr().args(["mine", "d", "--timepoints", "all", "--json", "--out"]).arg(&out).json();
    assert_eq!((again["run"].clone(), again.get("reused")), (2.into(), None));
    t.dfr().args(["plot", "2", "--pair", "x,y", "--out"]).arg(&svg).ok();
}

#[test]
fn the_compact_layout_the_miner_is_asked_for_gives_the_long_layouts_run() {
    plugin_build_dir();
    let t = TestDir::new();
    t.dfr().args(["import"]).arg(test_dataset("BasicMotions.csv")).ok();
    // `dfr mine` asks the dFr miner for the compact layout; `--set layout=long` for the long one.
    let (compact_out, long_out) = (t.path().join("compact.parquet"), t.path().join("long.parquet"));
    let compact =
        t.dfr().args(["mine", "BasicMotions", "--json", "--out"]).arg(&compact_out).json();
    let long = t
        .dfr()
        .args(["mine", "BasicMotions", "--json", "--force", "--set", "layout=long", "--out"])
        .arg(&long_out)
        .json();
    assert_eq!((compact["run"].clone(), long["run"].clone()), (1.into(), 2.into()));
    for key in ["rows", "ratios", "dfr_values", "reuse_key"] {
        assert_eq!(compact[key], long[key], "{key}");
    }
    let (a, b) =
        (std::fs::read(&compact_out).expect("compact"), std::fs::read(&long_out).expect("long"));
    assert!(a == b, "--out is the long layout byte for byte, whichever layout the miner wrote");
    // The same summaries and class-level trends.
    for level in ["class", "object"] {
        let of = |run: &str| t.dfr().args(["trends", run, "--level", level, "--json"]).json();
        assert_eq!(of("1"), of("2"), "{level} level");
    }
    // The run's chain asks for the long layout, and the layout is not part of the reuse key.
    let chain = std::fs::read_to_string(t.workspace().join("runs/1/chain.json")).expect("chain");
    assert!(chain.contains(r#""layout":"long""#), "{chain}");
    let again = t.dfr().args(["mine", "BasicMotions", "--json"]).json();
    assert_eq!(again["reused"], true, "{again}");
}
