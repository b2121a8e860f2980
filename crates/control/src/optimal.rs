//! The optimal benchmark (new, not in the paper): every control period, the steady state that
//! minimises the global cost Σ c_i for the present demands, on the exact hydraulic model — over
//! the on/off patterns of the pumps, from more than one start each. It is the floor against which the
//! other controllers are measured: no controller acting through the same actuators can do better
//! in steady state.
//!
//! As a controller of the dynamic plant ([`Optimal::reaching`], what `optimal` in the registry
//! is) it seeks that optimum among the settings the actuators can reach by the next sample of the
//! cost — each actuator's first-order lag and rate limit bound what one period can do — and
//! commands what gets them there (a lag is led by its command). A jump to the steady optimum from
//! far away would be paid for in every sample the actuators take to follow: from the file's
//! settings (pumps at full speed, valves shut) it opens the valves at once while the pumps still
//! run fast ([`Optimal::new`], the steady benchmark, does this).
//!
//! For a pattern, the cost is a sum of squares, Σ r_i² with r = √λ_valve (Q_i − Q_demand,i) for
//! valves and √λ_pump (P − P_min)/P_max for running pumps, over a box of settings (n ∈ [n_min,
//! n_max] for the pumps on, v ∈ [0, 1], or what the actuators reach); it is minimised by a
//! projected Levenberg–Marquardt method with a forward-difference Jacobian, each residual one
//! steady solve (warm-started), the variables at a bound that the descent pushes against held
//! for the iteration. Hand-written: the problem is 7 variables and small, and a dense 7 × 7 solve
//! per step is all it needs.
//!
//! Where a surrogate of the plant is at hand, its optimum for each pattern (smooth, so found by a
//! gradient method where the exact model has flat parts — a pump too slow to lift gives no
//! gradient at all) is one more start of the exact search; the result is still the exact model's.
//!
//! Each pattern is searched on its own copy of the model, warm-started from its own last
//! solution (not from whatever the pattern before it left), so the patterns are independent of
//! the order they are searched in; they are searched one after another. A pattern's search is
//! made when the pattern is first searched and dropped after a period that does not search it,
//! so memory follows the patterns searched, not 2^P.
//!
//! **Which patterns** ([`PatternSearch`]). P pumps have 2^P on/off patterns, each one search.
//! The default, [`PatternSearch::Reduced`], searches fewer with the same result:
//! - pumps between the same two nodes with equal curves and cost parameters (a parallel set)
//!   are interchangeable, so a pattern is how many of each set run (the first of the set):
//!   ∏ (K_s + 1) patterns instead of 2^P, 27 instead of 64 for three zones of two pumps. The
//!   k-th running pump of a set starts from the k-th pump's start points, so patterns that
//!   differ only by which pumps of a set run are the same search;
//! - where no reservoir's head reaches any outlet (a break tank below every consumer), water
//!   reaches a valve only through a running pump (or one still spinning down), so a pattern that
//!   leaves valves with no running pump ahead of them costs at least Σ λ d² of their demands —
//!   a bound with no search — and is not searched where that is no less than the best pattern
//!   found. Last period's pattern (at first, every pump running) is searched first, then the
//!   others by that bound.
//!
//! Up to [`ENUMERATED_PATTERNS`] = 64 reduced patterns (every plant of up to 6 pumps) every one
//! is considered, and the result is the exhaustive enumeration's ([`PatternSearch::Exhaustive`])
//! wherever each pattern's search finds that pattern's optimum — the assumption the enumeration
//! makes too. Beyond 64, a one-switch descent ([`PatternSearch::Descent`]) from last period's
//! pattern: the cheapest of the patterns with one pump more or fewer in one set, while it is
//! cheaper, at most one round (2 S searches for S sets) per pump: a local optimum among the
//! patterns, not necessarily the global one. Measured against the exhaustive enumeration on
//! plants of 1 … 6 pumps, 20 demand vectors each (control/tests/optimal_exhaustive.rs and
//! docs/mpc.md): the reduced search equals it within 10⁻⁹ in every case, and so does the
//! descent there.
//!
//! **A pump that does not follow its command** (a trip, a lock-out: [`PumpWatch`], the detection
//! MPC and DMPC use) is held off by the controller ([`Optimal::reaching`]) in every pattern
//! searched until the watch retries it: it plans on the exact model of the plant it measures,
//! without that pump.
//!
//! With M action levels (`levels = M`, the MADRL agents' discrete action set, paper Eq. 8) the
//! benchmark is the best command on that grid instead: the commands that reach each pattern's
//! continuous optimum rounded to the nearest levels, then improved one agent at a time (each
//! agent takes the level that lowers the exact cost most, until no single change does), every
//! grid command scored at the settings it reaches — a local optimum of the grid, the floor a
//! discrete policy is measured against.

use std::collections::HashMap;

use agents::{Action, AgentKind, Agents, pump_cost, valve_cost};
use hydraulics::{HydraulicState, LinkKind, Network, NodeKind, Solver};

use learning::env::actions::ActionLevels;

use crate::detection::PumpWatch;
use crate::nlp::{Nlp, NlpSolver, cost_or_infinity};
use crate::prediction::{PlanObjective, pump_sets};
use crate::{ControlInput, ControlOutput, Controller};

/// How the benchmark searches the pumps' on/off patterns (the module doc gives each method and
/// what it guarantees).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PatternSearch {
    /// Every one of the 2^P patterns, each pump on its own: the reference the others are
    /// measured against (control/tests/optimal_exhaustive.rs).
    Exhaustive,
    /// The patterns up to the symmetry of parallel sets, those that a consumer left dry rules
    /// out unsearched; beyond [`ENUMERATED_PATTERNS`] of them, [`PatternSearch::Descent`].
    #[default]
    Reduced,
    /// One-switch descent from last period's pattern: one pump more or fewer in one set while
    /// that is cheaper.
    Descent,
}

/// The optimal benchmark controller.
pub struct Optimal {
    network: Network,
    agents: Agents,
    surrogate: Option<learning::Surrogate>,
    /// The search of each pattern (the pumps it holds off) used last period or this one, each
    /// with its own exact model warm-started from its own last solution; made on first use and
    /// dropped when a period does not use it, so that memory follows what the search visits.
    searches: HashMap<Vec<bool>, Search>,
    /// The exact model with every pump as commanded: the global cost and the actuators' reach.
    evaluator: Search,
    /// The pump sets (agent indices), upstream first: pumps between the same two nodes with
    /// equal curves and cost parameters, interchangeable.
    sets: Vec<Vec<usize>>,
    /// Whether any reservoir's head (m) reaches the lowest outlet: then water may flow to a
    /// consumer without a pump, and no pattern leaves a consumer dry for sure.
    passive_supply: bool,
    method: PatternSearch,
    /// Control periods so far.
    step: u64,
    /// This period's box, where the actuators' reach sets it.
    period: Option<PeriodBox>,
    /// The best command vector found last period (warm start), and how many pumps of each set
    /// ran in it.
    last: Vec<f64>,
    last_counts: Option<Vec<usize>>,
    /// Steady solves of the last period.
    pub evaluations: usize,
    /// Patterns searched in the last period.
    pub patterns_searched: usize,
    /// The discrete action set the optimum is restricted to, if any.
    levels: Option<ActionLevels>,
    /// The actuators' reach in one control period, if the optimum is sought among the settings
    /// they can reach by the next sample (the controller); `None`: among all settings (the
    /// steady optimum).
    reach: Option<Reach>,
    /// Which pumps follow their commands; one that does not is held off.
    watch: PumpWatch,
    /// The commands in force (none before the first period).
    commanded: Option<Vec<f64>>,
}

/// The settings the actuators reach this period: each agent's box, and the speed each pump
/// held off spins down to (0 for a valve).
struct PeriodBox {
    bounds: Vec<(f64, f64)>,
    parked: Vec<f64>,
}

