//! Trend figures as the paper draws them: a miner's values over time for a pair — one line per
//! object of a class (with the class mean), or one class-mean line per class; the K strongest
//! pairs of a class in one figure (the paper's Fig. 3). Peaks are marked and labelled; the axis
//! names the miner's values ("dFr" for the stock miner). SVG is drawn with plotters; PNG is the
//! same SVG rasterised with resvg.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use arrow::array::{Array, AsArray};
use arrow::datatypes::{Float64Type, Int64Type};
use dfr_core::trends::{ClassTrendBuilder, TrendSummary};
use dfr_store::{TrendQuery, Workspace};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::{Context as _, Result, bail};
use crate::figure::{
    self, Marker, Rect, SeriesStyle, coincident_groups, dashes, drawing_error, fit_text,
    integer_ticks, marker_polygon, place_labels, series_style, text_width, wrap,
};
use crate::trends::run_value_label;

/// What to draw.
#[derive(Debug, Clone)]
pub struct PlotRequest {
    /// The run (any run whose output is a trends table).
    pub run: i64,
    /// The pair (or give `class` and `top`).
    pub pair: Option<(String, String)>,
    /// Only this class: its objects' trends and their mean.
    pub class: Option<String>,
    /// With `class`: the K strongest pairs of the class, as mean trends.
    pub top: Option<usize>,
    /// The output file, .svg or .png.
    pub out: PathBuf,
    /// Image width in pixels, 200 to 10,000.
    pub width: u32,
    /// Image height in pixels, 150 to 10,000.
    pub height: u32,
}

/// A drawn figure.
#[derive(Debug, Clone)]
pub struct Drawn {
    /// The lines drawn.
    pub lines: usize,
    /// The title.
    pub title: String,
    /// How the axis names the values.
    pub value_label: String,
}

/// One line of the figure.
struct Line {
    name: String,
    values: Vec<Option<f64>>,
    bold: bool,
}

/// Trends by (class, object, a, b), each its values by t − 1.
pub(crate) type TrendsByObject = BTreeMap<(String, String, String, String), Vec<Option<f64>>>;

/// The trends of run `run` for the pairs wanted (of `class` only, when given): (class,
/// object, pair) → values by t. A mining run's are mined again from its stored chain for just
/// those pairs and objects ([`crate::mine::recomputed_trends`]); a pipeline run's, or an older
/// mining run's, are read from its stored trends.
pub(crate) async fn run_trends(
    ws: &Workspace,
    run: i64,
    pairs: &[(String, String)],
    class: Option<&str>,
) -> Result<TrendsByObject> {
    let trends = crate::mine::recomputed_trends(ws, run, Some(pairs), class).await?;
    collect_trends(trends, pairs, class)
}

