//! What every figure dfr draws shares, so that the trend plots (`dfr plot`) and the study
//! report's plots look alike and read well in print: a colour-blind-safe palette extended with
//! dashes and marker shapes, integer ticks, peak labels that never overlap, the note on lines
//! that coincide, the cliques of a critical-difference diagram, a sequential colour scale, and
//! the rasteriser that turns the SVG into a PNG.

use std::sync::{Arc, OnceLock};

use crate::error::{AppError, Context as _, Result};
use plotters::style::RGBColor;

/// plotters' drawing errors as the binary's errors.
pub fn drawing_error(e: impl std::fmt::Display) -> AppError {
    AppError::invalid(format!("drawing the figure: {e}"))
}

/// Okabe and Ito's colour-blind-safe palette (2008) without its yellow, which is too pale on a
/// white page; a figure with more lines than colours goes round again dashed, then with other
/// marker shapes (see [`series_style`]).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(230, 159, 0),   // orange
    RGBColor(0, 0, 0),       // black
];

/// The shape marking a line's points, so that lines of the same colour stay apart in grey
/// print too.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    Circle,
    Triangle,
    Square,
    Diamond,
}

/// How the i-th line of a figure is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeriesStyle {
    pub colour: RGBColor,
    pub dashed: bool,
    pub marker: Marker,
}

/// The i-th line's style: the palette's colours in turn, solid with circles the first round,
/// dashed with triangles the second (14 lines, the MIRA robot's actions, all differ), then
/// squares and diamonds.
pub fn series_style(i: usize) -> SeriesStyle {
    let round = i / PALETTE.len();
    let markers = [Marker::Circle, Marker::Triangle, Marker::Square, Marker::Diamond];
    SeriesStyle {
        colour: PALETTE[i % PALETTE.len()],
        dashed: round % 2 == 1,
        marker: markers[round % markers.len()],
    }
}

/// The polygon of a marker of radius `r` centred on (x, y), in pixels (a circle is `None`:
/// it is drawn as a circle).
pub fn marker_polygon(marker: Marker, (x, y): (i32, i32), r: i32) -> Option<Vec<(i32, i32)>> {
    match marker {
        Marker::Circle => None,
        Marker::Triangle => Some(vec![(x, y - r - 1), (x + r + 1, y + r), (x - r - 1, y + r)]),
        Marker::Square => {
            Some(vec![(x - r, y - r), (x + r, y - r), (x + r, y + r), (x - r, y + r)])
        }
        Marker::Diamond => {
            Some(vec![(x, y - r - 1), (x + r + 1, y), (x, y + r + 1), (x - r - 1, y)])
        }
    }
}

/// The dashes of a polyline in pixels: `dash` pixels drawn, `gap` left out, along the whole
/// line (plotters draws no dashed paths of its own outside a chart).
pub fn dashes(points: &[(i32, i32)], dash: f64, gap: f64) -> Vec<Vec<(i32, i32)>> {
    let mut out = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    let (mut drawing, mut left) = (true, dash);
    for w in points.windows(2) {
        let (a, b) = ((w[0].0 as f64, w[0].1 as f64), (w[1].0 as f64, w[1].1 as f64));
        let length = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let mut done = 0.0;
        if drawing && current.is_empty() {
            current.push(a);
        }
        while length - done > left {
            done += left;
            let p = (a.0 + (b.0 - a.0) * done / length, a.1 + (b.1 - a.1) * done / length);
            if drawing {
                current.push(p);
                out.push(std::mem::take(&mut current));
            } else {
                current.push(p);
            }
            drawing = !drawing;
            left = if drawing { dash } else { gap };
        }
        left -= length - done;
        if drawing {
            current.push(b);
        }
    }
    if current.len() > 1 {
        out.push(current);
    }
    out.into_iter()
        .map(|d| d.into_iter().map(|(x, y)| (x.round() as i32, y.round() as i32)).collect())
        .collect()
}