/// One control period as the plant's actuators see it.
#[derive(Debug, Clone, Copy)]
struct Reach {
    /// Control period (s): the time to the next sample of the cost.
    period: f64,
    /// Physics step (s), with which the simulator moves the actuators.
    dt: f64,
}

/// What the search of one pump pattern needs: the exact steady-state model with its solver and
/// warm start, and the surrogate guide.
struct Search {
    network: Network,
    agents: Agents,
    solver: Solver,
    state: HydraulicState,
    settings: Vec<f64>,
    links: Vec<usize>,
    kinds: Vec<AgentKind>,
    weights: Vec<f64>,
    power_min: Vec<f64>,
    power_max: Vec<f64>,
    /// Each agent's command range.
    range: Vec<(f64, f64)>,
    /// Each agent's box of settings this period: its command range, or what it can reach.
    bounds: Vec<(f64, f64)>,
    /// The pumps this search holds off.
    off: Vec<bool>,
    /// Each agent's axis of the Halton sequence (the base of its start coordinates).
    halton_axis: Vec<usize>,
    /// The control period in which this search was last used.
    used: u64,
    /// The pump that serves each agent (itself for a pump; `Agents::serving_pumps`).
    serving: Vec<Option<usize>>,
    /// The speed of each pump held off this period: 0, or where it spins down to.
    parked: Vec<f64>,
    /// The actuators' reach this period and where each stands (its observed setting; NaN where
    /// unknown), if settings are sought among those reachable by the next sample.
    reach: Option<(Reach, Vec<f64>)>,
    evaluations: usize,
    /// The surrogate's one-step objective (no rate limit), for starts.
    guide: Option<(PlanObjective, Nlp)>,
}

const MAX_ITERATIONS: usize = 40;
/// Surrogate optima, each corrected by the exact model's offset at the last (see
/// [`Optimal::guided_start`]).
const GUIDE_ITERATIONS: usize = 3;
/// Quasi-random start points per pump pattern, and local searches from the best of all starts.
const SAMPLES: usize = 16;
const LOCAL_SEARCHES: usize = 2;
const PRIMES: [usize; 8] = [2, 3, 5, 7, 11, 13, 17, 19];

/// The k-th element of the van der Corput sequence in `base`, in (0, 1).
fn halton(mut k: usize, base: usize) -> f64 {
    let (mut x, mut f) = (0.0, 1.0);
    while k > 0 {
        f /= base as f64;
        x += f * (k % base) as f64;
        k /= base;
    }
    x
}
const FD_STEP: f64 = 1e-5;
/// A valve is dry where it passes at most `DRY_FLOW` (m³/h) against a demand above `DRY_DEMAND`
/// (m³/h).
const DRY_FLOW: f64 = 1e-6;
const DRY_DEMAND: f64 = 1e-3;
/// A valve within `OPEN` of its full opening that passes less than (1 − `SHORT`) of its demand is
/// short of what its pump lifts.
const SHORT: f64 = 0.1;
const OPEN: f64 = 0.01;
/// Halvings of the speed interval in which a pump's lift meets a demand (0.6 · 2⁻²⁰ ≈ 6·10⁻⁷).
const LIFT_BISECTIONS: usize = 20;

/// The box of each agent's command: its actuator range, with a running pump's speed above 0.
fn command_bounds(network: &Network, agents: &Agents) -> Vec<(f64, f64)> {
    learning::dataset::command_ranges(network, agents)
        .into_iter()
        .zip(&agents.list)
        .map(|((lo, hi), a)| if a.kind == AgentKind::Pump { (lo.max(1e-3), hi) } else { (lo, hi) })
        .collect()
}

/// The cheaper of two (result, cost); on a tie the first, as a sequential search keeps it. A
/// cost that is not finite loses to any finite one ([`cost_or_infinity`]).
fn cheaper<T>(a: (T, f64), b: (T, f64)) -> (T, f64) {
    if cost_or_infinity(b.1) < cost_or_infinity(a.1) { b } else { a }
}

/// Up to this many patterns (after the symmetry of parallel sets) [`PatternSearch::Reduced`]
/// considers every one: all patterns of any plant of up to 6 pumps.
pub const ENUMERATED_PATTERNS: usize = 64;

/// A pattern found: (pumps running per set, the commands, their cost).
type Found = (Vec<usize>, Vec<f64>, f64);

/// The patterns searched this period, by pumps running per set, and what each gave.
type Seen = HashMap<Vec<usize>, Option<(Vec<f64>, f64)>>;

/// Whether some reservoir's head, elevation + p/(ρg) (m), reaches the lowest outlet.
fn passive_supply(network: &Network) -> bool {
    let head = |n: &hydraulics::Node| match n.kind {
        NodeKind::Reservoir { pressure } => Some(n.elevation + hydraulics::units::bar_to_metres(pressure)),
        _ => None,
    };
    let highest = network.nodes.iter().filter_map(head).fold(f64::NEG_INFINITY, f64::max);
    let lowest =
        network.nodes.iter().filter(|n| n.kind == NodeKind::Outlet).map(|n| n.elevation).fold(f64::INFINITY, f64::min);
    highest >= lowest
}

/// The cheaper of the best so far and `found`; on a tie the best so far, as [`cheaper`].
fn better(best: Option<Found>, found: Found) -> Found {
    match best {
        Some(b) if cost_or_infinity(found.2) >= cost_or_infinity(b.2) => b,
        _ => found,
    }
}

impl Optimal {
    /// The benchmark; `surrogate`, if given, adds its optimum to the starts.
    pub fn new(network: &Network, agents: &Agents, surrogate: Option<learning::Surrogate>) -> Self {
        Optimal {
            network: network.clone(),
            agents: agents.clone(),
            evaluator: Search::new(network, agents, None, vec![false; agents.len()], &[]),
            surrogate,
            searches: HashMap::new(),
            sets: pump_sets(network, agents),
            passive_supply: passive_supply(network),
            method: PatternSearch::default(),
            step: 0,
            period: None,
            last: agents.list.iter().map(|a| if a.kind == AgentKind::Pump { 0.7 } else { 0.5 }).collect(),
            last_counts: None,
            evaluations: 0,
            patterns_searched: 0,
            levels: None,
            reach: None,
            watch: PumpWatch::for_network(network, agents),
            commanded: None,
        }
    }

    /// The benchmark searching the pump patterns by `method`.
    pub fn with_pattern_search(mut self, method: PatternSearch) -> Self {
        self.method = method;
        self
    }

    /// The benchmark as a controller of the dynamic plant: each period the optimum among the
    /// settings the actuators can reach by the next sample, `period` (s) ahead (first-order lags
    /// and rate limits stepped at the physics step `dt`, s), commanded so that they get there.
    /// Without it the optimum is the steady one, and a jump to it from far away is paid for in
    /// the samples the actuators take to follow (docs/mpc.md).
    pub fn reaching(mut self, period: f64, dt: f64) -> Self {
        self.reach = Some(Reach { period, dt });
        self
    }

    /// The benchmark restricted to the discrete commands of `levels`.
    pub fn with_levels(mut self, levels: ActionLevels) -> Self {
        self.levels = Some(levels);
        self
    }

    /// The global cost of commands `u` (one per agent; a pump at 0 is off) for `demands`, from
    /// the exact steady state; infinite where the solver fails.
    pub fn global_cost(&mut self, u: &[f64], demands: &[f64]) -> f64 {
        self.evaluator.global_cost(u, demands)
    }

    /// This period's box: the settings each actuator reaches from where it is (`observations`)
    /// under the ends of its command range, and where a pump held off spins down to (as
    /// [`Search::reached`] finds them).
    fn set_reach(&mut self, reach: Reach, observations: &[agents::Observation]) {
        let positions: Vec<f64> =
            (0..self.last.len()).map(|i| observations.get(i).map_or(f64::NAN, |o| o.setting)).collect();
        let search = &mut self.evaluator;
        search.reach = Some((reach, positions));
        let (lowest, highest): (Vec<f64>, Vec<f64>) = search.range.iter().copied().unzip();
        let bounds: Vec<(f64, f64)> = search.reached(&lowest).into_iter().zip(search.reached(&highest)).collect();
        let stopped = search.reached(&vec![0.0; bounds.len()]);
        let parked: Vec<f64> =
            stopped.iter().zip(&search.kinds).map(|(&x, &k)| if k == AgentKind::Pump { x } else { 0.0 }).collect();
        self.period = Some(PeriodBox { bounds, parked });
    }

