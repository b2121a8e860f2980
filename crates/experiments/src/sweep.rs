//! Parameter sweeps, run in parallel across cores (rayon), one result folder per run and a
//! `sweep.csv` beside them.
//!
//! The disruption sweep (paper Fig. 10): the scenario once without a partition, then once per
//! failure time t_fail with the partition from t_fail to the end — the scenario's own partition
//! groups if it declares one, else the subsystems of the network (each pump with the valves it
//! serves: the paper's lower and upper subsystem).
//!
//! The DMPC communication sweep (paper Fig. 9): DMPC once per number of rounds, beside central
//! MPC and the optimal benchmark on the same scenario, each cost also relative to theirs; each
//! of them takes those of the given controller parameters it has (e.g. `surrogate=FILE` all
//! three, `horizon` MPC and DMPC).
//!
//! The fault sweep ("Technical faults"): the scenario once undisturbed, then once per technical
//! fault ([`crate::faults`]) and onset time, the fault lasting from its onset to the end; per
//! run the total cost, energy, unmet demand and recovery time, relative to the undisturbed run.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use agents::{AgentKind, Agents};
use hydraulics::NodeKind;
use serde::Serialize;

use crate::faults::{Fault, FaultKind, Sensor};
use crate::output::{OutputError, write_csv, write_outputs};
use crate::plot::{Chart, Curve, Style, draw_chart};
use crate::runner::{Record, RunError, RunResult, Wrap, run_with};
use crate::scenario::{DisruptionRecord, METRIC_PERIOD, Scenario};

/// One line of `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub t_fail_min: f64,
    pub total_cost: f64,
    pub energy_kwh: f64,
    pub flow_deviation_mean: f64,
    /// Total cost relative to the undisrupted run of the same controller.
    pub relative_cost: f64,
}

/// Why a sweep stopped.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("run with t_fail = {t_fail_min} min: {error}")]
    Run { t_fail_min: f64, error: RunError },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("cannot write {path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("--t-fail {0} min is not a time within the scenario")]
    BadTime(f64),
    #[error("--t-fail {0} min is given twice; each failure time is one run (folder t_fail_{0}min)")]
    RepeatedTime(f64),
    #[error("--rounds {0} is given twice; each number of rounds is one run (folder dmpc_rounds_{0})")]
    RepeatedRounds(usize),
    #[error("run '{label}': {error}")]
    Case { label: String, error: RunError },
    #[error("{0}")]
    Scenario(#[from] crate::scenario::ScenarioError),
    #[error("--param {0}: none of mpc, optimal and dmpc takes a parameter of this name")]
    UnknownParameter(String),
    #[error("run '{label}': {error}")]
    Faulted { label: String, error: RunError },
    #[error("--faults {0}: no such fault type; the sweep knows {list}", list = SWEEP_FAULTS.join(", "))]
    UnknownFault(String),
    #[error("--faults {0} is given twice")]
    RepeatedFault(String),
    #[error("--onsets {0} min is not a time within the scenario")]
    BadOnset(f64),
    #[error("--onsets {0} min is given twice; each onset is one run per fault type")]
    RepeatedOnset(f64),
    #[error("cannot encode {path}: {error}")]
    Json { path: PathBuf, error: serde_json::Error },
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

/// The controller parameters of a sweep: numbers and text (file paths), by name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Parameters {
    pub numbers: Vec<(String, f64)>,
    pub text: Vec<(String, String)>,
}

impl Parameters {
    /// Those of the parameters that `controller` takes.
    fn of(&self, controller: &str) -> Parameters {
        let info = control::catalogue().into_iter().find(|c| c.name == controller);
        let takes_number = |k: &str| info.as_ref().is_some_and(|c| c.parameters.iter().any(|p| p.name == k));
        let takes_text = |k: &str| info.as_ref().is_some_and(|c| c.text_parameters.iter().any(|p| p.name == k));
        Parameters {
            numbers: self.numbers.iter().filter(|(k, _)| takes_number(k)).cloned().collect(),
            text: self.text.iter().filter(|(k, _)| takes_text(k)).cloned().collect(),
        }
    }

    /// `scenario` with `controller` and those of the parameters it takes, `extra` over them.
    fn apply(&self, scenario: &Scenario, controller: &str, extra: &[(String, f64)]) -> Result<Scenario, SweepError> {
        let own = self.of(controller);
        let numbers: Vec<(String, f64)> = own.numbers.into_iter().chain(extra.iter().cloned()).collect();
        Ok(scenario.clone().with_controller(controller, &numbers)?.with_text_parameters(&own.text))
    }
}

/// One line of the DMPC rounds sweep's `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundsRow {
    pub rounds: usize,
    pub total_cost: f64,
    pub energy_kwh: f64,
    pub flow_deviation_mean: f64,
    pub relative_to_mpc: f64,
    pub relative_to_optimal: f64,
}

