//! The stepping core of `fluidmas.env`: learning's `MultiAgentEnv` (the environment MAAC trains
//! on, docs/madrl.md) behind a Python class, with discrete actions (levels) or continuous ones
//! (speeds and openings), and a reference rollout in Rust alone for the tests.
//!
//! One step = one control period: commands set, the plant advanced, reward r = −Σ_i c_i, every
//! agent's observation exchanged over the bus. Besides the observations (`agents × dim`, f32),
//! each step returns an information array, one row per agent with the columns of [`INFO`].

use std::path::{Path, PathBuf};

use agents::{AgentKind, Agents, CostWeights};
use hydraulics::LinkKind;
use learning::env::{EnvConfig, EnvError, MultiAgentEnv, ObservationSet, Task};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;

use crate::error::{fail, guarded};

/// The columns of a step's information array: the agent's cost c_i of the step, its flow
/// (m³/h), demand (m³/h, 0 for a pump), actual setting (speed or opening), pressure difference
/// (bar: rise across a pump, drop across a valve), power (W, 0 for a valve), and the messages
/// and bytes it sent over the bus during the step.
pub const INFO: [&str; 8] = ["cost", "flow", "demand", "setting", "pressure_difference", "power", "messages", "bytes"];

/// The environment for the plant of `scenario` (its network, cost weights and, if
/// `disruptions`, its communication disruptions at times into each episode), or the booster
/// station with default weights.
fn make_env(
    scenario: Option<&Path>,
    observation: &str,
    episode: f64,
    levels: usize,
    hold: f64,
    max_demand: Option<f64>,
    disruptions: bool,
) -> PyResult<MultiAgentEnv> {
    let observation = ObservationSet::parse(observation)
        .ok_or_else(|| fail(format!("observation '{observation}': use 'central' or 'partial'")))?;
    let (network, weights, disrupted) = match scenario {
        Some(path) => {
            let s = experiments::Scenario::load(path).map_err(fail)?;
            let agents = Agents::from_network(&s.network, &s.weights);
            let d = if disruptions { s.bus_disruptions(&agents) } else { Vec::new() };
            (s.network, s.weights, d)
        }
        None => (hydraulics::booster_station(), CostWeights::default(), Vec::new()),
    };
    let defaults = EnvConfig::default();
    let config = EnvConfig {
        observation,
        levels,
        episode,
        hold,
        max_demand: max_demand.unwrap_or(defaults.max_demand),
        weights,
        ..defaults
    };
    MultiAgentEnv::new(network, config).and_then(|e| e.with_disruptions(disrupted)).map_err(fail)
}

/// `actions` as one level per agent of `env`; a count other than the agents' or a level out of
/// 0 … M − 1 is refused, naming the agent.
fn levels_of(env: &MultiAgentEnv, actions: &[i64]) -> PyResult<Vec<usize>> {
    let (m, agents) = (Task::actions(env), &env.agents().list);
    if actions.len() != agents.len() {
        return Err(fail(EnvError::Actions { expected: agents.len(), got: actions.len() }));
    }
    actions
        .iter()
        .zip(agents)
        .map(|(&a, agent)| match usize::try_from(a) {
            Ok(level) if level < m => Ok(level),
            _ => Err(fail(format!("agent '{}': action {a} is not a level 0 … {}", agent.id, m - 1))),
        })
        .collect()
}

/// Where an episode stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    NotReset,
    Running,
    Over,
}

/// The stepping core (`fluidmas._core.EnvCore`).
#[pyclass(module = "fluidmas._core")]
pub struct EnvCore {
    env: MultiAgentEnv,
    phase: Phase,
    /// Messages and bytes each agent had sent at the end of the previous step.
    sent: Vec<(u64, u64)>,
}

type Observations<'py> = Bound<'py, PyArray2<f32>>;
type Info<'py> = Bound<'py, PyArray2<f64>>;
type Rewards<'py> = Bound<'py, PyArray1<f64>>;

