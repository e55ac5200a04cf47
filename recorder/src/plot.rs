//! Figures as PNG and SVG, from a clean checkout with nothing but the Rust toolchain.
//!
//! A [`Figure`] is plain data (panels of line, dashed, point and bar series); [`save`] draws it
//! twice with `plotters`: to SVG (text stays text, the viewer's sans-serif renders it) and to an
//! RGB buffer encoded as PNG, whose text is rendered from a font embedded in the binary (an
//! ASCII-and-symbols subset of DejaVu Sans, `assets/`, license beside it), so no system fonts,
//! fontconfig or C libraries are involved.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// The embedded font (DejaVu Sans, subset; Bitstream Vera license, `assets/LICENSE-DejaVu.txt`).
pub static FONT: &[u8] = include_bytes!("../assets/DejaVuSans-rlilc.ttf");

const FAMILY: &str = "sans-serif";

/// An RGB colour.
pub type Rgb = (u8, u8, u8);

/// Colours for series, in order (a colour-blind-aware set).
pub const PALETTE: [Rgb; 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
];

/// The `i`-th series colour.
pub fn color(i: usize) -> Rgb {
    PALETTE[i % PALETTE.len()]
}

/// Viridis colour at `t` in [0, 1] (clamped), for values such as rewards.
pub fn viridis(t: f64) -> Rgb {
    const STOPS: [Rgb; 5] = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    (mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// How values map to an axis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Scale {
    /// Linear.
    #[default]
    Linear,
    /// Logarithmic (only positive values are drawn).
    Log,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A solid line.
    Line,
    /// A dashed line.
    Dashed,
    /// Filled circles.
    Points,
}

/// One series of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text (empty: not in the legend).
    pub label: String,
    /// Colour.
    pub color: Rgb,
    /// How it is drawn.
    pub style: Style,
    /// The data.
    pub points: Vec<(f64, f64)>,
    /// Per-point colours (points style), overriding `color`.
    pub point_colors: Option<Vec<Rgb>>,
}

impl Series {
    /// A series of `style` in `color`.
    pub fn new(label: impl Into<String>, color: Rgb, style: Style, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), color, style, points, point_colors: None }
    }
}

/// A filled bar from `(x0, base)` to `(x1, top)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bar {
    /// Left edge.
    pub x0: f64,
    /// Right edge.
    pub x1: f64,
    /// Top.
    pub top: f64,
}

/// One cell of a heat map: the rectangle `[x0, x1] x [y0, y1]` in the colour [`viridis`]`(t)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// Left edge.
    pub x0: f64,
    /// Right edge.
    pub x1: f64,
    /// Bottom edge.
    pub y0: f64,
    /// Top edge.
    pub y1: f64,
    /// Position on the colour scale, 0 to 1.
    pub t: f64,
}

/// A line in three dimensions, `[x, y, z]` with y drawn upwards.
#[derive(Debug, Clone)]
pub struct Series3 {
    /// Legend text (empty: not in the legend).
    pub label: String,
    /// Colour.
    pub color: Rgb,
    /// [`Style::Line`] or [`Style::Dashed`].
    pub style: Style,
    /// The data.
    pub points: Vec<[f64; 3]>,
}

/// One chart.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// X axis label (with unit).
    pub x_label: String,
    /// Y axis label (with unit).
    pub y_label: String,
    /// X scale.
    pub x_scale: Scale,
    /// Y scale.
    pub y_scale: Scale,
    /// Lines and points.
    pub series: Vec<Series>,
    /// Bars (a histogram), drawn under the series, in the first palette colour.
    pub bars: Vec<Bar>,
    /// A heat map, drawn under the bars and series; its scale is `color_bar`.
    pub cells: Vec<Cell>,
    /// Lines in three dimensions: when there are any, the panel is a 3D chart of these (with
    /// `x_label`, `y_label` and `z_label`) instead of a 2D one.
    pub series_3d: Vec<Series3>,
    /// Z axis label of a 3D panel (with unit).
    pub z_label: String,
    /// Draw a legend of the labelled series, beside the chart (never over the data).
    pub legend: bool,
    /// A colour bar beside the chart: its label and the values at 0 and 1 of [`viridis`].
    pub color_bar: Option<(String, f64, f64)>,
    /// Notes printed in the chart's upper left corner, one per line.
    pub notes: Vec<String>,
}

