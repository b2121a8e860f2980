//! Agents, their observations and their actions.

use hydraulics::{DEFAULT_DT, LinkKind, Network, SimulationError, Simulator};

use crate::cost::{CostWeights, pump_cost, valve_cost};

/// What an agent drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentKind {
    Pump,
    Valve,
}

impl AgentKind {
    pub fn name(self) -> &'static str {
        match self {
            AgentKind::Pump => "pump",
            AgentKind::Valve => "valve",
        }
    }
}

/// One agent: the component it drives and the weight λ of its cost.
#[derive(Debug, Clone, PartialEq)]
pub struct Agent {
    /// The id of its link in the network (e.g. `pump1`, `valve3`).
    pub id: String,
    /// Index of its link in the network.
    pub link: usize,
    pub kind: AgentKind,
    /// Cost weight λ (dimensionless for pumps, (1/(m³/h))² for valves).
    pub weight: f64,
    /// Standby power P_min and rated power P_max (W) of a pump; 0 for valves.
    pub power_min: f64,
    pub power_max: f64,
}

/// What an agent's sensors read (one control step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation {
    /// Flow through the component (m³/h).
    pub flow: f64,
    /// Pressure difference (bar): the rise across a pump, the drop across a valve.
    pub pressure_difference: f64,
    /// Electrical power (W); 0 for a valve.
    pub power: f64,
    /// Actual speed or opening (relative).
    pub setting: f64,
}

/// What a controller asks of an agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Keep what it did last.
    Hold,
    /// Set the speed (pump) or opening (valve) directly.
    Direct(f64),
    /// A flow set point (m³/h) for the local PI controller: k_valve or k_pump.
    Flow(f64),
    /// A pump pressure set point Δp = slope · Q + constant (bar, Q in m³/h) for the local PI
    /// pressure controller: constant pressure with slope 0, proportional pressure otherwise.
    PressureCurve { constant: f64, slope: f64 },
}

/// All agents of a network, pumps first then valves, each in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct Agents {
    pub list: Vec<Agent>,
}

impl Agents {
    /// One agent per pump and per valve of `network`, weighted by `weights`.
    pub fn from_network(network: &Network, weights: &CostWeights) -> Self {
        let mut list = Vec::new();
        for (link, pump) in network.pumps() {
            list.push(Agent {
                id: network.links[link].id.clone(),
                link,
                kind: AgentKind::Pump,
                weight: weights.pump,
                power_min: pump.power_min,
                power_max: pump.power_max,
            });
        }
        for (link, _) in network.valves() {
            list.push(Agent {
                id: network.links[link].id.clone(),
                link,
                kind: AgentKind::Valve,
                weight: weights.valve,
                power_min: 0.0,
                power_max: 0.0,
            });
        }
        Agents { list }
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Index of the agent with this id.
    pub fn index(&self, id: &str) -> Option<usize> {
        self.list.iter().position(|a| a.id == id)
    }

    /// Indices of the valve agents.
    pub fn valves(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.list.len()).filter(|&i| self.list[i].kind == AgentKind::Valve)
    }

    /// Indices of the pump agents.
    pub fn pumps(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.list.len()).filter(|&i| self.list[i].kind == AgentKind::Pump)
    }

    /// The sensors of every agent (one per agent) on the plant `network` settled at rest with
    /// each agent's link at its command in `commands` (one per agent; the other links at their
    /// initial settings): a steady-state plant for tests and benchmarks of controllers.
    pub fn observe_steady(&self, network: &Network, commands: &[f64]) -> Result<Vec<Observation>, SimulationError> {
        let mut settings = network.initial_settings();
        for (a, &u) in self.list.iter().zip(commands) {
            settings[a.link] = u;
        }
        let sim = Simulator::with_settings(network.clone(), &settings, DEFAULT_DT)?;
        let mut out = Vec::new();
        self.observe(&sim, &mut out);
        Ok(out)
    }

    /// Read every agent's sensors into `out` (one per agent).
    pub fn observe(&self, sim: &Simulator, out: &mut Vec<Observation>) {
        let (net, state, actual) = (sim.network(), sim.state(), sim.actual_settings());
        out.clear();
        out.extend(self.list.iter().map(|a| {
            let link = &net.links[a.link];
            let flow = state.flows[a.link];
            let drop = state.heads[link.from] - state.heads[link.to];
            match &link.kind {
                LinkKind::Pump(p) => Observation {
                    flow,
                    pressure_difference: -drop,
                    power: p.pump_power(flow, actual[a.link]),
                    setting: actual[a.link],
                },
                _ => Observation { flow, pressure_difference: drop, power: 0.0, setting: actual[a.link] },
            }
        }));
    }

    /// Each agent's cost (paper Eq. 3, 4) for its observation and, for valves, its demand
    /// (m³/h; `demands` has one entry per agent, ignored for pumps).
    pub fn costs(&self, observations: &[Observation], demands: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.extend(self.list.iter().zip(observations).zip(demands).map(|((a, o), &d)| match a.kind {
            AgentKind::Pump => pump_cost(a.weight, o.power, a.power_min, a.power_max),
            AgentKind::Valve => valve_cost(a.weight, d, o.flow),
        }));
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_steady_plant_under_commands_is_observed_and_a_bad_command_is_an_error() {
        let (net, agents) = crate::booster_station();
        let obs = agents.observe_steady(&net, &[0.8, 0.8, 0.5, 0.5, 0.5, 0.5, 0.5]).unwrap();
        assert_eq!(obs.len(), 7);
        // Every valve open and both pumps running: flow through all, and what pump 1 lifts
        // leaves through the five valves.
        assert!(obs.iter().all(|o| o.flow > 0.0), "{obs:?}");
        let out: f64 = obs[2..].iter().map(|o| o.flow).sum();
        assert!((obs[0].flow - out).abs() < 1e-6 * out, "pump 1 {} vs valves {out}", obs[0].flow);
        assert!(agents.observe_steady(&net, &[f64::NAN; 7]).is_err());
    }
}
