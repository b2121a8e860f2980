//! Model-based design of the conventional pump set points (paper §2.3.4): the pressure each pump
//! must hold so that every valve it serves can pass its design flow Q_design = S · Q_max, found
//! with the steady-state solver — never typed in by hand.
//!
//! Each valve is served by the nearest pump upstream of it. Pumps are designed from the source
//! outwards: for a pump, with the pumps upstream at their designed speeds and those downstream
//! at full speed, every valve is throttled to its design flow (or opened fully if it cannot get
//! it), and the pump's speed is bisected to the lowest at which none of its valves falls short.
//! The pump's pressure rise there is its constant-pressure set point Δp_design; the same at a
//! vanishing flow gives Δp_0, and the proportional curve is the line through (0, Δp_0) and
//! (Q_pump,design, Δp_design), which lies above the (convex) system curve in between.

use agents::{AgentKind, Agents};
use hydraulics::{HydraulicState, LinkKind, Network, SolveError, Solver};

/// A pump pressure set point Δp = slope · Q + constant (bar; Q in m³/h).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureCurve {
    pub constant: f64,
    pub slope: f64,
}

/// What the design found for one pump.
#[derive(Debug, Clone, PartialEq)]
pub struct PumpDesign {
    pub pump: String,
    /// The pump's flow at the design point (m³/h).
    pub flow: f64,
    /// Its pressure rise there (bar) and at vanishing flow.
    pub head: f64,
    pub zero_flow_head: f64,
    /// Its speed there.
    pub speed: f64,
    /// False if even n_max leaves one of its valves short of its design flow.
    pub feasible: bool,
}

/// Flows below this fraction of the design flows stand for "vanishing flow".
const VANISHING: f64 = 1e-3;

/// Design the pump pressure curves for design flows `design_flows` (one per agent, m³/h, 0 for
/// pumps). `proportional` selects Δp = l_prop Q + Δp_0 instead of Δp = Δp_design.
pub fn design_pressure_curves(
    network: &Network,
    agents: &Agents,
    design_flows: &[f64],
    proportional: bool,
) -> Result<Vec<(PressureCurve, PumpDesign)>, SolveError> {
    let mut plant = DesignPlant::new(network, agents);
    let full = plant.design(design_flows)?;
    if !proportional {
        return Ok(full.into_iter().map(|d| (PressureCurve { constant: d.head, slope: 0.0 }, d)).collect());
    }
    let small: Vec<f64> = design_flows.iter().map(|q| q * VANISHING).collect();
    let zero = plant.design(&small)?;
    Ok(full
        .into_iter()
        .zip(zero)
        .map(|(mut d, z)| {
            d.zero_flow_head = z.head;
            let slope = if d.flow > 0.0 { ((d.head - z.head) / d.flow).max(0.0) } else { 0.0 };
            (PressureCurve { constant: z.head, slope }, d)
        })
        .collect())
}

/// The network with its solver, and which pump serves which valve.
struct DesignPlant<'a> {
    network: &'a Network,
    agents: &'a Agents,
    solver: Solver,
    state: HydraulicState,
    settings: Vec<f64>,
    /// Pump agents from the source outwards.
    pump_order: Vec<usize>,
    /// For each agent that is a valve: the agent index of its serving pump.
    served_by: Vec<Option<usize>>,
}

impl<'a> DesignPlant<'a> {
    fn new(network: &'a Network, agents: &'a Agents) -> Self {
        let (_, depth) = agents::topology::shortest_path_tree(network);
        let served_by = agents
            .serving_pumps(network)
            .into_iter()
            .zip(&agents.list)
            .map(|(p, a)| if a.kind == AgentKind::Valve { p } else { None })
            .collect();
        let mut pump_order: Vec<usize> = agents.pumps().collect();
        pump_order.sort_by_key(|&i| depth[network.links[agents.list[i].link].from]);
        DesignPlant {
            network,
            agents,
            solver: Solver::new(network),
            state: HydraulicState::cold(network),
            settings: network.initial_settings(),
            pump_order,
            served_by,
        }
    }

