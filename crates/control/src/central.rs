//! A central control unit in front of any controller (the architecture of paper Fig. 4/5, left):
//! each control period every agent sends its observation and demand to the unit over the bus,
//! the unit decides on what has reached it (the last values it heard where a message did not
//! come), and sends each agent its action; an agent that hears nothing holds its last command.
//! So a partition that cuts agents off the unit leaves them at their last command, as in the
//! paper's disruption (§2.5), and with a perfect bus the result equals the controller's own.

use agents::{Action, CENTRAL, NoTransport, Observation, Topology, Transport, bus::decode_values, bus::encode_values};

use crate::{ControlInput, ControlOutput, Controller};

/// `inner` run by a central unit that talks to the agents `ids` only through the bus.
pub struct CentralUnit {
    inner: Box<dyn Controller>,
    ids: Vec<String>,
    name: String,
    heard: Vec<Observation>,
    demands: Vec<f64>,
}

const OBSERVATION: &str = "observation";
const ACTION: &str = "action";

impl CentralUnit {
    pub fn new(inner: Box<dyn Controller>, ids: Vec<String>) -> Self {
        let n = ids.len();
        let name = format!("central({})", inner.name());
        CentralUnit { inner, ids, name, heard: vec![Observation::default(); n], demands: vec![0.0; n] }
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
        &self.name
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.inner.parameters()
    }

    fn topology(&self) -> Topology {
        Topology::Central
    }

    fn control(&mut self, input: &ControlInput, bus: &mut dyn Transport) -> ControlOutput {
        // Agents → unit: observation and demand. The topology is Central, so these sends are
        // always allowed; a refused send would be a programming error, and is skipped.
        for (i, id) in self.ids.iter().enumerate() {
            let o = input.observations[i];
            let payload = encode_values(&[o.flow, o.pressure_difference, o.power, o.setting, input.demands[i]]);
            let _ = bus.send(id, CENTRAL, OBSERVATION, payload);
        }
        for m in bus.receive(CENTRAL) {
            let (Some(i), Some(v)) = (self.ids.iter().position(|id| *id == m.from), decode_values(&m.payload)) else {
                continue;
            };
            if m.topic == OBSERVATION && v.len() == 5 {
                self.heard[i] = Observation { flow: v[0], pressure_difference: v[1], power: v[2], setting: v[3] };
                self.demands[i] = v[4];
            }
        }
        let decided = self.inner.control(
            &ControlInput { time: input.time, observations: &self.heard, demands: &self.demands },
            &mut NoTransport,
        );
        // Unit → agents: each its action; an agent applies what reaches it, else holds.
        for (id, &a) in self.ids.iter().zip(&decided.actions) {
            let _ = bus.send(CENTRAL, id, ACTION, encode_action(a));
        }
        let mut actions = vec![Action::Hold; self.ids.len()];
        for (i, id) in self.ids.iter().enumerate() {
            for m in bus.receive(id) {
                if m.topic == ACTION
                    && let Some(a) = decode_action(&m.payload)
                {
                    actions[i] = a;
                }
            }
        }
        ControlOutput { actions }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
