//! `fluidmas reproduce`: running the study of [`crate::study`] in one call. Every run of its
//! [`Plan`] — each controller on the day profile, the conventional strategies over the safety
//! factor, the 30-s start-up, the DMPC communication rounds, the market's bidding rounds, the
//! disruption sweep and the fault sweep — is one job of one list, run in parallel (rayon, [`run_plan`]); each run
//! writes its own folder with [`write_outputs`]. Then [`Results::gather`] collects the numbers
//! (`results.json`), and the views of them are written: [`claims::evaluate`] checks the paper's
//! findings, [`figures::draw_all`] draws the figures, [`report::html`] writes `report.html` and
//! [`markdown::results_md`] `results.md`.
//!
//! The study runs on the booster station of the data folder, or on the plant of any day scenario
//! (`--scenario FILE`, [`Scenarios::for_plant`]). A controller that this build does not have yet
//! (`control::ControlError::NotYetImplemented`) is "not available"; one that does not apply to
//! the plant ([`control::applicability`]: the market on a meshed network, MPC and DMPC without a
//! surrogate for it, MADRL without a policy for it) is "not applicable", with the reason. Either
//! way its runs are skipped and reported so, and the claims that need it are "not tested".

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
use crate::sweep::{SweepError, disrupted, faulted, recovery_time};
use crate::{claims, figures, markdown, report};

/// What `fluidmas reproduce` is asked to do.
#[derive(Debug, Clone)]
pub struct Options {
    /// The data folder: `scenarios/day30min.toml` and `scenarios/startup30s.toml` inside it.
    pub data: PathBuf,
    /// The day scenario of another plant, in place of the data folder's (the start-up is then
    /// derived from it, [`crate::study::startup_for`]).
    pub scenario: Option<PathBuf>,
    /// Where the report goes (created if needed).
    pub out: PathBuf,
    /// Shorter sweeps and a truncated day (see [`Study::quick`]).
    pub quick: bool,
    /// Rebuild the surrogate and the MADRL policies first (into `out/models/`), and run with
    /// them: [`Retrain::shipped`], or [`Retrain::quick`] with `quick`.
    pub retrain: bool,
    /// Model files the runs use in place of the shipped ones (`--surrogate`, `--policy-central`,
    /// `--policy-partial`); `--retrain` replaces them with the retrained models.
    pub models: Models,
}

