//! The other side: fluidmas on the same `.inp` file, as a [`Trajectory`] in the reference's shape,
//! and its timings for the side-by-side benchmark.

use std::path::Path;

use hydraulics::inp::{InpModel, read_inp};
use hydraulics::period::{self, PeriodRun, RunOptions};
use hydraulics::solver::{Conditions, HydraulicState, Solver};
use hydraulics::units::bar_to_metres;

use crate::compare::Trajectory;
use crate::error::ReferenceError;
use crate::timing::{Start, Timing};

fn failed(file: &Path, stage: &'static str) -> impl FnOnce(String) -> ReferenceError {
    let file = file.to_path_buf();
    move |message| ReferenceError::Fluidmas { file, stage, message }
}

/// Reads an `.inp` file with fluidmas's reader (`hydraulics::inp::read_inp`).
pub fn read_model(path: impl AsRef<Path>) -> Result<InpModel, ReferenceError> {
    let path = path.as_ref();
    read_inp(path).map_err(|error| failed(path, "reading")(error.to_string()))
}

/// fluidmas's extended-period run of the file (`hydraulics::period::run`, default options), as
/// a trajectory: heads converted from bar to m (H / ρg, `units::bar_to_metres`), flows in m³/h.
pub fn fluidmas_run(path: impl AsRef<Path>) -> Result<Trajectory, ReferenceError> {
    run_model(path.as_ref(), read_model(path.as_ref())?)
}

/// fluidmas's snapshot at t = 0 alone: the same run with the duration set to 0 (patterns,
/// controls and tank levels as at the start), one time.
pub fn fluidmas_snapshot(path: impl AsRef<Path>) -> Result<Trajectory, ReferenceError> {
    let mut model = read_model(path.as_ref())?;
    model.schedule.times.duration = 0;
    run_model(path.as_ref(), model)
}

fn run_model(path: &Path, model: InpModel) -> Result<Trajectory, ReferenceError> {
    let run = period::run(&model.network, &model.schedule, RunOptions::default())
        .map_err(|error| failed(path, "the extended-period run")(error.to_string()))?;
    Ok(trajectory(&model, &run))
}

/// A fluidmas run in the reference's shape: the network's ids, each snapshot's time, heads (m)
/// and flows (m³/h).
pub fn trajectory(model: &InpModel, run: &PeriodRun) -> Trajectory {
    Trajectory {
        times_s: run.times().map(|t| t as f64).collect(),
        node_ids: model.network.nodes.iter().map(|node| node.id.clone()).collect(),
        link_ids: model.network.links.iter().map(|link| link.id.clone()).collect(),
        heads_m: run.snapshots.iter().map(|s| s.heads.iter().map(|&h| bar_to_metres(h)).collect()).collect(),
        flows_m3h: run.snapshots.iter().map(|s| s.flows.clone()).collect(),
    }
}

/// Times `repeats` steady solves of the network as read (the file's initial settings, statuses
/// and its demands at the start), with one `Solver` (its symbolic analysis done once, as EPANET's
/// `EN_openH` does it): [`Start::Cold`] from `HydraulicState::cold` each time, [`Start::Warm`]
/// from the last solution after one untimed solve.
pub fn fluidmas_steady_solve_time(
    path: impl AsRef<Path>,
    repeats: usize,
    start: Start,
) -> Result<Timing, ReferenceError> {
    let path = path.as_ref();
    let model = read_model(path)?;
    let network = &model.network;
    let (settings, statuses) = (network.initial_settings(), network.initial_statuses());
    let conditions = Conditions { settings: &settings, statuses: Some(&statuses), demands: None };
    let mut solver = Solver::new(network);
    let mut state = HydraulicState::cold(network);
    let solve_failed = |error: hydraulics::SolveError| failed(path, "the steady solve")(error.to_string());
    if start == Start::Warm {
        solver.solve_steady_with(network, &conditions, &mut state).map_err(solve_failed)?;
    }
    Timing::measure(repeats, || {
        if start == Start::Cold {
            state = HydraulicState::cold(network);
        }
        solver.solve_steady_with(network, &conditions, &mut state).map(|stats| stats.iterations).map_err(solve_failed)
    })
}

/// Times `repeats` whole extended-period runs (`period::run_with`) of a model read once, with
/// one `Solver` built before them (its analysis once, as EPANET's `EN_openH`).
pub fn fluidmas_period_run_time(path: impl AsRef<Path>, repeats: usize) -> Result<Timing, ReferenceError> {
    let path = path.as_ref();
    let model = read_model(path)?;
    let options = RunOptions::default();
    let mut solver = Solver::with_options(&model.network, options.solver);
    Timing::measure(repeats, || {
        period::run_with(&mut solver, &model.network, &model.schedule, options)
            .map(|run| run.snapshots.iter().map(|snapshot| snapshot.iterations).sum())
            .map_err(|error| failed(path, "the extended-period run")(error.to_string()))
    })
}
