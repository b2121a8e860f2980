//! Central model predictive control on the learned surrogate (paper §2.3.1): one agent optimises
//! every command over the horizon L with the rate limit |u(t+1) − u(t)| ≤ δ per step and applies
//! the first move (receding horizon).
//!
//! The pumps' on/off discontinuity, n ∈ {0} ∪ [n_min, n_max], is handled explicitly: every on/off
//! pattern of the pumps is optimised on its own (continuous in [n_min, n_max] for the running
//! pumps), from the better of the shifted previous plan and "hold", and from seeded random plans
//! (the paper's multi-start), and the best plan of all patterns wins. With more than
//! [`FULL_ENUMERATION_PUMPS`] pumps a step searches the present pattern from its first start and
//! the random ones, and of the patterns one switch away from it the [`SWITCH_SEARCHES`] whose
//! first start costs least, from that start alone: 1 + `random_starts` + 2 local searches
//! whatever the number of pumps (a search is the horizon × agents plan, so one costs more on a
//! larger plant; the count of them does not grow with it).
//!
//! The pumps of a parallel set ([`crate::prediction::pump_sets`]: identical pumps between the
//! same two nodes) are interchangeable, so a pattern is how many of each set run, and those are
//! the set's first members ([`canonical`]): the surrogate's error never decides which identical
//! pump carries the flow, and the running member does not change while the count does not (9
//! patterns for 2 sets of 2 where there would be 16). The running members' speeds are tied to
//! their mean by the plan objective's equal-speed penalty ([`PlanObjective`]), and a set starts
//! another member only where its running ones are within δ of n_max
//! ([`PlanObjective::keeps_staging`]).
//!
//! With `release` on, a pump at n_min that adds only head its valves throttle away is stopped by
//! a rule on measurements and held off until one of its valves needs head ([`crate::release`]).

use agents::{Action, AgentKind, Agents, Observation};
use hydraulics::Network;
use learning::Surrogate;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::detection::PumpWatch;
use crate::nlp::{Nlp, NlpSolver, cost_or_infinity};
use crate::prediction::PlanObjective;
use crate::release::{Consumer, PumpRelease};
use crate::{ControlInput, ControlOutput, Controller};

/// Up to this many pumps every on/off pattern is tried.
pub const FULL_ENUMERATION_PUMPS: usize = 4;

/// With more pumps, the one-switch patterns searched besides the present one: those whose first
/// start (hold, or the shifted plan) costs least.
pub const SWITCH_SEARCHES: usize = 2;

/// Settings of (D)MPC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcParams {
    /// Prediction horizon L (control steps).
    pub horizon: usize,
    /// Rate limit δ: the most a command (speed or opening) moves per control step.
    pub delta: f64,
    /// Seeded random starts per pattern, besides the shifted previous plan and "hold".
    pub random_starts: usize,
    /// Gain β of the offset filter d ← (1 − β) d + β (y_measured − g(u_actual)); 0 disables it.
    pub offset_gain: f64,
    pub solver: NlpSolver,
    pub max_iterations: usize,
    pub seed: u64,
    /// Stop a pump at n_min whose head its valves throttle away ([`crate::release`]; MPC only).
    /// Off by default: on the booster station it leaves 3 of 100 settle cases of each set more
    /// than 5 % above the optimum (docs/mpc.md); on the district's ring main it is what brings
    /// MPC below conventional control (docs/families.md).
    pub release: bool,
}

impl Default for MpcParams {
    fn default() -> Self {
        MpcParams {
            horizon: 3,
            delta: 0.1,
            random_starts: 2,
            offset_gain: 0.5,
            solver: NlpSolver::Panoc,
            max_iterations: 60,
            seed: 1,
            release: false,
        }
    }
}

/// The measured output of each agent: pump power (W), valve flow (m³/h).
pub(crate) fn measured_outputs(objective: &PlanObjective, observations: &[Observation]) -> Vec<f64> {
    observations.iter().enumerate().map(|(i, o)| measured_output(objective, i, o)).collect()
}

