//! Parameter sweeps, run in parallel across cores (rayon), one result folder per run and a
//! `sweep.csv` beside them.
//!
//! The disruption sweep (paper Fig. 10): the scenario once without a partition, then once per
//! failure time t_fail with the partition from t_fail to the end — the scenario's own partition
//! groups if it declares one, else the subsystems of the network (each pump with the valves it
//! serves: the paper's lower and upper subsystem).
//!
//! The DMPC communication sweep (paper Fig. 9): DMPC once per number of rounds, beside central
//! MPC and the optimal benchmark on the same scenario, each cost also relative to theirs; each
//! of them takes those of the given controller parameters it has (e.g. `surrogate=FILE` all
//! three, `horizon` MPC and DMPC).

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::output::{OutputError, write_csv, write_outputs};
use crate::runner::{RunError, RunResult, Wrap, run_with};
use crate::scenario::{DisruptionRecord, Scenario};

/// One line of `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub t_fail_min: f64,
    pub total_cost: f64,
    pub energy_kwh: f64,
    pub flow_deviation_mean: f64,
    /// Total cost relative to the undisrupted run of the same controller.
    pub relative_cost: f64,
}

/// Why a sweep stopped.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("run with t_fail = {t_fail_min} min: {error}")]
    Run { t_fail_min: f64, error: RunError },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("cannot write {path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("--t-fail {0} min is not a time within the scenario")]
    BadTime(f64),
    #[error("--t-fail {0} min is given twice; each failure time is one run (folder t_fail_{0}min)")]
    RepeatedTime(f64),
    #[error("--rounds {0} is given twice; each number of rounds is one run (folder dmpc_rounds_{0})")]
    RepeatedRounds(usize),
    #[error("run '{label}': {error}")]
    Case { label: String, error: RunError },
    #[error("{0}")]
    Scenario(#[from] crate::scenario::ScenarioError),
    #[error("--param {0}: none of mpc, optimal and dmpc takes a parameter of this name")]
    UnknownParameter(String),
}

/// The controller parameters of a sweep: numbers and text (file paths), by name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Parameters {
    pub numbers: Vec<(String, f64)>,
    pub text: Vec<(String, String)>,
}

impl Parameters {
    /// Those of the parameters that `controller` takes.
    fn of(&self, controller: &str) -> Parameters {
        let info = control::catalogue().into_iter().find(|c| c.name == controller);
        let takes_number = |k: &str| info.as_ref().is_some_and(|c| c.parameters.iter().any(|p| p.name == k));
        let takes_text = |k: &str| info.as_ref().is_some_and(|c| c.text_parameters.iter().any(|p| p.name == k));
        Parameters {
            numbers: self.numbers.iter().filter(|(k, _)| takes_number(k)).cloned().collect(),
            text: self.text.iter().filter(|(k, _)| takes_text(k)).cloned().collect(),
        }
    }

    /// `scenario` with `controller` and those of the parameters it takes, `extra` over them.
    fn apply(&self, scenario: &Scenario, controller: &str, extra: &[(String, f64)]) -> Result<Scenario, SweepError> {
        let own = self.of(controller);
        let numbers: Vec<(String, f64)> = own.numbers.into_iter().chain(extra.iter().cloned()).collect();
        Ok(scenario.clone().with_controller(controller, &numbers)?.with_text_parameters(&own.text))
    }
}

/// One line of the DMPC rounds sweep's `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundsRow {
    pub rounds: usize,
    pub total_cost: f64,
    pub energy_kwh: f64,
    pub flow_deviation_mean: f64,
    pub relative_to_mpc: f64,
    pub relative_to_optimal: f64,
}

