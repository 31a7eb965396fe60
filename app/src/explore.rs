//! The trend explorer's questions (`dfr serve`), beside the trend queries of [`crate::trends`]:
//! a run's peak map (classes × t, how many pairs' class trends peak there, weighted by their
//! support), one pair's object trends per class, one object's raw readings beside its trends,
//! and the study reports a workspace holds. Each checks what it is asked against the run first
//! (the same typed errors as `dfr trends`), and reads through the store's queries and the
//! trend figures' reader, so changes to the trend store carry over.

use std::collections::BTreeMap;
use std::path::PathBuf;

use dfr_core::{PanelSource as _, Series};
use dfr_store::{TrendQuery, Workspace};
use serde::Serialize;
use serde_json::Value;

use crate::error::{Context as _, Result, bail};

/// One cell of a peak map: the pairs of `class` whose class trend peaks at `t`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeakCell {
    /// The class.
    pub class: String,
    /// The peak's time point (1-based, as `dfr trends --peak-at` takes it).
    pub t: i64,
    /// How many pairs' class trends peak there.
    pub pairs: i64,
    /// The sum of those trends' support (the share of the class's objects peaking there too):
    /// the cell's weight.
    pub weight: f64,
}

/// A run's peak map: classes × t.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeakMap {
    /// The run.
    pub run: i64,
    /// How the run's trend values are named ("dFr" for the stock miner).
    pub value_label: String,
    /// The run's classes, sorted.
    pub classes: Vec<String>,
    /// The last t of the run's trends (t = 1 … last).
    pub last_t: i64,
    /// The non-empty cells, by class then t.
    pub cells: Vec<PeakCell>,
}

/// The peak map of run `run`, from the catalog's `class_trends` (one grouped read of the run's
/// rows through the `class_trends_by_peak (run_id, peak_t, class)` index; the run's rows are
/// classes × pairs, whatever its number of objects). A run without trends is an error.
pub async fn peak_map(ws: &Workspace, run: i64) -> Result<PeakMap> {
    ws.checked_trends_run(run, &TrendQuery::default()).await?;
    // The run id is an integer: the text holds nothing from the request but its digits.
    let cells_sql = format!(
        "SELECT class, peak_t, count(*), total(support) FROM class_trends \
         WHERE run_id = {run} AND peak_t IS NOT NULL GROUP BY peak_t, class"
    );
    let classes_sql = format!(
        "SELECT class, max(json_array_length(mean_trend)) FROM class_trends \
         WHERE run_id = {run} GROUP BY class ORDER BY class"
    );
    let (_, rows) = Workspace::read_only_query(ws.root(), &cells_sql).await?;
    let (_, class_rows) = Workspace::read_only_query(ws.root(), &classes_sql).await?;
    let text = |v: &Value| v.as_str().map(str::to_string);
    let mut cells = rows
        .iter()
        .map(|r| {
            Some(PeakCell {
                class: text(r.first()?)?,
                t: r.get(1)?.as_i64()?,
                pairs: r.get(2)?.as_i64()?,
                weight: r.get(3)?.as_f64()?,
            })
        })
        .collect::<Option<Vec<_>>>()
        .with_context(|| format!("run {run}: the catalog's class trends have unexpected types"))?;
    cells.sort_by(|x, y| (&x.class, x.t).cmp(&(&y.class, y.t)));
    let classes = class_rows.iter().filter_map(|r| r.first().and_then(text)).collect();
    let last_t = class_rows.iter().filter_map(|r| r.get(1)?.as_i64()).max().unwrap_or(0);
    let value_label = crate::trends::run_value_label(ws, run).await?;
    Ok(PeakMap { run, value_label, classes, last_t, cells })
}

/// One object's trend of a pair: its values by t − 1 (`None` where a reading was missing).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectCurve {
    /// The object.
    pub object_id: String,
    /// Its class.
    pub class: String,
    /// The values at t = 1, 2, …
    pub values: Vec<Option<f64>>,
}

/// One pair's object trends, per class (or of one class).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairCurves {
    /// The pair as the run stores it (a before b in the dataset's column order).
    pub a: String,
    /// Second sensor.
    pub b: String,
    /// How many objects' trends matched, in all.
    pub objects: usize,
    /// The first `limit` of them per class (classes in name order, objects in id order).
    pub curves: Vec<ObjectCurve>,
    /// Whether some were left out by the limit.
    pub truncated: bool,
}

