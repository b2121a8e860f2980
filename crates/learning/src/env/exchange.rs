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
/// Where the numbers of an observation vector sit, the same for every agent.
#[derive(Debug, Clone)]
struct Layout {
    set: ObservationSet,
    /// Slot of each valve agent's demand in the demand part (`None` for pumps).
    demand_slot: Vec<Option<usize>>,
    valves: usize,
    dim: usize,
}

impl Layout {
    fn new(agents: &Agents, set: ObservationSet) -> Self {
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
            ObservationSet::Central => OUTPUTS * agents.len() + valves,
            ObservationSet::Partial => OUTPUTS + valves,
        };
        Layout { set, demand_slot, valves, dim }
    }

    /// Where agent `of`'s outputs sit in an observation vector (`None`: not observed).
    fn output_offset(&self, of: usize, own: bool) -> Option<usize> {
        match self.set {
            ObservationSet::Central => Some(OUTPUTS * of),
            ObservationSet::Partial => own.then_some(0),
        }
    }

    /// What agent `j` tells the others of itself, into `payload`: its outputs `y` (centralised
    /// set) and its demand (a valve); empty where it tells nothing.
    fn fill_payload(&self, j: usize, y: [f64; OUTPUTS], demand: f64, payload: &mut Vec<f64>) {
        payload.clear();
        if self.set == ObservationSet::Central {
            payload.extend(y);
        }
        if self.demand_slot[j].is_some() {
            payload.push(demand);
        }
    }

    /// Write what an agent knows of agent `j` into its vector `row`.
    fn write(&self, row: &mut [f32], j: usize, own: bool, y: &[f64], demand: Option<f64>) {
        if let (Some(off), false) = (self.output_offset(j, own), y.is_empty()) {
            for (k, v) in y.iter().enumerate() {
                row[off + k] = *v as f32;
            }
        }
        if let (Some(slot), Some(d)) = (self.demand_slot[j], demand) {
            row[self.dim - self.valves + slot] = d as f32;
        }
    }

    /// Write the messages of `inbox` into the vector `row`: what each sender `ids[j]` told of
    /// itself; any other message is not heard.
    fn hear(&self, ids: &[String], row: &mut [f32], inbox: &[agents::Message]) {
        for m in inbox {
            let (Some(j), Some(values)) = (ids.iter().position(|id| *id == m.from), decode_values(&m.payload)) else {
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
            self.write(row, j, false, y.unwrap_or(&[]), demand);
        }
    }
}

/// Agent `i`'s scaled outputs y_i: flow, pressure difference, power (a pump's, over `power_max`;
/// 0 for a valve), setting.
fn outputs(pump: bool, power_max: f64, o: &Observation) -> [f64; OUTPUTS] {
    let power = if pump && power_max > 0.0 { o.power / power_max } else { 0.0 };
    [o.flow / FLOW_SCALE, o.pressure_difference / PRESSURE_SCALE, power, o.setting]
}

/// Every agent's observation vector, and the exchange that fills them.
#[derive(Debug, Clone)]
pub struct Exchange {
    layout: Layout,
    ids: Vec<String>,
    pumps: Vec<bool>,
    power_max: Vec<f64>,
    /// `obs[i * dim ..][.. dim]`: agent i's observation vector.
    obs: Vec<f32>,
    payload: Vec<f64>,
}

impl Exchange {
    pub fn new(agents: &Agents, set: ObservationSet) -> Self {
        let layout = Layout::new(agents, set);
        Exchange {
            obs: vec![0.0; agents.len() * layout.dim],
            layout,
            ids: agents.list.iter().map(|a| a.id.clone()).collect(),
            pumps: agents.list.iter().map(|a| a.kind == AgentKind::Pump).collect(),
            power_max: agents.list.iter().map(|a| a.power_max).collect(),
            payload: Vec::with_capacity(OUTPUTS + 1),
        }
    }

    pub fn set(&self) -> ObservationSet {
        self.layout.set
    }

    /// Length of one agent's observation vector.
    pub fn dim(&self) -> usize {
        self.layout.dim
    }

    /// All observation vectors, agent after agent (`agents × dim`).
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Forget everything heard (a new episode).
    pub fn clear(&mut self) {
        self.obs.fill(0.0);
    }

    /// One control period: every agent sends what the others observe of it, then each reads
    /// its own sensors and its inbox. `observations` and `demands` (m³/h, 0 for pumps) have
    /// one entry per agent. A message the topology refuses is simply not heard (the bus counts
    /// it as refused).
    pub fn exchange(&mut self, observations: &[Observation], demands: &[f64], bus: &mut dyn Transport) {
        let n = self.ids.len();
        for j in 0..n {
            let y = outputs(self.pumps[j], self.power_max[j], &observations[j]);
            self.layout.fill_payload(j, y, demands[j], &mut self.payload);
            if self.payload.is_empty() {
                continue;
            }
            for i in (0..n).filter(|&i| i != j) {
                let _refused = bus.send(&self.ids[j], &self.ids[i], TOPIC, encode_values(&self.payload));
            }
        }
        let dim = self.layout.dim;
        for i in 0..n {
            let y = outputs(self.pumps[i], self.power_max[i], &observations[i]);
            let row = &mut self.obs[i * dim..][..dim];
            self.layout.write(row, i, true, &y, self.layout.demand_slot[i].map(|_| demands[i]));
            let inbox = bus.receive(&self.ids[i]);
            self.layout.hear(&self.ids, row, &inbox);
        }
    }
}

/// One agent's own observation vector, filled as [`Exchange`] fills it: from its own sensors and
/// what the others sent it — the MADRL agent logic's view (`control::madrl`).
#[derive(Debug, Clone)]
pub struct AgentView {
    layout: Layout,
    ids: Vec<String>,
    /// Its index in the agent order.
    me: usize,
    pump: bool,
    power_max: f64,
    obs: Vec<f32>,
}

impl AgentView {
    /// Agent `me`'s view (index in the order of [`Agents::list`]).
    pub fn new(agents: &Agents, set: ObservationSet, me: usize) -> Self {
        let layout = Layout::new(agents, set);
        let a = &agents.list[me];
        AgentView {
            obs: vec![0.0; layout.dim],
            layout,
            ids: agents.list.iter().map(|a| a.id.clone()).collect(),
            me,
            pump: a.kind == AgentKind::Pump,
            power_max: a.power_max,
        }
    }

    /// Its observation vector.
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// What it tells every other agent (topic [`TOPIC`]) this period, from its own sensors;
    /// `None` where it tells nothing (a pump in the partially observable set).
    pub fn message(&self, o: &Observation, demand: f64) -> Option<Vec<u8>> {
        let mut payload = Vec::with_capacity(OUTPUTS + 1);
        self.layout.fill_payload(self.me, outputs(self.pump, self.power_max, o), demand, &mut payload);
        (!payload.is_empty()).then(|| encode_values(&payload))
    }

    /// Read its own sensors: its outputs and (a valve) its demand (m³/h).
    pub fn sense(&mut self, o: &Observation, demand: f64) {
        let y = outputs(self.pump, self.power_max, o);
        let demand = self.layout.demand_slot[self.me].map(|_| demand);
        self.layout.write(&mut self.obs, self.me, true, &y, demand);
    }

    /// Read what the others told it.
    pub fn hear(&mut self, inbox: &[agents::Message]) {
        self.layout.hear(&self.ids, &mut self.obs, inbox);
    }
}
