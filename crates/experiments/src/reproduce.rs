//! `fluidmas reproduce`: running the study of [`crate::study`] in one call. Every run of its
//! [`Plan`] — each controller on the day profile, the conventional strategies over the safety
//! factor, the 30-s start-up, the DMPC communication rounds, the market's bidding rounds and the
//! disruption sweep — is one job of one list, run in parallel (rayon, [`run_plan`]); each run
//! writes its own folder with [`write_outputs`]. Then [`Results::gather`] collects the numbers
//! (`results.json`), and the views of them are written: [`claims::evaluate`] checks the paper's
//! findings, [`figures::draw_all`] draws the figures, [`report::html`] writes `report.html` and
//! [`markdown::results_md`] `results.md`.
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

use crate::figures::FigureError;
use crate::output::{OutputError, write_outputs};
use crate::report::ReportError;
use crate::results::{Outcome, Results};
use crate::runner::{RunError, behind_central_unit, run_with};
use crate::scenario::{Scenario, ScenarioError};
use crate::study::{CENTRAL, DMPC, Plan, Profile, RunSpec, Scenarios, Study};
use crate::sweep::disrupted;
use crate::{claims, figures, markdown, report};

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

impl Options {
    /// The command line that asks for these options.
    pub fn command(&self) -> String {
        format!(
            "fluidmas reproduce{}{} --data {} --out {}",
            if self.quick { " --quick" } else { "" },
            if self.retrain { " --retrain" } else { "" },
            self.data.display(),
            self.out.display()
        )
    }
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
    /// surrogate and 8–9 for each policy, trained one after the other.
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
    Figure(#[from] FigureError),
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error("the scaling sweep: {0}")]
    Scale(#[from] crate::scale::ScaleError),
}

/// Progress of the study, for a progress bar: simulated seconds done since the last call, and
/// the runs finished so far of all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub simulated_s: f64,
    pub runs_done: usize,
    pub runs: usize,
}

/// The scenario of `spec`, its controller set (on `models`), truncated or partitioned as `spec`
/// says.
fn scenario_of(
    scenarios: &Scenarios,
    spec: &RunSpec,
    study: &Study,
    models: &Models,
) -> Result<Scenario, ScenarioError> {
    let base = match spec.profile {
        Profile::Day => scenarios.day_as_run(study),
        Profile::Startup => scenarios.startup.clone(),
    };
    let s = base
        .with_controller(&spec.controller, &spec.parameters)?
        .with_text_parameters(&models.for_controller(&spec.controller));
    Ok(disrupted(&s, spec.t_fail_min))
}
/// The simulated seconds of every run of `plan`: the progress bar's length.
fn total_simulated_s(plan: &Plan, scenarios: &Scenarios, study: &Study) -> f64 {
    plan.runs.iter().map(|(s, _)| scenarios.duration_s(s.profile, study)).sum()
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
/// its folder below `out`; `progress` is told of each step. `out` is renamed to `placed` once the
/// study is complete (it is `out` itself where it is written in place): model paths below `out`
/// go into the summaries as they will read then.
pub fn run_plan(
    plan: &Plan,
    scenarios: &Scenarios,
    study: &Study,
    models: &Models,
    (out, placed): (&Path, &Path),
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
        let scenario = scenario_of(scenarios, spec, study, models)?;
        let mut last = 0.0;
        let mut tick = |f: f64| {
            progress(Progress { simulated_s: (f - last) * scenario.duration, runs_done: 0, runs: total });
            last = f;
        };
        let mut result = run_with(&scenario, &wrap, &mut tick)
            .map_err(|error| ReproduceError::Run { folder: folder.clone(), error })?;
        for value in result.summary.text_parameters.values_mut() {
            if let Ok(below) = Path::new(value.as_str()).strip_prefix(out) {
                *value = placed.join(below).display().to_string();
            }
        }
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
    /// `results.json`, the figures, `report.html` and `results.md` into the output folder.
    pub fn run(
        &self,
        progress: &(dyn Fn(Progress) + Sync),
        note: &(dyn Fn(&str) + Sync),
    ) -> Result<Results, ReproduceError> {
        self.run_into(&self.options.out, progress, note)
    }

    /// [`Reproduction::run`], written into `out` (a staging folder that is renamed to
    /// `options.out` when it is complete): the command and the model paths the outputs record
    /// name `options.out`.
    pub fn run_into(
        &self,
        out: &Path,
        progress: &(dyn Fn(Progress) + Sync),
        note: &(dyn Fn(&str) + Sync),
    ) -> Result<Results, ReproduceError> {
        std::fs::create_dir_all(out).map_err(|error| ReproduceError::Io { path: out.to_path_buf(), error })?;
        let models = if self.options.retrain {
            let recipe = if self.options.quick { Retrain::quick() } else { Retrain::shipped() };
            retrain(&self.scenarios, &recipe, out, note)?
        } else {
            Models::default()
        };
        let placed = (out, self.options.out.as_path());
        let outcomes = run_plan(&self.plan, &self.scenarios, &self.study, &models, placed, progress)?;
        let mut results = Results::gather(&self.study, &self.plan, &self.scenarios, &outcomes, self.options.command());
        results.claims = claims::evaluate(&results);
        results.figures = figures::draw_all(&results, out)?;
        let scale = crate::scale::Options::for_report(self.options.quick);
        results.scale = Some(crate::scale::scale_sweep(&scale, &out.join("scale"), &mut |_| {})?);
        let json = serde_json::to_string_pretty(&results)
            .map_err(|error| ReproduceError::Json { what: "results.json".into(), error })?;
        write_file(&out.join("results.json"), &(json + "\n"))?;
        write_file(&out.join("report.html"), &report::html(&results, out)?)?;
        write_file(&out.join("results.md"), &markdown::results_md(&results))?;
        Ok(results)
    }
}

/// Write `text` to `path`, the error naming the file.
fn write_file(path: &Path, text: &str) -> Result<(), ReproduceError> {
    std::fs::write(path, text).map_err(|error| ReproduceError::Io { path: path.to_path_buf(), error })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::{CONVENTIONAL, NEW_APPROACHES, OPTIMAL, UNCONTROLLED};

    #[test]
    fn every_controller_of_the_study_is_available_or_planned() {
        let day = Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml")).unwrap();
        for name in NEW_APPROACHES.iter().chain(&CONVENTIONAL).chain(&[OPTIMAL, UNCONTROLLED]) {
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
        let scenario = scenario_of(&scenarios, &spec, &study, &models).unwrap();
        assert_eq!(scenario.text_parameters, [("surrogate".into(), surrogate.display().to_string())]);
        std::fs::remove_dir_all(&out).ok();
    }
}
