//! The files of a run: `timeseries.csv`, `summary.json`, `timeseries.svg` and `timeseries.png`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use agents::AgentKind;

use crate::plot::{Panel, PlotError, Series, draw_timeseries};
use crate::runner::RunResult;

/// Why the outputs could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("cannot write {path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("cannot encode the summary: {0}")]
    Json(#[from] serde_json::Error),
}

fn write(path: &Path, text: &str) -> Result<(), OutputError> {
    std::fs::write(path, text).map_err(|error| OutputError::Io { path: path.to_path_buf(), error })
}

/// Write all outputs of `result` into `dir` (created if needed).
pub fn write_outputs(result: &RunResult, dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|error| OutputError::Io { path: dir.to_path_buf(), error })?;
    write(&dir.join("timeseries.csv"), &timeseries_csv(result))?;
    write(&dir.join("summary.json"), &(serde_json::to_string_pretty(&result.summary)? + "\n"))?;
    for (name, contents) in &result.report.files {
        write(&dir.join(name), contents)?;
    }
    let title = format!("{} — {}", result.summary.scenario, result.summary.controller);
    let span = (0.0, result.record.time.last().copied().unwrap_or(1.0));
    draw_timeseries(&title, span, &panels(result), &dir.join("timeseries.svg"), &dir.join("timeseries.png"))?;
    Ok(())
}

/// One row per 0.5 s sample: for every valve agent demand, flow, command, setting, pressure
/// (drop, bar), cost, messages and bytes sent; for every pump agent flow, command, setting,
/// pressure (rise, bar), power (W), cost, messages and bytes; then the global cost, all messages
/// and bytes (the central unit's included) and the controller's compute time.
pub fn timeseries_csv(result: &RunResult) -> String {
    let (agents, r) = (&result.agents, &result.record);
    let mut s = String::from("time_s");
    for a in &agents.list {
        let cols: &[&str] = match a.kind {
            AgentKind::Valve => {
                &["demand_m3h", "flow_m3h", "command", "setting", "pressure_bar", "cost", "messages", "bytes"]
            }
            AgentKind::Pump => {
                &["flow_m3h", "command", "setting", "pressure_bar", "power_w", "cost", "messages", "bytes"]
            }
        };
        for c in cols {
            let _ = write!(s, ",{}.{c}", a.id);
        }
    }
    s += ",global_cost,messages,bytes,compute_time_s\n";
    for k in 0..r.time.len() {
        let _ = write!(s, "{}", r.time[k]);
        for (i, a) in agents.list.iter().enumerate() {
            let cols: Vec<f64> = match a.kind {
                AgentKind::Valve => {
                    vec![r.demand[i][k], r.flow[i][k], r.command[i][k], r.setting[i][k], r.pressure[i][k], r.cost[i][k]]
                }
                AgentKind::Pump => {
                    vec![r.flow[i][k], r.command[i][k], r.setting[i][k], r.pressure[i][k], r.power[i][k], r.cost[i][k]]
                }
            };
            for v in cols {
                let _ = write!(s, ",{v:.9}");
            }
            let _ = write!(s, ",{},{}", r.agent_messages[i][k], r.agent_bytes[i][k]);
        }
        let _ = writeln!(s, ",{:.9},{},{},{:.3e}", r.global_cost[k], r.messages[k], r.bytes[k], r.compute_time[k]);
    }
    s
}

/// The panels of the run figure: demand and supply per valve, pump speeds, valve openings,
/// pump powers, the global cost, and the controller's own panels.
fn panels(result: &RunResult) -> Vec<Panel> {
    let (agents, r) = (&result.agents, &result.record);
    let line = |label: String, values: &Vec<f64>, reference: bool| Series {
        label,
        points: r.time.iter().copied().zip(values.iter().copied()).collect(),
        reference,
    };
    let mut panels: Vec<Panel> = agents
        .valves()
        .map(|i| {
            let id = &agents.list[i].id;
            Panel {
                title: format!("{id}: demand and supply"),
                y_label: "flow (m³/h)".into(),
                series: vec![line("demand".into(), &r.demand[i], true), line("supply".into(), &r.flow[i], false)],
            }
        })
        .collect();
    let of = |kind: AgentKind, values: &Vec<Vec<f64>>| -> Vec<Series> {
        agents
            .list
            .iter()
            .enumerate()
            .filter(|(_, a)| a.kind == kind)
            .map(|(i, a)| line(a.id.clone(), &values[i], false))
            .collect()
    };
    panels.push(Panel {
        title: "pump speeds".into(),
        y_label: "n (–)".into(),
        series: of(AgentKind::Pump, &r.setting),
    });
    panels.push(Panel {
        title: "valve openings".into(),
        y_label: "v (–)".into(),
        series: of(AgentKind::Valve, &r.setting),
    });
    panels.push(Panel { title: "pump power".into(), y_label: "P (W)".into(), series: of(AgentKind::Pump, &r.power) });
    panels.push(Panel {
        title: "global cost (sampled every 0.5 s)".into(),
        y_label: "c (–)".into(),
        series: vec![line("Σ agents".into(), &r.global_cost, false)],
    });
    panels.extend(result.report.panels.iter().map(|p| {
        Panel {
            title: p.title.clone(),
            y_label: p.y_label.clone(),
            series: p
                .series
                .iter()
                .map(|(label, points)| Series { label: label.clone(), points: points.clone(), reference: false })
                .collect(),
        }
    }));
    panels
}
