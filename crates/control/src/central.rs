//! A central control unit in front of any controller (the architecture of paper Fig. 4/5, left),
//! made of agent logics ([`crate::agent_logic`]): one [`FieldAgent`] per pump and valve and one
//! [`CentralLogic`] with the address [`CENTRAL`] (`central`, an id no component may take).
//! Each control period every field agent sends its observation and demand to the unit (exchange
//! round 0); the unit decides on what has reached it (the last values it heard where a message
//! did not come) and sends each agent its action (round 1); an agent applies what reaches it and
//! otherwise holds its last command. So a partition that cuts agents off the unit leaves them at
//! their last command, as in the paper's disruption (§2.5), and with a perfect bus the result
//! equals the controller's own. As processes (crate `net`), `central` is a program of its own.
//!
//! **Lost agents.** An agent none of whose observations reached the unit in a control period
//! (the timeout: one control period without its sensors) is lost: the unit tells the inner
//! controller ([`Controller::set_lost`]) that it no longer decides it, as the paper's central
//! unit "ceases to consider them when gathering state variables or calculating and implementing
//! control variables" (§2.5). The unit assumes it holds its last command; MPC plans it so, its
//! outputs (a valve's flow, a pump's power) predicted by the surrogate at that command with no
//! cost counted (its demand is stale). It is taken back in the first period its observation
//! arrives again.

use agents::{Action, CENTRAL, Message, NoTransport, Observation, Topology, bus::decode_values, bus::encode_values};

use crate::{Agency, AgentLogic, ControlInput, ControlOutput, Controller, Decision, Outgoing, Sensors};

/// `inner` run by a central unit that talks to the agents `ids` only through the bus.
pub struct CentralUnit {
    agency: Agency,
}

const OBSERVATION: &str = "observation";
const ACTION: &str = "action";

/// The exchange rounds of a period: the agents' observations up, then the unit's actions down.
const ROUNDS: usize = 2;

impl CentralUnit {
    /// `ids`: the agents, in the order of [`agents::Agents::list`].
    pub fn new(inner: Box<dyn Controller>, ids: Vec<String>) -> Self {
        let name = format!("central({})", inner.name());
        let parameters = inner.parameters();
        let n = ids.len();
        let mut logics: Vec<Box<dyn AgentLogic>> =
            ids.iter().map(|id| Box::new(FieldAgent::new(id)) as Box<dyn AgentLogic>).collect();
        logics.push(Box::new(CentralLogic::new(inner, ids)));
        CentralUnit { agency: Agency::compose(&name, parameters, Topology::Central, logics, vec![Vec::new(); n]) }
    }
}

/// A pump or valve agent under a central unit: it relays its sensors to the unit and applies
/// the last action the unit sent it this period, holding its last command if none came.
pub struct FieldAgent {
    id: String,
    reading: Vec<f64>,
    action: Action,
}

impl FieldAgent {
    pub fn new(id: &str) -> Self {
        FieldAgent { id: id.to_string(), reading: Vec::new(), action: Action::Hold }
    }

    /// Take the unit's actions of `inbox`, the last one winning.
    fn hear(&mut self, inbox: &[Message]) {
        for m in inbox.iter().filter(|m| m.topic == ACTION) {
            if let Some(a) = decode_action(&m.payload) {
                self.action = a;
            }
        }
    }
}

impl AgentLogic for FieldAgent {
    fn id(&self) -> &str {
        &self.id
    }
    fn rounds(&self) -> usize {
        ROUNDS
    }
    fn observe(&mut self, sensors: &Sensors, inbox: &[Message]) {
        let o = sensors.observation;
        self.reading = vec![o.flow, o.pressure_difference, o.power, o.setting, sensors.demand];
        self.action = Action::Hold;
        self.hear(inbox);
    }
    fn propose(&mut self, round: usize) -> Vec<Outgoing> {
        if round > 0 {
            return Vec::new();
        }
        vec![Outgoing { to: CENTRAL.to_string(), topic: OBSERVATION.into(), payload: encode_values(&self.reading) }]
    }
    fn receive(&mut self, _round: usize, inbox: &[Message]) {
        self.hear(inbox);
    }
    fn decide(&mut self) -> Decision {
        Decision { action: self.action, outgoing: Vec::new() }
    }
}

/// The central unit's logic: the inner controller, deciding every agent's action on the last
/// observation and demand it heard from each.
pub struct CentralLogic {
    inner: Box<dyn Controller>,
    ids: Vec<String>,
    heard: Vec<Observation>,
    demands: Vec<f64>,
    /// Per agent: whether its observation reached the unit this period.
    heard_now: Vec<bool>,
    time: f64,
}

impl CentralLogic {
    pub fn new(inner: Box<dyn Controller>, ids: Vec<String>) -> Self {
        let n = ids.len();
        CentralLogic {
            inner,
            ids,
            heard: vec![Observation::default(); n],
            demands: vec![0.0; n],
            heard_now: vec![false; n],
            time: 0.0,
        }
    }

    /// Take the observations and demands of `inbox`.
    fn hear(&mut self, inbox: &[Message]) {
        for m in inbox {
            let (Some(i), Some(v)) = (self.ids.iter().position(|id| *id == m.from), decode_values(&m.payload)) else {
                continue;
            };
            if m.topic == OBSERVATION && v.len() == 5 {
                self.heard[i] = Observation { flow: v[0], pressure_difference: v[1], power: v[2], setting: v[3] };
                self.demands[i] = v[4];
                self.heard_now[i] = true;
            }
        }
    }
}