impl EnvCore {
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Observations<'py>> {
        let (n, dim) = (Task::agents(&self.env), self.env.obs_dim());
        Array2::from_shape_vec((n, dim), self.env.observations().to_vec()).map(|a| a.into_pyarray(py)).map_err(fail)
    }

    /// The information array of the step just taken (costs 0 at a reset).
    fn info<'py>(&mut self, py: Python<'py>) -> PyResult<Info<'py>> {
        let n = Task::agents(&self.env);
        let stats = self.env.bus().stats();
        let (observed, demands, costs) = (self.env.observed(), self.env.demands(), self.env.costs());
        let mut rows = Vec::with_capacity(n * INFO.len());
        for i in 0..n {
            let (o, (messages, bytes)) = (&observed[i], self.sent[i]);
            let (m, b) = (stats.sent[i], stats.sent_bytes[i]);
            let cost = if self.phase == Phase::NotReset { 0.0 } else { costs.get(i).copied().unwrap_or(0.0) };
            rows.extend([
                cost,
                o.flow,
                demands[i],
                o.setting,
                o.pressure_difference,
                o.power,
                m.saturating_sub(messages) as f64,
                b.saturating_sub(bytes) as f64,
            ]);
            self.sent[i] = (m, b);
        }
        Array2::from_shape_vec((n, INFO.len()), rows).map(|a| a.into_pyarray(py)).map_err(fail)
    }

    fn check_running(&self) -> PyResult<()> {
        match self.phase {
            Phase::Running => Ok(()),
            Phase::NotReset => Err(fail("reset the environment before stepping it")),
            Phase::Over => Err(fail("the episode is over: reset the environment before stepping again")),
        }
    }

    /// The step's results; a step whose solve failed ends the episode (the plant is left part
    /// way through the period), a refused command does not (nothing was stepped).
    fn finish<'py>(
        &mut self,
        py: Python<'py>,
        outcome: Result<learning::env::Outcome, EnvError>,
    ) -> PyResult<(Observations<'py>, f64, bool, Info<'py>)> {
        let outcome = outcome.map_err(|e| {
            if matches!(e, EnvError::Solve { .. }) {
                self.phase = Phase::Over;
            }
            fail(e)
        })?;
        if outcome.done {
            self.phase = Phase::Over;
        }
        let info = self.info(py)?;
        Ok((self.observations(py)?, outcome.reward, outcome.done, info))
    }
}

#[pymethods]
impl EnvCore {
    /// The environment of `scenario` (a scenario file; the booster station if `None`):
    /// `observation` `central` or `partial`, episodes of `episode` s, `levels` action levels
    /// per agent, random demands U(0, `max_demand`) m³/h held `hold` s; the scenario's
    /// disruptions in every episode if `disruptions`.
    #[new]
    #[pyo3(signature = (scenario = None, observation = "partial", episode = 4.0, levels = 10, hold = 0.5, max_demand = None, disruptions = true))]
    fn new(
        scenario: Option<PathBuf>,
        observation: &str,
        episode: f64,
        levels: usize,
        hold: f64,
        max_demand: Option<f64>,
        disruptions: bool,
    ) -> PyResult<Self> {
        guarded(|| {
            let env = make_env(scenario.as_deref(), observation, episode, levels, hold, max_demand, disruptions)?;
            let n = Task::agents(&env);
            Ok(EnvCore { env, phase: Phase::NotReset, sent: vec![(0, 0); n] })
        })
    }

    #[getter]
    fn agent_ids(&self) -> Vec<String> {
        self.env.agents().list.iter().map(|a| a.id.clone()).collect()
    }

