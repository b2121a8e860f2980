//! Conventional control (paper §2.3.4) as agent logics ([`crate::agent_logic`]): no
//! communication — each agent acts on its own sensors, so the bus stays silent. Every valve
//! runs a local PI flow loop on its own demand ([`ValveFlowLoop`]); the pumps run uncontrolled
//! at n_max ([`PumpSpeed`]), at constant pressure (Δp = Δp_const) or at proportional pressure
//! (Δp = l_prop Q + Δp_const) ([`PumpPressure`]), with set points designed from the model (see
//! [`crate::design`]). Pumps in parallel hold one header, so on a proportional curve they follow
//! their set's mean flow Q̄ = Σ max(Q, 0) / K (the header's flow meter,
//! [`Sensors::header_flow`]): each control period the set point l_prop Q̄ + Δp_const is sent as
//! a constant one, the same to every pump of the set (on its own flow, the pump that delivers
//! more would ask for more and the other idle).

use agents::{Action, AgentKind, Agents, Message};

use crate::agent_logic::{Agency, AgentLogic, Decision, Sensors};
use crate::design::PressureCurve;

/// How the pumps run.
#[derive(Debug, Clone, PartialEq)]
pub enum PumpMode {
    /// Always at full speed, one speed per pump.
    Uncontrolled { speed: Vec<f64> },
    /// On a designed pressure curve per pump (constant or proportional); `sets[p]` is pump p's
    /// set of pumps in parallel ([`crate::design::PumpDesign::set`]).
    Pressure { curves: Vec<PressureCurve>, sets: Vec<usize> },
}

/// A valve agent's logic: its own demand as the flow set point of its local PI loop.
#[derive(Debug, Clone)]
pub struct ValveFlowLoop {
    id: String,
    demand: f64,
}

impl AgentLogic for ValveFlowLoop {
    fn id(&self) -> &str {
        &self.id
    }

    fn observe(&mut self, sensors: &Sensors, _inbox: &[Message]) {
        self.demand = sensors.demand;
    }

    fn decide(&mut self) -> Decision {
        Decision { action: Action::Flow(self.demand), outgoing: Vec::new() }
    }
}

/// An uncontrolled pump agent's logic: a fixed speed (relative).
#[derive(Debug, Clone)]
pub struct PumpSpeed {
    id: String,
    speed: f64,
}

impl AgentLogic for PumpSpeed {
    fn id(&self) -> &str {
        &self.id
    }

    fn observe(&mut self, _sensors: &Sensors, _inbox: &[Message]) {}

    fn decide(&mut self) -> Decision {
        Decision { action: Action::Direct(self.speed), outgoing: Vec::new() }
    }
}

/// A pump agent's logic on a pressure curve Δp = slope · Q + constant (bar, Q in m³/h) for its
/// local PI pressure loop; a pump of a parallel set on a proportional curve sends the set point
/// at its header's mean flow, as a constant one.
#[derive(Debug, Clone)]
pub struct PumpPressure {
    id: String,
    curve: PressureCurve,
    header_flow: Option<f64>,
}

impl AgentLogic for PumpPressure {
    fn id(&self) -> &str {
        &self.id
    }

    fn observe(&mut self, sensors: &Sensors, _inbox: &[Message]) {
        self.header_flow = sensors.header_flow;
    }

    fn decide(&mut self) -> Decision {
        let PressureCurve { constant, slope } = self.curve;
        let action = match self.header_flow {
            Some(mean) if slope != 0.0 => Action::PressureCurve { constant: constant + slope * mean, slope: 0.0 },
            _ => Action::PressureCurve { constant, slope },
        };
        Decision { action, outgoing: Vec::new() }
    }
}

/// A conventional strategy named `name`: one logic per agent, in agent order.
pub fn conventional(name: &str, agents: &Agents, mode: PumpMode, parameters: Vec<(String, f64)>) -> Agency {
    let pumps: Vec<usize> = agents.pumps().collect();
    let mut logics: Vec<Box<dyn AgentLogic>> = Vec::with_capacity(agents.len());
    let mut headers = vec![Vec::new(); agents.len()];
    for (i, a) in agents.list.iter().enumerate() {
        let id = a.id.clone();
        let pump = pumps.iter().position(|&p| p == i);
        logics.push(match (a.kind, pump, &mode) {
            (AgentKind::Pump, Some(p), PumpMode::Uncontrolled { speed }) => Box::new(PumpSpeed { id, speed: speed[p] }),
            (AgentKind::Pump, Some(p), PumpMode::Pressure { curves, sets }) => {
                headers[i] = pumps.iter().zip(sets).filter(|(_, s)| **s == sets[p]).map(|(&q, _)| q).collect();
                Box::new(PumpPressure { id, curve: curves[p], header_flow: None })
            }
            _ => Box::new(ValveFlowLoop { id, demand: 0.0 }),
        });
    }
    Agency::compose(name, parameters, agents::Topology::AllToAll, logics, headers)
}
