//! The multi-agent environment of MADRL (paper §2.3.2) over the dynamic simulator: one agent
//! per pump and valve, discrete actions ([`ActionLevels`]), observations assembled over the
//! message bus ([`Exchange`]), the global reward r = −c_global, and the training profile —
//! episodes of 4 s with every valve's demand drawn from U(0, Q_max) and held 0.5 s.
//!
//! One step = one control period (0.5 s): the agents' commands are set, the plant advances
//! `control_period / dt` physics steps, and the reward is −Σ_i c_i (paper Eq. 3, 4, with
//! [`Agents::costs`]) at the end of the period against the demands that were in force during it.
//! An episode starts at the steady state of random action levels, so that the policy learns to
//! act from any state; its end is a time limit, not a terminal state.
//!
//! Each episode has a bus of its own, its clock at 0 s at the reset: communication disruptions
//! ([`MultiAgentEnv::with_disruptions`]) act at times into the episode, and the bus's counts are
//! the episode's. Besides the discrete actions of [`Task::step`], [`MultiAgentEnv::step_commands`]
//! takes each agent's speed or opening directly (continuous actions). Technical faults
//! ([`MultiAgentEnv::with_faults`], [`EnvFaults`]) act at times into the episode too.

pub mod actions;
pub mod error;
pub mod exchange;
pub mod faults;

use agents::{Action, Agents, Bus, CostWeights, Disruption, LocalGains, LocalLoops, Observation, Topology};
use hydraulics::{Network, Quantity, Simulator};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use actions::{ActionLevels, FactorSpans};
pub use error::EnvError;
pub use exchange::{Exchange, ObservationSet};
pub use faults::EnvFaults;

/// Settings of the environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvConfig {
    pub observation: ObservationSet,
    /// Action levels M per agent.
    pub levels: usize,
    /// Episode length (s).
    pub episode: f64,
    /// Each random demand is held this long (s).
    pub hold: f64,
    /// Time between decisions (s).
    pub control_period: f64,
    /// Physics step (s).
    pub dt: f64,
    /// Demands are drawn from U(0, max_demand) (m³/h).
    pub max_demand: f64,
    /// How the demands of an episode vary: 0 — each drawn anew from U(0, `max_demand`) every
    /// `hold` seconds (the paper's training profile); w > 0 — day-like, slowly varying
    /// demands ([`day_like_demands`]): a random walk with steps U(−w, w) (m³/h) every `hold`.
    pub walk: f64,
    /// Action space: 0 — M levels (the paper's); δ > 0 — M Δ-actions with smallest step δ
    /// ([`ActionLevels::delta`]).
    pub delta: f64,
    /// Action space: set points of the agents' local loops ([`ActionLevels::set_points`])
    /// instead of levels (not with δ > 0).
    pub set_points: bool,
    /// With `set_points`: the pumps' set points are proportional pressure curves
    /// ([`ActionLevels::pressure_curves`]), given to [`MultiAgentEnv::with_pump_curves`]
    /// (which builds such an environment; [`MultiAgentEnv::new`] refuses it).
    pub pump_curves: bool,
    /// Reward shaping (training only; the reported cost stays the paper's): the reward is
    /// r = −(Σ_i c_i + W·Σ_valves |Q_i − d_i|) (Q, d in m³/h), W this weight (0: the paper's
    /// r = −Σ_i c_i).
    pub deviation_weight: f64,
    /// With `set_points`: the spans of the valves' factors and the pumps' curve gains
    /// ([`FactorSpans`]; default ½, factors 0.5 … 1.5).
    pub spans: FactorSpans,
    /// The local loops that set points act through, run every `local.period` as the runner
    /// runs them (a scenario's `[local]`; the default is the scenarios' default).
    pub local: LocalGains,
    pub weights: CostWeights,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            observation: ObservationSet::Partial,
            levels: 10,
            episode: 4.0,
            hold: 0.5,
            control_period: 0.5,
            dt: hydraulics::DEFAULT_DT,
            max_demand: 0.8,
            walk: 0.0,
            delta: 0.0,
            set_points: false,
            pump_curves: false,
            deviation_weight: 0.0,
            spans: FactorSpans::default(),
            local: LocalGains::default(),
            weights: CostWeights::default(),
        }
    }
}

/// What one step of a task returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// The global reward, shared by every agent.
    pub reward: f64,
    /// The episode is over (reset before stepping again).
    pub done: bool,
    /// The episode ended in a terminal state (no value beyond it); a time limit is not one.
    pub terminal: bool,
}

/// A cooperative multi-agent task with M discrete actions per agent: the environment API that
/// [`crate::maac`] trains on; [`MultiAgentEnv`] is the plant's.
pub trait Task: Send {
    fn agents(&self) -> usize;
    /// Length of each agent's observation vector.
    fn obs_dim(&self) -> usize;
    /// Actions per agent.
    fn actions(&self) -> usize;
    /// Start an episode; every random choice drawn from `seed`.
    fn reset(&mut self, seed: u64) -> Result<(), EnvError>;
    /// Every agent's observation vector, agent after agent.
    fn observations(&self) -> &[f32];
    /// One step with one action per agent.
    fn step(&mut self, actions: &[usize]) -> Result<Outcome, EnvError>;
}

