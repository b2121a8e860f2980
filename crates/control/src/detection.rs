//! Detection of a pump that no longer follows its command (a trip, a lock-out, a failed drive):
//! MPC, DMPC and the optimal benchmark watch each pump's measured speed against the command in
//! force over the last control period, and plan with a pump found out as stopped.
//!
//! Over one control period, from measured speed n₀ to n₁ under command c, a pump's actuator
//! (a rate-limited lag toward c, or toward 0 for c < n_min) can neither fall while c ≥ n₀ nor
//! stand still while it is well below a running command. So the pump counts as out when
//!
//! - it falls: c ≥ n₀ and n₁ < n₀ − [`FALL`], or
//! - it does not start: c ≥ n_min, n₀ < c − [`GAP`] and n₁ < n₀ + [`RISE`].
//!
//! A pump found out is retried after [`RETRY_S`]: planned as any other again, and found out
//! again one period later if it still does not follow. A degraded pump follows its command (its
//! head is short, not its speed): the model offset filter absorbs what it can of it.

use agents::{AgentKind, Agents, Observation};
use hydraulics::{LinkKind, Network};

use crate::prediction::PlanObjective;

/// A fall of the measured speed (relative) over one period that a commanded pump cannot make.
pub const FALL: f64 = 0.05;
/// How far below a running command (relative) a pump must stand for [`RISE`] to apply.
pub const GAP: f64 = 0.1;
/// The least rise (relative) over one period of a pump that far below its running command.
pub const RISE: f64 = 0.01;
/// After this long (s) a pump found out is planned as running again, to see if it follows.
pub const RETRY_S: f64 = 60.0;

/// Which pumps follow their commands.
#[derive(Debug, Clone, PartialEq)]
pub struct PumpWatch {
    /// n_min of each agent (pumps), `None` for a valve.
    speed_min: Vec<Option<f64>>,
    /// Measured speed (or opening) of each agent at its last update.
    previous: Vec<Option<f64>>,
    /// When each pump was last found out; `None` while it follows.
    out_since: Vec<Option<f64>>,
}

impl PumpWatch {
    /// A watch over the pumps among the agents of `objective`.
    pub fn new(objective: &PlanObjective) -> Self {
        let n = objective.agents();
        Self::watching((0..n).map(|i| (objective.kind(i) == AgentKind::Pump).then(|| objective.speed_min(i))).collect())
    }

    /// A watch over the pumps among `agents` of `network` (their n_min from the network).
    pub fn for_network(network: &Network, agents: &Agents) -> Self {
        Self::watching(
            agents
                .list
                .iter()
                .map(|a| match &network.links[a.link].kind {
                    LinkKind::Pump(p) if a.kind == AgentKind::Pump => Some(p.speed_min),
                    _ => None,
                })
                .collect(),
        )
    }

    /// A watch over the agents with an n_min in `speed_min` (the pumps).
    fn watching(speed_min: Vec<Option<f64>>) -> Self {
        let n = speed_min.len();
        PumpWatch { speed_min, previous: vec![None; n], out_since: vec![None; n] }
    }

    /// One control period at `time` (s): `commands` were in force since the last update (one
    /// per agent), `observations` are what the agents measure now. A reading that is not a
    /// number decides nothing.
    pub fn update(&mut self, time: f64, commands: &[f64], observations: &[Observation]) {
        for (i, o) in observations.iter().enumerate() {
            self.update_agent(time, i, commands[i], o);
        }
    }

    /// [`PumpWatch::update`] for agent `i` alone, on its own command in force and its own
    /// observation (a DMPC agent watches itself).
    pub fn update_agent(&mut self, time: f64, i: usize, command: f64, observation: &Observation) {
        let now = observation.setting;
        if let (Some(n0), Some(n_min)) = (self.previous[i], self.speed_min[i]) {
            let (c, n1) = (command, now);
            let falls = c >= n0 && n1 < n0 - FALL;
            let does_not_start = c >= n_min && n0 < c - GAP && n1 < n0 + RISE;
            if falls || does_not_start {
                self.out_since[i] = Some(time);
            } else if self.out_since[i].is_some_and(|t| time - t >= RETRY_S) {
                self.out_since[i] = None;
            }
        }
        self.previous[i] = Some(now);
    }

    /// Whether agent `i` is a pump found not to follow its command.
    pub fn is_out(&self, i: usize) -> bool {
        self.out_since.get(i).is_some_and(|t| t.is_some())
    }

    /// Whether the pump pattern `on` (one per agent) runs no pump that is out.
    pub fn allows(&self, on: &[bool]) -> bool {
        on.iter().enumerate().all(|(i, &running)| !(running && self.is_out(i)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::booster_at_rest;

    fn at(setting: f64) -> Observation {
        Observation { setting, ..Observation::default() }
    }

    #[test]
    fn a_pump_that_runs_down_or_will_not_start_is_out_until_retried_and_a_following_one_never() {
        let (net, agents, _, _) = booster_at_rest();
        let surrogate = learning::Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let objective = PlanObjective::new(surrogate, &net, &agents, 1);
        let mut watch = PumpWatch::new(&objective);
        let valve = vec![at(0.5); 5];
        let obs = |p1: f64, p2: f64| [vec![at(p1), at(p2)], valve.clone()].concat();
        let commands = [vec![0.8, 0.7], vec![0.5; 5]].concat();
        // Following: pump 1 rising toward 0.8 along its lag, pump 2 at its command.
        for (k, n1) in [0.3, 0.55, 0.7, 0.78, 0.8].into_iter().enumerate() {
            watch.update(k as f64 * 0.5, &commands, &obs(n1, 0.7));
            assert!(!watch.is_out(0) && !watch.is_out(1), "step {k}");
        }
        // Pump 2 trips: its speed falls under a command of 0.7.
        watch.update(2.5, &commands, &obs(0.8, 0.2));
        assert!(watch.is_out(1) && !watch.is_out(0));
        assert!(!watch.allows(&[true, true, true, true, true, true, true]));
        assert!(watch.allows(&[true, false, true, true, true, true, true]));
        // Planned off (command 0) it stays out until the retry …
        let off = [vec![0.8, 0.0], vec![0.5; 5]].concat();
        watch.update(3.0, &off, &obs(0.8, 0.0));
        watch.update(62.0, &off, &obs(0.8, 0.0));
        assert!(watch.is_out(1), "retried only after a minute");
        watch.update(62.5, &off, &obs(0.8, 0.0));
        assert!(!watch.is_out(1), "a minute on: tried again");
        // … and, still locked out, found out again at once when commanded to run.
        watch.update(63.0, &commands, &obs(0.8, 0.0));
        assert!(watch.is_out(1));
        // The same watch made from the network.
        assert_eq!(PumpWatch::for_network(&net, &agents), PumpWatch::new(&objective));
        // A pump commanded down, or stopped, follows.
        let mut fresh = PumpWatch::new(&objective);
        let down = [vec![0.0, 0.4], vec![0.5; 5]].concat();
        fresh.update(0.0, &down, &obs(0.8, 0.7));
        fresh.update(0.5, &down, &obs(0.3, 0.45));
        fresh.update(1.0, &down, &obs(0.0, 0.4));
        assert!(!fresh.is_out(0) && !fresh.is_out(1));
    }
}
