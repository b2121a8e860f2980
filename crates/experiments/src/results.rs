//! The numbers of the study (`results.json`), plain data gathered from the outcomes of its runs:
//! every controller on the day profile, the 30-s start-up with its settling times, the round
//! sweeps, the disruption sweep and the fault sweep, with the plant, the scenarios and every run's folder, seed
//! and parameters. The views — [`crate::claims`], [`crate::figures`], [`crate::report`] and
//! [`crate::markdown`] — read these numbers and no others.
//!
//! A run whose controller is not available, or does not apply to the plant, has `available:
//! false`, its `reason` (starting with [`NOT_APPLICABLE`] for the latter), and `null` for every
//! number.

use std::collections::BTreeMap;

use agents::{AgentKind, Agents};
use hydraulics::{LinkKind, Network};
use serde::Serialize;

use crate::runner::{Record, Summary};
use crate::scenario::Scenario;
use crate::study::{FaultRun, MPC, OPTIMAL, Plan, Profile, Scenarios, Study};

/// A valve has met its demand once its flow stays within this share of it (10 %).
pub const SETTLE_TOLERANCE: f64 = 0.1;

/// What became of one run: what [`Results::gather`] reads.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// It ran; the start-up runs keep their time series for the settling times and the
    /// behaviour figure, a run of the fault sweep its recovery time (s,
    /// [`crate::sweep::recovery_time`]; `None` where it does not recover, or had no fault).
    Ran { summary: Box<Summary>, trace: Option<Box<(Agents, Record)>>, recovery_s: Option<f64> },
    /// Its controller is not in this build; why, in the registry's words.
    Unavailable(String),
    /// Its controller does not apply to the plant; why, in `control::applicability`'s words.
    NotApplicable(String),
}

/// How the reason of a run whose controller does not apply to the plant starts.
pub const NOT_APPLICABLE: &str = "not applicable: ";

impl Outcome {
    /// Why the run did not happen: the registry's words, or [`NOT_APPLICABLE`] and why.
    pub fn reason(&self) -> Option<String> {
        match self {
            Outcome::Ran { .. } => None,
            Outcome::Unavailable(why) => Some(why.clone()),
            Outcome::NotApplicable(why) => Some(format!("{NOT_APPLICABLE}{why}")),
        }
    }
}

/// Everything the report shows.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    pub software_version: String,
    /// The command that made these results.
    pub command: String,
    pub study: Study,
    pub scenarios: Vec<ScenarioInfo>,
    pub plant: Plant,
    /// The keys of `controllers` in the order of the report's table.
    pub controller_order: Vec<String>,
    /// The day profile, one entry per controller (and per safety factor).
    pub controllers: BTreeMap<String, ControllerRow>,
    /// What Fig. 6 and Fig. 10 divide by: MPC's total cost if it ran, else the optimum's.
    pub normalisation: Normalisation,
    /// The 30-s start-up, per controller.
    pub startup: BTreeMap<String, StartupRow>,
    /// DMPC total cost over its communication rounds.
    pub dmpc_rounds: Vec<SweepPoint>,
    /// The market's total cost over its bidding rounds.
    pub bidding_rounds: Vec<SweepPoint>,
    pub disruption: Disruption,
    /// The fault sweep ("Technical faults"): per controller its undisturbed day run and a point
    /// per fault and onset.
    pub faults: BTreeMap<String, FaultSeries>,
    /// The paper's findings, checked against these numbers ([`crate::claims::evaluate`]).
    pub claims: Vec<Claim>,
    /// The figures drawn of these numbers ([`crate::figures::draw_all`]).
    pub figures: Vec<FigureInfo>,
    pub runs: Vec<RunInfo>,
    /// The scaling sweep ([`crate::scale::Options::for_report`]), where it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale: Option<crate::scale::ScaleResults>,
}

/// One finding of the paper and what our numbers say of it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    pub id: String,
    /// The finding, as a test.
    pub claim: String,
    /// Where the paper makes it.
    pub paper: String,
    /// The controllers it needs.
    pub needs: Vec<String>,
    /// `true` holds, `false` does not hold, `null` not tested.
    pub holds: Option<bool>,
    /// Our numbers, and why a claim does not hold or was not tested.
    pub evidence: String,
}

/// One figure of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureInfo {
    pub id: String,
    pub title: String,
    /// The paper's counterpart.
    pub paper: String,
    pub caption: String,
    pub available: bool,
    /// Why it was not drawn.
    pub reason: Option<String>,
    /// Files below the report folder.
    pub svg: Option<String>,
    pub png: Option<String>,
}

