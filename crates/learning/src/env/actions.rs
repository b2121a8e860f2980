//! The discrete action space of the paper (Eq. 8): M levels per agent. A pump's levels are
//! {0} ∪ M − 1 speeds evenly spaced in [n_min, n_max]; a valve's are M openings evenly spaced in
//! [0, 1].

use agents::{AgentKind, Agents};
use hydraulics::{LinkKind, Network};

use super::error::EnvError;

/// The command (relative speed or opening) of every level of every agent.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionLevels {
    /// `values[i][a]`: agent i's command for action a.
    values: Vec<Vec<f64>>,
}

impl ActionLevels {
    /// `m` levels for each agent of `agents` on `network`; `m` ≥ 2.
    pub fn new(network: &Network, agents: &Agents, m: usize) -> Result<Self, EnvError> {
        if m < 2 {
            return Err(EnvError::Config { field: "levels", value: m.to_string(), rule: "must be at least 2" });
        }
        let spaced = |lo: f64, hi: f64, k: usize| -> Vec<f64> {
            (0..k).map(|j| if k == 1 { hi } else { lo + (hi - lo) * j as f64 / (k - 1) as f64 }).collect()
        };
        let values = agents
            .list
            .iter()
            .map(|a| match (&network.links[a.link].kind, a.kind) {
                (LinkKind::Pump(p), AgentKind::Pump) => {
                    std::iter::once(0.0).chain(spaced(p.speed_min, p.speed_max, m - 1)).collect()
                }
                _ => spaced(0.0, 1.0, m),
            })
            .collect();
        Ok(ActionLevels { values })
    }

    /// Number of levels M (the same for every agent).
    pub fn levels(&self) -> usize {
        self.values.first().map_or(0, Vec::len)
    }

    /// Agent `agent`'s command for action `action` (clamped to the last level).
    pub fn command(&self, agent: usize, action: usize) -> f64 {
        let v = &self.values[agent];
        v[action.min(v.len() - 1)]
    }

    /// The level of agent `agent` nearest to command `u`.
    pub fn nearest(&self, agent: usize, u: f64) -> usize {
        let v = &self.values[agent];
        (0..v.len()).min_by(|&a, &b| (v[a] - u).abs().total_cmp(&(v[b] - u).abs())).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pumps_have_zero_and_the_speed_range_valves_the_opening_range() {
        let net = hydraulics::booster_station();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let l = ActionLevels::new(&net, &agents, 10).unwrap();
        assert_eq!(l.levels(), 10);
        let p = agents.pumps().next().unwrap();
        let v = agents.valves().next().unwrap();
        assert_eq!(l.command(p, 0), 0.0);
        assert!((l.command(p, 1) - 0.4).abs() < 1e-12 && (l.command(p, 9) - 1.0).abs() < 1e-12);
        assert!((l.command(p, 2) - 0.475).abs() < 1e-12);
        assert_eq!((l.command(v, 0), l.command(v, 9)), (0.0, 1.0));
        assert!((l.command(v, 3) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(l.nearest(v, 0.34), 3);
        assert!(ActionLevels::new(&net, &agents, 1).is_err());
    }
}