/// The object trends of `pair` in run `run` (of `class` only, when given), at most `limit` per
/// class. The pair and class are checked against the run first. They are read from the run's
/// full trends with the trend figures' reader (`dfr plot`'s).
pub async fn pair_curves(
    ws: &Workspace,
    run: i64,
    pair: (String, String),
    class: Option<String>,
    limit: usize,
) -> Result<PairCurves> {
    let asked = TrendQuery { pair: Some(pair.clone()), class: class.clone(), ..Default::default() };
    ws.checked_trends_run(run, &asked).await?;
    // The pair as stored: its class trend names a and b in the run's order.
    let stored = ws.class_trends(run, &TrendQuery { top: Some(1), ..asked }).await?;
    let (a, b) = stored.first().map_or(pair, |r| (r.a.clone(), r.b.clone()));
    // A mining run's trends are recomputed for this pair (and class) from its stored chain.
    let trends = crate::plot::run_trends(
        ws,
        run,
        std::slice::from_ref(&(a.clone(), b.clone())),
        class.as_deref(),
    )
    .await?;
    let mut per_class: BTreeMap<&str, usize> = BTreeMap::new();
    let mut curves = Vec::new();
    let mut truncated = false;
    for ((class, object, _, _), values) in &trends {
        let seen = per_class.entry(class).or_default();
        *seen += 1;
        if *seen > limit {
            truncated = true;
            continue;
        }
        curves.push(ObjectCurve {
            object_id: object.clone(),
            class: class.clone(),
            values: values.clone(),
        });
    }
    Ok(PairCurves { a, b, objects: trends.len(), curves, truncated })
}

/// One sensor's raw readings of an object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorReadings {
    /// The sensor.
    pub sensor: String,
    /// `continuous` or `discrete`.
    pub kind: String,
    /// The readings (a discrete sensor's as its state's index); `None` where missing.
    pub values: Vec<Option<f64>>,
    /// A discrete sensor's states.
    pub states: Option<Vec<String>>,
}

/// An object of a run: its raw readings (from the run's dataset) beside its trends.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectView {
    /// The run.
    pub run: i64,
    /// The dataset the run mined.
    pub dataset: String,
    /// The object.
    pub object_id: String,
    /// Its class.
    pub class: String,
    /// The times of its readings.
    pub t: Vec<f64>,
    /// Its readings, one series per sensor.
    pub sensors: Vec<SensorReadings>,
    /// Its trends (values by t − 1), one per pair of `pairs`: the pair asked for, else every
    /// pair of the run.
    pub trends: Vec<Vec<Option<f64>>>,
    /// The pairs of `trends`, in the same order, as `A,B`.
    pub pairs: Vec<String>,
}

/// Object `object_id` of run `run`: its readings, streamed from the run's dataset until it is
/// found, and its trends (of `pair`, or of every pair of the run). An object the dataset does
/// not hold is an error naming the dataset.
pub async fn object_view(
    ws: &Workspace,
    run: i64,
    object_id: &str,
    pair: Option<(String, String)>,
) -> Result<ObjectView> {
    let asked = TrendQuery { pair: pair.clone(), ..Default::default() };
    ws.checked_trends_run(run, &asked).await?;
    let record = ws.run_record(run).await?.with_context(|| format!("no run {run}"))?;
    let dataset = record.dataset;
    let mut source = ws.open_dataset(&dataset).await.with_context(|| format!("run {run}"))?;
    let sensors = source.sensors().to_vec();
    let object = loop {
        match source.next_object()? {
            Some(o) if o.id == object_id => break o,
            Some(_) => {}
            None => bail!("run {run}: its dataset '{dataset}' has no object '{object_id}'"),
        }
    };
    let readings = sensors
        .iter()
        .zip(&object.series)
        .map(|(meta, series)| SensorReadings {
            sensor: meta.name.clone(),
            kind: meta.kind.name().to_string(),
            values: match series {
                Series::Continuous(v) => v.iter().map(|x| x.is_finite().then_some(*x)).collect(),
                Series::Discrete(v) => v.iter().map(|x| x.map(f64::from)).collect(),
            },
            states: meta.kind.states().map(<[String]>::to_vec),
        })
        .collect();
    let of_class = TrendQuery { class: Some(object.label.clone()), ..asked };
    let pairs: Vec<(String, String)> =
        ws.class_trends(run, &of_class).await?.into_iter().map(|r| (r.a, r.b)).collect();
    let mut pairs = pairs;
    pairs.sort();
    let trends = crate::plot::run_trends(ws, run, &pairs, Some(&object.label)).await?;
    let mut curves = Vec::new();
    let mut names = Vec::new();
    for (a, b) in &pairs {
        let key = (object.label.clone(), object.id.clone(), a.clone(), b.clone());
        if let Some(values) = trends.get(&key) {
            curves.push(values.clone());
            names.push(format!("{a},{b}"));
        }
    }
    Ok(ObjectView {
        run,
        dataset,
        object_id: object.id,
        class: object.label,
        t: object.t,
        sensors: readings,
        trends: curves,
        pairs: names,
    })
}

/// A study report (the folder `dfr experiment --report DIR` wrote) that the explorer shows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportEntry {
    /// Its folder's name (the report's name in the explorer).
    pub name: String,
    /// Its folder.
    #[serde(skip)]
    pub dir: PathBuf,
    /// Its figures' file names (`*.svg`), sorted.
    pub figures: Vec<String>,
    /// Where each of `figures` is.
    #[serde(skip)]
    pub figure_files: Vec<PathBuf>,
}

