//! Training MADRL agents (`fluidmas train madrl`): MAAC on the environment of
//! [`learning::env`] over the scenario's network, with checkpoints that resume, the training
//! curve as CSV and figure, the wall time, and the trained policy file.
//!
//! With an [`Evaluation`] the actors are run through the evaluation scenario (the 30-min day)
//! every so many episodes, by the same controller (`madrl-central`/`madrl-partial`) and runner
//! as `fluidmas run`; the day's total cost and flow deviation go into the curve, and the policy
//! kept is, among the checkpoints below proportional pressure (run once on the same day) on
//! both the cost and the mean flow deviation by [`REFERENCE_MARGIN`], the one of the lowest day
//! cost; else, among those below it on both, the one farthest below it on the nearer of the two
//! measures; where none is below, the one of the lowest day score (with shaping: cost +
//! W·Σ|ΔQ|). The evaluation reads the actors only, so
//! training itself is as without it (same seed, same curve and networks).
//!
//! Files in the output folder: `checkpoint.safetensors` (everything to resume), `curve.csv`
//! (one row per round of parallel episodes; `day_cost`, `day_flow_deviation` where evaluated),
//! `curve.svg`/`.png`, `policy.safetensors` (the actors, what `madrl-central`/`madrl-partial`
//! load: the best evaluated ones, or the last without evaluation), `last.safetensors` (the
//! actors of the last evaluation) and `training.json` (settings, episodes, wall time, final
//! reward, best day cost).

use std::path::{Path, PathBuf};

use agents::{AgentKind, Agents};
use hydraulics::Network;
use learning::env::{EnvConfig, MultiAgentEnv, ObservationSet};
use learning::maac::MaacConfig;
use learning::maac::policy::{Policy, PolicyMeta};
use learning::maac::train::{CurvePoint, TrainError, Trainer};
use serde::Serialize;

use crate::output::write_csv;
use crate::plot::{Panel, PlotError, Series, draw_lines};
use crate::runner::run;
use crate::scenario::Scenario;

/// The scenario `fluidmas train madrl` evaluates on by default (booster station), relative to
/// the workspace.
pub const EVALUATION_DAY: &str = "data/scenarios/day30min.toml";
/// How often it evaluates by default (episodes): every 5 rounds of 12 episodes, each
/// evaluation one 30-min day (about 0.5 s) for the actors and one for the target actors.
pub const EVALUATE_EVERY: u64 = 60;

/// How far below the reference a checkpoint must be on both measures, as a fraction of the
/// reference's, to be preferred before one that is below it by less (2 %).
pub const REFERENCE_MARGIN: f64 = 0.02;

/// Evaluation during training: the actors on a scenario (the network must be the one trained
/// on), every `every` episodes (at the end of the round that reaches a multiple) and at the end.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// A scenario file, e.g. `data/scenarios/day30min.toml`.
    pub scenario: PathBuf,
    pub every: u64,
}

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub observation: ObservationSet,
    /// Episodes in all (counted over the parallel environments, as the reference does).
    pub episodes: u64,
    pub seed: u64,
    pub out: PathBuf,
    /// Continue from `out/checkpoint.safetensors`.
    pub resume: bool,
    /// Write a checkpoint every this many rounds.
    pub checkpoint_every: u64,
    pub env: EnvConfig,
    pub maac: MaacConfig,
    /// `KEY=VALUE` settings applied over `env` and `maac` ([`apply_params`]); kept in
    /// `out/params.txt`, which a resumed run reads instead.
    pub params: Vec<String>,
    /// Evaluate on a day during training and keep the best checkpoint (none: keep the last).
    pub evaluation: Option<Evaluation>,
}

