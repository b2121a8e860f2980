//! The scaling study (`fluidmas sweep scale`, docs/scale.md): every controller on plants of
//! growing size, one short run each, and per control step the controller's wall time (median
//! and 99th percentile), the messages and bytes it sends, and its total cost relative to the
//! optimal benchmark where that runs.
//!
//! A plant is the booster station or a generated building of Z zones × V consumers
//! ([`hydraulics::generate::building`]): Z pumps and Z·V valves, Z·(V + 1) agents. Its scenario is
//! the generated plant's (as `fluidmas generate`): the day profile for every consumer at the
//! scaled peak ([`crate::profile::scaled_peak`]), here the window of `duration` s from `start`
//! s. The runs go one after the other, never side by side, so that the times are not shared
//! cores' times.
//!
//! Where a controller does not run on a plant, its row says why: not applicable
//! ([`control::applicability`]: the market on a meshed network, MADRL without a policy for the
//! plant), skipped (more agents than `max_agents` for a model-based or learned controller, more
//! pumps than `optimal_max_pumps` for the benchmark, whose exact search costs seconds a step from
//! six pumps on), or
//! failed (the run's error).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use agents::{AgentKind, Agents};
use control::DesignContext;
use serde::{Deserialize, Serialize};

use crate::output::write_csv;
use crate::plot::{Chart, Curve, PlotError, Style, draw_log_chart};
use crate::profile::{DayProfileParams, DemandProfile, plant_day_profile};
use crate::runner::{RunError, run};
use crate::scenario::{Scenario, ScenarioError};

/// A plant of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Plant {
    /// The booster station (2 pumps, 5 valves), with its shipped surrogate.
    Booster,
    /// A generated building: `zones` zones of `valves_per_zone` consumers, pumps in series.
    Building { zones: usize, valves_per_zone: usize },
}

impl Plant {
    /// `booster` or `ZxV` (zones × consumers per zone), e.g. `20x4`.
    pub fn parse(spec: &str) -> Result<Plant, ScaleError> {
        let spec = spec.trim();
        if spec == "booster" {
            return Ok(Plant::Booster);
        }
        let bad = || ScaleError::Plant {
            spec: spec.to_string(),
            message: "expected 'booster' or ZONESxVALVES_PER_ZONE with both at least 1, e.g. 20x4".into(),
        };
        let (z, v) = spec.split_once('x').ok_or_else(bad)?;
        let (zones, valves_per_zone) = (z.parse().map_err(|_| bad())?, v.parse().map_err(|_| bad())?);
        if zones == 0 || valves_per_zone == 0 {
            return Err(bad());
        }
        Ok(Plant::Building { zones, valves_per_zone })
    }

    /// The plant's network, and the consumers that draw through one pump at most.
    pub fn network(&self) -> Result<(hydraulics::Network, f64), ScaleError> {
        match *self {
            Plant::Booster => Ok((hydraulics::booster_station(), 5.0)),
            Plant::Building { zones, valves_per_zone } => {
                let spec = hydraulics::generate::BuildingSpec::new(zones, valves_per_zone, 1);
                let net = hydraulics::generate::building(&spec)
                    .map_err(|e| ScaleError::Plant { spec: self.to_string(), message: e.to_string() })?;
                Ok((net, spec.consumers_per_pump()))
            }
        }
    }
}

impl std::fmt::Display for Plant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Plant::Booster => write!(f, "booster"),
            Plant::Building { zones, valves_per_zone } => write!(f, "{zones}x{valves_per_zone}"),
        }
    }
}

/// The controllers that optimise on a model or a trained policy: run up to
/// [`Options::max_agents`] agents.
pub const MODEL_BASED: [&str; 5] = ["optimal", "mpc", "dmpc", "madrl-central", "madrl-partial"];

/// What the study runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub plants: Vec<Plant>,
    /// Controllers: names of [`control::catalogue`], each with parameters of its own after
    /// colons where given ([`controller_spec`]: `dmpc:neighbourhood=1`).
    pub controllers: Vec<String>,
    /// Simulated time per run (s).
    pub duration: f64,
    /// Where in the day profile each run starts (s; 75 s per hour of the day).
    pub start: f64,
    /// Seed of the day profile and of the scenario.
    pub seed: u64,
    /// Model-based and learned controllers ([`MODEL_BASED`]) run on plants of at most this many
    /// agents.
    pub max_agents: usize,
    /// The optimal benchmark runs on plants of at most this many pumps (its step searches the pump
    /// patterns on the exact model, one steady solve per command per iteration: seconds a step
    /// from six pumps on).
    pub optimal_max_pumps: usize,
    /// MPC and DMPC run on a surrogate trained for each plant without a shipped one
    /// ([`plant_surrogate`]) from this many steady-state samples per agent; 0: not trained, MPC
    /// and DMPC are not applicable there.
    pub surrogate_samples_per_agent: usize,
    /// Training epochs of such a surrogate.
    pub surrogate_epochs: usize,
}