    /// `pump` or `valve`, per agent.
    #[getter]
    fn agent_kinds(&self) -> Vec<&'static str> {
        let kind = |k: AgentKind| if k == AgentKind::Pump { "pump" } else { "valve" };
        self.env.agents().list.iter().map(|a| kind(a.kind)).collect()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }

    #[getter]
    fn levels(&self) -> usize {
        Task::actions(&self.env)
    }

    #[getter]
    fn control_period(&self) -> f64 {
        self.env.config().control_period
    }

    #[getter]
    fn info_columns(&self) -> Vec<&'static str> {
        INFO.to_vec()
    }

    /// Whether an episode is under way (reset, not yet over).
    #[getter]
    fn running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// Time into the episode (s).
    #[getter]
    fn time(&self) -> f64 {
        self.env.time()
    }

    /// The command of every level of every agent (`agents × levels`).
    fn level_table<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        guarded(|| {
            let (n, m) = (Task::agents(&self.env), Task::actions(&self.env));
            let levels = self.env.levels();
            let table = (0..n).flat_map(|i| (0..m).map(move |a| levels.command(i, a)));
            Array2::from_shape_vec((n, m), table.collect()).map(|a| a.into_pyarray(py)).map_err(fail)
        })
    }

    /// The largest command of each agent: a pump's n_max, a valve's full opening 1.
    fn command_high<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let net = self.env.simulator().network();
        let high: Vec<f64> = self
            .env
            .agents()
            .list
            .iter()
            .map(|a| match &net.links[a.link].kind {
                LinkKind::Pump(p) => p.speed_max,
                _ => 1.0,
            })
            .collect();
        high.to_pyarray(py)
    }

    /// A new episode drawn from `seed`: the observations and the information array.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<(Observations<'py>, Info<'py>)> {
        guarded(|| {
            self.env.reset(seed).map_err(fail)?;
            self.phase = Phase::NotReset;
            self.sent.fill((0, 0));
            let info = self.info(py)?;
            self.phase = Phase::Running;
            Ok((self.observations(py)?, info))
        })
    }

    /// One step with one action level per agent (0 … levels − 1): observations, reward, whether
    /// the episode is over, the information array.
    fn step_levels<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(Observations<'py>, f64, bool, Info<'py>)> {
        guarded(|| {
            self.check_running()?;
            let levels = levels_of(&self.env, actions.as_slice().map_err(fail)?)?;
            let outcome = self.env.step(&levels);
            self.finish(py, outcome)
        })
    }

    /// One step with one command per agent: a pump's relative speed (0, or n_min … n_max), a
    /// valve's opening (0 … 1).
    fn step_commands<'py>(
        &mut self,
        py: Python<'py>,
        commands: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Observations<'py>, f64, bool, Info<'py>)> {
        guarded(|| {
            self.check_running()?;
            let outcome = self.env.step_commands(commands.as_slice().map_err(fail)?);
            self.finish(py, outcome)
        })
    }
}

/// The reference: the same environment stepped in Rust alone from a reset of `seed`, `actions`
/// a row of levels per step, a new episode (seed + 1, + 2, …) begun after each that ends while
/// rows remain; the observations after the first reset and after every step (`(steps + 1) ×
/// agents·dim`) and the rewards.
#[pyfunction]
#[pyo3(signature = (scenario, observation, seed, actions, episode = 4.0))]
pub fn rust_rollout<'py>(
    py: Python<'py>,
    scenario: Option<PathBuf>,
    observation: &str,
    seed: u64,
    actions: PyReadonlyArray2<'py, i64>,
    episode: f64,
) -> PyResult<(Bound<'py, PyArray2<f32>>, Rewards<'py>)> {
    guarded(|| {
        let defaults = EnvConfig::default();
        let mut env = make_env(scenario.as_deref(), observation, episode, defaults.levels, defaults.hold, None, true)?;
        env.reset(seed).map_err(fail)?;
        let mut observations = env.observations().to_vec();
        let mut rewards = Vec::new();
        let (rows, mut episode) = (actions.as_array(), seed);
        for (k, row) in rows.rows().into_iter().enumerate() {
            let levels = levels_of(&env, &row.to_vec())?;
            let outcome = env.step(&levels).map_err(fail)?;
            rewards.push(outcome.reward);
            observations.extend_from_slice(env.observations());
            if outcome.done && k + 1 < rows.nrows() {
                episode = episode.wrapping_add(1);
                env.reset(episode).map_err(fail)?;
            }
        }
        let width = env.observations().len();
        let observations = Array2::from_shape_vec((rewards.len() + 1, width), observations).map_err(fail)?;
        Ok((observations.into_pyarray(py), rewards.to_pyarray(py)))
    })
}
