//! Cooperative distributed MPC (paper §2.3.1, after Stewart et al. and Pannocchia): every agent
//! optimises only its own plan u_i over the horizon, the others' held at the values it last
//! heard, all minimising the common objective V = Σ_i ρ_i Ĉ_i on the same surrogate.
//!
//! Each control step, agent by agent on what it knows (its *view*):
//! 1. its own offset d_i from its measurement, its own demand, its own command in force;
//! 2. `rounds` times: a local solve (a pump agent tries itself on and off), the proposals
//!    exchanged over the bus, then the Jacobi update u_j ← (1 − w) u_j + w u_j* with the
//!    longest of w = 1, ½, 1/A (A agents: Stewart's convex weights) that does not raise V —
//!    kept only then, the surrogate is not convex;
//! 3. a last local solve, whose first move the agent applies; then it sends its command, its
//!    shifted plan, its demand and its offset to every agent — the warm start of the next step.
//!
//! The pumps of a parallel set ([`crate::prediction::pump_sets`]) switch in the set's order
//! ([`Dmpc::switch_options`]), as MPC's patterns do ([`crate::mpc::canonical`]).
//!
//! With 0 rounds an agent answers the others' plans of the last step. Messages cut by a
//! partition leave the receiver with what it heard before.
//!
//! With a neighbourhood ([`Neighbourhood::Zones`], docs/mpc.md "Neighbourhood DMPC"), each
//! agent's V counts only the costs of its neighbourhood N(i) ([`zone_neighbourhoods`]: its
//! zone and the zones hydraulically adjacent), on the surrogate's outputs of N(i) alone
//! ([`learning::Surrogate::with_outputs`], one per distinct neighbourhood, shared), and it sends
//! its proposals and plans to N(i) only: per agent and round O(|N|) messages and an objective
//! whose cost does not grow with the plant. The others' commands stay in its view as it last
//! heard them (the start's, for an agent it never hears); its offset, filtered from its own
//! measurement, takes up what they move.
//!
//! With `release` on, a pump agent applies MPC's rule on measurements ([`crate::release`]) to
//! itself: at n_min with its measured rise below the least measured drop of the valves it
//! serves (each valve's plan message carries its measured drop and flow then), it stops, and
//! holds off until one of them is within δ of fully open and short of its demand. While held
//! off it reports itself as no supply (state −1, as a pump found out), so the valves behind it
//! plan with it stopped and their offsets learn the flows they get without it — the surrogate
//! predicts them 25 % low on the district's ring main (docs/families.md).

use std::collections::HashMap;
use std::sync::Arc;

use agents::{Action, AgentKind, Agents, Message, Observation, Topology, bus::decode_values, bus::encode_values};
use hydraulics::Network;
use learning::Surrogate;

use crate::agent_logic::{Agency, AgentLogic, Decision, Outgoing, Sensors};
use crate::detection::PumpWatch;
use crate::mpc::{MpcParams, command_from, filtered_offset, measured_output, shifted};
use crate::nlp::{Nlp, cost_or_infinity};
use crate::prediction::PlanObjective;
use crate::release::{Consumer, PumpRelease, supply_chains};

mod neighbourhood;

pub use neighbourhood::zone_neighbourhoods;

const PROPOSAL: &str = "proposal";
const PLAN: &str = "plan";
/// Cost differences below this count as none (the surrogate's flat regions are not exactly flat).
const FLAT: f64 = 1e-5;

/// DMPC's defaults: those of MPC, but SLSQP, which needs about 13 evaluations of V per local
/// solve against PANOC's 61 (docs/mpc.md).
pub fn default_params() -> MpcParams {
    MpcParams { solver: crate::nlp::NlpSolver::Slsqp, ..MpcParams::default() }
}

/// Whose costs a DMPC agent's objective counts, and whom it tells its proposals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Neighbourhood {
    /// Every agent's (the plant-wide V), all-to-all.
    Plant,
    /// The agents of the zones within `hops` steps of its own ([`zone_neighbourhoods`]).
    Zones { hops: usize },
}

impl Neighbourhood {
    /// What `dmpc` plans over unless told: plant-wide on a plant of at most
    /// [`PLANT_WIDE_ZONES_MAX`] zones (pumps with the valves they serve,
    /// `Agents::subsystems`), the zone and those next to it (`hops = 1`) on a larger one.
    pub fn for_plant(network: &Network, agents: &Agents) -> Neighbourhood {
        if agents.subsystems(network).len() <= PLANT_WIDE_ZONES_MAX {
            Neighbourhood::Plant
        } else {
            Neighbourhood::Zones { hops: 1 }
        }
    }
}

/// The most zones on which DMPC plans plant-wide by default. Measured (docs/mpc.md,
/// docs/scale.md): on a building of 4 zones of 3 valves from rest plant-wide DMPC costs 3.229
/// against 3.631 over neighbourhoods of one hop; from 5 zones of 4 on, a quiet 30-s run costs
/// less over neighbourhoods (7.118 against 8.345 at 25 agents, 8.612 against 14.333 at 50),
/// with a per-agent step that stays within 2× to 100 agents where plant-wide DMPC's grows 3.5×.
pub const PLANT_WIDE_ZONES_MAX: usize = 4;