/// The trends of a trends table (`object_id, label, split, a, b, t, dfr`) for the pairs
/// wanted, of `class` only when given.
fn collect_trends(
    trends: dfr_plugin_sdk::BatchReader,
    pairs: &[(String, String)],
    class: Option<&str>,
) -> Result<TrendsByObject> {
    let mut out = TrendsByObject::new();
    let schema = trends.schema();
    let column = |name: &str| {
        schema.index_of(name).with_context(|| format!("the trends have no column '{name}'"))
    };
    let columns = [
        column("object_id")?,
        column("label")?,
        column("a")?,
        column("b")?,
        column("t")?,
        column(crate::mine::VALUE_COLUMN)?,
    ];
    for batch in trends {
        let batch = batch?;
        let s = |i: usize| batch.column(columns[i]).as_string::<i32>().clone();
        let (ids, labels, a, b) = (s(0), s(1), s(2), s(3));
        let t = batch.column(columns[4]).as_primitive::<Int64Type>().clone();
        let v = batch.column(columns[5]).as_primitive::<Float64Type>().clone();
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

/// Draws a run's trends into `request.out` (written atomically).
pub async fn plot(ws: &Workspace, request: &PlotRequest) -> Result<Drawn> {
    let png = match request.out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase) {
        Some(e) if e == "svg" => false,
        Some(e) if e == "png" => true,
        _ => bail!("--out {}: the file must end in .svg or .png", request.out.display()),
    };
    if request.width < 200
        || request.height < 150
        || request.width > 10_000
        || request.height > 10_000
    {
        bail!("--width and --height must be between 200×150 and 10000×10000 pixels");
    }
    // The run must have trends, and the class and pair asked for (an error lists what it has).
    let asked = TrendQuery {
        pair: request.pair.clone(),
        class: request.class.clone(),
        ..TrendQuery::default()
    };
    ws.checked_trends_run(request.run, &asked).await?;
    let pairs: Vec<(String, String)> = match (&request.pair, &request.class, request.top) {
        (Some(p), _, _) => vec![p.clone()],
        (None, Some(class), Some(k)) => {
            let q =
                TrendQuery { class: Some(class.clone()), top: Some(k), ..TrendQuery::default() };
            ws.class_trends(request.run, &q).await?.into_iter().map(|r| (r.a, r.b)).collect()
        }
        _ => bail!("give --pair A,B, or --class C with --top K"),
    };
    let value_label = run_value_label(ws, request.run).await?;
    let trends = run_trends(ws, request.run, &pairs, request.class.as_deref()).await?;
    if trends.is_empty() {
        bail!(
            "run {} has no trends for {:?}{}",
            request.run,
            pairs,
            request.class.as_ref().map_or(String::new(), |c| format!(" in class '{c}'"))
        );
    }
    let mut lines = Vec::new();
    let title;
    match (&request.class, pairs.len()) {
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
    let title = if value_label == "dFr" { title } else { format!("{value_label}: {title}") };
    let svg = draw(&title, &value_label, &lines, request.width, request.height)?;
    let bytes = if png { figure::rasterise(&svg, 1.0)? } else { svg.into_bytes() };
    write_atomically(&request.out, &bytes)?;
    Ok(Drawn { lines: lines.len(), title, value_label })
}

/// The face every figure's text is set in (mapped to DejaVu Sans when rasterised).
const FONT: &str = "sans-serif";

/// One entry of the legend: its text, how its line is drawn (`None`: the thin grey lines of
/// the class's objects) and, when the peaks are listed there, its line's peak.
struct Entry {
    text: String,
    style: Option<SeriesStyle>,
    peak: Option<String>,
}

/// Where the peaks' labels go.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Peaks {
    /// Beside their marks in the plot.
    InPlot,
    /// In a column of the legend, when the plot has no room for them near their marks.
    InLegend,
}

/// How far (in label heights) a label may be moved from its mark before the peaks are listed
/// in the legend instead: further, it would name a point it no longer sits by.
const MOST_LABEL_MOVE: f64 = 4.0;

/// Draws the figure: the lines in the plot area, the legend in a panel to its right, outside
/// the data, and below the plot a note naming the lines that coincide. Each coloured line's
/// peak is marked and labelled beside its mark, the labels moved up or down until none overlaps
/// another or a mark; in a plot too crowded for that, the peaks are listed in the legend.
fn draw(title: &str, value_label: &str, lines: &[Line], width: u32, height: u32) -> Result<String> {
    match render(title, value_label, lines, width, height, Peaks::InPlot)? {
        Some(svg) => Ok(svg),
        None => render(title, value_label, lines, width, height, Peaks::InLegend)?
            .context("the peaks fit in the legend"),
    }
}

/// The figure with its peaks labelled as `peaks_at` says; `None` when they are to go in the
/// plot and some label finds no place near its mark.
fn render(
    title: &str,
    value_label: &str,
    lines: &[Line],
    width: u32,
    height: u32,
    peaks_at: Peaks,
) -> Result<Option<String>> {
    let t_max = lines.iter().map(|l| l.values.len()).max().unwrap_or(1).max(1);
    let all = lines.iter().flat_map(|l| l.values.iter().flatten().copied());
    let (lo, hi) = all.fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = ((hi - lo) * 0.12).max(1e-3);
    let coloured: Vec<usize> = (0..lines.len()).filter(|&i| lines[i].bold).collect();
    let style_of = |i: usize| coloured.iter().position(|&c| c == i).map(series_style);
    let objects = lines.len() - coloured.len();

    // Lines identical at every t are drawn over one another: the legend and a note say so.
    let values: Vec<&[Option<f64>]> = lines.iter().map(|l| l.values.as_slice()).collect();
    let groups = coincident_groups(&values);
    let same_as = |i: usize| groups.iter().find(|g| g[1..].contains(&i)).map(|g| g[0]);
    // A line drawn over an identical one shares its peak: that is labelled once.
    let mut peaks = Vec::new();
    for &i in coloured.iter().filter(|&&i| same_as(i).is_none()) {
        let summary = TrendSummary::of(&lines[i].values, f64::INFINITY);
        if let (Some(t), Some(v)) = (summary.peak_t, summary.peak_value) {
            peaks.push((i, t, v));
        }
    }
    let mut entries = Vec::new();
    if objects > 0 {
        let text = format!("each object ({objects})");
        entries.push(Entry { text, style: None, peak: None });
    }
    for &i in &coloured {
        let text = match same_as(i) {
            Some(first) => format!("{} (= {})", lines[i].name, lines[first].name),
            None => lines[i].name.clone(),
        };
        let peak = peaks
            .iter()
            .find(|p| p.0 == i && peaks_at == Peaks::InLegend)
            .map(|&(_, t, v)| peak_label(t, v));
        entries.push(Entry { text, style: style_of(i), peak });
    }
    let note = (!groups.is_empty()).then(|| {
        let named: Vec<String> = groups
            .iter()
            .map(|g| g.iter().map(|&i| lines[i].name.as_str()).collect::<Vec<_>>().join(" = "))
            .collect();
        format!("Identical at every t, drawn over one another: {}.", named.join("; "))
    });

    let (w, h) = (width as f64, height as f64);
    let legend_font = 14.0;
    let peak_font = 13.0;
    let peak_w = |e: &Entry| e.peak.as_deref().map_or(0.0, |p| text_width(p, peak_font) + 12.0);
    let longest =
        entries.iter().map(|e| text_width(&e.text, legend_font) + peak_w(e)).fold(0.0, f64::max);
    let legend_w = (longest + 56.0).clamp(120.0, w * 0.4).round();
    let note_lines = note.as_deref().map_or(Vec::new(), |n| wrap(n, 13.0, w - 32.0, 3));
    let note_h = 18 * note_lines.len() as u32;

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing_error)?;
        let (chart_area, _) = root.split_horizontally(width - legend_w as u32);
        let (chart_area, _) = chart_area.split_vertically(height - note_h);
        // As many decimals as the y ticks (about five over the range) need.
        let decimals = (-((hi - lo + 2.0 * pad) / 5.0).log10().floor()).clamp(0.0, 6.0) as usize;
        // Integer ticks, about one per 45 pixels of the plot's width.
        let plot_w = w - legend_w - 2.0 * 16.0 - 72.0;
        let ticks = integer_ticks(1, t_max as i64, (plot_w / 45.0) as usize);
        let mut chart = ChartBuilder::on(&chart_area)
            .caption(title, (FONT, 22))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(0.6f64..t_max as f64 + 0.4, (lo - pad)..(hi + pad))
            .map_err(drawing_error)?;
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        chart
            .configure_mesh()
            .x_desc("time point t")
            .y_desc(format!("covariance in {value_label}"))
            .x_labels(0)
            .y_label_formatter(&|v| number(*v, decimals))
            .disable_x_mesh()
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 16))
            .light_line_style(WHITE)
            .bold_line_style(BLACK.mix(0.08))
            .draw()
            .map_err(drawing_error)?;
        let pixel = |t: usize, v: f64| chart.backend_coord(&((t + 1) as f64, v));
        // t is an integer: its ticks are drawn here, the mesh's would be 1.0, 1.5, 2.0, ….
        let label = anchored(15.0, HPos::Center, VPos::Top);
        for &t in &ticks {
            let (x, _) = pixel(t as usize - 1, 0.0);
            let grid = vec![(x, ys.start), (x, ys.end)];
            root.draw(&PathElement::new(grid, BLACK.mix(0.08))).map_err(drawing_error)?;
            let tick = vec![(x, ys.end), (x, ys.end + 5)];
            root.draw(&PathElement::new(tick, BLACK)).map_err(drawing_error)?;
            root.draw(&Text::new(t.to_string(), (x, ys.end + 8), label.clone()))
                .map_err(drawing_error)?;
        }
        if lo < 0.0 {
            let zero = vec![pixel(0, 0.0), pixel(t_max - 1, 0.0)];
            root.draw(&PathElement::new(zero, BLACK.mix(0.4))).map_err(drawing_error)?;
        }
        // The objects' thin grey lines first, then the coloured ones over them.
        let order = (0..lines.len()).filter(|&i| !lines[i].bold).chain(coloured.iter().copied());
        for i in order {
            let style = style_of(i);
            for run in runs(&lines[i].values) {
                let points: Vec<(i32, i32)> = run.iter().map(|&(t, v)| pixel(t, v)).collect();
                draw_line(&root, &points, style, coloured.len())?;
            }
        }

        // Peaks: marked on their line, labelled beside the mark without covering another.
        let peaks: Vec<(usize, usize, f64, (i32, i32))> =
            peaks.iter().map(|&(i, t, v)| (i, t, v, pixel(t - 1, v))).collect();
        let label_font = 14.0;
        let label_h = label_font + 4.0;
        let marks: Vec<Rect> = peaks
            .iter()
            .map(|&(.., (x, y))| Rect { x: x as f64 - 7.0, y: y as f64 - 7.0, w: 14.0, h: 14.0 })
            .collect();
        let wanted: Vec<Rect> = peaks
            .iter()
            .map(|&(_, t, v, (x, y))| {
                let w = text_width(&peak_label(t, v), label_font) + 8.0;
                let right = x as f64 + 10.0 + w <= xs.end as f64;
                let x = if right { x as f64 + 10.0 } else { x as f64 - 10.0 - w };
                let y = if v >= 0.0 { y as f64 - label_h - 6.0 } else { y as f64 + 6.0 };
                Rect { x, y, w, h: label_h }
            })
            .collect();
        let placed = match peaks_at {
            Peaks::InPlot => {
                place_labels(&wanted, &marks, ys.start as f64 + 2.0, ys.end as f64 - 2.0, 2.0)
            }
            Peaks::InLegend => vec![None; wanted.len()],
        };
        let near = |(want, spot): (&Rect, &Option<Rect>)| {
            spot.is_some_and(|r| (r.y - want.y).abs() <= MOST_LABEL_MOVE * label_h)
        };
        if peaks_at == Peaks::InPlot && !wanted.iter().zip(&placed).all(near) {
            return Ok(None);
        }
        for (&(i, t, v, (x, y)), spot) in peaks.iter().zip(&placed) {
            let style = style_of(i).unwrap_or(series_style(0));
            let colour = style.colour;
            draw_marker(&root, style.marker, (x, y), 6, colour, true)?;
            let Some(r) = spot else { continue };
            // A label moved off its place is tied to its peak by a thin line.
            let (cx, cy) = (if r.x > x as f64 { r.x } else { r.x + r.w }, r.y + r.h / 2.0);
            if (cy - y as f64).abs() > label_h + 8.0 {
                let tie = vec![(x, y), (cx as i32, cy as i32)];
                root.draw(&PathElement::new(tie, colour.stroke_width(1))).map_err(drawing_error)?;
            }
            let corners = [(r.x as i32, r.y as i32), ((r.x + r.w) as i32, (r.y + r.h) as i32)];
            root.draw(&Rectangle::new(corners, WHITE.mix(0.9).filled())).map_err(drawing_error)?;
            root.draw(&Rectangle::new(corners, colour.stroke_width(2))).map_err(drawing_error)?;
            let text = (FONT, label_font).into_font().color(&BLACK);
            root.draw(&Text::new(peak_label(t, v), (r.x as i32 + 4, r.y as i32 + 3), text))
                .map_err(drawing_error)?;
        }

        // The legend, right of the plot, from the height of its top; rows closer together
        // when many.
        let x0 = (w - legend_w + 6.0) as i32;
        let room = (ys.end - ys.start - 4).max(1);
        let row = (room / entries.len().max(1) as i32).clamp(15, 22);
        let mut y = ys.start + 4;
        let font = (FONT, legend_font).into_font();
        let right = anchored(peak_font, HPos::Right, VPos::Top);
        for entry in &entries {
            let sample = vec![(x0, y + 8), (x0 + 34, y + 8)];
            draw_line(&root, &sample, entry.style, coloured.len())?;
            if let Some(style) = entry.style {
                draw_marker(&root, style.marker, (x0 + 17, y + 8), 4, style.colour, true)?;
            }
            let text = fit_text(&entry.text, legend_font, legend_w - 52.0 - peak_w(entry));
            root.draw(&Text::new(text, (x0 + 42, y), font.clone())).map_err(drawing_error)?;
            if let Some(peak) = &entry.peak {
                root.draw(&Text::new(peak.clone(), (width as i32 - 6, y + 1), right.clone()))
                    .map_err(drawing_error)?;
            }
            y += row;
        }
        for (k, line) in note_lines.iter().enumerate() {
            let at = (16, (h as u32 - note_h) as i32 + 18 * k as i32);
            root.draw(&Text::new(line.clone(), at, (FONT, 13))).map_err(drawing_error)?;
        }
        root.present().map_err(drawing_error)?;
    }
    Ok(Some(svg))
}