    /// The pumps held off where `counts[s]` pumps of set s run: the first of the set that
    /// follow their commands, then those found out ([`PumpWatch`]; a pattern that runs one of
    /// those is not searched, [`Optimal::pattern`]).
    fn off(&self, counts: &[usize]) -> Vec<bool> {
        let mut off = vec![false; self.agents.len()];
        for (set, &count) in self.sets.iter().zip(counts) {
            let following = set.iter().filter(|&&p| !self.watch.is_out(p));
            for &p in following.chain(set.iter().filter(|&&p| self.watch.is_out(p))).skip(count) {
                off[p] = true;
            }
        }
        off
    }

    /// How many pumps of each set follow their commands.
    fn following(&self) -> Vec<usize> {
        self.sets.iter().map(|set| set.iter().filter(|&&p| !self.watch.is_out(p)).count()).collect()
    }

    /// How many pumps of each set run where `off` holds pumps off.
    fn counts(&self, off: &[bool]) -> Vec<usize> {
        self.sets.iter().map(|set| set.iter().filter(|&&p| !off[p]).count()).collect()
    }

    /// A lower bound on the cost of the pattern `off` that needs no search: Σ λ_i d_i² over the
    /// consumers it leaves dry for sure. Water reaches a valve only from a running pump or,
    /// downhill, from a reservoir: where no reservoir's head reaches any outlet, a valve that no
    /// running pump's outlet connects to (through pipes and valves either way, pumps forward)
    /// passes nothing, and its cost is its whole demand's. A pump held off that still spins
    /// down this period lifts as a running one.
    fn dry_cost(&self, off: &[bool], demands: &[f64]) -> f64 {
        if self.passive_supply {
            return 0.0;
        }
        let net = &self.network;
        let spinning = |p: usize| self.period.as_ref().is_some_and(|period| period.parked[p] > 0.0);
        let mut fed = vec![false; net.nodes.len()];
        let mut queue: Vec<usize> = self
            .agents
            .pumps()
            .filter(|&p| !off[p] || spinning(p))
            .map(|p| net.links[self.agents.list[p].link].to)
            .collect();
        for &n in &queue {
            fed[n] = true;
        }
        while let Some(u) = queue.pop() {
            for l in &net.links {
                let pump = matches!(l.kind, LinkKind::Pump(_));
                let next = if l.from == u {
                    Some(l.to)
                } else if l.to == u && !pump {
                    Some(l.from)
                } else {
                    None
                };
                if let Some(v) = next.filter(|&v| !fed[v]) {
                    fed[v] = true;
                    queue.push(v);
                }
            }
        }
        self.agents
            .valves()
            .filter(|&i| !fed[net.links[self.agents.list[i].link].from])
            .map(|i| valve_cost(self.agents.list[i].weight, demands[i], 0.0))
            .sum()
    }

    /// The best of the pattern `off` for `demands` from this pattern's own search (made on first
    /// use): the commands that reach it (on a grid: the best grid commands near it) and their
    /// cost.
    fn visit(&mut self, off: &[bool], demands: &[f64]) -> Option<(Vec<f64>, f64)> {
        let Optimal { searches, network, agents, surrogate, period, levels, last, evaluator, step, sets, .. } = self;
        let search = searches
            .entry(off.to_vec())
            .or_insert_with(|| Search::new(network, agents, surrogate.clone(), off.to_vec(), sets));
        search.used = *step;
        if let Some(period) = period {
            search.bounds.clone_from(&period.bounds);
            search.parked.clone_from(&period.parked);
            search.reach.clone_from(&evaluator.reach);
        }
        let found = search.best(last, demands).map(|(u, c)| match levels {
            Some(levels) if c.is_finite() => search.snap(levels, &u, demands),
            _ => (search.commands_reaching(&u), c),
        });
        self.evaluations += search.evaluations;
        self.patterns_searched += 1;
        found
    }

    /// The pattern with `counts` pumps running per set, searched once per period (`seen`)
    /// unless the consumers it leaves dry cost at least `ceiling` already.
    fn pattern(&mut self, counts: &[usize], demands: &[f64], ceiling: f64, seen: &mut Seen) -> Option<Found> {
        if !seen.contains_key(counts) {
            let off = self.off(counts);
            let on: Vec<bool> = off.iter().map(|o| !o).collect();
            if !self.watch.allows(&on) || self.dry_cost(&off, demands) >= ceiling {
                return None;
            }
            let found = self.visit(&off, demands);
            seen.insert(counts.to_vec(), found);
        }
        let (u, c) = seen.get(counts)?.clone()?;
        Some((counts.to_vec(), u, c))
    }

    /// The best pattern for `demands` by this benchmark's method.
    fn search_patterns(&mut self, demands: &[f64]) -> Option<Found> {
        let mut seen = Seen::new();
        let following = self.following();
        let start: Vec<usize> = match &self.last_counts {
            Some(last) => last.iter().zip(&following).map(|(&c, &f)| c.min(f)).collect(),
            None => following,
        };
        let canonical = self.sets.iter().try_fold(1usize, |n, set| n.checked_mul(set.len() + 1));
        match self.method {
            PatternSearch::Exhaustive => {
                let pumps: Vec<usize> = self.agents.pumps().collect();
                (0..1usize << pumps.len())
                    .filter_map(|pattern| {
                        let mut off = vec![false; self.agents.len()];
                        for (b, &p) in pumps.iter().enumerate() {
                            off[p] = pattern & (1 << b) != 0;
                        }
                        if pumps.iter().any(|&p| !off[p] && self.watch.is_out(p)) {
                            return None;
                        }
                        let (u, c) = self.visit(&off, demands)?;
                        Some((self.counts(&off), u, c))
                    })
                    .fold(None, |best, found| Some(better(best, found)))
            }
            PatternSearch::Reduced if canonical.is_some_and(|n| n <= ENUMERATED_PATTERNS) => {
                // Last period's pattern first (so that its cost rules out the others early),
                // then the others by the cost of the consumers they leave dry.
                let mut all = vec![Vec::new()];
                for set in &self.sets {
                    all =
                        all.iter().flat_map(|p| (0..=set.len()).map(move |c| [p.as_slice(), &[c]].concat())).collect();
                }
                let mut ranked: Vec<(f64, Vec<usize>)> = all
                    .into_iter()
                    .filter(|counts| *counts != start)
                    .map(|counts| (self.dry_cost(&self.off(&counts), demands), counts))
                    .collect();
                ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
                let mut best = self.pattern(&start, demands, f64::INFINITY, &mut seen);
                for (_, counts) in ranked {
                    let ceiling = best.as_ref().map_or(f64::INFINITY, |b| cost_or_infinity(b.2));
                    if let Some(found) = self.pattern(&counts, demands, ceiling, &mut seen) {
                        best = Some(better(best, found));
                    }
                }
                best
            }
            PatternSearch::Reduced | PatternSearch::Descent => self.descend(start, demands, &mut seen),
        }
    }

    /// One-switch descent from the pattern `start`: of the patterns with one pump more or one
    /// fewer running in one set, the cheapest, while it is cheaper: at most one round (2 S
    /// searches for S sets) per pump, so that a period's work stays bounded.
    fn descend(&mut self, start: Vec<usize>, demands: &[f64], seen: &mut Seen) -> Option<Found> {
        let mut best = self.pattern(&start, demands, f64::INFINITY, seen);
        let moves: usize = self.sets.iter().map(Vec::len).sum();
        for _ in 0..moves {
            let centre = best.as_ref().map(|b| b.0.clone())?;
            for s in 0..self.sets.len() {
                for c in [centre[s].checked_sub(1), Some(centre[s] + 1)].into_iter().flatten() {
                    if c > self.sets[s].len() {
                        continue;
                    }
                    let mut counts = centre.clone();
                    counts[s] = c;
                    let ceiling = best.as_ref().map_or(f64::INFINITY, |b| cost_or_infinity(b.2));
                    if let Some(found) = self.pattern(&counts, demands, ceiling, seen) {
                        best = Some(better(best, found));
                    }
                }
            }
            if best.as_ref().is_some_and(|b| b.0 == centre) {
                break;
            }
        }
        best
    }
}

