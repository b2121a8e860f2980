//! Time-series figures (SVG and PNG) with plotters: stacked panels sharing the time axis.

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
    let err = |path: &Path| {
        let p = path.display().to_string();
        move |e: String| PlotError { path: p.clone(), message: e }
    };
    draw(SVGBackend::new(svg, size).into_drawing_area(), title, x_label, time, panels).map_err(err(svg))?;
    draw(BitMapBackend::new(png, size).into_drawing_area(), title, x_label, time, panels).map_err(err(png))?;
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
