//! The runner: one scenario, one controller, start to end, and the metrics of the run.
//!
//! Each physics step: the demand in force; every control period the controller decides every
//! agent's action from their observations; every local period the local loops turn actions into
//! speed and opening commands; the plant steps. Every 0.5 s (a fixed grid, whatever the
//! controller's period) the costs of all agents are sampled and a row is recorded.
//!
//! The scenario's technical faults ([`crate::faults`]) act on the demands, on what the sensors
//! read (the controller and the local loops see that; the record and the costs hold the plant's
//! true values) and on the plant, after the local loops' commands, before each step.

use std::collections::BTreeMap;
use std::time::Instant;

use agents::{AgentKind, Agents, Bus, LocalLoops, Observation};
use control::{ControlError, ControlInput, Controller, DesignContext};
use hydraulics::{LinkKind, NodeKind, Quantity, SimulationError, Simulator, SolveError};
use serde::Serialize;

use crate::faults::{FaultModel, FaultWindow};
use crate::scenario::{METRIC_PERIOD, Scenario};

/// Every sampled quantity of a run: `[agent][row]` for per-agent series.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    /// Sample times (s): 0.5, 1.0, … , duration.
    pub time: Vec<f64>,
    pub demand: Vec<Vec<f64>>,
    pub flow: Vec<Vec<f64>>,
    /// Command sent to the actuator (speed or opening).
    pub command: Vec<Vec<f64>>,
    /// Actual speed or opening.
    pub setting: Vec<Vec<f64>>,
    /// Pressure difference (bar): rise across a pump, drop across a valve.
    pub pressure: Vec<Vec<f64>>,
    pub power: Vec<Vec<f64>>,
    pub cost: Vec<Vec<f64>>,
    pub global_cost: Vec<f64>,
    /// Messages and bytes each agent sent since the previous row (`[agent][row]`).
    pub agent_messages: Vec<Vec<u64>>,
    pub agent_bytes: Vec<Vec<u64>>,
    /// Messages and bytes sent by everyone, the central unit included, since the previous row.
    pub messages: Vec<u64>,
    pub bytes: Vec<u64>,
    /// Controller computation time since the previous row (s).
    pub compute_time: Vec<f64>,
}

/// Wall-clock figures: the only fields that differ between two runs of the same seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Timing {
    /// The whole run, set-up and outputs excluded (s).
    pub wall_s: f64,
    /// The controller's computation time, all control steps together (s).
    pub controller_compute_s: f64,
    /// Median and 99th percentile (nearest rank) of the controller's computation time per
    /// control step (ms).
    pub compute_ms_median: f64,
    pub compute_ms_p99: f64,
}

/// The figures of merit of a run (`summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub controller: String,
    pub parameters: BTreeMap<String, f64>,
    /// Text-valued parameters as given (e.g. a policy file); absent if none.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub text_parameters: BTreeMap<String, String>,
    pub seed: u64,
    pub software_version: String,
    pub duration_s: f64,
    pub dt_s: f64,
    pub control_period_s: f64,
    /// Σ over the 0.5 s grid of the global cost Σ_agents c.
    pub total_cost: f64,
    /// Electrical energy of all pumps (kWh).
    pub energy_kwh: f64,
    /// Mean and standard deviation of |Q_demand − Q_actual| over valves and samples (m³/h).
    pub flow_deviation_mean: f64,
    pub flow_deviation_std: f64,
    /// Water the consumers asked for and did not get: Σ over valves and the 0.5 s grid of
    /// max(0, Q_demand − Q_actual) · 0.5 s (m³).
    pub unmet_demand_m3: f64,
    /// Each agent's cost summed over the grid.
    pub agent_costs: BTreeMap<String, f64>,
    /// Messages and bytes sent over the bus, in total and per sender (agents and `central`).
    pub messages: u64,
    pub bytes: u64,
    /// Messages sent and lost to disruptions (a partition, a lossy link).
    pub messages_dropped: u64,
    /// Sends the bus refused because they broke the controller's own topology or named an
    /// unknown address (never sent, not counted in `messages`): 0 for a controller that keeps
    /// its rules, disrupted or not.
    pub messages_refused: u64,
    pub agent_messages: BTreeMap<String, Traffic>,
    /// Samples of the 0.5 s grid at which some junction's pressure is below 0 bar (gauge; below
    /// [`NEGATIVE_PRESSURE`], the round-off of a junction at its outlet's head, not counted): a
    /// pump's suction or a high zone running dry, where the model's water would be vapour.
    pub negative_pressure_samples: u64,
    /// The lowest junction pressure of those samples; absent when there are none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lowest_pressure: Option<LowestPressure>,
    /// When each of the scenario's technical faults began and ended; absent without faults.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultWindow>,
    pub timing: Timing,
}