/// Integer ticks between `first` and `last` (both included in the range), at most `most` of
/// them: every integer when they fit, else every other one from `first`, else the multiples of
/// 5, 10, 20, 50, … with `first` added when the first multiple is at least half a step away.
pub fn integer_ticks(first: i64, last: i64, most: usize) -> Vec<i64> {
    if last < first {
        return Vec::new();
    }
    let most = most.max(2);
    let mut step = 1i64;
    loop {
        let mut ticks: Vec<i64> = if step <= 2 {
            (first..=last).step_by(step as usize).collect()
        } else {
            let start = first.div_euclid(step) * step;
            (0..)
                .map(|i| start + i * step)
                .skip_while(|&t| t < first)
                .take_while(|&t| t <= last)
                .collect()
        };
        if ticks.first().is_none_or(|&t| 2 * (t - first) >= step && t != first) {
            ticks.insert(0, first);
        }
        if ticks.len() <= most {
            return ticks;
        }
        // 1, 2, 5, 10, 20, 50, …
        step = match step {
            s if s.to_string().starts_with('2') => s / 2 * 5,
            s => s * 2,
        };
    }
}

/// A box in pixels: its top-left corner, width and height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
}

impl Rect {
    /// Whether the two boxes share more than an edge, with `gap` pixels kept between them.
    pub fn overlaps(&self, other: &Rect, gap: f64) -> bool {
        self.x < other.x + other.w + gap
            && other.x < self.x + self.w + gap
            && self.y < other.y + other.h + gap
            && other.y < self.y + self.h + gap
    }
}

/// Places labels by moving each up or down only. From the top down (by wanted height), each
/// label takes the free place nearest its wanted box: not overlapping the labels placed before
/// it nor any obstacle (such as the points the labels name), inside `top..bottom`, and below the
/// labels above it in its column when it can, so a crowd keeps the order of its points. A label
/// with no free place is `None` (the caller lists it elsewhere). Free places lie at the wanted
/// height, against the bounds, or just above or below a box already there, so those are the
/// candidates tried. The answer is in the order given.
pub fn place_labels(
    wanted: &[Rect],
    obstacles: &[Rect],
    top: f64,
    bottom: f64,
    gap: f64,
) -> Vec<Option<Rect>> {
    let mut order: Vec<usize> = (0..wanted.len()).collect();
    order.sort_by(|&a, &b| wanted[a].y.total_cmp(&wanted[b].y));
    let mut placed: Vec<Rect> = Vec::new();
    let mut out = vec![None; wanted.len()];
    for k in order {
        let want = &wanted[k];
        let fits = |y: f64| y >= top && y + want.h <= bottom;
        let mut candidates = vec![want.y, top, bottom - want.h];
        for other in placed.iter().chain(obstacles) {
            candidates.push(other.y - want.h - gap);
            candidates.push(other.y + other.h + gap);
        }
        let free: Vec<Rect> = candidates
            .into_iter()
            .filter(|&y| fits(y))
            .map(|y| Rect { y, ..*want })
            .filter(|r| !placed.iter().chain(obstacles).any(|o| r.overlaps(o, gap * 0.5)))
            .collect();
        let in_order =
            |r: &&Rect| placed.iter().all(|p| r.x >= p.x + p.w || p.x >= r.x + r.w || r.y >= p.y);
        let nearest = |a: &&Rect, b: &&Rect| (a.y - want.y).abs().total_cmp(&(b.y - want.y).abs());
        let best =
            free.iter().filter(in_order).min_by(nearest).or_else(|| free.iter().min_by(nearest));
        if let Some(&r) = best {
            placed.push(r);
            out[k] = Some(r);
        }
    }
    out
}

