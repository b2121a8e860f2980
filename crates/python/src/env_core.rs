//! The stepping core of `fluidmas.env`: learning's `MultiAgentEnv` (the environment MAAC trains
//! on, docs/madrl.md) behind a Python class, with discrete actions (levels) or continuous ones
//! (speeds and openings), and a reference rollout in Rust alone for the tests.
//!
//! One step = one control period: commands set, the plant advanced, reward r = −Σ_i c_i, every
//! agent's observation exchanged over the bus. Besides the observations (`agents × dim`, f32),
//! each step has an information array, one row per agent with the columns of [`INFO`].
//!
//! The PettingZoo form ([`EnvCore::step_agents`]) takes the actions as the dict of agent →
//! action the API gives and returns the API's five dicts, built here in one call (the agents'
//! and columns' names made once), so that the Python layer adds nothing per agent to a step.

use std::path::{Path, PathBuf};

use agents::{AgentKind, Agents, CostWeights};
use hydraulics::LinkKind;
use learning::env::{EnvConfig, EnvError, MultiAgentEnv, ObservationSet, Task};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};

use crate::error::{fail, guarded};

/// The columns of a step's information array: the agent's cost c_i of the step, its flow
/// (m³/h), demand (m³/h, 0 for a pump), actual setting (speed or opening), pressure difference
/// (bar: rise across a pump, drop across a valve), power (W, 0 for a valve), and the messages
/// and bytes it sent over the bus during the step.
pub const INFO: [&str; 8] = ["cost", "flow", "demand", "setting", "pressure_difference", "power", "messages", "bytes"];

/// What of a scenario acts in the environment: its communication disruptions and its
/// technical faults (`[[faults]]`), each at times into every episode.
#[derive(Debug, Clone, Copy)]
struct Disturbances {
    disruptions: bool,
    faults: bool,
}