impl Default for Options {
    /// The ranges: 5 to 100 agents for every controller, to 1,000 for the conventional
    /// ones and the market; 60 s from 10 h of the day (750 s, near the morning peak).
    fn default() -> Self {
        let plants = ["booster", "1x4", "2x4", "4x4", "10x4", "20x4", "50x4", "100x4", "200x4"];
        Options {
            plants: plants.iter().map(|p| Plant::parse(p).expect("valid plant specs")).collect(),
            controllers: control::catalogue().iter().map(|c| c.name.to_string()).collect(),
            duration: 60.0,
            start: 750.0,
            seed: 2024,
            max_agents: 100,
            optimal_max_pumps: 4,
            surrogate_samples_per_agent: 200,
            surrogate_epochs: 60,
        }
    }
}

impl Options {
    /// The scaling sweep of `fluidmas reproduce`: the conventional strategies and the market
    /// (no model to train), on the booster station and buildings up to 100 agents, 60 s each;
    /// `quick`: to 10 agents, 10 s.
    pub fn for_report(quick: bool) -> Self {
        let (plants, duration): (&[&str], f64) = if quick {
            (&["booster", "1x4", "2x4"], 10.0)
        } else {
            (&["booster", "1x4", "2x4", "4x4", "10x4", "20x4"], 60.0)
        };
        Options {
            plants: plants.iter().map(|p| Plant::parse(p).expect("valid plant specs")).collect(),
            controllers: ["constant-pressure", "proportional-pressure", "market"].map(String::from).to_vec(),
            duration,
            ..Options::default()
        }
    }
}

/// How a controller fared on a plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ran,
    NotApplicable,
    Skipped,
    Failed,
}

impl Status {
    /// The status as `scale.csv` writes it.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ran => "ran",
            Status::NotApplicable => "not_applicable",
            Status::Skipped => "skipped",
            Status::Failed => "failed",
        }
    }
}

/// One controller on one plant: a line of `scale.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScaleRow {
    /// The plant as given (`booster`, `ZxV`) and its network's name.
    pub plant: String,
    pub network: String,
    pub agents: usize,
    pub pumps: usize,
    pub valves: usize,
    pub controller: String,
    pub status: Status,
    /// Why it did not run (absent when it ran).
    pub reason: Option<String>,
    pub control_steps: Option<u64>,
    /// Median and 99th percentile (nearest rank) of the controller's wall time per control step
    /// (ms).
    pub step_ms_median: Option<f64>,
    pub step_ms_p99: Option<f64>,
    /// The median per agent (µs): step_ms_median · 1000 / agents.
    pub step_us_per_agent: Option<f64>,
    /// Messages and bytes sent over the bus per control step, everyone together.
    pub messages_per_step: Option<f64>,
    pub bytes_per_step: Option<f64>,
    /// Σ over the 0.5 s grid of the global cost.
    pub total_cost: Option<f64>,
    /// total_cost / the optimal benchmark's on the same plant, where that ran.
    pub relative_to_optimal: Option<f64>,
    /// The whole run, controller design included (s).
    pub wall_s: Option<f64>,
}

/// `scale.json`: the study's settings and its rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScaleResults {
    pub software_version: String,
    pub duration_s: f64,
    pub start_s: f64,
    pub seed: u64,
    pub max_agents: usize,
    pub optimal_max_pumps: usize,
    pub surrogate_samples_per_agent: usize,
    pub surrogate_epochs: usize,
    pub rows: Vec<ScaleRow>,
}

/// Where the study stands, for a progress bar: runs done of all, and what comes next.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    pub done: usize,
    pub total: usize,
    pub next: String,
}

/// Why the study stopped.
#[derive(Debug, thiserror::Error)]
pub enum ScaleError {
    #[error("plant '{spec}': {message}")]
    Plant { spec: String, message: String },
    #[error("unknown controller '{name}'; available: {available}")]
    UnknownController { name: String, available: String },
    #[error("controller '{spec}': {message} (NAME or NAME:KEY=VALUE:…)")]
    BadController { spec: String, message: String },
    #[error("--{field} {value}: {rule}")]
    BadOption { field: &'static str, value: f64, rule: &'static str },
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("training the surrogate of plant '{plant}': {error}")]
    Surrogate { plant: String, error: learning::LearningError },
    #[error("cannot write {path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("cannot encode scale.json: {0}")]
    Json(#[from] serde_json::Error),
}

