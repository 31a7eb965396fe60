//! `dfr experiment --report DIR`: the study as files a researcher puts in a paper or re-analyses
//! without re-running — `report.md` (the tables), `summary.csv` (one row per dataset and
//! feature set), `results.json` (what `--json` prints), each repetition's test predictions in
//! tsml-eval's results layout (`predictions/<dataset>/<features>/testResample<seed>.csv`) and SVG
//! plots (accuracy per feature set with its spread, confusion matrices, and across several
//! datasets the critical-difference diagram). The folder is written whole or not at all.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context as _, bail};
use dfr_core::statistics::Friedman;
use plotters::prelude::*;
use serde_json::Value;

use super::experiment::{Repetition, Study, TABLE_HEADER, mean_sd, table_rows};
use super::model::FeatureSet;

/// Refuses a report folder that exists and is not empty (before any work is done).
pub fn check_target(dir: &Path) -> anyhow::Result<()> {
    if let Ok(mut entries) = std::fs::read_dir(dir)
        && entries.next().is_some()
    {
        bail!("report folder {} exists and is not empty", dir.display());
    }
    if dir.exists() && !dir.is_dir() {
        bail!("report folder {} is a file", dir.display());
    }
    Ok(())
}

/// Writes the report into a temporary folder beside `dir`, then renames it into place.
pub fn write(
    dir: &Path,
    studies: &[Study],
    features: &[FeatureSet],
    ranking: Option<&Friedman>,
    document: &Value,
) -> anyhow::Result<()> {
    check_target(dir)?;
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let temp = tempfile::Builder::new()
        .prefix(".dfr-report-")
        .tempdir_in(&parent)
        .with_context(|| format!("cannot write in {}", parent.display()))?;
    let root = temp.path();
    let put = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        let path = root.join(name);
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p)?;
        }
        std::fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))
    };
    put("results.json", serde_json::to_string_pretty(document)?.as_bytes())?;
    put("summary.csv", summary_csv(studies).as_bytes())?;
    put("report.md", markdown(studies, features, ranking).as_bytes())?;
    for study in studies {
        for (set, reps) in &study.repetitions {
            for r in reps {
                let name = format!(
                    "predictions/{}/{}/testResample{}.csv",
                    study.dataset,
                    set.name(),
                    r.seed
                );
                put(&name, tsml_results(study, r).as_bytes())?;
            }
            let name = format!("plots/confusion-{}-{}.svg", study.dataset, set.name());
            put(&name, confusion_svg(study, *set, reps)?.as_bytes())?;
        }
        put(&format!("plots/accuracy-{}.svg", study.dataset), accuracy_svg(study)?.as_bytes())?;
    }
    if let Some(f) = ranking {
        put("plots/critical-difference.svg", critical_difference_svg(f, features)?.as_bytes())?;
    }
    if dir.exists() {
        std::fs::remove_dir(dir).with_context(|| format!("cannot replace {}", dir.display()))?;
    }
    let kept = temp.keep();
    std::fs::rename(&kept, dir).with_context(|| {
        let _ = std::fs::remove_dir_all(&kept);
        format!("cannot move the report to {}", dir.display())
    })
}

/// One row per (dataset, feature set) with every metric's mean and sd.
fn summary_csv(studies: &[Study]) -> String {
    let mut out = String::from(
        "dataset,features,inputs,hidden,reps,accuracy_mean,accuracy_std,boundary_0.1_mean,\
         boundary_0.1_std,boundary_0.2_mean,boundary_0.2_std,mse_mean,mse_std,seconds\n",
    );
    for s in studies {
        for &set in &s.features {
            let m = |f: fn(&Repetition) -> f64| mean_sd(&s.metric(set, f));
            let size = |i: usize| m_size(s, set, i);
            let (acc, acc_sd) = m(|r| r.eval.accuracy);
            let (b1, b1_sd) = m(|r| r.eval.boundary_01);
            let (b2, b2_sd) = m(|r| r.eval.boundary_02);
            let (mse, mse_sd) = m(|r| r.eval.mse);
            let seconds: f64 = s.metric(set, |r| r.seconds).iter().sum();
            let _ = writeln!(
                out,
                "{},{},{:.1},{:.1},{},{acc},{acc_sd},{b1},{b1_sd},{b2},{b2_sd},{mse},{mse_sd},{seconds:.3}",
                s.dataset,
                set.name(),
                size(0),
                size(1),
                s.reps
            );
        }
    }
    out
}

