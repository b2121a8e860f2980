//! The study's figures, each the counterpart of a paper figure (DESIGN.md §7), a view of
//! [`Results`] (the start-up's from its [`StartupSeries`]) drawn into `figures/` as SVG and PNG.
//! A figure whose controllers did not run is listed as not available, with why.

use std::path::{Path, PathBuf};

use crate::plot::{BarPanel, Chart, Curve, Panel, PlotError, Series, Style, draw_bars, draw_chart, draw_timeseries};
use crate::results::{ControllerRow, FigureInfo, Results, StartupSeries};
use crate::study::{
    CONVENTIONAL, DMPC, FAULTED, MPC, NEW_APPROACHES, OPTIMAL, UNCONTROLLED, conventional_label, optimal_grid,
};

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("cannot prepare the figure folder {path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// What to draw for one figure.
enum Drawing {
    Bars(Vec<String>, Vec<BarPanel>),
    Chart(Chart),
    Timeseries(Vec<Panel>, (f64, f64)),
}

/// Draw every figure into `out/figures/`, emptied first.
pub fn draw_all(r: &Results, out: &Path) -> Result<Vec<FigureInfo>, FigureError> {
    let dir = out.join("figures");
    // No figure of an earlier study may stay behind (one not drawn this time, say).
    match std::fs::remove_dir_all(&dir) {
        Err(error) if error.kind() != std::io::ErrorKind::NotFound => {
            return Err(FigureError::Io { path: dir.clone(), error });
        }
        _ => {}
    }
    std::fs::create_dir_all(&dir).map_err(|error| FigureError::Io { path: dir.clone(), error })?;
    let fig = |id: &str, title: &str, paper: &'static str, d: Result<Drawing, String>| {
        (id.to_string(), title.to_string(), paper, d)
    };
    let mut figures = vec![
        fig("costs", "Total cost on the day profile, normalised", "Fig. 6", costs(r)),
        fig("tradeoff", "Energy against flow deviation", "Fig. 7", tradeoff(r)),
    ];
    for (name, s) in &r.startup {
        let drawing = match (&s.series, s.row.available) {
            (Some(series), _) => Ok(behaviour(r, series)),
            (None, true) => Err("its time series was not kept".to_string()),
            (None, false) => Err(format!("{name}: {}", s.row.skip_text())),
        };
        let title = format!("30-s start-up: local costs and commands, {name}");
        figures.push(fig(&format!("startup-{name}"), &title, "Fig. 8", drawing));
    }
    figures.push(fig("dmpc-rounds", "DMPC total cost against communication rounds", "Fig. 9", rounds(r)));
    figures.push(fig(
        "disruption",
        "Total cost against the time of the communication failure",
        "Fig. 10",
        disruption(r),
    ));
    figures.push(fig("faults", "Technical faults: total cost relative to the undisturbed run", "Fig. 10", faults(r)));
    let mut infos = Vec::new();
    for (id, title, paper, drawing) in figures {
        let (svg, png) = (format!("figures/{id}.svg"), format!("figures/{id}.png"));
        let caption = caption(&id, r);
        let info = FigureInfo {
            id: id.clone(),
            title: title.clone(),
            paper: paper.to_string(),
            caption,
            available: drawing.is_ok(),
            reason: drawing.as_ref().err().cloned(),
            svg: drawing.is_ok().then(|| svg.clone()),
            png: drawing.is_ok().then(|| png.clone()),
        };
        let (svg, png) = (out.join(&svg), out.join(&png));
        match drawing {
            Ok(Drawing::Bars(categories, panels)) => draw_bars(&title, &categories, &panels, &svg, &png)?,
            Ok(Drawing::Chart(chart)) => draw_chart(&Chart { title: title.clone(), ..chart }, &svg, &png)?,
            Ok(Drawing::Timeseries(panels, span)) => draw_timeseries(&title, span, &panels, &svg, &png)?,
            Err(_) => {}
        }
        infos.push(info);
    }
    Ok(infos)
}