/// Run DMPC with each number of `rounds`, central MPC and the optimal benchmark on `scenario`
/// (in parallel), each with those of `parameters` it takes, and write `out/dmpc_rounds_<k>/`,
/// `out/mpc/`, `out/optimal/` and `out/sweep.csv`. A parameter none of them takes is an error.
pub fn dmpc_rounds_sweep(
    scenario: &Scenario,
    rounds: &[usize],
    parameters: &Parameters,
    out: &Path,
) -> Result<Vec<RoundsRow>, SweepError> {
    if let Some(k) = first_repeated(rounds) {
        return Err(SweepError::RepeatedRounds(*k));
    }
    let controllers = ["mpc", "optimal", "dmpc"];
    let names = parameters.numbers.iter().map(|(k, _)| k).chain(parameters.text.iter().map(|(k, _)| k));
    for name in names {
        let taken = |c: &&str| {
            let own = parameters.of(c);
            own.numbers.iter().any(|(k, _)| k == name) || own.text.iter().any(|(k, _)| k == name)
        };
        if !controllers.iter().any(taken) {
            return Err(SweepError::UnknownParameter(name.clone()));
        }
    }
    let mut cases: Vec<(String, Scenario)> = vec![
        ("mpc".into(), parameters.apply(scenario, "mpc", &[])?),
        ("optimal".into(), parameters.apply(scenario, "optimal", &[])?),
    ];
    for &k in rounds {
        cases.push((format!("dmpc_rounds_{k}"), parameters.apply(scenario, "dmpc", &[("rounds".into(), k as f64)])?));
    }
    let results: Vec<RunResult> = cases
        .par_iter()
        .map(|(label, s)| {
            run_with(s, &|c, _| Ok(c), &mut |_| {}).map_err(|error| SweepError::Case { label: label.clone(), error })
        })
        .collect::<Result<_, _>>()?;
    for ((label, _), r) in cases.iter().zip(&results) {
        write_outputs(r, &out.join(label))?;
    }
    let (mpc, optimal) = (results[0].summary.total_cost, results[1].summary.total_cost);
    let relative = |c: f64, base: f64| if base > 0.0 { c / base } else { f64::NAN };
    let rows: Vec<RoundsRow> = rounds
        .iter()
        .zip(&results[2..])
        .map(|(&k, r)| RoundsRow {
            rounds: k,
            total_cost: r.summary.total_cost,
            energy_kwh: r.summary.energy_kwh,
            flow_deviation_mean: r.summary.flow_deviation_mean,
            relative_to_mpc: relative(r.summary.total_cost, mpc),
            relative_to_optimal: relative(r.summary.total_cost, optimal),
        })
        .collect();
    let header =
        ["rounds", "total_cost", "energy_kwh", "flow_deviation_mean", "relative_to_mpc", "relative_to_optimal"];
    let records = rows.iter().map(|r| {
        let numbers = [r.total_cost, r.energy_kwh, r.flow_deviation_mean, r.relative_to_mpc, r.relative_to_optimal];
        std::iter::once(r.rounds.to_string()).chain(numbers.map(|v| format!("{v:.9}"))).collect::<Vec<_>>()
    });
    write_sweep_csv(out, &header, records)?;
    Ok(rows)
}

/// `scenario` without its partitions, then, for a failure time `t_fail_min` (minutes),
/// partitioned from then to the end: into the scenario's own partition groups if it declares
/// any, else into the subsystems of the network. Its other disruptions are kept.
pub fn disrupted(scenario: &Scenario, t_fail_min: Option<f64>) -> Scenario {
    let groups = scenario.disruptions.iter().find_map(|d| match d {
        DisruptionRecord::Partition { groups, .. } => groups.clone(),
        _ => None,
    });
    let mut s = scenario.clone();
    s.disruptions.retain(|d| !matches!(d, DisruptionRecord::Partition { .. }));
    if let Some(t) = t_fail_min {
        s.disruptions.push(DisruptionRecord::Partition { at: t * 60.0, heal: None, groups });
    }
    s
}