/// The hyperparameters fluidmas trains with: the reference's, with the changes
/// `docs/madrl.md` gives reasons for (fewer, larger steps for a 15-minute budget on 2 cores).
pub fn default_maac(seed: u64) -> MaacConfig {
    MaacConfig {
        envs: 12,
        batch: 128,
        steps_per_update: 12,
        updates_per_cycle: 3,
        actor_hidden: 64,
        critic_hidden: 64,
        tau: 0.01,
        gamma: 0.9,
        reward_scale: 100.0,
        seed,
        ..MaacConfig::default()
    }
}

/// The `--param` settings of the shipped policies (`docs/madrl.md`), which `fluidmas reproduce
/// --retrain` trains with: set points of the local loops with the pumps on scaled proportional
/// pressure curves (`actions=curves`), on day-like demands, the reward shaped by the flow
/// deviation (W = 0.3), the valves' factors within 0.5 % of 1 (valve span 0.005) and the pumps'
/// gains within 12.5 % (partial) or 6.25 % (central) of the designed curve.
pub fn shipped_params(set: ObservationSet) -> Vec<String> {
    let pump_span = match set {
        ObservationSet::Partial => "pump_span=0.125",
        ObservationSet::Central => "pump_span=0.0625",
    };
    ["actions=curves", "walk=0.02", "deviation_weight=0.3", "valve_span=0.005", pump_span]
        .iter()
        .map(|p| p.to_string())
        .collect()
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum MadrlError {
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("--param {param}: {message}")]
    Param { param: String, message: String },
    #[error("evaluation on {scenario}: {message}")]
    Evaluate { scenario: PathBuf, message: String },
}

/// Apply `KEY=VALUE` texts (`fluidmas train madrl --param`) to the settings: the
/// environment's `levels` (action levels M), `episode` and `hold` (s) and `max_demand` (m³/h),
/// or any field of [`MaacConfig`] by its name (`batch`,
/// `gamma`, `reward_scale`, …). Unknown keys and values of the wrong kind are errors that list
/// what is accepted.
pub fn apply_params(env: &mut EnvConfig, maac: &mut MaacConfig, params: &[String]) -> Result<(), MadrlError> {
    for param in params {
        let fail = |message: String| MadrlError::Param { param: param.clone(), message };
        let (key, text) = param.split_once('=').ok_or_else(|| fail("expected KEY=VALUE".into()))?;
        let (key, text) = (key.trim(), text.trim());
        let positive = || {
            text.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x > 0.0)
                .ok_or_else(|| fail(format!("{key} must be a positive number")))
        };
        let non_negative = |rule: &str| {
            text.parse::<f64>().ok().filter(|x| x.is_finite() && *x >= 0.0).ok_or_else(|| fail(rule.into()))
        };
        match key {
            "levels" => env.levels = text.parse().map_err(|_| fail("levels must be a whole number ≥ 2".into()))?,
            "episode" => env.episode = positive()?,
            "hold" => env.hold = positive()?,
            "max_demand" => env.max_demand = positive()?,
            "walk" => env.walk = non_negative("walk must be a flow step ≥ 0 (m³/h)")?,
            "delta" => env.delta = non_negative("delta must be a step ≥ 0 (0: levels)")?,
            "actions" => {
                (env.set_points, env.pump_curves) = match text {
                    "levels" => (false, false),
                    "setpoint" => (true, false),
                    "curves" => (true, true),
                    _ => return Err(fail("actions must be levels, setpoint or curves".into())),
                }
            }
            "deviation_weight" => env.deviation_weight = non_negative("deviation_weight must be a weight ≥ 0")?,
            "valve_span" | "pump_span" => {
                let span = text
                    .parse::<f64>()
                    .ok()
                    .filter(|s| s.is_finite() && *s > 0.0 && *s < 1.0)
                    .ok_or_else(|| fail(format!("{key} must be a span in (0, 1)")))?;
                *(if key == "valve_span" { &mut env.spans.valve } else { &mut env.spans.pump }) = span;
            }
            "seed" => return Err(fail("the seed is set with --seed".into())),
            _ => {
                let mut fields = serde_json::to_value(*maac).map_err(|e| fail(e.to_string()))?;
                let map = fields.as_object_mut().ok_or_else(|| fail("hyperparameters are not a table".into()))?;
                let Some(slot) = map.get_mut(key) else {
                    let mut names: Vec<&str> = map.keys().map(String::as_str).filter(|k| *k != "seed").collect();
                    names.extend(ENV_PARAMS);
                    return Err(fail(format!("unknown hyperparameter '{key}'; known: {}", names.join(", "))));
                };
                *slot = if slot.is_u64() {
                    let whole = text.parse::<u64>().map_err(|_| fail(format!("{key} must be a whole number")))?;
                    serde_json::Value::from(whole)
                } else {
                    let x: f64 = text.parse().map_err(|_| fail(format!("{key} must be a number")))?;
                    if !x.is_finite() {
                        return Err(fail(format!("{key} must be finite")));
                    }
                    serde_json::Value::from(x)
                };
                *maac = serde_json::from_value(fields).map_err(|e| fail(e.to_string()))?;
                maac.check().map_err(fail)?;
            }
        }
    }
    Ok(())
}