/// What one agent believes about every agent (itself included).
#[derive(Debug, Clone, PartialEq)]
struct View {
    command: Vec<f64>,
    /// Increments, step-major (L × n).
    plan: Vec<f64>,
    on: Vec<bool>,
    /// The pumps found not to follow their commands, as each reports of itself.
    out: Vec<bool>,
    demands: Vec<f64>,
    bias: Vec<f64>,
    /// What each measured of itself as it last reported it, with `release` on (NaN where not heard).
    measured: Vec<Measured>,
    /// The control step each agent's command in force is from, as far as this agent knows
    /// (−1: the start's); relayed with a neighbourhood ([`DmpcAgent::relay`]).
    stamp: Vec<f64>,
}

/// What an agent measured at a control step: what the rule on measurements ([`crate::release`])
/// needs of a pump and of the valves it serves.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Measured {
    /// Pressure difference (bar): a pump's rise, a valve's drop.
    pressure_difference: f64,
    /// Flow (m³/h).
    flow: f64,
    /// Actual setting (relative): a valve's opening as the flow was measured.
    setting: f64,
}

impl Measured {
    const UNKNOWN: Measured = Measured { pressure_difference: f64::NAN, flow: f64::NAN, setting: f64::NAN };
}

/// Cooperative DMPC: one [`DmpcAgent`] per agent, composed over the bus.
pub type Dmpc = Agency<DmpcAgent>;

impl Agency<DmpcAgent> {
    /// DMPC's agents on `surrogate`, `rounds` rounds of proposals per control step, each on the
    /// plant-wide V.
    pub fn new(network: &Network, agents: &Agents, surrogate: Surrogate, params: MpcParams, rounds: usize) -> Self {
        Self::with_neighbourhood(network, agents, surrogate, params, rounds, Neighbourhood::Plant)
    }

    /// DMPC's agents, each on the V of its `neighbourhood` and exchanging with it.
    pub fn with_neighbourhood(
        network: &Network,
        agents: &Agents,
        surrogate: Surrogate,
        params: MpcParams,
        rounds: usize,
        neighbourhood: Neighbourhood,
    ) -> Self {
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let index: Arc<HashMap<String, usize>> = Arc::new(ids.iter().cloned().zip(0..).collect());
        let supply = supply_chains(network, agents);
        let (groups, hops) = match neighbourhood {
            Neighbourhood::Plant => (vec![(0..agents.len()).collect(); agents.len()], 0.0),
            Neighbourhood::Zones { hops } => (zone_neighbourhoods(network, agents, hops), hops as f64),
        };
        // One surrogate of a neighbourhood's outputs per distinct neighbourhood, shared.
        let mut models: HashMap<Vec<usize>, Surrogate> = HashMap::new();
        let logics = (0..agents.len())
            .map(|i| {
                let ids = (ids.clone(), index.clone());
                let model = match neighbourhood {
                    Neighbourhood::Plant => surrogate.clone(),
                    Neighbourhood::Zones { .. } => {
                        models.entry(groups[i].clone()).or_insert_with(|| surrogate.with_outputs(&groups[i])).clone()
                    }
                };
                let others = groups[i].iter().copied().filter(|&j| j != i).collect();
                let relay = neighbourhood != Neighbourhood::Plant;
                DmpcAgent::new(i, ids, (others, relay), supply[i].clone(), network, agents, model, &params, rounds)
            })
            .collect();
        let p = &params;
        let parameters = vec![
            ("rounds".into(), rounds as f64),
            // 0: the whole plant; h: the zones within h steps (the registry's parameter).
            ("neighbourhood".into(), hops),
            ("horizon".into(), p.horizon as f64),
            ("delta".into(), p.delta),
            ("offset_gain".into(), p.offset_gain),
            ("max_iterations".into(), p.max_iterations as f64),
        ];
        Agency::compose("dmpc", parameters, Topology::AllToAll, logics, vec![Vec::new(); agents.len()])
    }

    /// Solver iterations and evaluations of V per local solve since the last call, over all
    /// agents (diagnostics, docs/mpc.md).
    pub fn take_counts(&mut self) -> (f64, f64) {
        let (mut iterations, mut runs, mut evaluations) = (0, 0, 0);
        for a in self.logics_mut() {
            (iterations, runs, evaluations) =
                (iterations + a.nlp.iterations, runs + a.nlp.runs, evaluations + a.objective.evaluations);
            a.nlp.iterations = 0;
            a.nlp.runs = 0;
            a.objective.evaluations = 0;
        }
        let runs = runs.max(1) as f64;
        (iterations as f64 / runs, evaluations as f64 / runs)
    }
}

