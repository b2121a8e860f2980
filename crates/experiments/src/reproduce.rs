//! `fluidmas reproduce`: the study of the paper's section 3 in one call. Every run — each
//! controller on the day profile, the conventional strategies over the safety factor, the 30-s
//! start-up, the DMPC communication rounds, the market's bidding rounds and the disruption sweep —
//! is one job of one list, run in parallel (rayon); each run writes its own folder with
//! [`write_outputs`]. Then [`crate::results`] gathers the numbers, [`crate::claims`] checks the
//! paper's findings against them, [`crate::figures`] draws the figures and [`crate::report`]
//! writes `report.html`; `results.json` holds every number of the report.
//!
//! A controller that this build does not have yet (`control::ControlError::NotYetImplemented`)
//! is "not available": its runs are skipped and reported so, and the claims that need it are
//! "not tested". Once it is in the catalogue it runs here with no change.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use agents::Agents;
use control::{ControlError, DesignContext};
use rayon::prelude::*;
use serde::Serialize;

use crate::output::{OutputError, write_outputs};
use crate::runner::{Record, RunError, Summary, behind_central_unit, run_with};
use crate::scenario::{Scenario, ScenarioError};
use crate::sweep::disrupted;

/// The paper's new approaches, in the order of its Fig. 6.
pub const NEW_APPROACHES: [&str; 5] = ["mpc", "dmpc", "madrl-central", "madrl-partial", "market"];
/// The controllers of the 30-s start-up study (Fig. 8).
pub const STARTUP: [&str; 3] = ["dmpc", "madrl-partial", "market"];
/// The conventional strategies, each run for every safety factor (Fig. 7).
pub const CONVENTIONAL: [&str; 2] = ["constant-pressure", "proportional-pressure"];
/// The central controllers: run behind a [`control::CentralUnit`] (unless they already talk as
/// one), so that the partition cuts the upper subsystem off their commands (paper §2.5).
pub const CENTRAL: [&str; 2] = ["mpc", "optimal"];
/// The exact per-step optimum: the second normalisation of Fig. 6.
pub const OPTIMAL: &str = "optimal";
/// The optimum on the MADRL agents' grid of M action levels (`optimal` with `levels = M`): the
/// floor of any discrete policy, which MADRL is measured against beside MPC.
pub fn optimal_grid() -> (String, f64) {
    let m = learning::env::EnvConfig::default().levels;
    (format!("{OPTIMAL} levels={m}"), m as f64)
}
/// The controller of the communication-round sweep, and its parameter.
pub const DMPC: (&str, &str) = ("dmpc", "rounds");
/// The market and its bidding-round parameter (the paper found it has no influence).
pub const MARKET: (&str, &str) = ("market", "bidding_rounds");

/// What `fluidmas reproduce` is asked to do.
#[derive(Debug, Clone)]
pub struct Options {
    /// The data folder: `scenarios/day30min.toml` and `scenarios/startup30s.toml` inside it.
    pub data: PathBuf,
    /// Where the report goes (created if needed).
    pub out: PathBuf,
    /// Shorter sweeps and a truncated day (see [`Study::quick`]).
    pub quick: bool,
    /// Rebuild the surrogate and the MADRL policies first (into `out/models/`), and run with
    /// them: [`Retrain::shipped`], or [`Retrain::quick`] with `quick`.
    pub retrain: bool,
}

/// How `--retrain` rebuilds the trained parts of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Retrain {
    /// Samples and training epochs of the surrogate (its sampling seed and layer sizes: those
    /// of the shipped surrogate, where there is one).
    pub surrogate_samples: usize,
    pub surrogate_epochs: usize,
    /// Training episodes of the partially observable and of the centralised MADRL policy.
    pub partial_episodes: u64,
    pub central_episodes: u64,
    /// Seed of the MADRL trainings.
    pub seed: u64,
}