/// What a figure shows and how it is normalised, in words.
fn caption(id: &str, r: &Results) -> String {
    let reference = r.normalisation.reference.as_deref().unwrap_or("nothing");
    match id {
        "costs" => format!(
            "Total cost of the new approaches, the optimal benchmark and the conventional strategies without safety \
             factor, divided by MPC's (left{}) and by the optimum's (right). Uncontrolled ({}) is in the table only.",
            if r.controllers.get(MPC).is_some_and(|c| c.available) { "" } else { ": MPC not available, so not drawn" },
            r.controllers.get(UNCONTROLLED).and_then(|c| c.total_cost).map_or("n/a".into(), |c| format!("{c:.1}"))
        ),
        "tradeoff" => "Mean flow deviation |Q_demand − Q_actual| (m³/h) and pump energy (kWh) of every controller on \
                       the day profile; the conventional strategies over their safety factor S as lines (S rises to \
                       the left), the Pareto front of all points dashed."
            .into(),
        "dmpc-rounds" => "DMPC's total cost on the day profile for each number of communication rounds; MPC's dashed \
                          where available."
            .into(),
        "disruption" => format!(
            "Total cost with the communication cut between the {} groups of the disruption table from t_fail on, \
             divided by the undisrupted cost of {reference} (dashed line: 1). Central controllers lose the agents \
             cut off from the first group, which hold their last command; distributed agents go on in their groups.",
            r.disruption.groups.len()
        ),
        "faults" => format!(
            "Total cost of each controller with a technical fault from its onset to the end of the day, divided by \
             its own undisturbed cost (dashed line: 1), one panel per fault ({}) and onset ({} min; what each fault \
             strikes: the fault table). The conventional strategies run at S = {:.1}.",
            r.study.faults.join(", "),
            r.study.fault_onsets_min.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", "),
            r.study.safety_factors.first().copied().unwrap_or(1.0)
        ),
        _ => format!(
            "Each agent's local cost (top), then one panel of commands per subsystem (the groups of the disruption \
             table): the speed n of the pumps {} and the valve openings v.",
            r.plant.pumps.iter().map(|p| p.id.as_str()).collect::<Vec<_>>().join(", ")
        ),
    }
}

fn costs(r: &Results) -> Result<Drawing, String> {
    let mut labels: Vec<String> = NEW_APPROACHES.iter().chain(&[OPTIMAL]).map(|s| s.to_string()).collect();
    labels.push(optimal_grid().0);
    if let Some(&s) = r.study.safety_factors.first() {
        labels.extend(CONVENTIONAL.iter().map(|c| conventional_label(c, s)));
    }
    let rows: Vec<_> = labels.iter().map(|l| r.controllers.get(l)).collect();
    let mut panels = Vec::new();
    type Relative = fn(&ControllerRow) -> Option<f64>;
    let normalisations: [(&str, &str, &str, Relative); 2] = [
        (MPC, "÷ MPC", "total cost / MPC's", |c| c.cost_relative_to_mpc),
        (OPTIMAL, "÷ optimum", "total cost / the optimum's", |c| c.cost_relative_to_optimal),
    ];
    for (by, title, x_label, relative) in normalisations {
        if r.controllers.get(by).is_some_and(|c| c.available) {
            panels.push(BarPanel {
                title: title.into(),
                x_label: x_label.into(),
                values: rows.iter().map(|c| c.and_then(relative)).collect(),
                reference: Some(1.0),
            });
        }
    }
    if panels.is_empty() {
        return Err("neither MPC nor the optimal benchmark ran".into());
    }
    let categories = labels
        .iter()
        .zip(&rows)
        .map(|(l, c)| if c.is_some_and(|c| c.available) { l.clone() } else { format!("{l} (n/a)") })
        .collect();
    Ok(Drawing::Bars(categories, panels))
}

fn point(r: &Results, label: &str) -> Option<(f64, f64)> {
    let c = r.controllers.get(label)?;
    Some((c.flow_deviation_mean?, c.energy_kwh?))
}

fn tradeoff(r: &Results) -> Result<Drawing, String> {
    let mut curves = Vec::new();
    for name in CONVENTIONAL {
        let points: Vec<(f64, f64)> =
            r.study.safety_factors.iter().filter_map(|&s| point(r, &conventional_label(name, s))).collect();
        curves.push(Curve { label: format!("{name}, S = 1.0 … 1.5"), points, style: Style::LineMarkers });
    }
    for label in [UNCONTROLLED].iter().chain(&NEW_APPROACHES).chain(&[OPTIMAL]) {
        if let Some(p) = point(r, label) {
            curves.push(Curve { label: label.to_string(), points: vec![p], style: Style::Markers });
        }
    }
    let all: Vec<(f64, f64)> = r.controller_order.iter().filter_map(|l| point(r, l)).collect();
    if all.is_empty() {
        return Err("no controller ran".into());
    }
    curves.push(Curve { label: "Pareto front".into(), points: pareto_front(&all), style: Style::Dashed });
    Ok(Drawing::Chart(Chart {
        title: String::new(),
        x_label: "mean flow deviation (m³/h)".into(),
        y_label: "energy (kWh)".into(),
        curves,
    }))
}

/// The points no other point beats in both coordinates (both lower is better), by the first.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut front: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|&(x, y)| !points.iter().any(|&(a, b)| a <= x && b <= y && (a < x || b < y)))
        .collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    front.dedup();
    front
}