/// Random demands of one or more training episodes: `rows` rows of one demand per valve, each
/// drawn from U(0, `max_demand`) (m³/h). The training profile and the environment both draw
/// here.
pub fn training_demands(valves: usize, rows: usize, max_demand: f64, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    (0..rows).map(|_| (0..valves).map(|_| max_demand * rng.random::<f64>()).collect()).collect()
}

/// Day-like demands of one episode: `rows` rows of one demand per valve (m³/h), slowly
/// varying as on a day profile. A common level L ~ U(0, `max_demand`) is drawn, each valve starts
/// at d_j = L·(1 + 0.4·(u_j − ½)), u_j ~ U(0, 1) (the day's zones differ by about ±20 %), and
/// every row moves each demand by a step from U(−`walk`, `walk`), clamped to [0, `max_demand`].
/// On `data/profiles/day30min.csv` a demand moves by 0.01 m³/h per 0.5 s on average (0.05 at
/// most): `walk` = 0.02 m³/h with `hold` = 0.5 s has the same mean step.
pub fn day_like_demands(valves: usize, rows: usize, max_demand: f64, walk: f64, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let level = max_demand * rng.random::<f64>();
    let mut demand: Vec<f64> =
        (0..valves).map(|_| (level * (1.0 + 0.4 * (rng.random::<f64>() - 0.5))).min(max_demand)).collect();
    let mut out = Vec::with_capacity(rows);
    for _ in 0..rows {
        out.push(demand.clone());
        for d in &mut demand {
            *d = (*d + walk * (2.0 * rng.random::<f64>() - 1.0)).clamp(0.0, max_demand);
        }
    }
    out
}

/// The environment: one plant, its agents, their bus.
#[derive(Debug, Clone)]
pub struct MultiAgentEnv {
    config: EnvConfig,
    network: Network,
    agents: Agents,
    levels: ActionLevels,
    quantities: Vec<Quantity>,
    exchange: Exchange,
    ids: Vec<String>,
    /// Disruptions of every episode's bus, at times into the episode (s).
    disruptions: Vec<Disruption>,
    /// Technical faults of every episode (none: the intact plant).
    faults: Option<Box<dyn EnvFaults>>,
    bus: Bus,
    sim: Simulator,
    /// Demand rows of the episode, one every `hold` seconds, one per valve.
    rows: Vec<Vec<f64>>,
    /// Demand column of each agent (`None` for pumps).
    column: Vec<Option<usize>>,
    demands: Vec<f64>,
    observed: Vec<Observation>,
    /// What the sensors read (the faulted `observed`; unused without faults).
    sensed: Vec<Observation>,
    costs: Vec<f64>,
    /// The commands of the last step (at a reset: the start's), one per agent: what Δ-actions
    /// change.
    commands: Vec<f64>,
    /// The agents' local loops (set-point actions), restarted at every reset.
    loops: LocalLoops,
    /// Each agent's action for its local loop this period (set-point actions).
    actions: Vec<Action>,
    /// What the local loops sense at each local period (set-point actions).
    local_sensed: Vec<Observation>,
    /// Physics steps per local period.
    local_every: usize,
    substeps: usize,
    steps_per_episode: usize,
    step: usize,
}

impl MultiAgentEnv {
    /// The environment of `config` on `network` (not for pump curves: see
    /// [`MultiAgentEnv::with_pump_curves`]).
    pub fn new(network: Network, config: EnvConfig) -> Result<Self, EnvError> {
        Self::build(network, config, None)
    }

    /// The environment of `config` (`set_points` and `pump_curves` set) on `network`, the pumps'
    /// set points the pressure curves g_j·(Δp_0 + l_prop·Q) of `curves` ((Δp_0 bar, l_prop bar
    /// per m³/h) per pump in agent order, [`ActionLevels::pressure_curves`]).
    pub fn with_pump_curves(network: Network, config: EnvConfig, curves: &[(f64, f64)]) -> Result<Self, EnvError> {
        Self::build(network, config, Some(curves))
    }