/// The environment's settings that `--param` takes besides the fields of [`MaacConfig`].
const ENV_PARAMS: [&str; 10] = [
    "levels",
    "episode",
    "hold",
    "max_demand",
    "walk",
    "delta",
    "actions",
    "deviation_weight",
    "valve_span",
    "pump_span",
];

/// The record of a training run (`training.json`).
#[derive(Debug, Clone, Serialize)]
pub struct TrainSummary {
    pub observation: &'static str,
    pub episodes: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub seed: u64,
    pub wall_s: f64,
    /// Mean episode return of the last 10 % of the rounds.
    pub final_reward: f64,
    pub maac: MaacConfig,
    pub levels: usize,
    /// Episode length and demand hold (s), largest demand (m³/h).
    pub episode: f64,
    pub hold: f64,
    pub max_demand: f64,
    /// Demand random-walk step (m³/h; 0: the paper's uniform draws).
    pub walk: f64,
    /// Smallest step of Δ-actions (0: levels).
    pub delta: f64,
    /// The actions are set points of the local loops (`--param actions=setpoint` or `curves`).
    pub set_points: bool,
    /// Spans of the valves' factors and of the pumps' gains (`--param valve_span`, `pump_span`;
    /// set points only).
    pub valve_span: f64,
    pub pump_span: f64,
    /// The pumps' designed proportional pressure curves (Δp_0 bar, l_prop bar per m³/h) that
    /// their set points scale (`--param actions=curves`; empty otherwise).
    pub pump_curves: Vec<(f64, f64)>,
    /// Reward shaping weight W of the flow deviation (`--param deviation_weight`; 0: none).
    pub deviation_weight: f64,
    /// The lowest total cost on the evaluation scenario and the episode it was reached at (the
    /// policy kept), where evaluated.
    pub best_day_cost: Option<f64>,
    pub best_episode: Option<u64>,
    /// The mean flow deviation (m³/h) of that policy on the evaluation scenario, where it was
    /// evaluated in this run (not after `--resume`).
    pub best_day_flow_deviation: Option<f64>,
    /// The reference controller's total cost and mean flow deviation (m³/h) on the evaluation
    /// scenario (`proportional-pressure`, S = 1.0), where evaluated.
    pub reference_day_cost: Option<f64>,
    pub reference_day_flow_deviation: Option<f64>,
    /// Whether the policy kept is below the reference on both measures (the selection rule
    /// prefers such a checkpoint), and whether by [`REFERENCE_MARGIN`] on both (preferred
    /// before that), where evaluated.
    pub best_below_reference: Option<bool>,
    pub best_below_reference_by_margin: Option<bool>,
    /// Wall time of the evaluations (s), besides `wall_s` of training.
    pub evaluation_s: f64,
    /// The `--param` settings this run was made with.
    pub params: Vec<String>,
    pub threads: usize,
}

