//! The dynamic simulator: the network's rigid-water-column dynamics stepped implicitly by the
//! same GGA solver (one Newton solve per step), with first-order, rate-limited actuators for
//! pump speed and valve opening (DESIGN.md §2).
//!
//! Use: set commands, [`Simulator::step`], read the state. Commands are what a controller asks
//! for; actual speeds and openings follow them through the actuator lags.

use crate::error::{ModelError, SolveError};
use crate::network::{Network, Quantity};
use crate::report::Report;
use crate::solver::{HydraulicState, SolveStats, Solver, SolverOptions};

/// Default physics step (s): the paper's DASSL step.
pub const DEFAULT_DT: f64 = 0.025;

/// A running dynamic simulation of one network.
#[derive(Debug, Clone)]
pub struct Simulator {
    network: Network,
    solver: Solver,
    commands: Vec<f64>,
    actual: Vec<f64>,
    state: HydraulicState,
    previous_flows: Vec<f64>,
    /// Flows one step before `previous_flows`, for the extrapolated first guess; `None` until
    /// two states of a run are known.
    older_flows: Option<Vec<f64>>,
    saved_actual: Vec<f64>,
    saved_state: HydraulicState,
    last_stats: SolveStats,
    time: f64,
    dt: f64,
    steps: u64,
}

impl Simulator {
    /// Start at the steady state of the network file's own settings, actuators at rest there.
    pub fn new(network: Network, dt: f64) -> Result<Self, SimulationError> {
        let settings = network.initial_settings();
        Self::with_settings(network, &settings, dt)
    }