    fn build(network: Network, config: EnvConfig, curves: Option<&[(f64, f64)]>) -> Result<Self, EnvError> {
        let bad = |field, value: f64, rule| EnvError::Config { field, value: value.to_string(), rule };
        let whole = |a: f64, b: f64| (a / b - (a / b).round()).abs() < 1e-9 && a / b >= 1.0 - 1e-9;
        if !(config.dt.is_finite() && config.dt > 0.0) {
            return Err(bad("dt", config.dt, "must be a positive time (s)"));
        }
        if !(config.control_period.is_finite() && whole(config.control_period, config.dt)) {
            return Err(bad("control_period", config.control_period, "must be a whole multiple of dt"));
        }
        if !(config.episode.is_finite() && whole(config.episode, config.control_period)) {
            return Err(bad("episode", config.episode, "must be a whole multiple of the control period"));
        }
        if !(config.hold.is_finite() && config.hold > 0.0) {
            return Err(bad("hold", config.hold, "must be a positive time (s)"));
        }
        if !(config.max_demand.is_finite() && config.max_demand >= 0.0) {
            return Err(bad("max_demand", config.max_demand, "must be a flow ≥ 0 (m³/h)"));
        }
        if !(config.walk.is_finite() && config.walk >= 0.0) {
            return Err(bad("walk", config.walk, "must be a flow step ≥ 0 (m³/h)"));
        }
        if !(config.deviation_weight.is_finite() && config.deviation_weight >= 0.0) {
            return Err(bad("deviation_weight", config.deviation_weight, "must be a weight ≥ 0"));
        }
        if config.pump_curves != curves.is_some() || (config.pump_curves && !config.set_points) {
            return Err(EnvError::Config {
                field: "pump_curves",
                value: config.pump_curves.to_string(),
                rule: "pump curves are set points (set_points) built with MultiAgentEnv::with_pump_curves",
            });
        }
        if config.set_points {
            if config.delta > 0.0 {
                return Err(bad("delta", config.delta, "set points and Δ-actions are two action spaces: pick one"));
            }
            let period = config.local.period;
            if !(period.is_finite() && whole(period, config.dt) && period <= config.control_period + 1e-12) {
                return Err(bad("local.period", period, "must be a whole multiple of dt, at most the control period"));
            }
            config.local.check().map_err(|e| EnvError::Config {
                field: "local",
                value: e.to_string(),
                rule: "gains",
            })?;
        }
        let agents = Agents::from_network(&network, &config.weights);
        if agents.len() < 2 {
            return Err(bad("agents", agents.len() as f64, "MADRL needs at least two agents (pumps and valves)"));
        }
        let levels = if let Some(curves) = curves {
            ActionLevels::pressure_curves(&network, &agents, config.levels, curves, config.spans)?
        } else if config.set_points {
            ActionLevels::set_points(&network, &agents, config.levels, config.spans)?
        } else if config.delta > 0.0 {
            ActionLevels::delta(&network, &agents, config.levels, config.delta)?
        } else {
            ActionLevels::new(&network, &agents, config.levels)?
        };
        let quantities =
            agents.list.iter().map(|a| network.links[a.link].kind.settable()).collect::<Option<Vec<_>>>().ok_or(
                EnvError::Config {
                    field: "agents",
                    value: "-".into(),
                    rule: "every agent must drive a pump or a valve",
                },
            )?;
        let mut column = Vec::with_capacity(agents.len());
        let mut valves = 0;
        for a in &agents.list {
            column.push((a.kind == agents::AgentKind::Valve).then(|| {
                valves += 1;
                valves - 1
            }));
        }
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let bus = Bus::new(&ids, Topology::AllToAll, &[], 0)?;
        let sim = Simulator::new(network.clone(), config.dt)?;
        let n = agents.len();
        let loops = LocalLoops::new(&network, &agents, config.local, &network.initial_settings());
        Ok(MultiAgentEnv {
            loops,
            actions: vec![Action::Hold; n],
            local_sensed: Vec::with_capacity(n),
            local_every: ((config.local.period / config.dt).round() as usize).max(1),
            exchange: Exchange::new(&agents, config.observation),
            substeps: (config.control_period / config.dt).round() as usize,
            steps_per_episode: (config.episode / config.control_period).round() as usize,
            config,
            network,
            levels,
            quantities,
            ids,
            disruptions: Vec::new(),
            faults: None,
            bus,
            sim,
            rows: Vec::new(),
            column,
            demands: vec![0.0; n],
            observed: Vec::with_capacity(n),
            sensed: Vec::with_capacity(n),
            costs: Vec::with_capacity(n),
            commands: vec![0.0; n],
            agents,
            step: 0,
        })
    }

    /// The environment with communication `disruptions` in every episode, at times into the
    /// episode (s); a disruption naming an address the bus does not know is refused.
    pub fn with_disruptions(mut self, disruptions: Vec<Disruption>) -> Result<Self, EnvError> {
        self.bus = Bus::new(&self.ids, Topology::AllToAll, &disruptions, 0)?;
        self.disruptions = disruptions;
        Ok(self)
    }

    /// The environment with technical `faults` acting in every episode, at times into the
    /// episode: on the demands, on what the agents observe, and on the plant before each physics
    /// step ([`EnvFaults`]); the reward keeps the plant's true values.
    pub fn with_faults(mut self, faults: Box<dyn EnvFaults>) -> Self {
        self.faults = Some(faults);
        self
    }

    pub fn agents(&self) -> &Agents {
        &self.agents
    }