fn write(path: &Path, text: &str) -> Result<(), MadrlError> {
    std::fs::write(path, text).map_err(|e| MadrlError::Io { path: path.to_path_buf(), message: e.to_string() })
}

/// Train as `options` say; `progress` hears every round and the episode target.
pub fn train(
    network: &Network,
    options: &TrainOptions,
    progress: &mut dyn FnMut(&CurvePoint, u64),
) -> Result<TrainSummary, MadrlError> {
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| MadrlError::Io { path: out.clone(), message: e.to_string() })?;
    let params_file = out.join("params.txt");
    let params = if options.resume {
        match std::fs::read_to_string(&params_file) {
            Ok(text) => text.lines().map(str::trim).filter(|l| !l.is_empty()).map(String::from).collect(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(MadrlError::Io { path: params_file, message: e.to_string() }),
        }
    } else {
        options.params.clone()
    };
    let (mut env, mut maac) = (EnvConfig { observation: options.observation, ..options.env }, options.maac);
    apply_params(&mut env, &mut maac, &params)?;
    if !options.resume {
        write(&params_file, &params.iter().map(|p| format!("{p}\n")).collect::<String>())?;
    }
    let day = options.evaluation.as_ref().map(|e| DayEvaluation::new(e, options.observation, out)).transpose()?;
    if let Some(day) = &day {
        // set points act through the local loops the evaluation (and `fluidmas run`) runs
        env.local = day.scenario.local;
    }
    let curves = if env.pump_curves {
        let agents = agents::Agents::from_network(network, &env.weights);
        // the peaks of the evaluation day, else `max_demand` at every valve
        let peaks = match &day {
            Some(day) => crate::runner::peak_demands(&day.scenario, &agents),
            None => agents.list.iter().map(|a| if a.kind == AgentKind::Valve { env.max_demand } else { 0.0 }).collect(),
        };
        design_pump_curves(network, &agents, &peaks)?
    } else {
        Vec::new()
    };
    let envs = (0..options.maac.envs)
        .map(|_| {
            if env.pump_curves {
                MultiAgentEnv::with_pump_curves(network.clone(), env, &curves)
            } else {
                MultiAgentEnv::new(network.clone(), env)
            }
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(TrainError::from)?;
    let agents = envs.first().map(|e| e.agents().clone());
    let ids: Vec<String> = agents.map(|a| a.list.iter().map(|x| x.id.clone()).collect()).unwrap_or_default();
    let checkpoint = out.join("checkpoint.safetensors");
    let mut trainer = if options.resume { Trainer::resume(envs, &checkpoint)? } else { Trainer::new(envs, maac)? };
    let policy_path = out.join("policy.safetensors");
    let policy = |trainer: &Trainer<MultiAgentEnv>, actors: &learning::maac::nets::Actors, note: String| {
        let meta = PolicyMeta {
            observation: options.observation,
            levels: env.levels,
            agents: ids.clone(),
            obs_dim: trainer.maac.shape.obs_dim,
            actor_hidden: trainer.config().actor_hidden,
            note,
            network_fingerprint: Some(network.fingerprint()),
        };
        Policy::new(meta, actors.clone())
            .with_delta(env.delta)
            .with_set_points(env.set_points)
            .with_pump_curves(curves.clone())
            .with_spans(env.spans)
    };
    let recipe = |trainer: &Trainer<MultiAgentEnv>| {
        format!(
            "fluidmas train madrl --observation {} --episodes {} --seed {}{}",
            options.observation.name(),
            options.episodes,
            trainer.config().seed,
            params.iter().map(|p| format!(" --param {p}")).collect::<String>(),
        )
    };
    let mut best = trainer
        .curve
        .iter()
        .flat_map(|p| [p.day_cost, p.target_day_cost].map(|c| c.map(|c| (c, p.episode))))
        .flatten()
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let mut best_deviation = None;
    // the standing and the day score of the best so far (the cost where there is no shaping;
    // a resumed run with shaping starts afresh, its curve holding no summed deviations; its
    // standing against the reference is unknown after a resume: not below)
    let mut best_rank = if env.deviation_weight > 0.0 { None } else { best.map(|b| (Standing::Above, b.0)) };
    let mut evaluation_s = 0.0;
    while trainer.episodes() < options.episodes {
        let point = trainer.round()?;
        if let (Some(day), Some(e)) = (&day, &options.evaluation) {
            let (now, width) = (trainer.episodes(), options.maac.envs as u64);
            let due = now / e.every.max(1) > now.saturating_sub(width) / e.every.max(1);
            if due || now >= options.episodes {
                let started = std::time::Instant::now();
                // the actors, then their soft-updated average (the target actors)
                for (k, which) in ["actors", "target actors"].into_iter().enumerate() {
                    let actors = if k == 0 { &trainer.maac.actors } else { &trainer.maac.target_actors };
                    let note = format!("{} — {which} of episode {now}", recipe(&trainer));
                    let (cost, deviation, summed) = day.evaluate(&policy(&trainer, actors, note))?;
                    // the day measure trained on: the cost, plus the shaping's W·Σ|ΔQ|
                    let score = cost + env.deviation_weight * summed;
                    if let Some(p) = trainer.curve.last_mut() {
                        if k == 0 {
                            (p.day_cost, p.day_flow_deviation) = (Some(cost), Some(deviation));
                        } else {
                            p.target_day_cost = Some(cost);
                        }
                    }
                    let rank = Standing::rank(cost, deviation, score, day.reference);
                    if replaces(rank, best_rank) {
                        (best, best_deviation, best_rank) = (Some((cost, now)), Some(deviation), Some(rank));
                        std::fs::copy(&day.candidate, &policy_path)
                            .map_err(|e| MadrlError::Io { path: policy_path.clone(), message: e.to_string() })?;
                    }
                }
                evaluation_s += started.elapsed().as_secs_f64();
            }
        }
        progress(trainer.curve.last().unwrap_or(&point), options.episodes);
        if trainer.round.is_multiple_of(options.checkpoint_every.max(1)) {
            trainer.save_checkpoint(&checkpoint)?;
            write_curve(&trainer.curve, options.observation, out)?;
        }
    }
    trainer.save_checkpoint(&checkpoint)?;
    write_curve(&trainer.curve, options.observation, out)?;
    let config = trainer.config();
    let tail = (trainer.curve.len() / 10).max(1);
    let final_reward = trainer.curve.iter().rev().take(tail).map(|p| p.reward).sum::<f64>() / tail as f64;
    let summary = TrainSummary {
        observation: options.observation.name(),
        episodes: trainer.episodes(),
        env_steps: trainer.env_steps,
        updates: trainer.updates,
        seed: config.seed,
        wall_s: trainer.wall_s,
        final_reward,
        maac: config,
        levels: env.levels,
        episode: env.episode,
        hold: env.hold,
        max_demand: env.max_demand,
        walk: env.walk,
        delta: env.delta,
        set_points: env.set_points,
        valve_span: env.spans.valve,
        pump_span: env.spans.pump,
        pump_curves: curves.clone(),
        deviation_weight: env.deviation_weight,
        best_day_cost: best.map(|b| b.0),
        best_episode: best.map(|b| b.1),
        best_day_flow_deviation: best_deviation,
        reference_day_cost: day.as_ref().map(|d| d.reference.0),
        reference_day_flow_deviation: day.as_ref().map(|d| d.reference.1),
        best_below_reference: day.as_ref().map(|_| best_rank.is_some_and(|r| r.0 >= Standing::Below)),
        best_below_reference_by_margin: day.as_ref().map(|_| best_rank.is_some_and(|r| r.0 == Standing::ByMargin)),
        evaluation_s,
        params: params.clone(),
        threads: rayon::current_num_threads(),
    };
    if day.is_none() {
        let note = format!(
            "{}: {} updates, {:.0} s wall on {} threads, final episode reward {:.4}",
            recipe(&trainer),
            summary.updates,
            summary.wall_s,
            summary.threads,
            final_reward
        );
        policy(&trainer, &trainer.maac.actors, note).save(&policy_path).map_err(TrainError::from)?;
    }
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| MadrlError::Io { path: out.clone(), message: e.to_string() })?;
    write(&out.join("training.json"), &json)?;
    Ok(summary)
}

/// An evaluated checkpoint against the reference: above it on cost or deviation, below it on
/// both, or below it on both by [`REFERENCE_MARGIN`] of the reference's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Standing {
    Above,
    Below,
    ByMargin,
}

