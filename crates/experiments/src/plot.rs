//! Figures (SVG and PNG) with plotters, all in one style and the embedded font: time series
//! (stacked panels sharing the time axis), x–y charts on linear or logarithmic axes (lines,
//! markers, dashed references) and horizontal bar charts.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// One line of a panel: (time s, value) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Drawn dashed-looking (thin, light) — for set points and demands.
    pub reference: bool,
}

/// One panel: a title, a y-axis label and its lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// How a curve of an x–y [`Chart`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A line through the points.
    Line,
    /// One marker per point, no line (a scatter).
    Markers,
    /// A line with a marker on each point.
    LineMarkers,
    /// A thin dashed line: references and fronts.
    Dashed,
}

/// One curve of an x–y chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
}

/// An x–y chart: axis labels (with units) and curves.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub curves: Vec<Curve>,
}

/// One panel of a horizontal bar chart: a bar per category (`None`: no bar, the category is
/// labelled "n/a"), an optional dashed reference value.
#[derive(Debug, Clone, PartialEq)]
pub struct BarPanel {
    pub title: String,
    pub x_label: String,
    pub values: Vec<Option<f64>>,
    pub reference: Option<f64>,
}

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

/// The font that every figure uses, shipped with the crate (DejaVu Sans, its licence beside it),
/// so figures look the same on every machine and need no system fonts.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // A failure here would only lose the text: the font is ours and known to load.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

const PANEL_HEIGHT: u32 = 190;
const WIDTH: u32 = 1100;

/// Draw `panels` over the time span `time` (first and last s) to an SVG and a PNG file.
pub fn draw_timeseries(
    title: &str,
    time: (f64, f64),
    panels: &[Panel],
    svg: &Path,
    png: &Path,
) -> Result<(), PlotError> {
    draw_lines(title, "time (s)", time, panels, svg, png)
}

/// [`draw_timeseries`] with another quantity than time on the shared x axis.
pub fn draw_lines(
    title: &str,
    x_label: &str,
    time: (f64, f64),
    panels: &[Panel],
    svg: &Path,
    png: &Path,
) -> Result<(), PlotError> {
    register_font();
    let size = (WIDTH, 40 + PANEL_HEIGHT * panels.len() as u32);
    both(svg, png, size, &|area| draw(area, title, x_label, time, panels), &|area| {
        draw(area, title, x_label, time, panels)
    })
}

/// Draw an x–y chart to an SVG and a PNG file.
pub fn draw_chart(chart: &Chart, svg: &Path, png: &Path) -> Result<(), PlotError> {
    register_font();
    let size = (900, 560);
    both(svg, png, size, &|area| draw_xy(area, chart), &|area| draw_xy(area, chart))
}

/// [`draw_chart`] with both axes logarithmic; points with x or y ≤ 0 are left out.
pub fn draw_log_chart(chart: &Chart, svg: &Path, png: &Path) -> Result<(), PlotError> {
    register_font();
    let size = (900, 560);
    both(svg, png, size, &|area| draw_xy_log(area, chart), &|area| draw_xy_log(area, chart))
}

/// Draw horizontal bar panels side by side, one bar per category (labelled on the left), to an
/// SVG and a PNG file.
pub fn draw_bars(
    title: &str,
    categories: &[String],
    panels: &[BarPanel],
    svg: &Path,
    png: &Path,
) -> Result<(), PlotError> {
    register_font();
    let size = (WIDTH, 80 + 34 * categories.len() as u32);
    both(svg, png, size, &|area| draw_bar_panels(area, title, categories, panels), &|area| {
        draw_bar_panels(area, title, categories, panels)
    })
}

type SvgArea<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type PngArea<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draw one figure with both backends, errors naming the file.
fn both(
    svg: &Path,
    png: &Path,
    size: (u32, u32),
    draw_svg: &dyn Fn(SvgArea) -> Result<(), String>,
    draw_png: &dyn Fn(PngArea) -> Result<(), String>,
) -> Result<(), PlotError> {
    let err = |path: &Path| {
        let p = path.display().to_string();
        move |message: String| PlotError { path: p.clone(), message }
    };
    draw_svg(SVGBackend::new(svg, size).into_drawing_area()).map_err(err(svg))?;
    draw_png(BitMapBackend::new(png, size).into_drawing_area()).map_err(err(png))?;
    Ok(())
}