/// The first value of `values` that comes again later.
fn first_repeated<T: PartialEq>(values: &[T]) -> Option<&T> {
    values.iter().enumerate().find(|(k, v)| values[k + 1..].contains(v)).map(|(_, v)| v)
}

/// Check the failure times of a disruption sweep (minutes): each a time within the scenario,
/// none twice.
pub fn check_failure_times(scenario: &Scenario, t_fail_min: &[f64]) -> Result<(), SweepError> {
    if let Some(&bad) = t_fail_min.iter().find(|&&t| !(t.is_finite() && t >= 0.0 && t * 60.0 < scenario.duration)) {
        return Err(SweepError::BadTime(bad));
    }
    match first_repeated(t_fail_min) {
        Some(&t) => Err(SweepError::RepeatedTime(t)),
        None => Ok(()),
    }
}

/// Run the disruption sweep and write `out/undisrupted/`, `out/t_fail_<T>min/` and
/// `out/sweep.csv`.
pub fn disruption_sweep(
    scenario: &Scenario,
    t_fail_min: &[f64],
    wrap: &Wrap,
    out: &Path,
) -> Result<Vec<SweepRow>, SweepError> {
    check_failure_times(scenario, t_fail_min)?;
    let cases: Vec<Option<f64>> = std::iter::once(None).chain(t_fail_min.iter().map(|&t| Some(t))).collect();
    let results: Vec<RunResult> = cases
        .par_iter()
        .map(|&t| {
            run_with(&disrupted(scenario, t), wrap, &mut |_| {})
                .map_err(|error| SweepError::Run { t_fail_min: t.unwrap_or(f64::INFINITY), error })
        })
        .collect::<Result<_, _>>()?;
    let folder = |t: Option<f64>| match t {
        None => out.join("undisrupted"),
        Some(t) => out.join(format!("t_fail_{t}min")),
    };
    for (t, r) in cases.iter().zip(&results) {
        write_outputs(r, &folder(*t))?;
    }
    let base = results[0].summary.total_cost;
    let rows: Vec<SweepRow> = cases[1..]
        .iter()
        .zip(&results[1..])
        .map(|(t, r)| SweepRow {
            t_fail_min: t.unwrap_or(0.0),
            total_cost: r.summary.total_cost,
            energy_kwh: r.summary.energy_kwh,
            flow_deviation_mean: r.summary.flow_deviation_mean,
            relative_cost: if base > 0.0 { r.summary.total_cost / base } else { 1.0 },
        })
        .collect();
    let header = ["t_fail_min", "total_cost", "energy_kwh", "flow_deviation_mean", "relative_cost"];
    let records = rows.iter().map(|r| {
        let numbers = [r.total_cost, r.energy_kwh, r.flow_deviation_mean, r.relative_cost];
        std::iter::once(r.t_fail_min.to_string()).chain(numbers.map(|v| format!("{v:.9}"))).collect::<Vec<_>>()
    });
    write_sweep_csv(out, &header, records)?;
    Ok(rows)
}

/// The fault types a fault sweep can apply, by name ([`sweep_fault`]).
pub const SWEEP_FAULTS: [&str; 8] = [
    "pump_trip",
    "pump_degradation",
    "valve_stuck",
    "valve_fails_closed",
    "sensor_bias",
    "sensor_dropout",
    "leak",
    "demand_surge",
];

/// The fault types of a fault sweep without `--faults`.
pub const STANDARD_SWEEP_FAULTS: [&str; 5] = ["pump_trip", "pump_degradation", "valve_stuck", "sensor_bias", "leak"];

/// A consumer counts as served when its mean flow over the last [`RECOVERY_WINDOW_S`] is within
/// this share of its mean demand …
pub const RECOVERY_TOLERANCE: f64 = 0.05;
/// … or within this many m³/h of it (for demands near 0).
pub const RECOVERY_FLOOR_M3H: f64 = 0.01;
/// The window of those means (s): the local loops follow the day profile's fluctuations with a
/// lag that, sample by sample, leaves 5 % errors even undisturbed.
pub const RECOVERY_WINDOW_S: f64 = 30.0;

