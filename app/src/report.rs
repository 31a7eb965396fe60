//! `dfr experiment --report DIR`: the study as files a researcher puts in a paper or re-analyses
//! without re-running — `report.md` (the tables), `summary.csv` (one row per dataset and
//! feature set), `results.json` (what `--json` prints), each repetition's test predictions in
//! tsml-eval's results layout (`predictions/<dataset>/<features>/testResample<seed>.csv`) and the
//! plots, each as SVG and PNG (accuracy per feature set with its spread, confusion matrices with
//! their colour scale, and across several datasets the critical-difference diagram). The folder
//! is written whole or not at all.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{AppError, Context as _, Result, bail};
use crate::statistics::Friedman;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::figure::{
    blues, cliques, fit_text, needs_light_text, rasterise, series_style, text_width, wrap,
};
use crate::study::{Protocol, Repetition, Studies, Study, TABLE_HEADER, mean_sd, table_rows};

/// Refuses a report folder that exists and is not empty (before any work is done).
pub fn check_target(dir: &Path) -> Result<()> {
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
pub fn write(dir: &Path, all: &Studies) -> Result<()> {
    let (studies, features, ranking) = (&all.studies[..], &all.methods[..], all.ranking.as_ref());
    let document = all.to_json();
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
    let put = |name: &str, bytes: &[u8]| -> Result<()> {
        let path = root.join(name);
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p)?;
        }
        std::fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))
    };
    // Each figure as SVG (for print) and as a PNG at twice its size (for slides and viewers).
    let put_figure = |name: &str, svg: &str| -> Result<()> {
        put(&format!("{name}.svg"), svg.as_bytes())?;
        put(&format!("{name}.png"), &rasterise(svg, 2.0)?)
    };
    put("results.json", serde_json::to_string_pretty(&document)?.as_bytes())?;
    put("summary.csv", summary_csv(studies).as_bytes())?;
    put("report.md", markdown(studies, features, ranking).as_bytes())?;
    for study in studies {
        for (set, reps) in &study.repetitions {
            for r in reps {
                let name = format!(
                    "predictions/{}/{}/testResample{}.csv",
                    study.dataset,
                    file_key(set),
                    r.seed
                );
                put(&name, tsml_results(study, r).as_bytes())?;
            }
            let name = format!("plots/confusion-{}-{}", study.dataset, file_key(set));
            put_figure(&name, &confusion_svg(study, set, reps)?)?;
        }
        put_figure(&format!("plots/accuracy-{}", study.dataset), &accuracy_svg(study)?)?;
    }
    if let Some(f) = ranking {
        let svg = critical_difference_svg(f, features, studies.len())?;
        put_figure("plots/critical-difference", &svg)?;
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

/// A method's key as part of a file name: `FEATURES/CLASSIFIER` becomes `FEATURES-CLASSIFIER`.
fn file_key(key: &str) -> String {
    key.replace('/', "-")
}

/// A method as tsml-eval names the classifier: `MLP-FEATURES` for the stock MLP (as before
/// classifiers could be chosen), else `CLASSIFIER-FEATURES`.
fn tsml_name(key: &str) -> String {
    match key.split_once('/') {
        Some((features, classifier)) => format!("{}-{features}", classifier.to_uppercase()),
        None => format!("MLP-{key}"),
    }
}

/// One row per (dataset, method) with every metric's mean and sd.
fn summary_csv(studies: &[Study]) -> String {
    let mut out = String::from(
        "dataset,features,inputs,hidden,reps,accuracy_mean,accuracy_std,boundary_0.1_mean,\
         boundary_0.1_std,boundary_0.2_mean,boundary_0.2_std,mse_mean,mse_std,seconds\n",
    );
    for s in studies {
        for set in &s.methods {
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
                set,
                size(0),
                size(1),
                s.reps
            );
        }
    }
    out
}