impl Retrain {
    /// The recipes of the shipped models (docs/mpc.md, docs/madrl.md): about 2 minutes for the
    /// surrogate and 8–9 for each policy (the two side by side on 2 cores).
    pub fn shipped() -> Self {
        Retrain {
            surrogate_samples: 150_000,
            surrogate_epochs: 150,
            partial_episodes: 6_000,
            central_episodes: 6_000,
            seed: 1,
        }
    }

    /// For CI: seconds, and models good for nothing but checking that the pipeline holds.
    pub fn quick() -> Self {
        Retrain { surrogate_samples: 3_000, surrogate_epochs: 10, partial_episodes: 24, central_episodes: 24, seed: 1 }
    }
}

/// The models the runs use in place of the shipped ones: (controller, text parameter, value).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Models(pub Vec<(String, String, String)>);

impl Models {
    /// The text parameters that point `controller` at its models.
    pub fn for_controller(&self, controller: &str) -> Vec<(String, String)> {
        self.0.iter().filter(|(c, ..)| c == controller).map(|(_, k, v)| (k.clone(), v.clone())).collect()
    }
}

/// What the study runs: the length of the day runs and the sweeps.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Study {
    pub quick: bool,
    /// Simulated time of the day runs (s): the whole profile, or its start in quick mode.
    pub day_duration_s: f64,
    /// Safety factors S of the conventional strategies.
    pub safety_factors: Vec<f64>,
    /// DMPC communication rounds.
    pub dmpc_rounds: Vec<u32>,
    /// Market bidding rounds.
    pub bidding_rounds: Vec<u32>,
    /// Failure times of the disruption sweep (min).
    pub t_fail_min: Vec<f64>,
}

impl Study {
    /// The whole study, as the issue and the paper ask for it.
    pub fn full(day_duration_s: f64) -> Self {
        Study {
            quick: false,
            day_duration_s,
            safety_factors: vec![1.0, 1.1, 1.2, 1.3, 1.4, 1.5],
            dmpc_rounds: (0..=9).collect(),
            bidding_rounds: vec![1, 3, 5],
            t_fail_min: vec![1.0, 2.0, 3.0, 5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0],
        }
    }

    /// For CI: the first 2 minutes of the day (night), two failure times within them, DMPC with
    /// 0 and its default 4 rounds, the market with 1 and 5 (DMPC takes about 0.15 s per control
    /// step, so each of its runs is the most expensive job).
    pub fn quick() -> Self {
        Study {
            quick: true,
            day_duration_s: 120.0,
            dmpc_rounds: vec![0, 4],
            bidding_rounds: vec![1, 5],
            t_fail_min: vec![0.5, 1.0],
            ..Study::full(120.0)
        }
    }
}

/// Which standard scenario a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// The 30-minute day (`scenarios/day30min.toml`), truncated to [`Study::day_duration_s`].
    Day,
    /// The 30-second start-up (`scenarios/startup30s.toml`).
    Startup,
}

/// One run of the study: a scenario, a controller with its parameters (defaults filled in), and
/// the failure time of a partition, if any.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    pub profile: Profile,
    pub controller: String,
    pub parameters: Vec<(String, f64)>,
    pub t_fail_min: Option<f64>,
}

/// A controller's runs of the disruption sweep: its name, its undisrupted run and one run per
/// failure time (min).
pub type DisruptionRuns = (String, usize, Vec<(f64, usize)>);

/// The runs of the study, each once (a run asked for twice, e.g. the disruption sweep's
/// undisrupted run and the day run, is shared), and what each part of the study is made of
/// (indices into `runs`).
#[derive(Debug, Clone, Default)]
pub struct Plan {
    /// Each run with its folder below the output folder.
    pub runs: Vec<(RunSpec, String)>,
    /// The day table: a label per entry (`constant-pressure S=1.2`, `market`, …).
    pub day: Vec<(String, usize)>,
    pub startup: Vec<(String, usize)>,
    pub dmpc_rounds: Vec<(u32, usize)>,
    pub bidding_rounds: Vec<(u32, usize)>,
    pub disruption: Vec<DisruptionRuns>,
}