/// Agent i's measured output: its power (W) for a pump, its flow (m³/h) for a valve.
pub(crate) fn measured_output(objective: &PlanObjective, i: usize, o: &Observation) -> f64 {
    if objective.kind(i) == AgentKind::Pump { o.power } else { o.flow }
}

/// The offset filter d ← (1 − β) d + β (y_measured − ŷ) (W for a pump, m³/h for a valve); d
/// as it is where the update is not finite (a measurement or a setting that is not a number).
pub(crate) fn filtered_offset(d: f64, beta: f64, measured: f64, predicted: f64) -> f64 {
    let next = (1.0 - beta) * d + beta * (measured - predicted);
    if next.is_finite() { next } else { d }
}

/// Commands in force at the first call: the actual settings (a pump below n_min is stopped).
pub(crate) fn commands_from(objective: &PlanObjective, observations: &[Observation]) -> Vec<f64> {
    observations.iter().enumerate().map(|(i, o)| command_from(objective, i, o.setting)).collect()
}

/// Agent i's command in force for its actual `setting`: the setting, 0 for a pump below n_min.
pub(crate) fn command_from(objective: &PlanObjective, i: usize, setting: f64) -> f64 {
    if setting < objective.speed_min(i) { 0.0 } else { setting }
}

/// The increments shifted one step forward: Δu(1) … Δu(L−1), 0 — the warm start of the next step.
pub(crate) fn shifted(plan: &[f64], n: usize) -> Vec<f64> {
    let mut x = plan[n.min(plan.len())..].to_vec();
    x.resize(plan.len(), 0.0);
    x
}

/// The pattern `on` with as many pumps of each parallel set running as before, the set's first
/// ones: ∑ on is kept per set, the order of the set's members decides which run.
pub(crate) fn canonical(on: &mut [bool], sets: &[Vec<usize>]) {
    for set in sets {
        let running = set.iter().filter(|&&p| on[p]).count();
        for (k, &p) in set.iter().enumerate() {
            on[p] = k < running;
        }
    }
}

/// Central MPC.
pub struct Mpc {
    objective: PlanObjective,
    nlp: Nlp,
    params: MpcParams,
    pumps: Vec<usize>,
    rng: ChaCha8Rng,
    /// Commands in force, the plan behind them and the pumps' on/off pattern.
    command: Option<Vec<f64>>,
    plan: Vec<f64>,
    on: Vec<bool>,
    /// Which pumps follow their commands; one that does not is planned as stopped.
    watch: PumpWatch,
    /// Pumps released by the rule on measurements ([`crate::release`]).
    release: PumpRelease,
}

impl Mpc {
    pub fn new(network: &Network, agents: &Agents, surrogate: Surrogate, params: MpcParams) -> Self {
        let n = agents.len();
        let mut objective = PlanObjective::new(surrogate, network, agents, params.horizon);
        if params.release {
            // A released pump is planned stopped: no range penalty then (`PlanObjective::is_fixed`).
            for p in agents.pumps() {
                objective.unpenalised_when_stopped[p] = true;
            }
        }
        Mpc {
            watch: PumpWatch::new(&objective),
            objective,
            nlp: Nlp::new(params.solver, n * params.horizon, params.max_iterations),
            pumps: agents.pumps().collect(),
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            command: None,
            plan: vec![0.0; n * params.horizon],
            on: vec![true; n],
            release: PumpRelease::new(network, agents),
            params,
        }
    }

