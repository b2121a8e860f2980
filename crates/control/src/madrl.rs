//! MADRL controllers (paper §2.3.2): trained MAAC actors, one per agent, each choosing its own
//! action every control period — a speed or opening level ([`Action::Direct`]), or, for a policy
//! trained on set points, a set point of its local loop ([`Action::Flow`] f·d for a valve,
//! [`Action::PressureCurve`] for a pump, [`learning::env::ActionLevels::set_points`]; with pump
//! curves, g·(Δp_0 + l_prop·Q) on the designed curve the policy file records,
//! [`learning::env::ActionLevels::pressure_curves`]) — from its
//! observation — its own sensors and what
//! the others sent it over the bus ([`learning::env::exchange`]): everything, for
//! `madrl-central`, or only the valve demands, for `madrl-partial`. Execution is decentralised:
//! no central unit, no command messages. Under a partition an agent acts on the last values it
//! heard from the other side.
//!
//! Each agent is an agent logic of its own ([`MadrlAgent`]): its own actor (its weights of the
//! policy) on its own view ([`AgentView`]); in one exchange round it tells the others what they
//! observe of it, and hears what they tell it.

use agents::{Action, Agents, Message, Topology};
use hydraulics::Network;
use learning::env::ActionLevels;
use learning::env::exchange::AgentView;
use learning::maac::policy::{AgentActor, Policy};

use crate::{Agency, AgentLogic, Decision, Outgoing, Sensors};

/// The MADRL controllers: one [`MadrlAgent`] per agent.
pub type Madrl = Agency<MadrlAgent>;

/// One MADRL agent: its actor, its view, its action levels.
pub struct MadrlAgent {
    id: String,
    /// Its index in the agent order (its row of the action levels).
    index: usize,
    others: Vec<String>,
    view: AgentView,
    actor: AgentActor,
    levels: ActionLevels,
    /// Its last command (none before the first decision: then its actuator's setting).
    command: Option<f64>,
    /// Its actuator's setting, as last sensed.
    setting: f64,
    /// Its own demand, as last sensed (m³/h; 0 for pumps): what a valve's set point scales.
    demand: f64,
    /// What it tells the others this period.
    message: Option<Vec<u8>>,
}

impl Agency<MadrlAgent> {
    /// A controller for `agents` from a loaded policy; an error, saying how to train one, where
    /// the policy was trained for other agents or another plant ([`Policy::check`]).
    pub fn new(name: &'static str, network: &Network, agents: &Agents, policy: Policy) -> Result<Self, String> {
        policy.check(network, agents)?;
        let set = policy.meta.observation;
        let dim = learning::env::Exchange::new(agents, set).dim();
        if dim != policy.meta.obs_dim {
            return Err(format!("observation length {} ≠ {} of this network", policy.meta.obs_dim, dim));
        }
        let levels = policy.action_levels(network, agents).map_err(|e| e.to_string())?;
        let mut parameters = vec![("levels".to_string(), policy.meta.levels as f64)];
        if policy.delta > 0.0 {
            parameters.push(("delta".to_string(), policy.delta));
        }
        if policy.set_points {
            parameters.push(("set_points".to_string(), 1.0));
            // the spans of the factors' grid, as the file records them
            parameters.push(("valve_span".to_string(), policy.spans.valve));
            parameters.push(("pump_span".to_string(), policy.spans.pump));
        }
        // the designed pump curves that the pumps' actions scale, as the file records them
        for (p, &(constant, slope)) in agents.pumps().zip(&policy.pump_curves) {
            parameters.push((format!("{}.dp_const_bar", agents.list[p].id), constant));
            parameters.push((format!("{}.l_prop_bar_per_m3h", agents.list[p].id), slope));
        }
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let logics = (0..agents.len())
            .map(|i| {
                Ok(MadrlAgent {
                    id: ids[i].clone(),
                    index: i,
                    others: ids.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, id)| id.clone()).collect(),
                    view: AgentView::new(agents, set, i),
                    actor: policy.actor(i).map_err(|e| e.to_string())?,
                    levels: levels.clone(),
                    command: None,
                    setting: 0.0,
                    demand: 0.0,
                    message: None,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(Agency::compose(name, parameters, Topology::AllToAll, logics, vec![Vec::new(); agents.len()]))
    }
}

impl AgentLogic for MadrlAgent {
    fn id(&self) -> &str {
        &self.id
    }
    fn rounds(&self) -> usize {
        1
    }
    fn observe(&mut self, sensors: &Sensors, inbox: &[Message]) {
        self.message = self.view.message(&sensors.observation, sensors.demand);
        self.view.sense(&sensors.observation, sensors.demand);
        self.setting = sensors.observation.setting;
        self.demand = sensors.demand;
        self.view.hear(inbox);
    }
    fn propose(&mut self, _round: usize) -> Vec<Outgoing> {
        let Some(payload) = &self.message else { return Vec::new() };
        let topic = learning::env::exchange::TOPIC;
        self.others
            .iter()
            .map(|to| Outgoing { to: to.clone(), topic: topic.into(), payload: payload.clone() })
            .collect()
    }
    fn receive(&mut self, _round: usize, inbox: &[Message]) {
        self.view.hear(inbox);
    }
    fn decide(&mut self) -> Decision {
        let action = match self.actor.act(self.view.observation()) {
            Ok(a) => {
                // Δ-actions change the last command, levels and set points ignore it
                let action = self.levels.action(self.index, a, self.demand, self.command.unwrap_or(self.setting));
                if let Action::Direct(u) = action {
                    self.command = Some(u);
                }
                action
            }
            // The actor is plain matrix products on checked shapes; should it fail, the agent
            // keeps its last command.
            Err(_) => Action::Hold,
        };
        Decision { action, outgoing: Vec::new() }
    }
}

/// The shipped policies (`fluidmas train madrl`, see `docs/madrl.md`), trained on the built-in
/// booster station, whose fingerprint their metadata records.
pub const CENTRAL_POLICY: &str = "data/policies/madrl-central.safetensors";
pub const PARTIAL_POLICY: &str = "data/policies/madrl-partial.safetensors";

/// A policy path as given, or — if it is relative and not found from the working folder —
/// relative to the workspace this was built from (so the shipped defaults work from anywhere
/// in the source tree).
pub fn resolve(path: &str) -> std::path::PathBuf {
    let p = std::path::Path::new(path);
    if p.exists() || p.is_absolute() {
        return p.to_path_buf();
    }
    let built = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p);
    if built.exists() { built } else { p.to_path_buf() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_policies_record_the_booster_stations_fingerprint() {
        let (net, agents) = agents::booster_station();
        for path in [CENTRAL_POLICY, PARTIAL_POLICY] {
            let policy = Policy::load(&resolve(path)).expect("the shipped policy loads");
            assert_eq!(policy.meta.network_fingerprint, Some(net.fingerprint()), "{path}");
            assert!(policy.check(&net, &agents).is_ok(), "{path}");
        }
    }
}