/// One run's figures of merit, as in its `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerRow {
    pub controller: String,
    /// Its parameters after defaults and design (those asked for, if it did not run).
    pub parameters: BTreeMap<String, f64>,
    pub available: bool,
    /// Why it did not run.
    pub reason: Option<String>,
    pub total_cost: Option<f64>,
    /// Pump energy (kWh).
    pub energy_kwh: Option<f64>,
    /// Mean and standard deviation of |Q_demand − Q_actual| (m³/h).
    pub flow_deviation_mean: Option<f64>,
    pub flow_deviation_std: Option<f64>,
    pub messages: Option<u64>,
    /// Controller computation time per control step: median and 99th percentile (ms).
    pub compute_ms_median: Option<f64>,
    pub compute_ms_p99: Option<f64>,
    /// Total cost over MPC's and over the optimum's on the same profile.
    pub cost_relative_to_mpc: Option<f64>,
    pub cost_relative_to_optimal: Option<f64>,
    /// Its folder (`summary.json`, `timeseries.csv`, figures) below the report.
    pub run: String,
}

/// The figures of merit of a table row: its field in `results.json` and the column's heading.
pub const MERITS: [(&str, &str); 9] = [
    ("total_cost", "total cost"),
    ("cost_relative_to_mpc", "÷ MPC"),
    ("cost_relative_to_optimal", "÷ optimum"),
    ("energy_kwh", "energy (kWh)"),
    ("flow_deviation_mean", "flow deviation mean (m³/h)"),
    ("flow_deviation_std", "flow deviation std (m³/h)"),
    ("messages", "messages"),
    ("compute_ms_median", "compute per step, median (ms)"),
    ("compute_ms_p99", "compute per step, p99 (ms)"),
];

impl ControllerRow {
    /// The values of [`MERITS`], in its order (messages as a number).
    pub fn merits(&self) -> [Option<f64>; 9] {
        [
            self.total_cost,
            self.cost_relative_to_mpc,
            self.cost_relative_to_optimal,
            self.energy_kwh,
            self.flow_deviation_mean,
            self.flow_deviation_std,
            self.messages.map(|m| m as f64),
            self.compute_ms_median,
            self.compute_ms_p99,
        ]
    }

    /// Whether the row did not run because its controller does not apply to the plant.
    pub fn not_applicable(&self) -> bool {
        self.reason.as_deref().is_some_and(|r| r.starts_with(NOT_APPLICABLE))
    }

    /// Why the row did not run, in the report's words: `not applicable: …` or `not available: …`.
    pub fn skip_text(&self) -> String {
        let why = self.reason.as_deref().unwrap_or("");
        if self.not_applicable() { why.to_string() } else { format!("not available: {why}") }
    }

    /// A run of `controller` with `parameters` in folder `run` that did not happen (`reason`):
    /// no numbers.
    pub fn not_run(controller: &str, parameters: BTreeMap<String, f64>, run: &str, reason: Option<String>) -> Self {
        ControllerRow {
            controller: controller.to_string(),
            parameters,
            available: false,
            reason,
            total_cost: None,
            energy_kwh: None,
            flow_deviation_mean: None,
            flow_deviation_std: None,
            messages: None,
            compute_ms_median: None,
            compute_ms_p99: None,
            cost_relative_to_mpc: None,
            cost_relative_to_optimal: None,
            run: run.to_string(),
        }
    }
}

/// What the normalised costs are divided by.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Normalisation {
    /// `mpc`, `optimal`, or none if neither ran.
    pub reference: Option<String>,
    /// Its undisrupted total cost on the day profile.
    pub reference_cost: Option<f64>,
}

/// The 30-s start-up of one controller: its figures of merit and how fast it answered.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartupRow {
    #[serde(flatten)]
    pub row: ControllerRow,
    /// Per valve with a demand: when its demand starts (s) and how long after that its flow
    /// comes within [`SETTLE_TOLERANCE`] of the demand to stay there to the end of the run
    /// ([`settling_time`]; `null` if it never does).
    pub valves: BTreeMap<String, ValveResponse>,
    /// Per pump: from when its subsystem demands (s) and the share of the samples before that in
    /// which it runs (speed ≥ n_min).
    pub pumps: BTreeMap<String, PumpIdle>,
    /// What the behaviour figure draws (not in `results.json`: each run's `timeseries.csv` has
    /// it); `None` if the run did not happen.
    #[serde(skip)]
    pub series: Option<StartupSeries>,
}

/// The time series of a start-up run that its behaviour figure draws, per agent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StartupSeries {
    /// The agents' ids, pumps first, then valves.
    pub agents: Vec<String>,
    /// Sample times (s).
    pub time: Vec<f64>,
    /// Local cost (–), `[agent][sample]`.
    pub cost: Vec<Vec<f64>>,
    /// Command sent to the actuator: speed n or opening v (–), `[agent][sample]`.
    pub command: Vec<Vec<f64>>,
}

impl StartupRow {
    /// Each demanding valve's settling time, `valve1 2.5` (s) or `valve1 never`.
    pub fn settling_texts(&self) -> Vec<String> {
        self.valves
            .iter()
            .map(|(v, t)| format!("{v} {}", t.settle_s.map_or("never".to_string(), |x| format!("{x:.1}"))))
            .collect()
    }