impl Search {
    /// The search of the pattern `off`, the pumps in `sets` interchangeable within a set.
    fn new(
        network: &Network,
        agents: &Agents,
        surrogate: Option<learning::Surrogate>,
        off: Vec<bool>,
        sets: &[Vec<usize>],
    ) -> Self {
        // The k-th running pump of a set takes the Halton axis of the set's k-th pump, so that
        // patterns that differ by which pumps of a set run start from the same points.
        let mut halton_axis: Vec<usize> = (0..off.len()).collect();
        for set in sets {
            for (&p, &axis) in set.iter().filter(|&&p| !off[p]).zip(set) {
                halton_axis[p] = axis;
            }
        }
        let mut solver = Solver::new(network);
        let settings = network.initial_settings();
        let mut state = HydraulicState::cold(network);
        let _ = solver.solve_steady(network, &settings, &mut state);
        Search {
            network: network.clone(),
            agents: agents.clone(),
            solver,
            state,
            settings,
            links: agents.list.iter().map(|a| a.link).collect(),
            kinds: agents.list.iter().map(|a| a.kind).collect(),
            weights: agents.list.iter().map(|a| a.weight).collect(),
            power_min: agents.list.iter().map(|a| a.power_min).collect(),
            power_max: agents.list.iter().map(|a| a.power_max).collect(),
            range: command_bounds(network, agents),
            bounds: command_bounds(network, agents),
            parked: vec![0.0; off.len()],
            reach: None,
            off,
            halton_axis,
            used: 0,
            serving: agents.serving_pumps(network),
            evaluations: 0,
            guide: surrogate
                .map(|s| (PlanObjective::new(s, network, agents, 1), Nlp::new(NlpSolver::Panoc, agents.len(), 200))),
        }
    }

    /// The best settings of this pattern for `demands`, and their cost. Starts: last period's
    /// optimum `last`, full speed with open valves, and a fixed set of quasi-random points
    /// (Halton); the local search runs from the best two of them and from the surrogate's
    /// optimum, since the landscape has flat parts (a pump too slow to lift gives no gradient at
    /// all), and then from where [`Search::lift`] puts the pumps.
    fn best(&mut self, last: &[f64], demands: &[f64]) -> Option<(Vec<f64>, f64)> {
        self.evaluations = 0;
        let n = self.kinds.len();
        let mut starts: Vec<Vec<f64>> = vec![last.to_vec(), self.bounds.iter().map(|b| b.1).collect()];
        for k in 1..=SAMPLES {
            starts.push(
                (0..n)
                    .map(|i| {
                        let base = PRIMES[self.halton_axis[i] % PRIMES.len()];
                        self.bounds[i].0 + halton(k, base) * (self.bounds[i].1 - self.bounds[i].0)
                    })
                    .collect(),
            );
        }
        let mut scored: Vec<(f64, Vec<f64>)> = starts
            .into_iter()
            .map(|mut u| {
                for ((x, &off), &parked) in u.iter_mut().zip(&self.off).zip(&self.parked) {
                    if off {
                        *x = parked;
                    }
                }
                (self.global_cost(&u, demands), u)
            })
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        scored.truncate(LOCAL_SEARCHES);
        if let Some(u) = self.guided_start(demands) {
            scored.push((0.0, u));
        }
        let mut best = scored.into_iter().map(|(_, start)| self.minimise(start, demands)).reduce(cheaper)?;
        // Lifting one valve's water can leave a valve behind another pump dry (the pumps are in
        // series): lift again from there, once per pump at most.
        let mut from = best.0.clone();
        for _ in 0..self.kinds.iter().filter(|&&k| k == AgentKind::Pump).count() {
            let Some(lifted) = self.lift(&from, demands) else { break };
            from.clone_from(&lifted.0);
            best = cheaper(best, lifted);
        }
        Some(best)
    }