    pub fn levels(&self) -> &ActionLevels {
        &self.levels
    }

    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// Time into the episode (s).
    pub fn time(&self) -> f64 {
        self.step as f64 * self.config.control_period
    }

    /// Each agent's demand now (m³/h, 0 for pumps).
    pub fn demands(&self) -> &[f64] {
        &self.demands
    }

    /// What each agent's link truly does at the end of the last step (or at the reset): what
    /// its sensors read without faults.
    pub fn observed(&self) -> &[Observation] {
        &self.observed
    }

    /// Replace the demands of the present episode (after [`Task::reset`]) with `rows`, one row
    /// every `hold` seconds from the episode's start, one demand per valve (m³/h) — e.g. a day
    /// profile, to run the environment through it; past the last row the last holds. A row of
    /// another length than the valves' count is refused.
    pub fn set_demand_rows(&mut self, rows: Vec<Vec<f64>>) -> Result<(), EnvError> {
        let valves = self.column.iter().flatten().count();
        if let Some(row) = rows.iter().find(|r| r.len() != valves) {
            return Err(EnvError::Config {
                field: "rows",
                value: format!("{} demands", row.len()),
                rule: "each row needs one demand per valve",
            });
        }
        if rows.is_empty() {
            return Err(EnvError::Config { field: "rows", value: "0".into(), rule: "need at least one row" });
        }
        self.rows = rows;
        self.fill_demands(self.time());
        self.exchange_observations();
        Ok(())
    }

    /// Each agent's cost c_i of the last step taken, whose sum is minus its reward (empty before
    /// any; a reset leaves it as it was).
    pub fn costs(&self) -> &[f64] {
        &self.costs
    }

    /// One control period with each agent's command given directly — a pump's relative speed
    /// (0, or n_min … n_max), a valve's opening (0 … 1) — instead of an action level; otherwise
    /// as [`Task::step`]. An out-of-range or NaN command is refused, naming the agent.
    pub fn step_commands(&mut self, commands: &[f64]) -> Result<Outcome, EnvError> {
        if commands.len() != self.agents.len() {
            return Err(EnvError::Actions { expected: self.agents.len(), got: commands.len() });
        }
        for (i, &u) in commands.iter().enumerate() {
            self.sim.set_command(self.agents.list[i].link, self.quantities[i], u)?;
        }
        // (from `step`, `commands` is the taken-out `self.commands`, which it puts back)
        if self.commands.len() == commands.len() {
            self.commands.copy_from_slice(commands);
        }
        if self.levels.is_set_points() {
            // the local loops continue from these commands when set points come back
            self.actions.clear();
            self.actions.extend(commands.iter().map(|&u| Action::Direct(u)));
            self.loops.set_actions(&self.actions);
        }
        self.advance(false)
    }

    /// Advance the plant one control period (each physics step after the plant's faults at its
    /// time), then reward and observe. Under the commands set, or — `local` — under the local
    /// loops, which every local period observe the plant (through the sensor faults) and set
    /// every agent's command, as the runner does.
    fn advance(&mut self, local: bool) -> Result<Outcome, EnvError> {
        let start = self.time();
        for k in 0..self.substeps {
            let t = start + k as f64 * self.config.dt;
            if local && k % self.local_every == 0 {
                self.agents.observe(&self.sim, &mut self.local_sensed);
                if let Some(faults) = &mut self.faults {
                    faults.sense(t, &mut self.local_sensed);
                }
                let commands = self.loops.step(&self.agents, &self.local_sensed);
                for ((a, &q), &u) in self.agents.list.iter().zip(&self.quantities).zip(commands) {
                    self.sim.set_command(a.link, q, u)?;
                }
                self.commands.copy_from_slice(commands);
            }
            if let Some(faults) = &mut self.faults {
                faults.plant(t, &mut self.sim)?;
            }
            self.sim.step().map_err(|error| EnvError::Solve { time: self.sim.time(), error })?;
        }
        self.agents.observe(&self.sim, &mut self.observed);
        self.agents.costs(&self.observed, &self.demands, &mut self.costs);
        let deviation: f64 = match self.config.deviation_weight {
            0.0 => 0.0,
            w => {
                let valves = self.agents.list.iter().zip(&self.observed).zip(&self.demands);
                w * valves
                    .filter(|((a, _), _)| a.kind == agents::AgentKind::Valve)
                    .map(|((_, o), d)| (o.flow - d).abs())
                    .sum::<f64>()
            }
        };
        let reward = -self.costs.iter().sum::<f64>() - deviation;
        self.step += 1;
        self.fill_demands(self.time());
        self.exchange_observations();
        Ok(Outcome { reward, done: self.step >= self.steps_per_episode, terminal: false })
    }