fn m_size(s: &Study, set: FeatureSet, i: usize) -> f64 {
    mean_sd(&s.metric(set, |r| r.layers.get(i).copied().unwrap_or(0) as f64)).0
}

/// A Markdown table.
fn md_table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut out = format!("| {} |\n|{}\n", header.join(" | "), "---|".repeat(header.len()));
    for row in rows {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    out
}

fn markdown(studies: &[Study], features: &[FeatureSet], ranking: Option<&Friedman>) -> String {
    let mut out = String::from("# dfr experiment\n\n");
    for s in studies {
        let _ = writeln!(
            out,
            "## {}\n\n{} repetitions of a stratified split ({} train, {} test objects); mean ± sd \
             on the test part.\n",
            s.dataset, s.reps, s.sizes.0, s.sizes.1
        );
        let header: Vec<String> = TABLE_HEADER.iter().map(|h| h.to_string()).collect();
        out.push_str(&md_table(&header, &table_rows(s)));
        let mut header = vec!["class".to_string()];
        header.extend(s.features.iter().map(|f| f.name().to_string()));
        let per_set: Vec<Vec<(f64, f64)>> =
            s.features.iter().map(|&f| s.class_accuracy(f)).collect();
        let rows: Vec<Vec<String>> = s
            .classes
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let mut row = vec![c.clone()];
                row.extend(per_set.iter().map(|p| {
                    p.get(k).map_or(String::new(), |(m, sd)| {
                        format!("{:.1} ± {:.1}", 100.0 * m, 100.0 * sd)
                    })
                }));
                row
            })
            .collect();
        let _ = writeln!(out, "\n### Accuracy per class (%)\n");
        out.push_str(&md_table(&header, &rows));
        let _ = writeln!(out, "\n### Corrected resampled t-test of accuracy (Nadeau & Bengio)\n");
        let rows: Vec<Vec<String>> = s
            .t_tests()
            .iter()
            .map(|(a, b, t)| {
                vec![
                    format!("{} − {}", a.name(), b.name()),
                    format!("{:+.1}", 100.0 * t.mean_difference),
                    format!("{:.2}", t.t),
                    format!("{:.4}", t.p),
                ]
            })
            .collect();
        let header = ["pair", "difference (pp)", "t", "p"].map(String::from);
        out.push_str(&md_table(&header, &rows));
        let _ = writeln!(
            out,
            "\n![accuracy](plots/accuracy-{}.svg)\n\nPredictions per repetition: \
             `predictions/{}/<features>/testResample<seed>.csv` (tsml-eval's layout).\n",
            s.dataset, s.dataset
        );
    }
    if let Some(f) = ranking {
        let _ = writeln!(out, "## Across {} datasets\n", studies.len());
        let rows: Vec<Vec<String>> = features
            .iter()
            .zip(&f.average_ranks)
            .map(|(s, r)| vec![s.name().to_string(), format!("{r:.2}")])
            .collect();
        out.push_str(&md_table(&["features".into(), "average rank".into()], &rows));
        let _ = writeln!(
            out,
            "\nFriedman χ² = {:.3} (p = {:.4}); Iman–Davenport F = {:.3} (p = {:.4}); Nemenyi \
             critical difference (α = 0.05): {}.\n\n![critical difference](plots/critical-difference.svg)",
            f.chi_square,
            f.p_chi_square,
            f.f,
            f.p_f,
            f.critical_difference.map_or("n/a".into(), |c| format!("{c:.3}"))
        );
    }
    out
}