impl Options {
    /// Refuse unknown controllers, plants given twice and durations outside the day profile.
    pub fn check(&self) -> Result<(), ScaleError> {
        let catalogue = control::catalogue();
        for spec in &self.controllers {
            let (name, _) = controller_spec(spec)?;
            if !catalogue.iter().any(|c| c.name == name) {
                let available = catalogue.iter().map(|c| c.name).collect::<Vec<_>>().join(", ");
                return Err(ScaleError::UnknownController { name: name.to_string(), available });
            }
        }
        if let Some(p) = self.plants.iter().enumerate().find(|(k, p)| self.plants[k + 1..].contains(p)).map(|(_, p)| p)
        {
            return Err(ScaleError::Plant { spec: p.to_string(), message: "given twice".into() });
        }
        let day = DayProfileParams::default();
        let day_s = 24.0 * day.seconds_per_hour;
        if !(self.start.is_finite() && self.start >= 0.0 && self.start < day_s) {
            return Err(ScaleError::BadOption {
                field: "start",
                value: self.start,
                rule: "must lie within the day profile, [0, 1800) s",
            });
        }
        if !(self.duration.is_finite() && self.duration > 0.0 && self.start + self.duration <= day_s) {
            return Err(ScaleError::BadOption {
                field: "duration",
                value: self.duration,
                rule: "must be > 0 s and end within the 1800 s day profile (start + duration)",
            });
        }
        Ok(())
    }
}

/// A controller's parameters, (key, value) in the order given.
pub type Parameters = Vec<(String, f64)>;

/// A controller of the study, `NAME` or `NAME:KEY=VALUE:…` (`dmpc:neighbourhood=1`): its
/// registry name and the parameters it runs with (the rest at their defaults).
pub fn controller_spec(spec: &str) -> Result<(&str, Parameters), ScaleError> {
    let mut parts = spec.split(':');
    let name = parts.next().unwrap_or_default();
    let bad = |message: String| ScaleError::BadController { spec: spec.to_string(), message };
    let parameters = parts
        .map(|p| {
            let (key, value) = p.split_once('=').ok_or_else(|| bad(format!("'{p}' is not KEY=VALUE")))?;
            let value: f64 = value.parse().map_err(|_| bad(format!("'{value}' of {key} is not a number")))?;
            Ok((key.to_string(), value))
        })
        .collect::<Result<_, ScaleError>>()?;
    Ok((name, parameters))
}

/// The scenario of `plant` for the study: as `fluidmas generate` makes it (the day profile at
/// the scaled peak, constant pressure), the profile's window [start, start + duration) s.
pub fn plant_scenario(plant: &Plant, options: &Options) -> Result<Scenario, ScaleError> {
    let (net, consumers_per_pump) = plant.network()?;
    let day = plant_day_profile(&net, consumers_per_pump, options.seed);
    let first = (options.start / day.step).round() as usize;
    let profile = DemandProfile { rows: day.rows[first.min(day.rows.len())..].to_vec(), ..day };
    let name = net.name.clone();
    let description =
        format!("scaling study: {name}, {} s of the day profile from {} s", options.duration, options.start);
    Ok(Scenario::for_plant(
        &name,
        &description,
        PathBuf::from(format!("{name}.toml")),
        PathBuf::from(format!("{name}.network.toml")),
        PathBuf::from(format!("{name}.profile.csv")),
        net,
        profile,
        Some(options.duration),
        options.seed,
    )?)
}

/// The surrogate MPC and DMPC run on for `scenario`'s plant: `None` where the shipped one fits
/// the plant (the booster station) or none is to be trained (`surrogate_samples_per_agent` = 0),
/// else the one of [`learning::cache`] for the network file `dir/surrogates/NETWORK.toml` (the
/// generated plant has none of its own): `dir/surrogates/NETWORK.surrogate-<fingerprint>.json`,
/// read if there, else fitted — `surrogate_samples_per_agent` × agents steady states, 64 × 64
/// hidden, `surrogate_epochs` epochs, seeded — and written there. Its path is returned. The
/// name is made from the network's content, so a changed plant is trained again, never served
/// a stale model.
pub fn plant_surrogate(
    scenario: &Scenario,
    agents: &Agents,
    options: &Options,
    dir: &Path,
) -> Result<Option<PathBuf>, ScaleError> {
    let net = &scenario.network;
    let fail = |error| ScaleError::Surrogate { plant: net.name.clone(), error };
    let shipped = learning::Surrogate::shipped(&net.name).map_err(fail)?;
    if shipped.is_some_and(|s| s.check(net, agents, "shipped").is_ok()) || options.surrogate_samples_per_agent == 0 {
        return Ok(None);
    }
    let sampling = learning::Sampling {
        samples: options.surrogate_samples_per_agent * agents.len(),
        seed: options.seed,
        ..learning::Sampling::default()
    };
    let training = learning::TrainOptions {
        epochs: options.surrogate_epochs,
        seed: options.seed,
        ..learning::TrainOptions::default()
    };
    let folder = dir.join("surrogates");
    std::fs::create_dir_all(&folder).map_err(|error| ScaleError::Io { path: folder.clone(), error })?;
    let network_file = folder.join(format!("{}.toml", net.name));
    let cached = learning::cache::load_or_train(
        &network_file,
        net,
        agents,
        &(sampling, training),
        learning::cache::Progress::Hidden,
    )
    .map_err(fail)?;
    match cached.not_written {
        Some(reason) => Err(ScaleError::Io { path: cached.path, error: std::io::Error::other(reason) }),
        None => Ok(Some(cached.path)),
    }
}