    /// Each pump's running before its subsystem demands, in words.
    pub fn pump_texts(&self) -> Vec<String> {
        self.pumps
            .iter()
            .map(|(p, i)| {
                let from = i.needed_from_s.map_or("never".to_string(), |t| format!("{t:.1} s"));
                format!(
                    "{p}: needed from {from}, running in {:.0} % of the samples before",
                    100.0 * i.running_share_before
                )
            })
            .collect()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ValveResponse {
    pub demand_from_s: f64,
    pub settle_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PumpIdle {
    /// The earliest demand start of the valves it serves (s); `null` if none demands.
    pub needed_from_s: Option<f64>,
    /// Share of the samples before `needed_from_s` with the pump running (actual speed ≥ n_min;
    /// a stopped drive coasts down below it).
    pub running_share_before: f64,
}

/// One point of a round sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepPoint {
    pub rounds: u32,
    #[serde(flatten)]
    pub row: ControllerRow,
}

/// The disruption sweep (paper Fig. 10).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Disruption {
    /// Partitioned from t_fail on into these groups of agents (the lower and upper subsystem).
    pub groups: Vec<Vec<String>>,
    /// Per controller, in the paper's order.
    pub controllers: BTreeMap<String, DisruptionSeries>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DisruptionSeries {
    pub undisrupted: ControllerRow,
    pub points: Vec<DisruptionPoint>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DisruptionPoint {
    pub t_fail_min: f64,
    #[serde(flatten)]
    pub row: ControllerRow,
    /// Total cost over the normalisation's reference (undisrupted MPC, else the optimum).
    pub relative_to_reference: Option<f64>,
    /// Total cost over the same controller's undisrupted run.
    pub relative_to_undisrupted: Option<f64>,
}

/// A controller's runs of the fault sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultSeries {
    /// Its day run.
    pub undisturbed: ControllerRow,
    /// The undisturbed run's unmet demand (m³).
    pub undisturbed_unmet_demand_m3: Option<f64>,
    pub points: Vec<FaultPoint>,
}

/// One run of the fault sweep: a fault of type `fault` striking `target` from `onset_min` on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultPoint {
    pub fault: String,
    /// What it strikes ([`crate::sweep::sweep_fault`]: the last pump, valve or junction).
    pub target: String,
    pub onset_min: f64,
    #[serde(flatten)]
    pub row: ControllerRow,
    /// Water the consumers asked for and did not get (m³), and how much more than undisturbed.
    pub unmet_demand_m3: Option<f64>,
    pub extra_unmet_m3: Option<f64>,
    /// From the onset until every consumer is served to the end (s); `null` where it does not
    /// recover, or did not run.
    pub recovery_s: Option<f64>,
    /// Total cost over the same controller's undisturbed run.
    pub relative_to_undisturbed: Option<f64>,
}

impl FaultPoint {
    /// The unmet demand added and the recovery time, in words: ` (+0.110 m³, 95 s)`.
    pub fn note(&self) -> String {
        let unmet = self.extra_unmet_m3.map_or("n/a".into(), |v| format!("{v:+.3}"));
        let recovery = self.recovery_s.map_or("—".into(), |v| format!("{v:.0}"));
        format!(" ({unmet} m³, {recovery} s)")
    }
}

/// A scenario as the study ran it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioInfo {
    pub name: String,
    pub description: String,
    pub file: String,
    pub profile: String,
    /// Simulated time as run (s).
    pub duration_s: f64,
    pub dt_s: f64,
    pub control_period_s: f64,
    pub seed: u64,
    pub weight_pump: f64,
    pub weight_valve: f64,
}