    /// The pump patterns to try this step, each [`canonical`], each once, each keeping the
    /// parallel sets' staging from the commands in force `command`
    /// ([`PlanObjective::keeps_staging`]) and none running a pump `held` off
    /// ([`crate::release`]): all, or (many pumps) the present one (held pumps stopped) and one
    /// switch away from it; with every pump found not to follow its command ([`PumpWatch`])
    /// stopped, unless no pattern is left that way.
    fn patterns(&self, command: &[f64], held: &[bool]) -> Vec<Vec<bool>> {
        let n = self.objective.agents();
        let present: Vec<bool> = self.on.iter().zip(held).map(|(&on, &held)| on && !held).collect();
        let pattern = |bits: &dyn Fn(usize) -> bool| {
            let mut on = vec![true; n];
            for (b, &i) in self.pumps.iter().enumerate() {
                on[i] = bits(b);
            }
            on
        };
        let all: Vec<Vec<bool>> = if self.pumps.len() <= FULL_ENUMERATION_PUMPS {
            (0..1usize << self.pumps.len()).map(|p| pattern(&|b| p & (1 << b) == 0)).collect()
        } else {
            std::iter::once(present.clone())
                .chain((0..self.pumps.len()).map(|flip| pattern(&|b| present[self.pumps[b]] != (b == flip))))
                .collect()
        };
        let distinct = |watched: bool| {
            let mut patterns: Vec<Vec<bool>> = Vec::with_capacity(all.len());
            for on in &all {
                let mut on = on.clone();
                if watched {
                    on.iter_mut().enumerate().filter(|(i, _)| self.watch.is_out(*i)).for_each(|(_, r)| *r = false);
                }
                canonical(&mut on, self.objective.sets());
                if !patterns.contains(&on)
                    && on.iter().zip(held).all(|(&on, &held)| !(on && held))
                    && (!watched || self.watch.allows(&on))
                    && self.objective.keeps_staging(&on, command, self.params.delta)
                    && self.keeps_lost_pumps(&on, command)
                {
                    patterns.push(on);
                }
            }
            patterns
        };
        let patterns = distinct(true);
        if patterns.is_empty() { distinct(false) } else { patterns }
    }

    /// The pumps held off this step by the rule on measurements ([`crate::release`]; none where
    /// `release` is off): each pump's command in force and measured rise, its valves' measured
    /// drops and flows, their openings in force and demands.
    fn held_off(&mut self, command: &[f64], input: &ControlInput) -> Vec<bool> {
        if !self.params.release {
            return vec![false; command.len()];
        }
        let (objective, observations) = (&self.objective, input.observations);
        self.release.held_off(
            &self.pumps,
            |p| (command[p] > 0.0, (command[p], objective.speed_min(p), observations[p].pressure_difference)),
            |v| Consumer {
                drop: observations[v].pressure_difference,
                opening: command[v],
                flow: observations[v].flow,
                demand: input.demands[v],
            },
            self.params.delta,
        )
    }

    /// Whether the pattern `on` leaves every lost pump as it runs now (on where its command in
    /// force `command` is above 0): the unit cannot switch a pump it does not reach.
    fn keeps_lost_pumps(&self, on: &[bool], command: &[f64]) -> bool {
        self.pumps.iter().all(|&p| !self.objective.lost[p] || on[p] == (command[p] > 0.0))
    }

    /// Update the model offset d from what the agents measure ([`filtered_offset`]); a lost
    /// agent's offset stays as it was (its last measurement is stale).
    fn update_offset(&mut self, observations: &[Observation]) {
        let beta = self.params.offset_gain;
        if beta <= 0.0 {
            return;
        }
        let actual: Vec<f64> = observations.iter().map(|o| o.setting).collect();
        let predicted = self.objective.predict(&actual);
        let measured = measured_outputs(&self.objective, observations);
        for i in 0..actual.len() {
            let stopped = self.objective.kind(i) == AgentKind::Pump && actual[i] <= 0.0;
            if !stopped && !self.objective.lost[i] {
                let b = &mut self.objective.bias[i];
                *b = filtered_offset(*b, beta, measured[i], predicted[i]);
            }
        }
    }
}

impl Controller for Mpc {
    fn name(&self) -> &str {
        "mpc"
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        let p = &self.params;
        vec![
            ("horizon".into(), p.horizon as f64),
            ("delta".into(), p.delta),
            ("random_starts".into(), p.random_starts as f64),
            ("offset_gain".into(), p.offset_gain),
            ("solver".into(), if p.solver == NlpSolver::Panoc { 0.0 } else { 1.0 }),
            ("max_iterations".into(), p.max_iterations as f64),
            ("seed".into(), p.seed as f64),
            ("release".into(), if p.release { 1.0 } else { 0.0 }),
        ]
    }

    fn set_lost(&mut self, lost: &[bool]) {
        self.objective.lost.copy_from_slice(lost);
    }

