//! Conventional control (paper §2.3.4): no communication — each agent acts on its own demand and
//! observation, so the bus stays silent; every valve runs a local PI flow loop
//! on its own demand; the pumps run uncontrolled (n_max), at constant pressure
//! (Δp = Δp_const) or at proportional pressure (Δp = l_prop Q + Δp_const), with set points
//! designed from the model (see [`crate::design`]).

use agents::{Action, AgentKind, Agents};

use crate::design::PressureCurve;
use crate::{ControlInput, ControlOutput, Controller};

/// How the pumps run.
#[derive(Debug, Clone, PartialEq)]
pub enum PumpMode {
    /// Always at full speed.
    Uncontrolled { speed: Vec<f64> },
    /// On a designed pressure curve per pump (constant or proportional).
    Pressure { curves: Vec<PressureCurve> },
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
                        PumpMode::Pressure { curves } => {
                            Action::PressureCurve { constant: curves[pump].constant, slope: curves[pump].slope }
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
