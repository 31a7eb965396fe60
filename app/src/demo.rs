//! The demo's plan (`dfr demo`): the paper's whole study on the embedded MIRA simulator, as
//! data and library calls a front end runs step by step and shows as it likes — the dataset
//! simulated, the trend queries and the SQL asked of the mining run, the figures drawn, the
//! study's request — and the demo's output folder, which a later demo may replace.

use std::path::{Path, PathBuf};

use dfr_core::simulator::MiraConfig;
use dfr_host::pipeline_file::DEFAULT_TEST_SHARE;
use dfr_host::plugin_host::Discovery;
use dfr_store::{TrendQuery, Workspace};
use serde_json::{Value, json};

use crate::error::{AppError, Context as _, Result, bail};
use crate::features::{Classifier, DEFAULT_CLASSIFIER, FeatureOptions, parse_list};
use crate::mine::{MineRequest, Mined, mine};
use crate::plot::{PlotRequest, plot};
use crate::progress::Progress;
use crate::study::StudyRequest;
use crate::trends::{Level, TrendRows, trends};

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

/// What the demo's workspace is said to be when it is missing: it was made by the demo's
/// first step, so only something else removing it makes it so.
const VANISHED: &str = "the workspace vanished while the demo ran";

/// Mines the demo's dataset in the workspace at `root` with the stock miner and the
/// normaliser's defaults, normalised on the whole dataset (the paper's setting); returns the
/// recorded run's id with the counts.
pub async fn mine_dataset(
    root: &Path,
    plugins: &Discovery,
    progress: &dyn Progress,
) -> Result<(i64, Mined)> {
    let ws = crate::workspace::holding(root, VANISHED).await?;
    let mined = mine(&ws, plugins, &MineRequest::new(DATASET), false, progress).await;
    ws.close().await;
    let mined = mined?;
    Ok((mined.run.context("the mining run was not recorded")?, mined))
}

/// What the demo asked of its mining run: each trend query's command line and answer, the
/// peaks SQL with its columns and rows, and each figure's file with the lines drawn in it.
#[derive(Debug)]
pub struct Explored {
    /// The class-level queries ([`queries`]): the command line and what it found.
    pub queries: Vec<(String, TrendRows)>,
    /// The SQL asked of the catalog ([`peaks_sql`]).
    pub sql: String,
    /// Its answer's columns.
    pub columns: Vec<String>,
    /// Its answer's rows.
    pub rows: Vec<Vec<Value>>,
    /// The figures drawn ([`figures`]): each file and its lines.
    pub figures: Vec<(PathBuf, usize)>,
}

/// Asks the demo's questions of mining run `run` in the workspace at `root`, and draws its
/// figures into `out`.
pub async fn explore(root: &Path, run: i64, out: &Path) -> Result<Explored> {
    let ws = crate::workspace::holding(root, VANISHED).await?;
    let asked = async {
        let mut found = Vec::new();
        for (command, query) in queries(run) {
            found.push((command, trends(&ws, run, &query, Level::Class).await?));
        }
        let mut drawn = Vec::new();
        for request in figures(run, out) {
            let lines = plot(&ws, &request).await?.lines;
            drawn.push((request.out, lines));
        }
        Ok::<_, AppError>((found, drawn))
    }
    .await;
    ws.close().await;
    let (queries, figures) = asked?;
    let sql = peaks_sql(run);
    let (columns, rows) = Workspace::read_only_query(root, &sql).await?;
    Ok(Explored { queries, sql, columns, rows, figures })
}

/// The title of the demo's first step: what is simulated (the recordings per action are
/// [`SIMULATION`]'s).
pub fn simulation_title() -> String {
    format!(
        "simulating the MIRA robot (14 actions × {} recordings, 12 sensors) and importing it",
        SIMULATION.reps
    )
}