/// The fault of type `name` as a fault sweep applies it to the plant of `agents`: to its last
/// pump (in a stack of zones, the top zone's), its last valve, and the junction the last pump
/// delivers into — a trip; a degradation to half the head; the valve stuck where it is, or
/// failing closed; the pump's pressure sensor reading 0.1 bar high, or lost; a leak of
/// C = 0.5 m³/h per bar^γ; the valve's consumer demanding 1.5 times as much. `None` for an
/// unknown name or a plant without a pump or a valve.
pub fn sweep_fault(name: &str, network: &hydraulics::Network, agents: &Agents) -> Option<FaultKind> {
    let last = |kind: AgentKind| agents.list.iter().rev().find(|a| a.kind == kind);
    let (pump, valve) = (last(AgentKind::Pump)?, last(AgentKind::Valve)?);
    let discharge = network.links[pump.link].to;
    let is_junction = |n: usize| matches!(network.nodes[n].kind, NodeKind::Junction { .. });
    let junction =
        if is_junction(discharge) { discharge } else { (0..network.nodes.len()).find(|&n| is_junction(n))? };
    let (p, v) = (pump.id.clone(), valve.id.clone());
    Some(match name {
        "pump_trip" => FaultKind::PumpTrip { pump: p, lockout: None },
        "pump_degradation" => FaultKind::PumpDegradation { pump: p, factor: 0.5 },
        "valve_stuck" => FaultKind::ValveStuck { valve: v, opening: None },
        "valve_fails_closed" => FaultKind::ValveFailsClosed { valve: v },
        "sensor_bias" => FaultKind::SensorBias { agent: p, sensor: Sensor::Pressure, bias: 0.1 },
        "sensor_dropout" => FaultKind::SensorDropout { agent: p, sensor: None },
        "leak" => FaultKind::Leak { junction: network.nodes[junction].id.clone(), coefficient: 0.5 },
        "demand_surge" => FaultKind::DemandSurge { valve: v, factor: 1.5 },
        _ => return None,
    })
}

/// `scenario` without its own faults, then, for a fault type `name` and an onset `onset_min`
/// (min), with that fault ([`sweep_fault`]) from its onset to the end: a run of a fault sweep,
/// here and in `fluidmas reproduce`. An unknown name, or a plant without a pump or a valve, is
/// an error.
pub fn faulted(scenario: &Scenario, fault: Option<(&str, f64)>) -> Result<Scenario, SweepError> {
    let mut s = scenario.clone();
    s.faults.clear();
    if let Some((name, onset_min)) = fault {
        let agents = Agents::from_network(&scenario.network, &scenario.weights);
        let kind =
            sweep_fault(name, &scenario.network, &agents).ok_or_else(|| SweepError::UnknownFault(name.into()))?;
        s.faults.push(Fault { at: onset_min * 60.0, end: None, kind });
    }
    Ok(s)
}

/// One line of a fault sweep's `sweep.csv` and `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultRow {
    /// The fault's type and what it strikes.
    pub fault: String,
    pub target: String,
    pub onset_min: f64,
    pub total_cost: f64,
    pub energy_kwh: f64,
    pub unmet_demand_m3: f64,
    /// Time from the onset until every consumer is served to the end (s, [`recovery_time`]);
    /// `None` where the run does not recover.
    pub recovery_s: Option<f64>,
    /// Total cost relative to the undisturbed run.
    pub relative_cost: f64,
    /// Unmet demand beyond the undisturbed run's (m³).
    pub extra_unmet_m3: f64,
}

/// What a fault sweep found: the undisturbed run's figures and a row per fault and onset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultSweep {
    pub scenario: String,
    pub controller: String,
    pub undisturbed_total_cost: f64,
    pub undisturbed_energy_kwh: f64,
    pub undisturbed_unmet_demand_m3: f64,
    pub rows: Vec<FaultRow>,
}