/// A figure: a title and panels on a grid.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Title across the top.
    pub title: String,
    /// The panels, row by row.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub columns: usize,
    /// Size [px].
    pub size: (u32, u32),
}

/// A figure that could not be saved.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Drawing failed.
    #[error("draw {path}: {detail}")]
    Draw {
        /// The file.
        path: String,
        /// What plotters said.
        detail: String,
    },
    /// Writing failed.
    #[error("write {path}: {detail}")]
    Write {
        /// The file.
        path: String,
        /// The error.
        detail: String,
    },
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is compiled in and checked by a test; failing here would only lose the PNG text.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// Saves `figure` as `<stem>.svg` and `<stem>.png`; returns both paths.
pub fn save(figure: &Figure, stem: &Path) -> Result<[PathBuf; 2], PlotError> {
    register_font();
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let draw_err = |path: &Path| {
        let path = path.display().to_string();
        move |detail: String| PlotError::Draw { path: path.clone(), detail }
    };
    {
        let root = SVGBackend::new(&svg, figure.size).into_drawing_area();
        draw(figure, &root).map_err(draw_err(&svg))?;
        root.present().map_err(|e| draw_err(&svg)(e.to_string()))?;
    }
    let (w, h) = figure.size;
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, figure.size).into_drawing_area();
        draw(figure, &root).map_err(draw_err(&png))?;
        root.present().map_err(|e| draw_err(&png)(e.to_string()))?;
    }
    write_png(&png, &rgb, figure.size)
        .map_err(|e| PlotError::Write { path: png.display().to_string(), detail: e.to_string() })?;
    Ok([png, svg])
}

fn write_png(path: &Path, rgb: &[u8], (w, h): (u32, u32)) -> Result<(), Box<dyn std::error::Error>> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut encoder = png::Encoder::new(file, w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(())
}

fn draw<DB: DrawingBackend>(figure: &Figure, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let body = root.titled(&figure.title, (FAMILY, 22)).map_err(|e| e.to_string())?;
    let columns = figure.columns.max(1);
    let rows = figure.panels.len().div_ceil(columns).max(1);
    for (panel, area) in figure.panels.iter().zip(body.split_evenly((rows, columns)).iter()) {
        draw_panel(panel, area)?;
    }
    Ok(())
}

/// The range of `values` on `scale`, padded; a sensible default when there is nothing to show.
fn axis_range(values: impl Iterator<Item = f64>, scale: Scale) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (scale == Scale::Linear || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    match scale {
        Scale::Linear if lo > hi => (0.0, 1.0),
        Scale::Linear if lo == hi => (lo - lo.abs().max(1.0) * 0.5, hi + hi.abs().max(1.0) * 0.5),
        Scale::Linear => {
            let pad = (hi - lo) * 0.05;
            (lo - pad, hi + pad)
        }
        Scale::Log if lo > hi => (0.1, 10.0),
        Scale::Log if lo == hi => (lo / 3.0, hi * 3.0),
        Scale::Log => {
            let pad = (hi / lo).powf(0.05);
            (lo / pad, hi * pad)
        }
    }
}

/// A tick label: a few significant digits, scientific only for very large or small numbers.
pub fn tick(v: f64) -> String {
    let a = v.abs();
    // Tick positions are computed in floating point: a zero tick can come out as -1.1e-16.
    if a < 1e-12 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        s.replace(".0e", "e")
    } else {
        let digits = if a >= 100.0 {
            0
        } else if a >= 1.0 {
            2
        } else {
            (2.0 - a.log10().floor()) as usize
        };
        let s = format!("{v:.digits$}");
        if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
    }
}

