//! # hydraulics
//!
//! The hydraulic network engine of fluidmas: the network model (nodes and links with the
//! paper's pump, valve and pipe laws), the TOML network file format, and one solver — the Global
//! Gradient Algorithm of Todini & Pilati, as in EPANET — for both the steady state and implicit
//! time steps of the rigid-water-column dynamics, with rate-limited first-order actuators.
//!
//! Pipeline, top to bottom: [`load_network`] → [`Network`] (validated data) → [`Solver`]
//! (steady state) or [`Simulator`] (dynamics) → [`Report`] (derived quantities by id).
//!
//! Units everywhere: Q in m³/h, p in bar (gauge), z in m, P in W, t in s (see [`units`]).
//!
//! ```
//! let net = hydraulics::load_network(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml"))?;
//! let mut solver = hydraulics::Solver::new(&net);
//! let mut state = hydraulics::HydraulicState::cold(&net);
//! let settings = net.initial_settings();
//! let stats = solver.solve_steady(&net, &settings, &mut state)?;
//! let report = hydraulics::Report::new(&net, &settings, &state, stats);
//! assert!((report.valves["valve1"].flow - 1.585).abs() < 0.01);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod coefficients;
pub mod components;
pub mod curve;
pub mod demand;
pub mod dynamics;
pub mod error;
pub mod file;
pub mod friction;
pub mod generate;
pub mod inp;
pub mod network;
pub mod period;
pub mod pump_curve;
pub mod report;
pub mod solver;
pub mod sparse;
pub mod tank;
pub mod units;
pub mod valves;

pub use components::{Actuator, LinkLaw, Pipe, Pump, Valve, ValveCharacteristic};
pub use curve::Curve;
pub use demand::DemandModel;
pub use dynamics::{DEFAULT_DT, SimulationError, Simulator};
pub use error::{ModelError, NetworkFileError, SolveError};
pub use file::{BOOSTER_STATION_TOML, booster_station, load_network, parse_network, write_network};
pub use friction::{Conduit, Roughness};
pub use network::{HydraulicOptions, Link, LinkDef, LinkKind, Network, Node, NodeKind, Quantity};
pub use pump_curve::{Efficiency, PowerFunction, PumpHead};
pub use report::Report;
pub use solver::{HydraulicState, LinkStatus, SolveStats, Solver, SolverOptions, mass_imbalance};
pub use tank::Tank;
pub use valves::{ControlStatus, EpanetValve, EpanetValveKind, ValveFunction};