    /// The demands in force at `t`: each valve's row of the episode, scaled by the faults.
    fn fill_demands(&mut self, t: f64) {
        let k = ((t / self.config.hold + 1e-9).floor() as usize).min(self.rows.len().saturating_sub(1));
        for (d, c) in self.demands.iter_mut().zip(&self.column) {
            *d = c.map_or(0.0, |j| self.rows[k][j]);
        }
        if let Some(faults) = &mut self.faults {
            faults.demands(t, &mut self.demands);
        }
    }

    /// Exchange what the sensors read of the plant as observed (`observed`, faulted where
    /// faults act) over the bus.
    fn exchange_observations(&mut self) {
        let t = self.time();
        self.bus.set_time(t);
        let read = match &mut self.faults {
            Some(faults) => {
                self.sensed.clone_from(&self.observed);
                faults.sense(t, &mut self.sensed);
                &self.sensed
            }
            None => &self.observed,
        };
        self.exchange.exchange(read, &self.demands, &mut self.bus);
    }
}

impl Task for MultiAgentEnv {
    fn agents(&self) -> usize {
        self.agents.len()
    }

    fn obs_dim(&self) -> usize {
        self.exchange.dim()
    }

    fn actions(&self) -> usize {
        self.levels.levels()
    }

    fn observations(&self) -> &[f32] {
        self.exchange.observations()
    }

