//! The numbers of the study (`results.json`), gathered from the runs of a [`Reproduction`]:
//! every controller on the day profile, the 30-s start-up with its response times, the round
//! sweeps and the disruption sweep, with the plant, the scenarios and every run's folder, seed
//! and parameters. The report shows these numbers and no others.
//!
//! A run whose controller is not available has `available: false`, its `reason`, and `null` for
//! every number.

use std::collections::BTreeMap;

use agents::{AgentKind, Agents};
use hydraulics::{LinkKind, Network};
use serde::Serialize;

use crate::claims::Claim;
use crate::figures::FigureInfo;
use crate::reproduce::{OPTIMAL, Outcome, Plan, Profile, Reproduction, Study};
use crate::runner::Record;
use crate::scenario::Scenario;

/// The controller every cost is normalised to when it is available (the paper's choice).
pub const MPC: &str = "mpc";

/// A valve has met its demand once its flow is within this share of it (10 %).
pub const SETTLE_TOLERANCE: f64 = 0.1;

/// Everything the report shows.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    pub software_version: String,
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
    pub claims: Vec<Claim>,
    pub figures: Vec<FigureInfo>,
    pub runs: Vec<RunInfo>,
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
    /// Per valve with a demand: when its demand starts (s) and how long it then takes to come
    /// within [`SETTLE_TOLERANCE`] of it (s; `null` if it never does).
    pub valves: BTreeMap<String, ValveResponse>,
    /// Per pump: from when its subsystem demands (s) and the share of the samples before that in
    /// which it runs (speed ≥ n_min).
    pub pumps: BTreeMap<String, PumpIdle>,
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
    pub seed: u64,
    pub available: bool,
    /// Wall-clock time of the run (s); `null` if it did not run.
    pub wall_s: Option<f64>,
}

impl Results {
    /// The numbers of `outcomes`, one per run of `r.plan`. Claims and figures come later.
    pub fn gather(r: &Reproduction, outcomes: &[Outcome]) -> Self {
        let plan = &r.plan;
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
                let (valves, pumps) = match &outcomes[*k] {
                    Outcome::Ran { trace: Some(t), .. } => response(&r.scenarios.startup.network, &t.0, &t.1),
                    _ => Default::default(),
                };
                (name.clone(), StartupRow { row: rows[*k].clone(), valves, pumps })
            })
            .collect();
        let sweep = |points: &[(u32, usize)]| -> Vec<SweepPoint> {
            points.iter().map(|&(rounds, k)| SweepPoint { rounds, row: normalised(rows[k].clone()) }).collect()
        };
        let disruption = Disruption {
            groups: partition_groups(&r.scenarios.day),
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
                    Outcome::Unavailable(_) => spec.parameters.iter().cloned().collect(),
                },
                t_fail_min: spec.t_fail_min,
                seed: match spec.profile {
                    Profile::Day => r.scenarios.day.seed,
                    Profile::Startup => r.scenarios.startup.seed,
                },
                available: matches!(o, Outcome::Ran { .. }),
                wall_s: match o {
                    Outcome::Ran { summary, .. } => Some(summary.timing.wall_s),
                    Outcome::Unavailable(_) => None,
                },
            })
            .collect();
        let mut day = r.scenarios.day.clone();
        day.duration = r.study.day_duration_s.min(day.duration);
        Results {
            software_version: format!("fluidmas {}", env!("CARGO_PKG_VERSION")),
            study: r.study.clone(),
            scenarios: vec![scenario_info(&day), scenario_info(&r.scenarios.startup)],
            plant: plant(&r.scenarios.day),
            controller_order: plan.day.iter().map(|(l, _)| l.clone()).collect(),
            controllers,
            normalisation,
            startup,
            dmpc_rounds: sweep(&plan.dmpc_rounds),
            bidding_rounds: sweep(&plan.bidding_rounds),
            disruption,
            claims: Vec::new(),
            figures: Vec::new(),
            runs,
        }
    }
}

/// The row of run `k`: its summary's numbers, or why it did not run.
fn row(plan: &Plan, outcomes: &[Outcome], k: usize) -> ControllerRow {
    let (spec, folder) = &plan.runs[k];
    let empty = ControllerRow {
        controller: spec.controller.clone(),
        parameters: spec.parameters.iter().cloned().collect(),
        available: false,
        reason: None,
        total_cost: None,
        energy_kwh: None,
        flow_deviation_mean: None,
        flow_deviation_std: None,
        messages: None,
        compute_ms_median: None,
        compute_ms_p99: None,
        cost_relative_to_mpc: None,
        cost_relative_to_optimal: None,
        run: folder.clone(),
    };
    match &outcomes[k] {
        Outcome::Unavailable(why) => ControllerRow { reason: Some(why.clone()), ..empty },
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
        let settle = rec.time.iter().enumerate().find(|&(k, &t)| {
            let d = rec.demand[i][k];
            t >= from && d > 0.0 && (rec.flow[i][k] - d).abs() <= SETTLE_TOLERANCE * d
        });
        valves.insert(
            agents.list[i].id.clone(),
            ValveResponse { demand_from_s: from, settle_s: settle.map(|(_, &t)| t - from) },
        );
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
    Plant { name: net.name.clone(), file: s.network_path.display().to_string(), pumps, valves, pipes }
}