    fn control(&mut self, input: &ControlInput, _bus: &mut dyn agents::Transport) -> ControlOutput {
        let n = self.objective.agents();
        let command = self.command.clone().unwrap_or_else(|| commands_from(&self.objective, input.observations));
        self.watch.update(input.time, &command, input.observations);
        self.update_offset(input.observations);
        self.objective.demands.copy_from_slice(input.demands);
        let held = self.held_off(&command, input);
        let size = n * self.params.horizon;
        let (mut lower, mut upper) = (vec![0.0; size], vec![0.0; size]);
        // Each pattern's first start: the better of "hold" and the shifted previous plan (one
        // evaluation each).
        let mut candidates: Vec<(f64, Vec<bool>, Vec<f64>)> = self
            .patterns(&command, &held)
            .into_iter()
            .map(|on| {
                self.objective.set_pattern(&on, &command, self.params.delta, &mut lower, &mut upper);
                let mut starts = vec![vec![0.0; size]];
                if on == self.on {
                    starts.push(shifted(&self.plan, n));
                }
                let scored = starts.into_iter().map(|x| (cost_or_infinity(self.objective.value(&x, None)), x));
                let (score, x) = scored.min_by(|a, b| a.0.total_cmp(&b.0)).unwrap_or((f64::INFINITY, vec![0.0; size]));
                (score, on, x)
            })
            .collect();
        let many = self.pumps.len() > FULL_ENUMERATION_PUMPS;
        if many {
            // The present pattern, and the switches whose first start is cheapest.
            candidates[1..].sort_by(|a, b| a.0.total_cmp(&b.0));
            candidates.truncate(1 + SWITCH_SEARCHES);
        }
        let mut best: Option<(f64, Vec<bool>, Vec<f64>)> = None;
        for (k, (_, on, first)) in candidates.into_iter().enumerate() {
            self.objective.set_pattern(&on, &command, self.params.delta, &mut lower, &mut upper);
            // Local searches: from the first start, and from every random start — in flat parts
            // of the landscape (a pump too slow to lift) only a start elsewhere finds the way
            // out; with many pumps in the present pattern only.
            let mut searches = vec![first];
            if !many || k == 0 {
                for _ in 0..self.params.random_starts {
                    searches.push(
                        lower.iter().zip(&upper).map(|(lo, hi)| lo + (hi - lo) * self.rng.random::<f64>()).collect(),
                    );
                }
            }
            for mut x in searches {
                let objective = &mut self.objective;
                let v = self.nlp.minimise(&mut |x, g| objective.value(x, g), &mut x, &lower, &upper);
                if best.as_ref().is_none_or(|b| v < b.0) {
                    best = Some((v, on.clone(), x));
                }
            }
        }
        // No plan of finite cost (an observation or a demand that is not a number): hold.
        let Some((_, on, plan)) = best.filter(|(v, ..)| v.is_finite()) else {
            return ControlOutput { actions: vec![Action::Hold; n] };
        };
        // Re-establish the winner's pattern to read its first move.
        self.objective.set_pattern(&on, &command, self.params.delta, &mut lower, &mut upper);
        let first = self.objective.commands(&plan, 0);
        self.on = on;
        self.plan = plan;
        self.command = Some(first.clone());
        ControlOutput { actions: first.into_iter().map(Action::Direct).collect() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{booster_at_rest, finite};

    #[test]
    fn a_canonical_pattern_runs_the_first_members_of_each_set() {
        let sets = vec![vec![0, 1, 2], vec![4, 3]];
        let mut on = vec![false, true, true, true, false, true];
        canonical(&mut on, &sets);
        assert_eq!(on, vec![true, true, false, false, true, true]);
    }

    /// Two periods of MPC on `net` from the observations `obs`, the agents `lost` out of reach
    /// from the second on: each lost agent's second command equals its first (it holds), and
    /// some agent still in reach moves.
    fn lost_agents_hold(net: &Network, agents: &Agents, surrogate: Surrogate, obs: &[Observation], lost: &[usize]) {
        let demands: Vec<f64> =
            agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.6 } else { 0.0 }).collect();
        let mut mpc = Mpc::new(net, agents, surrogate, MpcParams::default());
        let control = |mpc: &mut Mpc, time: f64| {
            mpc.control(&ControlInput { time, observations: obs, demands: &demands }, &mut agents::NoTransport).actions
        };
        let first = control(&mut mpc, 0.0);
        let mut out = vec![false; agents.len()];
        for &i in lost {
            out[i] = true;
        }
        mpc.set_lost(&out);
        // a lost valve's stale demand would ask for more flow: no longer counted
        let second = control(&mut mpc, 0.5);
        for &i in lost {
            assert_eq!(second[i], first[i], "{} holds", agents.list[i].id);
        }
        assert!((0..agents.len()).any(|i| !out[i] && second[i] != first[i]), "{first:?} → {second:?}");
        mpc.set_lost(&vec![false; agents.len()]);
        assert!(finite(&control(&mut mpc, 1.0)));
    }