impl Plan {
    /// Every run of `study`.
    pub fn new(study: &Study) -> Self {
        let mut plan = Plan::default();
        let day = |controller: &str, parameters: &[(&str, f64)]| RunSpec {
            profile: Profile::Day,
            controller: controller.to_string(),
            parameters: normalised(controller, parameters),
            t_fail_min: None,
        };
        let day_entry = |plan: &mut Plan, label: String, spec: RunSpec| {
            let k = plan.add(spec, format!("runs/day/{}", folder_name(&label)));
            plan.day.push((label, k));
        };
        day_entry(&mut plan, "uncontrolled".into(), day("uncontrolled", &[]));
        for name in CONVENTIONAL {
            for &s in &study.safety_factors {
                day_entry(&mut plan, conventional_label(name, s), day(name, &[("safety_factor", s)]));
            }
        }
        for name in NEW_APPROACHES.iter().chain(&[OPTIMAL]) {
            day_entry(&mut plan, name.to_string(), day(name, &[]));
        }
        let (grid, levels) = optimal_grid();
        day_entry(&mut plan, grid, day(OPTIMAL, &[("levels", levels)]));
        for name in STARTUP {
            let spec = RunSpec { profile: Profile::Startup, ..day(name, &[]) };
            let k = plan.add(spec, format!("runs/startup/{name}"));
            plan.startup.push((name.to_string(), k));
        }
        for &r in &study.dmpc_rounds {
            let k = plan.add(day(DMPC.0, &[(DMPC.1, r.into())]), format!("runs/dmpc-rounds/rounds_{r}"));
            plan.dmpc_rounds.push((r, k));
        }
        for &r in &study.bidding_rounds {
            let k = plan.add(day(MARKET.0, &[(MARKET.1, r.into())]), format!("runs/market-bidding/rounds_{r}"));
            plan.bidding_rounds.push((r, k));
        }
        for name in NEW_APPROACHES {
            let undisrupted = plan.add(day(name, &[]), format!("runs/day/{name}"));
            let failures = study
                .t_fail_min
                .iter()
                .map(|&t| {
                    let spec = RunSpec { t_fail_min: Some(t), ..day(name, &[]) };
                    (t, plan.add(spec, format!("runs/disruption/{name}/t_fail_{t}min")))
                })
                .collect();
            plan.disruption.push((name.to_string(), undisrupted, failures));
        }
        plan
    }

    /// The index of `spec`, added with `folder` if it is new.
    fn add(&mut self, spec: RunSpec, folder: String) -> usize {
        if let Some(k) = self.runs.iter().position(|(s, _)| *s == spec) {
            return k;
        }
        self.runs.push((spec, folder));
        self.runs.len() - 1
    }
}

/// `parameters` with the catalogue's defaults filled in, sorted by name, so that a run asked for
/// with and without its default values is the same run. A controller this build does not have
/// keeps what was given.
fn normalised(controller: &str, parameters: &[(&str, f64)]) -> Vec<(String, f64)> {
    let mut all: Vec<(String, f64)> = parameters.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    if let Some(info) = control::catalogue().into_iter().find(|c| c.name == controller) {
        for p in info.parameters {
            if !all.iter().any(|(k, _)| k == p.name) {
                all.push((p.name.to_string(), p.default));
            }
        }
    }
    all.sort_by(|a, b| a.0.cmp(&b.0));
    all
}

/// The label of a conventional strategy at safety factor `s` in the day table.
pub fn conventional_label(name: &str, s: f64) -> String {
    format!("{name} S={s:.1}")
}

/// A label as a folder name: `constant-pressure S=1.2` → `constant-pressure_S1.2`.
fn folder_name(label: &str) -> String {
    label.replace(" S=", "_S").replace(' ', "_")
}

/// What became of one run.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// It ran; the start-up runs keep their time series for the behaviour figure.
    Ran { summary: Box<Summary>, trace: Option<Box<(Agents, Record)>> },
    /// Its controller is not in this build; why, in the registry's words.
    Unavailable(String),
}

