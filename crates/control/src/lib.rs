//! # control
//!
//! The system controllers of fluidmas behind one trait, [`Controller`]: each control period a
//! controller sees every agent's observation and every valve's demand and returns one
//! [`Action`](agents::Action) per agent, with the messages it sent. The runner, metrics and
//! plots never change when a controller is added.
//!
//! Now: the conventional strategies of paper §2.3.4 ([`conventional`]): valves under local PI
//! flow control, pumps uncontrolled, at constant pressure or at proportional pressure, designed
//! from the model at Q_design = S · Q_max. [`catalogue`] lists them and [`build`] makes one by
//! name, as `fluidmas controllers` and `fluidmas run` do.

pub mod conventional;
pub mod design;
mod registry;

use agents::{Action, Observation};

pub use registry::{ControlError, ControllerInfo, DesignContext, ParameterInfo, build, catalogue};

/// What a controller sees each control period.
#[derive(Debug, Clone, Copy)]
pub struct ControlInput<'a> {
    /// Time (s).
    pub time: f64,
    /// One per agent, in the order of [`agents::Agents::list`].
    pub observations: &'a [Observation],
    /// One per agent: the valve's flow demand (m³/h); 0 for pumps.
    pub demands: &'a [f64],
}

/// What a controller returns each control period.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutput {
    /// One per agent.
    pub actions: Vec<Action>,
    /// Messages sent between agents (or to and from a central unit) in this period.
    pub messages: u64,
    /// Their payload (bytes).
    pub bytes: u64,
}

/// A system controller: conventional, MPC, DMPC, MADRL, market … all behind this trait.
pub trait Controller {
    /// The name under which [`build`] makes it (`constant-pressure`, …).
    fn name(&self) -> &str;
    /// Its parameters after defaults and design, for the run summary.
    fn parameters(&self) -> Vec<(String, f64)>;
    /// Decide the actions of one control period.
    fn control(&mut self, input: &ControlInput) -> ControlOutput;
}