/// Run DMPC with each number of `rounds`, central MPC and the optimal benchmark on `scenario`
/// (in parallel), each with those of `parameters` it takes, and write `out/dmpc_rounds_<k>/`,
/// `out/mpc/`, `out/optimal/` and `out/sweep.csv`. A parameter none of them takes is an error.
pub fn dmpc_rounds_sweep(
    scenario: &Scenario,
    rounds: &[usize],
    parameters: &Parameters,
    out: &Path,
) -> Result<Vec<RoundsRow>, SweepError> {
    if let Some(k) = first_repeated(rounds) {
        return Err(SweepError::RepeatedRounds(*k));
    }
    let controllers = ["mpc", "optimal", "dmpc"];
    let names = parameters.numbers.iter().map(|(k, _)| k).chain(parameters.text.iter().map(|(k, _)| k));
    for name in names {
        let taken = |c: &&str| {
            let own = parameters.of(c);
            own.numbers.iter().any(|(k, _)| k == name) || own.text.iter().any(|(k, _)| k == name)
        };
        if !controllers.iter().any(taken) {
            return Err(SweepError::UnknownParameter(name.clone()));
        }
    }
    let mut cases: Vec<(String, Scenario)> = vec![
        ("mpc".into(), parameters.apply(scenario, "mpc", &[])?),
        ("optimal".into(), parameters.apply(scenario, "optimal", &[])?),
    ];
    for &k in rounds {
        cases.push((format!("dmpc_rounds_{k}"), parameters.apply(scenario, "dmpc", &[("rounds".into(), k as f64)])?));
    }
    let results: Vec<RunResult> = cases
        .par_iter()
        .map(|(label, s)| {
            run_with(s, &|c, _| Ok(c), &mut |_| {}).map_err(|error| SweepError::Case { label: label.clone(), error })
        })
        .collect::<Result<_, _>>()?;
    for ((label, _), r) in cases.iter().zip(&results) {
        write_outputs(r, &out.join(label))?;
    }
    let (mpc, optimal) = (results[0].summary.total_cost, results[1].summary.total_cost);
    let relative = |c: f64, base: f64| if base > 0.0 { c / base } else { f64::NAN };
    let rows: Vec<RoundsRow> = rounds
        .iter()
        .zip(&results[2..])
        .map(|(&k, r)| RoundsRow {
            rounds: k,
            total_cost: r.summary.total_cost,
            energy_kwh: r.summary.energy_kwh,
            flow_deviation_mean: r.summary.flow_deviation_mean,
            relative_to_mpc: relative(r.summary.total_cost, mpc),
            relative_to_optimal: relative(r.summary.total_cost, optimal),
        })
        .collect();
    let header =
        ["rounds", "total_cost", "energy_kwh", "flow_deviation_mean", "relative_to_mpc", "relative_to_optimal"];
    let records = rows.iter().map(|r| {
        let numbers = [r.total_cost, r.energy_kwh, r.flow_deviation_mean, r.relative_to_mpc, r.relative_to_optimal];
        std::iter::once(r.rounds.to_string()).chain(numbers.map(|v| format!("{v:.9}"))).collect::<Vec<_>>()
    });
    write_sweep_csv(out, &header, records)?;
    Ok(rows)
}

/// `scenario` without its partitions, then, for a failure time `t_fail_min` (minutes),
/// partitioned from then to the end: into the scenario's own partition groups if it declares
/// any, else into the subsystems of the network. Its other disruptions are kept.
pub fn disrupted(scenario: &Scenario, t_fail_min: Option<f64>) -> Scenario {
    let groups = scenario.disruptions.iter().find_map(|d| match d {
        DisruptionRecord::Partition { groups, .. } => groups.clone(),
        _ => None,
    });
    let mut s = scenario.clone();
    s.disruptions.retain(|d| !matches!(d, DisruptionRecord::Partition { .. }));
    if let Some(t) = t_fail_min {
        s.disruptions.push(DisruptionRecord::Partition { at: t * 60.0, heal: None, groups });
    }
    s
}

/// The first value of `values` that comes again later.
fn first_repeated<T: PartialEq>(values: &[T]) -> Option<&T> {
    values.iter().enumerate().find(|(k, v)| values[k + 1..].contains(v)).map(|(_, v)| v)
}

/// Check the failure times of a disruption sweep (minutes): each a time within the scenario,
/// none twice.
pub fn check_failure_times(scenario: &Scenario, t_fail_min: &[f64]) -> Result<(), SweepError> {
    if let Some(&bad) = t_fail_min.iter().find(|&&t| !(t.is_finite() && t >= 0.0 && t * 60.0 < scenario.duration)) {
        return Err(SweepError::BadTime(bad));
    }
    match first_repeated(t_fail_min) {
        Some(&t) => Err(SweepError::RepeatedTime(t)),
        None => Ok(()),
    }
}