/// Why the study stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReproduceError {
    #[error("{0} (run from the repository root, or pass --data DIR)")]
    Scenario(#[from] ScenarioError),
    #[error("run {folder}: {error}")]
    Run { folder: String, error: RunError },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("cannot write {path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("cannot encode {what}: {error}")]
    Json { what: String, error: serde_json::Error },
    #[error("--retrain: cannot rebuild {part}: {reason}")]
    Retrain { part: String, reason: String },
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

/// Progress of the study, for a progress bar: simulated seconds done since the last call, and
/// the runs finished so far of all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub simulated_s: f64,
    pub runs_done: usize,
    pub runs: usize,
}

/// The two scenarios of the study, as loaded from the data folder.
#[derive(Debug, Clone)]
pub struct Scenarios {
    pub day: Scenario,
    pub startup: Scenario,
}

impl Scenarios {
    /// Load `scenarios/day30min.toml` and `scenarios/startup30s.toml` from `data`.
    pub fn load(data: &Path) -> Result<Self, ReproduceError> {
        Ok(Scenarios {
            day: Scenario::load(data.join("scenarios/day30min.toml"))?,
            startup: Scenario::load(data.join("scenarios/startup30s.toml"))?,
        })
    }

    /// The scenario of `spec`, its controller set (on `models`), truncated or partitioned as
    /// `spec` says.
    fn of(&self, spec: &RunSpec, study: &Study, models: &Models) -> Result<Scenario, ScenarioError> {
        let mut base = match spec.profile {
            Profile::Day => self.day.clone(),
            Profile::Startup => self.startup.clone(),
        };
        if spec.profile == Profile::Day {
            base.duration = study.day_duration_s.min(base.duration);
        }
        let s = base
            .with_controller(&spec.controller, &spec.parameters)?
            .with_text_parameters(&models.for_controller(&spec.controller));
        Ok(disrupted(&s, spec.t_fail_min))
    }
}

/// The simulated seconds of every run of `plan`: the progress bar's length.
fn total_simulated_s(plan: &Plan, scenarios: &Scenarios, study: &Study) -> f64 {
    plan.runs
        .iter()
        .map(|(s, _)| match s.profile {
            Profile::Day => study.day_duration_s.min(scenarios.day.duration),
            Profile::Startup => scenarios.startup.duration,
        })
        .sum()
}

/// Whether this build has `controller`: `Err(why not)` for a planned one. A name that is
/// neither available nor planned is a mistake in the study and an error.
fn availability(controller: &str, scenario: &Scenario) -> Result<Result<(), String>, ReproduceError> {
    if control::catalogue().iter().any(|c| c.name == controller) {
        return Ok(Ok(()));
    }
    let agents = Agents::from_network(&scenario.network, &scenario.weights);
    let zeros = vec![0.0; agents.len()];
    let ctx = DesignContext {
        network: &scenario.network,
        agents: &agents,
        max_demands: &zeros,
        control_period: scenario.control_period,
        dt: scenario.dt,
    };
    match control::build(controller, &[], &ctx) {
        Err(e @ ControlError::NotYetImplemented { .. }) => Ok(Err(e.to_string())),
        Err(error) => Err(ReproduceError::Run { folder: controller.to_string(), error: error.into() }),
        Ok(_) => Ok(Ok(())),
    }
}

/// Run every run of `plan` in parallel, the longest first (by [`expected_work`]), each writing
/// its folder below `out`; `progress` is told of each step.
pub fn run_plan(
    plan: &Plan,
    scenarios: &Scenarios,
    study: &Study,
    models: &Models,
    out: &Path,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Vec<Outcome>, ReproduceError> {
    let done = AtomicUsize::new(0);
    let total = plan.runs.len();
    let wrap = |c: Box<dyn control::Controller>, agents: &Agents| {
        if CENTRAL.contains(&c.name()) { behind_central_unit(c, agents) } else { Ok(c) }
    };
    let one = |spec: &RunSpec, folder: &String| -> Result<Outcome, ReproduceError> {
        let finished =
            || Progress { simulated_s: 0.0, runs_done: done.fetch_add(1, Ordering::Relaxed) + 1, runs: total };
        if let Err(why) = availability(&spec.controller, &scenarios.day)? {
            progress(finished());
            return Ok(Outcome::Unavailable(why));
        }
        let scenario = scenarios.of(spec, study, models)?;
        let mut last = 0.0;
        let mut tick = |f: f64| {
            progress(Progress { simulated_s: (f - last) * scenario.duration, runs_done: 0, runs: total });
            last = f;
        };
        let result = run_with(&scenario, &wrap, &mut tick)
            .map_err(|error| ReproduceError::Run { folder: folder.clone(), error })?;
        write_outputs(&result, &out.join(folder))?;
        progress(finished());
        let trace = (spec.profile == Profile::Startup).then(|| Box::new((result.agents, result.record)));
        Ok(Outcome::Ran { summary: Box::new(result.summary), trace })
    };
    // Longest first, each worker taking the next run when it is free: the study ends when its
    // longest run does, not when a worker that drew several long ones does.
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by(|&a, &b| expected_work(&plan.runs[b].0, study).total_cmp(&expected_work(&plan.runs[a].0, study)));
    let next = AtomicUsize::new(0);
    let workers = rayon::current_num_threads().min(total).max(1);
    let mut done_runs: Vec<(usize, Result<Outcome, ReproduceError>)> = (0..workers)
        .into_par_iter()
        .map(|_| {
            let mut mine = Vec::new();
            while let Some(&k) = order.get(next.fetch_add(1, Ordering::Relaxed)) {
                let (spec, folder) = &plan.runs[k];
                let outcome = one(spec, folder);
                let failed = outcome.is_err();
                mine.push((k, outcome));
                if failed {
                    // Let the other workers stop too.
                    next.store(total, Ordering::Relaxed);
                }
            }
            mine
        })
        .flatten()
        .collect();
    done_runs.sort_by_key(|(k, _)| *k);
    done_runs.into_iter().map(|(_, r)| r).collect()
}

/// A rough measure of a run's computing time (seconds of a 2-core machine, measured on the
/// booster station, docs/report.md), to start the longest runs first: the model-based
/// controllers dominate, DMPC in proportion to its rounds.
pub fn expected_work(spec: &RunSpec, study: &Study) -> f64 {
    let simulated = match spec.profile {
        Profile::Day => study.day_duration_s,
        Profile::Startup => 30.0,
    };
    let rounds = spec.parameters.iter().find(|(k, _)| k == DMPC.1).map_or(4.0, |(_, v)| *v);
    let per_simulated_s = match spec.controller.as_str() {
        "optimal" => 0.02,
        "mpc" => 0.008,
        "dmpc" => 0.002 + 0.003 * rounds,
        "madrl-central" | "madrl-partial" => 0.0015,
        _ => 0.0005,
    };
    simulated * per_simulated_s
}

/// Rebuild the trained parts the study uses — the MPC/DMPC surrogate and the two MADRL policies
/// — into `out/models/`, as `recipe` says; `note` is told what is being trained. The models
/// returned point the runs at them.
pub fn retrain(
    scenarios: &Scenarios,
    recipe: &Retrain,
    out: &Path,
    note: &(dyn Fn(&str) + Sync),
) -> Result<Models, ReproduceError> {
    let network = &scenarios.day.network;
    let agents = Agents::from_network(network, &scenarios.day.weights);
    let dir = out.join("models");
    std::fs::create_dir_all(&dir).map_err(|error| ReproduceError::Io { path: dir.clone(), error })?;
    let failed =
        |part: &str, e: &dyn std::fmt::Display| ReproduceError::Retrain { part: part.into(), reason: e.to_string() };
    let mut models = Models::default();

    let shipped = learning::Surrogate::shipped(&network.name).map_err(|e| failed("the shipped surrogate", &e))?;
    let sampling = learning::Sampling {
        samples: recipe.surrogate_samples,
        ..shipped.as_ref().map_or_else(learning::Sampling::default, |s| s.sampling)
    };
    let training = learning::TrainOptions {
        epochs: recipe.surrogate_epochs,
        ..shipped.map_or_else(learning::TrainOptions::default, |s| s.training)
    };
    note(&format!("training the surrogate: {} samples, {} epochs", sampling.samples, training.epochs));
    let surrogate = learning::Surrogate::fit(network, &agents, &sampling, &training, &mut |_, _| {})
        .map_err(|e| failed("the surrogate", &e))?;
    let path = dir.join("surrogate.json");
    surrogate.save(&path).map_err(|e| failed("the surrogate", &e))?;
    for controller in ["mpc", "dmpc", "optimal"] {
        models.0.push((controller.into(), "surrogate".into(), path.display().to_string()));
    }

    for (observation, episodes) in [
        (learning::env::ObservationSet::Partial, recipe.partial_episodes),
        (learning::env::ObservationSet::Central, recipe.central_episodes),
    ] {
        let controller = format!("madrl-{}", observation.name());
        note(&format!("training {controller}: {episodes} episodes"));
        let options = crate::madrl::TrainOptions {
            observation,
            episodes,
            seed: recipe.seed,
            out: dir.join(&controller),
            resume: false,
            checkpoint_every: 25,
            env: learning::env::EnvConfig::default(),
            maac: crate::madrl::default_maac(recipe.seed),
            params: Vec::new(),
        };
        crate::madrl::train(network, &options, &mut |_, _| {}).map_err(|e| failed(&controller, &e))?;
        let policy = options.out.join("policy.safetensors");
        models.0.push((controller, "policy".into(), policy.display().to_string()));
    }
    Ok(models)
}

/// The study, ready to run: its scenarios, sweeps and runs.
#[derive(Debug, Clone)]
pub struct Reproduction {
    pub options: Options,
    pub scenarios: Scenarios,
    pub study: Study,
    pub plan: Plan,
}

impl Reproduction {
    /// Load the scenarios and plan the runs.
    pub fn new(options: Options) -> Result<Self, ReproduceError> {
        let scenarios = Scenarios::load(&options.data)?;
        let study = if options.quick { Study::quick() } else { Study::full(scenarios.day.duration) };
        let plan = Plan::new(&study);
        Ok(Reproduction { options, scenarios, study, plan })
    }

    /// The simulated seconds of all runs (s): the length of a progress bar.
    pub fn simulated_s(&self) -> f64 {
        total_simulated_s(&self.plan, &self.scenarios, &self.study)
    }

    /// Retrain if asked (`note` is told what is being trained), run everything, and write
    /// `results.json`, the figures and `report.html` into the output folder.
    pub fn run(
        &self,
        progress: &(dyn Fn(Progress) + Sync),
        note: &(dyn Fn(&str) + Sync),
    ) -> Result<crate::results::Results, ReproduceError> {
        let out = &self.options.out;
        std::fs::create_dir_all(out).map_err(|error| ReproduceError::Io { path: out.clone(), error })?;
        let models = if self.options.retrain {
            let recipe = if self.options.quick { Retrain::quick() } else { Retrain::shipped() };
            retrain(&self.scenarios, &recipe, out, note)?
        } else {
            Models::default()
        };
        let outcomes = run_plan(&self.plan, &self.scenarios, &self.study, &models, out, progress)?;
        let mut results = crate::results::Results::gather(self, &outcomes);
        results.claims = crate::claims::evaluate(&results);
        results.figures = crate::figures::draw_all(&results, &self.plan, &outcomes, out)?;
        let json = serde_json::to_string_pretty(&results)
            .map_err(|error| ReproduceError::Json { what: "results.json".into(), error })?;
        write_file(&out.join("results.json"), &(json + "\n"))?;
        write_file(&out.join("report.html"), &crate::report::html(&results, out)?)?;
        Ok(results)
    }
}

/// Write `text` to `path`, the error naming the file.
pub(crate) fn write_file(path: &Path, text: &str) -> Result<(), ReproduceError> {
    std::fs::write(path, text).map_err(|error| ReproduceError::Io { path: path.to_path_buf(), error })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_run_is_planned_once() {
        let study = Study::full(1800.0);
        let plan = Plan::new(&study);
        for (i, (a, _)) in plan.runs.iter().enumerate() {
            assert!(plan.runs[i + 1..].iter().all(|(b, _)| a != b), "{a:?} twice");
        }
        // the market's day run is its undisrupted run and its bidding_rounds = 1 run
        let market = plan.day.iter().find(|(l, _)| l == "market").unwrap().1;
        let (_, undisrupted, failures) = plan.disruption.iter().find(|(n, ..)| n == "market").unwrap();
        assert_eq!(*undisrupted, market);
        assert_eq!(plan.bidding_rounds[0], (1, market));
        assert_eq!(failures.len(), 10);
        assert_eq!(plan.day.len(), 1 + 12 + 6 + 1);
        let folders: Vec<&String> = plan.runs.iter().map(|(_, f)| f).collect();
        assert!(folders.contains(&&"runs/day/constant-pressure_S1.2".to_string()), "{folders:?}");
    }

    #[test]
    fn every_controller_of_the_study_is_available_or_planned() {
        let day = Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml")).unwrap();
        for name in NEW_APPROACHES.iter().chain(&CONVENTIONAL).chain(&[OPTIMAL, "uncontrolled"]) {
            assert!(availability(name, &day).is_ok(), "{name} is neither available nor planned");
        }
        assert!(availability("pid-magic", &day).is_err());
    }

    #[test]
    fn the_longest_runs_are_expected_to_be_the_model_based_ones() {
        let study = Study::full(1800.0);
        let plan = Plan::new(&study);
        let work = |name: &str, rounds: Option<f64>| {
            let spec = plan
                .runs
                .iter()
                .map(|(s, _)| s)
                .find(|s| {
                    s.controller == name
                        && s.t_fail_min.is_none()
                        && s.profile == Profile::Day
                        && rounds.is_none_or(|r| s.parameters.contains(&(DMPC.1.to_string(), r)))
                })
                .unwrap();
            expected_work(spec, &study)
        };
        assert!(work("dmpc", Some(9.0)) > work("dmpc", Some(1.0)));
        assert!(work("optimal", None) > work("mpc", None) && work("mpc", None) > work("market", None));
    }

    #[test]
    fn retrained_models_are_written_and_the_runs_use_them() {
        let data = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data"));
        let scenarios = Scenarios::load(&data).unwrap();
        let out = std::env::temp_dir().join(format!("fluidmas-retrain-{}", std::process::id()));
        let notes = std::sync::Mutex::new(Vec::new());
        let models =
            retrain(&scenarios, &Retrain::quick(), &out, &|n| notes.lock().unwrap().push(n.to_string())).unwrap();
        assert_eq!(notes.lock().unwrap().len(), 3);
        let surrogate = out.join("models/surrogate.json");
        assert!(learning::Surrogate::load(&surrogate).is_ok());
        for name in ["partial", "central"] {
            let policy = out.join(format!("models/madrl-{name}/policy.safetensors"));
            assert!(learning::maac::policy::Policy::load(&policy).is_ok(), "{}", policy.display());
            assert_eq!(
                models.for_controller(&format!("madrl-{name}")),
                [("policy".into(), policy.display().to_string())]
            );
        }
        let study = Study::quick();
        let spec = RunSpec { profile: Profile::Day, controller: "mpc".into(), parameters: vec![], t_fail_min: None };
        let scenario = scenarios.of(&spec, &study, &models).unwrap();
        assert_eq!(scenario.text_parameters, [("surrogate".into(), surrogate.display().to_string())]);
        std::fs::remove_dir_all(&out).ok();
    }
}
