//! The native core of the `fluidmas` Python package (`fluidmas._core`): the Rust engine behind
//! the package's Python API (`python/fluidmas`).
//!
//! - [`network`]: networks (TOML and EPANET `.inp`), steady states, the dynamic simulator;
//! - [`study`]: scenarios, a run with a controller and its summary and time series, the
//!   controller catalogue, generated buildings;
//! - [`env_core`]: the stepping core of the MADRL environment that `fluidmas.env` wraps as a
//!   PettingZoo `ParallelEnv` (learning's `MultiAgentEnv`);
//! - [`error`]: `fluidmas.FluidmasError`, and the guard that keeps a Rust panic from crossing
//!   into Python.
//!
//! Units as everywhere in fluidmas: Q m³/h, p bar (gauge), head m, P W, t s.

mod env_core;
mod error;
mod network;
mod study;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FluidmasError", m.py().get_type::<error::FluidmasError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<network::Network>()?;
    m.add_class::<network::Simulator>()?;
    m.add_function(wrap_pyfunction!(network::load_network, m)?)?;
    m.add_function(wrap_pyfunction!(network::booster_station, m)?)?;
    m.add_function(wrap_pyfunction!(study::controllers, m)?)?;
    m.add_function(wrap_pyfunction!(study::run_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(study::generate_building, m)?)?;
    m.add_class::<env_core::EnvCore>()?;
    m.add_function(wrap_pyfunction!(env_core::rust_rollout, m)?)?;
    Ok(())
}