/// The title of the demo's mining step, with the T the normaliser plugin declares (what
/// [`mine_dataset`] mines with), so that the title never says another T than is used.
pub fn mining_title(plugins: &Discovery) -> Result<String> {
    let options = FeatureOptions::resolve(plugins, None, None, None)?;
    Ok(format!(
        "mining every sensor pair's dFr trends (normalised on the whole dataset, T = {})",
        options.timepoints
    ))
}

/// The title of the demo's study step: `reps` splits, an MLP per feature set, and with early
/// stopping (`tol` above 0) how to run the paper's protocol instead.
pub fn study_title(reps: u64, tol: f64) -> String {
    let stopping = if tol > 0.0 {
        format!(" (stopping early at tol {tol}; `--reps 10 --tol 0` is the paper's protocol)")
    } else {
        String::new()
    };
    let test = 100.0 * DEFAULT_TEST_SHARE;
    format!(
        "the comparative study: {reps} stratified {:.0} % / {test:.0} % splits, an MLP per feature \
         set{stopping}",
        100.0 - test
    )
}

/// The paper's Table I (the MIRA robot's real recordings, which are not public): its header.
pub const PAPER_HEADER: [&str; 6] =
    ["features", "inputs", "hidden", "b = 0.1 (%)", "b = 0.2 (%)", "MSE"];

/// The paper's Table I's rows, as printed there.
pub const PAPER_ROWS: [[&str; 6]; 2] = [
    ["normalised data", "120", "60", "52.0", "75.1", "0.26"],
    ["dFr results", "240", "166", "81.4", "95.1", "0.09"],
];

/// What to try after the demo, each command line with what it shows: one recording's peak and
/// one pair across the actions of run `run`, the runs, the paper's full protocol (`--tol 0`
/// when the demo stopped early, `tol` above 0), training and predicting.
pub fn next_steps(run: i64, tol: f64) -> Vec<(String, &'static str)> {
    let full = if tol > 0.0 { " --tol 0" } else { "" };
    vec![
        (
            format!("dfr trends {run} --class lift --pair lift_m,gripper --level object"),
            "each lift recording's own peak",
        ),
        (
            format!("dfr plot {run} --pair lift_m,gripper --out pair.png"),
            "one pair across all 14 actions",
        ),
        ("dfr runs".to_string(), "every run in the workspace"),
        (
            format!("dfr experiment mira --reps 10{full}"),
            "the paper's full protocol (10 repetitions, every epoch)",
        ),
        ("dfr train mira --features dfr --model mira.json".to_string(), "train and save a model"),
        ("dfr predict mira.json recordings.csv".to_string(), "classify new recordings with it"),
    ]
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
    let options = FeatureOptions::resolve(plugins, None, None, None)?;
    let features = parse_list(&features.split(',').collect::<Vec<_>>())?;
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
        test_share: DEFAULT_TEST_SHARE,
        options,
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

    #[test]
    fn the_next_steps_name_the_run_and_the_full_protocol_only_when_the_demo_stopped_early() {
        let steps = next_steps(4, 1e-5);
        assert!(steps[0].0.starts_with("dfr trends 4 "), "{}", steps[0].0);
        assert!(steps.iter().any(|(c, _)| c == "dfr experiment mira --reps 10 --tol 0"));
        assert!(next_steps(4, 0.0).iter().any(|(c, _)| c == "dfr experiment mira --reps 10"));
        assert!(study_title(3, 1e-5).contains("tol 0.00001; `--reps 10 --tol 0`"));
        assert!(study_title(3, 0.0).contains("3 stratified 75 % / 25 % splits"));
        assert!(simulation_title().contains("14 actions × 20 recordings"));
        let none = Discovery::search(&[]);
        assert!(mining_title(&none).is_err(), "no T without the normaliser's declaration");
        assert!(!study_title(10, 0.0).contains("tol"), "{}", study_title(10, 0.0));
    }

    #[tokio::test]
    async fn a_demo_without_its_workspace_says_it_vanished() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let e = explore(dir.path(), 1, dir.path()).await.expect_err("no workspace");
        assert!(e.to_string().starts_with(VANISHED), "{e}");
    }
}
