//! Networks, steady states and the dynamic simulator from Python.
//!
//! Commands come from Python as `(id, value)` pairs — a pump's relative speed n, a control
//! valve's opening v, an EPANET valve's setting — and are checked by the same
//! `ID.QUANTITY=VALUE` parser as the CLI's `--set`, so that a bad one gets the CLI's message.

use std::path::PathBuf;

use hydraulics::{HydraulicState, Report, Solver};
use numpy::{PyArray1, ToPyArray};
use pyo3::prelude::*;

use crate::error::{fail, guarded};

/// A validated network (`fluidmas.load_network`).
#[pyclass(module = "fluidmas._core", frozen)]
pub struct Network {
    pub net: hydraulics::Network,
}

/// The network in `path`: fluidmas TOML or EPANET `.inp`, by the extension.
#[pyfunction]
pub fn load_network(path: PathBuf) -> PyResult<Network> {
    guarded(|| hydraulics::load_network(&path).map(|net| Network { net }).map_err(fail))
}

/// The paper's booster station, built in.
#[pyfunction]
pub fn booster_station() -> PyResult<Network> {
    guarded(|| Ok(Network { net: hydraulics::booster_station() }))
}

/// `ID.QUANTITY=VALUE` for command `value` of link `id`: its own quantity (speed, opening,
/// setting), or `setting` for a link that has none or is unknown — the parser then names what
/// is wrong.
fn command_spec(net: &hydraulics::Network, id: &str, value: f64) -> String {
    let quantity = net.link(id).and_then(|k| net.links[k].kind.settable()).map_or("setting", |q| q.name());
    format!("{id}.{quantity}={value}")
}

/// Every link's command: the network file's own, `commands` applied.
fn commands_of(net: &hydraulics::Network, commands: &[(String, f64)]) -> PyResult<Vec<f64>> {
    let mut settings = net.initial_settings();
    for (id, value) in commands {
        net.apply_setting(&mut settings, &command_spec(net, id, *value)).map_err(fail)?;
    }
    Ok(settings)
}

/// `report`'s heads (m) and pressures (bar) in node order, flows (m³/h) and pump powers (W, 0
/// for other links) in link order.
type StateArrays<'py> =
    (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

fn arrays<'py>(py: Python<'py>, net: &hydraulics::Network, report: &Report) -> StateArrays<'py> {
    let nodes = |f: fn(&hydraulics::report::NodeReport) -> f64| -> Vec<f64> {
        net.nodes.iter().map(|n| report.nodes.get(&n.id).map_or(f64::NAN, f)).collect()
    };
    let flows: Vec<f64> = net.links.iter().map(|l| report.links.get(&l.id).map_or(f64::NAN, |r| r.flow)).collect();
    let powers: Vec<f64> = net.links.iter().map(|l| report.pumps.get(&l.id).map_or(0.0, |p| p.power)).collect();
    (
        nodes(|r| r.head).to_pyarray(py),
        nodes(|r| r.pressure).to_pyarray(py),
        flows.to_pyarray(py),
        powers.to_pyarray(py),
    )
}

fn report_json(report: &Report) -> PyResult<String> {
    serde_json::to_string(report).map_err(fail)
}

#[pymethods]
impl Network {
    #[getter]
    fn name(&self) -> String {
        self.net.name.clone()
    }

    #[getter]
    fn node_ids(&self) -> Vec<String> {
        self.net.nodes.iter().map(|n| n.id.clone()).collect()
    }

    #[getter]
    fn link_ids(&self) -> Vec<String> {
        self.net.links.iter().map(|l| l.id.clone()).collect()
    }

    #[getter]
    fn pump_ids(&self) -> Vec<String> {
        self.net.pumps().map(|(k, _)| self.net.links[k].id.clone()).collect()
    }

    #[getter]
    fn valve_ids(&self) -> Vec<String> {
        self.net.valves().map(|(k, _)| self.net.links[k].id.clone()).collect()
    }

    /// The steady state under `commands` (`(id, value)` pairs; the file's own settings for the
    /// links not named): the report as JSON (`fluidmas solve --format json`) and its arrays.
    fn solve<'py>(&self, py: Python<'py>, commands: Vec<(String, f64)>) -> PyResult<(String, StateArrays<'py>)> {
        guarded(|| {
            let net = &self.net;
            let settings = net.steady_settings(&commands_of(net, &commands)?);
            let mut state = HydraulicState::cold(net);
            let stats = Solver::new(net).solve_steady(net, &settings, &mut state).map_err(fail)?;
            let report = Report::new(net, &settings, &state, stats);
            Ok((report_json(&report)?, arrays(py, net, &report)))
        })
    }

    /// The network as fluidmas TOML.
    fn to_toml(&self) -> String {
        hydraulics::write_network(&self.net, "")
    }
}

/// The dynamic simulator (`fluidmas.Simulator`): rigid water column, implicit steps, actuator
/// lags and rate limits.
#[pyclass(module = "fluidmas._core")]
pub struct Simulator {
    sim: hydraulics::Simulator,
}

#[pymethods]
impl Simulator {
    /// Start at the steady state of the network's own settings with `commands` applied; steps
    /// of `dt` (s).
    #[new]
    #[pyo3(signature = (network, dt = hydraulics::DEFAULT_DT, commands = Vec::new()))]
    fn new(network: &Network, dt: f64, commands: Vec<(String, f64)>) -> PyResult<Self> {
        guarded(|| {
            let settings = commands_of(&network.net, &commands)?;
            let sim = hydraulics::Simulator::with_settings(network.net.clone(), &settings, dt).map_err(fail)?;
            Ok(Simulator { sim })
        })
    }

    /// Command links: `(id, value)` pairs; the actuators move toward them from the next step.
    fn set_commands(&mut self, commands: Vec<(String, f64)>) -> PyResult<()> {
        guarded(|| {
            for (id, value) in &commands {
                self.sim.apply_setting(&command_spec(self.sim.network(), id, *value)).map_err(fail)?;
            }
            Ok(())
        })
    }

    /// Advance `steps` physics steps.
    #[pyo3(signature = (steps = 1))]
    fn step(&mut self, steps: u64) -> PyResult<()> {
        guarded(|| {
            for _ in 0..steps {
                let t = self.sim.time();
                self.sim.step().map_err(|e| fail(format!("at t = {t:.3} s: {e}")))?;
            }
            Ok(())
        })
    }

    /// Advance `duration` seconds (whole steps).
    fn advance(&mut self, duration: f64) -> PyResult<()> {
        guarded(|| {
            if !(duration.is_finite() && duration >= 0.0) {
                return Err(fail(format!("duration must be a time ≥ 0 (s), got {duration}")));
            }
            self.sim.advance(duration).map_err(fail)
        })
    }

    #[getter]
    fn time(&self) -> f64 {
        self.sim.time()
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.sim.dt()
    }

    /// The state now: the report as JSON and its arrays (as `Network.solve`), then the actual
    /// settings and the commands in link order.
    #[allow(clippy::type_complexity)]
    fn state<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(String, StateArrays<'py>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        guarded(|| {
            let report = self.sim.report();
            Ok((
                report_json(&report)?,
                arrays(py, self.sim.network(), &report),
                self.sim.actual_settings().to_pyarray(py),
                self.sim.commands().to_pyarray(py),
            ))
        })
    }
}