/// Local costs of every agent, then the commands of each subsystem (paper Fig. 8).
fn behaviour(r: &Results, s: &StartupSeries) -> Drawing {
    let line = |i: usize, values: &[Vec<f64>]| Series {
        label: s.agents[i].clone(),
        points: s.time.iter().copied().zip(values[i].iter().copied()).collect(),
        reference: false,
    };
    let mut panels = vec![Panel {
        title: "local costs".into(),
        y_label: "c (–)".into(),
        series: (0..s.agents.len()).map(|i| line(i, &s.cost)).collect(),
    }];
    for (k, group) in r.disruption.groups.iter().enumerate() {
        let members: Vec<usize> = group.iter().filter_map(|id| s.agents.iter().position(|a| a == id)).collect();
        panels.push(Panel {
            title: format!("subsystem {}: commands of {}", k + 1, group.join(", ")),
            y_label: "n, v (–)".into(),
            series: members.iter().map(|&i| line(i, &s.command)).collect(),
        });
    }
    Drawing::Timeseries(panels, (0.0, s.time.last().copied().unwrap_or(1.0)))
}

fn rounds(r: &Results) -> Result<Drawing, String> {
    let points: Vec<(f64, f64)> =
        r.dmpc_rounds.iter().filter_map(|p| Some((f64::from(p.rounds), p.row.total_cost?))).collect();
    if points.is_empty() {
        let why =
            r.dmpc_rounds.iter().find(|p| p.row.reason.is_some()).map_or("no rounds".into(), |p| p.row.skip_text());
        return Err(format!("{}: {why}", DMPC.0));
    }
    let mut curves = vec![Curve { label: "DMPC".into(), points: points.clone(), style: Style::LineMarkers }];
    if let Some(m) = r.controllers.get(MPC).and_then(|c| c.total_cost) {
        let (x0, x1) = (points[0].0, points[points.len() - 1].0);
        curves.push(Curve { label: "MPC".into(), points: vec![(x0, m), (x1, m)], style: Style::Dashed });
    }
    Ok(Drawing::Chart(Chart {
        title: String::new(),
        x_label: "communication rounds".into(),
        y_label: "total cost (–)".into(),
        curves,
    }))
}

fn disruption(r: &Results) -> Result<Drawing, String> {
    let reference = r.normalisation.reference.clone().ok_or("neither MPC nor the optimal benchmark ran")?;
    let mut curves: Vec<Curve> = NEW_APPROACHES
        .iter()
        .filter_map(|name| {
            let series = r.disruption.controllers.get(*name)?;
            let points: Vec<(f64, f64)> =
                series.points.iter().filter_map(|p| Some((p.t_fail_min, p.relative_to_reference?))).collect();
            (!points.is_empty()).then(|| Curve { label: name.to_string(), points, style: Style::LineMarkers })
        })
        .collect();
    if curves.is_empty() {
        return Err("none of the disrupted controllers is available".into());
    }
    let ts = &r.study.t_fail_min;
    if let (Some(&a), Some(&b)) = (ts.first(), ts.last()) {
        curves.push(Curve {
            label: format!("{reference}, undisrupted"),
            points: vec![(a, 1.0), (b, 1.0)],
            style: Style::Dashed,
        });
    }
    Ok(Drawing::Chart(Chart {
        title: String::new(),
        x_label: "t_fail (min)".into(),
        y_label: format!("total cost / undisrupted {reference}'s"),
        curves,
    }))
}

/// One panel per fault and onset: each controller's total cost over its undisturbed one.
fn faults(r: &Results) -> Result<Drawing, String> {
    let names: Vec<&str> = FAULTED.iter().copied().filter(|n| r.faults.contains_key(*n)).collect();
    let mut panels = Vec::new();
    for fault in &r.study.faults {
        for &onset in &r.study.fault_onsets_min {
            let values: Vec<Option<f64>> = names
                .iter()
                .map(|n| {
                    let p = r.faults[*n].points.iter().find(|p| p.fault == *fault && p.onset_min == onset)?;
                    p.relative_to_undisturbed
                })
                .collect();
            if values.iter().any(Option::is_some) {
                panels.push(BarPanel {
                    title: format!("{fault} at {onset} min"),
                    x_label: "total cost / undisturbed".into(),
                    values,
                    reference: Some(1.0),
                });
            }
        }
    }
    if panels.is_empty() {
        return Err("no controller ran with a fault".into());
    }
    let categories = names
        .iter()
        .map(|n| if r.faults[*n].undisturbed.available { n.to_string() } else { format!("{n} (n/a)") })
        .collect();
    Ok(Drawing::Bars(categories, panels))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pareto_front_keeps_the_undominated_points() {
        let pts = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (2.0, 3.0)];
        assert_eq!(pareto_front(&pts), vec![(1.0, 5.0), (2.0, 3.0), (4.0, 1.0)]);
    }
}
