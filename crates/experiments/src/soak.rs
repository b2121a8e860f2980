//! The soak test: a network's dynamic simulator driven for many control periods by random
//! commands, to show that no command a controller can send breaks the simulator.
//!
//! Every control period (default 0.5 s) each settable link (pump speed, valve opening, EPANET
//! valve setting) draws one command ([`CommandDraw`]): a uniform value in its range, an extreme
//! (0 or its maximum), an abrupt reversal (maximum − previous command), the previous command
//! held, or an invalid one (NaN, ±∞, negative, above the maximum). The simulator must reject
//! every invalid command with an error ([`hydraulics::Simulator::set_command`]); the link then
//! keeps its previous command, so that no invalid value reaches the solver. The plant then steps
//! through the period (`control_period / dt` physics steps).
//!
//! Random plant faults ([`crate::faults`], applied by its [`FaultModel::plant`] before every
//! physics step, as the runner applies a scenario's): the run is cut into windows of
//! [`FAULT_WINDOW_PERIODS`] control periods, and each window draws 0 to 3 faults, each
//! beginning in the window's first half and ending within it — a pump trip, a pump degradation
//! (head × U(0.2, 1)), a stuck valve (where it is, or at U(0, 1)), a valve that fails closed or
//! open, or a leak (an emitter of U(0.01, 2) m³/h per bar^γ at a junction). The sensor faults,
//! the demand surge and the central crash act on agents, demands and the bus, which a soak of the
//! plant does not have. `SoakOptions::faults` = false soaks on commands alone.
//!
//! What counts as a failure, checked at the end of every period:
//! - a solver error in any physics step (the rest of that period is skipped, the state stays at
//!   the start of the failed step);
//! - a non-finite number in the state (heads, flows, delivered demands, emitter flows, actuator
//!   positions); the run goes on from a fresh start;
//! - a mass-balance violation: at some junction |Σ Q_in − Σ Q_out − demand − emitter flow| above
//!   the tolerance (default [`MASS_TOLERANCE_M3H`]), checked at every junction at the end of
//!   every period;
//! - an invalid command the simulator accepted.
//!
//! Seeded (ChaCha8): the same network, options and seed give the same commands and the same
//! summary, wall time aside.

use std::time::Instant;

use std::collections::BTreeMap;

use hydraulics::{ModelError, Network, NodeKind, Quantity, SimulationError, Simulator};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::faults::{Fault, FaultKind, FaultModel};

/// Default mass-balance tolerance per junction (m³/h): 10⁻⁶ m³/h (about 0.3 mm³/s), far above the
/// round-off of a converged solve (≈ 10⁻¹² m³/h on the booster station) and far below any flow
/// that matters.
pub const MASS_TOLERANCE_M3H: f64 = 1e-6;

/// Control periods of a fault window: each window draws its own faults, which end within it.
pub const FAULT_WINDOW_PERIODS: u64 = 100;

/// The failures kept in a summary, first found first; the counts go on past them.
pub const KEPT_FAILURES: usize = 20;

/// How a soak runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoakOptions {
    /// Control periods to run.
    pub periods: u64,
    /// Seed of the random commands.
    pub seed: u64,
    /// Time between commands (s); a whole number of physics steps.
    pub control_period: f64,
    /// Physics step (s).
    pub dt: f64,
    /// Largest mass imbalance allowed at a junction (m³/h).
    pub mass_tolerance: f64,
    /// Whether random plant faults are injected (see the module docs).
    pub faults: bool,
}

impl Default for SoakOptions {
    fn default() -> Self {
        SoakOptions {
            periods: 1000,
            seed: 1,
            control_period: control::DEFAULT_CONTROL_PERIOD,
            dt: hydraulics::DEFAULT_DT,
            mass_tolerance: MASS_TOLERANCE_M3H,
            faults: true,
        }
    }
}

/// One command draw for one link and period; the weights are those of [`CommandDraw::pick`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandDraw {
    /// Uniform in [0, maximum] (35 %).
    Uniform,
    /// 0 or the maximum, each half the time (20 %).
    Extreme,
    /// Maximum − previous command: an extreme follows the other extreme (15 %).
    Reversal,
    /// The previous command again (15 %).
    Hold,
    /// NaN, +∞, −∞, a negative value or one above the maximum (15 %): must be rejected.
    Invalid,
}

