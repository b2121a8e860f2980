//! A seeded hyperparameter search for MADRL (`fluidmas train madrl --search N`): N trials, each
//! a set of `--param` settings drawn from a search space, each trained by [`madrl::train`] for
//! an equal share of the episode budget and evaluated on the evaluation scenario (the 30-min day
//! of the booster station by default); the policy kept is the one of the trial with the lowest
//! day cost.
//!
//! The space is written in the `--param` language, so that any key [`madrl::apply_params`]
//! accepts can be searched or fixed: a value `a|b|c` is a choice among texts, `lo..hi` a uniform
//! draw in [lo, hi) and `log:lo..hi` a log-uniform one (ln x uniform in [ln lo, ln hi)); bounds
//! written as whole numbers draw whole numbers. A plain `KEY=VALUE` fixes the key in every trial
//! (and takes it out of the space); a range or choice replaces the key's range in the space or
//! adds it. The default space is [`DEFAULT_SPACE`].
//!
//! Budget: with B episodes (`--episodes`) and N trials each trial trains for
//! ⌊B / (N·E)⌋·E episodes, E the parallel environments (one round of episodes each), so the
//! total never exceeds B. Trial k (from 0) trains with seed s + k, s the search's `--seed`, so
//! that its folder is what `fluidmas train madrl --seed s+k --episodes … --param …` writes.
//! The draws come from a ChaCha8 generator seeded with s: the same seed gives the same trials,
//! the same `search.csv` (but the wall times) and the same policy.
//!
//! Files in the search folder: `search.csv` (one row per trial: trial, seed, every key of the
//! space and every fixed key, episodes, best day cost, the flow deviation of that checkpoint,
//! wall s), `search.svg`/`.png` (day cost per trial), `policy.safetensors` (the best trial's
//! policy) and `trials/K/` (each trial's training folder, as `fluidmas train madrl` writes it).

use std::path::{Path, PathBuf};

use hydraulics::Network;
use learning::env::EnvConfig;
use learning::maac::MaacConfig;
use learning::maac::train::CurvePoint;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::madrl::{self, MadrlError, TrainOptions, TrainSummary, apply_params};
use crate::output::write_csv;
use crate::plot::{Chart, Curve, Style, draw_chart};

/// The space searched unless `--param` changes it: the learning rates, the temperature
/// (1 / reward_scale) and τ log-uniform over about a decade each side of the defaults
/// (`madrl::default_maac`), γ between a myopic and a far-sighted critic, and the batch, the
/// updates per cycle and the network widths over the values a 15-minute budget on 2 cores
/// allows (`docs/madrl.md`).
pub const DEFAULT_SPACE: [&str; 9] = [
    "pi_lr=log:1e-4..1e-2",
    "q_lr=log:1e-4..1e-2",
    "reward_scale=log:10..1000",
    "gamma=0.8..0.98",
    "tau=log:0.002..0.05",
    "batch=64|128|256",
    "updates_per_cycle=1..7",
    "actor_hidden=32|64|128",
    "critic_hidden=32|64|128",
];

/// Why a search could not run: a setting (`--param`), a training, or the search's own arguments.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    #[error(transparent)]
    Madrl(#[from] MadrlError),
    #[error("--search {trials}: {message}")]
    Search { trials: usize, message: String },
}

/// How one key of the space is drawn.
#[derive(Debug, Clone, PartialEq)]
enum Range {
    /// One of these texts, each as likely.
    Choice(Vec<String>),
    /// x uniform in [lo, hi) (`log`: ln x uniform in [ln lo, ln hi)); `whole`: rounded down
    /// to a whole number.
    Interval { lo: f64, hi: f64, log: bool, whole: bool },
}