/// The reports in these folders (each written by `dfr experiment --report`: it holds
/// `results.json` and `report.md`), named by their folders' names. A folder that is not a
/// report, or two of the same name, is an error naming it.
pub fn open_reports(dirs: &[PathBuf]) -> Result<Vec<ReportEntry>> {
    let mut found: Vec<ReportEntry> = Vec::new();
    for dir in dirs {
        if !dir.join("results.json").is_file() || !dir.join("report.md").is_file() {
            bail!(
                "{} is not a study report (no results.json and report.md: write one with                  `dfr experiment DATASET --report DIR`)",
                dir.display()
            );
        }
        let name = dir
            .canonicalize()
            .ok()
            .and_then(|d| d.file_name().and_then(|n| n.to_str()).map(str::to_string))
            .with_context(|| format!("report {}: its folder has no name", dir.display()))?;
        if let Some(other) = found.iter().find(|r| r.name == name) {
            bail!(
                "two reports named '{name}': {} and {} (rename one folder)",
                other.dir.display(),
                dir.display()
            );
        }
        // The figures: the report's `plots/` (where `dfr experiment` puts them) and its top.
        let mut figures: Vec<(String, PathBuf)> = Vec::new();
        for folder in [dir.join("plots"), dir.clone()] {
            let Ok(entries) = std::fs::read_dir(&folder) else { continue };
            for entry in entries.filter_map(|e| e.ok()) {
                let Ok(file) = entry.file_name().into_string() else { continue };
                if file.ends_with(".svg") && !figures.iter().any(|(f, _)| *f == file) {
                    figures.push((file, entry.path()));
                }
            }
        }
        figures.sort();
        let (figures, figure_files) = figures.into_iter().unzip();
        found.push(ReportEntry { name, dir: dir.clone(), figures, figure_files });
    }
    Ok(found)
}

/// A report's content: its results (what `dfr experiment --json` printed) and its Markdown.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Its name.
    pub name: String,
    /// `results.json`.
    pub results: Value,
    /// `report.md`.
    pub markdown: String,
    /// Its figures' file names.
    pub figures: Vec<String>,
}

/// The report called `name` among `reports` (a name not listed is an error: a name is only
/// ever compared with the listing, never made into a path).
pub fn report(reports: &[ReportEntry], name: &str) -> Result<Report> {
    let entry = find_report(reports, name)?;
    let read = |file: &str| {
        let path = entry.dir.join(file);
        std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))
    };
    let results = serde_json::from_str(&read("results.json")?)
        .with_context(|| format!("report '{name}': results.json is not JSON"))?;
    Ok(Report {
        name: entry.name.clone(),
        results,
        markdown: read("report.md")?,
        figures: entry.figures.clone(),
    })
}

/// The SVG text of figure `figure` of report `name` (both compared with the listing).
pub fn report_figure(reports: &[ReportEntry], name: &str, figure: &str) -> Result<String> {
    let entry = find_report(reports, name)?;
    let Some(at) = entry.figures.iter().position(|f| f == figure) else {
        bail!("report '{name}' has no figure '{figure}' (figures: {})", entry.figures.join(", "));
    };
    let path = &entry.figure_files[at];
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

fn find_report<'r>(reports: &'r [ReportEntry], name: &str) -> Result<&'r ReportEntry> {
    match reports.iter().find(|r| r.name == name) {
        Some(entry) => Ok(entry),
        None if reports.is_empty() => {
            bail!("no report '{name}': none is served (give `dfr serve --report DIR`)")
        }
        None => bail!(
            "no report '{name}' (reports: {})",
            reports.iter().map(|r| r.name.as_str()).collect::<Vec<_>>().join(", ")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_are_checked_folders_and_named_only_from_the_listing() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let study = dir.path().join("study1");
        std::fs::create_dir_all(&study).expect("a folder");
        std::fs::write(study.join("results.json"), r#"{"studies": []}"#).expect("writes");
        std::fs::write(study.join("report.md"), "# Study").expect("writes");
        std::fs::create_dir_all(study.join("plots")).expect("a folder");
        std::fs::write(study.join("plots/accuracy.svg"), "<svg/>").expect("writes");
        let listed = open_reports(std::slice::from_ref(&study)).expect("a report");
        assert_eq!(listed.len(), 1);
        assert_eq!(listed[0].name, "study1");
        assert_eq!(listed[0].figures, ["accuracy.svg"]);
        let r = report(&listed, "study1").expect("the report");
        assert_eq!(r.markdown, "# Study");
        assert_eq!(r.results["studies"], serde_json::json!([]));
        assert_eq!(report_figure(&listed, "study1", "accuracy.svg").expect("svg"), "<svg/>");
        let e = report(&listed, "../study1").expect_err("not listed");
        assert_eq!(e.to_string(), "no report '../study1' (reports: study1)");
        let e = report_figure(&listed, "study1", "../results.json").expect_err("not a figure");
        assert!(e.to_string().contains("has no figure '../results.json'"), "{e}");
        let e = open_reports(&[dir.path().to_path_buf()]).expect_err("not a report");
        assert!(e.to_string().contains("is not a study report"), "{e}");
        let e = open_reports(&[study.clone(), study.join(".")]).expect_err("twice");
        assert!(e.to_string().starts_with("two reports named 'study1'"), "{e}");
    }
}