impl CommandDraw {
    /// A draw from `u` uniform in [0, 1).
    fn pick(u: f64) -> CommandDraw {
        match u {
            u if u < 0.35 => CommandDraw::Uniform,
            u if u < 0.55 => CommandDraw::Extreme,
            u if u < 0.70 => CommandDraw::Reversal,
            u if u < 0.85 => CommandDraw::Hold,
            _ => CommandDraw::Invalid,
        }
    }
}

/// What went wrong in a period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    Solver,
    NonFinite,
    MassBalance,
    InvalidCommandAccepted,
}

/// One failure found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakFailure {
    /// Control period, from 0.
    pub period: u64,
    /// Simulated time at the start of the period (s).
    pub time_s: f64,
    pub kind: FailureKind,
    pub detail: String,
}

/// The figures of a soak.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakSummary {
    pub network: String,
    pub seed: u64,
    pub periods: u64,
    pub physics_steps: u64,
    pub control_period_s: f64,
    pub dt_s: f64,
    /// Valid commands sent (held ones included).
    pub commands: u64,
    /// Invalid commands the simulator rejected, as it must.
    pub invalid_commands_rejected: u64,
    pub invalid_commands_accepted: u64,
    pub solver_failures: u64,
    pub non_finite_states: u64,
    pub mass_violations: u64,
    /// Largest junction mass imbalance seen at a period's end (m³/h).
    pub largest_mass_imbalance_m3h: f64,
    pub mass_tolerance_m3h: f64,
    /// Most Newton iterations of one physics step (its sub-steps together, where it took some).
    pub most_iterations: usize,
    /// Plant faults injected, by kind (`pump_trip`, …).
    pub faults: BTreeMap<String, u64>,
    /// The first [`KEPT_FAILURES`] failures.
    pub failures: Vec<SoakFailure>,
    pub wall_s: f64,
}

impl SoakSummary {
    /// Failures of every kind.
    pub fn failure_count(&self) -> u64 {
        self.solver_failures + self.non_finite_states + self.mass_violations + self.invalid_commands_accepted
    }

    /// Control periods per second of wall time.
    pub fn periods_per_second(&self) -> f64 {
        self.periods as f64 / self.wall_s.max(f64::MIN_POSITIVE)
    }

    fn record(&mut self, period: u64, time_s: f64, kind: FailureKind, detail: String) {
        let count = match kind {
            FailureKind::Solver => &mut self.solver_failures,
            FailureKind::NonFinite => &mut self.non_finite_states,
            FailureKind::MassBalance => &mut self.mass_violations,
            FailureKind::InvalidCommandAccepted => &mut self.invalid_commands_accepted,
        };
        *count += 1;
        if self.failures.len() < KEPT_FAILURES {
            self.failures.push(SoakFailure { period, time_s, kind, detail });
        }
    }
}

