//! The figures: time series, scenes of robots and objects, and heat maps, drawn as SVG with
//! plotters. No fonts are loaded (no font-kit): SVG text is laid out by the viewer.

use std::path::Path;

use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;

use crate::ExperimentError;

/// Drawing inside one figure: plotters' error, as text (its types are generic over the backend).
type Drawn = Result<(), String>;

/// Colours of the controllers, the same in every figure: ours black, [23] red, [26] blue, ours
/// without the affine term green.
pub const OURS: RGBColor = RGBColor(0, 0, 0);
pub const DIMAROGONAS: RGBColor = RGBColor(200, 30, 30);
pub const KRICK: RGBColor = RGBColor(30, 80, 200);
pub const OURS_NO_AFFINE: RGBColor = RGBColor(20, 140, 60);
pub const TARGET: RGBColor = RGBColor(30, 160, 60);
pub const GREY: RGBColor = RGBColor(150, 150, 150);

/// A palette for per-robot curves.
pub fn robot_color(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    P[i % P.len()]
}

/// One curve of a time-series panel.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub color: RGBColor,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Series {
        Series { label: label.into(), color, dashed: false, points }
    }

    pub fn dashed(mut self) -> Series {
        self.dashed = true;
        self
    }
}

/// A panel of curves over a common x axis.
#[derive(Clone, Debug)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_y: bool,
    pub series: Vec<Series>,
}

impl Panel {
    pub fn new(title: impl Into<String>, x_label: &str, y_label: &str) -> Panel {
        Panel {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_y: false,
            series: Vec::new(),
        }
    }

    pub fn log(mut self) -> Panel {
        self.log_y = true;
        self
    }

    pub fn with(mut self, s: Series) -> Panel {
        self.series.push(s);
        self
    }
}

/// At most this many points per drawn curve: figures stay a few hundred kB and readable.
const MAX_POINTS: usize = 600;

fn thin(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if points.len() <= MAX_POINTS {
        return points.to_vec();
    }
    let stride = points.len().div_ceil(MAX_POINTS);
    let mut out: Vec<(f64, f64)> = points.iter().step_by(stride).copied().collect();
    if let Some(last) = points.last() {
        out.push(*last);
    }
    out
}

fn dbg<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

fn svg_err<E: std::fmt::Debug>(path: &Path) -> impl FnOnce(E) -> ExperimentError + '_ {
    move |e| ExperimentError::Plot { path: path.to_path_buf(), msg: format!("{e:?}") }
}

/// Time-series panels in a grid of `cols` columns, under a common title.
pub fn panels(path: &Path, title: &str, cols: usize, panels: &[Panel]) -> Result<(), ExperimentError> {
    let rows = panels.len().div_ceil(cols);
    let size = (460 * cols as u32, 320 * rows as u32 + 40);
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(svg_err(path))?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(svg_err(path))?;
    for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
        draw_panel(area, p).map_err(|msg| ExperimentError::Plot { path: path.to_path_buf(), msg })?;
    }
    root.present().map_err(svg_err(path))?;
    Ok(())
}

fn ranges(p: &Panel) -> ((f64, f64), (f64, f64)) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &p.series {
        for &(a, b) in &s.points {
            if !a.is_finite() || !b.is_finite() || (p.log_y && b <= 0.0) {
                continue;
            }
            x = (x.0.min(a), x.1.max(a));
            y = (y.0.min(b), y.1.max(b));
        }
    }
    if !x.0.is_finite() {
        x = (0.0, 1.0);
    }
    if !y.0.is_finite() {
        y = if p.log_y { (1e-6, 1.0) } else { (0.0, 1.0) };
    }
    if x.1 <= x.0 {
        x.1 = x.0 + 1.0;
    }
    if p.log_y {
        // A floor twelve decades below the top keeps converged curves from squashing the rest.
        y.0 = y.0.max(y.1 * 1e-12);
        if y.1 <= y.0 {
            y.1 = y.0 * 10.0;
        }
        (x, (y.0 / 2.0, y.1 * 2.0))
    } else {
        let pad = ((y.1 - y.0) * 0.05).max(1e-9);
        (x, (y.0 - pad, y.1 + pad))
    }
}

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