/// The plant's parameters, from its network file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plant {
    pub name: String,
    pub file: String,
    /// Whether it is the paper's booster station (by [`Network::fingerprint`]): the claims about
    /// its pumps are tested on it alone.
    pub booster_station: bool,
    pub pumps: Vec<PumpInfo>,
    pub valves: Vec<ValveInfo>,
    pub pipes: Vec<PipeInfo>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PumpInfo {
    pub id: String,
    /// Δp = α1 Q² + α2 Q n + α3 n² (bar, Q in m³/h).
    pub alpha: [f64; 3],
    /// P = β1 Q³ + β2 Q² n + β3 Q n² + β4 n³ + β5 (W).
    pub beta: [f64; 5],
    pub speed_min: f64,
    pub speed_max: f64,
    pub power_min_w: f64,
    pub power_max_w: f64,
    /// Height of its inlet (m).
    pub elevation_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ValveInfo {
    pub id: String,
    /// Kvs (m³/h at 1 bar).
    pub kvs: f64,
    pub elevation_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PipeInfo {
    pub id: String,
    pub from: String,
    pub to: String,
    /// l in h_L = l |Q|^m (bar/(m³/h)^m).
    pub resistance: f64,
    pub exponent: f64,
    pub check_valve: bool,
}

/// One run of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunInfo {
    pub folder: String,
    pub profile: Profile,
    pub controller: String,
    pub parameters: BTreeMap<String, f64>,
    pub t_fail_min: Option<f64>,
    /// The technical fault of a run of the fault sweep.
    pub fault: Option<FaultRun>,
    pub seed: u64,
    pub available: bool,
    /// Why it did not run: its controller is not available, or not applicable to the plant.
    pub reason: Option<String>,
    /// Wall-clock time of the run (s); `null` if it did not run.
    pub wall_s: Option<f64>,
}

impl Results {
    /// Each fault of the study with what it strikes, `(fault, target)`, as its first run found
    /// it (a fault that struck nothing is left out).
    pub fn fault_targets(&self) -> Vec<(&str, &str)> {
        self.study
            .faults
            .iter()
            .filter_map(|f| {
                let p = self.faults.values().flat_map(|s| &s.points).find(|p| p.fault == *f)?;
                Some((f.as_str(), p.target.as_str()))
            })
            .collect()
    }

    /// The numbers of `outcomes`, one per run of `plan`, made by `command`. Claims and figures
    /// are the views' to fill in.
    pub fn gather(study: &Study, plan: &Plan, scenarios: &Scenarios, outcomes: &[Outcome], command: String) -> Self {
        let rows: Vec<ControllerRow> = (0..plan.runs.len()).map(|k| row(plan, outcomes, k)).collect();
        let day_cost = |name: &str| {
            plan.day.iter().find(|(l, _)| l == name).and_then(|(_, k)| rows[*k].total_cost).filter(|c| *c > 0.0)
        };
        let (mpc, optimal) = (day_cost(MPC), day_cost(OPTIMAL));
        let normalisation = match (mpc, optimal) {
            (Some(c), _) => Normalisation { reference: Some(MPC.into()), reference_cost: Some(c) },
            (None, Some(c)) => Normalisation { reference: Some(OPTIMAL.into()), reference_cost: Some(c) },
            (None, None) => Normalisation { reference: None, reference_cost: None },
        };
        let ratio = |c: Option<f64>, by: Option<f64>| Some(c? / by?);
        let normalised = |mut row: ControllerRow| {
            row.cost_relative_to_mpc = ratio(row.total_cost, mpc);
            row.cost_relative_to_optimal = ratio(row.total_cost, optimal);
            row
        };
        let controllers = plan.day.iter().map(|(label, k)| (label.clone(), normalised(rows[*k].clone()))).collect();
        let startup = plan
            .startup
            .iter()
            .map(|(name, k)| {
                let row = rows[*k].clone();
                let startup_row = match &outcomes[*k] {
                    Outcome::Ran { trace: Some(t), .. } => {
                        let (valves, pumps) = response(&scenarios.startup.network, &t.0, &t.1);
                        StartupRow { row, valves, pumps, series: Some(startup_series(&t.0, &t.1)) }
                    }
                    _ => StartupRow { row, valves: BTreeMap::new(), pumps: BTreeMap::new(), series: None },
                };
                (name.clone(), startup_row)
            })
            .collect();
        let sweep = |points: &[(u32, usize)]| -> Vec<SweepPoint> {
            points.iter().map(|&(rounds, k)| SweepPoint { rounds, row: normalised(rows[k].clone()) }).collect()
        };
        let disruption = Disruption {
            groups: partition_groups(&scenarios.day),
            controllers: plan
                .disruption
                .iter()
                .map(|(name, undisrupted, failures)| {
                    let base = normalised(rows[*undisrupted].clone());
                    let points = failures
                        .iter()
                        .map(|&(t_fail_min, k)| {
                            let row = rows[k].clone();
                            DisruptionPoint {
                                t_fail_min,
                                relative_to_reference: ratio(row.total_cost, normalisation.reference_cost),
                                relative_to_undisrupted: ratio(row.total_cost, base.total_cost),
                                row,
                            }
                        })
                        .collect();
                    (name.clone(), DisruptionSeries { undisrupted: base, points })
                })
                .collect(),
        };
        let unmet = |k: usize| match &outcomes[k] {
            Outcome::Ran { summary, .. } => Some(summary.unmet_demand_m3),
            _ => None,
        };
        let faults = plan
            .faults
            .iter()
            .map(|(name, undisturbed, faulted)| {
                let base = normalised(rows[*undisturbed].clone());
                let base_unmet = unmet(*undisturbed);
                let points = faulted
                    .iter()
                    .map(|(run, k)| FaultPoint {
                        fault: run.fault.clone(),
                        target: crate::sweep::faulted(&scenarios.day, Some((&run.fault, run.onset_min)))
                            .ok()
                            .and_then(|s| s.faults.first().map(|f| f.target()))
                            .unwrap_or_default(),
                        onset_min: run.onset_min,
                        row: rows[*k].clone(),
                        unmet_demand_m3: unmet(*k),
                        extra_unmet_m3: unmet(*k).zip(base_unmet).map(|(q, q0)| q - q0),
                        recovery_s: match &outcomes[*k] {
                            Outcome::Ran { recovery_s, .. } => *recovery_s,
                            _ => None,
                        },
                        relative_to_undisturbed: ratio(rows[*k].total_cost, base.total_cost),
                    })
                    .collect();
                (name.clone(), FaultSeries { undisturbed: base, undisturbed_unmet_demand_m3: base_unmet, points })
            })
            .collect();
        let runs = plan
            .runs
            .iter()
            .zip(outcomes)
            .map(|((spec, folder), o)| RunInfo {
                folder: folder.clone(),
                profile: spec.profile,
                controller: spec.controller.clone(),
                parameters: match o {
                    Outcome::Ran { summary, .. } => summary.parameters.clone(),
                    _ => spec.parameters.iter().cloned().collect(),
                },
                t_fail_min: spec.t_fail_min,
                fault: spec.fault.clone(),
                seed: match spec.profile {
                    Profile::Day => scenarios.day.seed,
                    Profile::Startup => scenarios.startup.seed,
                },
                available: matches!(o, Outcome::Ran { .. }),
                reason: o.reason(),
                wall_s: match o {
                    Outcome::Ran { summary, .. } => Some(summary.timing.wall_s),
                    _ => None,
                },
            })
            .collect();
        Results {
            software_version: format!("fluidmas {}", env!("CARGO_PKG_VERSION")),
            command,
            study: study.clone(),
            scenarios: vec![scenario_info(&scenarios.day_as_run(study)), scenario_info(&scenarios.startup)],
            plant: plant(&scenarios.day),
            controller_order: plan.day.iter().map(|(l, _)| l.clone()).collect(),
            controllers,
            normalisation,
            startup,
            dmpc_rounds: sweep(&plan.dmpc_rounds),
            bidding_rounds: sweep(&plan.bidding_rounds),
            disruption,
            faults,
            claims: Vec::new(),
            figures: Vec::new(),
            runs,
            scale: None,
        }
    }
}

/// How a number of the study is shown in the report and in `results.md`: its field decides the
/// digits.
pub fn shown(field: &str, v: f64) -> String {
    match field {
        "energy_kwh" => format!("{v:.5}"),
        "messages" => format!("{v:.0}"),
        "flow_deviation_mean" | "flow_deviation_std" => format!("{v:.4}"),
        // three significant digits: a conventional step takes about 0.0001 ms, the optimum's 10 ms
        "compute_ms_median" | "compute_ms_p99" => {
            let digits = if v > 0.0 { (2 - v.log10().floor() as i32).clamp(0, 8) as usize } else { 0 };
            format!("{v:.digits$}")
        }
        f if f.starts_with("relative") || f.starts_with("cost_relative") => format!("{v:.3}"),
        _ => format!("{v:.2}"),
    }
}

/// The row of run `k`: its summary's numbers, or why it did not run.
fn row(plan: &Plan, outcomes: &[Outcome], k: usize) -> ControllerRow {
    let (spec, folder) = &plan.runs[k];
    let empty = ControllerRow::not_run(&spec.controller, spec.parameters.iter().cloned().collect(), folder, None);
    let outcome = &outcomes[k];
    match outcome {
        Outcome::Unavailable(_) | Outcome::NotApplicable(_) => ControllerRow { reason: outcome.reason(), ..empty },
        Outcome::Ran { summary: s, .. } => ControllerRow {
            parameters: s.parameters.clone(),
            available: true,
            total_cost: Some(s.total_cost),
            energy_kwh: Some(s.energy_kwh),
            flow_deviation_mean: Some(s.flow_deviation_mean),
            flow_deviation_std: Some(s.flow_deviation_std),
            messages: Some(s.messages),
            compute_ms_median: Some(s.timing.compute_ms_median),
            compute_ms_p99: Some(s.timing.compute_ms_p99),
            ..empty
        },
    }
}

/// How a start-up run answered: each demanding valve's settling time, each pump's running
/// before its subsystem needs it.
fn response(
    network: &Network,
    agents: &Agents,
    rec: &Record,
) -> (BTreeMap<String, ValveResponse>, BTreeMap<String, PumpIdle>) {
    let start = |i: usize| rec.demand[i].iter().position(|&d| d > 0.0).map(|k| rec.time[k]);
    let mut valves = BTreeMap::new();
    for i in agents.valves() {
        let Some(from) = start(i) else { continue };
        let settle_s = settling_time(&rec.time, &rec.demand[i], &rec.flow[i], from);
        valves.insert(agents.list[i].id.clone(), ValveResponse { demand_from_s: from, settle_s });
    }
    let mut pumps = BTreeMap::new();
    for group in agents.subsystems(network) {
        let needed = group
            .iter()
            .filter(|&&i| agents.list[i].kind == AgentKind::Valve)
            .filter_map(|&i| start(i))
            .min_by(f64::total_cmp);
        for &p in group.iter().filter(|&&i| agents.list[i].kind == AgentKind::Pump) {
            let before: Vec<f64> = rec
                .time
                .iter()
                .zip(&rec.setting[p])
                .filter(|(t, _)| needed.is_none_or(|n| **t < n))
                .map(|(_, &n)| n)
                .collect();
            let n_min = match &network.links[agents.list[p].link].kind {
                LinkKind::Pump(pump) => pump.speed_min,
                _ => 0.0,
            };
            let running = before.iter().filter(|&&n| n >= n_min).count();
            let share = if before.is_empty() { 0.0 } else { running as f64 / before.len() as f64 };
            pumps.insert(agents.list[p].id.clone(), PumpIdle { needed_from_s: needed, running_share_before: share });
        }
    }
    (valves, pumps)
}

/// How long after `from` (s) the flow comes within [`SETTLE_TOLERANCE`] of the demand to stay
/// there to the end of the record: the time of the last entry into the band |Q − Q_demand| ≤
/// 0.1 Q_demand (m³/h) that is never left, minus `from` (s). `None` if the last sample is outside
/// the band, or no sample is at or after `from`. A sample with no demand is outside the band.
pub fn settling_time(time: &[f64], demand: &[f64], flow: &[f64], from: f64) -> Option<f64> {
    let within = |k: usize| demand[k] > 0.0 && (flow[k] - demand[k]).abs() <= SETTLE_TOLERANCE * demand[k];
    let after: Vec<usize> = (0..time.len()).filter(|&k| time[k] >= from).collect();
    let last_out = after.iter().rposition(|&k| !within(k));
    let entry = match last_out {
        None => after.first()?,
        Some(j) => after.get(j + 1)?,
    };
    Some(time[*entry] - from)
}

/// The time series of a start-up run that its behaviour figure draws.
fn startup_series(agents: &Agents, rec: &Record) -> StartupSeries {
    StartupSeries {
        agents: agents.list.iter().map(|a| a.id.clone()).collect(),
        time: rec.time.clone(),
        cost: rec.cost.clone(),
        command: rec.command.clone(),
    }
}

/// The groups the disruption sweep partitions into: the scenario's own, else the subsystems.
fn partition_groups(day: &Scenario) -> Vec<Vec<String>> {
    let probe = crate::sweep::disrupted(day, Some(0.0));
    let agents = Agents::from_network(&day.network, &day.weights);
    probe
        .bus_disruptions(&agents)
        .into_iter()
        .find_map(|d| match d.kind {
            agents::DisruptionKind::Partition { groups } => Some(groups),
            _ => None,
        })
        .unwrap_or_default()
}

fn scenario_info(s: &Scenario) -> ScenarioInfo {
    ScenarioInfo {
        name: s.name.clone(),
        description: s.description.clone(),
        file: s.path.display().to_string(),
        profile: s.profile_path.display().to_string(),
        duration_s: s.duration,
        dt_s: s.dt,
        control_period_s: s.control_period,
        seed: s.seed,
        weight_pump: s.weights.pump,
        weight_valve: s.weights.valve,
    }
}

fn plant(s: &Scenario) -> Plant {
    let net = &s.network;
    let (mut pumps, mut valves, mut pipes) = (Vec::new(), Vec::new(), Vec::new());
    for l in &net.links {
        let elevation_m = net.nodes[l.from].elevation;
        match &l.kind {
            LinkKind::Pump(p) => pumps.push(PumpInfo {
                id: l.id.clone(),
                alpha: p.alpha,
                beta: p.beta,
                speed_min: p.speed_min,
                speed_max: p.speed_max,
                power_min_w: p.power_min,
                power_max_w: p.power_max,
                elevation_m,
            }),
            LinkKind::Valve(v) => valves.push(ValveInfo { id: l.id.clone(), kvs: v.kvs, elevation_m }),
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => pipes.push(PipeInfo {
                id: l.id.clone(),
                from: net.nodes[l.from].id.clone(),
                to: net.nodes[l.to].id.clone(),
                resistance: p.resistance,
                exponent: p.exponent,
                check_valve: matches!(l.kind, LinkKind::CheckValve(_)),
            }),
        }
    }
    Plant {
        name: net.name.clone(),
        file: s.network_path.display().to_string(),
        booster_station: net.fingerprint() == hydraulics::booster_station().fingerprint(),
        pumps,
        valves,
        pipes,
    }
}

/// `c` as a run that did not happen: the same controller, parameters and folder, no numbers.
#[cfg(test)]
pub(crate) fn not_run(c: &ControllerRow) -> ControllerRow {
    ControllerRow::not_run(&c.controller, c.parameters.clone(), &c.run, Some("not run in this made-up study".into()))
}

/// A made-up study in which every claim of [`crate::claims`] holds: a day table of every
/// controller (costs normalised to MPC's 50), the start-up, both round sweeps and the disruption
/// sweep at 1, 5 and 10 min. The claims' tests change one number of it at a time.
#[cfg(test)]
pub(crate) fn synthetic() -> Results {
    use crate::study::{CONVENTIONAL, DMPC, MARKET, NEW_APPROACHES, STARTUP, UNCONTROLLED, conventional_label};

    const MPC_COST: f64 = 50.0;
    const OPTIMAL_COST: f64 = 48.0;
    let row = |controller: &str, run: &str, cost: f64, energy: f64, deviation: f64| ControllerRow {
        controller: controller.into(),
        parameters: BTreeMap::new(),
        available: true,
        reason: None,
        total_cost: Some(cost),
        energy_kwh: Some(energy),
        flow_deviation_mean: Some(deviation),
        flow_deviation_std: Some(deviation / 2.0),
        messages: Some(100),
        compute_ms_median: Some(0.5),
        compute_ms_p99: Some(1.0),
        cost_relative_to_mpc: Some(cost / MPC_COST),
        cost_relative_to_optimal: Some(cost / OPTIMAL_COST),
        run: format!("runs/{run}"),
    };
    let safety_factors = vec![1.0, 1.2, 1.5];
    // (label, controller, total cost, energy (kWh), mean flow deviation (m³/h))
    let mut day: Vec<(String, &str, f64, f64, f64)> = vec![(UNCONTROLLED.into(), UNCONTROLLED, 900.0, 0.090, 0.010)];
    for &s in &safety_factors {
        let (cp, pp) = (CONVENTIONAL[0], CONVENTIONAL[1]);
        day.push((
            conventional_label(cp, s),
            cp,
            120.0 + 100.0 * (s - 1.0),
            0.030 + 0.01 * (s - 1.0),
            0.030 - 0.005 * (s - 1.0),
        ));
        day.push((
            conventional_label(pp, s),
            pp,
            80.0 + 50.0 * (s - 1.0),
            0.025 + 0.01 * (s - 1.0),
            0.032 - 0.005 * (s - 1.0),
        ));
    }
    // MPC cheapest, DMPC 4 % above it, central MADRL dearest with the least energy and the most
    // deviation, the market the most energy and the least deviation, partial MADRL dominated by MPC.
    let new: [(f64, f64, f64); 5] = [
        (MPC_COST, 0.015, 0.020),
        (52.0, 0.016, 0.018),
        (70.0, 0.010, 0.050),
        (65.0, 0.017, 0.025),
        (60.0, 0.020, 0.010),
    ];
    for (name, (c, e, d)) in NEW_APPROACHES.iter().zip(new) {
        day.push((name.to_string(), name, c, e, d));
    }
    day.push((OPTIMAL.into(), OPTIMAL, OPTIMAL_COST, 0.014, 0.021));
    let controllers: BTreeMap<String, ControllerRow> =
        day.iter().map(|(l, c, cost, e, d)| (l.clone(), row(c, &format!("day/{l}"), *cost, *e, *d))).collect();
    let valve = |from: f64, settle: f64| ValveResponse { demand_from_s: from, settle_s: Some(settle) };
    let startup = STARTUP
        .iter()
        .map(|name| {
            let s = StartupRow {
                row: row(name, &format!("startup/{name}"), 1.5, 0.0004, 0.05),
                valves: [("valve1", valve(1.0, 1.5)), ("valve3", valve(11.0, 2.0)), ("valve5", valve(21.0, 2.5))]
                    .into_iter()
                    .map(|(v, t)| (v.to_string(), t))
                    .collect(),
                pumps: [
                    ("pump1", PumpIdle { needed_from_s: Some(1.0), running_share_before: 0.0 }),
                    ("pump2", PumpIdle { needed_from_s: Some(21.0), running_share_before: 0.8 }),
                ]
                .into_iter()
                .map(|(p, i)| (p.to_string(), i))
                .collect(),
                series: None,
            };
            (name.to_string(), s)
        })
        .collect();
    let sweep = |name: &str, points: &[(u32, f64)]| -> Vec<SweepPoint> {
        points
            .iter()
            .map(|&(rounds, c)| SweepPoint {
                rounds,
                row: row(name, &format!("{name}/rounds_{rounds}"), c, 0.016, 0.02),
            })
            .collect()
    };
    let t_fail_min = vec![1.0, 5.0, 10.0];
    // the disrupted total costs at 1, 5 and 10 min, falling with t_fail
    let disrupted: [[f64; 3]; 5] =
        [[80.0, 70.0, 60.0], [70.0, 62.0, 56.0], [90.0, 85.0, 80.0], [75.0, 70.0, 68.0], [100.0, 95.0, 90.0]];
    let disruption = Disruption {
        groups: vec![vec!["pump1".into(), "valve1".into()], vec!["pump2".into(), "valve5".into()]],
        controllers: NEW_APPROACHES
            .iter()
            .zip(disrupted)
            .map(|(name, costs)| {
                let undisrupted = controllers[*name].clone();
                let base = undisrupted.total_cost.unwrap_or(f64::NAN);
                let points = t_fail_min
                    .iter()
                    .zip(costs)
                    .map(|(&t, c)| DisruptionPoint {
                        t_fail_min: t,
                        row: row(name, &format!("disruption/{name}/t_fail_{t}min"), c, 0.02, 0.03),
                        relative_to_reference: Some(c / MPC_COST),
                        relative_to_undisrupted: Some(c / base),
                    })
                    .collect();
                (name.to_string(), DisruptionSeries { undisrupted, points })
            })
            .collect(),
    };
    // a pump trip at 10 min: the optimising controllers lose less than the conventional ones
    let tripped = [
        (UNCONTROLLED, 950.0),
        (CONVENTIONAL[0], 300.0),
        (CONVENTIONAL[1], 400.0),
        (OPTIMAL, 96.0),
        (NEW_APPROACHES[0], 90.0),
        (NEW_APPROACHES[1], 98.0),
    ];
    let faults = tripped
        .iter()
        .map(|&(name, cost)| {
            let label = if CONVENTIONAL.contains(&name) { conventional_label(name, 1.0) } else { name.to_string() };
            let undisturbed = controllers[&label].clone();
            let base = undisturbed.total_cost.unwrap_or(f64::NAN);
            let point = FaultPoint {
                fault: "pump_trip".into(),
                target: "pump2".into(),
                onset_min: 10.0,
                row: row(name, &format!("faults/{name}/pump_trip_10min"), cost, 0.02, 0.03),
                unmet_demand_m3: Some(0.1),
                extra_unmet_m3: Some(0.1),
                recovery_s: Some(60.0),
                relative_to_undisturbed: Some(cost / base),
            };
            let series = FaultSeries { undisturbed, undisturbed_unmet_demand_m3: Some(0.0), points: vec![point] };
            (name.to_string(), series)
        })
        .collect();
    let runs = controllers
        .values()
        .map(|c| RunInfo {
            folder: c.run.clone(),
            profile: Profile::Day,
            controller: c.controller.clone(),
            parameters: BTreeMap::new(),
            t_fail_min: None,
            fault: None,
            seed: 1,
            available: true,
            reason: None,
            wall_s: Some(1.0),
        })
        .collect();
    Results {
        software_version: "fluidmas 0.0.0".into(),
        command: "fluidmas reproduce --data data --out out/made-up".into(),
        study: Study {
            quick: false,
            day_duration_s: 1800.0,
            safety_factors: safety_factors.clone(),
            dmpc_rounds: vec![0, 4, 9],
            bidding_rounds: vec![1, 3, 5],
            t_fail_min,
            faults: vec!["pump_trip".into()],
            fault_onsets_min: vec![10.0],
        },
        scenarios: Vec::new(),
        plant: Plant {
            name: "made-up".into(),
            file: String::new(),
            booster_station: true,
            pumps: Vec::new(),
            valves: Vec::new(),
            pipes: Vec::new(),
        },
        controller_order: day.iter().map(|d| d.0.clone()).collect(),
        controllers,
        normalisation: Normalisation { reference: Some(MPC.into()), reference_cost: Some(MPC_COST) },
        startup,
        dmpc_rounds: sweep(DMPC.0, &[(0, 90.0), (4, 51.0), (9, 53.0)]),
        bidding_rounds: sweep(MARKET.0, &[(1, 60.0), (3, 60.2), (5, 60.1)]),
        disruption,
        faults,
        claims: Vec::new(),
        figures: Vec::new(),
        runs,
        scale: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Demand 1 m³/h from t = 1 s; the flow enters the 10 % band at 2 s, leaves it at 3 s and
    /// re-enters at 4 s for good.
    const TIME: [f64; 7] = [0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    const DEMAND: [f64; 7] = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
    const FLOW: [f64; 7] = [0.0, 0.2, 0.95, 0.8, 1.05, 0.92, 1.0];

    #[test]
    fn the_settling_time_is_the_last_entry_into_the_band() {
        assert_eq!(settling_time(&TIME, &DEMAND, &FLOW, 1.0), Some(3.0));
    }

    #[test]
    fn a_flow_that_leaves_the_band_at_the_end_never_settles() {
        let mut flow = FLOW;
        flow[6] = 1.2;
        assert_eq!(settling_time(&TIME, &DEMAND, &flow, 1.0), None);
    }

    #[test]
    fn a_flow_within_the_band_from_the_start_settles_at_once() {
        assert_eq!(settling_time(&TIME, &DEMAND, &[1.0; 7], 1.0), Some(0.0));
        assert_eq!(settling_time(&TIME, &DEMAND, &FLOW, 7.0), None, "no sample after the start");
    }

    #[test]
    fn a_start_up_record_gives_each_demanding_valve_its_settling_time() {
        let network = hydraulics::booster_station();
        let agents = Agents::from_network(&network, &agents::CostWeights::default());
        let n = agents.len();
        let v = agents.valves().next().unwrap();
        let mut rec = Record { time: TIME.to_vec(), ..Record::default() };
        for field in [&mut rec.demand, &mut rec.flow, &mut rec.setting] {
            *field = vec![vec![0.0; TIME.len()]; n];
        }
        rec.demand[v] = DEMAND.to_vec();
        rec.flow[v] = FLOW.to_vec();
        let (valves, pumps) = response(&network, &agents, &rec);
        let id = &agents.list[v].id;
        assert_eq!(valves.len(), 1, "only {id} demands: {valves:?}");
        assert_eq!(valves[id], ValveResponse { demand_from_s: 1.0, settle_s: Some(3.0) });
        // the pumps stand still throughout: none runs before it is needed
        assert!(pumps.values().all(|p| p.running_share_before == 0.0), "{pumps:?}");
    }

    #[test]
    fn messages_are_shown_as_whole_numbers() {
        assert_eq!(shown("messages", 1234.0), "1234");
        assert_eq!(shown("energy_kwh", 0.0183216), "0.01832");
        assert_eq!(shown("cost_relative_to_mpc", 1.04321), "1.043");
    }
}
