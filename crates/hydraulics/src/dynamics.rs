//! The dynamic simulator: the network's rigid-water-column dynamics stepped implicitly by the
//! same GGA solver (one Newton solve per step), with first-order, rate-limited actuators for
//! pump speed and valve opening (DESIGN.md §2).
//!
//! Use: set commands, [`Simulator::step`], read the state. Commands are what a controller asks
//! for; actual speeds and openings follow them through the actuator lags.

use crate::error::{ModelError, SolveError};
use crate::network::{LinkKind, Network, Quantity};
use crate::report::Report;
use crate::solver::{HydraulicState, SolveStats, Solver};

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
            return Err(ModelError::new("simulation", "dt", format!("must be a positive time step (s), got {dt}")).into());
        }
        if commands.len() != network.links.len() {
            return Err(ModelError::new("simulation", "settings", "need one setting per link").into());
        }
        let mut sim = Simulator {
            solver: Solver::new(&network),
            commands: commands.to_vec(),
            actual: vec![1.0; network.links.len()],
            state: HydraulicState::cold(&network),
            saved_actual: vec![1.0; network.links.len()],
            saved_state: HydraulicState::cold(&network),
            previous_flows: vec![0.0; network.links.len()],
            last_stats: SolveStats { iterations: 0, residual: 0.0 },
            time: 0.0,
            dt,
            steps: 0,
            network,
        };
        for k in 0..sim.commands.len() {
            if let Some(q) = sim.network.links[k].kind.settable() {
                sim.set_command(k, q, commands[k])?;
                sim.actual[k] = sim.target(k);
            }
        }
        sim.last_stats = sim.solver.solve_steady(&sim.network, &sim.actual, &mut sim.state)?;
        Ok(sim)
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

    /// Apply a command written as `ID.QUANTITY=VALUE`.
    pub fn apply_setting(&mut self, spec: &str) -> Result<(), ModelError> {
        self.network.apply_setting(&mut self.commands, spec)
    }

    /// The position the actuator of link `k` moves toward: the drive speed of a pump command
    /// (0 below n_min), the commanded opening of a valve.
    fn target(&self, k: usize) -> f64 {
        match &self.network.links[k].kind {
            LinkKind::Pump(p) => p.drive_speed(self.commands[k]),
            _ => self.commands[k],
        }
    }

    /// Advance one physics step: actuators move, then one implicit solve. On failure the state
    /// stays at the start of the step.
    pub fn step(&mut self) -> Result<SolveStats, SolveError> {
        self.saved_actual.copy_from_slice(&self.actual);
        self.saved_state.clone_from(&self.state);
        for k in 0..self.actual.len() {
            let actuator = match &self.network.links[k].kind {
                LinkKind::Pump(p) => p.actuator,
                LinkKind::Valve(v) => v.actuator,
                _ => continue,
            };
            self.actual[k] = actuator.advance(self.actual[k], self.target(k), self.dt);
        }
        self.previous_flows.copy_from_slice(&self.state.flows);
        match self.solver.solve_step(&self.network, &self.actual, self.dt, &self.previous_flows, &mut self.state) {
            Ok(stats) => {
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

    /// Step until `duration` (s) more has passed (rounded to whole steps).
    pub fn advance(&mut self, duration: f64) -> Result<(), SolveError> {
        let steps = (duration / self.dt).round().max(0.0) as u64;
        for _ in 0..steps {
            self.step()?;
        }
        Ok(())
    }

    /// The current state in reporting units.
    pub fn report(&self) -> Report {
        Report::new(&self.network, &self.actual, &self.state, self.last_stats)
    }
}

/// Why a simulation could not start or go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulationError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Solve(#[from] SolveError),
}