impl Standing {
    /// How a day of total cost `cost`, mean flow deviation `deviation` (m³/h) and score `score`
    /// stands against the reference's `(cost, deviation)`, and the measure it is ranked by
    /// within its standing (lower is better): by the margin, the cost; below, minus the smaller
    /// of its two relative margins; above, the score.
    fn rank(cost: f64, deviation: f64, score: f64, reference: (f64, f64)) -> (Standing, f64) {
        let margin = (1.0 - cost / reference.0).min(1.0 - deviation / reference.1);
        if margin > REFERENCE_MARGIN {
            (Standing::ByMargin, cost)
        } else if margin > 0.0 {
            (Standing::Below, -margin)
        } else {
            (Standing::Above, score)
        }
    }
}

/// The checkpoint rule: whether an evaluated checkpoint (its standing and the measure it is
/// ranked by within it, [`Standing::rank`]) replaces the best so far (the same, none before the
/// first): the better standing wins; between two alike, the lower measure.
fn replaces(candidate: (Standing, f64), best: Option<(Standing, f64)>) -> bool {
    best.is_none_or(|(standing, measure)| candidate.0 > standing || (candidate.0 == standing && candidate.1 < measure))
}

/// The pumps' proportional pressure curves (Δp_0 bar, l_prop bar per m³/h), in agent order,
/// designed for the valves' design flows `design_flows` (m³/h per agent) as the controller
/// `proportional-pressure` designs them ([`control::design::design_pressure_curves`]): the
/// curves that `--param actions=curves` scales.
pub fn design_pump_curves(
    network: &Network,
    agents: &Agents,
    design_flows: &[f64],
) -> Result<Vec<(f64, f64)>, MadrlError> {
    let designed = control::design::design_pressure_curves(network, agents, design_flows, true).map_err(|e| {
        MadrlError::Param { param: "actions=curves".into(), message: format!("pump curve design: {e}") }
    })?;
    Ok(designed.into_iter().map(|(c, _)| (c.constant, c.slope)).collect())
}