    #[test]
    fn a_lost_agent_is_planned_at_its_last_command_on_the_booster_station_and_a_generated_building() {
        let (net, agents, obs, _) = booster_at_rest();
        let surrogate = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let (pump2, valve5) = (agents.index("pump2").unwrap(), agents.index("valve5").unwrap());
        lost_agents_hold(&net, &agents, surrogate, &obs, &[pump2, valve5]);
        let (net, agents, surrogate) = crate::testing::parallel_pair();
        let commands: Vec<f64> =
            agents.list.iter().map(|a| if a.kind == AgentKind::Pump { 0.8 } else { 0.5 }).collect();
        let obs = agents.observe_steady(&net, &commands).unwrap();
        let pump = agents.pumps().nth(1).unwrap();
        let valve = agents.valves().next().unwrap();
        lost_agents_hold(&net, &agents, surrogate, &obs, &[pump, valve]);
    }

    #[test]
    fn a_nan_observation_or_demand_gives_no_nan_command_and_leaves_no_nan_behind() {
        let (net, agents, obs, demands) = booster_at_rest();
        let surrogate = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let valve = agents.valves().next().unwrap();
        let mut mpc = Mpc::new(&net, &agents, surrogate, MpcParams::default());
        let control = |mpc: &mut Mpc, obs: &[Observation], demands: &[f64], time: f64| {
            mpc.control(&ControlInput { time, observations: obs, demands }, &mut agents::NoTransport).actions
        };
        let held = vec![Action::Hold; agents.len()];
        // Where a valve's setting is unknown at the start, no plan has a finite cost: hold.
        let mut blind = obs.clone();
        blind[valve].setting = f64::NAN;
        assert_eq!(control(&mut mpc, &blind, &demands, 0.0), held);
        let out = control(&mut mpc, &obs, &demands, 0.5);
        assert!(out.iter().all(|a| matches!(a, Action::Direct(x) if x.is_finite())), "{out:?}");
        // A demand that is not a number: hold, and the plan in force stays.
        let (plan, command) = (mpc.plan.clone(), mpc.command.clone());
        let mut unknown = demands.clone();
        unknown[valve] = f64::NAN;
        assert_eq!(control(&mut mpc, &obs, &unknown, 1.0), held);
        assert_eq!((&mpc.plan, &mpc.command), (&plan, &command));
        // A measurement that is not a number leaves that agent's offset as it was; a setting
        // that is not a number every offset (the model's prediction needs every setting).
        let bias = mpc.objective.bias.clone();
        let mut broken = obs.clone();
        broken[valve].flow = f64::NAN;
        let out = control(&mut mpc, &broken, &demands, 1.5);
        assert!(out.iter().all(|a| matches!(a, Action::Direct(x) if x.is_finite())), "{out:?}");
        assert!(mpc.objective.bias.iter().all(|b| b.is_finite()), "{:?}", mpc.objective.bias);
        assert_eq!(mpc.objective.bias[valve], bias[valve]);
        assert_ne!(mpc.objective.bias, bias, "the other offsets are filtered");
        let bias = mpc.objective.bias.clone();
        let mut broken = obs.clone();
        broken[0].setting = f64::NAN;
        let out = control(&mut mpc, &broken, &demands, 2.0);
        assert!(finite(&out), "{out:?}");
        assert_eq!(mpc.objective.bias, bias);
    }
}