fn draw_panel(area: &Area<'_>, p: &Panel) -> Drawn {
    let ((x0, x1), (y0, y1)) = ranges(p);
    let mut b = ChartBuilder::on(area);
    b.caption(&p.title, ("sans-serif", 16)).margin(10).x_label_area_size(36).y_label_area_size(64);
    if p.log_y {
        let mut chart = b.build_cartesian_2d(x0..x1, (y0..y1).log_scale()).map_err(dbg)?;
        chart
            .configure_mesh()
            .x_desc(&p.x_label)
            .y_desc(&p.y_label)
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(dbg)?;
        for s in &p.series {
            let pts: Vec<(f64, f64)> = thin(&s.points).into_iter().map(|(a, b)| (a, b.max(y0))).collect();
            series_into(&mut chart, s, pts)?;
        }
        legend(&mut chart, p)?;
    } else {
        let mut chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(dbg)?;
        chart.configure_mesh().x_desc(&p.x_label).y_desc(&p.y_label).draw().map_err(dbg)?;
        for s in &p.series {
            series_into(&mut chart, s, thin(&s.points))?;
        }
        legend(&mut chart, p)?;
    }
    Ok(())
}

fn series_into<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    s: &Series,
    pts: Vec<(f64, f64)>,
) -> Drawn
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let style = s.color.stroke_width(2);
    let color = s.color;
    let anno = if s.dashed {
        chart.draw_series(DashedLineSeries::new(pts, 6, 4, style)).map_err(dbg)?
    } else {
        chart.draw_series(LineSeries::new(pts, style)).map_err(dbg)?
    };
    if !s.label.is_empty() {
        anno.label(&s.label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    Ok(())
}

fn legend<'a, X, Y>(chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>, p: &Panel) -> Drawn
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    if p.series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(dbg)?;
    }
    Ok(())
}

/// Something drawn in a scene, in world coordinates (m).
#[derive(Clone, Debug)]
pub enum Item {
    /// An open polyline.
    Line { points: Vec<(f64, f64)>, color: RGBColor, width: u32, dashed: bool },
    /// Circles of `radius` pixels.
    Dots { points: Vec<(f64, f64)>, color: RGBColor, radius: u32, filled: bool },
}

impl Item {
    pub fn line(points: Vec<(f64, f64)>, color: RGBColor) -> Item {
        Item::Line { points, color, width: 1, dashed: false }
    }

    /// A closed polygon outline (first point repeated at the end).
    pub fn polygon(mut points: Vec<(f64, f64)>, color: RGBColor, dashed: bool) -> Item {
        if let Some(&p) = points.first() {
            points.push(p);
        }
        Item::Line { points, color, width: 1, dashed }
    }

    pub fn dots(points: Vec<(f64, f64)>, color: RGBColor, radius: u32, filled: bool) -> Item {
        Item::Dots { points, color, radius, filled }
    }

    fn extent(&self) -> Vec<(f64, f64)> {
        match self {
            Item::Line { points, .. } | Item::Dots { points, .. } => points.clone(),
        }
    }
}

/// One panel of a scene figure.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub title: String,
    pub items: Vec<Item>,
    /// A fixed view (centre x, centre y, half width) in m; `None` fits the items.
    pub view: Option<(f64, f64, f64)>,
}