impl Range {
    /// A range or choice (`a|b`, `lo..hi`, `log:lo..hi`), or `None` for a plain value.
    fn parse(param: &str, text: &str) -> Result<Option<Range>, MadrlError> {
        let fail = |message: &str| MadrlError::Param { param: param.to_string(), message: message.to_string() };
        if text.contains('|') {
            let options: Vec<String> = text.split('|').map(|s| s.trim().to_string()).collect();
            if options.iter().any(String::is_empty) {
                return Err(fail("a choice a|b|… has an empty option"));
            }
            return Ok(Some(Range::Choice(options)));
        }
        let (log, bounds) = match text.strip_prefix("log:") {
            Some(rest) => (true, rest),
            None => (false, text),
        };
        let Some((lo, hi)) = bounds.split_once("..") else {
            return if log { Err(fail("expected log:LO..HI")) } else { Ok(None) };
        };
        let (lo, hi) = (lo.trim(), hi.trim());
        let number = |s: &str| s.parse::<f64>().ok().filter(|x| x.is_finite());
        let (Some(l), Some(h)) = (number(lo), number(hi)) else {
            return Err(fail("the bounds of LO..HI must be numbers"));
        };
        if l >= h || (log && l <= 0.0) {
            return Err(fail(if log { "log:LO..HI needs 0 < LO < HI" } else { "LO..HI needs LO < HI" }));
        }
        let whole = lo.parse::<u64>().is_ok() && hi.parse::<u64>().is_ok();
        Ok(Some(Range::Interval { lo: l, hi: h, log, whole }))
    }

    /// One draw, as the `--param` value text (a real to 3 significant digits).
    fn draw(&self, rng: &mut ChaCha8Rng) -> String {
        match self {
            Range::Choice(options) => options[rng.random_range(0..options.len())].clone(),
            Range::Interval { lo, hi, log, whole } => {
                let u: f64 = rng.random();
                let x = if *log { (lo.ln() + u * (hi.ln() - lo.ln())).exp() } else { lo + u * (hi - lo) };
                if *whole {
                    format!("{}", (x.floor() as u64).clamp(*lo as u64, *hi as u64 - 1))
                } else {
                    // 3 significant digits, printed as the shortest text of that number
                    let rounded: f64 = format!("{x:.2e}").parse().unwrap_or(x);
                    format!("{rounded}")
                }
            }
        }
    }
}

/// The trials of a search: what each trains with.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchPlan {
    /// Every key of the `--param` settings, searched ones first, in the order of `search.csv`.
    pub keys: Vec<String>,
    pub trials: Vec<Trial>,
    /// Episodes each trial trains for.
    pub episodes_per_trial: u64,
}

/// One trial: its training seed and its `--param` values, one per key of [`SearchPlan::keys`].
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    pub seed: u64,
    pub values: Vec<String>,
}