/// The controller whose day a checkpoint should beat on both measures: proportional pressure at
/// S = 1.0 (the `proportional-pressure` defaults).
pub const REFERENCE_CONTROLLER: &str = "proportional-pressure";

/// The evaluation scenario with the MADRL controller of the observation set, the file the
/// actors under evaluation are written to (`last.safetensors`), and the reference controller's
/// total cost and mean flow deviation (m³/h) on the same scenario.
struct DayEvaluation {
    scenario: Scenario,
    candidate: PathBuf,
    reference: (f64, f64),
}

impl DayEvaluation {
    fn new(e: &Evaluation, set: ObservationSet, out: &Path) -> Result<Self, MadrlError> {
        let fail = |message: String| MadrlError::Evaluate { scenario: e.scenario.clone(), message };
        let loaded = Scenario::load(&e.scenario).map_err(|err| fail(err.to_string()))?;
        let reference = loaded
            .clone()
            .with_controller(REFERENCE_CONTROLLER, &[])
            .map_err(|err| fail(err.to_string()))
            .and_then(|s| run(&s, &mut |_| {}).map_err(|err| fail(format!("{REFERENCE_CONTROLLER}: {err}"))))?
            .summary;
        let scenario =
            loaded.with_controller(&format!("madrl-{}", set.name()), &[]).map_err(|err| fail(err.to_string()))?;
        Ok(DayEvaluation {
            scenario,
            candidate: out.join("last.safetensors"),
            reference: (reference.total_cost, reference.flow_deviation_mean),
        })
    }