/// The width in pixels of `text` at plotters' font size `size` (the SVG's font is
/// `size / 1.24` px), as DejaVu Sans sets it, rounded up: figures lay labels out with it, so an
/// estimate too wide only costs space while one too narrow lets labels touch.
pub fn text_width(text: &str, size: f64) -> f64 {
    let em = size / 1.24;
    text.chars()
        .map(|c| match c {
            'i' | 'j' | 'l' | 'I' | '!' | '|' | '.' | ',' | ':' | ';' | '\'' => 0.32,
            'f' | 't' | 'r' | ' ' | '(' | ')' | '/' | '[' | ']' => 0.42,
            'm' | 'w' | 'M' | 'W' | '=' | '+' | '−' | '±' | '≡' | '%' => 0.9,
            c if c.is_uppercase() => 0.74,
            _ => 0.64,
        })
        .sum::<f64>()
        * em
}

/// `text` cut to at most `width` pixels at `size`, ending in "…" when cut.
pub fn fit_text(text: &str, size: f64, width: f64) -> String {
    if text_width(text, size) <= width {
        return text.to_string();
    }
    let mut out: String = text.to_string();
    while !out.is_empty() && text_width(&format!("{out}…"), size) > width {
        out.pop();
    }
    format!("{out}…")
}

/// `text` in lines of at most `width` pixels at `size`, at most `most` of them (the last cut
/// with "…" when more would be needed).
pub fn wrap(text: &str, size: f64, width: f64, most: usize) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut current = String::new();
    for word in text.split(' ') {
        let longer =
            if current.is_empty() { word.to_string() } else { format!("{current} {word}") };
        if text_width(&longer, size) <= width || current.is_empty() {
            current = longer;
        } else {
            out.push(std::mem::replace(&mut current, word.to_string()));
        }
    }
    out.push(current);
    if out.len() > most {
        let rest = out[most - 1..].join(" ");
        out.truncate(most - 1);
        out.push(fit_text(&rest, size, width));
    }
    out
}

/// The groups of lines that are identical at every t (the same values, missing at the same
/// t), each of two or more lines and in the order the lines come: drawn over one another they
/// look like one line, so the figure says which they are.
pub fn coincident_groups(lines: &[&[Option<f64>]]) -> Vec<Vec<usize>> {
    let same = |a: &[Option<f64>], b: &[Option<f64>]| {
        let n = a.len().max(b.len());
        let at = |v: &[Option<f64>], i: usize| v.get(i).copied().flatten();
        (0..n).any(|i| at(a, i).is_some())
            && (0..n).all(|i| match (at(a, i), at(b, i)) {
                (None, None) => true,
                (Some(x), Some(y)) => (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1.0),
                _ => false,
            })
    };
    let mut grouped = vec![false; lines.len()];
    let mut out = Vec::new();
    for i in 0..lines.len() {
        if grouped[i] {
            continue;
        }
        let group: Vec<usize> = std::iter::once(i)
            .chain((i + 1..lines.len()).filter(|&j| !grouped[j] && same(lines[i], lines[j])))
            .collect();
        if group.len() > 1 {
            for &j in &group {
                grouped[j] = true;
            }
            out.push(group);
        }
    }
    out
}

/// The cliques of a critical-difference diagram (Demšar 2006): the methods, best average rank
/// first, in maximal runs whose ranks differ by less than `cd` — the groups no test at this
/// level tells apart, joined by a thick line. Each clique holds two or more methods (their
/// indices into `ranks`, best first); a clique inside another is left out.
pub fn cliques(ranks: &[f64], cd: f64) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..ranks.len()).collect();
    order.sort_by(|&a, &b| ranks[a].total_cmp(&ranks[b]).then(a.cmp(&b)));
    let mut out = Vec::new();
    let mut reached = 0;
    for i in 0..order.len() {
        let mut j = i;
        while j + 1 < order.len() && ranks[order[j + 1]] - ranks[order[i]] < cd {
            j += 1;
        }
        if j > i && (out.is_empty() || j > reached) {
            out.push(order[i..=j].to_vec());
            reached = j;
        }
    }
    out
}