/// The range of finite values, padded by 5 % on each side; a unit range where all are equal.
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let (lo, hi) = if hi - lo < 1e-12 { (lo - 0.5, hi + 0.5) } else { (lo, hi) };
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The mesh, the curves and the legend of an x–y chart `$chart` on `$plot` (of `$root`), for
/// linear and logarithmic axes alike (plotters formats their ticks through different traits).
macro_rules! draw_curves {
    ($root:expr, $plot:expr, $chart:expr, $e:expr) => {{
        let (root, mut plot, chart, e) = ($root, $plot, $chart, $e);
        plot.configure_mesh()
            .x_desc(chart.x_label.as_str())
            .y_desc(chart.y_label.as_str())
            .label_style(("sans-serif", 12))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(e)?;
        for (k, c) in chart.curves.iter().enumerate() {
            let color = if c.style == Style::Dashed { BLACK.mix(0.6) } else { Palette99::pick(k).to_rgba() };
            let line = color.stroke_width(2);
            let filled = color.filled();
            let points = c.points.iter().copied();
            let series = match c.style {
                Style::Line => plot.draw_series(LineSeries::new(points, line)),
                Style::Dashed => plot.draw_series(DashedLineSeries::new(points, 6, 4, color.stroke_width(1))),
                Style::Markers => plot.draw_series(points.map(|p| Circle::new(p, 5, filled))),
                Style::LineMarkers => {
                    plot.draw_series(LineSeries::new(points.clone(), line)).map_err(e)?;
                    plot.draw_series(points.map(|p| Circle::new(p, 4, filled)))
                }
            };
            let series = series.map_err(e)?.label(c.label.as_str());
            if matches!(c.style, Style::Markers | Style::LineMarkers) {
                series.legend(move |(x, y)| Circle::new((x + 8, y), 4, filled));
            } else {
                series.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], line));
            }
        }
        plot.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
        Ok(())
    }};
}

fn draw_xy<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, chart: &Chart) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let points = || chart.curves.iter().flat_map(|c| c.points.iter());
    let (x0, x1) = padded_range(points().map(|p| p.0));
    let (y0, y1) = padded_range(points().map(|p| p.1));
    let plot = xy_builder(&root, chart).build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
    draw_curves!(&root, plot, chart, e)
}

/// [`draw_xy`] on logarithmic axes; points with x or y ≤ 0 are left out.
fn draw_xy_log<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, chart: &Chart) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let positive = |p: &&(f64, f64)| p.0 > 0.0 && p.1 > 0.0 && p.0.is_finite() && p.1.is_finite();
    let curves = chart
        .curves
        .iter()
        .map(|c| Curve { points: c.points.iter().filter(positive).copied().collect(), ..c.clone() })
        .collect();
    let chart = Chart { curves, ..chart.clone() };
    let points = || chart.curves.iter().flat_map(|c| c.points.iter());
    let (x0, x1) = log_range(points().map(|p| p.0));
    let (y0, y1) = log_range(points().map(|p| p.1));
    let plot = xy_builder(&root, &chart).build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale()).map_err(e)?;
    draw_curves!(&root, plot, &chart, e)
}

/// The range of positive finite values, widened by a factor 1.25 each way; 1 … 10 where there
/// are none.
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() { (1.0, 10.0) } else { (lo / 1.25, hi * 1.25) }
}

fn xy_builder<'a, 'b, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    chart: &'b Chart,
) -> ChartBuilder<'a, 'b, DB> {
    let mut builder = ChartBuilder::on(root);
    builder.caption(&chart.title, ("sans-serif", 18)).margin(12).x_label_area_size(40).y_label_area_size(70);
    builder
}