    /// Where `u` leaves valves with a demand dry, or short although fully open, behind a pump
    /// that runs: the local search once more, from that pump's speed at which they get their
    /// demands fully open (found by bisection), the other commands first fitted with that speed
    /// held. Past a lift threshold the cost drops into a valley narrower than a
    /// Levenberg–Marquardt step, and below it the cost is flat in the pump's speed, so no
    /// gradient leads back (docs/mpc.md). `None` where no valve is dry.
    fn lift(&mut self, u: &[f64], demands: &[f64]) -> Option<(Vec<f64>, f64)> {
        let n = u.len();
        let mut r = vec![0.0; n];
        if !self.residuals(u, demands, &mut r) {
            return None;
        }
        // Dry, or short of the demand although (nearly) fully open: the pump cannot lift enough.
        let starved: Vec<usize> = (0..n)
            .filter(|&i| {
                let q = self.state.flows[self.links[i]];
                self.kinds[i] == AgentKind::Valve
                    && demands[i] > DRY_DEMAND
                    && (q <= DRY_FLOW || (q < (1.0 - SHORT) * demands[i] && u[i] >= self.bounds[i].1 - OPEN))
            })
            .collect();
        let mut found: Option<(Vec<f64>, f64)> = None;
        let running: Vec<usize> = (0..n).filter(|&p| self.kinds[p] == AgentKind::Pump && !self.off[p]).collect();
        for p in running {
            let served: Vec<usize> = starved.iter().copied().filter(|&i| self.serving[i] == Some(p)).collect();
            if served.is_empty() || u[p] >= self.bounds[p].1 {
                continue;
            }
            let mut start = u.to_vec();
            for &i in &served {
                start[i] = self.bounds[i].1;
            }
            let (mut lo, mut hi) = (u[p], self.bounds[p].1);
            for _ in 0..LIFT_BISECTIONS {
                let mid = 0.5 * (lo + hi);
                start[p] = mid;
                let fed = self.residuals(&start, demands, &mut r)
                    && served.iter().all(|&i| self.state.flows[self.links[i]] >= demands[i]);
                if fed {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            start[p] = hi;
            // Every pump held: an upstream pump that slowed down would undo the lift.
            let bounds = self.bounds.clone();
            for q in (0..n).filter(|&q| self.kinds[q] == AgentKind::Pump) {
                self.bounds[q] = (start[q], start[q]);
            }
            let (held, _) = self.minimise(start, demands);
            self.bounds = bounds;
            let lifted = self.minimise(held, demands);
            found = Some(match found {
                Some(f) => cheaper(f, lifted),
                None => lifted,
            });
        }
        found
    }

    /// The commands that bring the actuators from where they stand to the settings `u` by the
    /// next sample (`u` itself without a reach); 0 for the pumps this pattern holds off.
    fn commands_reaching(&self, u: &[f64]) -> Vec<f64> {
        let Some((reach, positions)) = &self.reach else { return u.to_vec() };
        (0..u.len())
            .map(|i| match positions[i] {
                _ if self.off[i] => 0.0,
                position if position.is_finite() => self.network.links[self.links[i]].command_reaching(
                    position,
                    u[i],
                    self.range[i],
                    reach.period,
                    reach.dt,
                ),
                _ => u[i],
            })
            .collect()
    }

    /// The settings that `commands` reach by the next sample (`commands` themselves without a
    /// reach).
    fn reached(&self, commands: &[f64]) -> Vec<f64> {
        let Some((reach, positions)) = &self.reach else { return commands.to_vec() };
        (0..commands.len())
            .map(|i| match positions[i] {
                position if position.is_finite() => {
                    self.network.links[self.links[i]].setting_after(position, commands[i], reach.period, reach.dt)
                }
                _ => self.network.links[self.links[i]].actuator_target(commands[i]),
            })
            .collect()
    }

    /// The best grid command near the continuous optimum `u`: the nearest levels, then
    /// single-agent level changes while any lowers the exact cost.
    fn snap(&mut self, levels: &ActionLevels, u: &[f64], demands: &[f64]) -> (Vec<f64>, f64) {
        let mut grid: Vec<f64> = self
            .commands_reaching(u)
            .iter()
            .enumerate()
            .map(|(i, &x)| levels.command(i, levels.nearest(i, x)))
            .collect();
        let mut cost = self.global_cost(&self.reached(&grid), demands);
        loop {
            let mut improved = false;
            for i in 0..grid.len() {
                for a in 0..levels.levels() {
                    let mut trial = grid.clone();
                    trial[i] = levels.command(i, a);
                    if trial[i] == grid[i] {
                        continue;
                    }
                    // A gain beyond the solver's tolerance (the steady states are warm-started,
                    // so one command's cost varies in its last digits).
                    let c = self.global_cost(&self.reached(&trial), demands);
                    if c < cost - 1e-9 * (1.0 + cost) {
                        (grid, cost, improved) = (trial, c, true);
                    }
                }
            }
            if !improved {
                return (grid, cost);
            }
        }
    }

    /// The surrogate's optimum for this search's pattern and `demands`, if there is a surrogate,
    /// corrected for the surrogate's error as offset-free MPC does: the offset d = y − g(u) of
    /// the exact steady state at the optimum is added to the model and the optimum sought again
    /// ([`GUIDE_ITERATIONS`] times).
    fn guided_start(&mut self, demands: &[f64]) -> Option<Vec<f64>> {
        let (objective, nlp) = self.guide.as_mut()?;
        let n = self.off.len();
        let on: Vec<bool> = self.off.iter().map(|o| !o).collect();
        // From mid-range commands with a full-range "rate limit": one step reaches anything.
        let mid: Vec<f64> = self.range.iter().map(|b| 0.5 * (b.0 + b.1)).collect();
        let (mut lower, mut upper) = (vec![0.0; n], vec![0.0; n]);
        objective.set_pattern(&on, &mid, 1.0, &mut lower, &mut upper);
        objective.demands.copy_from_slice(demands);
        objective.bias.fill(0.0);
        let mut x = vec![0.0; n];
        let mut y = vec![0.0; n];
        let mut state = self.state.clone();
        let mut u = mid;
        for _ in 0..GUIDE_ITERATIONS {
            nlp.minimise(&mut |x, g| objective.value(x, g), &mut x, &lower, &upper);
            u = objective.commands(&x, 0);
            let exact = learning::dataset::steady_outputs(
                &self.network,
                &self.agents,
                &mut self.solver,
                &mut self.settings,
                &mut state,
                &u,
                &mut y,
            );
            if exact.is_none() {
                break;
            }
            let predicted = objective.predict(&u);
            for i in 0..n {
                objective.bias[i] = if on[i] { y[i] - predicted[i] } else { 0.0 };
            }
        }
        Some(u)
    }

    /// The global cost of commands `u` (one per agent; a pump at 0 is off) for `demands`, from
    /// the exact steady state; infinite where the solver fails.
    fn global_cost(&mut self, u: &[f64], demands: &[f64]) -> f64 {
        let mut r = vec![0.0; u.len()];
        if self.residuals(u, demands, &mut r) { r.iter().map(|x| x * x).sum() } else { f64::INFINITY }
    }

    /// The residuals r (Σ r² = global cost); false if the steady state cannot be found or a
    /// residual is not finite (a command or a demand that is not a number).
    fn residuals(&mut self, u: &[f64], demands: &[f64], r: &mut [f64]) -> bool {
        self.evaluations += 1;
        for (&link, &x) in self.links.iter().zip(u) {
            self.settings[link] = x;
        }
        let mut trial = self.state.clone();
        if self.solver.solve_steady(&self.network, &self.settings, &mut trial).is_err() {
            return false;
        }
        for (i, &link) in self.links.iter().enumerate() {
            let q = trial.flows[link];
            r[i] = match (self.kinds[i], &self.network.links[link].kind) {
                (AgentKind::Pump, LinkKind::Pump(p)) => {
                    pump_cost(self.weights[i], p.pump_power(q, u[i]), self.power_min[i], self.power_max[i]).sqrt()
                }
                _ => valve_cost(self.weights[i], demands[i], q).sqrt() * (q - demands[i]).signum(),
            };
        }
        if !r.iter().all(|x| x.is_finite()) {
            return false;
        }
        self.state = trial;
        true
    }

    /// Projected Levenberg–Marquardt from `u` with the pumps of this pattern held off.
    fn minimise(&mut self, mut u: Vec<f64>, demands: &[f64]) -> (Vec<f64>, f64) {
        let off = self.off.clone();
        let n = u.len();
        let free: Vec<usize> = (0..n).filter(|&i| !off[i]).collect();
        for i in 0..n {
            u[i] = if off[i] { self.parked[i] } else { u[i].clamp(self.bounds[i].0, self.bounds[i].1) };
        }
        let mut r = vec![0.0; n];
        if !self.residuals(&u, demands, &mut r) {
            return (u, f64::INFINITY);
        }
        let mut cost: f64 = r.iter().map(|x| x * x).sum();
        let mut mu = 1e-3;
        let m = free.len();
        let mut jac = vec![vec![0.0; n]; m]; // jac[k][i] = ∂r_i/∂u_free[k]
        let mut rp = vec![0.0; n];
        for _ in 0..MAX_ITERATIONS {
            for (k, &i) in free.iter().enumerate() {
                let (lo, hi) = self.bounds[i];
                let h = if u[i] + FD_STEP <= hi { FD_STEP } else { -FD_STEP };
                let mut up = u.clone();
                up[i] = (u[i] + h).clamp(lo, hi);
                if !self.residuals(&up, demands, &mut rp) {
                    return (u, cost);
                }
                for j in 0..n {
                    jac[k][j] = (rp[j] - r[j]) / h;
                }
            }
            // The descent direction −Jᵀ r, and the variables it moves: not those at a bound it
            // pushes against (held this iteration; a step solved with them free and then cut
            // back at the bound points the wrong way for the others).
            let descent: Vec<f64> = (0..m).map(|k| -(0..n).map(|j| jac[k][j] * r[j]).sum::<f64>()).collect();
            let moving: Vec<usize> = (0..m)
                .filter(|&k| {
                    let (lo, hi) = self.bounds[free[k]];
                    let x = u[free[k]];
                    lo < hi && !((x <= lo && descent[k] < 0.0) || (x >= hi && descent[k] > 0.0))
                })
                .collect();
            if moving.is_empty() {
                break;
            }
            // (JᵀJ + μ diag) δ = −Jᵀ r over the moving variables
            let a: Vec<Vec<f64>> = moving
                .iter()
                .map(|&p| moving.iter().map(|&q| (0..n).map(|j| jac[p][j] * jac[q][j]).sum()).collect())
                .collect();
            let g: Vec<f64> = moving.iter().map(|&k| descent[k]).collect();
            let mut improved = false;
            for _ in 0..8 {
                let mut damped = a.clone();
                for p in 0..moving.len() {
                    damped[p][p] += mu * (a[p][p] + 1e-9);
                }
                let Some(delta) = solve_dense(damped, g.clone()) else { break };
                let mut trial = u.clone();
                for (&k, d) in moving.iter().zip(&delta) {
                    let i = free[k];
                    trial[i] = (u[i] + d).clamp(self.bounds[i].0, self.bounds[i].1);
                }
                let mut rt = vec![0.0; n];
                if self.residuals(&trial, demands, &mut rt) {
                    let c: f64 = rt.iter().map(|x| x * x).sum();
                    if c < cost {
                        let gain = cost - c;
                        u = trial;
                        r = rt;
                        cost = c;
                        mu = (mu / 3.0).max(1e-9);
                        improved = gain > 1e-12 * cost.max(1e-12);
                        break;
                    }
                }
                mu *= 4.0;
            }
            if !improved {
                break;
            }
        }
        (u, cost)
    }
}

/// Solve A x = b (small, dense, symmetric positive definite) by Gaussian elimination with
/// partial pivoting; `None` if singular.
fn solve_dense(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let (top, rest) = a.split_at_mut(c + 1);
        let pivot = &top[c];
        for (r, row) in rest.iter_mut().enumerate() {
            let f = row[c] / pivot[c];
            for (x, p) in row[c..].iter_mut().zip(&pivot[c..]) {
                *x -= f * p;
            }
            b[c + 1 + r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        x[c] = (b[c] - (c + 1..n).map(|k| a[c][k] * x[k]).sum::<f64>()) / a[c][c];
    }
    Some(x)
}

impl Controller for Optimal {
    fn name(&self) -> &str {
        "optimal"
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        vec![("levels".into(), self.levels.as_ref().map_or(0, ActionLevels::levels) as f64)]
    }

    fn control(&mut self, input: &ControlInput, _bus: &mut dyn agents::Transport) -> ControlOutput {
        let commanded = self.commanded.take().unwrap_or_else(|| input.observations.iter().map(|o| o.setting).collect());
        if let Some(reach) = self.reach {
            // Only a controller of the dynamic plant has pumps to watch: the steady benchmark's
            // observations need not follow its commands.
            self.watch.update(input.time, &commanded, input.observations);
            self.set_reach(reach, input.observations);
        }
        self.evaluations = 0;
        self.patterns_searched = 0;
        self.step += 1;
        let found = self.search_patterns(input.demands);
        let step = self.step;
        self.searches.retain(|_, search| search.used == step);
        let actions = match found {
            Some((counts, commands, c)) if c.is_finite() => {
                let search = &self.evaluator;
                self.last = search.reached(&commands).iter().zip(&search.range).map(|(&x, b)| x.max(b.0)).collect();
                self.last_counts = Some(counts);
                self.commanded = Some(commands.clone());
                commands.into_iter().map(Action::Direct).collect()
            }
            _ => {
                self.commanded = Some(commanded);
                vec![Action::Hold; self.last.len()]
            }
        };
        ControlOutput { actions }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{booster_at_rest, finite};

    /// The commands of `opt` for one period at `time` from `obs`.
    fn commands_at(opt: &mut Optimal, time: f64, obs: &[agents::Observation], demands: &[f64]) -> Vec<f64> {
        let out = opt.control(&ControlInput { time, observations: obs, demands }, &mut agents::NoTransport);
        out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect()
    }

    /// `opt` told that pump `p` ran down from 0.8 to 0.5 under a command of 0.8.
    fn trip(opt: &mut Optimal, p: usize, obs: &[agents::Observation]) {
        let commands: Vec<f64> = obs.iter().map(|o| o.setting).collect();
        let mut before = obs.to_vec();
        before[p].setting = 0.8;
        let mut after = obs.to_vec();
        after[p].setting = 0.5;
        opt.watch.update(0.0, &[&commands[..p], &[0.8], &commands[p + 1..]].concat(), &before);
        opt.watch.update(0.5, &[&commands[..p], &[0.8], &commands[p + 1..]].concat(), &after);
        assert!(opt.watch.is_out(p));
    }

    #[test]
    fn a_pump_that_does_not_follow_its_command_is_held_off_and_its_parallel_twin_runs_instead() {
        // One zone, two pumps in parallel (a set: one running is the first of the set), two
        // consumers; pump 1 stands still, pump 2 runs.
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(1, 2, 2)).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let kinds: Vec<AgentKind> = agents.list.iter().map(|a| a.kind).collect();
        assert_eq!(kinds[..2], [AgentKind::Pump, AgentKind::Pump]);
        let at = |u: &[f64]| agents.observe_steady(&net, u).unwrap();
        let obs = at(&[0.0, 0.8, 0.5, 0.5]);
        let demands = [0.0, 0.0, 0.4, 0.4];
        let mut unaware = Optimal::new(&net, &agents, None).reaching(0.5, hydraulics::DEFAULT_DT);
        let blind = commands_at(&mut unaware, 1.0, &obs, &demands);
        assert!(blind[0] > 0.0, "without detection one pump running is the first of the set: {blind:?}");
        let mut aware = Optimal::new(&net, &agents, None).reaching(0.5, hydraulics::DEFAULT_DT);
        trip(&mut aware, 0, &obs);
        let u = commands_at(&mut aware, 1.0, &obs, &demands);
        assert_eq!(u[0], 0.0, "{u:?}");
        assert!(u[1] > 0.0, "{u:?}");
        // Its twin alone serves both consumers within 5 % after a few periods.
        let (mut sim, mut obs) = (hydraulics::Simulator::new(net.clone(), hydraulics::DEFAULT_DT).unwrap(), obs);
        for k in 0..20 {
            let u = commands_at(&mut aware, 1.5 + 0.5 * k as f64, &obs, &demands);
            assert_eq!(u[0], 0.0, "period {k}: {u:?}");
            for (a, &c) in agents.list.iter().zip(&u) {
                let quantity = sim.network().links[a.link].kind.settable().unwrap();
                sim.set_command(a.link, quantity, c).unwrap();
            }
            // pump 1 does not turn, whatever it is told
            let link = agents.list[0].link;
            sim.set_command(link, sim.network().links[link].kind.settable().unwrap(), 0.0).unwrap();
            sim.advance(0.5).unwrap();
            agents.observe(&sim, &mut obs);
        }
        for i in [2, 3] {
            assert!((obs[i].flow - 0.4).abs() < 0.02, "{}: {}", agents.list[i].id, obs[i].flow);
        }

        // The booster station at a high demand: pump 2 found out is held off.
        let (net, agents, obs, _) = booster_at_rest();
        let demands = [0.0, 0.0, 0.7, 0.7, 0.7, 0.7, 0.7];
        let mut opt = Optimal::new(&net, &agents, None).reaching(0.5, hydraulics::DEFAULT_DT);
        trip(&mut opt, 1, &obs);
        let u = commands_at(&mut opt, 1.0, &obs, &demands);
        assert_eq!(u[1], 0.0, "{u:?}");
        let blind = commands_at(
            &mut Optimal::new(&net, &agents, None).reaching(0.5, hydraulics::DEFAULT_DT),
            1.0,
            &obs,
            &demands,
        );
        assert!(blind[1] > 0.0, "without detection pump 2 runs: {blind:?} (with: {u:?})");
    }

    #[test]
    fn a_cost_that_is_not_a_number_is_never_the_optimum() {
        assert_eq!(cheaper(("nan", f64::NAN), ("one", 1.0)).0, "one");
        assert_eq!(cheaper(("one", 1.0), ("nan", f64::NAN)).0, "one");
        assert_eq!(cheaper(("a", 1.0), ("b", 1.0)).0, "a");
        let (net, agents, obs, demands) = booster_at_rest();
        let mut opt = Optimal::new(&net, &agents, None).reaching(0.5, hydraulics::DEFAULT_DT);
        let valve = agents.valves().next().unwrap();
        let mut unknown = demands.clone();
        unknown[valve] = f64::NAN;
        let u: Vec<f64> = obs.iter().map(|o| o.setting).collect();
        assert_eq!(opt.global_cost(&u, &unknown), f64::INFINITY);
        assert!(opt.global_cost(&u, &demands).is_finite());
        let control = |opt: &mut Optimal, obs: &[agents::Observation], demands: &[f64]| {
            opt.control(&ControlInput { time: 0.0, observations: obs, demands }, &mut agents::NoTransport).actions
        };
        // A demand that is not a number: no settings have a cost, so hold.
        assert_eq!(control(&mut opt, &obs, &unknown), vec![Action::Hold; agents.len()]);
        // An observed setting that is not a number: that actuator's reach is its whole range.
        let mut blind = obs.clone();
        blind[valve].setting = f64::NAN;
        let out = control(&mut opt, &blind, &demands);
        assert!(finite(&out) && out.iter().all(|a| matches!(a, Action::Direct(_))), "{out:?}");
    }

    #[test]
    fn parallel_pumps_make_one_set_and_consumers_without_a_running_pump_ahead_are_dry() {
        let spec = hydraulics::generate::BuildingSpec::new(3, 2, 2);
        let net = hydraulics::generate::building(&spec).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let opt = Optimal::new(&net, &agents, None);
        let sets: Vec<Vec<&str>> =
            opt.sets.iter().map(|set| set.iter().map(|&p| agents.list[p].id.as_str()).collect()).collect();
        assert_eq!(
            sets,
            [["zone1.pump1", "zone1.pump2"], ["zone2.pump1", "zone2.pump2"], ["zone3.pump1", "zone3.pump2"]]
        );
        assert_eq!(opt.off(&[1, 2, 0]), opt.off(&opt.counts(&opt.off(&[1, 2, 0]))));
        let demands: Vec<f64> = (0..agents.len()).map(|i| 0.05 * i as f64).collect();
        let lost = |zones: &[&str]| -> f64 {
            agents
                .valves()
                .filter(|&i| zones.iter().any(|z| agents.list[i].id.starts_with(z)))
                .map(|i| valve_cost(agents.list[i].weight, demands[i], 0.0))
                .sum()
        };
        // Zone 2's pumps stopped: its valves are fed through them by zone 1's.
        assert_eq!(opt.dry_cost(&opt.off(&[2, 0, 1]), &demands), 0.0);
        // Zone 1's stopped: its valves are dry, those above fed by zone 2's pumps.
        assert!((opt.dry_cost(&opt.off(&[0, 1, 1]), &demands) - lost(&["zone1."])).abs() < 1e-15);
        assert!((opt.dry_cost(&opt.off(&[0, 0, 1]), &demands) - lost(&["zone1.", "zone2."])).abs() < 1e-15);
        assert!((opt.dry_cost(&opt.off(&[0, 0, 0]), &demands) - lost(&["zone"])).abs() < 1e-15);
        // Zone 2's pumps held off but still spinning down this period: they still lift zones 2
        // and 3 (through zone 3's stopped pumps).
        let mut spinning = opt;
        let parked = agents.list.iter().map(|a| if a.id.starts_with("zone2.pump") { 0.3 } else { 0.0 }).collect();
        spinning.period = Some(PeriodBox { bounds: command_bounds(&net, &agents), parked });
        assert!((spinning.dry_cost(&spinning.off(&[0, 0, 0]), &demands) - lost(&["zone1."])).abs() < 1e-15);
        // A district's supply pressure lifts water above its lowest consumers: nothing is dry
        // for sure.
        let district = hydraulics::generate::district(2, &hydraulics::generate::BuildingSpec::new(1, 2, 1)).unwrap();
        let agents = Agents::from_network(&district, &agents::CostWeights::default());
        let opt = Optimal::new(&district, &agents, None);
        let demands = vec![0.3; agents.len()];
        assert_eq!(opt.dry_cost(&opt.off(&[0, 0]), &demands), 0.0);
    }

    #[test]
    fn the_reduced_search_leaves_out_the_patterns_that_leave_consumers_dry_and_finds_the_same_optimum() {
        let (net, agents) = agents::booster_station();
        let demands = [0.0, 0.0, 0.35, 0.6, 0.1, 0.45, 0.7];
        let obs = vec![agents::Observation::default(); agents.len()];
        let input = ControlInput { time: 0.0, observations: &obs, demands: &demands };
        let mut found = Vec::new();
        for method in [PatternSearch::Exhaustive, PatternSearch::Reduced, PatternSearch::Descent] {
            let mut opt = Optimal::new(&net, &agents, None).with_pattern_search(method);
            let out = opt.control(&input, &mut agents::NoTransport);
            let u: Vec<f64> =
                out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
            // One search kept per pattern searched.
            assert_eq!(opt.searches.len(), opt.patterns_searched, "{method:?}");
            found.push((opt.global_cost(&u, &demands), opt.patterns_searched));
        }
        // Every pump pattern; without pump 1 (its consumers dry) or both.
        assert_eq!(found.iter().map(|f| f.1).collect::<Vec<_>>(), [4, 2, 2]);
        for (cost, _) in &found[1..] {
            assert!((cost - found[0].0).abs() < 1e-12, "{found:?}");
        }
    }

    #[test]
    fn beyond_64_patterns_the_descent_searches_a_few_keeps_only_those_and_finds_the_optimum() {
        // Seven zones in series, 128 patterns: the consumers of zones 5 … 7 draw nothing.
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(7, 1, 1)).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let demands: Vec<f64> = agents
            .list
            .iter()
            .map(|a| match a.id.as_str() {
                "zone1.valve1" | "zone2.valve1" | "zone3.valve1" | "zone4.valve1" => 0.2,
                _ => 0.0,
            })
            .collect();
        let obs = vec![agents::Observation::default(); agents.len()];
        let input = ControlInput { time: 0.0, observations: &obs, demands: &demands };
        let mut opt = Optimal::new(&net, &agents, None);
        let out = opt.control(&input, &mut agents::NoTransport);
        let u: Vec<f64> = out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
        assert_eq!(opt.searches.len(), opt.patterns_searched);
        assert!(opt.patterns_searched < 128 / 2, "{} patterns searched", opt.patterns_searched);
        // The pumps of the zones that draw nothing stop (each would cost its power at n_min for
        // no one); zone 1's, under a consumer that draws, runs.
        let running: Vec<&str> = agents.pumps().filter(|&p| u[p] > 0.0).map(|p| agents.list[p].id.as_str()).collect();
        assert!(running.first() == Some(&"zone1.pump") && running.iter().all(|id| id < &"zone5"), "{u:.3?}");
        // Where all 128 patterns find their optimum.
        let mut every = Optimal::new(&net, &agents, None).with_pattern_search(PatternSearch::Exhaustive);
        let out = every.control(&input, &mut agents::NoTransport);
        let v: Vec<f64> = out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
        let (found, best) = (opt.global_cost(&u, &demands), every.global_cost(&v, &demands));
        assert!(found <= best + 1e-9, "descent {found} at {u:.3?}, every pattern {best} at {v:.3?}");
    }

    #[test]
    fn no_random_command_beats_the_optimum() {
        let (net, agents) = agents::booster_station();
        let mut opt = Optimal::new(&net, &agents, learning::Surrogate::shipped(&net.name).unwrap());
        let mut rng: u64 = 7;
        let mut uniform = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..4 {
            let demands: Vec<f64> =
                agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.8 * uniform() } else { 0.0 }).collect();
            let obs = vec![agents::Observation::default(); agents.len()];
            let out = opt
                .control(&ControlInput { time: 0.0, observations: &obs, demands: &demands }, &mut agents::NoTransport);
            let u: Vec<f64> =
                out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
            let best = opt.global_cost(&u, &demands);
            assert!(best.is_finite());
            for _ in 0..300 {
                let v: Vec<f64> = agents
                    .list
                    .iter()
                    .map(|a| match a.kind {
                        AgentKind::Pump if uniform() < 0.2 => 0.0,
                        AgentKind::Pump => 0.4 + 0.6 * uniform(),
                        AgentKind::Valve => uniform(),
                    })
                    .collect();
                let c = opt.global_cost(&v, &demands);
                assert!(c >= best - 1e-9, "case {case}: random {v:?} costs {c} < optimum {best} at {u:?}");
            }
        }
    }