/// One repetition in tsml-eval's results layout: a line naming the dataset, classifier, split,
/// resample and time unit; a line of parameters (JSON, with the class order); a line of
/// accuracy and timings; then per test object the true and predicted class indices, an empty
/// field, the score per class, and the object's id as the description.
fn tsml_results(study: &Study, r: &Repetition) -> String {
    let index = |c: &str| study.classes.iter().position(|x| x == c).map_or(-1, |i| i as i64);
    let params = serde_json::json!({
        "features": r.features.name(), "hidden": r.hidden, "layers": r.layers,
        "classes": study.classes, "stages": r.parameters,
    });
    let mut out = format!(
        "{},MLP-{},TEST,{},MILLISECONDS,dfr experiment\n{}\n{},{},-1,-1,-1,,-1,-1\n",
        study.dataset,
        r.features.name(),
        r.seed,
        params,
        r.eval.accuracy,
        (r.seconds * 1000.0).round() as i64
    );
    for (id, s) in &r.predictions {
        let scores: Vec<String> = s.outputs.iter().map(|x| format!("{x}")).collect();
        let _ = writeln!(
            out,
            "{},{},,{},,,{}",
            index(&s.label),
            index(&s.predicted),
            scores.join(","),
            id.replace([',', '\n'], " ")
        );
    }
    out
}

fn plot_error(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("drawing the report's plots: {e}")
}

/// Accuracy per feature set: each repetition as a dot, the mean as a bar with ± 1 sd.
fn accuracy_svg(study: &Study) -> anyhow::Result<String> {
    let sets = &study.features;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (120 * sets.len() as u32 + 160, 480))
            .into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{}: test accuracy per feature set", study.dataset),
                ("sans-serif", 20),
            )
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5f64..sets.len() as f64 - 0.5, 0f64..100f64)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(sets.len())
            .x_label_formatter(&|x| {
                let i = x.round() as usize;
                if (x - x.round()).abs() < 1e-6 {
                    sets.get(i).map_or("", |s| s.name()).to_string()
                } else {
                    String::new()
                }
            })
            .y_desc("accuracy (%)")
            .draw()
            .map_err(plot_error)?;
        for (i, &set) in sets.iter().enumerate() {
            let xs = study.metric(set, |r| 100.0 * r.eval.accuracy);
            let (m, sd) = mean_sd(&xs);
            let x = i as f64;
            let colour = Palette99::pick(i).to_rgba();
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x - 0.3, 0.0), (x + 0.3, m)],
                    colour.mix(0.35).filled(),
                )))
                .map_err(plot_error)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x, (m - sd).max(0.0)), (x, (m + sd).min(100.0))],
                    BLACK.stroke_width(2),
                )))
                .map_err(plot_error)?;
            chart
                .draw_series(xs.iter().enumerate().map(|(k, &y)| {
                    let jitter = (k as f64 / xs.len().max(1) as f64 - 0.5) * 0.3;
                    Circle::new((x + jitter, y), 3, colour.filled())
                }))
                .map_err(plot_error)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// The confusion matrix summed over the repetitions, each row as shares of its class.