/// The time (s) from `onset` until every consumer valve of `agents` in `record` is served —
/// its mean flow over the last [`RECOVERY_WINDOW_S`] within [`RECOVERY_TOLERANCE`] of its mean
/// demand, or [`RECOVERY_FLOOR_M3H`] — at every sample from then to the end: 0 where none is
/// ever short after the onset; `None` where one is short at the end of the run.
pub fn recovery_time(record: &Record, agents: &Agents, onset: f64) -> Option<f64> {
    let window = ((RECOVERY_WINDOW_S / METRIC_PERIOD).round() as usize).max(1);
    let mean = |x: &[f64], k: usize| {
        let from = (k + 1).saturating_sub(window);
        x[from..=k].iter().sum::<f64>() / (k + 1 - from) as f64
    };
    let served = |k: usize| {
        agents.valves().all(|i| {
            let (d, q) = (mean(&record.demand[i], k), mean(&record.flow[i], k));
            (d - q).abs() <= (RECOVERY_TOLERANCE * d).max(RECOVERY_FLOOR_M3H)
        })
    };
    let after: Vec<usize> = (0..record.time.len()).filter(|&k| record.time[k] >= onset).collect();
    match after.iter().rev().find(|&&k| !served(k)) {
        None => Some(0.0),
        Some(&last_short) => record.time.get(last_short + 1).map(|t| t - onset),
    }
}

/// Check a fault sweep's fault types — each known ([`SWEEP_FAULTS`]), none twice — and its
/// onsets (minutes): each a time within the scenario, none twice.
pub fn check_fault_sweep(scenario: &Scenario, names: &[String], onsets_min: &[f64]) -> Result<(), SweepError> {
    check_sweep_faults(names)?;
    check_failure_times(scenario, onsets_min).map_err(|e| match e {
        SweepError::BadTime(t) => SweepError::BadOnset(t),
        SweepError::RepeatedTime(t) => SweepError::RepeatedOnset(t),
        other => other,
    })
}

/// Check the names of a fault sweep's faults: each known ([`SWEEP_FAULTS`]), none twice.
fn check_sweep_faults(names: &[String]) -> Result<(), SweepError> {
    if let Some(bad) = names.iter().find(|n| !SWEEP_FAULTS.contains(&n.as_str())) {
        return Err(SweepError::UnknownFault(bad.clone()));
    }
    match first_repeated(names) {
        Some(n) => Err(SweepError::RepeatedFault(n.clone())),
        None => Ok(()),
    }
}

/// Run the fault sweep: `scenario` (its own faults left out) undisturbed and once per fault type
/// of `names` ([`sweep_fault`]) and onset of `onsets_min` (minutes), the fault from its onset
/// to the end, in parallel; write `out/undisturbed/`, `out/<fault>_<T>min/`, `out/sweep.csv`,
/// `out/sweep.json` and the figure `out/faults.svg`/`.png` (cost relative to the undisturbed run
/// over the onset, a curve per fault type).
pub fn fault_sweep(
    scenario: &Scenario,
    names: &[String],
    onsets_min: &[f64],
    wrap: &Wrap,
    out: &Path,
) -> Result<FaultSweep, SweepError> {
    check_fault_sweep(scenario, names, onsets_min)?;
    let agents = Agents::from_network(&scenario.network, &scenario.weights);
    /// One run of the sweep: its folder, its scenario, and its fault's type and onset (min).
    struct Case<'a> {
        label: String,
        scenario: Scenario,
        fault: Option<(&'a str, f64)>,
    }
    let mut cases = vec![Case { label: "undisturbed".into(), scenario: faulted(scenario, None)?, fault: None }];
    for name in names {
        for &t in onsets_min {
            let fault = Some((name.as_str(), t));
            cases.push(Case { label: format!("{name}_{t}min"), scenario: faulted(scenario, fault)?, fault });
        }
    }
    let results: Vec<RunResult> = cases
        .par_iter()
        .map(|c| {
            run_with(&c.scenario, wrap, &mut |_| {})
                .map_err(|error| SweepError::Faulted { label: c.label.clone(), error })
        })
        .collect::<Result<_, _>>()?;
    for (c, r) in cases.iter().zip(&results) {
        write_outputs(r, &out.join(&c.label))?;
    }
    let undisturbed = &results[0].summary;
    let rows: Vec<FaultRow> = cases[1..]
        .iter()
        .zip(&results[1..])
        .filter_map(|(c, r)| {
            let (name, t) = c.fault?;
            let fault = c.scenario.faults.first()?;
            Some(FaultRow {
                fault: name.to_string(),
                target: fault.target(),
                onset_min: t,
                total_cost: r.summary.total_cost,
                energy_kwh: r.summary.energy_kwh,
                unmet_demand_m3: r.summary.unmet_demand_m3,
                recovery_s: recovery_time(&r.record, &agents, t * 60.0),
                relative_cost: if undisturbed.total_cost > 0.0 {
                    r.summary.total_cost / undisturbed.total_cost
                } else {
                    1.0
                },
                extra_unmet_m3: r.summary.unmet_demand_m3 - undisturbed.unmet_demand_m3,
            })
        })
        .collect();
    let sweep = FaultSweep {
        scenario: undisturbed.scenario.clone(),
        controller: undisturbed.controller.clone(),
        undisturbed_total_cost: undisturbed.total_cost,
        undisturbed_energy_kwh: undisturbed.energy_kwh,
        undisturbed_unmet_demand_m3: undisturbed.unmet_demand_m3,
        rows,
    };
    let header = [
        "fault",
        "target",
        "onset_min",
        "total_cost",
        "energy_kwh",
        "unmet_demand_m3",
        "recovery_s",
        "relative_cost",
        "extra_unmet_m3",
    ];
    let records = sweep.rows.iter().map(|r| {
        let numbers = [r.total_cost, r.energy_kwh, r.unmet_demand_m3].map(|v| format!("{v:.9}"));
        let recovery = r.recovery_s.map_or(String::new(), |v| format!("{v}"));
        let relative = [r.relative_cost, r.extra_unmet_m3].map(|v| format!("{v:.9}"));
        [r.fault.clone(), r.target.clone(), r.onset_min.to_string()]
            .into_iter()
            .chain(numbers)
            .chain([recovery])
            .chain(relative)
            .collect::<Vec<_>>()
    });
    write_sweep_csv(out, &header, records)?;
    let path = out.join("sweep.json");
    let json = serde_json::to_string_pretty(&sweep).map_err(|error| SweepError::Json { path: path.clone(), error })?;
    std::fs::write(&path, json + "\n").map_err(|error| SweepError::Io { path, error })?;
    let chart = Chart {
        title: format!("Technical faults — {} on {}", sweep.controller, sweep.scenario),
        x_label: "fault onset (min)".into(),
        y_label: "total cost / undisturbed run".into(),
        curves: names
            .iter()
            .map(|name| Curve {
                label: name.clone(),
                points: sweep
                    .rows
                    .iter()
                    .filter(|r| r.fault == *name)
                    .map(|r| (r.onset_min, r.relative_cost))
                    .collect(),
                style: Style::LineMarkers,
            })
            .collect(),
    };
    draw_chart(&chart, &out.join("faults.svg"), &out.join("faults.png"))?;
    Ok(sweep)
}