/// A soak that cannot start.
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    #[error("soak options: {0}")]
    Options(String),
    #[error("the network's starting state: {0}")]
    Start(#[from] SimulationError),
    /// A fault the soak drew that the fault model refused: a bug of the soak.
    #[error("fault {index} of a window: {message}")]
    Fault { index: usize, message: String },
    /// A command or fault the simulator refused that the soak gave as valid: a bug of the soak.
    #[error("{0}")]
    Model(#[from] ModelError),
}

/// A link the soak commands: its index, what it sets, the top of the range its commands are
/// drawn from, and the top of its valid range (∞ where there is none).
#[derive(Debug, Clone, Copy)]
struct Commanded {
    link: usize,
    quantity: Quantity,
    maximum: f64,
    bound: f64,
}

/// The settable links of `network` and their ranges: a pump's speed up to n_max, a control
/// valve's opening up to 1, an EPANET valve's setting up to any value. Where the valid range has
/// no top (an EPANET valve; an EPANET pump, whose n_max is ∞), commands are drawn up to twice the
/// file's setting, at least 1.
fn commanded_links(network: &Network) -> Vec<Commanded> {
    network
        .links
        .iter()
        .enumerate()
        .filter_map(|(link, l)| {
            let quantity = l.kind.settable()?;
            let bound = match (&l.kind, quantity) {
                (hydraulics::LinkKind::Pump(p), _) => p.speed_max,
                (_, Quantity::Setting) => f64::INFINITY,
                _ => 1.0,
            };
            let maximum = if bound.is_finite() { bound } else { (2.0 * l.initial_setting).max(1.0) };
            Some(Commanded { link, quantity, maximum, bound })
        })
        .collect()
}

/// Up to 3 random plant faults for the window of `length` s from `start` (s), on the commanded
/// `links` and the `junctions` (node indices) of `network`: each begins in the window's first
/// half and ends by 95 % of it.
fn window_faults(
    rng: &mut ChaCha8Rng,
    network: &Network,
    links: &[Commanded],
    junctions: &[usize],
    start: f64,
    length: f64,
) -> Vec<Fault> {
    let pumps: Vec<&str> =
        links.iter().filter(|c| c.quantity == Quantity::Speed).map(|c| network.links[c.link].id.as_str()).collect();
    let valves: Vec<&str> =
        links.iter().filter(|c| c.quantity == Quantity::Opening).map(|c| network.links[c.link].id.as_str()).collect();
    let mut faults = Vec::new();
    for _ in 0..rng.random_range(0..4) {
        let pick = |ids: &[&str], rng: &mut ChaCha8Rng| ids[rng.random_range(0..ids.len())].to_string();
        let kind = match rng.random_range(0..6) {
            0 if !pumps.is_empty() => FaultKind::PumpTrip { pump: pick(&pumps, rng), lockout: None },
            1 if !pumps.is_empty() => {
                let pump = pick(&pumps, rng);
                FaultKind::PumpDegradation { pump, factor: 0.2 + 0.8 * rng.random::<f64>() }
            }
            2 if !valves.is_empty() => {
                let valve = pick(&valves, rng);
                FaultKind::ValveStuck { valve, opening: rng.random::<bool>().then(|| rng.random()) }
            }
            3 if !valves.is_empty() => FaultKind::ValveFailsClosed { valve: pick(&valves, rng) },
            4 if !valves.is_empty() => FaultKind::ValveFailsOpen { valve: pick(&valves, rng) },
            5 if !junctions.is_empty() => {
                let junction = network.nodes[junctions[rng.random_range(0..junctions.len())]].id.clone();
                FaultKind::Leak { junction, coefficient: 0.01 + 2.0 * rng.random::<f64>() }
            }
            _ => continue,
        };
        let at = start + 0.5 * length * rng.random::<f64>();
        let end = at + (start + 0.95 * length - at) * (0.05 + 0.95 * rng.random::<f64>());
        faults.push(Fault { at, end: Some(end), kind });
    }
    faults
}

/// The fault model of `faults` for `network`; `seed` seeds nothing a plant fault uses.
fn fault_model(faults: &[Fault], network: &Network, seed: u64) -> Result<FaultModel, SoakError> {
    let agents = agents::Agents::from_network(network, &agents::CostWeights::default());
    FaultModel::new(faults, network, &agents, seed)
        .map_err(|(index, e)| SoakError::Fault { index, message: format!("{}: {}", e.field, e.message) })
}

/// An invalid command for a link whose valid range tops at `bound` (∞ for none).
fn invalid_command(rng: &mut ChaCha8Rng, bound: f64) -> f64 {
    match rng.random_range(0..5) {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => -(1e-9 + rng.random::<f64>()),
        _ if bound.is_finite() => bound * (1.0 + 1e-9) + rng.random::<f64>(),
        _ => -1.0,
    }
}

/// The first non-finite number of the simulator's state, named, if any.
fn non_finite(sim: &Simulator) -> Option<String> {
    let s = sim.state();
    let net = sim.network();
    let named = |what: &str, values: &[f64], id: &dyn Fn(usize) -> String| {
        values.iter().position(|x| !x.is_finite()).map(|i| format!("{what} of '{}' is {}", id(i), values[i]))
    };
    let node = |i: usize| net.nodes[i].id.clone();
    let link = |k: usize| net.links[k].id.clone();
    named("head", &s.heads, &node)
        .or_else(|| named("flow", &s.flows, &link))
        .or_else(|| named("delivered demand", &s.demands, &node))
        .or_else(|| named("emitter flow", &s.emitter_flows, &node))
        .or_else(|| named("actuator position", sim.actual_settings(), &link))
}

/// The junction of the largest mass imbalance |Σ Q_in − Σ Q_out − demand − emitter flow|.
fn worst_junction(sim: &Simulator) -> String {
    let (net, s) = (sim.network(), sim.state());
    let imbalance = |(i, inflow): (usize, &f64)| (i, (inflow - s.demands[i] - s.emitter_flows[i]).abs());
    let inflows = s.net_inflows(net);
    let worst = inflows
        .iter()
        .enumerate()
        .filter(|&(i, _)| net.nodes[i].fixed_head().is_none())
        .map(imbalance)
        .fold((0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
    net.nodes[worst.0].id.clone()
}

/// Run the soak on `network`; `progress` is told the periods done (every 1,000 and at the end).
pub fn soak(network: Network, options: &SoakOptions, progress: &mut dyn FnMut(u64)) -> Result<SoakSummary, SoakError> {
    let started = Instant::now();
    let mut run = Soak::new(network, options)?;
    while run.period < options.periods {
        run.next_period()?;
        if run.period % 1000 == 0 {
            progress(run.period);
        }
    }
    progress(options.periods);
    let mut summary = run.summary;
    summary.wall_s = started.elapsed().as_secs_f64();
    Ok(summary)
}

/// A soak under way, one control period at a time: [`soak`] runs it to the end; a test or a
/// diagnosis runs it to a failing period and takes the simulator there
/// ([`Soak::simulator`]), which a run from the start with the same options reaches in the
/// same state.
#[derive(Debug, Clone)]
pub struct Soak {
    options: SoakOptions,
    network: Network,
    steps: u64,
    links: Vec<Commanded>,
    junctions: Vec<usize>,
    fresh: Simulator,
    sim: Simulator,
    rng: ChaCha8Rng,
    faults: Vec<Fault>,
    plant_faults: FaultModel,
    /// The next period to run (periods done).
    period: u64,
    summary: SoakSummary,
}

impl Soak {
    /// A soak of `network` at its start (period 0).
    pub fn new(network: Network, options: &SoakOptions) -> Result<Soak, SoakError> {
        let steps = crate::scenario::physics_steps(options.control_period, options.dt)
            .map_err(|(field, message)| SoakError::Options(format!("control period: {field}: {message}")))?;
        if steps == 0 {
            return Err(SoakError::Options(format!("control period must be > 0 s, got {}", options.control_period)));
        }
        if !(options.mass_tolerance.is_finite() && options.mass_tolerance > 0.0) {
            return Err(SoakError::Options(format!(
                "mass tolerance must be > 0 (m³/h), got {}",
                options.mass_tolerance
            )));
        }
        let links = commanded_links(&network);
        let junctions: Vec<usize> =
            (0..network.nodes.len()).filter(|&i| matches!(network.nodes[i].kind, NodeKind::Junction { .. })).collect();
        let fresh = Simulator::new(network.clone(), options.dt)?;
        let plant_faults = fault_model(&[], &network, options.seed)?;
        let summary = SoakSummary {
            network: network.name.clone(),
            seed: options.seed,
            periods: options.periods,
            physics_steps: 0,
            control_period_s: options.control_period,
            dt_s: options.dt,
            commands: 0,
            invalid_commands_rejected: 0,
            invalid_commands_accepted: 0,
            solver_failures: 0,
            non_finite_states: 0,
            mass_violations: 0,
            largest_mass_imbalance_m3h: 0.0,
            mass_tolerance_m3h: options.mass_tolerance,
            most_iterations: 0,
            faults: BTreeMap::new(),
            failures: Vec::new(),
            wall_s: 0.0,
        };
        Ok(Soak {
            options: *options,
            steps,
            links,
            junctions,
            sim: fresh.clone(),
            fresh,
            rng: ChaCha8Rng::seed_from_u64(options.seed),
            faults: Vec::new(),
            plant_faults,
            period: 0,
            summary,
            network,
        })
    }

    /// Periods run so far (the next period's number).
    pub fn periods_done(&self) -> u64 {
        self.period
    }

    /// The simulator as the periods so far have left it.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The figures so far (wall time 0).
    pub fn summary(&self) -> &SoakSummary {
        &self.summary
    }

    /// Run periods until `period` periods are done (none if that many are).
    pub fn run_to(&mut self, period: u64) -> Result<(), SoakError> {
        while self.period < period {
            self.next_period()?;
        }
        Ok(())
    }

    /// Draw the commands (and, at a window's start, the faults) of the next period, step the
    /// plant through it and check its state.
    pub fn next_period(&mut self) -> Result<(), SoakError> {
        let (period, options) = (self.period, self.options);
        self.period += 1;
        let time_s = period as f64 * options.control_period;
        if options.faults && period % FAULT_WINDOW_PERIODS == 0 {
            let length = FAULT_WINDOW_PERIODS as f64 * options.control_period;
            self.faults = window_faults(&mut self.rng, &self.network, &self.links, &self.junctions, time_s, length);
            for f in &self.faults {
                *self.summary.faults.entry(f.name().to_string()).or_default() += 1;
            }
            self.plant_faults = fault_model(&self.faults, &self.network, options.seed)?;
        }
        self.draw_commands(period, time_s)?;
        for _ in 0..self.steps {
            self.plant_faults.plant(self.sim.time(), &mut self.sim)?;
            match self.sim.step() {
                Ok(stats) => {
                    self.summary.physics_steps += 1;
                    self.summary.most_iterations = self.summary.most_iterations.max(stats.iterations);
                }
                Err(e) => {
                    self.summary.record(period, time_s, FailureKind::Solver, e.to_string());
                    break;
                }
            }
        }
        if let Some(detail) = non_finite(&self.sim) {
            self.summary.record(period, time_s, FailureKind::NonFinite, detail);
            self.sim = self.fresh.clone();
            self.plant_faults = fault_model(&self.faults, &self.network, options.seed)?;
            return Ok(());
        }
        let imbalance = self.sim.state().mass_imbalance(self.sim.network());
        self.summary.largest_mass_imbalance_m3h = self.summary.largest_mass_imbalance_m3h.max(imbalance);
        if imbalance > options.mass_tolerance {
            let junction = worst_junction(&self.sim);
            let detail = format!("{imbalance:.3e} m³/h at '{junction}'");
            self.summary.record(period, time_s, FailureKind::MassBalance, detail);
        }
        Ok(())
    }

    /// One command per commanded link for `period` (starting at `time_s`), invalid ones
    /// included (which the simulator must reject).
    fn draw_commands(&mut self, period: u64, time_s: f64) -> Result<(), SoakError> {
        let (sim, rng, summary) = (&mut self.sim, &mut self.rng, &mut self.summary);
        for c in &self.links {
            let previous = sim.commands()[c.link];
            let command = match CommandDraw::pick(rng.random()) {
                CommandDraw::Uniform => c.maximum * rng.random::<f64>(),
                CommandDraw::Extreme => {
                    if rng.random() {
                        c.maximum
                    } else {
                        0.0
                    }
                }
                CommandDraw::Reversal => (c.maximum - previous).clamp(0.0, c.maximum),
                CommandDraw::Hold => previous,
                CommandDraw::Invalid => {
                    let bad = invalid_command(rng, c.bound);
                    if sim.set_command(c.link, c.quantity, bad).is_ok() {
                        let id = &sim.network().links[c.link].id;
                        summary.record(
                            period,
                            time_s,
                            FailureKind::InvalidCommandAccepted,
                            format!("{id}: {} = {bad} accepted", c.quantity.name()),
                        );
                        // Put the link back on a valid command: the soak is of the solver.
                        sim.set_command(c.link, c.quantity, previous)?;
                    } else {
                        summary.invalid_commands_rejected += 1;
                    }
                    continue;
                }
            };
            sim.set_command(c.link, c.quantity, command)?;
            summary.commands += 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hydraulics::generate::{BuildingSpec, building};

    fn options(periods: u64, seed: u64) -> SoakOptions {
        SoakOptions { periods, seed, ..SoakOptions::default() }
    }

    #[test]
    fn the_booster_station_takes_every_command_and_fault_without_a_failure() {
        let s = soak(hydraulics::booster_station(), &options(2000, 7), &mut |_| {}).unwrap();
        assert_eq!(s.failure_count(), 0, "{:#?}", s.failures);
        assert_eq!(s.physics_steps, 2000 * 20);
        // 7 settable links, 15 % invalid: about 2,100 rejected of 14,000 draws.
        let draws = s.commands + s.invalid_commands_rejected;
        assert_eq!(draws, 2000 * 7);
        let invalid = s.invalid_commands_rejected as f64 / draws as f64;
        assert!((invalid - 0.15).abs() < 0.02, "{invalid}");
        // A leak's emitter balances to the solver's tolerance on its law, ~1e-8 m³/h here.
        assert!(s.largest_mass_imbalance_m3h < 1e-7, "{}", s.largest_mass_imbalance_m3h);
        // 20 windows of 100 periods, 1.5 faults each on average.
        let faults: u64 = s.faults.values().sum();
        assert!((15..=50).contains(&faults), "{:?}", s.faults);
    }

    #[test]
    fn commands_alone_draw_no_fault() {
        let commands_only = SoakOptions { faults: false, ..options(300, 7) };
        let s = soak(hydraulics::booster_station(), &commands_only, &mut |_| {}).unwrap();
        assert_eq!(s.failure_count(), 0, "{:#?}", s.failures);
        assert!(s.faults.is_empty());
        assert!(s.largest_mass_imbalance_m3h < 1e-9, "{}", s.largest_mass_imbalance_m3h);
    }

    #[test]
    fn every_plant_fault_is_drawn_accepted_by_the_fault_model_and_ends_within_its_window() {
        for network in [hydraulics::booster_station(), building(&BuildingSpec::new(2, 3, 1)).unwrap()] {
            let links = commanded_links(&network);
            let junctions: Vec<usize> = (0..network.nodes.len())
                .filter(|&i| matches!(network.nodes[i].kind, NodeKind::Junction { .. }))
                .collect();
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            let mut kinds = BTreeMap::new();
            for window in 0..200 {
                let start = 50.0 * window as f64;
                let faults = window_faults(&mut rng, &network, &links, &junctions, start, 50.0);
                assert!(faults.len() <= 3);
                fault_model(&faults, &network, 1).unwrap();
                for f in &faults {
                    *kinds.entry(f.name()).or_insert(0) += 1;
                    let end = f.end.unwrap();
                    assert!(start <= f.at && f.at <= start + 25.0 && f.at < end && end <= start + 47.5, "{f:?}");
                }
            }
            let expected =
                ["leak", "pump_degradation", "pump_trip", "valve_fails_closed", "valve_fails_open", "valve_stuck"];
            assert_eq!(kinds.keys().copied().collect::<Vec<_>>(), expected, "{}", network.name);
            // 1.5 faults a window on average, of 6 kinds: about 50 of each in 200 windows.
            assert!(kinds.values().all(|&n| n > 25), "{kinds:?}");
        }
    }

    #[test]
    fn a_generated_building_takes_every_command_and_fault_without_a_failure() {
        let net = building(&BuildingSpec::new(3, 2, 2)).unwrap();
        let s = soak(net, &options(500, 3), &mut |_| {}).unwrap();
        assert_eq!(s.failure_count(), 0, "{:#?}", s.failures);
        assert_eq!(s.commands + s.invalid_commands_rejected, 500 * (3 * 2 + 3 * 2));
    }

    #[test]
    fn an_epanet_network_takes_every_command_and_fault_without_a_failure() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/epanet/Net1.inp");
        let net = hydraulics::load_network(path).unwrap();
        let s = soak(net, &options(200, 5), &mut |_| {}).unwrap();
        assert_eq!(s.failure_count(), 0, "{:#?}", s.failures);
    }

    #[test]
    fn the_same_seed_gives_the_same_summary_and_another_seed_other_commands() {
        let run = |seed| {
            let mut s = soak(hydraulics::booster_station(), &options(300, seed), &mut |_| {}).unwrap();
            s.wall_s = 0.0;
            s
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11).invalid_commands_rejected, run(12).invalid_commands_rejected);
    }

    #[test]
    fn a_control_period_that_is_not_whole_steps_is_refused() {
        let bad = SoakOptions { control_period: 0.03, ..options(10, 1) };
        assert!(matches!(soak(hydraulics::booster_station(), &bad, &mut |_| {}), Err(SoakError::Options(_))));
        let bad = SoakOptions { mass_tolerance: f64::NAN, ..options(10, 1) };
        assert!(matches!(soak(hydraulics::booster_station(), &bad, &mut |_| {}), Err(SoakError::Options(_))));
    }

    #[test]
    fn every_draw_occurs_with_its_weight() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut counts = [0usize; 5];
        for _ in 0..100_000 {
            counts[CommandDraw::pick(rng.random()) as usize] += 1;
        }
        for (count, weight) in counts.iter().zip([0.35, 0.20, 0.15, 0.15, 0.15]) {
            assert!((*count as f64 / 1e5 - weight).abs() < 0.01, "{counts:?}");
        }
    }
}