fn draw_bar_panels<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    categories: &[String],
    panels: &[BarPanel],
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(e)?;
    let n = categories.len().max(1);
    for (k, (area, panel)) in root.split_evenly((1, panels.len().max(1))).iter().zip(panels).enumerate() {
        let hi = panel.values.iter().flatten().chain(&panel.reference).fold(0.0_f64, |a, &v| a.max(v));
        let hi = if hi > 0.0 && hi.is_finite() { 1.15 * hi } else { 1.0 };
        let mut plot = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(if k == 0 { 210 } else { 10 })
            .build_cartesian_2d(0.0..hi, (0..n - 1).into_segmented())
            .map_err(e)?;
        // The first category on top: category i sits in segment n − 1 − i.
        let slot = |i: usize| n - 1 - i;
        let edge = |j: usize| if j < n { SegmentValue::Exact(j) } else { SegmentValue::Last };
        let label = |v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(j) if k == 0 && *j < n => categories.get(n - 1 - j).cloned().unwrap_or_default(),
            _ => String::new(),
        };
        plot.configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_labels(n)
            .y_label_formatter(&label)
            .label_style(("sans-serif", 12))
            .light_line_style(WHITE.mix(0.0))
            .disable_y_mesh()
            .draw()
            .map_err(e)?;
        let color = Palette99::pick(k).to_rgba();
        plot.draw_series(panel.values.iter().enumerate().filter_map(|(i, v)| {
            let j = slot(i);
            v.map(|v| Rectangle::new([(0.0, edge(j)), (v, edge(j + 1))], color.mix(0.8).filled()))
        }))
        .map_err(e)?;
        plot.draw_series(panel.values.iter().enumerate().map(|(i, v)| {
            let text = v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
            Text::new(text, (v.unwrap_or(0.0) + 0.01 * hi, SegmentValue::CenterOf(slot(i))), ("sans-serif", 12))
        }))
        .map_err(e)?;
        if let Some(r) = panel.reference {
            plot.draw_series(DashedLineSeries::new(
                [(r, SegmentValue::Exact(0)), (r, SegmentValue::Last)],
                6,
                4,
                BLACK.mix(0.6).stroke_width(1),
            ))
            .map_err(e)?;
        }
    }
    root.present().map_err(e)?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    time: (f64, f64),
    panels: &[Panel],
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(e)?;
    let (t0, t1) = (time.0, time.1.max(time.0 + 1e-9));
    for (area, panel) in root.split_evenly((panels.len().max(1), 1)).iter().zip(panels) {
        let (lo, hi) = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if lo.is_finite() { (lo.min(0.0), hi) } else { (0.0, 1.0) };
        let hi = if hi - lo < 1e-9 { lo + 1.0 } else { hi }; // a flat line: a unit range, not rounding noise
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 15))
            .margin(6)
            .x_label_area_size(26)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, lo..hi + pad)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(panel.y_label.as_str())
            .label_style(("sans-serif", 11))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(e)?;
        for (k, s) in panel.series.iter().enumerate() {
            let style = if s.reference {
                BLACK.mix(0.55).stroke_width(1)
            } else {
                Palette99::pick(k).to_rgba().stroke_width(if panel.series.len() > 2 { 1 } else { 2 })
            };
            chart
                .draw_series(LineSeries::new(envelope(&s.points, WIDTH as usize), style))
                .map_err(e)?
                .label(s.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], style));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 11))
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// At most about 2 · `buckets` points with the same look: each bucket of consecutive points is
/// replaced by its lowest and highest, in time order (a line plot cannot show more than a few
/// points per pixel column, and drawing them all is most of the cost of a figure).
fn envelope(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    let per = points.len().div_ceil(buckets.max(1));
    if per <= 2 {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in points.chunks(per) {
        let lo = chunk.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = chunk.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_keeps_extremes_and_order() {
        let pts: Vec<(f64, f64)> = (0..10_000).map(|k| (k as f64, ((k * 7919) % 101) as f64)).collect();
        let e = envelope(&pts, 1000);
        assert!(e.len() <= 2000);
        assert!(e.windows(2).all(|w| w[0].0 <= w[1].0), "time order");
        let max = e.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        let min = e.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        assert_eq!((min, max), (0.0, 100.0));
        assert_eq!(envelope(&pts[..50], 1000), pts[..50].to_vec());
    }
}