/// One DMPC agent: its own view of every agent, its own copy of the common objective and its
/// own solver; it learns of the others only from their `proposal` and `plan` messages.
pub struct DmpcAgent {
    /// Its index among the agents.
    i: usize,
    ids: Vec<String>,
    /// The agents it tells its proposals and plans (its neighbourhood but itself, ascending).
    neighbours: Vec<usize>,
    /// Each agent's index by its id: a lookup per message heard (n − 1 a round), where a search
    /// of `ids` made hearing O(n²) per agent.
    index: Arc<HashMap<String, usize>>,
    objective: PlanObjective,
    nlp: Nlp,
    params: MpcParams,
    rounds: usize,
    view: Option<View>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// For a valve, the pumps its water passes ([`supply_chains`]); none for a pump.
    supply: Vec<usize>,
    /// Whether it follows its command, for a pump, as it sees from its own command and speed;
    /// one that does not plans itself stopped ([`PumpWatch`]).
    watch: PumpWatch,
    /// With a neighbourhood: whether its plan messages relay what it knows of every agent's
    /// command in force and the step it is from, newest kept — how a command reaches the agents
    /// beyond its sender's neighbourhood (one zone further a step), without which they plan
    /// with the start's.
    relay: bool,
    /// Control steps so far.
    step: u64,
    /// This round's proposal: its on/off and the full plan vector with its own increments.
    proposal: Option<(bool, Vec<f64>)>,
    /// The rule on measurements, for a pump with `release` on ([`crate::release`]).
    release: Option<PumpRelease>,
}

impl DmpcAgent {
    #[allow(clippy::too_many_arguments)]
    fn new(
        i: usize,
        (ids, index): (Vec<String>, Arc<HashMap<String, usize>>),
        (neighbours, relay): (Vec<usize>, bool),
        supply: Vec<usize>,
        network: &Network,
        agents: &Agents,
        surrogate: Surrogate,
        params: &MpcParams,
        rounds: usize,
    ) -> Self {
        let size = agents.len() * params.horizon;
        let objective = PlanObjective::new(surrogate, network, agents, params.horizon);
        let release =
            (params.release && objective.kind(i) == AgentKind::Pump).then(|| PumpRelease::new(network, agents));
        DmpcAgent {
            i,
            ids,
            neighbours,
            relay,
            step: 0,
            index,
            watch: PumpWatch::new(&objective),
            objective,
            nlp: Nlp::new(params.solver, params.horizon, params.max_iterations),
            params: *params,
            rounds,
            view: None,
            lower: vec![0.0; size],
            upper: vec![0.0; size],
            supply,
            proposal: None,
            release,
        }
    }

    /// Set the objective up for `view`'s demands, offsets and commands, with the pump pattern `on`.
    fn configure(&mut self, view: &View, on: &[bool]) {
        self.objective.demands.copy_from_slice(&view.demands);
        self.objective.bias.copy_from_slice(&view.bias);
        self.objective.set_pattern(on, &view.command, self.params.delta, &mut self.lower, &mut self.upper);
    }

    /// The common objective of the plans in `view` (∞ where it is not finite).
    fn value(&mut self, view: &View) -> f64 {
        self.configure(view, &view.on);
        cost_or_infinity(self.objective.value(&view.plan, None))
    }

    /// Its best plan against the others in `view`: (its on/off, the full plan vector with its
    /// own increments replaced).
    fn local_solve(&mut self, view: &View) -> (bool, Vec<f64>) {
        let (i, n) = (self.i, self.ids.len());
        let options = match self.objective.kind(i) {
            AgentKind::Pump if view.out[i] => vec![false],
            AgentKind::Pump => self.switch_options(view),
            AgentKind::Valve => vec![true],
        };
        let mut best: Option<(f64, bool, Vec<f64>)> = None;
        for &own in &options {
            let mut on = view.on.clone();
            on[i] = own;
            // A valve behind a stopped pump has no flow whatever its opening: its cost is flat
            // (up to the surrogate's noise), and it would give that pump no reason to start — a
            // deadlock no agent could break alone. It plans as if its pumps ran (at their
            // commands, or n_min): it anticipates, and the pump then sees what starting gains.
            // A pump that reports itself found out ([`PumpWatch`], the `out` of its messages) is no
            // supply: planned as running, it let the valves behind a tripped pump plan for water
            // that does not come (docs/scenarios.md).
            for &p in self.supply.iter().filter(|&&p| !view.out[p]) {
                on[p] = true;
            }
            self.configure(view, &on);
            // Starts: the plan, holding the command, and moving up as fast as it may. The local
            // search runs from the best. A valve that can open at no cost opens (the last
            // start): where its pump cannot lift, the cost is flat in its opening, and a closed
            // valve would leave the pump no reason to speed up — a deadlock no agent could break
            // alone. A running pump below the lift threshold of an open valve sits on the same
            // flat (up to the surrogate's noise); moving up shows it what lifting gains.
            let valve = self.objective.kind(i) == AgentKind::Valve;
            // Every evaluation below moves only its own increments: the others' are held.
            self.objective.hold_others(i, &view.plan);
            let horizon = self.params.horizon;
            let own_index = |j: usize| j * n + i;
            let mut starts = vec![own_of(&view.plan, i, n), vec![0.0; horizon]];
            if own {
                starts.push(vec![self.params.delta; horizon]);
            }
            let mut chosen: Option<(f64, Vec<f64>)> = None;
            for (s, x) in starts.into_iter().enumerate() {
                let v = cost_or_infinity(self.objective.value_along(&x, None));
                let opening = valve && s == 2;
                if chosen.as_ref().is_none_or(|c| if opening { v <= c.0 + FLAT } else { v < c.0 }) {
                    chosen = Some((v, x));
                }
            }
            let Some((_, mut x)) = chosen else { continue };
            // The search is over the agent's own L increments only; the others' stay in `plan`.
            let lower: Vec<f64> = (0..horizon).map(|j| self.lower[own_index(j)]).collect();
            let upper: Vec<f64> = (0..horizon).map(|j| self.upper[own_index(j)]).collect();
            let objective = &mut self.objective;
            let v = self.nlp.minimise(&mut |x, g| objective.value_along(x, g), &mut x, &lower, &upper);
            let mut plan = view.plan.clone();
            for (j, &xj) in x.iter().enumerate() {
                plan[own_index(j)] = xj;
            }
            if best.as_ref().is_none_or(|b| v < b.0) {
                best = Some((v, own, plan));
            }
        }
        let (_, own, x) = best.unwrap_or((f64::INFINITY, view.on[i], view.plan.clone()));
        (own, x)
    }