impl AgentLogic for CentralLogic {
    fn id(&self) -> &str {
        CENTRAL
    }
    fn rounds(&self) -> usize {
        ROUNDS
    }
    fn observe(&mut self, sensors: &Sensors, inbox: &[Message]) {
        self.time = sensors.time;
        self.hear(inbox);
    }
    fn propose(&mut self, round: usize) -> Vec<Outgoing> {
        if round == 0 {
            return Vec::new();
        }
        let lost: Vec<bool> = self.heard_now.iter().map(|&h| !h).collect();
        self.heard_now.fill(false);
        self.inner.set_lost(&lost);
        let input = ControlInput { time: self.time, observations: &self.heard, demands: &self.demands };
        let decided = self.inner.control(&input, &mut NoTransport);
        self.ids
            .iter()
            .zip(decided.actions)
            .map(|(id, a)| Outgoing { to: id.clone(), topic: ACTION.into(), payload: encode_action(a) })
            .collect()
    }
    fn receive(&mut self, _round: usize, inbox: &[Message]) {
        self.hear(inbox);
    }
    fn decide(&mut self) -> Decision {
        Decision { action: Action::Hold, outgoing: Vec::new() }
    }
}

/// An action as a payload: a tag (0 hold, 1 direct, 2 flow, 3 pressure curve) and its numbers.
pub fn encode_action(a: Action) -> Vec<u8> {
    encode_values(&match a {
        Action::Hold => vec![0.0],
        Action::Direct(u) => vec![1.0, u],
        Action::Flow(q) => vec![2.0, q],
        Action::PressureCurve { constant, slope } => vec![3.0, constant, slope],
    })
}

/// The action of a payload made by [`encode_action`]; `None` if it is not one.
pub fn decode_action(payload: &[u8]) -> Option<Action> {
    let v = decode_values(payload)?;
    let tag = v.first().copied().filter(|t| t.fract() == 0.0)? as i64;
    Some(match (tag, v.len()) {
        (0, 1) => Action::Hold,
        (1, 2) => Action::Direct(v[1]),
        (2, 2) => Action::Flow(v[1]),
        (3, 3) => Action::PressureCurve { constant: v[1], slope: v[2] },
        _ => return None,
    })
}

impl Controller for CentralUnit {
    fn name(&self) -> &str {
        self.agency.name()
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.agency.parameters()
    }

    fn topology(&self) -> Topology {
        Topology::Central
    }

    fn control(&mut self, input: &ControlInput, bus: &mut dyn agents::Transport) -> ControlOutput {
        self.agency.control(input, bus)
    }

    fn into_agency(self: Box<Self>) -> Option<Agency> {
        Some(self.agency)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// An inner controller that holds every agent and records what the unit told it was lost.
    struct Recorder(Arc<Mutex<Vec<Vec<bool>>>>);

    impl Controller for Recorder {
        fn name(&self) -> &str {
            "recorder"
        }
        fn parameters(&self) -> Vec<(String, f64)> {
            Vec::new()
        }
        fn control(&mut self, input: &ControlInput, _bus: &mut dyn agents::Transport) -> ControlOutput {
            ControlOutput { actions: vec![Action::Hold; input.observations.len()] }
        }
        fn set_lost(&mut self, lost: &[bool]) {
            self.0.lock().unwrap().push(lost.to_vec());
        }
    }

    /// Periods at t = 0, 1, 2, 3 on the agents `ids`, `cut` partitioned off the unit from t = 1
    /// until t = 3: what the unit told its controller was lost each period.
    fn lost_each_period(ids: &[String], cut: &[String]) -> Vec<Vec<bool>> {
        let record = Arc::new(Mutex::new(Vec::new()));
        let mut unit = CentralUnit::new(Box::new(Recorder(record.clone())), ids.to_vec());
        let rest: Vec<String> = ids.iter().filter(|id| !cut.contains(id)).cloned().chain([CENTRAL.into()]).collect();
        let partition = agents::Disruption {
            from: 1.0,
            until: Some(3.0),
            kind: agents::DisruptionKind::Partition { groups: vec![cut.to_vec(), rest] },
        };
        let mut bus = agents::Bus::new(ids, Topology::Central, &[partition], 0).unwrap();
        let observations = vec![Observation::default(); ids.len()];
        let demands = vec![0.0; ids.len()];
        for t in [0.0, 1.0, 2.0, 3.0] {
            bus.set_time(t);
            let out = unit.control(&ControlInput { time: t, observations: &observations, demands: &demands }, &mut bus);
            assert_eq!(out.actions.len(), ids.len(), "the unit's own decision is no agent's");
        }
        record.lock().unwrap().clone()
    }

    #[test]
    fn an_agent_cut_off_the_unit_is_lost_after_one_period_without_its_sensors_and_taken_back_when_heard() {
        let (_, booster) = agents::booster_station();
        let building = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap();
        let building = agents::Agents::from_network(&building, &agents::CostWeights::default());
        for agents in [booster, building] {
            let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
            let cut = ids[ids.len() - 2..].to_vec();
            let lost = lost_each_period(&ids, &cut);
            let only_cut: Vec<bool> = ids.iter().map(|id| cut.contains(id)).collect();
            let none = vec![false; ids.len()];
            assert_eq!(lost, vec![none.clone(), only_cut.clone(), only_cut, none], "{ids:?}");
        }
    }

    #[test]
    fn actions_survive_the_wire() {
        for a in [
            Action::Hold,
            Action::Direct(0.7),
            Action::Flow(0.25),
            Action::PressureCurve { constant: 0.2, slope: 0.01 },
        ] {
            assert_eq!(decode_action(&encode_action(a)), Some(a));
        }
        assert_eq!(decode_action(&[1, 2, 3]), None);
    }
}