/// Where and when a run's junction pressure was lowest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LowestPressure {
    pub junction: String,
    /// Gauge pressure p = H − ρ g z (bar).
    pub pressure_bar: f64,
    pub time_s: f64,
}

/// What one address sent over the bus.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Traffic {
    pub messages: u64,
    pub bytes: u64,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub agents: Agents,
    pub record: Record,
    pub summary: Summary,
    /// What the controller adds to the outputs (e.g. the market's negotiation log).
    pub report: control::ControllerReport,
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Control(#[from] ControlError),
    #[error(transparent)]
    Disruption(#[from] agents::bus::DisruptionError),
    #[error("cannot start the simulation: {0}")]
    Start(#[from] SimulationError),
    #[error("at t = {time:.3} s: {error}")]
    Solve { time: f64, error: SolveError },
    #[error("at t = {time:.3} s: {error}")]
    Command { time: f64, error: hydraulics::ModelError },
    #[error("fault {index}: {error}")]
    Fault { index: usize, error: crate::faults::FaultError },
    /// A [`Wrap`] that cannot take the controller (e.g. the plant process, for a controller
    /// that is not made of agent logics).
    #[error("controller '{controller}': {reason}")]
    Wrap { controller: String, reason: String },
}

/// Run `scenario` with its controller to its end; `progress` is told the fraction done now and
/// then.
pub fn run(scenario: &Scenario, progress: &mut dyn FnMut(f64)) -> Result<RunResult, RunError> {
    run_with(scenario, &|controller, _| Ok(controller), progress)
}

/// What a run does with its controller before it starts: nothing, or e.g. put it behind a
/// [`control::CentralUnit`]; it also gets the agents.
pub type Wrap = dyn Fn(Box<dyn Controller>, &Agents) -> Result<Box<dyn Controller>, RunError> + Sync;

/// A [`Wrap`]: `controller` behind a [`control::CentralUnit`] that talks to every agent over the
/// bus, so that a partition cuts the agents it separates from the unit off their commands. A
/// controller that already talks as a central unit (MPC) is left as it is: behind a second unit the
/// partition would cut only the outer unit's links, which that controller does not use, so it
/// would not see the partition at all.
pub fn behind_central_unit(controller: Box<dyn Controller>, agents: &Agents) -> Result<Box<dyn Controller>, RunError> {
    if controller.topology() == agents::Topology::Central {
        return Ok(controller);
    }
    Ok(Box::new(control::CentralUnit::new(controller, agents.list.iter().map(|a| a.id.clone()).collect())))
}

/// Run `scenario`, its controller first passed through `wrap`.
pub fn run_with(scenario: &Scenario, wrap: &Wrap, progress: &mut dyn FnMut(f64)) -> Result<RunResult, RunError> {
    let started = Instant::now();
    let net = &scenario.network;
    let agents = Agents::from_network(net, &scenario.weights);
    let n = agents.len();
    let column = demand_columns(scenario, &agents);
    let controller = build_controller(scenario, &agents)?;
    let mut controller = wrap(controller, &agents)?;
    let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
    let mut faults = FaultModel::new(&scenario.faults, net, &agents, scenario.seed)
        .map_err(|(index, error)| RunError::Fault { index, error })?;
    let mut disruptions = scenario.bus_disruptions(&agents);
    disruptions.extend(faults.disruptions());
    let mut bus = Bus::new(&ids, controller.topology(), &disruptions, scenario.seed)?;

    let mut initial = net.initial_settings();
    for a in &agents.list {
        initial[a.link] = match a.kind {
            AgentKind::Valve => scenario.initial.valve_opening,
            AgentKind::Pump => scenario.initial.pump_speed.unwrap_or(initial[a.link]),
        };
    }
    let mut sim = Simulator::with_settings(net.clone(), &initial, scenario.dt)?;
    let mut loops = LocalLoops::new(net, &agents, scenario.local, &initial);
    // What each agent's command sets (every agent drives a pump or a valve, which have one).
    let quantities: Vec<Quantity> =
        agents.list.iter().map(|a| net.links[a.link].kind.settable().expect("agents drive settable links")).collect();

    let dt = scenario.dt;
    let steps = (scenario.duration / dt).round() as u64;
    let every = |period: f64| ((period / dt).round() as u64).max(1);
    let (control_every, local_every, metric_every) =
        (every(scenario.control_period), every(scenario.local.period), every(METRIC_PERIOD));
    let rows = (steps / metric_every) as usize;
    let series = || vec![Vec::with_capacity(rows); n];
    let mut rec = Record {
        demand: series(),
        flow: series(),
        command: series(),
        setting: series(),
        pressure: series(),
        power: series(),
        cost: series(),
        agent_messages: vec![Vec::with_capacity(rows); n],
        agent_bytes: vec![Vec::with_capacity(rows); n],
        ..Record::default()
    };
    let mut counted = bus.stats().clone();
    let mut obs: Vec<Observation> = Vec::with_capacity(n);
    let mut costs = Vec::with_capacity(n);
    let mut demands = vec![0.0; n];
    let mut commands: Vec<f64> = agents.list.iter().map(|a| initial[a.link]).collect();
    let (mut energy_ws, mut compute) = (0.0, 0.0);
    let (mut negative_pressure_samples, mut lowest_pressure) = (0, None::<LowestPressure>);
    let mut step_times: Vec<f64> = Vec::with_capacity((steps / control_every) as usize + 1);
    let report_every = (steps / 100).max(1);

    let faulty = !faults.is_empty();
    for k in 0..steps {
        let t = k as f64 * dt;
        fill_demands(&mut demands, &column, scenario.profile.at(t));
        let decide = k % control_every == 0;
        let local = k % local_every == 0;
        if faulty {
            faults.demands(t, &mut demands);
        }
        if decide || local {
            agents.observe(&sim, &mut obs);
            if faulty {
                faults.sense(t, &mut obs);
            }
        }
        if decide {
            bus.set_time(t);
            let clock = Instant::now();
            let out = controller.control(&ControlInput { time: t, observations: &obs, demands: &demands }, &mut bus);
            let spent = clock.elapsed().as_secs_f64();
            compute += spent;
            step_times.push(spent);
            loops.set_actions(&out.actions);
        }
        if local {
            commands.copy_from_slice(loops.step(&agents, &obs));
            for ((a, &q), &c) in agents.list.iter().zip(&quantities).zip(&commands) {
                sim.set_command(a.link, q, c).map_err(|error| RunError::Command { time: t, error })?;
            }
        }
        if faulty {
            faults.plant(t, &mut sim).map_err(|error| RunError::Command { time: t, error })?;
        }
        sim.step().map_err(|error| RunError::Solve { time: t, error })?;
        energy_ws += pump_power(&sim) * dt;
        if (k + 1) % metric_every == 0 {
            let ts = (k + 1) as f64 * dt;
            fill_demands(&mut demands, &column, scenario.profile.at(ts));
            if faulty {
                faults.demands(ts, &mut demands);
            }
            agents.observe(&sim, &mut obs);
            agents.costs(&obs, &demands, &mut costs);
            rec.time.push(ts);
            for i in 0..n {
                rec.demand[i].push(demands[i]);
                rec.flow[i].push(obs[i].flow);
                rec.command[i].push(commands[i]);
                rec.setting[i].push(obs[i].setting);
                rec.pressure[i].push(obs[i].pressure_difference);
                rec.power[i].push(obs[i].power);
                rec.cost[i].push(costs[i]);
            }
            rec.global_cost.push(costs.iter().sum());
            if let Some((junction, pressure)) = lowest_junction_pressure(&sim).filter(|&(_, p)| p < NEGATIVE_PRESSURE) {
                negative_pressure_samples += 1;
                if lowest_pressure.as_ref().is_none_or(|l| pressure < l.pressure_bar) {
                    let junction = net.nodes[junction].id.clone();
                    lowest_pressure = Some(LowestPressure { junction, pressure_bar: pressure, time_s: ts });
                }
            }
            let now = bus.stats();
            for i in 0..n {
                rec.agent_messages[i].push(now.sent[i] - counted.sent[i]);
                rec.agent_bytes[i].push(now.sent_bytes[i] - counted.sent_bytes[i]);
            }
            rec.messages.push(now.messages() - counted.messages());
            rec.bytes.push(now.bytes() - counted.bytes());
            counted = now.clone();
            rec.compute_time.push(compute);
            compute = 0.0;
        }
        if k % report_every == 0 {
            progress(k as f64 / steps as f64);
        }
    }
    progress(1.0);

    let deviations: Vec<f64> = agents
        .valves()
        .flat_map(|i| rec.demand[i].iter().zip(&rec.flow[i]).map(|(d, q)| (d - q).abs()).collect::<Vec<_>>())
        .collect();
    let (mean, std) = mean_std(&deviations);
    let unmet_m3h_samples: f64 = agents
        .valves()
        .map(|i| rec.demand[i].iter().zip(&rec.flow[i]).map(|(d, q)| (d - q).max(0.0)).sum::<f64>())
        .sum();
    let summary = Summary {
        scenario: scenario.name.clone(),
        controller: controller.name().to_string(),
        parameters: controller.parameters().into_iter().collect(),
        text_parameters: scenario.text_parameters.iter().cloned().collect(),
        seed: scenario.seed,
        software_version: format!("fluidmas {}", env!("CARGO_PKG_VERSION")),
        duration_s: steps as f64 * dt,
        dt_s: dt,
        control_period_s: scenario.control_period,
        total_cost: rec.global_cost.iter().sum(),
        energy_kwh: energy_ws / 3.6e6,
        flow_deviation_mean: mean,
        flow_deviation_std: std,
        unmet_demand_m3: unmet_m3h_samples * METRIC_PERIOD / 3600.0,
        agent_costs: agents.list.iter().zip(&rec.cost).map(|(a, c)| (a.id.clone(), c.iter().sum())).collect(),
        messages: bus.stats().messages(),
        bytes: bus.stats().bytes(),
        messages_dropped: bus.stats().dropped,
        messages_refused: bus.stats().refused,
        agent_messages: bus
            .addresses()
            .iter()
            .enumerate()
            .map(|(i, a)| (a.clone(), Traffic { messages: bus.stats().sent[i], bytes: bus.stats().sent_bytes[i] }))
            .collect(),
        negative_pressure_samples,
        lowest_pressure,
        faults: faults.windows(steps as f64 * dt),
        timing: Timing {
            wall_s: started.elapsed().as_secs_f64(),
            controller_compute_s: step_times.iter().sum(),
            compute_ms_median: 1e3 * percentile(&mut step_times, 0.5),
            compute_ms_p99: 1e3 * percentile(&mut step_times, 0.99),
        },
    };
    let report = controller.report();
    Ok(RunResult { agents, record: rec, summary, report })
}

/// The profile column of each agent: a valve's column in the scenario's profile, `None` for a
/// pump or a valve without one (it demands nothing).
fn demand_columns(scenario: &Scenario, agents: &Agents) -> Vec<Option<usize>> {
    agents
        .list
        .iter()
        .map(
            |a| if a.kind == AgentKind::Valve { scenario.profile.valves.iter().position(|v| *v == a.id) } else { None },
        )
        .collect()
}

/// Each agent's peak demand on the scenario's profile (m³/h; 0 for a pump or a valve without a
/// column): the design flows the controllers are designed for.
pub fn peak_demands(scenario: &Scenario, agents: &Agents) -> Vec<f64> {
    let peak = scenario.profile.max_per_valve();
    demand_columns(scenario, agents).iter().map(|c| c.map_or(0.0, |j| peak[j])).collect()
}

/// The scenario's controller as [`run`] builds it, designed for `agents` (of the scenario's
/// network) and the profile's peak demands: the agent processes build theirs the same way.
pub fn build_controller(scenario: &Scenario, agents: &Agents) -> Result<Box<dyn Controller>, RunError> {
    let max_demands = peak_demands(scenario, agents);
    Ok(control::build_with(
        &scenario.controller,
        &scenario.parameters,
        &scenario.text_parameters,
        &DesignContext {
            network: &scenario.network,
            agents,
            max_demands: &max_demands,
            control_period: scenario.control_period,
            dt: scenario.dt,
            network_path: Some(&scenario.network_path),
        },
    )?)
}

fn fill_demands(demands: &mut [f64], column: &[Option<usize>], row: &[f64]) {
    for (d, c) in demands.iter_mut().zip(column) {
        *d = c.map_or(0.0, |j| row[j]);
    }
}

/// Electrical power of all pumps now (W).
fn pump_power(sim: &Simulator) -> f64 {
    let (net, state, actual) = (sim.network(), sim.state(), sim.actual_settings());
    net.links
        .iter()
        .enumerate()
        .map(|(k, l)| match &l.kind {
            LinkKind::Pump(p) => p.pump_power(state.flows[k], actual[k]),
            _ => 0.0,
        })
        .sum()
}

/// A junction's gauge pressure below this (bar) counts as below 0 bar: a junction at its
/// outlet's head behind a closed valve reads −1e-17 bar of round-off.
pub const NEGATIVE_PRESSURE: f64 = -1e-6;

/// The junction with the lowest gauge pressure p = H − ρ g z now (bar), and that pressure;
/// `None` in a network without junctions.
fn lowest_junction_pressure(sim: &Simulator) -> Option<(usize, f64)> {
    let (net, heads) = (sim.network(), &sim.state().heads);
    net.nodes
        .iter()
        .enumerate()
        .filter(|(_, node)| matches!(node.kind, NodeKind::Junction { .. }))
        .map(|(j, node)| (j, node.pressure(heads[j])))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// The `p`-quantile (0 < p ≤ 1) of `x` by nearest rank, the smallest value with at least a share
/// `p` of the values at or below it; 0 for no values. Sorts `x`.
fn percentile(x: &mut [f64], p: f64) -> f64 {
    x.sort_by(f64::total_cmp);
    let rank = ((p * x.len() as f64).ceil() as usize).clamp(1, x.len().max(1));
    x.get(rank - 1).copied().unwrap_or(0.0)
}

/// Mean and (population) standard deviation.
fn mean_std(x: &[f64]) -> (f64, f64) {
    if x.is_empty() {
        return (0.0, 0.0);
    }
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn day(duration: f64) -> Scenario {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml");
        let mut scenario = Scenario::load(path).unwrap().with_controller("uncontrolled", &[]).unwrap();
        scenario.duration = duration;
        scenario
    }

    #[test]
    fn a_suction_pulled_below_zero_is_counted_with_its_junction() {
        // Pump 1 held at n_min lifts 1.3 m, short of pump 2's suction at 1.4 m: pump 2 at full
        // speed pulls its suction (and the lower zone's top) below 0 bar.
        let mut scenario = day(120.0);
        let k = scenario.network.link("pump1").unwrap();
        let LinkKind::Pump(pump) = &mut scenario.network.links[k].kind else { panic!("pump1 is a pump") };
        pump.speed_max = pump.speed_min;
        scenario.initial.pump_speed = Some(pump.speed_min);
        let s = run(&scenario, &mut |_| {}).unwrap().summary;
        let low = s.lowest_pressure.expect("a junction below 0 bar");
        assert!(s.negative_pressure_samples > 100, "{} samples of 240", s.negative_pressure_samples);
        assert!(low.pressure_bar < -0.01, "{low:?}");
        assert!(["j3", "j3b", "j2"].contains(&low.junction.as_str()), "{low:?}");
        // The booster station as it is keeps every junction at or above 0 bar.
        let s = run(&day(120.0), &mut |_| {}).unwrap().summary;
        assert_eq!((s.negative_pressure_samples, s.lowest_pressure), (0, None));
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let mut x: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        assert_eq!(percentile(&mut x, 0.5), 50.0);
        assert_eq!(percentile(&mut x, 0.99), 99.0);
        assert_eq!(percentile(&mut x, 1.0), 100.0);
        assert_eq!(percentile(&mut [3.0], 0.99), 3.0);
        assert_eq!(percentile(&mut [], 0.5), 0.0);
    }
}