fn confusion_svg(study: &Study, set: FeatureSet, reps: &[Repetition]) -> anyhow::Result<String> {
    let k = study.classes.len();
    let mut total = vec![vec![0usize; k]; k];
    for r in reps {
        for (i, row) in r.eval.confusion.iter().enumerate().take(k) {
            for (j, &n) in row.iter().enumerate().take(k) {
                total[i][j] += n;
            }
        }
    }
    let cell = 40i32;
    let (left, top) = (150i32, 60i32);
    let size = (left + cell * k as i32 + 20, top + cell * k as i32 + 150);
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (size.0 as u32, size.1 as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let title = format!(
            "{} / {}: confusion over {} repetitions",
            study.dataset,
            set.name(),
            reps.len()
        );
        root.draw(&Text::new(title, (10, 10), ("sans-serif", 18))).map_err(plot_error)?;
        for (i, row) in total.iter().enumerate() {
            let sum: usize = row.iter().sum();
            let y = top + cell * i as i32;
            root.draw(&Text::new(study.classes[i].clone(), (8, y + cell / 3), ("sans-serif", 13)))
                .map_err(plot_error)?;
            for (j, &n) in row.iter().enumerate() {
                let share = if sum == 0 { 0.0 } else { n as f64 / sum as f64 };
                let x = left + cell * j as i32;
                let shade = RGBColor(
                    (255.0 * (1.0 - 0.8 * share)) as u8,
                    (255.0 * (1.0 - 0.6 * share)) as u8,
                    255,
                );
                root.draw(&Rectangle::new([(x, y), (x + cell, y + cell)], shade.filled()))
                    .map_err(plot_error)?;
                root.draw(&Rectangle::new([(x, y), (x + cell, y + cell)], BLACK.mix(0.2)))
                    .map_err(plot_error)?;
                if n > 0 {
                    root.draw(&Text::new(n.to_string(), (x + 8, y + cell / 3), ("sans-serif", 13)))
                        .map_err(plot_error)?;
                }
            }
        }
        let y = top + cell * k as i32 + 10;
        for (j, class) in study.classes.iter().enumerate() {
            let x = left + cell * j as i32 + cell / 3;
            let style = ("sans-serif", 13).into_font().transform(FontTransform::Rotate90);
            root.draw(&Text::new(class.clone(), (x, y), style)).map_err(plot_error)?;
        }
        root.draw(&Text::new("rows: true class; columns: predicted", (10, 34), ("sans-serif", 13)))
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Demšar's critical-difference diagram: the average ranks on an axis, with a bar as long as
/// the Nemenyi critical difference.
fn critical_difference_svg(f: &Friedman, features: &[FeatureSet]) -> anyhow::Result<String> {
    let k = features.len().max(2);
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (860, 140 + 26 * k as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let (x0, x1, axis_y) = (80i32, 640i32, 70i32);
        let x_of = |rank: f64| x0 + ((rank - 1.0) / (k as f64 - 1.0) * (x1 - x0) as f64) as i32;
        root.draw(&Text::new("average rank (1 is best)", (x0, 8), ("sans-serif", 15)))
            .map_err(plot_error)?;
        root.draw(&PathElement::new(vec![(x0, axis_y), (x1, axis_y)], BLACK.stroke_width(2)))
            .map_err(plot_error)?;
        for r in 1..=k {
            let x = x_of(r as f64);
            root.draw(&PathElement::new(vec![(x, axis_y - 6), (x, axis_y)], BLACK))
                .map_err(plot_error)?;
            root.draw(&Text::new(r.to_string(), (x - 4, axis_y - 24), ("sans-serif", 13)))
                .map_err(plot_error)?;
        }
        if let Some(cd) = f.critical_difference {
            let y = 34;
            root.draw(&PathElement::new(vec![(x0, y), (x_of(1.0 + cd), y)], RED.stroke_width(3)))
                .map_err(plot_error)?;
            root.draw(&Text::new(
                format!("CD = {cd:.2}"),
                (x_of(1.0 + cd) + 6, y - 8),
                ("sans-serif", 13),
            ))
            .map_err(plot_error)?;
        }
        let mut order: Vec<usize> = (0..features.len()).collect();
        order.sort_by(|&a, &b| f.average_ranks[a].total_cmp(&f.average_ranks[b]));
        for (row, &i) in order.iter().enumerate() {
            let x = x_of(f.average_ranks[i]);
            let y = axis_y + 24 + 24 * row as i32;
            root.draw(&PathElement::new(vec![(x, axis_y), (x, y), (x1 + 8, y)], BLUE.mix(0.7)))
                .map_err(plot_error)?;
            root.draw(&Text::new(
                format!("{} ({:.2})", features[i].name(), f.average_ranks[i]),
                (x1 + 14, y - 7),
                ("sans-serif", 13),
            ))
            .map_err(plot_error)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}