    /// Whether it is a pump held off by the rule on measurements ([`crate::release`]; never
    /// without `release`): its command in force and measured rise, its valves' measured drops,
    /// flows and openings and their demands, as they last reported them.
    fn held_off(&mut self, view: &View) -> bool {
        let (i, delta) = (self.i, self.params.delta);
        let Some(release) = self.release.as_mut() else { return false };
        let consumers: Vec<Consumer> = release
            .served(i)
            .iter()
            .map(|&v| Consumer {
                drop: view.measured[v].pressure_difference,
                opening: view.measured[v].setting,
                flow: view.measured[v].flow,
                demand: view.demands[v],
            })
            .collect();
        let state = (view.command[i], self.objective.speed_min(i), view.measured[i].pressure_difference);
        release.hold_off(i, view.command[i] > 0.0, state, &consumers, delta)
    }

    /// Its on/off options in `view`, for a pump: of a parallel set
    /// ([`crate::prediction::pump_sets`]), the members run in the set's order, so a member may
    /// run only where the one before it runs and stop only where the one after it is stopped —
    /// which identical pump carries the flow is never the surrogate's error's choice; and a
    /// stopped member may start only where the set's staging allows another
    /// ([`PlanObjective::may_start_another`]: every running member before it within δ of n_max,
    /// as the view knows their commands). Both where the view breaks the order (a start from the
    /// plant's state).
    fn switch_options(&self, view: &View) -> Vec<bool> {
        let i = self.i;
        let Some(set) = self.objective.sets().iter().find(|set| set.contains(&i)) else {
            return vec![true, false];
        };
        let k = set.iter().position(|&p| p == i).unwrap_or(0);
        // The members before it, which run where the order holds.
        let running = set[..k].iter().copied().filter(|&p| view.on[p]);
        let may_start = view.on[i] || self.objective.may_start_another(running, &view.command, self.params.delta);
        let may_run = (k == 0 || view.on[set[k - 1]]) && may_start;
        let may_stop = k + 1 == set.len() || !view.on[set[k + 1]];
        match (may_run, may_stop) {
            (true, false) => vec![true],
            (false, true) => vec![false],
            _ => vec![true, false],
        }
    }

    fn payload(&self, view: &View) -> Vec<u8> {
        let (i, n) = (self.i, self.ids.len());
        // Its state: 1 running, 0 stopped, −1 found out (a pump that does not follow its command).
        let state = if view.out[i] { -1.0 } else { f64::from(u8::from(view.on[i])) };
        let mut v = vec![state, view.command[i], view.demands[i], view.bias[i]];
        if self.params.release {
            let m = view.measured[i];
            v.extend([m.pressure_difference, m.flow, m.setting]);
        }
        v.extend((0..self.params.horizon).map(|j| view.plan[j * n + i]));
        encode_values(&v)
    }

    /// A plan message's payload: its own part, and with [`DmpcAgent::relay`] every agent's
    /// command in force and stamp as it knows them (2n numbers more).
    fn plan_payload(&self, view: &View) -> Vec<u8> {
        let mut payload = self.payload(view);
        if self.relay {
            let known = view.command.iter().zip(&view.stamp).flat_map(|(&u, &t)| [u, t]);
            payload.extend(encode_values(&known.collect::<Vec<f64>>()));
        }
        payload
    }