    fn design(&mut self, design_flows: &[f64]) -> Result<Vec<PumpDesign>, SolveError> {
        let agents = self.agents;
        for i in agents.pumps() {
            self.settings[agents.list[i].link] = self.speed_max(i);
        }
        let mut designs = Vec::new();
        for (position, &p) in self.pump_order.clone().iter().enumerate() {
            for &later in &self.pump_order[position + 1..] {
                self.settings[agents.list[later].link] = self.speed_max(later);
            }
            let link = agents.list[p].link;
            let (lo, hi) = (self.speed_min(p), self.speed_max(p));
            let short = |plant: &mut Self, n: f64| -> Result<bool, SolveError> {
                plant.settings[link] = n;
                Ok(plant
                    .throttle(design_flows)?
                    .iter()
                    .any(|&(valve, deficit)| plant.served_by[valve] == Some(p) && deficit > 1e-6))
            };
            let feasible = !short(self, hi)?;
            let speed = if !feasible {
                hi
            } else if !short(self, lo)? {
                lo
            } else {
                let (mut a, mut b) = (lo, hi);
                for _ in 0..40 {
                    let mid = 0.5 * (a + b);
                    if short(self, mid)? { a = mid } else { b = mid }
                }
                b
            };
            self.settings[link] = speed;
            self.throttle(design_flows)?;
            let l = &self.network.links[link];
            designs.push(PumpDesign {
                pump: agents.list[p].id.clone(),
                flow: self.state.flows[link],
                head: self.state.heads[l.to] - self.state.heads[l.from],
                zero_flow_head: 0.0,
                speed,
                feasible,
            });
        }
        // Report in agent order.
        designs.sort_by_key(|d| agents.index(&d.pump));
        Ok(designs)
    }

    /// Throttle every valve to its design flow (multiplicative opening updates on the solved
    /// network); returns each valve's relative shortfall (0 when it gets its flow).
    fn throttle(&mut self, design_flows: &[f64]) -> Result<Vec<(usize, f64)>, SolveError> {
        let agents = self.agents;
        for i in agents.valves() {
            self.settings[agents.list[i].link] = if design_flows[i] > 0.0 { 1.0 } else { 0.0 };
        }
        for _ in 0..200 {
            self.solver.solve_steady(self.network, &self.settings, &mut self.state)?;
            let mut settled = true;
            for i in agents.valves() {
                let (link, target) = (agents.list[i].link, design_flows[i]);
                let (v, q) = (self.settings[link], self.state.flows[link]);
                if target <= 0.0 || (v >= 1.0 && q < target) || (q - target).abs() <= 1e-9 * target.max(1.0) {
                    continue;
                }
                settled = false;
                self.settings[link] = if q > 1e-12 { (v * target / q).clamp(1e-6, 1.0) } else { 1.0 };
            }
            if settled {
                break;
            }
        }
        Ok(agents
            .valves()
            .map(|i| {
                let target = design_flows[i];
                let q = self.state.flows[agents.list[i].link];
                (i, if target > 0.0 { ((target - q) / target).max(0.0) } else { 0.0 })
            })
            .collect())
    }

    fn speed_max(&self, agent: usize) -> f64 {
        self.pump(agent).speed_max
    }

    fn speed_min(&self, agent: usize) -> f64 {
        self.pump(agent).speed_min.max(1e-3)
    }

    fn pump(&self, agent: usize) -> &hydraulics::Pump {
        match &self.network.links[self.agents.list[agent].link].kind {
            LinkKind::Pump(p) => p,
            _ => unreachable!("pump agents drive pumps"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::CostWeights;

    fn booster() -> Network {
        hydraulics::booster_station()
    }

    fn flows(agents: &Agents, q: f64) -> Vec<f64> {
        agents.list.iter().map(|a| if a.kind == AgentKind::Valve { q } else { 0.0 }).collect()
    }

    #[test]
    fn every_valve_gets_its_design_flow_at_the_designed_heads() {
        let net = booster();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let design = flows(&agents, 0.8);
        let curves = design_pressure_curves(&net, &agents, &design, false).unwrap();
        assert_eq!(curves.len(), 2);
        for (c, d) in &curves {
            assert!(d.feasible && d.speed > 0.4 && d.speed < 1.0, "{d:?}");
            assert!(c.constant > 0.1 && c.constant < 0.85 && c.slope == 0.0, "{c:?}");
        }
        // pump 1 carries all five design flows, pump 2 the upper two
        assert!((curves[0].1.flow - 4.0).abs() < 1e-6, "{:?}", curves[0].1);
        assert!((curves[1].1.flow - 1.6).abs() < 1e-6);
    }

    #[test]
    fn a_larger_safety_factor_asks_for_more_pressure_and_proportional_starts_lower() {
        let net = booster();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let at = |s: f64, prop: bool| design_pressure_curves(&net, &agents, &flows(&agents, 0.6 * s), prop).unwrap();
        let (c10, c15) = (at(1.0, false), at(1.5, false));
        for k in 0..2 {
            assert!(c15[k].0.constant > c10[k].0.constant);
        }
        let p = at(1.2, true);
        let c = at(1.2, false);
        for k in 0..2 {
            // the line meets the constant-pressure set point at the design flow
            let at_design = p[k].0.constant + p[k].0.slope * p[k].1.flow;
            assert!((at_design - c[k].0.constant).abs() < 1e-6);
            assert!(p[k].0.constant < c[k].0.constant && p[k].0.slope > 0.0);
        }
    }
}