/// Width of the legend column beside a chart [px].
const LEGEND_WIDTH: u32 = 200;
/// Width of the colour bar column beside a chart [px].
const COLOR_BAR_WIDTH: u32 = 130;

/// A legend entry: its text, colour and how its series is drawn.
type LegendEntry<'a> = (&'a str, Rgb, Style);

fn draw_panel<DB: DrawingBackend>(panel: &Panel, area: &DrawingArea<DB, Shift>) -> Result<(), String> {
    let entries: Vec<LegendEntry<'_>> = panel
        .series
        .iter()
        .map(|s| (s.label.as_str(), s.color, s.style))
        .chain(panel.series_3d.iter().map(|s| (s.label.as_str(), s.color, s.style)))
        .filter(|(label, _, _)| !label.is_empty())
        .collect();
    let mut main = area.clone();
    let mut side = |width: u32| {
        let (w, _) = main.dim_in_pixel();
        let (left, right) = main.split_horizontally(w.saturating_sub(width));
        main = left;
        right
    };
    let bar_area = panel.color_bar.as_ref().map(|_| side(COLOR_BAR_WIDTH));
    let legend_area = (panel.legend && !entries.is_empty()).then(|| side(LEGEND_WIDTH));
    if panel.series_3d.is_empty() {
        draw_2d(panel, &main)?;
    } else {
        draw_3d(panel, &main)?;
    }
    if let Some(legend_area) = legend_area {
        draw_legend(&legend_area, &entries)?;
    }
    if let (Some(bar_area), Some((label, lo, hi))) = (bar_area, &panel.color_bar) {
        draw_color_bar(&bar_area, label, *lo, *hi)?;
    }
    Ok(())
}

fn draw_2d<DB: DrawingBackend>(panel: &Panel, main: &DrawingArea<DB, Shift>) -> Result<(), String> {
    let xs = panel.series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let xs = xs.chain(panel.bars.iter().flat_map(|b| [b.x0, b.x1]));
    let xs = xs.chain(panel.cells.iter().flat_map(|c| [c.x0, c.x1]));
    let ys = panel.series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let ys = ys.chain(panel.bars.iter().map(|b| b.top));
    let ys = ys.chain(panel.cells.iter().flat_map(|c| [c.y0, c.y1]));
    let (x0, x1) = axis_range(xs, panel.x_scale);
    let (mut y0, y1) = axis_range(ys, panel.y_scale);
    if !panel.bars.is_empty() && panel.y_scale == Scale::Linear {
        y0 = 0.0;
    }
    match (panel.x_scale, panel.y_scale) {
        (Scale::Linear, Scale::Linear) => draw_chart(panel, main, x0..x1, y0..y1),
        (Scale::Linear, Scale::Log) => draw_chart(panel, main, x0..x1, (y0..y1).log_scale()),
        (Scale::Log, Scale::Linear) => draw_chart(panel, main, (x0..x1).log_scale(), y0..y1),
        (Scale::Log, Scale::Log) => draw_chart(panel, main, (x0..x1).log_scale(), (y0..y1).log_scale()),
    }
}

/// The legend, one entry per line, in its own column.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry<'_>],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    for (i, (label, (r, g, b), style)) in entries.iter().enumerate() {
        let y = 48 + 18 * i as i32;
        let c = RGBColor(*r, *g, *b);
        match style {
            Style::Points => area.draw(&Circle::new((16, y), 4, c.filled())).map_err(e)?,
            Style::Dashed => area
                .draw(&plotters::element::DashedPathElement::new(
                    vec![(4, y), (28, y)],
                    5,
                    3,
                    c.stroke_width(1),
                ))
                .map_err(e)?,
            Style::Line => {
                area.draw(&PathElement::new(vec![(4, y), (28, y)], c.stroke_width(2))).map_err(e)?
            }
        }
        area.draw(&Text::new(*label, (34, y - 7), (FAMILY, 12))).map_err(e)?;
    }
    Ok(())
}