    /// Read the messages of `inbox` into `view` (`topic` only; a message with a number that is
    /// not finite is ignored).
    fn hear(&self, view: &mut View, topic: &str, inbox: &[Message]) {
        let n = self.ids.len();
        for m in inbox {
            let (Some(j), Some(v)) = (self.index.get(&m.from).copied(), decode_values(&m.payload)) else {
                continue;
            };
            let extra = if self.params.release { 3 } else { 0 };
            let own = 4 + extra + self.params.horizon;
            let relayed = if self.relay && topic == PLAN { 2 * n } else { 0 };
            if m.topic != topic || v.len() != own + relayed || j == self.i || !v[..own].iter().all(|x| x.is_finite()) {
                continue;
            }
            // Commands it relays, newer than those known (its own first): kept where finite.
            for (k, pair) in v[own..].chunks_exact(2).enumerate() {
                if k != self.i && pair[0].is_finite() && pair[1] > view.stamp[k] {
                    (view.command[k], view.stamp[k]) = (pair[0], pair[1]);
                    if self.objective.kind(k) == AgentKind::Pump && !self.neighbours.contains(&k) {
                        view.on[k] = pair[0] > 0.0;
                    }
                }
            }
            view.on[j] = v[0] > 0.0;
            view.out[j] = v[0] < 0.0;
            view.command[j] = v[1];
            view.demands[j] = v[2];
            view.bias[j] = v[3];
            if extra > 0 {
                view.measured[j] = Measured { pressure_difference: v[4], flow: v[5], setting: v[6] };
            }
            for step in 0..self.params.horizon {
                view.plan[step * n + j] = v[4 + extra + step];
            }
        }
    }

    /// `payload`, sent to its neighbours (every other agent on the plant-wide V).
    fn broadcast(&self, payload: Vec<u8>, topic: &str) -> Vec<Outgoing> {
        let to = |j: usize| Outgoing { to: self.ids[j].clone(), topic: topic.into(), payload: payload.clone() };
        self.neighbours.iter().map(|&j| to(j)).collect()
    }

    /// Its view; the first is made from the start's settings (every agent's, common to all).
    fn view_or_start(&mut self, start: &[f64]) -> View {
        self.view.take().unwrap_or_else(|| {
            let (n, size) = (self.ids.len(), self.ids.len() * self.params.horizon);
            let command: Vec<f64> =
                (0..n).map(|j| start.get(j).map_or(f64::NAN, |&s| command_from(&self.objective, j, s))).collect();
            let on = command
                .iter()
                .enumerate()
                .map(|(j, &u)| self.objective.kind(j) != AgentKind::Pump || u > 0.0)
                .collect();
            View {
                command,
                plan: vec![0.0; size],
                on,
                out: vec![false; n],
                demands: vec![0.0; n],
                bias: vec![0.0; n],
                measured: vec![Measured::UNKNOWN; n],
                stamp: vec![-1.0; n],
            }
        })
    }
}

impl AgentLogic for DmpcAgent {
    fn id(&self) -> &str {
        &self.ids[self.i]
    }

    fn rounds(&self) -> usize {
        self.rounds
    }

    /// 1. What it knows of itself, and the last step's plans of the others.
    fn observe(&mut self, sensors: &Sensors, inbox: &[Message]) {
        let i = self.i;
        let mut view = self.view_or_start(&sensors.start_settings);
        self.watch.update_agent(sensors.time, i, view.command[i], &sensors.observation);
        let measured = measured_output(&self.objective, i, &sensors.observation);
        self.hear(&mut view, PLAN, inbox);
        let o = &sensors.observation;
        view.measured[i] = Measured { pressure_difference: o.pressure_difference, flow: o.flow, setting: o.setting };
        view.out[i] = self.watch.is_out(i) || self.held_off(&view);
        if !view.command[i].is_finite() {
            // not known before (an observed setting that was not a number): as observed now
            view.command[i] = command_from(&self.objective, i, sensors.observation.setting);
        }
        view.demands[i] = sensors.demand;
        update_own_offset(&mut self.objective, &mut view, i, &sensors.observation, measured, self.params.offset_gain);
        self.view = Some(view);
    }

    /// 2. A round: its local solve, proposed to every agent.
    fn propose(&mut self, _round: usize) -> Vec<Outgoing> {
        let Some(view) = self.view.clone() else { return Vec::new() };
        let (on, plan) = self.local_solve(&view);
        let (i, n) = (self.i, self.ids.len());
        let mut mine = view;
        mine.on[i] = on;
        copy_own(&mut mine.plan, &plan, i, n);
        let outgoing = self.broadcast(self.payload(&mine), PROPOSAL);
        self.proposal = Some((on, plan));
        outgoing
    }

    /// 2. The others' proposals, and the Jacobi step towards them.
    fn receive(&mut self, _round: usize, inbox: &[Message]) {
        let (Some(mut view), Some((on, plan))) = (self.view.take(), self.proposal.take()) else { return };
        let (i, n) = (self.i, self.ids.len());
        let size = n * self.params.horizon;
        // Stewart's convex weight 1/A, A the agents that share the objective.
        let w = 1.0 / (self.neighbours.len() + 1) as f64;
        let mut heard = view.clone();
        heard.on[i] = on;
        copy_own(&mut heard.plan, &plan, i, n);
        self.hear(&mut heard, PROPOSAL, inbox);
        // What the proposals report of their senders now — demand, offset, command in
        // force, found out — is the agent's knowledge from here on, whatever it makes of their plans.
        (view.demands, view.bias, view.command) = (heard.demands.clone(), heard.bias.clone(), heard.command.clone());
        view.out.clone_from(&heard.out);
        view.measured.clone_from(&heard.measured);
        // Jacobi step towards every proposal, the longest of w = 1, ½, 1/A that does not
        // raise the common cost (none if all do).
        let now = self.value(&view);
        for step in [1.0, 0.5, w] {
            let mut next = view.clone();
            for k in 0..size {
                next.plan[k] = (1.0 - step) * view.plan[k] + step * heard.plan[k];
            }
            next.on = heard.on.clone();
            let value = self.value(&next);
            if value.is_finite() && value <= now {
                view = next;
                break;
            }
        }
        self.view = Some(view);
    }

