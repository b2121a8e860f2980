//! MADRL controllers (paper §2.3.2): trained MAAC actors, one per agent, each choosing its own
//! speed or opening level every control period from its observation — its own sensors and what
//! the others sent it over the bus ([`learning::env::Exchange`]): everything, for
//! `madrl-central`, or only the valve demands, for `madrl-partial`. Execution is decentralised:
//! no central unit, no command messages. Under a partition an agent acts on the last values it
//! heard from the other side.

use agents::{Action, Agents, Topology, Transport};
use hydraulics::Network;
use learning::env::{ActionLevels, Exchange, ObservationSet};
use learning::maac::policy::Policy;

use crate::{ControlInput, ControlOutput, Controller};

pub struct Madrl {
    name: &'static str,
    policy: Policy,
    exchange: Exchange,
    levels: ActionLevels,
    parameters: Vec<(String, f64)>,
}

impl Madrl {
    /// A controller for `agents` from a loaded policy; an error, saying how to train one, where
    /// the policy was trained for other agents or another plant ([`Policy::check`]).
    pub fn new(name: &'static str, network: &Network, agents: &Agents, policy: Policy) -> Result<Self, String> {
        policy.check(network, agents)?;
        let exchange = Exchange::new(agents, policy.meta.observation);
        if exchange.dim() != policy.meta.obs_dim {
            return Err(format!("observation length {} ≠ {} of this network", policy.meta.obs_dim, exchange.dim()));
        }
        let levels = ActionLevels::new(network, agents, policy.meta.levels).map_err(|e| e.to_string())?;
        let parameters = vec![("levels".to_string(), policy.meta.levels as f64)];
        Ok(Madrl { name, policy, exchange, levels, parameters })
    }

    pub fn observation(&self) -> ObservationSet {
        self.policy.meta.observation
    }
}

impl Controller for Madrl {
    fn name(&self) -> &str {
        self.name
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.parameters.clone()
    }

    fn topology(&self) -> Topology {
        Topology::AllToAll
    }

    fn control(&mut self, input: &ControlInput, bus: &mut dyn Transport) -> ControlOutput {
        self.exchange.exchange(input.observations, input.demands, bus);
        let actions = match self.policy.act(self.exchange.observations()) {
            Ok(chosen) => chosen.iter().enumerate().map(|(i, &a)| Action::Direct(self.levels.command(i, a))).collect(),
            // The actors are plain matrix products on checked shapes; should one fail, every
            // agent keeps its last command.
            Err(_) => vec![Action::Hold; input.observations.len()],
        };
        ControlOutput { actions }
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