    /// A new episode: random demands, a random start, all drawn from `seed`.
    fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let valves = self.column.iter().flatten().count();
        let rows = (self.config.episode / self.config.hold).ceil() as usize + 1;
        let c = &self.config;
        self.rows = if c.walk > 0.0 {
            day_like_demands(valves, rows, c.max_demand, c.walk, &mut rng)
        } else {
            training_demands(valves, rows, c.max_demand, &mut rng)
        };
        let mut settings = self.network.initial_settings();
        for (i, a) in self.agents.list.iter().enumerate() {
            let level = rng.random_range(0..self.levels.levels());
            settings[a.link] = self.levels.command(i, level);
            self.commands[i] = settings[a.link];
        }
        self.bus = Bus::new(&self.ids, Topology::AllToAll, &self.disruptions, seed)?;
        self.sim.restart(&self.network, &settings)?;
        self.loops = LocalLoops::new(&self.network, &self.agents, self.config.local, &settings);
        self.step = 0;
        self.exchange.clear();
        if let Some(faults) = &mut self.faults {
            faults.reset(seed);
        }
        self.fill_demands(0.0);
        self.agents.observe(&self.sim, &mut self.observed);
        self.exchange_observations();
        Ok(())
    }

    /// One control period T: the commands of `actions` set, the plant advanced T, and the reward
    /// r = −Σ_i c_i(o_i(t + T), d_i(t)) — every agent's cost ([`Agents::costs`], paper Eq. 3, 4)
    /// on its observation at the end of the period and the demand in force during it, summed,
    /// not scaled and not averaged over the period.
    fn step(&mut self, actions: &[usize]) -> Result<Outcome, EnvError> {
        if actions.len() != self.agents.len() {
            return Err(EnvError::Actions { expected: self.agents.len(), got: actions.len() });
        }
        if self.levels.is_set_points() {
            for (i, &a) in actions.iter().enumerate() {
                self.actions[i] = self.levels.action(i, a, self.demands[i], self.commands[i]);
            }
            self.loops.set_actions(&self.actions);
            return self.advance(true);
        }
        let mut commands = std::mem::take(&mut self.commands);
        for (i, (u, &a)) in commands.iter_mut().zip(actions).enumerate() {
            *u = self.levels.next(i, a, *u);
        }
        let outcome = self.step_commands(&commands);
        self.commands = commands;
        outcome
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(set: ObservationSet) -> MultiAgentEnv {
        MultiAgentEnv::new(hydraulics::booster_station(), EnvConfig { observation: set, ..EnvConfig::default() })
            .unwrap()
    }

    #[test]
    fn an_episode_is_eight_steps_and_the_reward_is_minus_the_global_cost() {
        let mut e = env(ObservationSet::Partial);
        e.reset(3).unwrap();
        assert_eq!((Task::agents(&e), e.obs_dim(), e.actions()), (7, 4 + 5, 10));
        let mut n = 0;
        loop {
            let out = e.step(&[9, 9, 9, 9, 9, 9, 9]).unwrap();
            n += 1;
            assert!(out.reward < 0.0 && out.reward.is_finite());
            if out.done {
                break;
            }
        }
        assert_eq!(n, 8);
        // all open, both pumps full: the pumps cost ((P − P_min)/P_max)²·2 each
        let (obs, demands) = (&e.observed, &e.demands);
        let mut c = Vec::new();
        e.agents.costs(obs, demands, &mut c);
        assert!(c[0] > 0.5 && c[1] > 0.1, "{c:?}");
    }

    /// Both pumps slowed to a stop with valves open (found by independent PPO from Python): pump
    /// 1 at the fold of its curve, whose status checks opened and closed it until the time
    /// step gave up at t = 0.975 s; the simulator takes that step in parts now.
    #[test]
    fn a_pump_stopping_at_the_fold_of_its_curve_is_simulated() {
        let mut e = env(ObservationSet::Partial);
        e.reset(1_926_198_353).unwrap();
        e.step(&[2, 0, 0, 0, 4, 4, 3]).unwrap();
        let out = e.step(&[0, 0, 0, 4, 0, 1, 1]).unwrap();
        assert!(out.reward.is_finite() && out.reward < 0.0, "{out:?}");
    }

    #[test]
    fn the_reward_is_minus_the_sum_of_the_agents_costs_at_the_end_of_the_period() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        for set in [ObservationSet::Partial, ObservationSet::Central] {
            let mut e = env(set);
            let (mut observed, mut costs) = (Vec::new(), Vec::new());
            let mut steps = 0;
            for episode in 0..6 {
                e.reset(100 + episode).unwrap();
                loop {
                    let demands = e.demands().to_vec();
                    let actions: Vec<usize> = (0..Task::agents(&e)).map(|_| rng.random_range(0..e.actions())).collect();
                    let out = e.step(&actions).unwrap();
                    e.agents().observe(e.simulator(), &mut observed);
                    e.agents().costs(&observed, &demands, &mut costs);
                    let expected = -costs.iter().sum::<f64>();
                    assert!(
                        (out.reward - expected).abs() <= 1e-12,
                        "{set:?} step {steps}: {} vs {expected}",
                        out.reward
                    );
                    steps += 1;
                    if out.done {
                        break;
                    }
                }
            }
            assert_eq!(steps, 6 * 8);
        }
    }

    #[test]
    fn partial_agents_see_their_own_outputs_and_every_demand_central_ones_everything() {
        let mut p = env(ObservationSet::Partial);
        let mut c = env(ObservationSet::Central);
        p.reset(5).unwrap();
        c.reset(5).unwrap();
        p.step(&[5; 7]).unwrap();
        c.step(&[5; 7]).unwrap();
        assert_eq!(c.obs_dim(), 4 * 7 + 5);
        let (po, co) = (p.observations(), c.observations());
        let (pd, cd) = (p.obs_dim(), c.obs_dim());
        for i in 0..7 {
            // own outputs: the first four of the partial vector, slot i of the central one
            assert_eq!(&po[i * pd..i * pd + 4], &co[i * cd + 4 * i..i * cd + 4 * i + 4]);
            // every agent sees every valve demand, the same as the environment's
            for (slot, v) in p.agents.valves().enumerate() {
                assert_eq!(po[i * pd + 4 + slot], p.demands[v] as f32);
                assert_eq!(co[i * cd + 28 + slot], c.demands[v] as f32);
            }
            // every central agent sees the same vector
            assert_eq!(&co[i * cd..(i + 1) * cd], &co[..cd]);
        }
        // valve flows are observed: flow / 2 m³/h
        let v = p.agents.valves().next().unwrap();
        assert!((po[v * pd] as f64 - p.observed[v].flow / 2.0).abs() < 1e-6);
        // what crossed the bus: per step, partial 5 valves × 6; central 7 × 6 (reset and one step)
        assert_eq!(p.bus().stats().messages(), 2 * 30);
        assert_eq!(c.bus().stats().messages(), 2 * 42);
    }

    #[test]
    fn same_seed_same_episode() {
        let run = |seed| {
            let mut e = env(ObservationSet::Central);
            e.reset(seed).unwrap();
            let mut r = vec![e.observations().to_vec()];
            for k in 0..8 {
                let out = e.step(&[k % 10, 3, 7, k, 2, 9, 0]).unwrap();
                r.push(vec![out.reward as f32]);
            }
            r
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }

    #[test]
    fn commands_given_directly_step_as_their_levels_do() {
        let (mut by_level, mut by_command) = (env(ObservationSet::Central), env(ObservationSet::Central));
        by_level.reset(4).unwrap();
        by_command.reset(4).unwrap();
        for k in 0..8 {
            let actions: Vec<usize> = (0..7).map(|i| (i + k) % 10).collect();
            let commands: Vec<f64> =
                actions.iter().enumerate().map(|(i, &a)| by_level.levels().command(i, a)).collect();
            let (a, b) = (by_level.step(&actions).unwrap(), by_command.step_commands(&commands).unwrap());
            assert_eq!(a, b);
            assert_eq!(by_level.observations(), by_command.observations());
            assert!((a.reward + by_level.costs().iter().sum::<f64>()).abs() < 1e-12);
        }
        let mut commands = vec![0.5; 7];
        commands[3] = f64::NAN;
        let message = by_command.step_commands(&commands).unwrap_err().to_string();
        assert!(message.contains(&by_command.agents().list[3].id), "{message}");
        assert!(by_command.step_commands(&[2.0; 7]).is_err(), "a speed above n_max is refused");
    }

    #[test]
    fn a_partition_in_every_episode_cuts_what_the_agents_hear_of_the_other_side() {
        let net = hydraulics::booster_station();
        let e =
            MultiAgentEnv::new(net.clone(), EnvConfig { observation: ObservationSet::Partial, ..EnvConfig::default() })
                .unwrap();
        let ids: Vec<String> = e.agents().list.iter().map(|a| a.id.clone()).collect();
        let (first, second) = ids.split_at(3);
        let partition = Disruption {
            from: 0.0,
            until: None,
            kind: agents::DisruptionKind::Partition { groups: vec![first.to_vec(), second.to_vec()] },
        };
        let mut e = e.with_disruptions(vec![partition.clone()]).unwrap();
        for seed in [1, 2] {
            e.reset(seed).unwrap();
            e.step(&[5; 7]).unwrap();
            let (dim, obs) = (e.obs_dim(), e.observations().to_vec());
            // agent 0 hears the valves of its own side, none of the other: their slots stay 0
            for (slot, v) in e.agents().valves().enumerate() {
                let heard = obs[4 + slot];
                if v < 3 {
                    assert_eq!(heard, e.demands()[v] as f32)
                } else {
                    assert_eq!(heard, 0.0)
                }
                assert_eq!(obs[6 * dim + 4 + slot] == 0.0, v < 3, "agent 6 hears only its own side");
            }
            assert!(e.bus().stats().dropped > 0, "episode {seed}: the partition drops messages");
        }
        let unknown =
            Disruption { kind: agents::DisruptionKind::Partition { groups: vec![vec!["nobody".into()]] }, ..partition };
        let e = MultiAgentEnv::new(net, EnvConfig::default()).unwrap().with_disruptions(vec![unknown]);
        assert!(e.unwrap_err().to_string().contains("nobody"));
    }

    #[test]
    fn day_like_demands_start_near_a_common_level_and_move_by_small_steps() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..50 {
            let rows = day_like_demands(5, 9, 0.8, 0.02, &mut rng);
            assert_eq!(rows.len(), 9);
            let (lo, hi) = rows[0].iter().fold((f64::MAX, 0.0f64), |(lo, hi), &d| (lo.min(d), hi.max(d)));
            // d_j = L (1 ± 0.2): the largest start is at most 1.5 times the smallest
            assert!(hi <= 1.5 * lo + 1e-12, "{:?}", rows[0]);
            for w in rows.windows(2) {
                for (a, b) in w[0].iter().zip(&w[1]) {
                    assert!((a - b).abs() <= 0.02 + 1e-12 && (0.0..=0.8).contains(b));
                }
            }
        }
        // the environment draws them with walk > 0, on the booster station and a generated building
        for net in [
            hydraulics::booster_station(),
            hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap(),
        ] {
            let config = EnvConfig { walk: 0.02, ..EnvConfig::default() };
            let mut e = MultiAgentEnv::new(net, config).unwrap();
            e.reset(2).unwrap();
            let start = e.demands().to_vec();
            let actions = vec![3; Task::agents(&e)];
            while !e.step(&actions).unwrap().done {}
            for (a, b) in start.iter().zip(e.demands()) {
                assert!((a - b).abs() <= 8.0 * 0.02 + 1e-12, "{start:?} → {:?}", e.demands());
            }
        }
    }

    #[test]
    fn delta_actions_accumulate_on_the_present_command() {
        let config = EnvConfig { levels: 5, delta: 0.05, ..EnvConfig::default() };
        let mut e = MultiAgentEnv::new(hydraulics::booster_station(), config).unwrap();
        e.reset(9).unwrap();
        let start = e.commands.clone();
        let v = e.agents().valves().next().unwrap();
        // action 3 of 5 is +δ for everyone, action 2 holds
        let mut actions = vec![2; 7];
        actions[v] = 3;
        e.step(&actions).unwrap();
        e.step(&actions).unwrap();
        for (i, (&now, &was)) in e.commands.iter().zip(&start).enumerate() {
            let want = if i == v { (was + 0.1).min(1.0) } else { was };
            assert!((now - want).abs() < 1e-12, "agent {i}: {was} → {now}");
        }
    }

    /// Set points reach the agents' local loops, which run every local period inside the control
    /// period as the runner runs them: the same plant stepped by hand with [`LocalLoops`] ends
    /// bit for bit where the environment does (booster station and a generated building).
    #[test]
    fn pump_curves_act_through_the_pressure_loops_and_the_shaped_reward_adds_the_flow_deviation() {
        for net in [
            hydraulics::booster_station(),
            hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap(),
        ] {
            let config = EnvConfig { set_points: true, pump_curves: true, walk: 0.02, ..EnvConfig::default() };
            assert!(MultiAgentEnv::new(net.clone(), config).unwrap_err().to_string().contains("pump_curves"));
            let agents = Agents::from_network(&net, &config.weights);
            let curves: Vec<(f64, f64)> = agents.pumps().map(|_| (0.15, 0.04)).collect();
            let plain = EnvConfig { pump_curves: false, ..config };
            assert!(MultiAgentEnv::with_pump_curves(net.clone(), plain, &curves).is_err(), "curves need the flag");
            let mut e = MultiAgentEnv::with_pump_curves(net.clone(), config, &curves).unwrap();
            let shaped = EnvConfig { deviation_weight: 2.0, ..config };
            let mut w = MultiAgentEnv::with_pump_curves(net.clone(), shaped, &curves).unwrap();
            e.reset(3).unwrap();
            w.reset(3).unwrap();
            // valves at f = 1, pumps on the designed curve (g = 1, action 5 of 10)
            let actions: Vec<usize> = vec![5; agents.len()];
            for _ in 0..4 {
                // the demands in force during the period (the step draws the next ones)
                let demands = e.demands.clone();
                let (a, b) = (e.step(&actions).unwrap(), w.step(&actions).unwrap());
                assert_eq!(e.observed, w.observed, "shaping changes the reward only");
                let deviation: f64 = agents.valves().map(|v| (e.observed[v].flow - demands[v]).abs()).sum();
                let cost: f64 = e.costs().iter().sum();
                assert!((a.reward + cost).abs() < 1e-12 && (b.reward + cost + 2.0 * deviation).abs() < 1e-12);
                assert!(deviation > 0.0, "{}", net.name);
            }
            for p in agents.pumps() {
                assert_eq!(e.loops.actions()[p], Action::PressureCurve { constant: 0.15, slope: 0.04 }, "{}", net.name);
            }
            let bad = EnvConfig { deviation_weight: -1.0, ..config };
            assert!(MultiAgentEnv::with_pump_curves(net, bad, &curves).is_err());
        }
    }

    #[test]
    fn set_points_act_through_the_local_loops_every_local_period() {
        for net in [
            hydraulics::booster_station(),
            hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap(),
        ] {
            let config = EnvConfig { set_points: true, ..EnvConfig::default() };
            let mut e = MultiAgentEnv::new(net.clone(), config).unwrap();
            e.reset(6).unwrap();
            let mut settings = net.initial_settings();
            for (a, &u) in e.agents().list.iter().zip(&e.commands) {
                settings[a.link] = u;
            }
            let agents = e.agents().clone();
            let mut sim = e.simulator().clone();
            let mut loops = LocalLoops::new(&net, &agents, config.local, &settings);
            // valves at f = 1 (action 5 of 10), pumps at their 4th set point
            let actions: Vec<usize> =
                agents.list.iter().map(|a| if a.kind == agents::AgentKind::Pump { 4 } else { 5 }).collect();
            let mut observed = Vec::new();
            for _ in 0..3 {
                let wanted: Vec<Action> =
                    (0..agents.len()).map(|i| e.levels().action(i, actions[i], e.demands()[i], 0.0)).collect();
                for (i, w) in wanted.iter().enumerate() {
                    match agents.list[i].kind {
                        agents::AgentKind::Valve => assert_eq!(*w, Action::Flow(e.demands()[i])),
                        agents::AgentKind::Pump => assert!(matches!(w, Action::PressureCurve { slope: 0.0, .. })),
                    }
                }
                loops.set_actions(&wanted);
                for k in 0..20 {
                    if k % 4 == 0 {
                        agents.observe(&sim, &mut observed);
                        for ((a, q), &u) in agents.list.iter().zip(&e.quantities).zip(loops.step(&agents, &observed)) {
                            sim.set_command(a.link, *q, u).unwrap();
                        }
                    }
                    sim.step().unwrap();
                }
                e.step(&actions).unwrap();
                agents.observe(&sim, &mut observed);
                assert_eq!(observed, e.observed, "{}", net.name);
                assert_eq!(loops.actions(), &wanted[..]);
            }
            // the loops move the commands within a period: not a level's command
            assert!(e.commands.iter().any(|&u| (0..10).all(|a| (u - e.levels().command(0, a)).abs() > 1e-9)));
            let e = MultiAgentEnv::new(net, EnvConfig { delta: 0.05, ..config });
            assert!(e.unwrap_err().to_string().contains("delta"));
        }
    }

    #[test]
    fn bad_settings_are_named() {
        let e = MultiAgentEnv::new(hydraulics::booster_station(), EnvConfig { levels: 1, ..EnvConfig::default() });
        assert!(e.unwrap_err().to_string().contains("levels"));
        let e = MultiAgentEnv::new(hydraulics::booster_station(), EnvConfig { episode: 4.2, ..EnvConfig::default() });
        assert!(e.unwrap_err().to_string().contains("episode"));
        let e = MultiAgentEnv::new(hydraulics::booster_station(), EnvConfig { walk: -1.0, ..EnvConfig::default() });
        assert!(e.unwrap_err().to_string().contains("walk"));
        let mut e = env(ObservationSet::Partial);
        e.reset(0).unwrap();
        assert!(matches!(e.step(&[1, 2]), Err(EnvError::Actions { expected: 7, got: 2 })));
    }
}