/// Run the study and write `dir/scale.csv`, `dir/scale.json` and the figures of [`charts`],
/// `dir/FIGURE.svg/.png` (and the surrogates it trains in `dir/surrogates/`); `progress` is told
/// before each run. A surrogate that cannot be trained fails MPC's and DMPC's rows on its plant,
/// not the sweep.
pub fn scale_sweep(
    options: &Options,
    dir: &Path,
    progress: &mut dyn FnMut(&Progress),
) -> Result<ScaleResults, ScaleError> {
    options.check()?;
    std::fs::create_dir_all(dir).map_err(|error| ScaleError::Io { path: dir.to_path_buf(), error })?;
    let total = options.plants.len() * options.controllers.len();
    let mut rows = Vec::with_capacity(total);
    for plant in &options.plants {
        let scenario = plant_scenario(plant, options)?;
        let agents = Agents::from_network(&scenario.network, &scenario.weights);
        let needs_surrogate = options.controllers.iter().any(|c| matches!(controller_spec(c), Ok(("mpc" | "dmpc", _))))
            && agents.len() <= options.max_agents;
        if needs_surrogate {
            progress(&Progress { done: rows.len(), total, next: format!("{plant}: the surrogate for MPC and DMPC") });
        }
        let surrogate = if needs_surrogate {
            plant_surrogate(&scenario, &agents, options, dir).map_err(|e| e.to_string())
        } else {
            Ok(None)
        };
        let plant_rows = rows.len();
        for name in &options.controllers {
            progress(&Progress { done: rows.len(), total, next: format!("{plant}: {name}") });
            let surrogate = surrogate.as_ref().map(|s| s.as_deref()).map_err(String::as_str);
            rows.push(run_case(plant, &scenario, &agents, name, surrogate, options));
        }
        relative_to_optimal(&mut rows[plant_rows..]);
    }
    progress(&Progress { done: total, total, next: String::new() });
    let results = ScaleResults {
        software_version: format!("fluidmas {}", env!("CARGO_PKG_VERSION")),
        duration_s: options.duration,
        start_s: options.start,
        seed: options.seed,
        max_agents: options.max_agents,
        optimal_max_pumps: options.optimal_max_pumps,
        surrogate_samples_per_agent: options.surrogate_samples_per_agent,
        surrogate_epochs: options.surrogate_epochs,
        rows,
    };
    write_results(&results, dir)?;
    Ok(results)
}

/// One controller on one plant: run, or the row that says why not. `surrogate`: the file MPC
/// and DMPC run on (`None`: the shipped one, or none), or why it could not be trained.
fn run_case(
    plant: &Plant,
    scenario: &Scenario,
    agents: &Agents,
    spec: &str,
    surrogate: Result<Option<&Path>, &str>,
    options: &Options,
) -> ScaleRow {
    // (Checked by [`Options::check`].)
    let (name, parameters) = controller_spec(spec).unwrap_or((spec, Vec::new()));
    let count = |kind: AgentKind| agents.list.iter().filter(|a| a.kind == kind).count();
    let (pumps, valves) = (count(AgentKind::Pump), count(AgentKind::Valve));
    let row = ScaleRow {
        plant: plant.to_string(),
        network: scenario.network.name.clone(),
        agents: agents.len(),
        pumps,
        valves,
        controller: spec.to_string(),
        status: Status::Ran,
        reason: None,
        control_steps: None,
        step_ms_median: None,
        step_ms_p99: None,
        step_us_per_agent: None,
        messages_per_step: None,
        bytes_per_step: None,
        total_cost: None,
        relative_to_optimal: None,
        wall_s: None,
    };
    let not = |status: Status, reason: String| ScaleRow { status, reason: Some(reason), ..row.clone() };
    if MODEL_BASED.contains(&name) && agents.len() > options.max_agents {
        return not(Status::Skipped, format!("{} agents, more than --max-agents {}", agents.len(), options.max_agents));
    }
    if name == "optimal" && pumps > options.optimal_max_pumps {
        return not(
            Status::Skipped,
            format!(
                "{pumps} pumps, more than --optimal-max-pumps {} (2^P patterns per step)",
                options.optimal_max_pumps
            ),
        );
    }
    let needs_surrogate = matches!(name, "mpc" | "dmpc");
    let text: Vec<(String, String)> = match surrogate {
        Err(reason) if needs_surrogate => return not(Status::Failed, reason.to_string()),
        Ok(Some(path)) if needs_surrogate => vec![("surrogate".into(), path.display().to_string())],
        _ => Vec::new(),
    };
    let max_demands = crate::runner::peak_demands(scenario, agents);
    let ctx = DesignContext::new(&scenario.network, agents, &max_demands);
    if let Err(e) = control::applicability(name, &text, &ctx) {
        let reason = if needs_surrogate && options.surrogate_samples_per_agent == 0 {
            format!("no surrogate (--surrogate-samples-per-agent 0): {e}")
        } else {
            e.to_string()
        };
        return not(Status::NotApplicable, reason);
    }
    let case = match scenario.clone().with_controller(name, &parameters) {
        Ok(s) => s.with_text_parameters(&text),
        Err(e) => return not(Status::Failed, e.to_string()),
    };
    match run(&case, &mut |_| {}) {
        Ok(result) => {
            let s = &result.summary;
            let steps = (s.duration_s / s.control_period_s).round() as u64;
            let per_step = |total: u64| total as f64 / steps.max(1) as f64;
            ScaleRow {
                control_steps: Some(steps),
                step_ms_median: Some(s.timing.compute_ms_median),
                step_ms_p99: Some(s.timing.compute_ms_p99),
                step_us_per_agent: Some(1e3 * s.timing.compute_ms_median / agents.len() as f64),
                messages_per_step: Some(per_step(s.messages)),
                bytes_per_step: Some(per_step(s.bytes)),
                total_cost: Some(s.total_cost),
                wall_s: Some(s.timing.wall_s),
                ..row
            }
        }
        Err(e) => not(Status::Failed, failure(&e)),
    }
}