impl Options {
    /// The command line that asks for these options.
    pub fn command(&self) -> String {
        let source = match &self.scenario {
            Some(path) => format!("--scenario {}", path.display()),
            None => format!("--data {}", self.data.display()),
        };
        let models: String = MODEL_OPTIONS
            .iter()
            .filter_map(|(option, controller, key)| {
                let (_, value) = self.models.for_controller(controller).into_iter().find(|(k, _)| k == key)?;
                Some(format!(" --{option} {value}"))
            })
            .collect();
        format!(
            "fluidmas reproduce{}{} {source}{models} --out {}",
            if self.quick { " --quick" } else { "" },
            if self.retrain { " --retrain" } else { "" },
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
    /// surrogate, then the policies one after the other (6,000 episodes each).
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

/// The model-file options of `fluidmas reproduce`: (option, a controller that takes it, its
/// text parameter). `--surrogate` goes to every controller that takes a surrogate.
pub const MODEL_OPTIONS: [(&str, &str, &str); 3] = [
    ("surrogate", "mpc", "surrogate"),
    ("policy-central", "madrl-central", "policy"),
    ("policy-partial", "madrl-partial", "policy"),
];

/// The controllers that take a surrogate file.
const SURROGATE_USERS: [&str; 3] = ["mpc", "dmpc", "optimal"];

/// The models the runs use in place of the shipped ones: (controller, text parameter, value).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Models(pub Vec<(String, String, String)>);

impl Models {
    /// The models of the command line: a surrogate for MPC, DMPC and the optimal benchmark, and
    /// a policy for each MADRL controller, each where given.
    pub fn files(surrogate: Option<&Path>, policy_central: Option<&Path>, policy_partial: Option<&Path>) -> Self {
        let mut models = Models::default();
        let mut add = |controller: &str, key: &str, path: &Path| {
            models.0.push((controller.into(), key.into(), path.display().to_string()));
        };
        if let Some(path) = surrogate {
            SURROGATE_USERS.iter().for_each(|c| add(c, "surrogate", path));
        }
        if let Some(path) = policy_central {
            add("madrl-central", "policy", path);
        }
        if let Some(path) = policy_partial {
            add("madrl-partial", "policy", path);
        }
        models
    }

    /// The text parameters that point `controller` at its models.
    pub fn for_controller(&self, controller: &str) -> Vec<(String, String)> {
        self.0.iter().filter(|(c, ..)| c == controller).map(|(_, k, v)| (k.clone(), v.clone())).collect()
    }
}

/// Why the study stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReproduceError {
    #[error("{0} (run from the repository root, or pass --data DIR or --scenario FILE)")]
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
    #[error("the fault sweep: {0}")]
    Fault(Box<SweepError>),
}

/// Progress of the study, for a progress bar: simulated seconds done since the last call, and
/// the runs finished so far of all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub simulated_s: f64,
    pub runs_done: usize,
    pub runs: usize,
}

/// The scenario of `spec`, its controller set (on `models`), truncated, partitioned or faulted
/// as `spec` says.
fn scenario_of(
    scenarios: &Scenarios,
    spec: &RunSpec,
    study: &Study,
    models: &Models,
) -> Result<Scenario, ReproduceError> {
    let base = match spec.profile {
        Profile::Day => scenarios.day_as_run(study),
        Profile::Startup => scenarios.startup.clone(),
    };
    let s = base
        .with_controller(&spec.controller, &spec.parameters)?
        .with_text_parameters(&models.for_controller(&spec.controller));
    let s = disrupted(&s, spec.t_fail_min);
    Ok(match &spec.fault {
        Some(f) => faulted(&s, Some((&f.fault, f.onset_min))).map_err(|e| ReproduceError::Fault(Box::new(e)))?,
        None => s,
    })
}
/// The simulated seconds of every run of `plan`: the progress bar's length.
fn total_simulated_s(plan: &Plan, scenarios: &Scenarios, study: &Study) -> f64 {
    plan.runs.iter().map(|(s, _)| scenarios.duration_s(s.profile, study)).sum()
}

/// Why `controller` is not run on the plant of `scenario` with `models`: `None` where it runs;
/// [`Outcome::Unavailable`] for a controller this build lists as planned;
/// [`Outcome::NotApplicable`] for one that does not apply to the plant
/// ([`control::applicability`]), or whose default model cannot be used. A name that is neither
/// available nor planned, or a model file given for it that cannot be used (one that does not
/// exist, or was trained for another plant), is an error.
fn skipped(controller: &str, scenario: &Scenario, models: &Models) -> Result<Option<Outcome>, ReproduceError> {
    let agents = Agents::from_network(&scenario.network, &scenario.weights);
    let zeros = vec![0.0; agents.len()];
    let ctx = DesignContext {
        network: &scenario.network,
        agents: &agents,
        max_demands: &zeros,
        control_period: scenario.control_period,
        dt: scenario.dt,
        network_path: Some(&scenario.network_path),
    };
    let failed = |error: ControlError| ReproduceError::Run { folder: controller.to_string(), error: error.into() };
    if !control::catalogue().iter().any(|c| c.name == controller) {
        return match control::build(controller, &[], &ctx) {
            Err(e @ ControlError::NotYetImplemented { .. }) => Ok(Some(Outcome::Unavailable(e.to_string()))),
            Err(error) => Err(failed(error)),
            Ok(_) => Ok(None),
        };
    }
    // A model file given for it that cannot be used is an error; its default one (a shipped
    // model, for the booster station) that cannot be used makes it not applicable.
    let given = models.for_controller(controller);
    match control::applicability(controller, &given, &ctx) {
        Ok(_) => Ok(None),
        Err(e @ (ControlError::NotApplicable { .. } | ControlError::MeshedNetwork { .. })) => {
            Ok(Some(Outcome::NotApplicable(e.to_string())))
        }
        Err(e) if given.is_empty() => Ok(Some(Outcome::NotApplicable(e.to_string()))),
        Err(error) => Err(failed(error)),
    }
}

/// [`skipped`] for each controller of `plan`, once each.
fn skips(plan: &Plan, scenario: &Scenario, models: &Models) -> Result<Vec<(String, Outcome)>, ReproduceError> {
    let mut names: Vec<&str> = plan.runs.iter().map(|(s, _)| s.controller.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    let mut out = Vec::new();
    for name in names {
        if let Some(outcome) = skipped(name, scenario, models)? {
            out.push((name.to_string(), outcome));
        }
    }
    Ok(out)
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
    let skips = skips(plan, &scenarios.day, models)?;
    let done = AtomicUsize::new(0);
    let total = plan.runs.len();
    let wrap = |c: Box<dyn control::Controller>, agents: &Agents| {
        if CENTRAL.contains(&c.name()) { behind_central_unit(c, agents) } else { Ok(c) }
    };
    let one = |spec: &RunSpec, folder: &String| -> Result<Outcome, ReproduceError> {
        let finished =
            || Progress { simulated_s: 0.0, runs_done: done.fetch_add(1, Ordering::Relaxed) + 1, runs: total };
        if let Some((_, outcome)) = skips.iter().find(|(name, _)| *name == spec.controller) {
            progress(finished());
            return Ok(outcome.clone());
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
        let recovery_s =
            spec.fault.as_ref().and_then(|f| recovery_time(&result.record, &result.agents, 60.0 * f.onset_min));
        let trace = (spec.profile == Profile::Startup).then(|| Box::new((result.agents, result.record)));
        Ok(Outcome::Ran { summary: Box::new(result.summary), trace, recovery_s })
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
    for controller in SURROGATE_USERS {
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
            params: crate::madrl::shipped_params(observation),
            evaluation: Some(crate::madrl::Evaluation {
                scenario: scenarios.day.path.clone(),
                every: crate::madrl::EVALUATE_EVERY,
            }),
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
        let scenarios = match &options.scenario {
            Some(day) => Scenarios::for_plant(day)?,
            None => Scenarios::load(&options.data)?,
        };
        let mut study = if options.quick { Study::quick() } else { Study::full(scenarios.day.duration) };
        // A failure after the end of a shorter day would be no disruption.
        study.t_fail_min.retain(|&t| 60.0 * t < study.day_duration_s.min(scenarios.day.duration));
        study.fault_onsets_min.retain(|&t| 60.0 * t < study.day_duration_s.min(scenarios.day.duration));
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
            self.options.models.clone()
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
            let skip = skipped(name, &day, &Models::default());
            assert!(matches!(skip, Ok(None)), "{name} does not run on the booster station: {skip:?}");
        }
        assert!(skipped("pid-magic", &day, &Models::default()).is_err());
    }

    /// A scenario of `network` through its day profile; the paths are never read.
    fn generated(network: hydraulics::Network) -> Scenario {
        let profile = crate::profile::day_profile(&crate::profile::DayProfileParams::for_network(&network, 0.3, 1));
        let path = PathBuf::from("generated.toml");
        Scenario::for_plant("generated", "", path.clone(), path.clone(), path, network, profile, Some(120.0), 1)
            .unwrap()
    }

    #[test]
    fn on_a_meshed_district_the_market_is_not_applicable_and_the_conventional_strategies_run() {
        let spec = hydraulics::generate::BuildingSpec::new(2, 2, 1);
        let district = generated(hydraulics::generate::district(3, &spec).unwrap());
        let none = Models::default();
        let Ok(Some(Outcome::NotApplicable(why))) = skipped("market", &district, &none) else { panic!("the market") };
        assert!(why.contains("not fed along a tree") && why.contains("district_3x2x2"), "{why}");
        for name in CONVENTIONAL.iter().chain(&[UNCONTROLLED, OPTIMAL]) {
            assert!(matches!(skipped(name, &district, &none), Ok(None)), "{name}");
        }
        // MPC and DMPC train a surrogate on first use; without a policy for it MADRL does not apply.
        for name in ["mpc", "dmpc"] {
            assert!(matches!(skipped(name, &district, &none), Ok(None)), "{name}");
        }
        for name in ["madrl-central", "madrl-partial"] {
            assert!(matches!(skipped(name, &district, &none), Ok(Some(Outcome::NotApplicable(_)))), "{name}");
        }
        // A model file given for it that cannot be read is an error, not a skip.
        let missing = Models::files(Some(Path::new("no-such-surrogate.json")), None, None);
        assert!(skipped("mpc", &district, &missing).is_err());
    }

    #[test]
    fn the_command_names_the_scenario_and_the_model_files() {
        let options = Options {
            data: "data".into(),
            scenario: Some("plant/scenario.toml".into()),
            out: "out/plant".into(),
            quick: true,
            retrain: false,
            models: Models::files(Some(Path::new("s.json")), None, Some(Path::new("p.safetensors"))),
        };
        assert_eq!(
            options.command(),
            "fluidmas reproduce --quick --scenario plant/scenario.toml --surrogate s.json --policy-partial \
             p.safetensors --out out/plant"
        );
        assert_eq!(options.models.for_controller("optimal"), [("surrogate".into(), "s.json".into())]);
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
        let spec = RunSpec {
            profile: Profile::Day,
            controller: "mpc".into(),
            parameters: vec![],
            t_fail_min: None,
            fault: None,
        };
        let scenario = scenario_of(&scenarios, &spec, &study, &models).unwrap();
        assert_eq!(scenario.text_parameters, [("surrogate".into(), surrogate.display().to_string())]);
        std::fs::remove_dir_all(&out).ok();
    }
}