fn m_size(s: &Study, set: &str, i: usize) -> f64 {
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

fn markdown(studies: &[Study], features: &[String], ranking: Option<&Friedman>) -> String {
    let mut out = String::from("# dfr experiment\n\n");
    for s in studies {
        let protocol = match s.protocol {
            Protocol::Holdout => format!("{} of a stratified split", repetitions(s.reps as usize)),
            Protocol::Cv { folds } => format!("Stratified {folds}-fold cross-validation"),
        };
        let _ = writeln!(
            out,
            "## {}\n\n{protocol} ({} train, {} test objects); mean ± sd on the test part.\n",
            s.dataset, s.sizes.0, s.sizes.1
        );
        let header: Vec<String> = TABLE_HEADER.iter().map(|h| h.to_string()).collect();
        out.push_str(&md_table(&header, &table_rows(s)));
        let (header, rows) = crate::comparison::class_accuracy_rows(s, 1);
        let _ = writeln!(out, "\n### Accuracy per class (%)\n");
        out.push_str(&md_table(&header, &rows));
        let _ = writeln!(out, "\n### Corrected resampled t-test of accuracy (Nadeau & Bengio)\n");
        let rows: Vec<Vec<String>> = s
            .t_tests()
            .iter()
            .map(|(a, b, t)| {
                vec![
                    format!("{a} − {b}"),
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
            .map(|(s, r)| vec![s.clone(), format!("{r:.2}")])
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

/// One repetition (or fold) as a tsml-eval classifier results file, exactly as tsml-eval 0.6's
/// `write_classification_results` writes one and `load_classifier_results` reads it:
///
/// 1. dataset, classifier, `TEST`, resample id (the seed, or the fold), time unit, description;
/// 2. the parameters (JSON, with the class order);
/// 3. accuracy, fit time, predict time, benchmark time, memory, number of classes, train-estimate
///    method (empty), train-estimate time, fit-and-estimate time (-1 where not measured);
/// 4. per test object: true class index, predicted class index, an empty field, one probability
///    per class, then tsml's optional trailer: an empty field, the prediction time (-1), an empty
///    field and the description (the object's id).
///
/// The probabilities are the classifier's scores divided by their sum (as Weka's MLP normalises
/// its outputs into a distribution; uniform when every score is 0), so they sum to 1 and their
/// argmax is the prediction.
fn tsml_results(study: &Study, r: &Repetition) -> String {
    let index = |c: &str| study.classes.iter().position(|x| x == c).map_or(-1, |i| i as i64);
    let params = serde_json::json!({
        "method": r.method, "hidden": r.hidden, "layers": r.layers,
        "classes": study.classes, "stages": r.parameters,
    });
    let mut out = format!(
        "{},{},TEST,{},MILLISECONDS,dfr experiment\n{}\n{},{},-1,-1,-1,{},,-1,-1\n",
        study.dataset,
        tsml_name(&r.method),
        r.seed,
        params,
        r.eval.accuracy,
        (r.seconds * 1000.0).round() as i64,
        study.classes.len()
    );
    for (id, s) in &r.predictions {
        let _ = writeln!(
            out,
            "{},{},,{},,-1,,{}",
            index(&s.label),
            index(&s.predicted),
            distribution(&s.outputs, study.classes.len()).join(","),
            id.replace([',', '\n', '\r'], " ")
        );
    }
    out
}

/// A classifier's scores as a probability distribution over `n` classes: clamped at 0 and
/// divided by their sum, uniform when they sum to 0 (or are not finite).
fn distribution(scores: &[f64], n: usize) -> Vec<String> {
    let clamp = |x: f64| if x.is_finite() { x.max(0.0) } else { 0.0 };
    let sum: f64 = scores.iter().take(n).copied().map(clamp).sum();
    (0..n)
        .map(|k| {
            let p = if sum > 0.0 {
                clamp(scores.get(k).copied().unwrap_or(0.0)) / sum
            } else {
                1.0 / n as f64
            };
            format!("{p}")
        })
        .collect()
}

fn plot_error(e: impl std::fmt::Display) -> AppError {
    AppError::invalid(format!("drawing the report's plots: {e}"))
}

/// The face every figure's text is set in (mapped to DejaVu Sans when rasterised).
const FONT: &str = "sans-serif";

/// Text anchored at `h` horizontally and `v` vertically.
fn anchored(size: f64, h: HPos, v: VPos) -> TextStyle<'static> {
    TextStyle::from((FONT, size).into_font()).pos(Pos::new(h, v))
}

/// Accuracy per feature set: the mean of the repetitions as a bar, ± 1 sd as a whisker with
/// caps on the bar's centre line, each repetition as a dot spread evenly about that line, and
/// the mean ± sd written above the whisker.
fn accuracy_svg(study: &Study) -> Result<String> {
    let sets = &study.methods;
    let (width, height) = (130 * sets.len() as u32 + 140, 500);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let title = format!("{}: test accuracy per feature set", study.dataset);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 20))
            .margin(16)
            .x_label_area_size(64)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5f64..sets.len() as f64 - 0.5, 0f64..108f64)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_labels(12)
            .y_label_formatter(&|y| if *y <= 100.0 { format!("{y:.0}") } else { String::new() })
            .y_desc("accuracy (%)")
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .light_line_style(WHITE)
            .bold_line_style(BLACK.mix(0.08))
            .draw()
            .map_err(plot_error)?;
        let (_, ys) = chart.plotting_area().get_pixel_range();
        for (i, set) in sets.iter().enumerate() {
            let xs = study.metric(set, |r| 100.0 * r.eval.accuracy);
            let (m, sd) = mean_sd(&xs);
            let x = i as f64;
            let colour = series_style(i).colour;
            let bar = [(x - 0.3, 0.0), (x + 0.3, m)];
            chart
                .draw_series([Rectangle::new(bar, colour.mix(0.45).filled())])
                .map_err(plot_error)?;
            // A bar of no height has no outline to stroke.
            if m > 0.0 {
                chart
                    .draw_series([Rectangle::new(bar, colour.stroke_width(1))])
                    .map_err(plot_error)?;
            }
            // The repetitions spread evenly about the centre line, the whisker drawn over them.
            let n = xs.len().max(1) as f64;
            chart
                .draw_series(xs.iter().enumerate().map(|(k, &y)| {
                    let offset = ((k as f64 + 0.5) / n - 0.5) * 0.4;
                    Circle::new((x + offset, y), 4, BLACK.mix(0.55).filled())
                }))
                .map_err(plot_error)?;
            let (low, high) = ((m - sd).max(0.0), (m + sd).min(100.0));
            let whisker = BLACK.stroke_width(2);
            if xs.len() > 1 {
                chart
                    .draw_series([
                        PathElement::new(vec![(x - 0.08, low), (x + 0.08, low)], whisker),
                        PathElement::new(vec![(x - 0.08, high), (x + 0.08, high)], whisker),
                    ])
                    .map_err(plot_error)?;
                if high > low {
                    chart
                        .draw_series([PathElement::new(vec![(x, low), (x, high)], whisker)])
                        .map_err(plot_error)?;
                }
            }
            let (px, py) = chart.backend_coord(&(x, high));
            let text = if xs.len() > 1 { format!("{m:.1} ± {sd:.1}") } else { format!("{m:.1}") };
            root.draw(&Text::new(text, (px, py - 6), anchored(14.0, HPos::Center, VPos::Bottom)))
                .map_err(plot_error)?;
            let name = fit_text(set, 15.0, 124.0);
            root.draw(&Text::new(name, (px, ys.end + 8), anchored(15.0, HPos::Center, VPos::Top)))
                .map_err(plot_error)?;
        }
        let note = if let Protocol::Cv { folds } = study.protocol {
            format!("bar: mean of the {folds} folds; whisker: ± 1 sd; dots: each fold")
        } else if study.reps > 1 {
            format!(
                "bar: mean of {} repetitions; whisker: ± 1 sd; dots: each repetition",
                study.reps
            )
        } else {
            "bar: the accuracy of the one repetition".to_string()
        };
        root.draw(&Text::new(note, (16, height as i32 - 22), (FONT, 13))).map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// The confusion matrix summed over the repetitions: each cell's count, coloured by its share
/// of the true class's objects on the scale drawn beside it.
fn confusion_svg(study: &Study, set: &str, reps: &[Repetition]) -> Result<String> {
    let k = study.classes.len();
    let mut total = vec![vec![0usize; k]; k];
    for r in reps {
        for (i, row) in r.eval.confusion.iter().enumerate().take(k) {
            for (j, &n) in row.iter().enumerate().take(k) {
                total[i][j] += n;
            }
        }
    }
    let font = 14.0;
    let widest = study.classes.iter().map(|c| text_width(c, font)).fold(0.0, f64::max).ceil();
    let cell = 40i32;
    let title = format!("{} / {}: confusion over {}", study.dataset, set, repetitions(reps.len()));
    let (left, top) = (widest as i32 + 44, 78i32);
    let side = cell * k as i32;
    let scale_x = left + side + 28;
    let width = (scale_x + 20 + 70).max(text_width(&title, 18.0) as i32 + 32);
    let height = top + side + widest as i32 + 54;
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (width as u32, height as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        root.draw(&Text::new(title, (16, 12), (FONT, 18))).map_err(plot_error)?;
        root.draw(&Text::new(
            "rows: true class; columns: predicted; colour: share of the row",
            (16, 38),
            (FONT, 13),
        ))
        .map_err(plot_error)?;
        for (i, row) in total.iter().enumerate() {
            let sum: usize = row.iter().sum();
            let y = top + cell * i as i32;
            let name = anchored(font, HPos::Right, VPos::Center);
            root.draw(&Text::new(study.classes[i].clone(), (left - 8, y + cell / 2), name))
                .map_err(plot_error)?;
            for (j, &n) in row.iter().enumerate() {
                let share = if sum == 0 { 0.0 } else { n as f64 / sum as f64 };
                let x = left + cell * j as i32;
                let shade = blues(share);
                let corners = [(x, y), (x + cell, y + cell)];
                root.draw(&Rectangle::new(corners, shade.filled())).map_err(plot_error)?;
                root.draw(&Rectangle::new(corners, BLACK.mix(0.15))).map_err(plot_error)?;
                if n > 0 {
                    let ink = if needs_light_text(shade) { WHITE } else { BLACK };
                    let style = anchored(font, HPos::Center, VPos::Center).color(&ink);
                    root.draw(&Text::new(n.to_string(), (x + cell / 2, y + cell / 2), style))
                        .map_err(plot_error)?;
                }
            }
        }
        root.draw(&Rectangle::new([(left, top), (left + side, top + side)], BLACK.stroke_width(1)))
            .map_err(plot_error)?;
        let y = top + side + 8;
        for (j, class) in study.classes.iter().enumerate() {
            let x = left + cell * j as i32 + cell / 2;
            let style = anchored(font, HPos::Left, VPos::Center).transform(FontTransform::Rotate90);
            root.draw(&Text::new(class.clone(), (x, y), style)).map_err(plot_error)?;
        }
        let axis = anchored(15.0, HPos::Center, VPos::Top);
        root.draw(&Text::new("predicted class", (left + side / 2, height - 26), axis.clone()))
            .map_err(plot_error)?;
        let rotated = axis.transform(FontTransform::Rotate270);
        root.draw(&Text::new("true class", (10, top + side / 2), rotated)).map_err(plot_error)?;
        // The colour scale: the share of the true class's objects, 0 at the bottom.
        let steps = 50;
        for s in 0..steps {
            let y0 = top + side - side * (s + 1) / steps;
            let y1 = top + side - side * s / steps;
            let shade = blues((s as f64 + 0.5) / steps as f64);
            root.draw(&Rectangle::new([(scale_x, y0), (scale_x + 20, y1)], shade.filled()))
                .map_err(plot_error)?;
        }
        let frame = [(scale_x, top), (scale_x + 20, top + side)];
        root.draw(&Rectangle::new(frame, BLACK.stroke_width(1))).map_err(plot_error)?;
        for pct in [0, 25, 50, 75, 100] {
            let y = top + side - side * pct / 100;
            let tick = vec![(scale_x + 20, y), (scale_x + 25, y)];
            root.draw(&PathElement::new(tick, BLACK)).map_err(plot_error)?;
            let style = anchored(13.0, HPos::Left, VPos::Center);
            root.draw(&Text::new(format!("{pct} %"), (scale_x + 28, y), style))
                .map_err(plot_error)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Demšar's (2006) critical-difference diagram: an axis of average ranks from 1 (best, left) to
/// k, each feature set's rank marked and named (the better half on the left, the rest on the
/// right), the Nemenyi critical difference as a bar to the same scale above the axis, and the
/// cliques — feature sets whose ranks differ by less than it — joined by thick lines.
fn critical_difference_svg(f: &Friedman, features: &[String], datasets: usize) -> Result<String> {
    let k = features.len().max(2);
    let font = 14.0;
    let labels: Vec<String> =
        features.iter().zip(&f.average_ranks).map(|(s, r)| format!("{s} ({r:.2})")).collect();
    let label_w = labels.iter().map(|l| text_width(l, font)).fold(0.0, f64::max).ceil() as i32;
    let cd = f.critical_difference;
    // The CD bar runs from rank 1 to 1 + CD on the axis's scale; when CD exceeds the axis
    // (k − 1), the drawing widens so that it is still drawn whole.
    let span = cd.map_or(k as f64 - 1.0, |cd| cd.max(k as f64 - 1.0));
    let per_rank = (560.0 / (k as f64 - 1.0)).min(150.0);
    let x0 = 24 + label_w + 24;
    let x_of = |rank: f64| x0 + ((rank - 1.0) * per_rank).round() as i32;
    let x_end = x_of(1.0 + span);
    let width = x_end + 24 + label_w + 24;
    let groups = cd.map_or(Vec::new(), |cd| cliques(&f.average_ranks, cd));
    let axis_y = 96;
    let rows_y = axis_y + 18 + 10 * groups.len() as i32 + 10;
    let half = k.div_ceil(2);
    let height = rows_y + 24 * half as i32 + 58;
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (width as u32, height as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        root.draw(&Text::new("average rank (1 is best)", (16, 10), (FONT, 15)))
            .map_err(plot_error)?;
        let axis_end = x_of(k as f64);
        root.draw(&PathElement::new(vec![(x0, axis_y), (axis_end, axis_y)], BLACK.stroke_width(2)))
            .map_err(plot_error)?;
        for half_rank in 2..=2 * k {
            let x = x_of(half_rank as f64 / 2.0);
            let long = half_rank % 2 == 0;
            let tick = vec![(x, axis_y - if long { 8 } else { 4 }), (x, axis_y)];
            root.draw(&PathElement::new(tick, BLACK)).map_err(plot_error)?;
            if long {
                let text = (half_rank / 2).to_string();
                let style = anchored(14.0, HPos::Center, VPos::Bottom);
                root.draw(&Text::new(text, (x, axis_y - 11), style)).map_err(plot_error)?;
            }
        }
        if let Some(cd) = cd {
            let (y, end) = (50, x_of(1.0 + cd));
            let bar = BLACK.stroke_width(2);
            root.draw(&PathElement::new(vec![(x0, y), (end, y)], bar)).map_err(plot_error)?;
            for x in [x0, end] {
                root.draw(&PathElement::new(vec![(x, y - 5), (x, y + 5)], bar))
                    .map_err(plot_error)?;
            }
            let style = anchored(14.0, HPos::Center, VPos::Bottom);
            root.draw(&Text::new(format!("CD = {cd:.2}"), ((x0 + end) / 2, y - 6), style))
                .map_err(plot_error)?;
        }
        // Each feature set: down from its rank, then out to its name.
        let mut order: Vec<usize> = (0..features.len()).collect();
        order.sort_by(|&a, &b| f.average_ranks[a].total_cmp(&f.average_ranks[b]));
        let line = BLACK.mix(0.75).stroke_width(1);
        for (place, &i) in order.iter().enumerate() {
            let x = x_of(f.average_ranks[i]);
            let (row, left) =
                if place < half { (place, true) } else { (order.len() - 1 - place, false) };
            let y = rows_y + 24 * row as i32;
            let out = if left { x0 - 12 } else { x_end + 12 };
            root.draw(&PathElement::new(vec![(x, axis_y), (x, y), (out, y)], line))
                .map_err(plot_error)?;
            root.draw(&Circle::new((x, axis_y), 3, BLACK.filled())).map_err(plot_error)?;
            let (at, h) = if left { (out - 6, HPos::Right) } else { (out + 6, HPos::Left) };
            root.draw(&Text::new(labels[i].clone(), (at, y), anchored(font, h, VPos::Center)))
                .map_err(plot_error)?;
        }
        for (row, group) in groups.iter().enumerate() {
            let ranks = group.iter().map(|&i| f.average_ranks[i]);
            let (lo, hi) = ranks
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| (lo.min(r), hi.max(r)));
            let y = axis_y + 18 + 10 * row as i32;
            let clique = vec![(x_of(lo) - 6, y), (x_of(hi) + 6, y)];
            root.draw(&PathElement::new(clique, BLACK.stroke_width(5))).map_err(plot_error)?;
        }
        let note = match cd {
            Some(cd) if cd >= k as f64 - 1.0 => format!(
                "Nemenyi, α = 0.05, {k} feature sets on {datasets} datasets: the CD exceeds the \
                 rank range, so no two feature sets differ significantly."
            ),
            Some(_) => format!(
                "Nemenyi, α = 0.05, {k} feature sets on {datasets} datasets; a thick line joins \
                 feature sets that do not differ significantly."
            ),
            None => format!(
                "{k} feature sets: beyond the tabulated 10, no Nemenyi critical difference."
            ),
        };
        let lines = wrap(&note, 13.0, width as f64 - 32.0, 2);
        for (n, text) in lines.iter().enumerate() {
            let at = (16, height - 44 + 18 * n as i32);
            root.draw(&Text::new(text.clone(), at, (FONT, 13))).map_err(plot_error)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// "1 repetition", "2 repetitions".
fn repetitions(n: usize) -> String {
    if n == 1 { "1 repetition".to_string() } else { format!("{n} repetitions") }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn friedman(ranks: &[f64], cd: Option<f64>) -> Friedman {
        Friedman {
            average_ranks: ranks.to_vec(),
            chi_square: 0.0,
            p_chi_square: 1.0,
            f: 0.0,
            p_f: 1.0,
            critical_difference: cd,
        }
    }

    /// The x pixels of the polylines drawn this thick, each as (first x, last x).
    fn thick_lines(svg: &str, width: &str) -> Vec<(i32, i32)> {
        svg.lines()
            .filter(|l| {
                l.starts_with("<polyline") && l.contains(&format!("stroke-width=\"{width}\""))
            })
            .filter_map(|l| {
                let points = l.split("points=\"").nth(1)?.split('"').next()?;
                let xs: Vec<i32> = points
                    .split_whitespace()
                    .filter_map(|p| p.split(',').next()?.parse().ok())
                    .collect();
                Some((*xs.first()?, *xs.last()?))
            })
            .collect()
    }

    #[test]
    fn the_critical_difference_diagram_draws_cliques_and_the_cd_to_the_axis_scale() {
        let sets = ["raw", "pca", "summary", "dfr"].map(String::from);
        let f = friedman(&[3.92, 3.08, 1.25, 1.75], Some(1.915));
        let svg = critical_difference_svg(&f, &sets, 6).expect("drawn");
        assert!(svg.contains("CD = 1.92") || svg.contains("CD = 1.91"), "{svg}");
        assert!(svg.contains("summary (1.25)") && svg.contains("raw (3.92)"));
        // Two cliques: summary, dfr and pca (3.08 − 1.25 < 1.915); pca and raw.
        let cliques = thick_lines(&svg, "5");
        assert_eq!(cliques.len(), 2, "{svg}");
        // The axis (stroke 2, the first such line) spans ranks 1..4; the CD bar is the line
        // of stroke 2 starting at rank 1 and 1.915 ranks long on the same scale.
        let twos = thick_lines(&svg, "2");
        let (x1, x4) = twos[0];
        let per_rank = (x4 - x1) as f64 / 3.0;
        let bar = twos.iter().find(|&&(a, b)| a == x1 && b != x4 && b > a).expect("a CD bar");
        assert!(((bar.1 - bar.0) as f64 - 1.915 * per_rank).abs() <= 1.0, "{bar:?} {per_rank}");
        // The cliques lie on the axis's scale too: summary (1.25) to pca (3.08).
        let x_of = |r: f64| x1 as f64 + (r - 1.0) * per_rank;
        assert!(
            cliques.iter().any(|&(a, b)| {
                (a as f64 - (x_of(1.25) - 6.0)).abs() <= 1.0
                    && (b as f64 - (x_of(3.08) + 6.0)).abs() <= 1.0
            }),
            "{cliques:?}"
        );
    }

    #[test]
    fn a_cd_beyond_the_rank_range_is_drawn_whole_and_said() {
        let sets = ["raw", "pca", "summary"].map(String::from);
        let f = friedman(&[1.5, 2.5, 2.0], Some(2.343));
        let svg = critical_difference_svg(&f, &sets, 2).expect("drawn");
        assert!(svg.contains("the CD exceeds the rank range"), "{svg}");
        assert_eq!(thick_lines(&svg, "5").len(), 1, "one clique of all three");
        let width: i32 = svg
            .split("width=\"")
            .nth(1)
            .and_then(|w| w.split('"').next()?.parse().ok())
            .expect("width");
        assert!(thick_lines(&svg, "2").iter().all(|&(a, b)| a.max(b) < width), "inside the image");
    }
}