/// A 3D chart of the panel's `series_3d`, seen from above and aside.
fn draw_3d<DB: DrawingBackend>(panel: &Panel, area: &DrawingArea<DB, Shift>) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let range = |axis: usize| {
        axis_range(panel.series_3d.iter().flat_map(|s| s.points.iter().map(move |p| p[axis])), Scale::Linear)
    };
    let ((x0, x1), (y0, y1), (z0, z1)) = (range(0), range(1), range(2));
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 16))
        .margin(10)
        .build_cartesian_3d(x0..x1, y0..y1, z0..z1)
        .map_err(e)?;
    chart.with_projection(|mut p| {
        p.pitch = 0.45;
        p.yaw = 0.6;
        p.scale = 0.8;
        p.into_matrix()
    });
    let fmt = |v: &f64| tick(*v);
    chart
        .configure_axes()
        .label_style((FAMILY, 11))
        .light_grid_style(RGBColor(238, 238, 238))
        .bold_grid_style(RGBColor(210, 210, 210))
        .x_formatter(&fmt)
        .y_formatter(&fmt)
        .z_formatter(&fmt)
        .draw()
        .map_err(e)?;
    for s in &panel.series_3d {
        let c = RGBColor(s.color.0, s.color.1, s.color.2);
        let points = s.points.iter().map(|p| (p[0], p[1], p[2]));
        match s.style {
            Style::Dashed => {
                chart.draw_series(DashedLineSeries::new(points, 6, 4, c.stroke_width(1))).map_err(e)?;
            }
            Style::Line | Style::Points => {
                chart.draw_series(LineSeries::new(points, c.stroke_width(2))).map_err(e)?;
            }
        }
    }
    // plotters draws no axis titles in 3D: say which axis is which under the chart.
    let (_, h) = area.dim_in_pixel();
    let axes = format!("x: {}   y: {}   z: {}", panel.x_label, panel.y_label, panel.z_label);
    area.draw(&Text::new(axes, (12, h as i32 - 20), (FAMILY, 12))).map_err(e)?;
    Ok(())
}

fn draw_chart<DB, X, Y>(panel: &Panel, area: &DrawingArea<DB, Shift>, x: X, y: Y) -> Result<(), String>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 16))
        .margin(10)
        .x_label_area_size(42)
        .y_label_area_size(72)
        .build_cartesian_2d(x, y)
        .map_err(e)?;
    let fmt = |v: &f64| tick(*v);
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 14))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(210, 210, 210))
        .x_label_formatter(&fmt)
        .y_label_formatter(&fmt)
        .draw()
        .map_err(e)?;
    let base = match panel.y_scale {
        Scale::Linear => 0.0,
        // Bars on a log axis start a little below the smallest count shown (1).
        Scale::Log => 0.5,
    };
    chart
        .draw_series(panel.cells.iter().map(|cell| {
            let (r, g, b) = viridis(cell.t);
            Rectangle::new([(cell.x0, cell.y0), (cell.x1, cell.y1)], RGBColor(r, g, b).filled())
        }))
        .map_err(e)?;
    let (r, g, b) = color(0);
    chart
        .draw_series(panel.bars.iter().map(|bar| {
            Rectangle::new(
                [(bar.x0, base), (bar.x1, bar.top.max(base))],
                RGBColor(r, g, b).mix(0.75).filled(),
            )
        }))
        .map_err(e)?;
    for s in &panel.series {
        let c = RGBColor(s.color.0, s.color.1, s.color.2);
        match s.style {
            Style::Line => {
                chart.draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2))).map_err(e)?;
            }
            Style::Dashed => {
                chart
                    .draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, c.stroke_width(1)))
                    .map_err(e)?;
            }
            Style::Points => {
                let colors = s.point_colors.clone().unwrap_or_else(|| vec![s.color; s.points.len()]);
                chart
                    .draw_series(
                        s.points
                            .iter()
                            .zip(colors)
                            .map(|(p, (r, g, b))| Circle::new(*p, 5, RGBColor(r, g, b).filled())),
                    )
                    .map_err(e)?;
            }
        }
    }
    let plotting = chart.plotting_area();
    for (i, note) in panel.notes.iter().enumerate() {
        let (px, py) = plotting.get_base_pixel();
        area.draw(&Text::new(
            note.as_str(),
            (px + 8 - area.get_base_pixel().0, py + 6 + 16 * i as i32 - area.get_base_pixel().1),
            (FAMILY, 12),
        ))
        .map_err(e)?;
    }
    Ok(())
}

