//! # epanet-reference
//!
//! EPANET 2.2+'s own toolkit as the reference for fluidmas's `.inp` networks — for tests and
//! benchmarks only, never a dependency of fluidmas itself (`publish = false`).
//!
//! - [`Reference`] loads `libepanet2` at run time (`EPANET_LIB`, else the copy the `owa-epanet`
//!   Python package ships: `pip install owa-epanet`) and [`Reference::run`]s an `.inp` file:
//!   a [`ReferenceRun`] with every head, flow, demand, status and setting at every hydraulic
//!   time, converted to m and m³/h. [`Reference::steady_solve_time`] and
//!   [`Reference::period_run_time`] time it for the side-by-side benchmark.
//! - [`compare`] checks a fluidmas [`Trajectory`] against EPANET's at every time: relative
//!   1e-3, floors 1e-3 m of head and 1e-3 of the largest flow ([`Tolerance::ISSUE_18`]).
//!   [`fluidmas_run`] gives fluidmas's side of the same file (its `.inp` reader and its
//!   extended-period runner); [`fluidmas_steady_solve_time`] and [`fluidmas_period_run_time`]
//!   time it as the EPANET helpers time EPANET.
//! - [`shipped_networks`] lists `data/networks/epanet/*.inp`; [`reference_or_skip`] is the
//!   tests' switch (skip with a notice, or fail when `FLUIDMAS_REQUIRE_EPANET=1`).
//!
//! ```no_run
//! let epanet = epanet_reference::Reference::load()?;
//! let run = epanet.run(epanet_reference::network("Net1.inp"))?;
//! assert_eq!(run.trajectory.times_s.len(), run.trajectory.heads_m.len());
//! # Ok::<(), epanet_reference::ReferenceError>(())
//! ```

pub mod compare;
pub mod error;
pub mod fluidmas;
pub mod networks;
pub mod reference;
pub mod timing;
pub mod toolkit;
pub mod units;

pub use compare::{Comparison, Difference, Quantity, ShapeMismatch, Tolerance, Trajectory, compare};
pub use error::ReferenceError;
pub use fluidmas::{
    fluidmas_period_run_time, fluidmas_run, fluidmas_snapshot, fluidmas_steady_solve_time, read_model, trajectory,
};
pub use networks::{REQUIRE_VARIABLE, network, network_dir, reference_or_skip, shipped_networks};
pub use reference::{LinkState, Reference, ReferenceRun, Warning};
pub use timing::{Start, Timing};
pub use toolkit::{LIBRARY_VARIABLE, LinkType, NodeType, library_path};
pub use units::FlowUnits;
