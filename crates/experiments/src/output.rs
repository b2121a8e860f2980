//! The files of a run: `timeseries.csv`, `summary.json`, `timeseries.svg` and `timeseries.png`,
//! and `faults.csv` for a scenario with technical faults.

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
    let path = dir.join("timeseries.csv");
    let records = std::iter::once(timeseries_header(result)).chain(timeseries_rows(result));
    write_csv(&path, records).map_err(|error| OutputError::Io { path, error })?;
    write(&dir.join("summary.json"), &(serde_json::to_string_pretty(&result.summary)? + "\n"))?;
    if !result.summary.faults.is_empty() {
        let path = dir.join("faults.csv");
        write_csv(&path, fault_rows(&result.summary.faults)).map_err(|error| OutputError::Io { path, error })?;
    }
    for (name, contents) in &result.report.files {
        write(&dir.join(name), contents)?;
    }
    let title = format!("{} — {}", result.summary.scenario, result.summary.controller);
    let span = (0.0, result.record.time.last().copied().unwrap_or(1.0));
    draw_timeseries(&title, span, &panels(result), &dir.join("timeseries.svg"), &dir.join("timeseries.png"))?;
    Ok(())
}

/// The rows of `faults.csv`, the header first: `fault,type,target,began_s,ended_s`, one row per
/// fault of the scenario; a time is empty where the fault did not begin, or did not end, within
/// the run.
fn fault_rows(faults: &[crate::faults::FaultWindow]) -> Vec<Vec<String>> {
    let time = |t: Option<f64>| t.map_or(String::new(), |t| t.to_string());
    let header = ["fault", "type", "target", "began_s", "ended_s"].map(String::from).to_vec();
    std::iter::once(header)
        .chain(
            faults
                .iter()
                .map(|f| vec![f.fault.to_string(), f.kind.clone(), f.target.clone(), time(f.began_s), time(f.ended_s)]),
        )
        .collect()
}

/// Write `records` (the header first, every record as long as the header) to the CSV file
/// `path`; a field holding a comma, a double quote or a line break is quoted (RFC 4180).
pub(crate) fn write_csv<R, F>(path: &Path, records: impl IntoIterator<Item = R>) -> std::io::Result<()>
where
    R: IntoIterator<Item = F>,
    F: AsRef<[u8]>,
{
    let mut w = csv::Writer::from_path(path)?;
    for record in records {
        w.write_record(record)?;
    }
    w.flush()
}

/// The header of `timeseries.csv`, which has one row per 0.5 s sample: the time; for every
/// valve agent demand, flow, command, setting, pressure (drop, bar), cost, messages and bytes
/// sent; for every pump agent flow, command, setting, pressure (rise, bar), power (W), cost,
/// messages and bytes; then the global cost, all messages and bytes (the central unit's
/// included) and the controller's compute time (s).
fn timeseries_header(result: &RunResult) -> Vec<String> {
    let mut header = vec!["time_s".to_string()];
    for a in &result.agents.list {
        let cols: &[&str] = match a.kind {
            AgentKind::Valve => {
                &["demand_m3h", "flow_m3h", "command", "setting", "pressure_bar", "cost", "messages", "bytes"]
            }
            AgentKind::Pump => {
                &["flow_m3h", "command", "setting", "pressure_bar", "power_w", "cost", "messages", "bytes"]
            }
        };
        header.extend(cols.iter().map(|c| format!("{}.{c}", a.id)));
    }
    header.extend(["global_cost", "messages", "bytes", "compute_time_s"].map(String::from));
    header
}

/// The rows of `timeseries.csv` (columns: [`timeseries_header`]), the numbers as text.
fn timeseries_rows(result: &RunResult) -> impl Iterator<Item = Vec<String>> + '_ {
    let (agents, r) = (&result.agents, &result.record);
    (0..r.time.len()).map(move |k| {
        let mut row = vec![r.time[k].to_string()];
        for (i, a) in agents.list.iter().enumerate() {
            let cols = match a.kind {
                AgentKind::Valve => {
                    [r.demand[i][k], r.flow[i][k], r.command[i][k], r.setting[i][k], r.pressure[i][k], r.cost[i][k]]
                }
                AgentKind::Pump => {
                    [r.flow[i][k], r.command[i][k], r.setting[i][k], r.pressure[i][k], r.power[i][k], r.cost[i][k]]
                }
            };
            row.extend(cols.iter().map(|v| format!("{v:.9}")));
            row.extend([r.agent_messages[i][k].to_string(), r.agent_bytes[i][k].to_string()]);
        }
        row.extend([
            format!("{:.9}", r.global_cost[k]),
            r.messages[k].to_string(),
            r.bytes[k].to_string(),
            format!("{:.3e}", r.compute_time[k]),
        ]);
        row
    })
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