    /// The global cost sampled on `sim` after `commands` have been held for one period (0.5 s).
    fn cost_after_one_period(sim: &hydraulics::Simulator, agents: &Agents, commands: &[f64], demands: &[f64]) -> f64 {
        let mut sim = sim.clone();
        for (a, &c) in agents.list.iter().zip(commands) {
            let quantity = sim.network().links[a.link].kind.settable().unwrap();
            sim.set_command(a.link, quantity, c).unwrap();
        }
        sim.advance(0.5).unwrap();
        let (mut obs, mut costs) = (Vec::new(), Vec::new());
        agents.observe(&sim, &mut obs);
        agents.costs(&obs, demands, &mut costs);
        costs.iter().sum()
    }

    #[test]
    fn reaching_the_optimum_by_the_next_sample_beats_jumping_to_it_and_agrees_once_there() {
        let (net, agents) = agents::booster_station();
        let demands = [0.0, 0.0, 0.35, 0.6, 0.1, 0.45, 0.7];
        let demands: Vec<f64> =
            agents.list.iter().zip(demands).map(|(a, d)| if a.kind == AgentKind::Valve { d } else { 0.0 }).collect();
        let commands = |opt: &mut Optimal, obs: &[agents::Observation]| -> Vec<f64> {
            let out = opt
                .control(&ControlInput { time: 0.0, observations: obs, demands: &demands }, &mut agents::NoTransport);
            out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect()
        };
        // From the file's settings (pumps at full speed, valves shut) to a daytime demand.
        let sim = hydraulics::Simulator::new(net.clone(), hydraulics::DEFAULT_DT).unwrap();
        let mut obs = Vec::new();
        agents.observe(&sim, &mut obs);
        let mut steady = Optimal::new(&net, &agents, None);
        let mut reaching = Optimal::new(&net, &agents, None).reaching(0.5, hydraulics::DEFAULT_DT);
        let jump = commands(&mut steady, &obs);
        let lead = commands(&mut reaching, &obs);
        let (c_jump, c_lead) = (
            cost_after_one_period(&sim, &agents, &jump, &demands),
            cost_after_one_period(&sim, &agents, &lead, &demands),
        );
        // Measured: 0.071 against 1.02 — jumping opens the valves while the pumps still spin fast.
        assert!(c_lead < 0.2 * c_jump, "reaching {c_lead} vs jumping {c_jump}");
        // Every command within its actuator range.
        for ((&c, a), (lo, hi)) in lead.iter().zip(&agents.list).zip(learning::dataset::command_ranges(&net, &agents)) {
            assert!(c == 0.0 && a.kind == AgentKind::Pump || (lo..=hi).contains(&c), "{}: {c}", a.id);
        }
        // On the MADRL agents' grid too: grid commands, scored where they get to.
        let levels = ActionLevels::new(&net, &agents, 10).unwrap();
        let mut grid_jump = Optimal::new(&net, &agents, None).with_levels(levels.clone());
        let mut grid_lead =
            Optimal::new(&net, &agents, None).with_levels(levels.clone()).reaching(0.5, hydraulics::DEFAULT_DT);
        let (g_jump, g_lead) = (commands(&mut grid_jump, &obs), commands(&mut grid_lead, &obs));
        for (i, &x) in g_lead.iter().enumerate() {
            assert_eq!(x, levels.command(i, levels.nearest(i, x)), "agent {i}: {x} is not a level");
        }
        let (c_jump, c_lead) = (
            cost_after_one_period(&sim, &agents, &g_jump, &demands),
            cost_after_one_period(&sim, &agents, &g_lead, &demands),
        );
        // Measured: 0.071 against 0.93.
        assert!(c_lead < 0.2 * c_jump, "grid: reaching {c_lead} vs jumping {c_jump}");
        // At rest at the steady optimum, both command it.
        let settled = hydraulics::Simulator::with_settings(
            net.clone(),
            &{
                let mut settings = net.initial_settings();
                for (a, &u) in agents.list.iter().zip(&jump) {
                    settings[a.link] = u;
                }
                settings
            },
            hydraulics::DEFAULT_DT,
        )
        .unwrap();
        agents.observe(&settled, &mut obs);
        let again = commands(&mut reaching, &obs);
        for (i, (x, y)) in again.iter().zip(&jump).enumerate() {
            assert!((x - y).abs() < 2e-3, "agent {i}: {x} at rest vs the steady optimum {y}");
        }
    }