/// A grid of scenes with equal axis scales (1 m is as long in x as in y). Each row shares one
/// view box (`shared_rows`) or each scene has its own.
pub fn scenes(
    path: &Path,
    title: &str,
    cols: usize,
    scenes: &[Scene],
    shared_rows: bool,
) -> Result<(), ExperimentError> {
    let rows = scenes.len().div_ceil(cols);
    let (pw, ph) = (330u32, 330u32);
    let root = SVGBackend::new(path, (pw * cols as u32, ph * rows as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(svg_err(path))?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(svg_err(path))?;
    let areas = root.split_evenly((rows, cols));
    for r in 0..rows {
        let row: Vec<&Scene> = scenes.iter().skip(r * cols).take(cols).collect();
        let shared = shared_rows.then(|| bounds(row.iter().flat_map(|s| &s.items)));
        for (c, s) in row.iter().enumerate() {
            let b = s.view.or(shared).unwrap_or_else(|| bounds(s.items.iter()));
            draw_scene(&areas[r * cols + c], s, b)
                .map_err(|msg| ExperimentError::Plot { path: path.to_path_buf(), msg })?;
        }
    }
    root.present().map_err(svg_err(path))?;
    Ok(())
}

/// A square view box around every item, with a 6 % margin.
fn bounds<'a>(items: impl Iterator<Item = &'a Item>) -> (f64, f64, f64) {
    let mut lo = (f64::INFINITY, f64::INFINITY);
    let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for it in items {
        for (x, y) in it.extent() {
            if x.is_finite() && y.is_finite() {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
            }
        }
    }
    if !lo.0.is_finite() {
        return (0.0, 0.0, 1.0);
    }
    let half = ((hi.0 - lo.0).max(hi.1 - lo.1) / 2.0).max(1e-6) * 1.06;
    ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0, half)
}

fn draw_scene(area: &Area<'_>, s: &Scene, (cx, cy, half): (f64, f64, f64)) -> Drawn {
    // The label areas are equal in x and y, so a square panel keeps the plot square.
    let mut chart = ChartBuilder::on(area)
        .caption(&s.title, ("sans-serif", 14))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(28)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(dbg)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_labels(5)
        .y_labels(5)
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(dbg)?;
    for it in &s.items {
        let r = match it {
            Item::Line { points, color, width, dashed } => {
                let style = color.stroke_width(*width);
                if *dashed {
                    chart.draw_series(DashedLineSeries::new(points.clone(), 5, 4, style)).map(|_| ())
                } else {
                    chart.draw_series(LineSeries::new(points.clone(), style)).map(|_| ())
                }
            }
            Item::Dots { points, color, radius, filled } => {
                let style = if *filled { color.filled() } else { color.stroke_width(1) };
                chart.draw_series(points.iter().map(|p| Circle::new(*p, *radius, style))).map(|_| ())
            }
        };
        r.map_err(dbg)?;
    }
    Ok(())
}

/// A heat map: `values[j][i]` at column `x_labels[i]`, row `y_labels[j]`; `None` cells are
/// grey. Each cell prints `text(value)`; colours run from pale (low) to dark (high).
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    path: &Path,
    title: &str,
    x_name: &str,
    x_labels: &[String],
    y_name: &str,
    y_labels: &[String],
    values: &[Vec<Option<f64>>],
    text: &dyn Fn(Option<f64>) -> String,
) -> Result<(), ExperimentError> {
    heatmap_marked(path, title, x_name, x_labels, y_name, y_labels, values, text, None)
}