/// The environment for the plant of `scenario` (its network, cost weights and, as `disturbed`
/// says, its communication disruptions and technical faults at times into each episode), or the
/// booster station with default weights.
fn make_env(
    scenario: Option<&Path>,
    observation: &str,
    episode: f64,
    levels: usize,
    hold: f64,
    max_demand: Option<f64>,
    disturbed: Disturbances,
) -> PyResult<MultiAgentEnv> {
    let observation = ObservationSet::parse(observation)
        .ok_or_else(|| fail(format!("observation '{observation}': use 'central' or 'partial'")))?;
    let (network, weights, disrupted, faults) = match scenario {
        Some(path) => {
            let s = experiments::Scenario::load(path).map_err(fail)?;
            let agents = Agents::from_network(&s.network, &s.weights);
            let d = if disturbed.disruptions { s.bus_disruptions(&agents) } else { Vec::new() };
            // the episode's seed reseeds the noise at each reset (EnvFaults::reset)
            let model = experiments::faults::FaultModel::new(&s.faults, &s.network, &agents, s.seed)
                .map_err(|(index, error)| fail(experiments::runner::RunError::Fault { index, error }))?;
            let f = (disturbed.faults && !model.is_empty()).then_some(model);
            (s.network, s.weights, d, f)
        }
        None => (hydraulics::booster_station(), CostWeights::default(), Vec::new(), None),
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
    let env = MultiAgentEnv::new(network, config).and_then(|e| e.with_disruptions(disrupted)).map_err(fail)?;
    Ok(match faults {
        Some(model) => env.with_faults(Box::new(model)),
        None => env,
    })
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
    /// The information array of the last reset or step (`agents × INFO`, row after row).
    info: Vec<f64>,
    /// The agents' ids and the columns of [`INFO`] as Python strings, the keys of the dicts.
    agent_keys: Vec<Py<PyString>>,
    info_keys: Vec<Py<PyString>>,
}

type Observations<'py> = Bound<'py, PyArray2<f32>>;
type Info<'py> = Bound<'py, PyArray2<f64>>;
type Rewards<'py> = Bound<'py, PyArray1<f64>>;
/// PettingZoo's observations, rewards, terminations, truncations and infos, by agent.
type AgentDicts<'py> =
    (Bound<'py, PyDict>, Bound<'py, PyDict>, Bound<'py, PyDict>, Bound<'py, PyDict>, Bound<'py, PyDict>);

/// The actions of one step in the core's form.
enum Actions {
    Levels(Vec<usize>),
    Commands(Vec<f64>),
}

/// An action of the PettingZoo dict as a number: `None` unless it is one plainly — an `int`
/// (or a numpy integer) for a level; a `float`, an `int` or a one-element float array for a
/// command. Booleans are not numbers here.
fn plain_number(value: &Bound<'_, PyAny>, continuous: bool) -> Option<f64> {
    if value.is_instance_of::<PyBool>() {
        return None;
    }
    if !continuous {
        return value.extract::<i64>().ok().map(|a| a as f64);
    }
    if let Ok(a) = value.cast::<PyArray1<f32>>() {
        return a.try_readonly().ok()?.as_slice().ok().filter(|s| s.len() == 1).map(|s| f64::from(s[0]));
    }
    if let Ok(a) = value.cast::<PyArray1<f64>>() {
        return a.try_readonly().ok()?.as_slice().ok().filter(|s| s.len() == 1).map(|s| s[0]);
    }
    if value.is_instance_of::<PyFloat>() || value.is_instance_of::<PyInt>() {
        return value.extract::<f64>().ok();
    }
    None
}

impl EnvCore {
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Observations<'py>> {
        let (n, dim) = (Task::agents(&self.env), self.env.obs_dim());
        Array2::from_shape_vec((n, dim), self.env.observations().to_vec()).map(|a| a.into_pyarray(py)).map_err(fail)
    }

    fn info_array<'py>(&self, py: Python<'py>) -> PyResult<Info<'py>> {
        Array2::from_shape_vec((Task::agents(&self.env), INFO.len()), self.info.clone())
            .map(|a| a.into_pyarray(py))
            .map_err(fail)
    }

    /// Take the information of the step just taken (costs 0 at a reset).
    fn record_info(&mut self) {
        let n = Task::agents(&self.env);
        let stats = self.env.bus().stats();
        let (observed, demands, costs) = (self.env.observed(), self.env.demands(), self.env.costs());
        let rows = &mut self.info;
        rows.clear();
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
    }

    /// The observations and the infos of the last reset or step as PettingZoo's dicts by agent.
    fn observation_and_info_dicts<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let (observations, infos) = (PyDict::new(py), PyDict::new(py));
        let dim = self.env.obs_dim();
        let rows = self.env.observations().chunks_exact(dim).zip(self.info.chunks_exact(INFO.len()));
        for (agent, (obs, row)) in self.agent_keys.iter().zip(rows) {
            observations.set_item(agent, PyArray1::from_slice(py, obs))?;
            let info = PyDict::new(py);
            for (column, &value) in self.info_keys.iter().zip(row) {
                info.set_item(column, value)?;
            }
            infos.set_item(agent, info)?;
        }
        Ok((observations, infos))
    }

    /// The PettingZoo dict of `actions` in the core's form: `None` unless it holds exactly one
    /// plain number ([`plain_number`]) for every agent.
    fn plain_actions(&self, actions: &Bound<'_, PyAny>, continuous: bool) -> PyResult<Option<Actions>> {
        let Ok(dict) = actions.cast::<PyDict>() else { return Ok(None) };
        if dict.len() != self.agent_keys.len() {
            return Ok(None);
        }
        let mut values = Vec::with_capacity(self.agent_keys.len());
        for agent in &self.agent_keys {
            let Some(value) = dict.get_item(agent)? else { return Ok(None) };
            let Some(x) = plain_number(&value, continuous) else { return Ok(None) };
            values.push(x);
        }
        if continuous {
            return Ok(Some(Actions::Commands(values)));
        }
        let integers: Vec<i64> = values.iter().map(|&x| x as i64).collect();
        levels_of(&self.env, &integers).map(|l| Some(Actions::Levels(l)))
    }

    fn check_running(&self) -> PyResult<()> {
        match self.phase {
            Phase::Running => Ok(()),
            Phase::NotReset => Err(fail("reset the environment before stepping it")),
            Phase::Over => Err(fail("the episode is over: reset the environment before stepping again")),
        }
    }

    /// A new episode drawn from `seed`, its information taken.
    fn start(&mut self, seed: u64) -> PyResult<()> {
        self.env.reset(seed).map_err(fail)?;
        self.phase = Phase::NotReset;
        self.sent.fill((0, 0));
        self.record_info();
        self.phase = Phase::Running;
        Ok(())
    }

    /// Where the step leaves the episode, its information taken: a step whose solve failed ends
    /// it (the plant is left part way through the period), a refused command does not (nothing
    /// was stepped).
    fn settle(&mut self, outcome: Result<learning::env::Outcome, EnvError>) -> PyResult<learning::env::Outcome> {
        let outcome = outcome.map_err(|e| {
            if matches!(e, EnvError::Solve { .. }) {
                self.phase = Phase::Over;
            }
            fail(e)
        })?;
        if outcome.done {
            self.phase = Phase::Over;
        }
        self.record_info();
        Ok(outcome)
    }

    /// The step's results as arrays.
    fn finish<'py>(
        &mut self,
        py: Python<'py>,
        outcome: Result<learning::env::Outcome, EnvError>,
    ) -> PyResult<(Observations<'py>, f64, bool, Info<'py>)> {
        let outcome = self.settle(outcome)?;
        Ok((self.observations(py)?, outcome.reward, outcome.done, self.info_array(py)?))
    }
}