    /// The steady optimum for `demands` costs no more than a controller's settled `commands`,
    /// and agent `valve` (dry without the lift) gets its demand there within `tolerance` (m³/h).
    fn assert_lifted(demands: &[f64], commands: &[f64], valve: usize, tolerance: f64) {
        let (net, agents) = agents::booster_station();
        let mut opt = Optimal::new(&net, &agents, learning::Surrogate::shipped(&net.name).unwrap());
        let obs = vec![agents::Observation::default(); agents.len()];
        let out = opt.control(&ControlInput { time: 0.0, observations: &obs, demands }, &mut agents::NoTransport);
        let u: Vec<f64> = out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
        let (best, settled) = (opt.global_cost(&u, demands), opt.global_cost(commands, demands));
        assert!(best <= settled, "optimum {best} at {u:?}, the controller's commands {settled}");
        let q = agents.observe_steady(&net, &u).unwrap()[valve].flow;
        assert!((q - demands[valve]).abs() < tolerance, "agent {valve} gets {q} of {} m³/h", demands[valve]);
    }

    #[test]
    fn a_valve_left_dry_below_a_lift_threshold_is_lifted() {
        // Case 70 of the settle test (control/tests/mpc_settles.rs), demands to 3 decimals: the
        // local searches end with valve 3 shut and dry, pump 1 too slow to lift water to it, at
        // a cost of 0.0302; MPC's settled commands (for the unrounded demands) cost 0.00953 here.
        let mpc = [0.450, 0.460, 0.467, 0.030, 0.825, 0.828, 1.000];
        assert_lifted(&[0.0, 0.0, 0.459, 0.026, 0.148, 0.690, 0.361], &mpc, 4, 0.03);
    }