/// Write `out/sweep.csv`: the header, then one record per sweep point.
fn write_sweep_csv(out: &Path, header: &[&str], records: impl Iterator<Item = Vec<String>>) -> Result<(), SweepError> {
    let path = out.join("sweep.csv");
    let header = header.iter().map(|h| h.to_string()).collect();
    write_csv(&path, std::iter::once(header).chain(records)).map_err(|error| SweepError::Io { path, error })
}

#[cfg(test)]
mod tests {
    use super::*;

    const STARTUP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/startup30s.toml");

    #[test]
    fn a_fault_sweep_writes_a_row_per_fault_and_onset_with_its_recovery() {
        let mut scenario = Scenario::load(STARTUP).unwrap();
        scenario.duration = 30.0;
        let out = std::env::temp_dir().join(format!("fluidmas-sweep-faults-{}", std::process::id()));
        let wrap = |c: Box<dyn control::Controller>, _: &agents::Agents| Ok(c);
        let names: Vec<String> = ["pump_trip", "demand_surge"].map(String::from).to_vec();
        let sweep = fault_sweep(&scenario, &names, &[0.1, 0.2], &wrap, &out).unwrap();
        assert_eq!(sweep.rows.len(), 4);
        let trip = &sweep.rows[0];
        assert_eq!((trip.fault.as_str(), trip.target.as_str(), trip.onset_min), ("pump_trip", "pump2", 0.1));
        assert!(trip.relative_cost.is_finite() && trip.extra_unmet_m3 > 0.0, "{trip:?}");
        for f in ["sweep.csv", "sweep.json", "faults.svg", "undisturbed/summary.json", "pump_trip_0.1min/faults.csv"] {
            assert!(out.join(f).exists(), "{f}");
        }
        let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
        assert!(csv.starts_with("fault,target,onset_min,total_cost"), "{csv}");
        std::fs::remove_dir_all(&out).ok();
        let err = fault_sweep(&scenario, &["meteor".to_string()], &[0.1], &wrap, &out).unwrap_err();
        assert!(err.to_string().contains("meteor") && err.to_string().contains("pump_trip"), "{err}");
        let err = fault_sweep(&scenario, &names, &[0.1, 9.0], &wrap, &out).unwrap_err();
        assert_eq!(err.to_string(), "--onsets 9 min is not a time within the scenario");
        assert!(!out.exists(), "nothing was written");
    }