impl SearchPlan {
    /// Draw `trials` sets of settings from [`DEFAULT_SPACE`] changed by `template.params`, with
    /// `template.seed`, within `template.episodes`; every trial's settings are checked as
    /// `fluidmas train madrl` checks them, so that nothing is trained if one is wrong.
    pub fn new(template: &TrainOptions, trials: usize) -> Result<Self, SearchError> {
        let budget_error = |message: String| SearchError::Search { trials, message };
        if trials == 0 {
            return Err(budget_error("a search needs at least one trial".into()));
        }
        let mut space: Vec<(String, Range)> = Vec::new();
        let mut fixed: Vec<(String, String)> = Vec::new();
        for param in DEFAULT_SPACE.iter().map(|p| p.to_string()).chain(template.params.iter().cloned()) {
            let Some((key, text)) = param.split_once('=') else {
                return Err(MadrlError::Param { param, message: "expected KEY=VALUE".into() }.into());
            };
            let (key, text) = (key.trim().to_string(), text.trim().to_string());
            space.retain(|(k, _)| *k != key);
            fixed.retain(|(k, _)| *k != key);
            match Range::parse(&param, &text)? {
                Some(range) => space.push((key, range)),
                None => fixed.push((key, text)),
            }
        }
        let keys: Vec<String> =
            space.iter().map(|(k, _)| k.clone()).chain(fixed.iter().map(|(k, _)| k.clone())).collect();
        let width = template.maac.envs.max(1) as u64;
        let episodes_per_trial = template.episodes / (trials as u64 * width) * width;
        if episodes_per_trial == 0 {
            return Err(budget_error(format!(
                "--episodes {} is too few for {trials} trials of at least one round of {width} episodes",
                template.episodes
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(template.seed);
        let trials = (0..trials as u64)
            .map(|k| {
                let drawn = space.iter().map(|(_, range)| range.draw(&mut rng));
                let values: Vec<String> = drawn.chain(fixed.iter().map(|(_, v)| v.clone())).collect();
                Trial { seed: template.seed + k, values }
            })
            .collect::<Vec<_>>();
        let plan = SearchPlan { keys, trials, episodes_per_trial };
        for trial in &plan.trials {
            let (mut env, mut maac) = (EnvConfig { observation: template.observation, ..template.env }, template.maac);
            apply_params(&mut env, &mut maac, &plan.params(trial))?;
        }
        Ok(plan)
    }

    /// A trial's settings as `--param` texts.
    pub fn params(&self, trial: &Trial) -> Vec<String> {
        self.keys.iter().zip(&trial.values).map(|(k, v)| format!("{k}={v}")).collect()
    }
}

/// Where a search is: the trial being trained (from 0), its latest round, and the search's
/// lowest day cost so far.
#[derive(Debug, Clone, Copy)]
pub struct SearchProgress<'a> {
    pub trial: usize,
    pub point: &'a CurvePoint,
    pub best_day_cost: Option<f64>,
}

/// The outcome of one trial (a row of `search.csv`).
#[derive(Debug, Clone)]
pub struct TrialResult {
    pub trial: usize,
    pub seed: u64,
    pub values: Vec<String>,
    pub episodes: u64,
    /// The lowest day cost of its evaluations and the mean flow deviation (m³/h) of that
    /// checkpoint, the policy it kept.
    pub best_day_cost: f64,
    pub day_flow_deviation: f64,
    /// Training and evaluation (s).
    pub wall_s: f64,
}

/// The search's record: every trial, and which one's policy was kept.
#[derive(Debug, Clone)]
pub struct SearchSummary {
    pub keys: Vec<String>,
    pub trials: Vec<TrialResult>,
    /// Index into `trials` of the lowest day cost (the first of equals).
    pub best: usize,
}

/// The header of `search.csv` for the keys of a plan.
fn csv_header(keys: &[String]) -> Vec<String> {
    let columns = ["episodes", "best_day_cost", "day_flow_deviation", "wall_s"];
    ["trial", "seed"]
        .iter()
        .map(|s| s.to_string())
        .chain(keys.iter().cloned())
        .chain(columns.map(String::from))
        .collect()
}

impl TrialResult {
    fn csv_record(&self) -> Vec<String> {
        let numbers = [self.best_day_cost, self.day_flow_deviation, self.wall_s].map(|x| format!("{x}"));
        [self.trial.to_string(), self.seed.to_string()]
            .into_iter()
            .chain(self.values.iter().cloned())
            .chain(std::iter::once(self.episodes.to_string()))
            .chain(numbers)
            .collect()
    }
}

/// Run the search `plan` with the training `template` (its `out` is the search folder, its
/// `evaluation` the scenario each trial is evaluated on — required); `progress` hears every
/// round of every trial.
pub fn search(
    network: &Network,
    template: &TrainOptions,
    plan: &SearchPlan,
    progress: &mut dyn FnMut(&SearchProgress),
) -> Result<SearchSummary, SearchError> {
    let out = &template.out;
    if template.evaluation.is_none() {
        let message = "a search ranks its trials on an evaluation scenario: give --evaluate SCENARIO".into();
        return Err(SearchError::Search { trials: plan.trials.len(), message });
    }
    let mut results: Vec<TrialResult> = Vec::with_capacity(plan.trials.len());
    let mut best: Option<usize> = None;
    for (k, trial) in plan.trials.iter().enumerate() {
        let options = TrainOptions {
            episodes: plan.episodes_per_trial,
            seed: trial.seed,
            out: trial_folder(out, k),
            resume: false,
            maac: MaacConfig { seed: trial.seed, ..template.maac },
            params: plan.params(trial),
            ..template.clone()
        };
        let best_so_far = best.map(|b| results[b].best_day_cost);
        let summary = madrl::train(network, &options, &mut |point, _| {
            let best_day_cost = match (best_so_far, point.day_cost) {
                (Some(b), Some(c)) => Some(b.min(c)),
                (b, c) => b.or(c),
            };
            progress(&SearchProgress { trial: k, point, best_day_cost });
        })?;
        let result = trial_result(k, trial, &summary, &options.out)?;
        if best.is_none_or(|b| result.best_day_cost < results[b].best_day_cost) {
            best = Some(k);
        }
        results.push(result);
    }
    let best = best.unwrap_or(0);
    let kept = trial_folder(out, best).join("policy.safetensors");
    let policy = out.join("policy.safetensors");
    std::fs::copy(&kept, &policy).map_err(|e| io_error(&policy, e))?;
    let summary = SearchSummary { keys: plan.keys.clone(), trials: results, best };
    write_search(&summary, out)?;
    Ok(summary)
}

/// `OUT/trials/K`.
pub fn trial_folder(out: &Path, trial: usize) -> PathBuf {
    out.join("trials").join(trial.to_string())
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> MadrlError {
    MadrlError::Io { path: path.to_path_buf(), message: e.to_string() }
}

/// A trial's row from its training summary; a trial without an evaluated checkpoint is an error.
fn trial_result(k: usize, trial: &Trial, summary: &TrainSummary, folder: &Path) -> Result<TrialResult, MadrlError> {
    let (Some(best_day_cost), Some(day_flow_deviation)) = (summary.best_day_cost, summary.best_day_flow_deviation)
    else {
        return Err(io_error(folder, "the trial has no evaluated checkpoint"));
    };
    Ok(TrialResult {
        trial: k,
        seed: trial.seed,
        values: trial.values.clone(),
        episodes: summary.episodes,
        best_day_cost,
        day_flow_deviation,
        wall_s: summary.wall_s + summary.evaluation_s,
    })
}

/// `search.csv` and `search.svg`/`.png` (day cost per trial, the kept one marked).
fn write_search(summary: &SearchSummary, out: &Path) -> Result<(), MadrlError> {
    let path = out.join("search.csv");
    let rows = summary.trials.iter().map(TrialResult::csv_record);
    write_csv(&path, std::iter::once(csv_header(&summary.keys)).chain(rows)).map_err(|e| io_error(&path, e))?;
    let points = |trials: &mut dyn Iterator<Item = &TrialResult>| -> Vec<(f64, f64)> {
        trials.map(|t| (t.trial as f64, t.best_day_cost)).collect()
    };
    let chart = Chart {
        title: format!("hyperparameter search: {} trials", summary.trials.len()),
        x_label: "trial".into(),
        y_label: "best day cost of the trial".into(),
        curves: vec![
            Curve { label: "trials".into(), points: points(&mut summary.trials.iter()), style: Style::Markers },
            Curve {
                label: "kept".into(),
                points: points(&mut summary.trials.iter().skip(summary.best).take(1)),
                style: Style::LineMarkers,
            },
        ],
    };
    draw_chart(&chart, &out.join("search.svg"), &out.join("search.png"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::madrl::Evaluation;
    use crate::scenario::Scenario;
    use learning::env::ObservationSet;
    use learning::maac::policy::TensorFile;

    /// A folder of its own under the temporary folder, empty.
    fn fresh(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("fluidmas-search-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// A search of `trials` trials into `out`, evaluated on `scenario` at the end of each trial
    /// only, `params` over the default space.
    fn template(scenario: PathBuf, out: PathBuf, episodes: u64, params: &[&str]) -> TrainOptions {
        TrainOptions {
            observation: ObservationSet::Partial,
            episodes,
            seed: 5,
            out,
            resume: false,
            checkpoint_every: 25,
            env: EnvConfig::default(),
            maac: madrl::default_maac(5),
            params: params.iter().map(|p| p.to_string()).collect(),
            evaluation: Some(Evaluation { scenario, every: 1_000_000 }),
        }
    }

    /// The rows of `search.csv` without the wall time (the last column).
    fn rows_without_wall(out: &Path) -> Vec<Vec<String>> {
        let mut reader = csv::Reader::from_path(out.join("search.csv")).unwrap();
        let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
        assert_eq!(header.last().map(String::as_str), Some("wall_s"));
        reader.records().map(|r| r.unwrap().iter().rev().skip(1).map(String::from).collect()).collect()
    }

    /// Search, then check the record: one row per trial, the kept policy the best trial's.
    fn search_and_check(network: &Network, options: &TrainOptions, trials: usize) -> SearchSummary {
        let plan = SearchPlan::new(options, trials).unwrap();
        let mut rounds = 0;
        let summary = search(network, options, &plan, &mut |_| rounds += 1).unwrap();
        let rows = rows_without_wall(&options.out);
        assert_eq!(rows.len(), trials);
        assert!(rounds >= trials);
        let costs: Vec<f64> = summary.trials.iter().map(|t| t.best_day_cost).collect();
        let lowest = costs.iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(costs[summary.best], lowest, "{costs:?}");
        let kept = std::fs::read(options.out.join("policy.safetensors")).unwrap();
        let best = std::fs::read(trial_folder(&options.out, summary.best).join("policy.safetensors")).unwrap();
        assert!(kept == best, "the kept policy is trial {}'s", summary.best);
        assert!(summary.trials.iter().all(|t| t.episodes == plan.episodes_per_trial));
        assert!(plan.episodes_per_trial * trials as u64 <= options.episodes);
        for name in ["search.svg", "search.png", "trials/0/training.json", "trials/2/curve.csv"] {
            assert!(options.out.join(name).is_file(), "{name}");
        }
        summary
    }

    #[test]
    fn the_space_is_drawn_from_the_seed_and_changed_or_fixed_by_params() {
        let base = template(PathBuf::from("day.toml"), PathBuf::from("out"), 1200, &[]);
        let plan = SearchPlan::new(&base, 4).unwrap();
        assert_eq!(plan.keys.len(), DEFAULT_SPACE.len());
        assert_eq!(plan.episodes_per_trial, 300);
        assert_eq!(plan, SearchPlan::new(&base, 4).unwrap(), "same seed, same trials");
        let other = SearchPlan::new(&TrainOptions { seed: 6, ..base.clone() }, 4).unwrap();
        assert_ne!(plan.trials[0].values, other.trials[0].values);
        for trial in &plan.trials {
            let value = |key: &str| trial.values[plan.keys.iter().position(|k| k == key).unwrap()].clone();
            let pi_lr: f64 = value("pi_lr").parse().unwrap();
            assert!((1e-4..1e-2).contains(&pi_lr), "{pi_lr}");
            let upc: u64 = value("updates_per_cycle").parse().unwrap();
            assert!((1..7).contains(&upc));
            assert!(["64", "128", "256"].contains(&value("batch").as_str()));
        }
        let params = ["batch=96", "gamma=0.9..0.95", "levels=5|7"];
        let changed = SearchPlan::new(&TrainOptions { params: params.map(String::from).to_vec(), ..base.clone() }, 3);
        let changed = changed.unwrap();
        let at = |key: &str| changed.keys.iter().position(|k| k == key).unwrap();
        assert_eq!(changed.keys.last().map(String::as_str), Some("batch"), "a fixed key comes after the searched");
        for trial in &changed.trials {
            assert_eq!(trial.values[at("batch")], "96");
            assert!(["5", "7"].contains(&trial.values[at("levels")].as_str()));
            let gamma: f64 = trial.values[at("gamma")].parse().unwrap();
            assert!((0.9..0.95).contains(&gamma));
        }
        let error = |params: &[&str], trials: usize| {
            let options = TrainOptions { params: params.iter().map(|p| p.to_string()).collect(), ..base.clone() };
            SearchPlan::new(&options, trials).unwrap_err().to_string()
        };
        assert!(error(&["tau=log:0..1"], 2).contains("0 < LO < HI"));
        assert!(error(&["gamma=0.9..0.5"], 2).contains("LO < HI"));
        assert!(error(&["gamma=a..b"], 2).contains("numbers"));
        assert!(error(&["bogus=1|2"], 2).contains("unknown hyperparameter"));
        assert!(error(&["gamma=1..3"], 2).contains("gamma"), "every trial checked");
        assert!(error(&[], 101).contains("--search 101") && error(&[], 101).contains("too few"));
        assert!(error(&[], 0).contains("at least one trial"));
        let unevaluated = TrainOptions { evaluation: None, ..base.clone() };
        let e = search(&hydraulics::booster_station(), &unevaluated, &plan, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("--evaluate"), "{e}");
    }

    #[test]
    fn a_tiny_search_on_a_generated_building_keeps_the_best_trial_and_repeats_with_its_seed() {
        use hydraulics::generate::{BuildingSpec, building};
        let spec = BuildingSpec::new(2, 2, 1);
        let net = building(&spec).unwrap();
        // Its own evaluation scenario: 20 s of its day profile.
        let dir = fresh("building");
        let profile = crate::profile::plant_day_profile(&net, spec.consumers_per_pump(), 3);
        let (network_file, profile_file) = (Path::new("network.toml"), Path::new("profile.csv"));
        let scenario = Scenario::for_plant(
            &net.name,
            "a generated building",
            dir.join("scenario.toml"),
            dir.join(network_file),
            dir.join(profile_file),
            net.clone(),
            profile,
            Some(20.0),
            3,
        )
        .unwrap();
        std::fs::write(dir.join(network_file), hydraulics::write_network(&net, "a generated building")).unwrap();
        std::fs::write(dir.join(profile_file), scenario.profile.to_csv()).unwrap();
        std::fs::write(dir.join("scenario.toml"), scenario.to_toml(network_file, profile_file)).unwrap();
        // 3 trials of 2 rounds of 12 episodes; the levels searched, the critic's width fixed.
        let params = ["levels=5|10", "critic_hidden=32"];
        let first = template(dir.join("scenario.toml"), dir.join("first"), 3 * 24 + 5, &params);
        let a = search_and_check(&net, &first, 3);
        let second = TrainOptions { out: dir.join("second"), ..first.clone() };
        let b = search_and_check(&net, &second, 3);
        assert_eq!(rows_without_wall(&first.out), rows_without_wall(&second.out), "same seed, same trials");
        assert_eq!(a.best, b.best);
        // The same tensors and metadata (the file's bytes order the metadata as a hash map does).
        let policy = |out: &Path| TensorFile::read(&out.join("policy.safetensors")).unwrap();
        let (p, q) = (policy(&first.out), policy(&second.out));
        assert!(p.tensors == q.tensors && p.metadata == q.metadata, "same seed, same policy");
        assert!(a.trials.iter().all(|t| t.best_day_cost.is_finite() && t.day_flow_deviation >= 0.0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_tiny_search_on_the_booster_station_records_every_trial() {
        // The first 60 s of the 30-min day (the whole day takes most of the test's time).
        let dir = fresh("booster");
        let mut day = Scenario::load(control::madrl::resolve(madrl::EVALUATION_DAY)).unwrap();
        day.duration = 60.0;
        std::fs::write(dir.join("day.toml"), day.to_toml(&day.network_path, &day.profile_path)).unwrap();
        let options = template(dir.join("day.toml"), dir.join("search"), 3 * 12, &["critic_hidden=32"]);
        let s = search_and_check(&hydraulics::booster_station(), &options, 3);
        assert!(s.trials.iter().all(|t| t.best_day_cost > 0.0 && t.episodes == 12), "{:?}", s.trials);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