    /// Start at the steady state of `commands` (one per link, checked like any command).
    pub fn with_settings(network: Network, commands: &[f64], dt: f64) -> Result<Self, SimulationError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(
                ModelError::new("simulation", "dt", format!("must be a positive time step (s), got {dt}")).into()
            );
        }
        if commands.len() != network.links.len() {
            return Err(ModelError::new("simulation", "settings", "need one setting per link").into());
        }
        let links = network.links.len();
        let mut sim = Simulator {
            solver: Solver::with_options(&network, SolverOptions::for_network(&network)),
            commands: Vec::with_capacity(links),
            actual: vec![1.0; links],
            state: HydraulicState::cold(&network),
            saved_actual: vec![1.0; links],
            saved_state: HydraulicState::cold(&network),
            previous_flows: vec![0.0; links],
            older_flows: None,
            last_stats: SolveStats { iterations: 0, residual: 0.0 },
            time: 0.0,
            dt,
            steps: 0,
            network,
        };
        sim.start_at(commands)?;
        Ok(sim)
    }

    /// Start again at the steady state of `commands` on `network`, at time 0: what
    /// [`Simulator::with_settings`]`(network.clone(), commands, dt)` gives, bit for bit, without
    /// setting up the solver again where `network` is the one simulated (a training environment
    /// restarts every few seconds of simulated time: `cargo bench -p learning --bench env`).
    pub fn restart(&mut self, network: &Network, commands: &[f64]) -> Result<(), SimulationError> {
        if commands.len() != network.links.len() {
            return Err(ModelError::new("simulation", "settings", "need one setting per link").into());
        }
        if *network == self.network {
            self.solver.forget(&self.network);
        } else {
            self.network = network.clone();
            self.solver = Solver::with_options(network, SolverOptions::for_network(network));
        }
        let links = network.links.len();
        self.actual.clear();
        self.actual.resize(links, 1.0);
        self.saved_actual.clone_from(&self.actual);
        self.state = HydraulicState::cold(network);
        self.saved_state.clone_from(&self.state);
        self.previous_flows.clear();
        self.previous_flows.resize(links, 0.0);
        self.older_flows = None;
        (self.time, self.steps) = (0.0, 0);
        self.start_at(commands)
    }

    /// Commands and actuators at `commands` (one per link), at rest there, and the state the
    /// steady state of them, from the present (cold) state.
    fn start_at(&mut self, commands: &[f64]) -> Result<(), SimulationError> {
        self.commands.clear();
        self.commands.extend_from_slice(commands);
        for (k, &command) in commands.iter().enumerate() {
            if let Some(q) = self.network.links[k].kind.settable() {
                self.set_command(k, q, command)?;
                self.actual[k] = self.target(k);
            }
        }
        self.last_stats = self.solver.solve_steady(&self.network, &self.actual, &mut self.state)?;
        Ok(())
    }

    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Physics step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Steps taken since the start.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub fn state(&self) -> &HydraulicState {
        &self.state
    }

    /// Commanded settings, one per link.
    pub fn commands(&self) -> &[f64] {
        &self.commands
    }

    /// Actual actuator positions (pump speed, valve opening), one per link.
    pub fn actual_settings(&self) -> &[f64] {
        &self.actual
    }

    /// Statistics of the last solve.
    pub fn last_stats(&self) -> SolveStats {
        self.last_stats
    }

    /// Command link `link`'s speed (pump) or opening (valve); rejected if out of range or NaN.
    pub fn set_command(&mut self, link: usize, quantity: Quantity, value: f64) -> Result<(), ModelError> {
        self.commands[link] = self.network.check_setting(link, quantity, value)?;
        Ok(())
    }

    /// Go on with the coefficients of `network` from now on — a pump's head curve, a junction's
    /// emitter, any link's law (a technical fault, or its repair): the state, commands and
    /// actuator positions stay. `network` must have the same nodes and links, each with the
    /// same id and ends and of the same type, as the simulator's own; the solver is set up
    /// again for it (its emitters may differ), with the same options.
    pub fn set_coefficients(&mut self, network: Network) -> Result<(), ModelError> {
        let same_nodes = network.nodes.len() == self.network.nodes.len()
            && network
                .nodes
                .iter()
                .zip(&self.network.nodes)
                .all(|(a, b)| a.id == b.id && std::mem::discriminant(&a.kind) == std::mem::discriminant(&b.kind));
        let same_links = network.links.len() == self.network.links.len()
            && network.links.iter().zip(&self.network.links).all(|(a, b)| {
                a.id == b.id
                    && (a.from, a.to) == (b.from, b.to)
                    && std::mem::discriminant(&a.kind) == std::mem::discriminant(&b.kind)
            });
        if !(same_nodes && same_links) {
            return Err(ModelError::new(
                &network.name,
                "coefficients",
                "must be the simulated network's nodes and links, each with its id, ends and type",
            ));
        }
        self.solver = Solver::with_options(&network, *self.solver.options());
        // A junction without an emitter now discharges nothing through one.
        for (q, node) in self.state.emitter_flows.iter_mut().zip(&network.nodes) {
            if node.emitter() == 0.0 {
                *q = 0.0;
            }
        }
        self.network = network;
        Ok(())
    }

    /// Apply a command written as `ID.QUANTITY=VALUE`.
    pub fn apply_setting(&mut self, spec: &str) -> Result<(), ModelError> {
        self.network.apply_setting(&mut self.commands, spec)
    }

    /// The position the actuator of link `k` moves toward.
    fn target(&self, k: usize) -> f64 {
        self.network.links[k].actuator_target(self.commands[k])
    }

    /// Advance one physics step: actuators move, then one implicit solve. On failure the state
    /// stays at the start of the step.
    pub fn step(&mut self) -> Result<SolveStats, SolveError> {
        self.saved_actual.copy_from_slice(&self.actual);
        self.saved_state.clone_from(&self.state);
        for k in 0..self.actual.len() {
            if let Some(actuator) = self.network.links[k].actuator() {
                self.actual[k] = actuator.advance(self.actual[k], self.target(k), self.dt);
            }
        }
        self.previous_flows.copy_from_slice(&self.state.flows);
        // First guess q ≈ 2 q(t) − q(t − dt) (linear extrapolation; a one-way link not below 0):
        // the flows change smoothly between steps, and the guess saves about one Newton
        // iteration against starting from q(t).
        let extrapolated = self.older_flows.is_some();
        if let Some(older) = &self.older_flows {
            for (k, link) in self.network.links.iter().enumerate() {
                let guess = 2.0 * self.previous_flows[k] - older[k];
                self.state.flows[k] = if link.one_way { guess.max(0.0) } else { guess };
            }
        }
        let mut solved =
            self.solver.solve_step(&self.network, &self.actual, self.dt, &self.previous_flows, &mut self.state);
        // Where Newton does not converge (a pump at the fold of its curve near zero flow, after
        // an abrupt command, can swing between its statuses: `fluidmas soak` found such steps),
        // the step is solved again from q(t), then as 2, 4 and 8 implicit sub-steps with the
        // actuators where this step puts them, as a DAE integrator cuts its step: a shorter
        // step weighs the water column's inertance I/Δt more, and Newton converges sooner.
        for parts in [1, 2, 4, 8] {
            if !matches!(solved, Err(SolveError::NotConverged { .. })) || (parts == 1 && !extrapolated) {
                continue;
            }
            self.state.clone_from(&self.saved_state);
            solved = self.solve_in_parts(parts);
        }
        match solved {
            Ok(stats) => {
                match &mut self.older_flows {
                    Some(older) => older.copy_from_slice(&self.previous_flows),
                    None => self.older_flows = Some(self.previous_flows.clone()),
                }
                self.steps += 1;
                self.time = self.steps as f64 * self.dt;
                self.last_stats = stats;
                Ok(stats)
            }
            Err(e) => {
                self.actual.copy_from_slice(&self.saved_actual);
                self.state.clone_from(&self.saved_state);
                Err(e)
            }
        }
    }

    /// The step from the state at its start, q(t) = `previous_flows`, as `parts` implicit-Euler
    /// sub-steps of dt / `parts` at the actuators' present positions; the statistics are the
    /// last sub-step's, its iterations those of all together.
    fn solve_in_parts(&mut self, parts: u32) -> Result<SolveStats, SolveError> {
        let h = self.dt / f64::from(parts);
        let mut start = self.previous_flows.clone();
        let mut iterations = 0;
        let mut stats = SolveStats { iterations: 0, residual: 0.0 };
        for _ in 0..parts {
            stats = self.solver.solve_step(&self.network, &self.actual, h, &start, &mut self.state)?;
            iterations += stats.iterations;
            start.copy_from_slice(&self.state.flows);
        }
        Ok(SolveStats { iterations, ..stats })
    }

    /// Step until `duration` (s) more has passed (rounded to whole steps).
    pub fn advance(&mut self, duration: f64) -> Result<(), SolveError> {
        for _ in 0..steps_in(duration, self.dt) {
            self.step()?;
        }
        Ok(())
    }

    /// The current state in reporting units.
    pub fn report(&self) -> Report {
        Report::new(&self.network, &self.actual, &self.state, self.last_stats)
    }
}