/// [`heatmap`] with a dashed vertical line at column position `mark.0` (0 is the centre of the
/// first column, 1 of the second, fractions in between; a value off the columns is drawn at
/// the edge), labelled `mark.1` — a theoretical boundary over measured cells.
#[allow(clippy::too_many_arguments)]
pub fn heatmap_marked(
    path: &Path,
    title: &str,
    x_name: &str,
    x_labels: &[String],
    y_name: &str,
    y_labels: &[String],
    values: &[Vec<Option<f64>>],
    text: &dyn Fn(Option<f64>) -> String,
    mark: Option<(f64, &str)>,
) -> Result<(), ExperimentError> {
    let nx = x_labels.len() as i32;
    let ny = y_labels.len() as i32;
    let root = SVGBackend::new(path, (90 * nx as u32 + 140, 60 * ny as u32 + 130)).into_drawing_area();
    root.fill(&WHITE).map_err(svg_err(path))?;
    let finite: Vec<f64> = values.iter().flatten().flatten().copied().filter(|v| v.is_finite()).collect();
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let xf = |v: &SegmentValue<i32>| match v {
        SegmentValue::CenterOf(i) if (0..nx).contains(i) => x_labels[*i as usize].clone(),
        _ => String::new(),
    };
    let yf = |v: &SegmentValue<i32>| match v {
        SegmentValue::CenterOf(j) if (0..ny).contains(j) => y_labels[*j as usize].clone(),
        _ => String::new(),
    };
    let draw = || -> Drawn {
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(70)
            .build_cartesian_2d((0..nx - 1).into_segmented(), (0..ny - 1).into_segmented())
            .map_err(dbg)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(x_name)
            .y_desc(y_name)
            .x_labels(x_labels.len())
            .y_labels(y_labels.len())
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .draw()
            .map_err(dbg)?;
        for (j, row) in values.iter().enumerate() {
            for (i, v) in row.iter().enumerate() {
                let (i, j) = (i as i32, j as i32);
                let fill = match v {
                    Some(x) if x.is_finite() => {
                        let f = if hi > lo { (x - lo) / (hi - lo) } else { 0.5 };
                        ramp(f)
                    }
                    _ => RGBColor(205, 205, 205),
                };
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [
                            (SegmentValue::Exact(i), SegmentValue::Exact(j)),
                            (SegmentValue::Exact(i + 1), SegmentValue::Exact(j + 1)),
                        ],
                        fill.filled(),
                    )))
                    .map_err(dbg)?;
                let dark = matches!(v, Some(x) if x.is_finite() && hi > lo && (x - lo) / (hi - lo) > 0.6);
                let ink = if dark { WHITE } else { BLACK };
                chart
                    .draw_series(std::iter::once(Text::new(
                        text(*v),
                        (SegmentValue::CenterOf(i), SegmentValue::CenterOf(j)),
                        ("sans-serif", 13).into_font().color(&ink).pos(plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Center,
                        )),
                    )))
                    .map_err(dbg)?;
            }
        }
        if let Some((at, label)) = mark {
            // Pixel x of the column centres' line, interpolated between segment edges: centre i
            // is halfway between edges i and i + 1.
            let edge = |i: i32| chart.backend_coord(&(SegmentValue::Exact(i), SegmentValue::Exact(0))).0 as f64;
            let at = at.clamp(-0.5, nx as f64 - 0.5) + 0.5;
            let i = (at.floor() as i32).min(nx - 1);
            let x = (edge(i) + (at - i as f64) * (edge(i + 1) - edge(i))).round() as i32;
            let top = chart.backend_coord(&(SegmentValue::Exact(0), SegmentValue::Exact(ny))).1;
            let bottom = chart.backend_coord(&(SegmentValue::Exact(0), SegmentValue::Exact(0))).1;
            let (y0, y1) = (top.min(bottom), top.max(bottom));
            let mut y = y0;
            while y < y1 {
                root.draw(&PathElement::new(vec![(x, y), (x, (y + 8).min(y1))], BLUE.stroke_width(3))).map_err(dbg)?;
                y += 14;
            }
            // Right of the line, or left of it near the right edge (7 px a character).
            let lx = if at > nx as f64 - 1.0 { x - 4 - 7 * label.chars().count() as i32 } else { x + 4 };
            root.draw(&Text::new(label.to_string(), (lx, y0 + 2), ("sans-serif", 13).into_font().color(&BLUE)))
                .map_err(dbg)?;
        }
        Ok(())
    };
    draw().map_err(|msg| ExperimentError::Plot { path: path.to_path_buf(), msg })?;
    root.present().map_err(svg_err(path))?;
    Ok(())
}

/// Pale yellow (0) to dark purple (1), a perceptually ordered ramp readable in grey too.
fn ramp(f: f64) -> RGBColor {
    let f = f.clamp(0.0, 1.0);
    let stops = [(255.0, 245.0, 190.0), (250.0, 160.0, 80.0), (200.0, 60.0, 90.0), (70.0, 20.0, 110.0)];
    let x = f * (stops.len() - 1) as f64;
    let k = (x.floor() as usize).min(stops.len() - 2);
    let t = x - k as f64;
    let (a, b) = (stops[k], stops[k + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * t).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Writes pretty JSON with a trailing newline.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), ExperimentError> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|source| ExperimentError::Json { path: path.to_path_buf(), source })?;
    text.push('\n');
    std::fs::write(path, text).map_err(ExperimentError::io("writing", path))
}
