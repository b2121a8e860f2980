//! The agents' observation vectors (paper §2.3.2), assembled from what crosses the bus.
//!
//! An agent's outputs y are its sensor readings, scaled to order one: flow / 2 m³/h,
//! pressure difference / 1 bar, power / P_max (0 for valves), actual setting. Demands are
//! scaled by 1 m³/h. The two sets:
//! - **centralised**: o_i = {y_z ∀ agents z, Q_user,z ∀ valves z} — 4·A + V numbers;
//! - **partially observable**: o_i = {y_i, Q_user,z ∀ valves z} — 4 + V numbers.
//!
//! An agent uses its own outputs and demand directly; everything it knows of another agent is
//! what that agent last sent it over the bus (topic `obs`), so it is counted, and under a
//! partition an agent keeps the last values it heard.

use agents::bus::{decode_values, encode_values};
use agents::{AgentKind, Agents, Observation, Transport};

/// Flow scale of the observations (m³/h).
pub const FLOW_SCALE: f64 = 2.0;
/// Pressure scale of the observations (bar).
pub const PRESSURE_SCALE: f64 = 1.0;
/// Numbers per agent output y.
pub const OUTPUTS: usize = 4;
/// The bus topic of observation messages.
pub const TOPIC: &str = "obs";

/// Which observation set the agents have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObservationSet {
    /// Every agent sees every agent's outputs and every valve's demand.
    Central,
    /// Every agent sees its own outputs and every valve's demand.
    Partial,
}

impl ObservationSet {
    pub fn name(self) -> &'static str {
        match self {
            ObservationSet::Central => "central",
            ObservationSet::Partial => "partial",
        }
    }

    /// The set called `name` (`central` or `partial`).
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "central" => Some(ObservationSet::Central),
            "partial" => Some(ObservationSet::Partial),
            _ => None,
        }
    }
}

/// Builds every agent's observation vector each control period, over the bus.
#[derive(Debug, Clone)]
pub struct Exchange {
    set: ObservationSet,
    ids: Vec<String>,
    pumps: Vec<bool>,
    power_max: Vec<f64>,
    /// Slot of each valve agent's demand in the demand part (`None` for pumps).
    demand_slot: Vec<Option<usize>>,
    valves: usize,
    dim: usize,
    /// `obs[i * dim ..][.. dim]`: agent i's observation vector.
    obs: Vec<f32>,
    payload: Vec<f64>,
}

impl Exchange {
    pub fn new(agents: &Agents, set: ObservationSet) -> Self {
        let n = agents.len();
        let mut slot = 0;
        let demand_slot = agents
            .list
            .iter()
            .map(|a| {
                (a.kind == AgentKind::Valve).then(|| {
                    slot += 1;
                    slot - 1
                })
            })
            .collect();
        let valves = slot;
        let dim = match set {
            ObservationSet::Central => OUTPUTS * n + valves,
            ObservationSet::Partial => OUTPUTS + valves,
        };
        Exchange {
            set,
            ids: agents.list.iter().map(|a| a.id.clone()).collect(),
            pumps: agents.list.iter().map(|a| a.kind == AgentKind::Pump).collect(),
            power_max: agents.list.iter().map(|a| a.power_max).collect(),
            demand_slot,
            valves,
            dim,
            obs: vec![0.0; n * dim],
            payload: Vec::with_capacity(OUTPUTS + 1),
        }
    }

    pub fn set(&self) -> ObservationSet {
        self.set
    }

    /// Length of one agent's observation vector.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// All observation vectors, agent after agent (`agents × dim`).
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Forget everything heard (a new episode).
    pub fn clear(&mut self) {
        self.obs.fill(0.0);
    }

    /// Agent `i`'s scaled outputs y_i.
    fn outputs(&self, i: usize, o: &Observation) -> [f64; OUTPUTS] {
        let power = if self.pumps[i] && self.power_max[i] > 0.0 { o.power / self.power_max[i] } else { 0.0 };
        [o.flow / FLOW_SCALE, o.pressure_difference / PRESSURE_SCALE, power, o.setting]
    }

    /// Where agent `of`'s outputs sit in an observation vector (`None`: not observed).
    fn output_offset(&self, of: usize, own: bool) -> Option<usize> {
        match self.set {
            ObservationSet::Central => Some(OUTPUTS * of),
            ObservationSet::Partial => own.then_some(0),
        }
    }

    /// Where the demand part starts.
    fn demand_offset(&self) -> usize {
        self.dim - self.valves
    }

    /// One control period: every agent sends what the others observe of it, then each reads
    /// its own sensors and its inbox. `observations` and `demands` (m³/h, 0 for pumps) have
    /// one entry per agent. A message the topology refuses is simply not heard (the bus counts
    /// it as refused).
    pub fn exchange(&mut self, observations: &[Observation], demands: &[f64], bus: &mut dyn Transport) {
        let n = self.ids.len();
        for j in 0..n {
            self.payload.clear();
            if self.set == ObservationSet::Central {
                self.payload.extend(self.outputs(j, &observations[j]));
            }
            if self.demand_slot[j].is_some() {
                self.payload.push(demands[j]);
            }
            if self.payload.is_empty() {
                continue;
            }
            for i in (0..n).filter(|&i| i != j) {
                let _refused = bus.send(&self.ids[j], &self.ids[i], TOPIC, encode_values(&self.payload));
            }
        }
        let d0 = self.demand_offset();
        for i in 0..n {
            let y = self.outputs(i, &observations[i]);
            self.write(i, i, true, &y, self.demand_slot[i].map(|_| demands[i]), d0);
            for m in bus.receive(&self.ids[i]) {
                let (Some(j), Some(values)) = (self.ids.iter().position(|id| *id == m.from), decode_values(&m.payload))
                else {
                    continue;
                };
                let (y, demand) = match self.set {
                    ObservationSet::Central if values.len() >= OUTPUTS => {
                        (Some(&values[..OUTPUTS]), values.get(OUTPUTS).copied())
                    }
                    ObservationSet::Central => continue,
                    ObservationSet::Partial => (None, values.first().copied()),
                };
                let demand = demand.filter(|_| self.demand_slot[j].is_some());
                self.write(i, j, false, y.unwrap_or(&[]), demand, d0);
            }
        }
    }

    /// Write what agent `i` knows of agent `j` into `i`'s vector.
    fn write(&mut self, i: usize, j: usize, own: bool, y: &[f64], demand: Option<f64>, d0: usize) {
        let base = i * self.dim;
        if let (Some(off), false) = (self.output_offset(j, own), y.is_empty()) {
            for (k, v) in y.iter().enumerate() {
                self.obs[base + off + k] = *v as f32;
            }
        }
        if let (Some(slot), Some(d)) = (self.demand_slot[j], demand) {
            self.obs[base + d0 + slot] = d as f32;
        }
    }
}