/// The whole physics steps of `dt` (s) in `duration` (s), rounded; 0 for a negative duration.
pub(crate) fn steps_in(duration: f64, dt: f64) -> u64 {
    (duration / dt).round().max(0.0) as u64
}

/// Why a simulation could not start or go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulationError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Solve(#[from] SolveError),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::file::parse_network;
    use crate::units::{BAR_PER_METRE, pipe_inertance};
    use std::path::Path;

    fn booster() -> Network {
        crate::booster_station()
    }

    fn command(sim: &mut Simulator, specs: &[&str]) {
        for s in specs {
            sim.apply_setting(s).unwrap();
        }
    }

    #[test]
    fn rigid_water_column_accelerates_as_tanh() {
        // I dQ/dt = ΔH − L Q²  ⇒  Q(t) = Q∞ tanh(t √(ΔH L) / I), Q∞ = √(ΔH / L).
        let n = parse_network(
            r#"name = "column"
[[nodes]]
id = "high"
type = "reservoir"
elevation = 10.0
[[nodes]]
id = "j"
type = "junction"
elevation = 0.0
[[nodes]]
id = "out"
type = "outlet"
elevation = 0.0
[[links]]
id = "pipe"
type = "pipe"
from = "high"
to = "j"
resistance = 0.02
length = 20.0
area = 4.91e-4
[[links]]
id = "valve"
type = "valve"
from = "j"
to = "out"
kvs = 5.0
opening = 0.0
"#,
            Path::new("column.toml"),
        )
        .unwrap();
        let dt = 1e-3;
        let mut sim = Simulator::new(n, dt).unwrap();
        assert!(sim.state().flows.iter().all(|q| q.abs() < 1e-9));
        sim.apply_setting("valve.opening=1").unwrap();
        let dh = 10.0 * BAR_PER_METRE;
        let l_total = 0.02 + 1.0 / 25.0;
        let i = pipe_inertance(20.0, 4.91e-4);
        let q_inf = (dh / l_total).sqrt();
        for _ in 0..4 {
            sim.advance(0.05).unwrap();
            let exact = q_inf * (sim.time() * (dh * l_total).sqrt() / i).tanh();
            let q = sim.state().flows[0];
            assert!((q - exact).abs() < 0.005 * q_inf, "t = {}: {q} vs {exact}", sim.time());
        }
        sim.advance(10.0).unwrap();
        // settled to the steady state, to the solver tolerance (1e-9 bar ⇒ ~1e-9 m³/h here)
        assert!((sim.state().flows[0] - q_inf).abs() < 1e-8 * q_inf, "{} vs {q_inf}", sim.state().flows[0]);
    }

    #[test]
    fn settles_to_the_steady_state_after_a_step_in_commands() {
        let mut sim = Simulator::new(booster(), DEFAULT_DT).unwrap();
        command(
            &mut sim,
            &["pump1.speed=0.8", "pump2.speed=0.6", "valve1.opening=0.3", "valve2.opening=0.7", "valve4.opening=0.5"],
        );
        sim.advance(30.0).unwrap();
        let net = sim.network().clone();
        let mut steady = HydraulicState::cold(&net);
        Solver::new(&net).solve_steady(&net, sim.actual_settings(), &mut steady).unwrap();
        for (a, c) in sim.actual_settings().iter().zip(sim.commands()) {
            assert!((a - c).abs() < 1e-12, "actuators have arrived");
        }
        for (k, (&a, &b)) in sim.state().flows.iter().zip(&steady.flows).enumerate() {
            assert!((a - b).abs() <= 1e-6 * b.abs().max(1e-3), "{}: {a} vs {b}", net.links[k].id);
        }
    }

    #[test]
    fn stays_bounded_for_steps_from_a_millisecond_to_a_second() {
        for dt in [0.001, 0.01, 0.025, 0.1, 0.5, 1.0] {
            let mut sim = Simulator::new(booster(), dt).unwrap();
            command(&mut sim, &["pump1.speed=0", "valve3.opening=0", "valve5.opening=0.2"]);
            sim.advance(10.0).unwrap();
            command(&mut sim, &["pump1.speed=1", "pump2.speed=0.4", "valve1.opening=0", "valve3.opening=1"]);
            for _ in 0..(20.0 / dt) as usize {
                sim.step().unwrap_or_else(|e| panic!("dt = {dt}: {e}"));
                let s = sim.state();
                assert!(s.flows.iter().chain(&s.heads).all(|x| x.is_finite() && x.abs() < 20.0), "dt = {dt}");
            }
            let net = sim.network().clone();
            let mut steady = HydraulicState::cold(&net);
            Solver::new(&net).solve_steady(&net, sim.actual_settings(), &mut steady).unwrap();
            for (a, b) in sim.state().flows.iter().zip(&steady.flows) {
                assert!((a - b).abs() < 1e-6, "dt = {dt}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn pump_speed_follows_its_rate_limited_lag() {
        let net = booster();
        let mut settings = net.initial_settings();
        let p1 = net.link("pump1").unwrap();
        let p2 = net.link("pump2").unwrap();
        settings[p1] = 0.0;
        settings[p2] = 0.0;
        let mut sim = Simulator::with_settings(net, &settings, DEFAULT_DT).unwrap();
        // Both pumps stopped and every outlet above the tank: nothing flows.
        assert!(sim.state().flows.iter().all(|q| q.abs() < 1e-9), "{:?}", sim.state().flows);
        sim.apply_setting("pump1.speed=1").unwrap();
        sim.advance(0.5).unwrap();
        // rate limit 1/s: at most 0.5 after 0.5 s, and the lag alone would give 1 − e^{−1} = 0.63
        let n = sim.actual_settings()[p1];
        assert!(n <= 0.5 + 1e-12 && n > 0.45, "{n}");
        sim.advance(10.0).unwrap();
        assert!((sim.actual_settings()[p1] - 1.0).abs() < 1e-6);
        assert!(sim.state().flows[p1] > 5.0);
    }

    #[test]
    fn setting_after_predicts_the_simulators_actuators_and_command_reaching_inverts_it() {
        let net = booster();
        let (p1, v5) = (net.link("pump1").unwrap(), net.link("valve5").unwrap());
        let mut sim = Simulator::new(net.clone(), DEFAULT_DT).unwrap();
        let start = sim.actual_settings().to_vec();
        sim.apply_setting("pump1.speed=0.45").unwrap();
        sim.apply_setting("valve5.opening=0.8").unwrap();
        sim.advance(0.5).unwrap();
        for (link, command) in [(p1, 0.45), (v5, 0.8)] {
            let predicted = net.links[link].setting_after(start[link], command, 0.5, DEFAULT_DT);
            assert_eq!(predicted, sim.actual_settings()[link], "{}", net.links[link].id);
        }
        // The pump from rest: the rate limit (1/s) allows 0.5 in 0.5 s; the lag alone, from
        // 0 to 0.4 (n_min), 0.4 (1 − e^{−1}) = 0.2528.
        let pump = &net.links[p1];
        let range = (0.4, 1.0);
        assert!((pump.setting_after(0.0, 0.4, 0.5, DEFAULT_DT) - 0.2528).abs() < 2e-3);
        for target in [0.3, 0.45] {
            let c = pump.command_reaching(0.0, target, range, 0.5, DEFAULT_DT);
            assert!((pump.setting_after(0.0, c, 0.5, DEFAULT_DT) - target).abs() < 1e-9, "{target}: {c}");
            assert!(c > target, "a lag is led by its command: {c} for {target}");
        }
        // Out of reach: the end of the range that comes nearest (the rate limit holds it at 0.5).
        assert_eq!(pump.command_reaching(0.0, 0.9, range, 0.5, DEFAULT_DT), 1.0);
        // Down: 0.7 is led by a command below it; 0.6 is out of reach (n_min = 0.4 gets to
        // 1 − 0.6 (1 − e^{−1}) = 0.62).
        let c = pump.command_reaching(1.0, 0.7, range, 0.5, DEFAULT_DT);
        assert!((pump.setting_after(1.0, c, 0.5, DEFAULT_DT) - 0.7).abs() < 1e-9, "{c}");
        assert!(c < 0.7, "{c}");
        assert_eq!(pump.command_reaching(1.0, 0.6, range, 0.5, DEFAULT_DT), 0.4);
        // Without a time to move in, the actuator is taken to be at its target.
        assert_eq!(pump.setting_after(0.0, 0.7, 0.5, 0.0), 0.7);
        assert_eq!(pump.setting_after(0.0, 0.7, f64::NAN, DEFAULT_DT), 0.7);
        // Held where it is, an actuator is commanded where it is.
        let valve = &net.links[v5];
        assert!((valve.command_reaching(0.7, 0.7, (0.0, 1.0), 0.5, DEFAULT_DT) - 0.7).abs() < 1e-12);
    }

    #[test]
    fn new_coefficients_take_effect_and_another_network_is_refused() {
        use crate::network::{LinkKind, NodeKind};
        let net = booster();
        let (p2, v5) = (net.link("pump2").unwrap(), net.link("valve5").unwrap());
        let mut sim = Simulator::new(net.clone(), DEFAULT_DT).unwrap();
        command(&mut sim, &["pump2.speed=1", "valve5.opening=1"]);
        sim.advance(20.0).unwrap();
        let q_before = sim.state().flows[v5];
        let mut weak = net.clone();
        let LinkKind::Pump(pump) = &mut weak.links[p2].kind else { panic!("pump2 is a pump") };
        let shutoff = pump.shutoff_head(1.0);
        pump.scale_head(0.5);
        assert!((pump.shutoff_head(1.0) - 0.5 * shutoff).abs() < 1e-15);
        sim.set_coefficients(weak).unwrap();
        sim.advance(20.0).unwrap();
        assert!(sim.state().flows[v5] < 0.9 * q_before, "{} vs {q_before}", sim.state().flows[v5]);
        // A leak (emitter) at a junction draws water the solver now balances.
        let mut leaking = net.clone();
        let j = leaking.nodes.iter().position(|n| matches!(n.kind, NodeKind::Junction { .. })).unwrap();
        leaking.nodes[j].kind = NodeKind::Junction { demand: 0.0, emitter: 1.0 };
        sim.set_coefficients(leaking).unwrap();
        sim.advance(5.0).unwrap();
        assert!(sim.state().emitter_flows[j] > 0.0, "{:?}", sim.state().emitter_flows);
        assert!(sim.state().mass_imbalance(sim.network()) < 1e-6, "{}", sim.state().mass_imbalance(sim.network()));
        sim.set_coefficients(net.clone()).unwrap();
        sim.advance(1.0).unwrap();
        assert_eq!(sim.state().emitter_flows[j], 0.0, "repaired");
        assert!(sim.state().mass_imbalance(sim.network()) < 1e-6, "{}", sim.state().mass_imbalance(sim.network()));
        let mut other = net.clone();
        other.links.swap(p2, v5);
        assert_eq!(sim.set_coefficients(other).unwrap_err().field, "coefficients");
    }

    #[test]
    fn a_command_below_n_min_stops_the_drive_and_bad_commands_are_rejected() {
        let mut sim = Simulator::new(booster(), DEFAULT_DT).unwrap();
        sim.apply_setting("pump2.speed=0.3").unwrap();
        sim.advance(20.0).unwrap();
        let p2 = sim.network().link("pump2").unwrap();
        assert!(sim.actual_settings()[p2] < 1e-12, "the drive runs down to a stop");
        for bad in ["pump2.speed=1.5", "pump2.speed=-0.1", "valve1.opening=NaN", "valve1.speed=0.5", "nope.speed=1"] {
            let err = sim.apply_setting(bad).unwrap_err();
            assert!(!err.to_string().is_empty(), "{bad}");
        }
        let err = sim.apply_setting("valve1.opening=2").unwrap_err();
        assert_eq!((err.component.as_str(), err.field.as_str()), ("valve1", "opening"));
        assert!(Simulator::new(booster(), 0.0).is_err());
        assert!(Simulator::new(booster(), f64::NAN).is_err());
    }

    /// A step that `fluidmas soak data/networks/booster_station.toml --seed 1` found at period
    /// 217,698: pump 1 running down through 0.22 (its command below n_min), barely lifting
    /// 0.0017 m³/h through valve 1 at 1 % open. One implicit step of 0.025 s does not converge
    /// from the state at its start; the step in two halves does, and `step` takes it so.
    #[test]
    fn a_step_newton_cannot_take_whole_is_taken_in_parts() {
        use crate::solver::LinkStatus::{Closed, Open};
        let settings = [
            0.21560218266930734,
            1.0,
            1.0,
            1.0,
            0.20544586634977874,
            1.0,
            1.0,
            0.010931283551215351,
            1.0,
            0.10424849052107357,
            1.0,
            0.37778802346808443,
            1.0,
            0.1847205561548205,
            1.0,
            0.9157158058255834,
            1.0,
        ];
        let state = HydraulicState {
            heads: vec![
                0.0,
                0.041055452944793576,
                0.04120734620819386,
                0.04120734620816201,
                0.04120734620815086,
                0.19214658813981048,
                0.19214658813981048,
                0.19214658813981048,
                0.039161661243089035,
                0.039161520000000005,
                0.04120734620772909,
                0.08811342000000001,
                0.04120734620771777,
                0.13706532000000002,
                0.19214658813981048,
                0.21538836000000006,
                0.19214658813981048,
                0.29371140000000007,
            ],
            flows: vec![
                0.0016807325131935613,
                0.0016807325131862187,
                8.493348727907544e-14,
                8.413644231768512e-14,
                0.0,
                -1.1892763549475297e-16,
                1.1122160919410679e-13,
                0.001680732513101516,
                0.001680732513106416,
                3.494596094693978e-14,
                0.0,
                7.838617347936844e-15,
                0.0,
                -1.0546246451476444e-13,
                0.0,
                1.3223083155365059e-14,
                0.0,
            ],
            status: vec![
                Open, Open, Open, Open, Closed, Open, Open, Open, Open, Open, Closed, Open, Closed, Open, Closed, Open,
                Closed,
            ],
            demands: vec![0.0; 18],
            emitter_flows: vec![0.0; 18],
        };
        let net = booster();
        let whole = Solver::new(&net).solve_step(&net, &settings, DEFAULT_DT, &state.flows, &mut state.clone());
        assert!(matches!(whole, Err(SolveError::NotConverged { .. })), "{whole:?}");
        let mut sim = Simulator::new(net, DEFAULT_DT).unwrap();
        sim.actual.copy_from_slice(&settings);
        sim.previous_flows.copy_from_slice(&state.flows);
        sim.state = state;
        let parts = sim.solve_in_parts(2).unwrap();
        assert!(parts.residual < 1e-9, "{parts:?}");
        assert!(sim.state().mass_imbalance(sim.network()) < 1e-9);
        // Pump 1 stops lifting: no flow through it, nor through valve 1.
        assert!(sim.state().flows[0].abs() < 1e-9 && sim.state().flows[7].abs() < 1e-9, "{:?}", sim.state().flows);
    }

    /// On a generated 20-zone building (20 pumps, 80 valves) whose consumers draw a trickle,
    /// every valve's command swings between 0 and 2.6·10⁻⁶ every 4 steps, as the valve-flow
    /// loops do on the 200-zone building: the actual openings cross
    /// [`crate::components::Valve::MIN_OPENING`], so valves close and open again step after
    /// step. A reopened valve starts at the flow its head difference drives, and no step takes
    /// more than 6 trials (from zero flow, or from an extrapolated guess run backwards: mean
    /// 4.72, most 9; on the 200-zone building up to 20). Each step ends where a solve from the
    /// previous step's own flows ends, to the solver's tolerances.
    #[test]
    fn valves_closing_and_reopening_at_their_least_opening_take_few_trials() {
        let net = crate::generate::building(&crate::generate::BuildingSpec::new(20, 4, 1)).unwrap();
        let valves: Vec<usize> = net.valves().map(|(k, _)| k).collect();
        let mut settings = net.initial_settings();
        for &k in &valves {
            settings[k] = 2e-6;
        }
        let mut sim = Simulator::with_settings(net.clone(), &settings, DEFAULT_DT).unwrap();
        let (mut trials, mut most, mut reopened) = (0, 0, 0);
        let steps = 200;
        for step in 0..steps {
            if step % 4 == 0 {
                for (i, &k) in valves.iter().enumerate() {
                    let open = (step / 4 + i) % 2 == 0;
                    sim.set_command(k, Quantity::Opening, if open { 2.6e-6 } else { 0.0 }).unwrap();
                }
            }
            let closed: Vec<bool> = valves.iter().map(|&k| sim.state().flows[k] == 0.0).collect();
            let mut again = sim.solver.clone();
            let (start, previous) = (sim.state().clone(), sim.state().flows.clone());
            let stats = sim.step().unwrap();
            reopened += valves.iter().zip(&closed).filter(|&(&k, &c)| c && sim.state().flows[k] > 0.0).count();
            trials += stats.iterations;
            most = most.max(stats.iterations);
            // The same step from the previous flows (no extrapolation): the same end.
            let mut check = start;
            again.solve_step(&net, sim.actual_settings(), DEFAULT_DT, &previous, &mut check).unwrap();
            assert_eq!(check.status, sim.state().status, "step {step}");
            for (a, b) in check.flows.iter().zip(&sim.state().flows) {
                assert!((a - b).abs() < 1e-9, "step {step}: flows {a} and {b}");
            }
            for (a, b) in check.heads.iter().zip(&sim.state().heads) {
                assert!((a - b).abs() < 1e-7, "step {step}: heads {a} and {b}");
            }
        }
        let mean = trials as f64 / steps as f64;
        eprintln!("{reopened} reopenings; trials per step: mean {mean:.2}, most {most}");
        assert!(reopened >= 1000, "{reopened} valves reopened");
        assert!(mean < 4.2 && most <= 6, "mean {mean}, most {most}");
    }

    /// A restarted simulator runs as a new one, bit for bit: on the booster station and on a
    /// generated district (a ring main, 2 buildings of 2 zones), each with its pumps stopped in
    /// the first run (statuses that a solve leaves behind), and on another network (set up anew).
    #[test]
    fn a_restarted_simulator_runs_as_a_new_one_bit_for_bit() {
        let spec = crate::generate::BuildingSpec::new(2, 2, 1);
        let district = crate::generate::district(2, &spec).unwrap();
        let run = |sim: &mut Simulator, net: &Network, scale: f64| {
            let mut states = Vec::new();
            for step in 0..30 {
                for (k, link) in net.links.iter().enumerate() {
                    if let Some(q) = link.kind.settable() {
                        let value = (scale * (0.3 + 0.7 * ((step * 7 + k * 3) % 11) as f64 / 10.0)).min(1.0);
                        sim.set_command(k, q, value).unwrap();
                    }
                }
                sim.step().unwrap();
                states.push(sim.state().clone());
            }
            states
        };
        for net in [booster(), district] {
            let first: Vec<f64> =
                net.links.iter().map(|l| if l.kind.settable().is_some() { 0.0 } else { 1.0 }).collect();
            let mut reused = Simulator::with_settings(net.clone(), &first, DEFAULT_DT).unwrap();
            run(&mut reused, &net, 0.0);
            let second = net.initial_settings();
            reused.restart(&net, &second).unwrap();
            let mut fresh = Simulator::with_settings(net.clone(), &second, DEFAULT_DT).unwrap();
            assert_eq!((reused.state(), reused.time(), reused.steps()), (fresh.state(), 0.0, 0), "{}", net.name);
            assert_eq!(run(&mut reused, &net, 1.0), run(&mut fresh, &net, 1.0), "{}", net.name);
        }
        let mut sim = Simulator::new(booster(), DEFAULT_DT).unwrap();
        let chain = crate::generate::booster_chain(3, 2, 1.0);
        sim.restart(&chain, &chain.initial_settings()).unwrap();
        let fresh = Simulator::new(chain.clone(), DEFAULT_DT).unwrap();
        assert_eq!((sim.network(), sim.state()), (fresh.network(), fresh.state()), "another network");
        assert!(sim.restart(&chain, &[1.0]).is_err(), "one setting per link");
    }
}