/// Text anchored at `h` horizontally and `v` vertically.
fn anchored(size: f64, h: HPos, v: VPos) -> TextStyle<'static> {
    TextStyle::from((FONT, size).into_font()).pos(Pos::new(h, v))
}

/// A peak's label: its t and value.
fn peak_label(t: usize, v: f64) -> String {
    format!("t={t}: {}", number(v, 3))
}

/// A number with this many decimals as print sets it: a true minus sign, and no "−0.0".
fn number(v: f64, decimals: usize) -> String {
    let text = format!("{v:.decimals$}");
    match text.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        Some(rest) => format!("−{rest}"),
        None => text,
    }
}

/// The runs of a line's present values, as (t − 1, value): a missing value breaks the line.
fn runs(values: &[Option<f64>]) -> Vec<Vec<(usize, f64)>> {
    let mut out: Vec<Vec<(usize, f64)>> = vec![Vec::new()];
    for (t, v) in values.iter().enumerate() {
        match v {
            Some(v) => out.last_mut().map_or((), |run| run.push((t, *v))),
            None => out.push(Vec::new()),
        }
    }
    out.retain(|run| !run.is_empty());
    out
}

/// A line through these pixels in its style (`None`: an object's thin grey line), its points
/// marked; a lone point is only marked.
fn draw_line<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    points: &[(i32, i32)],
    style: Option<SeriesStyle>,
    lines: usize,
) -> Result<()> {
    let Some(style) = style else {
        if points.len() < 2 {
            return Ok(());
        }
        return area
            .draw(&PathElement::new(points.to_vec(), BLACK.mix(0.28).stroke_width(1)))
            .map_err(drawing_error);
    };
    let stroke = style.colour.stroke_width(if lines > 7 { 2 } else { 3 });
    let pieces = if style.dashed { dashes(points, 9.0, 5.0) } else { vec![points.to_vec()] };
    // A path of one pixel has no length to stroke.
    for piece in pieces.into_iter().filter(|p| p.windows(2).any(|w| w[0] != w[1])) {
        area.draw(&PathElement::new(piece, stroke)).map_err(drawing_error)?;
    }
    if points.len() > 2 || points.len() == 1 {
        for &p in points {
            draw_marker(area, style.marker, p, 3, style.colour, false)?;
        }
    }
    Ok(())
}

/// A marker of radius `r` at `at`; a peak's (`outlined`) has a black rim.
fn draw_marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    marker: Marker,
    at: (i32, i32),
    r: i32,
    colour: RGBColor,
    outlined: bool,
) -> Result<()> {
    match marker_polygon(marker, at, r) {
        None => {
            area.draw(&Circle::new(at, r, colour.filled())).map_err(drawing_error)?;
            if outlined {
                area.draw(&Circle::new(at, r, BLACK.stroke_width(1))).map_err(drawing_error)?;
            }
        }
        Some(points) => {
            area.draw(&Polygon::new(points.clone(), colour.filled())).map_err(drawing_error)?;
            if outlined {
                let mut rim = points;
                rim.push(rim[0]);
                area.draw(&PathElement::new(rim, BLACK.stroke_width(1))).map_err(drawing_error)?;
            }
        }
    }
    Ok(())
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let cannot = || format!("cannot write {}", path.display());
    let temp = dfr_core::atomic::AtomicFile::create(path).with_context(cannot)?;
    std::io::Write::write_all(&mut temp.file(), bytes).with_context(cannot)?;
    temp.commit().with_context(cannot)
}