/// A run's error as one line.
fn failure(e: &RunError) -> String {
    e.to_string().replace('\n', " ")
}

/// Each row's total cost over the optimal benchmark's on the same plant (`rows`: one plant's),
/// where the benchmark ran with a positive cost.
fn relative_to_optimal(rows: &mut [ScaleRow]) {
    let optimal = rows
        .iter()
        .find(|r| r.controller == "optimal" && r.status == Status::Ran)
        .and_then(|r| r.total_cost)
        .filter(|&c| c > 0.0);
    for r in rows {
        r.relative_to_optimal = optimal.zip(r.total_cost).map(|(o, c)| c / o);
    }
}

/// The header of `scale.csv`, in the order of [`ScaleRow`]'s fields.
const HEADER: [&str; 17] = [
    "plant",
    "network",
    "agents",
    "pumps",
    "valves",
    "controller",
    "status",
    "reason",
    "control_steps",
    "step_ms_median",
    "step_ms_p99",
    "step_us_per_agent",
    "messages_per_step",
    "bytes_per_step",
    "total_cost",
    "relative_to_optimal",
    "wall_s",
];

/// `scale.csv` (a number absent: an empty cell), `scale.json` and the two figures.
fn write_results(results: &ScaleResults, dir: &Path) -> Result<(), ScaleError> {
    let number = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.9}"));
    let records = results.rows.iter().map(|r| {
        vec![
            r.plant.clone(),
            r.network.clone(),
            r.agents.to_string(),
            r.pumps.to_string(),
            r.valves.to_string(),
            r.controller.clone(),
            r.status.name().to_string(),
            r.reason.clone().unwrap_or_default(),
            r.control_steps.map_or(String::new(), |n| n.to_string()),
            number(r.step_ms_median),
            number(r.step_ms_p99),
            number(r.step_us_per_agent),
            number(r.messages_per_step),
            number(r.bytes_per_step),
            number(r.total_cost),
            number(r.relative_to_optimal),
            number(r.wall_s),
        ]
    });
    let header = HEADER.iter().map(|h| h.to_string()).collect::<Vec<_>>();
    let path = dir.join("scale.csv");
    write_csv(&path, std::iter::once(header).chain(records)).map_err(|error| ScaleError::Io { path, error })?;
    let path = dir.join("scale.json");
    let json = serde_json::to_string_pretty(results)? + "\n";
    std::fs::write(&path, json).map_err(|error| ScaleError::Io { path, error })?;
    for (figure, chart) in charts(results) {
        draw_log_chart(&chart, &dir.join(format!("{figure}.svg")), &dir.join(format!("{figure}.png")))?;
    }
    Ok(())
}