fn draw_color_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: &str,
    lo: f64,
    hi: f64,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (lo, hi) = if lo < hi { (lo, hi) } else { (lo - 0.5, hi + 0.5) };
    let mut chart = ChartBuilder::on(area)
        .margin_top(36)
        .margin_bottom(52)
        .margin_right(8)
        .y_label_area_size(78)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(e)?;
    let fmt = |v: &f64| tick(*v);
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_desc(label)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 14))
        .y_label_formatter(&fmt)
        .draw()
        .map_err(e)?;
    const STEPS: usize = 64;
    chart
        .draw_series((0..STEPS).map(|i| {
            let (a, b) = (i as f64 / STEPS as f64, (i + 1) as f64 / STEPS as f64);
            let (r, g, bl) = viridis((a + b) / 2.0);
            Rectangle::new(
                [(0.0, lo + a * (hi - lo)), (1.0, lo + b * (hi - lo))],
                RGBColor(r, g, bl).filled(),
            )
        }))
        .map_err(e)?;
    Ok(())
}

/// At most about `max` points that keep the shape of `points` (ordered by x): each bucket keeps
/// its lowest and highest point, in order, so spikes survive.
pub fn decimate(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max.max(4) {
        return points.to_vec();
    }
    let buckets = (max / 2).max(2);
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(buckets * 2 + 2);
    for chunk in points.chunks(size) {
        let finite = |p: &&(f64, f64)| p.1.is_finite();
        let lo = chunk.iter().filter(finite).min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = chunk.iter().filter(finite).max_by(|a, b| a.1.total_cmp(&b.1));
        match (lo, hi) {
            (Some(lo), Some(hi)) if lo.0 <= hi.0 => out.extend([*lo, *hi]),
            (Some(lo), Some(hi)) => out.extend([*hi, *lo]),
            _ => {}
        }
    }
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_font_parses() {
        assert!(plotters::style::register_font("rlilc-test", FontStyle::Normal, FONT).is_ok());
    }

    #[test]
    fn ticks() {
        for (v, s) in [
            (0.0, "0"),
            (-1.1e-16, "0"),
            (1.0, "1"),
            (2.5, "2.5"),
            (-0.125, "-0.125"),
            (0.01234, "0.0123"),
            (144.0, "144"),
            (12_000.0, "12000"),
            (1e6, "1e6"),
            (2.5e-5, "2.5e-5"),
        ] {
            assert_eq!(tick(v), s, "{v}");
        }
    }

    #[test]
    fn ranges_pad_and_survive_degenerate_data() {
        assert_eq!(axis_range([].into_iter(), Scale::Linear), (0.0, 1.0));
        assert_eq!(axis_range([2.0].into_iter(), Scale::Linear), (1.0, 3.0));
        let (lo, hi) = axis_range([0.0, 10.0, f64::NAN].into_iter(), Scale::Linear);
        assert_eq!((lo, hi), (-0.5, 10.5));
        let (lo, hi) = axis_range([-1.0, 0.0, 1.0, 100.0].into_iter(), Scale::Log);
        assert!(lo < 1.0 && lo > 0.5 && hi > 100.0 && hi < 200.0, "{lo} {hi}");
    }

    #[test]
    fn viridis_ends() {
        assert_eq!(viridis(0.0), (68, 1, 84));
        assert_eq!(viridis(1.0), (253, 231, 37));
        assert_eq!(viridis(7.0), viridis(1.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
    }

    #[test]
    fn decimation_keeps_extremes_and_order() {
        let points: Vec<(f64, f64)> =
            (0..10_000).map(|i| (i as f64, if i == 4321 { 50.0 } else { (i as f64).sin() })).collect();
        let d = decimate(&points, 500);
        assert!(d.len() <= 502, "{}", d.len());
        assert!(d.contains(&(4321.0, 50.0)));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        assert_eq!(decimate(&points[..3], 500), points[..3]);
    }

    #[test]
    fn saves_png_and_svg_with_every_kind_of_panel() {
        let dir = std::env::temp_dir().join(format!("rlilc-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let line: Vec<(f64, f64)> = (1..100).map(|i| (i as f64, (i as f64).powi(2))).collect();
        let figure = Figure {
            title: "test: µs, λ, ±".into(),
            columns: 2,
            size: (800, 600),
            panels: vec![
                Panel {
                    title: "lines".into(),
                    x_label: "t [s]".into(),
                    y_label: "y [m]".into(),
                    series: vec![
                        Series::new("solid", color(0), Style::Line, line.clone()),
                        Series::new(
                            "dashed",
                            color(1),
                            Style::Dashed,
                            line.iter().map(|p| (p.0, p.1 / 2.0)).collect(),
                        ),
                    ],
                    legend: true,
                    notes: vec!["a note".into()],
                    ..Panel::default()
                },
                Panel {
                    title: "log".into(),
                    y_scale: Scale::Log,
                    series: vec![Series::new("", color(2), Style::Line, line)],
                    ..Panel::default()
                },
                Panel {
                    title: "bars".into(),
                    x_scale: Scale::Log,
                    y_scale: Scale::Log,
                    bars: vec![Bar { x0: 1.0, x1: 2.0, top: 10.0 }, Bar { x0: 2.0, x1: 4.0, top: 1000.0 }],
                    ..Panel::default()
                },
                Panel {
                    title: "scatter".into(),
                    series: vec![Series {
                        point_colors: Some(vec![viridis(0.0), viridis(1.0)]),
                        ..Series::new("", color(0), Style::Points, vec![(0.5, 0.8), (0.6, 0.9)])
                    }],
                    color_bar: Some(("reward".into(), -1.0, 2.0)),
                    ..Panel::default()
                },
                Panel {
                    title: "map".into(),
                    cells: (0..20)
                        .map(|i| Cell {
                            x0: i as f64,
                            x1: i as f64 + 1.0,
                            y0: 0.0,
                            y1: 1.0,
                            t: i as f64 / 19.0,
                        })
                        .collect(),
                    color_bar: Some(("log10 |e| [m]".into(), -3.0, 0.0)),
                    ..Panel::default()
                },
                Panel {
                    title: "helix".into(),
                    x_label: "east [m]".into(),
                    y_label: "height [m]".into(),
                    z_label: "north [m]".into(),
                    series_3d: vec![Series3 {
                        label: "path".into(),
                        color: color(0),
                        style: Style::Line,
                        points: (0..200)
                            .map(|i| [(i as f64 * 0.1).cos(), i as f64 * 0.01, (i as f64 * 0.1).sin()])
                            .collect(),
                    }],
                    legend: true,
                    ..Panel::default()
                },
            ],
        };
        let [png, svg] = save(&figure, &dir.join("fig")).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let reader = decoder.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (800, 600));
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.starts_with("<svg") && text.contains("scatter") && text.contains("reward"));
        // The legends are beside their charts, the 3D panel names its axes.
        assert!(text.contains("dashed") && text.contains("path") && text.contains("z: north [m]"), "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