    /// 3. Its last answer, applied; its new state sent to all.
    fn decide(&mut self) -> Decision {
        let Some(view) = self.view.take() else { return Decision { action: Action::Hold, outgoing: Vec::new() } };
        let (i, n) = (self.i, self.ids.len());
        let (on, plan) = self.local_solve(&view);
        let mut on_all = view.on.clone();
        on_all[i] = on;
        self.configure(&view, &on_all);
        let u = self.objective.commands(&plan, 0)[i];
        let mut v = view.clone();
        // Where the agent does not know its own command (an observed setting that is not a
        // number), it holds.
        let action = if u.is_finite() {
            v.on[i] = on;
            v.command[i] = u;
            let mut own = view.plan.clone();
            copy_own(&mut own, &shifted(&plan, n), i, n);
            v.plan = own;
            v.stamp[i] = self.step as f64;
            Action::Direct(u)
        } else {
            Action::Hold
        };
        let outgoing = self.broadcast(self.plan_payload(&v), PLAN);
        self.step += 1;
        self.view = Some(v);
        Decision { action, outgoing }
    }
}

/// Agent i's increments of `plan` (n agents, step-major).
fn own_of(plan: &[f64], i: usize, n: usize) -> Vec<f64> {
    plan.iter().skip(i).step_by(n).copied().collect()
}

/// Copy agent i's increments of `from` into `to`.
fn copy_own(to: &mut [f64], from: &[f64], i: usize, n: usize) {
    for j in 0..to.len() / n {
        to[j * n + i] = from[j * n + i];
    }
}

