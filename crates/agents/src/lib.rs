//! # agents
//!
//! The agents of a fluid system (paper §2.2): one per pump and one per valve, derived from the
//! network, never hard-coded. Each agent has its sensors ([`Observation`]), its actuator driven by
//! an [`Action`] — a direct speed or opening, or a set point for a local controller — and its
//! cost (paper Eq. 3 and 4). [`LocalLoops`] runs the agents' local controllers (PI flow control
//! k_valve / k_pump, PI pressure control of pumps) between the decisions of a system controller.
//! Everything agents tell each other goes through the message [`Bus`], counted, under a
//! [`Topology`] and the scenario's communication [`Disruption`]s.

pub mod agent;
pub mod bus;
pub mod cost;
pub mod local;
pub mod topology;

pub use agent::{Action, Agent, AgentKind, Agents, Observation};
pub use bus::{
    Bus, BusError, BusStats, CENTRAL, Disruption, DisruptionKind, Message, NoTransport, Topology, Transport,
};
pub use cost::{CostWeights, pump_cost, valve_cost};
pub use local::{LocalGains, LocalLoops, Pid};

/// The built-in booster station (`hydraulics::booster_station`, DESIGN.md) and its seven agents
/// with the default cost weights: the plant that the examples, tests and benchmarks start from.
pub fn booster_station() -> (hydraulics::Network, Agents) {
    let network = hydraulics::booster_station();
    let agents = Agents::from_network(&network, &CostWeights::default());
    (network, agents)
}
