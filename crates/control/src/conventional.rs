//! Conventional control (paper §2.3.4): no communication — each agent acts on its own demand and
//! observation, so the bus stays silent; every valve runs a local PI flow loop
//! on its own demand; the pumps run uncontrolled (n_max), at constant pressure
//! (Δp = Δp_const) or at proportional pressure (Δp = l_prop Q + Δp_const), with set points
//! designed from the model (see [`crate::design`]). Pumps in parallel hold one header, so on a
//! proportional curve they follow their set's mean flow Q̄ = Σ Q / K: each control period the set
//! point l_prop Q̄ + Δp_const is sent as a constant one, the same to every pump of the set (on
//! its own flow, the pump that delivers more asks for more and the other idles).

use agents::{Action, AgentKind, Agents};

use crate::design::PressureCurve;
use crate::{ControlInput, ControlOutput, Controller};

/// How the pumps run.
#[derive(Debug, Clone, PartialEq)]
pub enum PumpMode {
    /// Always at full speed.
    Uncontrolled { speed: Vec<f64> },
    /// On a designed pressure curve per pump (constant or proportional); `sets[p]` is pump p's
    /// set of pumps in parallel ([`crate::design::PumpDesign::set`]).
    Pressure { curves: Vec<PressureCurve>, sets: Vec<usize> },
}

/// A conventional strategy.
#[derive(Debug, Clone)]
pub struct Conventional {
    name: &'static str,
    mode: PumpMode,
    kinds: Vec<AgentKind>,
    parameters: Vec<(String, f64)>,
}

impl Conventional {
    pub fn new(name: &'static str, agents: &Agents, mode: PumpMode, parameters: Vec<(String, f64)>) -> Self {
        Conventional { name, mode, kinds: agents.list.iter().map(|a| a.kind).collect(), parameters }
    }
}

impl Controller for Conventional {
    fn name(&self) -> &str {
        self.name
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.parameters.clone()
    }

    fn control(&mut self, input: &ControlInput, _bus: &mut dyn agents::Transport) -> ControlOutput {
        // Each pump's set: its size and mean flow (m³/h), pumps in agent order.
        let pump_flows: Vec<f64> = self
            .kinds
            .iter()
            .zip(input.observations)
            .filter(|(k, _)| **k == AgentKind::Pump)
            .map(|(_, o)| o.flow.max(0.0))
            .collect();
        let set_flow = |sets: &[usize], p: usize| {
            let members = || sets.iter().zip(&pump_flows).filter(|(s, _)| **s == sets[p]);
            (members().count(), members().map(|(_, q)| q).sum::<f64>() / members().count() as f64)
        };
        let mut pump = 0;
        let actions = self
            .kinds
            .iter()
            .zip(input.demands)
            .map(|(kind, &demand)| match kind {
                AgentKind::Valve => Action::Flow(demand),
                AgentKind::Pump => {
                    let a = match &self.mode {
                        PumpMode::Uncontrolled { speed } => Action::Direct(speed[pump]),
                        PumpMode::Pressure { curves, sets } => {
                            let PressureCurve { constant, slope } = curves[pump];
                            match set_flow(sets, pump) {
                                (size, mean) if size > 1 && slope != 0.0 => {
                                    Action::PressureCurve { constant: constant + slope * mean, slope: 0.0 }
                                }
                                _ => Action::PressureCurve { constant, slope },
                            }
                        }
                    };
                    pump += 1;
                    a
                }
            })
            .collect();
        ControlOutput { actions }
    }
}