/// The figures against the number of agents, one curve per controller that ran (log-log: a
/// controller that sends no messages has no curve in `scale_messages`): `scale_time` and
/// `scale_time_p99`, the median and the 99th percentile of the wall time per control step, and
/// `scale_messages`, the messages per control step.
pub fn charts(results: &ScaleResults) -> [(&'static str, Chart); 3] {
    let mut controllers: Vec<&str> = Vec::new();
    for r in &results.rows {
        if !controllers.contains(&r.controller.as_str()) {
            controllers.push(&r.controller);
        }
    }
    let curves = |y: &dyn Fn(&ScaleRow) -> Option<f64>| -> Vec<Curve> {
        controllers
            .iter()
            .map(|&name| {
                let mut points: Vec<(f64, f64)> = results
                    .rows
                    .iter()
                    .filter(|r| r.controller == name && r.status == Status::Ran)
                    .filter_map(|r| y(r).filter(|&v| v > 0.0).map(|v| (r.agents as f64, v)))
                    .collect();
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                Curve { label: name.to_string(), points, style: Style::LineMarkers }
            })
            .filter(|c| !c.points.is_empty())
            .collect()
    };
    let chart = |title: &str, y_label: &str, curves: Vec<Curve>| Chart {
        title: title.into(),
        x_label: "agents".into(),
        y_label: y_label.into(),
        curves,
    };
    [
        (
            "scale_time",
            chart(
                "Controller wall time per control step, median",
                "median wall time per step (ms)",
                curves(&|r| r.step_ms_median),
            ),
        ),
        (
            "scale_time_p99",
            chart(
                "Controller wall time per control step, 99th percentile",
                "p99 wall time per step (ms)",
                curves(&|r| r.step_ms_p99),
            ),
        ),
        ("scale_messages", chart("Messages per control step", "messages per step", curves(&|r| r.messages_per_step))),
    ]
}

impl ScaleResults {
    /// The "Scaling" section of `report.html`: the text, the figures (written beside the
    /// report in `scale/`) and a row per plant and controller. `escape` makes text safe for
    /// HTML, `image` turns a PNG path relative to the report's folder into the `src` of an
    /// `img`.
    pub fn html_section<E>(
        &self,
        escape: &dyn Fn(&str) -> String,
        image: &dyn Fn(&str) -> Result<String, E>,
    ) -> Result<String, E> {
        let results = self;
        let mut h = String::from("<section id=\"scaling\"><h2>Scaling</h2>\n");
        let _ = writeln!(
            h,
            "<p>Each controller on plants of growing size (the booster station and generated buildings of Z zones × V \
             consumers), {} s of the day profile from {} s each, one run at a time; per control step the controller's \
             wall time, the messages it sends and its cost relative to the optimal benchmark where that ran. The \
             numbers of this section are in results.json (<code>scale</code>) and \
             <a href=\"scale/scale.csv\">scale/scale.csv</a>; the whole study, with MPC, DMPC and the \
             benchmark to 100 agents and the others to 1,000: <code>fluidmas sweep scale</code> (docs/scale.md).</p>",
            results.duration_s, results.start_s
        );
        for (figure, caption) in [
            ("scale_time", "Median wall time per control step against the number of agents (log-log)."),
            (
                "scale_time_p99",
                "99th percentile of the wall time per control step against the number of agents (log-log).",
            ),
            ("scale_messages", "Messages per control step against the number of agents (log-log)."),
        ] {
            let _ = writeln!(
                h,
                "<figure id=\"fig-{figure}\"><img class=\"scale-plot\" alt=\"{caption}\" src=\"{}\"><figcaption>{caption} \
                 <a href=\"scale/{figure}.svg\">SVG</a></figcaption></figure>",
                image(&format!("scale/{figure}.png"))?
            );
        }
        h.push_str(
            "<table id=\"scale-table\"><tr><th>plant</th><th>agents</th><th>controller</th><th>median ms/step</th>\
             <th>p99 ms/step</th><th>messages/step</th><th>bytes/step</th><th>total cost</th><th>relative to optimal</th>\
             <th>note</th></tr>\n",
        );
        let cell = |v: Option<f64>| {
            v.map_or("<td class=\"na\">n/a</td>".to_string(), |v| format!("<td class=\"num\">{v:.4}</td>"))
        };
        for r in &results.rows {
            let _ = writeln!(
                h,
                "<tr data-controller=\"{}\" data-plant=\"{}\"><td>{}</td><td class=\"num\">{}</td><td>{}</td>{}{}{}{}{}{}<td>{}</td></tr>",
                escape(&r.controller),
                escape(&r.plant),
                escape(&r.plant),
                r.agents,
                escape(&r.controller),
                cell(r.step_ms_median),
                cell(r.step_ms_p99),
                cell(r.messages_per_step),
                cell(r.bytes_per_step),
                cell(r.total_cost),
                cell(r.relative_to_optimal),
                escape(r.reason.as_deref().unwrap_or(""))
            );
        }
        h.push_str("</table></section>\n");
        Ok(h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Options {
        Options {
            plants: vec![Plant::parse("1x2").unwrap(), Plant::parse("2x2").unwrap()],
            duration: 10.0,
            surrogate_samples_per_agent: 60,
            surrogate_epochs: 5,
            ..Options::default()
        }
    }

    #[test]
    fn the_plant_surrogate_is_cached_by_content_and_a_changed_network_is_trained_again() {
        let dir = std::env::temp_dir().join(format!("fluidmas-scale-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let options = Options { surrogate_samples_per_agent: 20, surrogate_epochs: 2, ..tiny() };
        let mut scenario = plant_scenario(&Plant::parse("1x2").unwrap(), &options).unwrap();
        let agents = Agents::from_network(&scenario.network, &scenario.weights);
        let first = plant_surrogate(&scenario, &agents, &options, &dir).unwrap().unwrap();
        let name = first.file_name().unwrap().to_string_lossy().to_string();
        assert!(name.starts_with("building_1x2.surrogate-") && name.ends_with(".json"), "{name}");
        let written = std::fs::metadata(&first).unwrap().modified().unwrap();
        // The same plant: read from the cache, not trained again.
        assert_eq!(plant_surrogate(&scenario, &agents, &options, &dir).unwrap().unwrap(), first);
        assert_eq!(std::fs::metadata(&first).unwrap().modified().unwrap(), written);
        // One parameter changed (a node 0.5 m higher): another name, trained again.
        scenario.network.nodes[1].elevation += 0.5;
        let changed = plant_surrogate(&scenario, &agents, &options, &dir).unwrap().unwrap();
        assert_ne!(changed, first);
        assert!(changed.is_file() && first.is_file());
        let s = learning::Surrogate::load(&changed).unwrap();
        s.check(&scenario.network, &agents, "changed").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn plants_parse_and_refuse_what_is_no_plant() {
        assert_eq!(Plant::parse("booster").unwrap(), Plant::Booster);
        assert_eq!(Plant::parse(" 20x4").unwrap(), Plant::Building { zones: 20, valves_per_zone: 4 });
        assert_eq!(Plant::parse("20x49").unwrap().to_string(), "20x49");
        for bad in ["", "20", "0x4", "4x0", "ax4", "4x", "booster2"] {
            let err = Plant::parse(bad).unwrap_err();
            assert!(err.to_string().contains("ZONESxVALVES_PER_ZONE"), "{bad}: {err}");
        }
        let (net, consumers_per_pump) = Plant::parse("3x2").unwrap().network().unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        assert_eq!((agents.len(), consumers_per_pump), (3 * (2 + 1), 6.0));
        let (net, consumers_per_pump) = Plant::Booster.network().unwrap();
        assert_eq!((Agents::from_network(&net, &agents::CostWeights::default()).len(), consumers_per_pump), (7, 5.0));
    }

    #[test]
    fn options_are_checked_before_any_run() {
        let out = std::env::temp_dir().join(format!("fluidmas-scale-bad-{}", std::process::id()));
        let bad = |o: Options| scale_sweep(&o, &out, &mut |_| {}).unwrap_err().to_string();
        let err = bad(Options { controllers: vec!["pid".into()], ..tiny() });
        assert!(err.contains("unknown controller 'pid'") && err.contains("market"), "{err}");
        let err = bad(Options { plants: vec![Plant::Booster, Plant::Booster], ..tiny() });
        assert!(err.contains("given twice"), "{err}");
        assert!(bad(Options { duration: 0.0, ..tiny() }).contains("--duration 0"));
        assert!(bad(Options { start: 1795.0, ..tiny() }).contains("--duration 10"));
        assert!(bad(Options { start: -1.0, ..tiny() }).contains("--start -1"));
        let err = bad(Options { controllers: vec!["dmpc:neighbourhood".into()], ..tiny() });
        assert!(err.contains("'neighbourhood' is not KEY=VALUE"), "{err}");
        let err = bad(Options { controllers: vec!["pid:rounds=2".into()], ..tiny() });
        assert!(err.contains("unknown controller 'pid'"), "{err}");
        assert!(!out.exists(), "nothing was written");
    }

    #[test]
    fn a_controller_of_the_study_takes_parameters_after_colons() {
        assert_eq!(controller_spec("market").unwrap(), ("market", vec![]));
        let (name, parameters) = controller_spec("dmpc:neighbourhood=1:rounds=2").unwrap();
        assert_eq!((name, parameters), ("dmpc", vec![("neighbourhood".into(), 1.0), ("rounds".into(), 2.0)]));
        let err = controller_spec("dmpc:rounds=two").unwrap_err().to_string();
        assert!(err.contains("'two' of rounds is not a number"), "{err}");
    }

    #[test]
    fn the_window_is_the_day_profile_from_start() {
        let options = Options { start: 750.0, duration: 10.0, ..tiny() };
        let s = plant_scenario(&Plant::parse("1x2").unwrap(), &options).unwrap();
        let (net, peak) = Plant::parse("1x2").unwrap().network().unwrap();
        let day = plant_day_profile(&net, peak, options.seed);
        assert_eq!(s.profile.at(0.0), day.at(750.0));
        assert_eq!(s.profile.at(9.5), day.at(759.5));
        assert_eq!((s.duration, s.profile.valves.len()), (10.0, 2));
    }

    #[test]
    fn every_controller_has_a_row_on_every_tiny_plant() {
        let out = std::env::temp_dir().join(format!("fluidmas-scale-tiny-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let mut calls = 0;
        let options = tiny();
        let r = scale_sweep(&options, &out, &mut |_| calls += 1).unwrap();
        let controllers = control::catalogue();
        assert_eq!(r.rows.len(), 2 * controllers.len());
        assert!(calls > r.rows.len(), "told before each run and at the end");
        for plant in ["1x2", "2x2"] {
            for c in &controllers {
                let row = r.rows.iter().find(|x| x.plant == plant && x.controller == c.name).expect("a row");
                let learned = c.name.starts_with("madrl");
                // MADRL has no policy for a generated plant; everything else runs.
                let expected = if learned { Status::NotApplicable } else { Status::Ran };
                assert_eq!(row.status, expected, "{plant} {}: {:?}", c.name, row.reason);
                if learned {
                    assert!(row.reason.as_deref().unwrap().contains("policy"), "{:?}", row.reason);
                    continue;
                }
                let (median, p99) = (row.step_ms_median.unwrap(), row.step_ms_p99.unwrap());
                assert!(median.is_finite() && median > 0.0 && p99 >= median, "{plant} {}: {median} {p99}", c.name);
                assert_eq!(row.control_steps, Some(20), "10 s at 0.5 s");
                assert!(row.total_cost.unwrap().is_finite());
                assert!(row.relative_to_optimal.is_some(), "the benchmark runs on 1 and 2 pumps");
            }
            let market = r.rows.iter().find(|x| x.plant == plant && x.controller == "market").unwrap();
            assert!(market.messages_per_step.unwrap() > 0.0 && market.bytes_per_step.unwrap() > 0.0);
            let optimal = r.rows.iter().find(|x| x.plant == plant && x.controller == "optimal").unwrap();
            assert_eq!(optimal.relative_to_optimal, Some(1.0));
        }
        assert_eq!(r.rows.iter().find(|x| x.plant == "2x2").unwrap().agents, 6);
        let csv = std::fs::read_to_string(out.join("scale.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1 + r.rows.len());
        assert!(csv.starts_with(&HEADER.join(",")));
        let json: ScaleResults =
            serde_json::from_str(&std::fs::read_to_string(out.join("scale.json")).unwrap()).unwrap();
        assert_eq!(json, r);
        for f in ["scale_time.svg", "scale_time.png", "scale_time_p99.png", "scale_messages.svg", "scale_messages.png"]
        {
            assert!(out.join(f).is_file(), "{f}");
        }
        let (net, _) = Plant::parse("2x2").unwrap().network().unwrap();
        let cached = learning::cache::cache_path(&out.join("surrogates/building_2x2.toml"), &net);
        assert!(cached.is_file(), "{}", cached.display());
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn limits_skip_and_the_reasons_say_why_in_the_report_section_too() {
        let root = std::env::temp_dir().join(format!("fluidmas-scale-limits-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let out = root.join("scale");
        let options = Options {
            plants: vec![Plant::parse("2x2").unwrap()],
            controllers: ["optimal", "mpc", "market", "constant-pressure"].map(String::from).to_vec(),
            max_agents: 5,
            surrogate_samples_per_agent: 0,
            ..tiny()
        };
        let r = scale_sweep(&options, &out, &mut |_| {}).unwrap();
        let by = |c: &str| r.rows.iter().find(|x| x.controller == c).unwrap();
        assert_eq!(by("optimal").status, Status::Skipped);
        assert!(by("optimal").reason.as_deref().unwrap().contains("--max-agents 5"));
        assert_eq!(by("mpc").status, Status::Skipped);
        assert_eq!((by("market").status, by("constant-pressure").status), (Status::Ran, Status::Ran));
        assert_eq!(by("market").relative_to_optimal, None, "no benchmark ran");
        let options = Options { max_agents: 100, optimal_max_pumps: 1, ..options };
        let r = scale_sweep(&options, &out, &mut |_| {}).unwrap();
        let by = |c: &str| r.rows.iter().find(|x| x.controller == c).unwrap();
        assert!(by("optimal").reason.as_deref().unwrap().contains("--optimal-max-pumps 1"));
        assert_eq!(by("mpc").status, Status::NotApplicable);
        assert!(by("mpc").reason.as_deref().unwrap().contains("no surrogate"), "{:?}", by("mpc").reason);
        let image = |p: &str| Ok::<_, ()>(format!("data:{p}"));
        let html = r.html_section(&|s| s.replace('<', "&lt;"), &image).unwrap();
        assert!(html.starts_with("<section id=\"scaling\">"), "{html}");
        assert!(html.contains("src=\"data:scale/scale_time.png\"") && html.contains("scale/scale_messages.svg"));
        assert_eq!(html.matches("<tr data-controller=").count(), 4);
        assert!(html.contains("--optimal-max-pumps 1"), "the reasons are shown");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
