//! The demo's plan (`dfr demo`): the paper's whole study on the embedded MIRA simulator, as
//! data and library calls a front end runs step by step and shows as it likes — the dataset
//! simulated, the trend queries and the SQL asked of the mining run, the figures drawn, the
//! study's request — and the demo's output folder, which a later demo may replace.

use std::path::Path;

use dfr_core::simulator::MiraConfig;
use dfr_host::plugin_host::Discovery;
use dfr_store::TrendQuery;
use serde_json::json;

use crate::error::{Context as _, Result, bail};
use crate::features::{Classifier, DEFAULT_CLASSIFIER, FeatureOptions, Features};
use crate::mine::normaliser_settings;
use crate::plot::PlotRequest;
use crate::study::StudyRequest;

/// The dataset the demo simulates and studies.
pub const DATASET: &str = "mira";

/// What the demo simulates: the paper's 20 recordings of each action, seed 0.
pub const SIMULATION: MiraConfig = MiraConfig { seed: 0, reps: 20 };

/// The marker file that says a folder was written by the demo and may be replaced.
pub const MARKER: &str = ".dfr-demo";

/// Prepares the demo's output folder `out` (refused inside the workspace at `root`): created,
/// or emptied if an earlier demo wrote it; a folder with other content is refused.
pub fn prepare_folder(out: &Path, root: &Path) -> Result<()> {
    dfr_store::check_output_folder(out, root)?;
    if out.join(MARKER).exists() {
        std::fs::remove_dir_all(out)
            .with_context(|| format!("cannot replace {}", out.display()))?;
    } else if out.exists() && std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true)
    {
        bail!("{} exists and was not written by dfr demo; choose another --out", out.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join(MARKER), b"written by dfr demo\n")
        .with_context(|| format!("cannot write in {}", out.display()))
}

/// The class-level trend queries the demo asks of its mining run, each with the command line
/// that asks it and why: which pairs peak at t = 6 during lift, and the strongest trends of put.
pub fn queries(run: i64) -> Vec<(String, TrendQuery)> {
    let query = |peak_at: Option<i64>, class: &str, top: Option<usize>| TrendQuery {
        peak_at,
        pair: None,
        class: Some(class.to_string()),
        min_support: None,
        top,
    };
    vec![
        (
            format!(
                "dfr trends {run} --peak-at 6 --class lift   (which pairs peak at t = 6 during lift?)"
            ),
            query(Some(6), "lift", None),
        ),
        (
            format!("dfr trends {run} --class put --top 5   (the strongest trends of put)"),
            query(None, "put", Some(5)),
        ),
    ]
}

/// The SQL the demo asks of the catalog: where the class-level trends of `run` peak.
pub fn peaks_sql(run: i64) -> String {
    format!(
        "SELECT peak_t, count(*) AS pairs, round(avg(support), 3) AS mean_support FROM \
         class_trends WHERE run_id = {run} GROUP BY peak_t ORDER BY peak_t"
    )
}

/// The figures the demo draws into `out`: the five strongest trends of lift and of put (the
/// paper's Fig. 5), and every lift recording's (lift_m, gripper) trend with their mean (the
/// paper's Fig. 3, peaking at t = 6 where the robot grips the object and raises it).
pub fn figures(run: i64, out: &Path) -> Vec<PlotRequest> {
    let figure =
        |pair: Option<(&str, &str)>, class: &str, top: Option<usize>, file: &str| PlotRequest {
            run,
            pair: pair.map(|(a, b)| (a.to_string(), b.to_string())),
            class: Some(class.to_string()),
            top,
            out: out.join(file),
            width: 1000,
            height: 600,
        };
    vec![
        figure(None, "lift", Some(5), "lift.png"),
        figure(None, "put", Some(5), "put.png"),
        figure(Some(("lift_m", "gripper")), "lift", None, "lift-objects.png"),
    ]
}

/// The demo's study: `reps` stratified 75 % / 25 % splits of the demo's dataset, the feature
/// sets named in `features` (comma-separated), the stock MLP with `epochs` and `tol`, and the
/// normaliser's default T and resampling.
pub fn study_request(
    plugins: &Discovery,
    reps: u64,
    epochs: i64,
    tol: f64,
    features: &str,
) -> Result<StudyRequest> {
    let (timepoints, resample) = normaliser_settings(plugins, None, None)?;
    let features = features.split(',').map(Features::parse).collect::<Result<Vec<_>, _>>()?;
    let mut classifier = Classifier::named(DEFAULT_CLASSIFIER);
    classifier.params.insert("epochs".into(), json!(epochs));
    classifier.params.insert("tol".into(), json!(tol));
    Ok(StudyRequest {
        datasets: vec![DATASET.into()],
        reps,
        features,
        classifiers: vec![classifier],
        keyed_by_classifier: false,
        hidden: Vec::new(),
        test_share: 0.25,
        options: FeatureOptions { timepoints, resample, theta: None },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_folder_is_made_replaced_when_the_demo_wrote_it_and_refused_otherwise() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let root = dir.path().join("ws");
        let out = dir.path().join("demo");
        prepare_folder(&out, &root).expect("created");
        std::fs::write(out.join("lift.png"), b"old").expect("a file");
        prepare_folder(&out, &root).expect("replaced");
        assert!(!out.join("lift.png").exists() && out.join(MARKER).exists());
        let other = dir.path().join("mine");
        std::fs::create_dir_all(&other).expect("a folder");
        std::fs::write(other.join("keep.txt"), b"keep").expect("a file");
        let e = prepare_folder(&other, &root).expect_err("not the demo's");
        assert!(e.to_string().contains("not written by dfr demo"), "{e}");
        assert!(other.join("keep.txt").exists(), "nothing of it is removed");
    }

    #[test]
    fn the_plan_asks_of_the_run_it_is_given() {
        let q = queries(7);
        assert_eq!(q.len(), 2);
        assert!(q[0].0.starts_with("dfr trends 7 --peak-at 6 --class lift"));
        assert_eq!((q[0].1.peak_at, q[1].1.top), (Some(6), Some(5)));
        assert!(peaks_sql(7).contains("run_id = 7"));
        let f = figures(7, Path::new("/o"));
        assert_eq!(
            f.iter().map(|p| p.out.display().to_string()).collect::<Vec<_>>(),
            ["/o/lift.png", "/o/put.png", "/o/lift-objects.png"]
        );
        assert!(f.iter().all(|p| p.run == 7));
    }
}