#[pymethods]
impl EnvCore {
    /// The environment of `scenario` (a scenario file; the booster station if `None`):
    /// `observation` `central` or `partial`, episodes of `episode` s, `levels` action levels
    /// per agent, random demands U(0, `max_demand`) m³/h held `hold` s; the scenario's
    /// disruptions in every episode if `disruptions`.
    #[new]
    #[pyo3(signature = (scenario = None, observation = "partial", episode = 4.0, levels = 10, hold = 0.5, max_demand = None, disruptions = true, faults = true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: Option<PathBuf>,
        observation: &str,
        episode: f64,
        levels: usize,
        hold: f64,
        max_demand: Option<f64>,
        disruptions: bool,
        faults: bool,
    ) -> PyResult<Self> {
        guarded(|| {
            let disturbed = Disturbances { disruptions, faults };
            let env = make_env(scenario.as_deref(), observation, episode, levels, hold, max_demand, disturbed)?;
            let n = Task::agents(&env);
            let agent_keys = env.agents().list.iter().map(|a| PyString::intern(py, &a.id).unbind()).collect();
            let info_keys = INFO.iter().map(|c| PyString::intern(py, c).unbind()).collect();
            Ok(EnvCore {
                env,
                phase: Phase::NotReset,
                sent: vec![(0, 0); n],
                info: Vec::with_capacity(n * INFO.len()),
                agent_keys,
                info_keys,
            })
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
            self.start(seed)?;
            Ok((self.observations(py)?, self.info_array(py)?))
        })
    }

    /// A new episode drawn from `seed`: PettingZoo's observations and infos, by agent.
    fn reset_agents<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        guarded(|| {
            self.start(seed)?;
            self.observation_and_info_dicts(py)
        })
    }

    /// Every agent's observation vector now (`agents × dim`).
    #[pyo3(name = "observations")]
    fn observations_now<'py>(&self, py: Python<'py>) -> PyResult<Observations<'py>> {
        guarded(|| self.observations(py))
    }

    /// The information array of the last reset or step (`agents × columns`).
    #[pyo3(name = "info")]
    fn info_now<'py>(&self, py: Python<'py>) -> PyResult<Info<'py>> {
        guarded(|| self.info_array(py))
    }

    /// One step from PettingZoo's actions, a dict of one action per agent — an integer level, or
    /// if `continuous` a command (a number or a one-element array) — as PettingZoo's five dicts
    /// by agent: observations, rewards, terminations (never), truncations (at the episode's
    /// end) and infos. `None`, with nothing stepped, unless the dict is exactly one plain
    /// number per agent (the caller then says what is wrong, or passes the actions as plain
    /// numbers); a level out of range is refused here, naming the agent.
    fn step_agents<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        continuous: bool,
    ) -> PyResult<Option<AgentDicts<'py>>> {
        guarded(|| {
            self.check_running()?;
            let outcome = match self.plain_actions(actions, continuous)? {
                None => return Ok(None),
                Some(Actions::Levels(levels)) => self.env.step(&levels),
                Some(Actions::Commands(commands)) => self.env.step_commands(&commands),
            };
            let outcome = self.settle(outcome)?;
            let (observations, infos) = self.observation_and_info_dicts(py)?;
            let (rewards, terminations, truncations) = (PyDict::new(py), PyDict::new(py), PyDict::new(py));
            let reward = PyFloat::new(py, outcome.reward);
            let (never, done) = (PyBool::new(py, false), PyBool::new(py, outcome.done));
            for agent in &self.agent_keys {
                rewards.set_item(agent, &reward)?;
                terminations.set_item(agent, never)?;
                truncations.set_item(agent, done)?;
            }
            Ok(Some((observations, rewards, terminations, truncations, infos)))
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
        let disturbed = Disturbances { disruptions: true, faults: true };
        let mut env =
            make_env(scenario.as_deref(), observation, episode, defaults.levels, defaults.hold, None, disturbed)?;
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
