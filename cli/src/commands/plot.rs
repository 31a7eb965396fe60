//! `dfr plot RUN --pair A,B`: dFr over time as the paper's figures draw it — one line per object
//! of a class (with the class mean), or one class-mean line per class; `--top K` draws the K
//! strongest pairs of a class in one figure (the paper's Fig. 3). Peaks are marked and
//! labelled. SVG is drawn with plotters; PNG is the same SVG rasterised with resvg.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use arrow::array::{Array, AsArray};
use arrow::datatypes::{Float64Type, Int64Type};
use clap::Args;
use dfr_core::trends::{ClassTrendBuilder, TrendSummary};
use dfr_store::{TrendQuery, open_panel_file};
use plotters::prelude::*;

use super::Context;

/// Options of `dfr plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// The mining run.
    run: i64,
    /// The pair, `A,B` (or give `--class` and `--top K`).
    #[arg(long, value_name = "A,B")]
    pair: Option<String>,
    /// Only this class: its objects' trends and their mean.
    #[arg(long)]
    class: Option<String>,
    /// With `--class`: the K strongest pairs of the class, as mean trends.
    #[arg(long)]
    top: Option<usize>,
    /// The output file, .svg or .png.
    #[arg(long, default_value = "trend.svg")]
    out: PathBuf,
    /// Image width in pixels.
    #[arg(long, default_value_t = 1000)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 600)]
    height: u32,
}

/// One line of the figure.
struct Line {
    name: String,
    values: Vec<Option<f64>>,
    bold: bool,
}

/// Trends by (class, object, a, b), each its values by t − 1.
type TrendsByObject = BTreeMap<(String, String, String, String), Vec<Option<f64>>>;

/// Reads the trends of the run for the pairs wanted: (class, object, pair) → values by t.
fn read_trends(
    path: &Path,
    pairs: &[(String, String)],
    class: Option<&str>,
) -> anyhow::Result<TrendsByObject> {
    let mut out = TrendsByObject::new();
    for batch in open_panel_file(path)? {
        let batch = batch?;
        let s = |i: usize| batch.column(i).as_string::<i32>().clone();
        let (ids, labels, a, b) = (s(0), s(1), s(3), s(4));
        let t = batch.column(5).as_primitive::<Int64Type>().clone();
        let v = batch.column(6).as_primitive::<Float64Type>().clone();
        for r in 0..batch.num_rows() {
            if class.is_some_and(|c| c != labels.value(r)) {
                continue;
            }
            let pair = pairs.iter().find(|(x, y)| {
                (x == a.value(r) && y == b.value(r)) || (x == b.value(r) && y == a.value(r))
            });
            let Some((x, y)) = pair else { continue };
            let key = (labels.value(r).to_string(), ids.value(r).to_string(), x.clone(), y.clone());
            let values = out.entry(key).or_default();
            let i = (t.value(r).max(1) - 1) as usize;
            if values.len() <= i {
                values.resize(i + 1, None);
            }
            values[i] = (!v.is_null(r)).then(|| v.value(r));
        }
    }
    Ok(out)
}

/// The mean trend of these trends (missing values left out), as the catalog's class trends.
fn mean_of<'a>(trends: impl Iterator<Item = &'a Vec<Option<f64>>>) -> Vec<Option<f64>> {
    let mut builder = ClassTrendBuilder::new();
    for values in trends {
        builder.add(values);
    }
    builder.finish().mean
}