    /// Total cost, mean flow deviation (m³/h) and the flow deviation summed over valves and
    /// samples, Σ|ΔQ| (m³/h), of `policy` on the scenario, run as `fluidmas run SCENARIO
    /// --controller madrl-SET --param policy=FILE` runs it.
    fn evaluate(&self, policy: &Policy) -> Result<(f64, f64, f64), MadrlError> {
        policy.save(&self.candidate).map_err(TrainError::from)?;
        let scenario =
            self.scenario.clone().with_text_parameters(&[("policy".into(), self.candidate.display().to_string())]);
        let r = run(&scenario, &mut |_| {})
            .map_err(|err| MadrlError::Evaluate { scenario: self.scenario.path.clone(), message: err.to_string() })?;
        let valves = r.agents.valves().count();
        let summed = r.summary.flow_deviation_mean * (valves * r.record.time.len()) as f64;
        Ok((r.summary.total_cost, r.summary.flow_deviation_mean, summed))
    }
}

/// `curve.csv` and its figure: episode reward and losses over episodes.
fn write_curve(curve: &[CurvePoint], set: ObservationSet, out: &Path) -> Result<(), MadrlError> {
    let path = out.join("curve.csv");
    let header = CurvePoint::CSV_HEADER.map(String::from);
    write_csv(&path, std::iter::once(header).chain(curve.iter().map(CurvePoint::csv_record)))
        .map_err(|e| MadrlError::Io { path, message: e.to_string() })?;
    let line = |label: &str, f: &dyn Fn(&CurvePoint) -> f64| Series {
        label: label.into(),
        points: curve.iter().map(|p| (p.episode as f64, f(p))).collect(),
        reference: false,
    };
    let mut panels = vec![
        Panel {
            title: "episode reward (mean over the parallel episodes)".into(),
            y_label: "Σ r = −Σ c_global".into(),
            series: vec![line("reward", &|p| p.reward)],
        },
        Panel {
            title: "losses".into(),
            y_label: "loss".into(),
            series: vec![line("critic", &|p| p.critic_loss), line("policy", &|p| p.policy_loss)],
        },
    ];
    let evaluated: Vec<(f64, f64)> = curve.iter().filter_map(|p| Some((p.episode as f64, p.day_cost?))).collect();
    if !evaluated.is_empty() {
        panels.insert(
            1,
            Panel {
                title: "total cost of the actors on the evaluation day".into(),
                y_label: "day cost".into(),
                series: vec![
                    Series { label: "actors".into(), points: evaluated, reference: false },
                    Series {
                        label: "target actors".into(),
                        points: curve.iter().filter_map(|p| Some((p.episode as f64, p.target_day_cost?))).collect(),
                        reference: false,
                    },
                ],
            },
        );
    }
    let last = curve.last().map_or(1.0, |p| p.episode as f64);
    draw_lines(
        &format!("MAAC training, {} observations", set.name()),
        "episode",
        (0.0, last),
        &panels,
        &out.join("curve.svg"),
        &out.join("curve.png"),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_below_the_reference_on_both_measures_by_the_margin_is_kept_before_a_cheaper_one() {
        use Standing::{Above, Below, ByMargin};
        assert!(replaces((Above, 90.0), None), "the first is kept");
        assert!(replaces((Above, 70.0), Some((Above, 80.0))) && !replaces((Above, 85.0), Some((Above, 80.0))));
        assert!(replaces((Below, -0.001), Some((Above, 66.0))), "below the reference beats a lower score");
        assert!(!replaces((Above, 60.0), Some((Below, -0.001))));
        assert!(replaces((ByMargin, 74.0), Some((Below, -0.015))), "by the margin beats one below by less");
        assert!(!replaces((Below, -0.015), Some((ByMargin, 74.0))));
        assert!(
            replaces((ByMargin, 70.0), Some((ByMargin, 74.0))) && !replaces((ByMargin, 75.0), Some((ByMargin, 74.0)))
        );
        // against proportional pressure's 76.59 and 0.01147 m³/h on the day (score 100)
        let day = |cost, deviation| Standing::rank(cost, deviation, 100.0, (76.59, 0.01147));
        assert_eq!(day(74.0, 0.0112), (ByMargin, 74.0), "2.1 % and 2.4 % below: ranked by cost");
        assert_eq!(day(74.0, 0.0115), (Above, 100.0), "above on deviation: ranked by score");
        // below by 0.1 % and 0.3 %, and by 4 % and 1 %: the latter is farther below on the nearer
        let (near, far) = (day(76.51, 0.01144), day(73.5, 0.011355));
        assert!(near.0 == Below && far.0 == Below && replaces(far, Some(near)) && !replaces(near, Some(far)));
        assert!((far.1 + 0.01).abs() < 1e-3, "{far:?}");
    }

    #[test]
    fn params_set_environment_and_maac_settings_or_name_what_is_wrong() {
        let (mut env, mut maac) = (EnvConfig::default(), default_maac(1));
        let params = ["levels=20", "hold = 2", "batch=256", "gamma=0.95", "reward_scale=30"].map(String::from);
        apply_params(&mut env, &mut maac, &params).unwrap();
        assert_eq!((env.levels, env.hold), (20, 2.0));
        apply_params(&mut env, &mut maac, &["walk=0.02".into(), "delta=0.05".into()]).unwrap();
        assert_eq!((env.walk, env.delta), (0.02, 0.05));
        apply_params(&mut env, &mut maac, &["actions=setpoint".into()]).unwrap();
        assert!(env.set_points && !env.pump_curves);
        apply_params(&mut env, &mut maac, &["actions=curves".into(), "deviation_weight=0.5".into()]).unwrap();
        assert!(env.set_points && env.pump_curves && env.deviation_weight == 0.5);
        apply_params(&mut env, &mut maac, &["valve_span=0.1".into(), "pump_span=0.25".into()]).unwrap();
        assert_eq!((env.spans.valve, env.spans.pump), (0.1, 0.25));
        assert_eq!((maac.batch, maac.gamma, maac.reward_scale), (256, 0.95, 30.0));
        let mut error = |p: &str| apply_params(&mut env, &mut maac, &[p.to_string()]).unwrap_err().to_string();
        let e = error("bogus=1");
        assert!(e.contains("bogus") && e.contains("batch") && e.contains("levels"), "{e}");
        assert!(error("batch=2.5").contains("whole number"));
        assert!(error("gamma=2").contains("gamma"));
        assert!(error("hold=-1").contains("hold"));
        assert!(error("walk=-0.1").contains("walk") && error("delta=x").contains("delta"));
        assert!(error("seed=3").contains("--seed"));
        assert!(error("actions=speed").contains("levels, setpoint or curves"));
        assert!(error("deviation_weight=-1").contains("deviation_weight"));
        assert!(error("valve_span=1").contains("valve_span") && error("pump_span=0").contains("pump_span"));
        assert!(error("tau").contains("KEY=VALUE"));
        assert!(error("critic_hidden=30").contains("multiple of heads"));
    }
}