    #[test]
    fn a_lift_holds_the_pump_upstream() {
        // Case 61 of the settle test's second set (seed 99), demands to 3 decimals: lifting valve 5's
        // water with pump 2, the fit with pump 2 held let pump 1 slow down, which left valve 5
        // dry again (0.00744). DMPC's settled commands cost 0.00439; the optimum is 0.00422.
        let dmpc = [0.422, 0.442, 0.874, 0.104, 0.427, 0.416, 0.255];
        assert_lifted(&[0.0, 0.0, 0.727, 0.073, 0.062, 0.351, 0.063], &dmpc, 6, 0.01);
    }

    #[test]
    fn the_grid_optimum_is_on_the_grid_and_no_single_level_change_beats_it() {
        let (net, agents) = agents::booster_station();
        let levels = ActionLevels::new(&net, &agents, 10).unwrap();
        let mut continuous = Optimal::new(&net, &agents, None);
        let mut grid = Optimal::new(&net, &agents, None).with_levels(levels.clone());
        let demands = [0.0, 0.0, 0.35, 0.6, 0.1, 0.45, 0.7];
        let demands: Vec<f64> =
            agents.list.iter().zip(demands).map(|(a, d)| if a.kind == AgentKind::Valve { d } else { 0.0 }).collect();
        let obs = vec![agents::Observation::default(); agents.len()];
        let input = ControlInput { time: 0.0, observations: &obs, demands: &demands };
        let commands = |out: ControlOutput| -> Vec<f64> {
            out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect()
        };
        let u = commands(continuous.control(&input, &mut agents::NoTransport));
        let g = commands(grid.control(&input, &mut agents::NoTransport));
        let best = grid.global_cost(&g, &demands);
        for (i, &x) in g.iter().enumerate() {
            assert_eq!(x, levels.command(i, levels.nearest(i, x)), "agent {i}: {x} is not a level");
            for a in 0..levels.levels() {
                let mut v = g.clone();
                v[i] = levels.command(i, a);
                let c = grid.global_cost(&v, &demands);
                assert!(c >= best - 1e-8, "agent {i} level {a} ({c}) beats the grid optimum ({best})");
            }
        }
        let floor = continuous.global_cost(&u, &demands);
        assert!(best >= floor - 1e-12, "the grid ({best}) cannot beat the continuous optimum ({floor})");
        assert!(best > floor * 1.01, "ten levels cost something: {best} vs {floor}");
    }
}