/// A sequential colour scale from near-white (0) to dark blue (1), ColorBrewer's "Blues": it
/// darkens steadily, so it reads the same to colour-blind readers and in grey print.
pub fn blues(share: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [247.0, 251.0, 255.0]),
        (0.25, [198.0, 219.0, 239.0]),
        (0.5, [107.0, 174.0, 214.0]),
        (0.75, [33.0, 113.0, 181.0]),
        (1.0, [8.0, 48.0, 107.0]),
    ];
    let s = if share.is_finite() { share.clamp(0.0, 1.0) } else { 0.0 };
    let k = STOPS.iter().position(|(at, _)| *at >= s).unwrap_or(STOPS.len() - 1).max(1);
    let ((a, ca), (b, cb)) = (STOPS[k - 1], STOPS[k]);
    let f = (s - a) / (b - a);
    let mix = |i: usize| (ca[i] + (cb[i] - ca[i]) * f).round() as u8;
    RGBColor(mix(0), mix(1), mix(2))
}

/// Whether text on this background should be white rather than black (relative luminance).
pub fn needs_light_text(c: RGBColor) -> bool {
    luminance(c) < 0.35
}

/// WCAG's relative luminance of a colour, 0 (black) to 1 (white).
pub fn luminance(c: RGBColor) -> f64 {
    let lin = |v: u8| {
        let v = v as f64 / 255.0;
        if v <= 0.04045 { v / 12.92 } else { ((v + 0.055) / 1.055).powf(2.4) }
    };
    0.2126 * lin(c.0) + 0.7152 * lin(c.1) + 0.0722 * lin(c.2)
}

/// The system's fonts, loaded once per process (a report rasterises many figures), with
/// plotters' `sans-serif` mapped to DejaVu Sans when the machine has it.
fn fonts() -> Arc<resvg::usvg::fontdb::Database> {
    static FONTS: OnceLock<Arc<resvg::usvg::fontdb::Database>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            let mut fonts = resvg::usvg::fontdb::Database::new();
            fonts.load_system_fonts();
            let family = fonts
                .faces()
                .flat_map(|f| f.families.iter().map(|(name, _)| name.clone()))
                .find(|name| name == "DejaVu Sans")
                .or_else(|| {
                    fonts.faces().next().and_then(|f| f.families.first().map(|(n, _)| n.clone()))
                });
            if let Some(family) = family {
                fonts.set_sans_serif_family(family);
            }
            Arc::new(fonts)
        })
        .clone()
}