/// Run the disruption sweep and write `out/undisrupted/`, `out/t_fail_<T>min/` and
/// `out/sweep.csv`.
pub fn disruption_sweep(
    scenario: &Scenario,
    t_fail_min: &[f64],
    wrap: &Wrap,
    out: &Path,
) -> Result<Vec<SweepRow>, SweepError> {
    check_failure_times(scenario, t_fail_min)?;
    let cases: Vec<Option<f64>> = std::iter::once(None).chain(t_fail_min.iter().map(|&t| Some(t))).collect();
    let results: Vec<RunResult> = cases
        .par_iter()
        .map(|&t| {
            run_with(&disrupted(scenario, t), wrap, &mut |_| {})
                .map_err(|error| SweepError::Run { t_fail_min: t.unwrap_or(f64::INFINITY), error })
        })
        .collect::<Result<_, _>>()?;
    let folder = |t: Option<f64>| match t {
        None => out.join("undisrupted"),
        Some(t) => out.join(format!("t_fail_{t}min")),
    };
    for (t, r) in cases.iter().zip(&results) {
        write_outputs(r, &folder(*t))?;
    }
    let base = results[0].summary.total_cost;
    let rows: Vec<SweepRow> = cases[1..]
        .iter()
        .zip(&results[1..])
        .map(|(t, r)| SweepRow {
            t_fail_min: t.unwrap_or(0.0),
            total_cost: r.summary.total_cost,
            energy_kwh: r.summary.energy_kwh,
            flow_deviation_mean: r.summary.flow_deviation_mean,
            relative_cost: if base > 0.0 { r.summary.total_cost / base } else { 1.0 },
        })
        .collect();
    let header = ["t_fail_min", "total_cost", "energy_kwh", "flow_deviation_mean", "relative_cost"];
    let records = rows.iter().map(|r| {
        let numbers = [r.total_cost, r.energy_kwh, r.flow_deviation_mean, r.relative_cost];
        std::iter::once(r.t_fail_min.to_string()).chain(numbers.map(|v| format!("{v:.9}"))).collect::<Vec<_>>()
    });
    write_sweep_csv(out, &header, records)?;
    Ok(rows)
}

/// Write `out/sweep.csv`: the header, then one record per sweep point.
fn write_sweep_csv(out: &Path, header: &[&str], records: impl Iterator<Item = Vec<String>>) -> Result<(), SweepError> {
    let path = out.join("sweep.csv");
    let header = header.iter().map(|h| h.to_string()).collect();
    write_csv(&path, std::iter::once(header).chain(records)).map_err(|error| SweepError::Io { path, error })
}

#[cfg(test)]
mod tests {
    use super::*;

    const STARTUP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/startup30s.toml");

    #[test]
    fn a_failure_time_or_a_number_of_rounds_given_twice_is_refused_before_any_run() {
        let scenario = Scenario::load(STARTUP).unwrap();
        let out = std::env::temp_dir().join(format!("fluidmas-sweep-twice-{}", std::process::id()));
        let wrap = |c: Box<dyn control::Controller>, _: &agents::Agents| Ok(c);
        let err = disruption_sweep(&scenario, &[0.1, 0.2, 0.1], &wrap, &out).unwrap_err();
        assert!(matches!(err, SweepError::RepeatedTime(t) if t == 0.1), "{err}");
        assert!(err.to_string().contains("0.1 min is given twice"), "{err}");
        assert!(check_failure_times(&scenario, &[0.1, 0.2]).is_ok());
        assert!(matches!(check_failure_times(&scenario, &[0.6]), Err(SweepError::BadTime(_))), "beyond 30 s");
        let err = dmpc_rounds_sweep(&scenario, &[0, 2, 2], &Parameters::default(), &out).unwrap_err();
        assert!(matches!(err, SweepError::RepeatedRounds(2)), "{err}");
        assert!(!out.exists(), "nothing was written");
    }

    #[test]
    fn each_controller_of_the_rounds_sweep_takes_the_parameters_it_has() {
        let given = Parameters {
            numbers: vec![("horizon".into(), 2.0), ("levels".into(), 10.0)],
            text: vec![("surrogate".into(), "s.json".into())],
        };
        let surrogate = vec![("surrogate".to_string(), "s.json".to_string())];
        assert_eq!(given.of("mpc"), Parameters { numbers: vec![("horizon".into(), 2.0)], text: surrogate.clone() });
        assert_eq!(given.of("optimal"), Parameters { numbers: vec![("levels".into(), 10.0)], text: surrogate.clone() });
        let scenario = Scenario::load(STARTUP).unwrap();
        let dmpc = given.apply(&scenario, "dmpc", &[("rounds".into(), 3.0)]).unwrap();
        assert_eq!(dmpc.parameters, [("horizon".to_string(), 2.0), ("rounds".to_string(), 3.0)]);
        assert_eq!(dmpc.text_parameters, surrogate);
        let out = std::env::temp_dir().join(format!("fluidmas-sweep-unknown-{}", std::process::id()));
        let unknown = Parameters { numbers: vec![("safety_factor".into(), 1.2)], text: vec![] };
        let err = dmpc_rounds_sweep(&scenario, &[0], &unknown, &out).unwrap_err();
        assert!(matches!(&err, SweepError::UnknownParameter(k) if k == "safety_factor"), "{err}");
        assert!(!out.exists());
    }
}