    #[test]
    fn recovery_is_the_time_until_every_consumer_is_served_to_the_end() {
        let (_, agents) = agents::booster_station();
        let n = 240; // 120 s
        let time: Vec<f64> = (1..=n).map(|k| k as f64 * METRIC_PERIOD).collect();
        let mut record =
            Record { time, demand: vec![vec![0.5; n]; 7], flow: vec![vec![0.5; n]; 7], ..Record::default() };
        // Valve 4 (agent 5) 0.2 m³/h short from 10 s to 30 s: its 30-s mean is back within 5 %
        // (0.025 m³/h, at most 7 short samples of 60) at 56 s; a blip of 0.02 at 50 s is within.
        for k in 19..59 {
            record.flow[5][k] = 0.3;
        }
        record.flow[5][99] = 0.48;
        assert_eq!(recovery_time(&record, &agents, 10.0), Some(46.0));
        // Short again from 75.5 s to 85.5 s: served from 112 s on to the end.
        for k in 150..171 {
            record.flow[5][k] = 0.3;
        }
        assert_eq!(recovery_time(&record, &agents, 10.0), Some(102.0));
        // Dry for the last 10 s: not recovered.
        record.flow[5][n - 20..].fill(0.0);
        assert_eq!(recovery_time(&record, &agents, 10.0), None);
        record.flow = record.demand.clone();
        assert_eq!(recovery_time(&record, &agents, 5.0), Some(0.0), "served all along");
    }

    #[test]
    fn a_failure_time_or_a_number_of_rounds_given_twice_is_refused_before_any_run() {
        let scenario = Scenario::load(STARTUP).unwrap();
        let out = std::env::temp_dir().join(format!("fluidmas-sweep-twice-{}", std::process::id()));
        let wrap = |c: Box<dyn control::Controller>, _: &agents::Agents| Ok(c);
        let err = disruption_sweep(&scenario, &[0.1, 0.2, 0.1], &wrap, &out).unwrap_err();
        assert!(matches!(err, SweepError::RepeatedTime(t) if t == 0.1), "{err}");
        assert!(err.to_string().contains("0.1 min is given twice"), "{err}");
        assert!(check_failure_times(&scenario, &[0.1, 0.2]).is_ok());
        assert!(matches!(check_failure_times(&scenario, &[0.6]), Err(SweepError::BadTime(_))), "beyond 30 s");
        let err = dmpc_rounds_sweep(&scenario, &[0, 2, 2], &Parameters::default(), &out).unwrap_err();
        assert!(matches!(err, SweepError::RepeatedRounds(2)), "{err}");
        assert!(!out.exists(), "nothing was written");
    }

    #[test]
    fn each_controller_of_the_rounds_sweep_takes_the_parameters_it_has() {
        let given = Parameters {
            numbers: vec![("horizon".into(), 2.0), ("levels".into(), 10.0)],
            text: vec![("surrogate".into(), "s.json".into())],
        };
        let surrogate = vec![("surrogate".to_string(), "s.json".to_string())];
        assert_eq!(given.of("mpc"), Parameters { numbers: vec![("horizon".into(), 2.0)], text: surrogate.clone() });
        assert_eq!(given.of("optimal"), Parameters { numbers: vec![("levels".into(), 10.0)], text: surrogate.clone() });
        let scenario = Scenario::load(STARTUP).unwrap();
        let dmpc = given.apply(&scenario, "dmpc", &[("rounds".into(), 3.0)]).unwrap();
        assert_eq!(dmpc.parameters, [("horizon".to_string(), 2.0), ("rounds".to_string(), 3.0)]);
        assert_eq!(dmpc.text_parameters, surrogate);
        let out = std::env::temp_dir().join(format!("fluidmas-sweep-unknown-{}", std::process::id()));
        let unknown = Parameters { numbers: vec![("safety_factor".into(), 1.2)], text: vec![] };
        let err = dmpc_rounds_sweep(&scenario, &[0], &unknown, &out).unwrap_err();
        assert!(matches!(&err, SweepError::UnknownParameter(k) if k == "safety_factor"), "{err}");
        assert!(!out.exists());
    }
}