/// Runs `dfr plot`.
pub async fn run(ctx: &Context, args: PlotArgs) -> anyhow::Result<()> {
    let png = match args.out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase) {
        Some(e) if e == "svg" => false,
        Some(e) if e == "png" => true,
        _ => bail!("--out {}: the file must end in .svg or .png", args.out.display()),
    };
    if args.width < 200 || args.height < 150 || args.width > 10_000 || args.height > 10_000 {
        bail!("--width and --height must be between 200×150 and 10000×10000 pixels");
    }
    let Some(ws) = ctx.existing_workspace().await? else {
        bail!("no run {}: workspace {} has no catalog", args.run, ctx.workspace.display());
    };
    // The run must have trends, and the class and pair asked for (an error lists what it has).
    let asked = TrendQuery {
        pair: args
            .pair
            .as_deref()
            .and_then(|p| p.split_once(','))
            .map(|(a, b)| (a.trim().to_string(), b.trim().to_string())),
        class: args.class.clone(),
        ..TrendQuery::default()
    };
    let run_dir = ws.checked_trends_run(args.run, &asked).await.map(|r| r.trends_file);
    let pairs: Vec<(String, String)> = match (&args.pair, &args.class, args.top) {
        (Some(p), _, _) => match p.split_once(',') {
            Some((a, b)) => vec![(a.trim().to_string(), b.trim().to_string())],
            None => bail!("--pair '{p}': write a pair as A,B"),
        },
        (None, Some(class), Some(k)) => {
            let q =
                TrendQuery { class: Some(class.clone()), top: Some(k), ..TrendQuery::default() };
            ws.class_trends(args.run, &q).await?.into_iter().map(|r| (r.a, r.b)).collect()
        }
        _ => bail!("give --pair A,B, or --class C with --top K"),
    };
    ws.close().await;
    let path = run_dir?;
    let trends = read_trends(&path, &pairs, args.class.as_deref())?;
    if trends.is_empty() {
        bail!(
            "run {} has no trends for {:?}{}",
            args.run,
            pairs,
            args.class.as_ref().map_or(String::new(), |c| format!(" in class '{c}'"))
        );
    }
    let mut lines = Vec::new();
    let title;
    match (&args.class, pairs.len()) {
        (Some(class), 1) => {
            title = format!("{} / {} during {class}", pairs[0].0, pairs[0].1);
            for ((_, object, _, _), values) in &trends {
                lines.push(Line { name: object.clone(), values: values.clone(), bold: false });
            }
            lines.push(Line {
                name: format!("{class} mean"),
                values: mean_of(trends.values()),
                bold: true,
            });
        }
        (Some(class), _) => {
            title = format!("the {} strongest pairs during {class}", pairs.len());
            for (a, b) in &pairs {
                let of_pair =
                    trends.iter().filter(|((_, _, x, y), _)| x == a && y == b).map(|(_, v)| v);
                lines.push(Line {
                    name: format!("{a} / {b}"),
                    values: mean_of(of_pair),
                    bold: true,
                });
            }
        }
        (None, _) => {
            title = format!("{} / {}: class means", pairs[0].0, pairs[0].1);
            let classes: std::collections::BTreeSet<&String> =
                trends.keys().map(|k| &k.0).collect();
            for class in classes {
                let of_class = trends.iter().filter(|((c, ..), _)| c == class).map(|(_, v)| v);
                lines.push(Line { name: class.clone(), values: mean_of(of_class), bold: true });
            }
        }
    }
    let svg = draw(&title, &lines, args.width, args.height)?;
    let bytes = if png { rasterise(&svg, args.width, args.height)? } else { svg.into_bytes() };
    write_atomically(&args.out, &bytes)?;
    println!("wrote {} ({} lines)", args.out.display(), lines.len());
    Ok(())
}

fn draw(title: &str, lines: &[Line], width: u32, height: u32) -> anyhow::Result<String> {
    let t_max = lines.iter().map(|l| l.values.len()).max().unwrap_or(1).max(2);
    let all = lines.iter().flat_map(|l| l.values.iter().flatten().copied());
    let (lo, hi) = all.fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = ((hi - lo) * 0.15).max(1e-3);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(1f64..t_max as f64, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("time")
            .y_desc("covariance in dFr")
            .x_labels(t_max.min(20))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let many = lines.iter().filter(|l| !l.bold).count() > 10;
        for (i, line) in lines.iter().enumerate() {
            let colour = if line.bold { Palette99::pick(i).to_rgba() } else { BLACK.mix(0.25) };
            let style = ShapeStyle {
                color: colour,
                filled: false,
                stroke_width: if line.bold { 3 } else { 1 },
            };
            let points: Vec<(f64, f64)> = line
                .values
                .iter()
                .enumerate()
                .filter_map(|(t, v)| v.map(|v| ((t + 1) as f64, v)))
                .collect();
            let series = chart
                .draw_series(LineSeries::new(points, style))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if line.bold || !many {
                series
                    .label(line.name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
            }
            // The peak: argmax |dFr| (first on ties), marked and labelled.
            let summary = TrendSummary::of(&line.values, f64::INFINITY);
            if let (Some(t), Some(v)) = (summary.peak_t, summary.peak_value)
                && line.bold
            {
                chart
                    .draw_series(std::iter::once(Circle::new((t as f64, v), 6, colour.filled())))
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("t={t}: {v:.3}"),
                        (t as f64, v),
                        ("sans-serif", 15).into_font().color(&colour),
                    )))
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(svg)
}

/// The SVG as a PNG of the same size (text drawn with the system's fonts).
fn rasterise(svg: &str, width: u32, height: u32) -> anyhow::Result<Vec<u8>> {
    let mut options = resvg::usvg::Options::default();
    let fonts = options.fontdb_mut();
    fonts.load_system_fonts();
    // plotters asks for `sans-serif`; map it to a face this machine has.
    let family = fonts
        .faces()
        .flat_map(|f| f.families.iter().map(|(name, _)| name.clone()))
        .find(|name| name == "DejaVu Sans")
        .or_else(|| fonts.faces().next().and_then(|f| f.families.first().map(|(n, _)| n.clone())));
    if let Some(family) = family {
        fonts.set_sans_serif_family(family);
    }
    let tree = resvg::usvg::Tree::from_str(svg, &options).context("rendering the figure")?;
    let mut pixmap =
        resvg::tiny_skia::Pixmap::new(width, height).context("allocating the image")?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(&tree, resvg::tiny_skia::Transform::identity(), &mut pixmap.as_mut());
    pixmap.encode_png().context("encoding the PNG")
}

fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let cannot = || format!("cannot write {}", path.display());
    let temp = dfr_core::atomic::AtomicFile::create(path).with_context(cannot)?;
    std::io::Write::write_all(&mut temp.file(), bytes).with_context(cannot)?;
    temp.commit().with_context(cannot)
}