/// The SVG as a PNG of `scale` times its size (text drawn with the system's fonts).
pub fn rasterise(svg: &str, scale: f32) -> Result<Vec<u8>> {
    let options = resvg::usvg::Options { fontdb: fonts(), ..Default::default() };
    let tree = resvg::usvg::Tree::from_str(svg, &options)
        .map_err(|e| AppError::invalid(format!("rendering the figure: {e}")))?;
    let size = tree.size();
    let (width, height) =
        ((size.width() * scale).round() as u32, (size.height() * scale).round() as u32);
    let mut pixmap =
        resvg::tiny_skia::Pixmap::new(width, height).context("allocating the image")?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    let transform = resvg::tiny_skia::Transform::from_scale(scale, scale);
    resvg::render(&tree, transform, &mut pixmap.as_mut());
    pixmap.encode_png().map_err(|e| AppError::invalid(format!("encoding the PNG: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourteen_lines_have_fourteen_styles_and_no_colour_is_pale() {
        let styles: Vec<SeriesStyle> = (0..14).map(series_style).collect();
        for (i, a) in styles.iter().enumerate() {
            for b in &styles[i + 1..] {
                assert_ne!(a, b);
            }
        }
        for c in PALETTE {
            // Legible on white: darker than Okabe–Ito's yellow (luminance 0.79).
            assert!(luminance(c) < 0.5, "{c:?} is too pale");
        }
        assert!(!styles[3].dashed && styles[10].dashed);
        assert_eq!(styles[10].marker, Marker::Triangle);
    }

    #[test]
    fn ticks_are_integers_within_the_range_and_at_most_as_many_as_asked() {
        assert_eq!(integer_ticks(1, 9, 20), (1..=9).collect::<Vec<_>>());
        assert_eq!(integer_ticks(1, 9, 5), vec![1, 3, 5, 7, 9]);
        assert_eq!(integer_ticks(1, 19, 5), vec![1, 5, 10, 15]);
        assert_eq!(integer_ticks(1, 99, 12), vec![1, 10, 20, 30, 40, 50, 60, 70, 80, 90]);
        assert_eq!(integer_ticks(1, 1, 10), vec![1]);
        assert!(integer_ticks(3, 2, 10).is_empty());
        for last in 1..300 {
            for most in 2..15 {
                let ticks = integer_ticks(1, last, most);
                assert!(!ticks.is_empty() && ticks.len() <= most, "1..{last}, {most}: {ticks:?}");
                assert!(ticks.windows(2).all(|w| w[0] < w[1]));
                assert!(ticks.iter().all(|t| (1..=last).contains(t)));
                assert_eq!(ticks[0], 1, "t = 1 is ticked");
            }
        }
    }

    /// A small deterministic generator, so the test needs no dependency.
    fn lcg(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn placed_labels_never_overlap_and_stay_near_their_points() {
        // Four labels wanted at the same place (put, top 5: four peaks at t = 8).
        let want = Rect { x: 500.0, y: 100.0, w: 80.0, h: 14.0 };
        let placed = place_labels(&[want; 4], &[], 40.0, 400.0, 2.0);
        let boxes: Vec<Rect> = placed.iter().map(|p| p.expect("room for all")).collect();
        assert_eq!(boxes[0], want, "the first keeps its place");
        for (i, a) in boxes.iter().enumerate() {
            for b in &boxes[i + 1..] {
                assert!(!a.overlaps(b, 0.0), "{a:?} {b:?}");
            }
            // Stacked in a column: the fourth is three labels from its place.
            assert!((a.y - want.y).abs() <= 3.0 * (14.0 + 2.0), "near its point: {a:?}");
        }
        // A crowd keeps the order of its points, top to bottom, whatever order it comes in.
        let crowd: Vec<Rect> =
            [108.0, 100.0, 109.0, 101.0].iter().map(|&y| Rect { y, ..want }).collect();
        let placed: Vec<f64> = place_labels(&crowd, &[], 40.0, 400.0, 2.0)
            .iter()
            .map(|p| p.expect("room").y)
            .collect();
        assert!(
            placed[1] < placed[3] && placed[3] < placed[0] && placed[0] < placed[2],
            "{placed:?}"
        );
        // Random crowds: never an overlap, never outside the bounds, nothing lost with room.
        let mut state = 7u64;
        for _ in 0..300 {
            let n = 1 + (lcg(&mut state) * 14.0) as usize;
            let wanted: Vec<Rect> = (0..n)
                .map(|_| Rect {
                    x: 100.0 + lcg(&mut state) * 300.0,
                    y: 20.0 + lcg(&mut state) * 300.0,
                    w: 40.0 + lcg(&mut state) * 80.0,
                    h: 14.0,
                })
                .collect();
            let points: Vec<Rect> = wanted
                .iter()
                .map(|r| Rect { x: r.x - 12.0, y: r.y + 16.0, w: 8.0, h: 8.0 })
                .collect();
            let placed = place_labels(&wanted, &points, 0.0, 600.0, 2.0);
            let boxes: Vec<Rect> = placed.iter().flatten().copied().collect();
            assert_eq!(boxes.len(), n, "600 px hold 14 labels and their points");
            for (i, a) in boxes.iter().enumerate() {
                assert!(a.y >= 0.0 && a.y + a.h <= 600.0);
                assert!(points.iter().all(|p| !a.overlaps(p, 0.0)), "{a:?} covers a point");
                for b in &boxes[i + 1..] {
                    assert!(!a.overlaps(b, 0.0), "{a:?} {b:?}");
                }
            }
        }
        // No room: what does not fit is None, what does is still apart.
        let placed = place_labels(&[want; 5], &[], 100.0, 140.0, 2.0);
        assert_eq!(placed.iter().flatten().count(), 2);
    }

    #[test]
    fn dashes_cover_the_line_in_pieces() {
        let d = dashes(&[(0, 0), (100, 0)], 6.0, 4.0);
        assert_eq!(d.len(), 10);
        assert_eq!(d[0], vec![(0, 0), (6, 0)]);
        assert_eq!(d[1], vec![(10, 0), (16, 0)]);
        // Across a corner a dash bends with the line.
        let d = dashes(&[(0, 0), (4, 0), (4, 10)], 6.0, 4.0);
        assert_eq!(d[0], vec![(0, 0), (4, 0), (4, 2)]);
    }

    #[test]
    fn identical_lines_are_grouped() {
        let a = [Some(1.0), Some(2.0), None];
        let b = [Some(1.0), Some(2.0), None];
        let c = [Some(1.0), Some(2.5), None];
        let d = [None, None, None];
        let e = [None, None, None];
        let f = [Some(1.0), Some(2.0)];
        let groups = coincident_groups(&[&a, &c, &b, &d, &e, &f]);
        // A trailing missing value is no difference; lines with no value at all draw nothing.
        assert_eq!(groups, vec![vec![0, 2, 5]]);
        assert!(coincident_groups(&[&a, &c]).is_empty());
    }

    #[test]
    fn cliques_join_methods_closer_than_the_critical_difference() {
        // Sorted 1.0, 2.0, 3.5, 4.0 with CD 1.5: {0, 1} and {2, 3}; 2.0 to 3.5 is not < 1.5.
        assert_eq!(cliques(&[1.0, 2.0, 3.5, 4.0], 1.5), vec![vec![0, 1], vec![2, 3]]);
        // Given in any order, returned best first.
        assert_eq!(cliques(&[4.0, 3.5, 1.0, 2.0], 1.5), vec![vec![2, 3], vec![1, 0]]);
        // Overlapping runs are both cliques; a run inside another is not.
        assert_eq!(cliques(&[1.0, 1.8, 2.6, 3.4], 1.0), vec![vec![0, 1], vec![1, 2], vec![2, 3]]);
        assert_eq!(cliques(&[1.0, 1.2, 1.4, 4.0], 1.0), vec![vec![0, 1, 2]]);
        // Far apart: no clique; a CD beyond the whole range: one clique of all.
        assert!(cliques(&[1.0, 3.0, 5.0], 1.0).is_empty());
        assert_eq!(cliques(&[1.5, 2.5, 2.0], 2.343), vec![vec![0, 2, 1]]);
    }

    #[test]
    fn the_colour_scale_darkens_steadily() {
        let l: Vec<f64> = (0..=20).map(|i| luminance(blues(i as f64 / 20.0))).collect();
        assert!(l.windows(2).all(|w| w[1] < w[0]), "{l:?}");
        assert!(!needs_light_text(blues(0.0)) && needs_light_text(blues(1.0)));
        assert_eq!(blues(f64::NAN), blues(0.0));
    }

    #[test]
    fn long_text_is_cut_to_its_width() {
        let cut = fit_text("a_very_long_sensor_name / another_long_name", 15.0, 100.0);
        assert!(cut.ends_with('…') && text_width(&cut, 15.0) <= 100.0, "{cut}");
        assert_eq!(fit_text("lift", 15.0, 100.0), "lift");
        let lines = wrap("one two three four five six seven eight nine ten", 13.0, 80.0, 3);
        assert_eq!(lines.len(), 3);
        assert!(lines.iter().all(|l| text_width(l, 13.0) <= 80.0), "{lines:?}");
        assert!(lines[2].ends_with('…'));
        assert_eq!(wrap("short", 13.0, 80.0, 3), vec!["short"]);
    }
}