/// d_i ← (1 − β) d_i + β (y_i − g_i(u)), u: the agent's own actual setting and the others'
/// commands as it knows them.
fn update_own_offset(
    objective: &mut PlanObjective,
    view: &mut View,
    i: usize,
    observation: &Observation,
    measured: f64,
    beta: f64,
) {
    let stopped = objective.kind(i) == AgentKind::Pump && observation.setting <= 0.0;
    if beta <= 0.0 || stopped {
        return;
    }
    let mut u = view.command.clone();
    u[i] = observation.setting;
    let predicted = objective.predict_agent(&u, i);
    view.bias[i] = filtered_offset(view.bias[i], beta, measured, predicted);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{booster_at_rest, finite};
    use crate::{ControlInput, Controller};

    #[test]
    fn dmpc_plans_plant_wide_on_small_plants_and_over_neighbourhoods_on_larger_ones() {
        use hydraulics::generate::{BuildingSpec, building};
        let weights = agents::CostWeights::default();
        let on = |net: &Network| Neighbourhood::for_plant(net, &Agents::from_network(net, &weights));
        assert_eq!(on(&hydraulics::booster_station()), Neighbourhood::Plant);
        assert_eq!(on(&building(&BuildingSpec::new(4, 3, 1)).unwrap()), Neighbourhood::Plant);
        assert_eq!(on(&building(&BuildingSpec::new(2, 3, 2)).unwrap()), Neighbourhood::Plant);
        assert_eq!(on(&building(&BuildingSpec::new(5, 4, 1)).unwrap()), Neighbourhood::Zones { hops: 1 });
    }

    #[test]
    fn the_pumps_of_a_parallel_set_switch_in_the_sets_order() {
        let (net, agents, surrogate) = crate::testing::parallel_pair();
        let dmpc = Dmpc::new(&net, &agents, surrogate, default_params(), 1);
        let n = agents.len();
        let view = |first: bool, second: bool| View {
            command: vec![0.0; n],
            plan: vec![0.0; n * 3],
            on: vec![first, second, true, true],
            out: vec![false; n],
            demands: vec![0.0; n],
            bias: vec![0.0; n],
            measured: vec![Measured::UNKNOWN; n],
            stamp: vec![-1.0; n],
        };
        // Both running: the first may not stop while the second runs; the second may.
        assert_eq!(dmpc.logics()[0].switch_options(&view(true, true)), vec![true]);
        assert_eq!(dmpc.logics()[1].switch_options(&view(true, true)), vec![true, false]);
        // Only the first: it may stop; the second may start only once the first runs within δ
        // of n_max (staging).
        assert_eq!(dmpc.logics()[0].switch_options(&view(true, false)), vec![true, false]);
        assert_eq!(dmpc.logics()[1].switch_options(&view(true, false)), vec![false]);
        let mut fast = view(true, false);
        fast.command[0] = 0.95;
        assert_eq!(dmpc.logics()[1].switch_options(&fast), vec![true, false]);
        fast.command[0] = 0.85;
        assert_eq!(dmpc.logics()[1].switch_options(&fast), vec![false]);
        // Both stopped: the second may not start before the first.
        assert_eq!(dmpc.logics()[1].switch_options(&view(false, false)), vec![false]);
        // Out of order (the second alone): each is put back in order.
        assert_eq!(dmpc.logics()[0].switch_options(&view(false, true)), vec![true]);
        assert_eq!(dmpc.logics()[1].switch_options(&view(false, true)), vec![false]);
        // A pump of no set has both.
        let (booster, booster_agents, ..) = booster_at_rest();
        let single = Dmpc::new(
            &booster,
            &booster_agents,
            Surrogate::shipped(&booster.name).unwrap().expect("shipped surrogate"),
            default_params(),
            1,
        );
        let m = booster_agents.len();
        let all_on = View {
            command: vec![0.0; m],
            plan: vec![0.0; m * 3],
            on: vec![true; m],
            out: vec![false; m],
            demands: vec![0.0; m],
            bias: vec![0.0; m],
            measured: vec![Measured::UNKNOWN; m],
            stamp: vec![-1.0; m],
        };
        assert_eq!(single.logics()[0].switch_options(&all_on), vec![true, false]);
    }

    #[test]
    fn with_release_a_pump_at_n_min_whose_head_its_valves_throttle_away_holds_off_until_one_needs_head() {
        let (net, agents, ..) = booster_at_rest();
        let surrogate = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let params = MpcParams { release: true, ..default_params() };
        let mut dmpc = Dmpc::new(&net, &agents, surrogate, params, 1);
        let n = agents.len();
        let pump = agents.list.iter().position(|a| a.kind == AgentKind::Pump).unwrap();
        let agent = &mut dmpc.logics_mut()[pump];
        let served = agent.release.as_ref().unwrap().served(pump).to_vec();
        assert!(!served.is_empty());
        let n_min = agent.objective.speed_min(pump);
        let mut view = View {
            command: vec![0.5; n],
            plan: vec![0.0; n * params.horizon],
            on: vec![true; n],
            out: vec![false; n],
            demands: vec![1.0; n],
            bias: vec![0.0; n],
            measured: vec![Measured { pressure_difference: 0.3, flow: 1.0, setting: 0.5 }; n],
            stamp: vec![-1.0; n],
        };
        view.command[pump] = n_min;
        view.measured[pump].pressure_difference = 0.2;
        // At n_min, adding 0.2 bar where every valve it serves throttles 0.3: held off.
        assert!(agent.held_off(&view));
        // Stopped, its valves still with head to spare: it stays off.
        view.command[pump] = 0.0;
        assert!(agent.held_off(&view));
        // One valve within δ of fully open and short of its demand: free again.
        view.measured[served[0]] = Measured { pressure_difference: 0.01, flow: 0.8, setting: 0.95 };
        assert!(!agent.held_off(&view));
        // Running above n_min: never held off.
        view.command[pump] = n_min + 0.1;
        view.measured[served[0]] = Measured { pressure_difference: 0.3, flow: 1.0, setting: 0.5 };
        assert!(!agent.held_off(&view));
        // Its messages carry its own measurements (rise, flow, speed): 4 + 3 + L numbers.
        let numbers = decode_values(&agent.payload(&view)).unwrap();
        assert_eq!(numbers.len(), 7 + params.horizon);
        assert_eq!(&numbers[4..7], &[0.2, 1.0, 0.5]);
    }

    /// `steps` control steps of `dmpc` on `net` from its steady state at pumps 0.8, valves half
    /// open, demand 0.4 m³/h at every valve: the actions of each and the messages sent.
    fn steps_of(dmpc: &mut Dmpc, net: &Network, agents: &Agents, steps: usize) -> (Vec<Vec<Action>>, u64) {
        let commands: Vec<f64> =
            agents.list.iter().map(|a| if a.kind == AgentKind::Pump { 0.8 } else { 0.5 }).collect();
        let obs = agents.observe_steady(net, &commands).expect("at rest");
        let demands: Vec<f64> =
            agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.4 } else { 0.0 }).collect();
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let mut bus = agents::Bus::new(&ids, Topology::AllToAll, &[], 0).unwrap();
        let actions = (0..steps)
            .map(|k| {
                let time = 0.5 * k as f64;
                bus.set_time(time);
                dmpc.control(&ControlInput { time, observations: &obs, demands: &demands }, &mut bus).actions
            })
            .collect();
        (actions, bus.stats().messages())
    }

    #[test]
    fn on_the_booster_station_the_neighbourhood_of_one_zone_step_is_the_plant_wide_dmpc() {
        // Its two zones meet: every neighbourhood is the plant, so the same actions to the bit.
        let (net, agents) = agents::booster_station();
        let surrogate = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let mut plant = Dmpc::new(&net, &agents, surrogate.clone(), default_params(), 2);
        let zones = Neighbourhood::Zones { hops: 1 };
        let mut local = Dmpc::with_neighbourhood(&net, &agents, surrogate, default_params(), 2, zones);
        let (a, messages) = steps_of(&mut plant, &net, &agents, 3);
        assert_eq!((a.clone(), messages), steps_of(&mut local, &net, &agents, 3));
        // 7 agents, 6 others each, 2 rounds and the plans, 3 steps.
        assert_eq!(messages, 7 * 6 * 3 * 3);
        assert!(a.iter().flatten().all(|x| matches!(x, Action::Direct(u) if u.is_finite())), "{a:?}");
    }

    #[test]
    fn on_a_building_the_messages_per_step_grow_with_the_agents_and_the_commands_stay_in_range() {
        // Buildings of 4 and 8 zones of 3 valves (16 and 32 agents), a tiny surrogate each.
        let mut per_step = Vec::new();
        for zones in [4, 8] {
            let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(zones, 3, 1)).unwrap();
            let agents = Agents::from_network(&net, &agents::CostWeights::default());
            let sampling = learning::Sampling { samples: 300, seed: 5, ..learning::Sampling::default() };
            let options = learning::TrainOptions { hidden: vec![8], epochs: 2, seed: 5, ..Default::default() };
            let surrogate = Surrogate::fit(&net, &agents, &sampling, &options, &mut |_, _| {}).unwrap();
            let zones_rule = Neighbourhood::Zones { hops: 1 };
            let mut dmpc = Dmpc::with_neighbourhood(&net, &agents, surrogate, default_params(), 2, zones_rule);
            let (actions, messages) = steps_of(&mut dmpc, &net, &agents, 2);
            // Each agent tells the others of its zone and of the zones below and above (4 agents
            // a zone): 7 in an end zone, 11 in the others; 2 rounds and the plans a step.
            let told = 4 * (7 + 7 + 11 * (zones - 2)) as u64;
            assert_eq!(messages, 2 * 3 * told, "{zones} zones");
            per_step.push(messages as f64 / 2.0);
            let ranges = learning::dataset::command_ranges(&net, &agents);
            for (i, a) in actions.iter().flatten().enumerate() {
                let Action::Direct(u) = *a else { panic!("agent {i}: {a:?}") };
                let (lo, hi) = ranges[i % agents.len()];
                assert!(u == 0.0 || (lo - 1e-9..=hi + 1e-9).contains(&u), "agent {i}: {u} outside [{lo}, {hi}]");
                // From the steady state at 0.8 / 0.5, one step: within δ (a pump may stop).
                let start = if agents.list[i % agents.len()].kind == AgentKind::Pump { 0.8 } else { 0.5 };
                assert!(
                    i >= agents.len() || u == 0.0 || (u - start).abs() <= default_params().delta + 1e-9,
                    "agent {i}: {u}"
                );
            }
        }
        // Twice the agents: 320 / 144 = 2.22 times the messages (the two end zones tell fewer
        // than the rest), not the 4 times of all-to-all.
        assert!((per_step[1] / per_step[0] - 320.0 / 144.0).abs() < 1e-9, "{per_step:?}");
    }

    #[test]
    fn a_nan_observation_or_demand_gives_no_nan_command_and_leaves_no_nan_behind() {
        let (net, agents, obs, demands) = booster_at_rest();
        let surrogate = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let mut bus = agents::Bus::new(&ids, Topology::AllToAll, &[], 0).unwrap();
        let mut dmpc = Dmpc::new(&net, &agents, surrogate, default_params(), 1);
        let mut control = |dmpc: &mut Dmpc, obs: &[Observation], demands: &[f64], time: f64| {
            bus.set_time(time);
            dmpc.control(&ControlInput { time, observations: obs, demands }, &mut bus).actions
        };
        let valve = agents.valves().next().unwrap();
        let all_direct = |out: &[Action]| out.iter().all(|a| matches!(a, Action::Direct(x) if x.is_finite()));
        // A valve that does not know its setting at the start holds; the others act.
        let mut blind = obs.clone();
        blind[valve].setting = f64::NAN;
        let out = control(&mut dmpc, &blind, &demands, 0.0);
        assert!(finite(&out), "{out:?}");
        assert_eq!(out[valve], Action::Hold);
        assert!(out.iter().enumerate().all(|(i, a)| i == valve || matches!(a, Action::Direct(_))), "{out:?}");
        let out = control(&mut dmpc, &obs, &demands, 0.5);
        assert!(all_direct(&out), "{out:?}");
        // A demand that is not a number, a measurement and a setting that are not: no NaN
        // command, and every view as finite as before.
        let mut unknown = demands.clone();
        unknown[valve] = f64::NAN;
        let mut broken = obs.clone();
        broken[valve].flow = f64::NAN;
        broken[0].setting = f64::NAN;
        for (k, (o, d)) in [(&obs, &unknown), (&broken, &demands)].into_iter().enumerate() {
            let out = control(&mut dmpc, o, d, 1.0 + 0.5 * k as f64);
            assert!(finite(&out), "{out:?}");
        }
        let views = dmpc.logics().iter().map(|a| a.view.as_ref().unwrap());
        for (i, v) in views.enumerate() {
            let numbers = v.command.iter().chain(&v.plan).chain(&v.bias);
            assert!(numbers.copied().all(f64::is_finite), "agent {i}: {v:?}");
        }
        assert!(all_direct(&control(&mut dmpc, &obs, &demands, 2.0)));
    }
}
