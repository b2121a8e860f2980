//! # control
//!
//! The system controllers of fluidmas behind one trait, [`Controller`]: each control period a
//! controller sees every agent's observation and every valve's demand and returns one
//! [`Action`](agents::Action) per agent; whatever crosses agents goes through the message bus.
//! The runner, metrics and plots never change when a controller is added. [`CentralUnit`] puts
//! any controller behind a central unit that talks to the agents only through the bus.
//!
//! - the conventional strategies of paper §2.3.4 ([`conventional`]): valves under local PI flow
//!   control, pumps uncontrolled, at constant pressure or at proportional pressure, designed from
//!   the model at Q_design = S · Q_max;
//! - central MPC ([`mpc`]) and cooperative distributed MPC ([`dmpc`]) of §2.3.1 on the learned
//!   surrogate, with their plan objective ([`prediction`]) and NLP solvers ([`nlp`]);
//! - the market mechanism of §2.3.3 ([`market`]);
//! - the trained MAAC agents of §2.3.2, centralised and partially observable ([`madrl`]);
//! - the optimal benchmark on the exact model ([`optimal`]).
//!
//! The distributed ones are made of per-agent logic ([`agent_logic`]): one [`AgentLogic`] per
//! agent that owns only its agent's state, composed by an [`Agency`] over the bus, or run one per
//! process (crate `net`) — the conventional strategies, DMPC, MADRL, the market, and the central
//! controllers as the logic of one central agent.
//!
//! [`catalogue`] lists them and [`build`] makes one by name, as `fluidmas controllers` and
//! `fluidmas run` do; [`applicability`] says whether one applies to a plant, and why not.

pub mod agent_logic;
pub mod applicability;
pub mod central;
pub mod conventional;
pub mod design;
pub mod detection;
pub mod dmpc;
pub mod madrl;
pub mod market;
pub mod mpc;
pub mod nlp;
pub mod optimal;
pub mod prediction;
mod registry;
pub mod release;

use agents::{Action, Observation, Topology, Transport};

pub use agent_logic::{Agency, AgentLogic, Decision, Outgoing, Roster, Sensors};
pub use applicability::applicability;
pub use central::CentralUnit;
pub use registry::{
    ControlError, ControllerInfo, DEFAULT_CONTROL_PERIOD, DesignContext, ParameterInfo, SurrogateSource,
    TextParameterInfo, build, build_with, catalogue, check_controller_parameters,
};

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
    /// One per agent; [`Action::Hold`] where an agent got no new decision.
    pub actions: Vec<Action>,
}

/// A system controller: conventional, MPC, DMPC, MADRL, market … all behind this trait.
///
/// A controller stands for all the agents' decision logic (and a central unit's, if it has
/// one). Whatever one agent learns of another — an observation, a proposal, an offer, a command
/// — must cross the `bus`, where it is counted and where disruptions act; only an agent's own
/// observation and demand may be used without it.
pub trait Controller: Send {
    /// The name under which [`build`] makes it (`constant-pressure`, …).
    fn name(&self) -> &str;
    /// Its parameters after defaults and design, for the run summary.
    fn parameters(&self) -> Vec<(String, f64)>;
    /// Who talks to whom; the bus refuses anything else.
    fn topology(&self) -> Topology {
        Topology::AllToAll
    }
    /// Decide the actions of one control period.
    fn control(&mut self, input: &ControlInput, bus: &mut dyn Transport) -> ControlOutput;
    /// The agents out of reach of the central unit in front of it (`lost[i]`, agent order;
    /// [`CentralUnit`]): their messages stopped arriving, so it is not to decide them — they
    /// hold their last command — until they are heard again. MPC plans them held, their costs
    /// left out ([`prediction::PlanObjective::lost`]). By default ignored: the controller
    /// decides them on the last values the unit heard.
    fn set_lost(&mut self, _lost: &[bool]) {}
    /// What it leaves beside the run's results: files (e.g. a negotiation log) and panels for
    /// the run's figure.
    fn report(&self) -> ControllerReport {
        ControllerReport::default()
    }
    /// The controller as one logic per agent ([`agent_logic`]), for the plant and agent
    /// processes; `None` for a controller that is not made of agent logics.
    fn into_agency(self: Box<Self>) -> Option<Agency> {
        None
    }
}

/// Files and figure panels a controller adds to the outputs of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ControllerReport {
    /// (file name, contents)
    pub files: Vec<(String, String)>,
    pub panels: Vec<ReportPanel>,
}

/// One panel of the run figure: lines of (time s, value) points.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportPanel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<(String, Vec<(f64, f64)>)>,
}

/// What the controllers' tests share: the booster station at a steady state, a one-zone
/// building with a parallel pair of pumps and a tiny surrogate of it, and a check that no
/// command is NaN.
#[cfg(test)]
pub(crate) mod testing {
    use agents::{Action, Agents, Observation};
    use hydraulics::Network;

    /// Whether every number in `actions` is finite.
    pub fn finite(actions: &[Action]) -> bool {
        actions.iter().all(|a| match *a {
            Action::Hold => true,
            Action::Direct(x) | Action::Flow(x) => x.is_finite(),
            Action::PressureCurve { constant, slope } => constant.is_finite() && slope.is_finite(),
        })
    }

    /// The booster station, its agents observed at the steady state of pumps at 0.8 and valves
    /// half open, and a demand of 0.4 m³/h at every valve.
    pub fn booster_at_rest() -> (Network, Agents, Vec<Observation>, Vec<f64>) {
        let (net, agents) = agents::booster_station();
        let commands: Vec<f64> =
            agents.list.iter().map(|a| if a.kind == agents::AgentKind::Pump { 0.8 } else { 0.5 }).collect();
        let observations = agents.observe_steady(&net, &commands).expect("the booster station at rest");
        let demands = agents.list.iter().map(|a| if a.kind == agents::AgentKind::Valve { 0.4 } else { 0.0 }).collect();
        (net, agents, observations, demands)
    }

    /// A generated building of one zone with two pumps in parallel and two valves (agents: the
    /// two pumps, then the valves) and a tiny surrogate of it (300 samples, one hidden layer of
    /// 8, 3 epochs, seeded): enough for tests of how a controller treats a parallel set.
    pub fn parallel_pair() -> (Network, Agents, learning::Surrogate) {
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(1, 2, 2)).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let sampling = learning::Sampling { samples: 300, seed: 3, ..learning::Sampling::default() };
        let options = learning::TrainOptions { hidden: vec![8], epochs: 3, seed: 3, ..Default::default() };
        let surrogate = learning::Surrogate::fit(&net, &agents, &sampling, &options, &mut |_, _| {}).unwrap();
        (net, agents, surrogate)
    }
}
