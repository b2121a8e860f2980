//! The Global Gradient Algorithm (Todini & Pilati 1988, as in EPANET 2.2) for steady state and,
//! with the water-column inertia of each link, for one implicit time step: one solver for both.
//!
//! Unknowns are link flows Q (m³/h) and junction heads H (bar, piezometric). Each Newton trial
//! linearises every open link about its flow, h_L(Q) + g (Q' − Q) = H_a − H_b with g = dh_L/dQ,
//! plus I/Δt (Q' − Q_old) for a link of inertance I in a time step (implicit Euler), so that
//! Q' = c + P (H_a − H_b) with P = 1/g and c = Q − P h(Q). Mass balance at every junction then
//! gives the symmetric positive definite system A H = F (A_ii = Σ P, A_ij = −P), solved by a
//! sparse LDLᵀ; the flows follow from the heads and balance mass exactly. A closed link carries
//! exactly no flow and adds nothing to A; a small proximal term (see
//! [`SolverOptions::head_damping`]) keeps A definite where closures cut a zone off.
//!
//! Status logic as EPANET's: a pump or check valve closes when its flow would reverse, and reopens
//! when the head across it falls below what it can push at zero flow (shut-off head α3 n²); a
//! valve at v = 0 is closed. So a pump that cannot deliver the head passes exactly no flow. A link
//! that discharges into an outlet is one-way too: an open tap lets water out, never air-side
//! water in.
//!
//! Departure from EPANET: our pump curves (paper Eq. 1) rise at low flow (α2 > 0), where
//! dh_L/dQ < 0 would make A indefinite. There the slope is floored at a small positive value, which
//! turns Newton into a fixed-point iteration for that link; it converges to the stable operating
//! point whenever the system curve is steeper than the pump curve, which is what a stable
//! operating point means.

use crate::coefficients::{Coefficients, End, HOLD_WEIGHT, link_coefficients};
use crate::demand::{DemandModel, emitter_head_loss};
use crate::error::SolveError;
use crate::network::{LinkKind, Network};
use crate::sparse::{Slot, SparseLdl};
use crate::units::BAR_PER_METRE;
use crate::valves::{ControlStatus, EpanetValveKind, fcv_status, prv_status, psv_status};

/// Tolerances and limits of the Newton iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    /// Converged when no open link's energy balance is off by more than this (bar).
    pub head_tolerance: f64,
    /// Newton trials before giving up with [`SolveError::NotConverged`].
    pub max_iterations: usize,
    /// Energy residual (bar) below which a trial checks pump and check-valve statuses.
    pub status_tolerance: f64,
    /// Most trials that may change a status in one solve.
    pub status_rounds: usize,
    /// Once status rounds change one link each ([`SolverOptions::status_rounds`] past the first
    /// five), a round every this many trials while the energy residual is above
    /// `status_tolerance` (10; 2 on a large plant, [`SolverOptions::for_network`]).
    pub one_link_round_every: usize,
    /// From this trial on, each step is relaxed by `damping` (0 < damping ≤ 1).
    pub damp_after: usize,
    pub damping: f64,
    /// Smallest slope dh_L/dQ used in the linearisation (bar/(m³/h)) of the paper's laws
    /// (lumped pipes, control valves, quadratic pumps, whose curves may rise: see the module
    /// docs).
    pub gradient_floor: f64,
    /// The same for EPANET's laws (conduit pipes, EPANET pumps and valves, emitters, PDA):
    /// small, in the role of EPANET's RQtol, so that a pipe of little loss keeps Newton's
    /// quadratic convergence.
    pub epanet_gradient_floor: f64,
    /// Proximal term, relative part δ and absolute part ε₀ (m³/h per bar): each trial adds
    /// (δ A_ii + ε₀)(H'_i − H_i) to junction i's mass balance. It vanishes at convergence, and it
    /// keeps A definite where closed links (which add nothing to A, or EPANET's tiny leak) cut a
    /// zone off from every fixed head; there it keeps the zone's heads where they were, which is
    /// all that can be said of them, so the statuses around it do not chatter.
    pub head_damping: f64,
    pub head_anchor: f64,
    /// Converged only when no junction's mass imbalance exceeds this (m³/h), or what rounding
    /// allows there where that is more: 16 ε Σ P_j H_max, the error of Q = c + P ΔH with the
    /// conductances Σ P_j of the junction's links and the trial's highest head H_max.
    pub mass_tolerance: f64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            head_tolerance: 1e-9,
            max_iterations: 200,
            status_tolerance: 1e-4,
            status_rounds: 50,
            one_link_round_every: STATUS_EVERY,
            damp_after: 40,
            damping: 0.5,
            gradient_floor: 1e-4,
            epanet_gradient_floor: 1e-8,
            head_damping: 1e-10,
            head_anchor: 1e-10,
            mass_tolerance: 1e-10,
        }
    }
}

impl SolverOptions {
    /// The defaults, with limits that grow with the number of one-way links of `network`
    /// (pumps, check valves, links into outlets): ten trials and one status round each where
    /// that is more than the defaults' 200 and 50. A large plant's dry and refilled zones change
    /// statuses one round at a time (the generated 1,000-agent district has 1,000 one-way links);
    /// there those rounds come every second trial, not every tenth (the district's 30-min day:
    /// 221,037 trials instead of 258,692, the same results). The booster station's 7 keep the
    /// defaults.
    pub fn for_network(network: &Network) -> Self {
        let defaults = SolverOptions::default();
        let one_way = network.links.iter().filter(|l| l.one_way).count();
        SolverOptions {
            max_iterations: defaults.max_iterations.max(10 * one_way),
            status_rounds: defaults.status_rounds.max(one_way),
            one_link_round_every: if one_way > defaults.status_rounds { 2 } else { defaults.one_link_round_every },
            ..defaults
        }
    }
}

/// Whether a link passes flow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkStatus {
    Open,
    /// Closed by its setting (valve at v = 0), its fixed status or its non-return valve.
    Closed,
    /// An EPANET valve regulating at its setting (PRV, PSV, FCV, PBV active).
    Active,
}

impl LinkStatus {
    pub fn name(self) -> &'static str {
        match self {
            LinkStatus::Open => "open",
            LinkStatus::Closed => "closed",
            LinkStatus::Active => "active",
        }
    }
}

/// What a caller sets for one solve, without rebuilding the network: one entry per link in
/// `settings` and `statuses`, one per node in `demands`.
#[derive(Debug, Clone, Copy)]
pub struct Conditions<'a> {
    /// Per link: a pump's relative speed (0 = off), a control valve's opening, an EPANET
    /// valve's setting (bar, bar, m³/h or K by its kind); pipes ignore theirs (1 by convention).
    pub settings: &'a [f64],
    /// Per link: a fixed status ([`ControlStatus::Closed`] closes any link, `Open` fixes an
    /// EPANET valve fully open); `None`: each link's `initial_status`.
    pub statuses: Option<&'a [ControlStatus]>,
    /// Per node: the demand of each junction (m³/h; its full demand under PDA), entries of
    /// other nodes ignored; `None`: each junction's `demand`.
    pub demands: Option<&'a [f64]>,
}

impl<'a> Conditions<'a> {
    /// `settings` with the network's own statuses and demands.
    pub fn settings(settings: &'a [f64]) -> Self {
        Conditions { settings, statuses: None, demands: None }
    }
}

/// The hydraulic state: a head for every node and a flow and status for every link.
///
/// The heads of fixed-head nodes (reservoirs, tanks, outlets) are read from here by every
/// solve, never from the network: a caller moves a tank's level (or a reservoir's head by its
/// pattern) between solves by writing `heads[node]` = (elevation + level) ρ g (bar).
#[derive(Debug, Clone, PartialEq)]
pub struct HydraulicState {
    /// Piezometric head H = p + ρ g z (bar) per node; fixed for reservoirs and outlets.
    pub heads: Vec<f64>,
    /// Flow (m³/h) per link, positive from → to.
    pub flows: Vec<f64>,
    pub status: Vec<LinkStatus>,
    /// Demand delivered at each node (m³/h): the junction's demand, less under PDA where the
    /// pressure is short; 0 at fixed-head nodes.
    pub demands: Vec<f64>,
    /// Emitter outflow at each node (m³/h); 0 where there is none.
    pub emitter_flows: Vec<f64>,
}

impl HydraulicState {
    /// A cold start: 1 m³/h in every link — or, in a network that solves as EPANET does (its
    /// `options.accuracy` set), EPANET's initial flows ([`LinkKind::epanet_initial_flow`]) —,
    /// junction heads at the highest fixed head (tanks at their initial level), the full
    /// demands, no emitter flow; PRVs, PSVs and FCVs active, as EPANET starts them.
    pub fn cold(network: &Network) -> Self {
        let top = network.nodes.iter().filter_map(|n| n.fixed_head()).fold(f64::MIN, f64::max);
        let epanet = network.options.accuracy.is_some();
        let initial_flow = |link: &crate::network::Link| {
            link.kind.epanet_initial_flow(link.initial_setting).filter(|_| epanet).unwrap_or(1.0)
        };
        HydraulicState {
            heads: network.nodes.iter().map(|n| n.fixed_head().unwrap_or(top)).collect(),
            flows: network.links.iter().map(initial_flow).collect(),
            status: network
                .links
                .iter()
                .map(|l| if l.kind.regulates() { LinkStatus::Active } else { LinkStatus::Open })
                .collect(),
            demands: network.base_demands(),
            emitter_flows: vec![0.0; network.nodes.len()],
        }
    }

    /// Net flow into each node (m³/h): Σ Q_in − Σ Q_out over its links. For a tank, the rate at
    /// which it fills; for a junction, what its demand and emitter draw.
    pub fn net_inflows(&self, network: &Network) -> Vec<f64> {
        self.inflows_through(network, |_| true)
    }

    /// Net flow into each node (m³/h) through the links that are not closed, the rate at which
    /// a tank fills as EPANET counts it (`newflows`): a closed link's leak
    /// ([`crate::HydraulicOptions::closed_link_conductance`]) neither fills nor drains a tank.
    pub fn open_link_inflows(&self, network: &Network) -> Vec<f64> {
        self.inflows_through(network, |k| self.status[k] != LinkStatus::Closed)
    }

    /// Σ Q_in − Σ Q_out at each node over the links `counted` takes (by index).
    fn inflows_through(&self, network: &Network, counted: impl Fn(usize) -> bool) -> Vec<f64> {
        let mut net = vec![0.0; network.nodes.len()];
        for (k, l) in network.links.iter().enumerate().filter(|&(k, _)| counted(k)) {
            net[l.from] -= self.flows[k];
            net[l.to] += self.flows[k];
        }
        net
    }

    /// Largest mass imbalance |Σ Q_in − Σ Q_out − demand − emitter flow| over junctions (m³/h),
    /// with the demands and emitter flows this state delivers.
    pub fn mass_imbalance(&self, network: &Network) -> f64 {
        self.net_inflows(network)
            .iter()
            .enumerate()
            .filter(|&(i, _)| network.nodes[i].fixed_head().is_none())
            .map(|(i, inflow)| (inflow - self.demands[i] - self.emitter_flows[i]).abs())
            .fold(0.0, f64::max)
    }
}

/// What one solve took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveStats {
    /// Newton trials (linear solves) done; 0 when the start was already the solution.
    pub iterations: usize,
    /// Largest energy-balance residual over open links at the end (bar); where the network
    /// stops by EPANET's rule (`options.accuracy`), at the last trial's linearisation, before
    /// its step.
    pub residual: f64,
}

/// Where each link adds to the head matrix and to the junction rows (its assembly plan, found
/// once). An end at a fixed-head node points at a scratch slot and row, and `*_fixed` is 1 there,
/// so assembly runs without branches.
#[derive(Debug, Clone, Copy)]
struct LinkPlan {
    from_diag: Slot,
    to_diag: Slot,
    between: Slot,
    from_row: usize,
    to_row: usize,
    from_fixed: f64,
    to_fixed: f64,
}

/// The GGA solver for one network: pattern analysis done once, buffers reused every solve.
#[derive(Debug, Clone)]
pub struct Solver {
    options: SolverOptions,
    junction_of: Vec<usize>,
    plans: Vec<LinkPlan>,
    diagonal: Vec<Slot>,
    diagonal_sum: Vec<f64>,
    ldl: SparseLdl,
    rhs: Vec<f64>,
    conductance: Vec<f64>,
    constant: Vec<f64>,
    imbalance: Vec<f64>,
    tail: LinearTail,
    /// This solve's fixed status per link and demand per junction (from its [`Conditions`]).
    fixed: Vec<ControlStatus>,
    demand: Vec<f64>,
    /// Emitters and PDA demands: virtual links from a junction to a virtual fixed head, with
    /// this trial's conductance and constant.
    virtuals: Vec<VirtualLink>,
    /// This trial's active PRVs and PSVs: the link and the end whose head it holds.
    holds: Vec<(usize, End)>,
    /// Scratch: the next trial's flows and heads (every node), each junction's net inflow.
    next: Vec<f64>,
    trial_heads: Vec<f64>,
    net: Vec<f64>,
    /// This trial's largest mismatch |d(p) − d| of a PDA demand (m³/h).
    mismatch: f64,
    /// Every node's head at the start of this solve (bar), and the range of the fixed heads.
    start_heads: Vec<f64>,
    fixed_range: (f64, f64),
    sealed: SealedZones,
    /// This solve's allowed flow direction per link: one-way links forward, and no flow into a
    /// full tank or out of an empty one (EPANET's `tankstatus`).
    direction: Vec<Direction>,
    /// The slope floor of each link's law: [`SolverOptions::gradient_floor`] for the paper's
    /// components, [`SolverOptions::epanet_gradient_floor`] for EPANET's.
    floors: Vec<f64>,
    /// What each link is, found once: the links that touch a tank, and the EPANET valves
    /// (PRV, PSV, FCV) and pumps whose status a solve sets.
    at_tanks: Vec<usize>,
    regulating: Vec<usize>,
    epanet_pumps: Vec<usize>,
    /// The paper's control valves, each with whether the last solve's setting had it shut
    /// (below [`crate::components::Valve::MIN_OPENING`]) and the flow (m³/h, its magnitude) it
    /// passed at the end of the last solve in which it was open, for
    /// [`Solver::start_reopened_valves`].
    control_valves: Vec<(usize, bool, f64)>,
}

/// Which way a link may carry flow in a solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Direction {
    Both,
    Forward,
    Backward,
    Neither,
}

impl Direction {
    /// This direction with flow one way (`forward` or back) forbidden as well.
    fn without(self, forward: bool) -> Direction {
        match (self, forward) {
            (Direction::Both, true) => Direction::Backward,
            (Direction::Both, false) => Direction::Forward,
            (Direction::Forward, true) | (Direction::Backward, false) | (Direction::Neither, _) => Direction::Neither,
            (d, _) => d,
        }
    }

    /// Flow `q` with any part that runs a forbidden way taken out.
    fn clamp(self, q: f64) -> f64 {
        match self {
            Direction::Both => q,
            Direction::Forward => q.max(0.0),
            Direction::Backward => q.min(0.0),
            Direction::Neither => 0.0,
        }
    }

    /// Whether flow `q` (m³/h) runs a way it may not (beyond the hysteresis).
    fn forbids(self, q: f64) -> bool {
        match self {
            Direction::Both => false,
            Direction::Forward => q < -REVERSE_FLOW,
            Direction::Backward => q > REVERSE_FLOW,
            Direction::Neither => q != 0.0,
        }
    }
}

/// An emitter or a pressure-driven demand at a junction: a virtual link from the junction to a
/// virtual fixed head at its elevation, its flow the emitter's outflow or the delivered demand,
/// Q' = constant + conductance · (H' − ρ g z) for the trial.
#[derive(Debug, Clone, Copy)]
struct VirtualLink {
    /// Junction row and node index.
    row: usize,
    node: usize,
    /// The emitter's coefficient C (m³/h per bar^γ), or `None` for the junction's PDA demand.
    emitter: Option<f64>,
    /// Whether it carries flow this solve (a PDA demand only where the demand is positive).
    live: bool,
    conductance: f64,
    constant: f64,
}

impl Solver {
    pub fn new(network: &Network) -> Self {
        Self::with_options(network, SolverOptions::default())
    }

    pub fn with_options(network: &Network, options: SolverOptions) -> Self {
        let mut unknown = vec![None; network.nodes.len()];
        let mut junction_of = Vec::new();
        for (i, n) in network.nodes.iter().enumerate() {
            if n.fixed_head().is_none() {
                unknown[i] = Some(junction_of.len());
                junction_of.push(i);
            }
        }
        let edges: Vec<(usize, usize)> =
            network.links.iter().filter_map(|l| Some((unknown[l.from]?, unknown[l.to]?))).collect();
        let ldl = SparseLdl::new(junction_of.len(), &edges);
        let n = junction_of.len();
        let slot = |i: usize, j: usize| ldl.slot(i, j).expect("pattern holds every link");
        let plans = network
            .links
            .iter()
            .map(|l| {
                let (a, b) = (unknown[l.from], unknown[l.to]);
                let diag = |u: Option<usize>| u.map_or(ldl.nowhere(), |i| slot(i, i));
                LinkPlan {
                    from_diag: diag(a),
                    to_diag: diag(b),
                    between: a.zip(b).map_or(ldl.nowhere(), |(i, j)| slot(i, j)),
                    from_row: a.unwrap_or(n),
                    to_row: b.unwrap_or(n),
                    from_fixed: if a.is_none() { 1.0 } else { 0.0 },
                    to_fixed: if b.is_none() { 1.0 } else { 0.0 },
                }
            })
            .collect();
        let m = network.links.len();
        let diagonal = (0..n).map(|j| slot(j, j)).collect();
        let pda = matches!(network.options.demand_model, DemandModel::PressureDriven { .. });
        let virtual_link = |row: usize, node: usize, emitter: Option<f64>| VirtualLink {
            row,
            node,
            emitter,
            live: false,
            conductance: 0.0,
            constant: 0.0,
        };
        let virtuals = junction_of
            .iter()
            .enumerate()
            .flat_map(|(j, &node)| {
                let c = network.nodes[node].emitter();
                let emitter = (c > 0.0).then(|| virtual_link(j, node, Some(c)));
                emitter.into_iter().chain(pda.then(|| virtual_link(j, node, None)))
            })
            .collect();
        // Row vectors carry one scratch row (index n) for the fixed-head ends of links.
        Solver {
            diagonal,
            diagonal_sum: vec![0.0; n + 1],
            options,
            junction_of,
            plans,
            ldl,
            rhs: vec![0.0; n + 1],
            conductance: vec![0.0; m],
            constant: vec![0.0; m],
            imbalance: vec![0.0; n + 1],
            tail: LinearTail::new(m),
            fixed: vec![ControlStatus::Active; m],
            demand: vec![0.0; n],
            virtuals,
            holds: Vec::new(),
            next: vec![0.0; m],
            trial_heads: vec![0.0; network.nodes.len()],
            net: vec![0.0; n + 1],
            mismatch: 0.0,
            start_heads: vec![0.0; network.nodes.len()],
            fixed_range: (0.0, 0.0),
            sealed: SealedZones::new(n),
            direction: network
                .links
                .iter()
                .map(|l| if l.one_way { Direction::Forward } else { Direction::Both })
                .collect(),
            floors: network
                .links
                .iter()
                .map(|l| if l.kind.is_epanet() { options.epanet_gradient_floor } else { options.gradient_floor })
                .collect(),
            at_tanks: links_where(network, |l| {
                [l.from, l.to].iter().any(|&n| matches!(network.nodes[n].kind, crate::network::NodeKind::Tank(_)))
            }),
            regulating: links_where(network, |l| l.kind.regulates()),
            epanet_pumps: links_where(
                network,
                |l| matches!(&l.kind, LinkKind::Pump(p) if p.head != crate::pump_curve::PumpHead::Quadratic),
            ),
            control_valves: links_where(
                network,
                |l| matches!(&l.kind, LinkKind::Valve(v) if v.function == crate::valves::ValveFunction::Control),
            )
            .into_iter()
            .map(|k| (k, false, 0.0))
            .collect(),
        }
    }

    /// Forget what one solve leaves to the next — the fixed status each link had (a valve that
    /// regulated keeps its warm start) and the flow directions at full or empty tanks — so that
    /// the next solve is that of a solver new for `network`, the network it was made for.
    pub fn forget(&mut self, network: &Network) {
        self.fixed.fill(ControlStatus::Active);
        for (_, was_shut, last_flow) in &mut self.control_valves {
            (*was_shut, *last_flow) = (false, 0.0);
        }
        for &k in &self.at_tanks {
            self.direction[k] = if network.links[k].one_way { Direction::Forward } else { Direction::Both };
        }
    }

    pub fn options(&self) -> &SolverOptions {
        &self.options
    }

    /// Steady state for the actual `settings` (pump speeds, valve openings; one per link),
    /// starting from `state` and leaving the solution in it. The network's own statuses and
    /// demands; the fixed heads from `state.heads`.
    pub fn solve_steady(
        &mut self,
        network: &Network,
        settings: &[f64],
        state: &mut HydraulicState,
    ) -> Result<SolveStats, SolveError> {
        self.solve(network, &Conditions::settings(settings), None, state)
    }

    /// Steady state under `conditions` (settings, fixed statuses, demands), starting from
    /// `state` and leaving the solution in it; the fixed heads from `state.heads`.
    pub fn solve_steady_with(
        &mut self,
        network: &Network,
        conditions: &Conditions,
        state: &mut HydraulicState,
    ) -> Result<SolveStats, SolveError> {
        self.solve(network, conditions, None, state)
    }

    /// One implicit-Euler step of length `dt` (s) of the rigid-water-column dynamics: `state`
    /// holds the flows at the start of the step and receives those at its end.
    pub fn solve_step(
        &mut self,
        network: &Network,
        settings: &[f64],
        dt: f64,
        previous_flows: &[f64],
        state: &mut HydraulicState,
    ) -> Result<SolveStats, SolveError> {
        self.solve(network, &Conditions::settings(settings), Some((1.0 / dt, previous_flows)), state)
    }

    fn solve(
        &mut self,
        network: &Network,
        conditions: &Conditions,
        inertia: Option<(f64, &[f64])>,
        state: &mut HydraulicState,
    ) -> Result<SolveStats, SolveError> {
        let settings = conditions.settings;
        if let Some((k, &value)) = settings.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SolveError::BadSetting { link: network.links[k].id.clone(), value });
        }
        // A valve restarted active has no residual to show that its held head or flow is not
        // yet met: the first trial is then never taken as converged.
        let restarted = self.take_conditions(network, conditions, state);
        self.start_reopened_valves(network, settings, inertia.is_some(), state);
        self.start_heads.copy_from_slice(&state.heads);
        let fixed_heads = network.nodes.iter().zip(&state.heads).filter(|(n, _)| n.fixed_head().is_some());
        self.fixed_range =
            fixed_heads.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, &h)| (lo.min(h), hi.max(h)));
        let opts = self.options;
        let mut status_changed = restarted;
        let mut status_rounds = 0;
        let mut residual = f64::INFINITY;
        self.tail.reset();
        for iteration in 0..=opts.max_iterations {
            residual = self.linearise(network, settings, inertia, state);
            let fixed = &self.fixed;
            let n = self.junction_of.len();
            let spent = status_rounds >= opts.status_rounds;
            let converged = residual <= opts.head_tolerance
                && !status_changed
                && self.mass_balanced(state)
                && if spent {
                    let mut links = self.direction.iter().zip(&state.flows).zip(&state.status);
                    links.all(|((d, &q), &status)| status == LinkStatus::Closed || !d.forbids(q))
                } else {
                    !status_update(network, settings, fixed, &self.direction, state, StatusCheck::Test)
                        && !valve_status_update(network, settings, fixed, &self.regulating, state, true)
                };
            if converged {
                return Ok(self.finish(state, iteration, residual));
            }
            if iteration == opts.max_iterations {
                break;
            }
            self.ldl
                .factor()
                .map_err(|k| SolveError::Singular { node: network.nodes[self.junction_of[k]].id.clone() })?;
            self.ldl.solve(&mut self.rhs[..n]);
            // A long solve is damped: the full step of a fixed-point iteration (the rising branch
            // of a pump curve, see the module docs) can overshoot back and forth near zero flow.
            // A convex combination of two mass-balanced states balances mass too.
            // (A status change leaves mass unbalanced; the step after it is taken in full.)
            let step = if iteration < opts.damp_after || status_changed { 1.0 } else { opts.damping };
            self.tail.remember(state);
            let flow_change = self.advance(network, state, step);
            if status_changed || inertia.is_some() || iteration < LinearTail::FIRST_TRIAL {
                // A time step's trials converge fast (the inertance I/Δt dominates the slope):
                // the jump serves steady solves, and only those that Newton has not settled in
                // its first trials (a solve that converges by then is left exactly as Newton
                // takes it).
                self.tail.reset();
            } else {
                self.tail.extrapolate(state);
            }
            if !state.flows.iter().chain(&state.heads).all(|x| x.is_finite()) {
                return Err(SolveError::NotConverged { iterations: iteration + 1, residual: f64::INFINITY });
            }
            // Status checks as EPANET schedules them: every second trial at first, then only once
            // the trial has nearly converged for the present statuses, so that a link does not
            // chatter on the way; a bounded number of rounds, then closing only, so that it ends.
            // EPANET's stopping rule (its `hydsolve`), for a network that names its ACCURACY:
            // the trial's relative flow change is small enough, and a full status check then
            // changes nothing.
            let settled = network.options.accuracy.is_some_and(|accuracy| flow_change <= accuracy);
            let mode = if spent {
                StatusCheck::CloseOnly
            } else if status_rounds < ROUNDS_ALL_AT_ONCE {
                StatusCheck::All
            } else {
                StatusCheck::Worst
            };
            let every = if mode == StatusCheck::Worst { opts.one_link_round_every.max(1) } else { STATUS_EVERY };
            let due = settled
                || (iteration < 10 && iteration % 2 == 1)
                || residual <= opts.status_tolerance
                || iteration % STATUS_EVERY == STATUS_EVERY - 1
                || iteration % every == every - 1;
            status_changed = due && status_update(network, settings, &self.fixed, &self.direction, state, mode);
            // EPANET checks its regulating valves after every trial (`valvestatus`).
            status_changed |=
                !spent && valve_status_update(network, settings, &self.fixed, &self.regulating, state, false);
            status_rounds += usize::from(status_changed);
            if settled && !status_changed {
                return Ok(self.finish(state, iteration + 1, residual));
            }
            if iteration + 1 == opts.max_iterations * 3 / 4 && close_marginal_pump(network, settings, state) {
                // Last resort, rarely reached: a pump on the rising branch of its curve near zero
                // flow, at the fold where it can just about lift, keeps the iteration swinging.
                // It is taken as not lifting (its non-return valve shut), and statuses may only
                // close from here on.
                status_changed = true;
                status_rounds = opts.status_rounds;
            }
        }
        Err(SolveError::NotConverged { iterations: opts.max_iterations, residual })
    }

    /// The end of a converged solve after `iterations` trials: a flow within the status
    /// check's hysteresis that runs a way its link may not is set to 0.
    fn finish(&mut self, state: &mut HydraulicState, iterations: usize, residual: f64) -> SolveStats {
        for (k, shut, last_flow) in &mut self.control_valves {
            if !*shut {
                *last_flow = state.flows[*k].abs();
            }
        }
        // Within the hysteresis: no flow the wrong way (a closed link's leak aside).
        for ((q, d), &status) in state.flows.iter_mut().zip(&self.direction).zip(&state.status) {
            if status != LinkStatus::Closed {
                *q = d.clamp(*q);
            }
        }
        SolveStats { iterations, residual }
    }

    /// Take this solve's statuses and demands: a link fixed closed is closed (no flow), as is
    /// an EPANET pump at speed 0; an EPANET valve fixed open is open; a regulating valve whose
    /// fixed status has changed since the last solve starts active; any other two-way link is
    /// open. The demands of the junctions go into `self.demand` (and the state, unless PDA
    /// finds them), and an emitter without flow starts at what its present pressure drives.
    /// True where a valve was restarted active (from another status).
    fn take_conditions(&mut self, network: &Network, conditions: &Conditions, state: &mut HydraulicState) -> bool {
        let was_regulating: Vec<ControlStatus> = self.regulating.iter().map(|&k| self.fixed[k]).collect();
        for (k, link) in network.links.iter().enumerate() {
            self.fixed[k] = conditions.statuses.map_or(link.initial_status, |s| s[k]);
        }
        for &k in &self.epanet_pumps {
            if conditions.settings[k] <= 0.0 {
                self.fixed[k] = ControlStatus::Closed;
            }
        }
        for (k, link) in network.links.iter().enumerate() {
            match self.fixed[k] {
                ControlStatus::Closed => {
                    state.status[k] = LinkStatus::Closed;
                    state.flows[k] = 0.0;
                }
                ControlStatus::Open if link.kind.epanet_valve().is_some() => state.status[k] = LinkStatus::Open,
                _ if !link.one_way && !link.kind.regulates() => state.status[k] = LinkStatus::Open,
                _ => {}
            }
        }
        // A valve regulating since the last solve keeps its state (a warm start); one that was
        // fixed then starts active. One active that does not hold its setting in the state
        // given (a new setting, or a state from elsewhere) is restarted too.
        let mut restarted = false;
        for (&k, was) in self.regulating.iter().zip(was_regulating) {
            if self.fixed[k] == ControlStatus::Active && was != ControlStatus::Active {
                restarted |= state.status[k] != LinkStatus::Active;
                state.status[k] = LinkStatus::Active;
            }
            restarted |=
                state.status[k] == LinkStatus::Active && !holds_setting(network, k, conditions.settings[k], state);
        }
        for &k in &self.at_tanks {
            let link = &network.links[k];
            let mut direction = if link.one_way { Direction::Forward } else { Direction::Both };
            for (node, forward_fills) in [(link.to, true), (link.from, false)] {
                if let crate::network::NodeKind::Tank(t) = &network.nodes[node].kind {
                    let z = network.nodes[node].elevation;
                    let head = state.heads[node];
                    if !t.overflow && head >= (z + t.max_level) * BAR_PER_METRE {
                        direction = direction.without(forward_fills);
                    } else if head <= (z + t.min_level) * BAR_PER_METRE {
                        direction = direction.without(!forward_fills);
                    }
                }
            }
            self.direction[k] = direction;
        }
        let pda = matches!(network.options.demand_model, DemandModel::PressureDriven { .. });
        for (j, &node) in self.junction_of.iter().enumerate() {
            self.demand[j] = conditions.demands.map_or_else(|| network.nodes[node].demand(), |d| d[node]);
            if !pda || self.demand[j] <= 0.0 {
                state.demands[node] = self.demand[j];
            }
        }
        let gamma = network.options.emitter_exponent;
        for v in &self.virtuals {
            if let Some(c) = v.emitter.filter(|_| state.emitter_flows[v.node] == 0.0) {
                let p = network.nodes[v.node].pressure(state.heads[v.node]).max(0.0);
                state.emitter_flows[v.node] = (c * p.powf(gamma)).max(1e-3);
            }
        }
        restarted
    }

    /// Start each control valve that the last solve's setting had shut and this one's opens at
    /// the flow its present head difference drives, Q = √(|ΔH| / l) sign ΔH
    /// (`LinkKind::flow_for_head_loss`), as a reopened one-way link starts. A shut valve passes
    /// Q = 0 (and the extrapolated first guess 2 Q(t) − Q(t − Δt) of a valve shut at t runs
    /// backwards); from there, where h = l |Q| Q has no slope, Newton's step overshoots by
    /// orders of magnitude and each trial after only halves it back. On the 200-zone building,
    /// whose valves swing about their least opening (l ≈ 10¹¹ bar/(m³/h)², 10⁻⁵ m³/h, 15 bar
    /// across), such a step took 20 trials instead of 5. Only the first guess changes: the
    /// solve ends at the same solution, to its tolerances. The start is at most
    /// [`REOPENED_FLOW_RATIO`] times the flow the valve passed before it shut (none for a valve
    /// shut since the solver's first solve): where every valve of a plant at rest opens at
    /// once (the 1,000-agent district's first step), the heads at rest would drive flows that
    /// no pump delivers, and that start cost 2,000 trials a step instead of 3. Time steps
    /// only (`step`): a steady solve — the optimal benchmark's searches, the design's — starts
    /// as it always has, and so finds the same optimum to the last digits.
    fn start_reopened_valves(&mut self, network: &Network, settings: &[f64], step: bool, state: &mut HydraulicState) {
        for (k, was_shut, last_flow) in &mut self.control_valves {
            let link = &network.links[*k];
            let LinkKind::Valve(valve) = &link.kind else { continue };
            let shut = valve.valve_resistance(settings[*k]).is_none();
            if step && *was_shut && !shut && state.status[*k] != LinkStatus::Closed {
                let dh = state.heads[link.from] - state.heads[link.to];
                let driven = link.kind.flow_for_head_loss(settings[*k], dh);
                let most = REOPENED_FLOW_RATIO * *last_flow;
                state.flows[*k] = self.direction[*k].clamp(driven.clamp(-most, most));
            }
            *was_shut = shut;
        }
    }

    /// Assemble A and F about the current flows; return the largest energy residual of an open
    /// link (virtual links included), and leave each junction's mass imbalance in
    /// `self.imbalance`. A closed link adds its network's closed-link conductance (none by
    /// default); an active PRV or PSV holds its node's head with a large weight and draws its
    /// present flow from the other side (EPANET's `prvcoeff`), and finds its next flow from the
    /// held node's balance in [`Solver::advance`].
    fn linearise(
        &mut self,
        network: &Network,
        settings: &[f64],
        inertia: Option<(f64, &[f64])>,
        state: &HydraulicState,
    ) -> f64 {
        let opts = self.options;
        self.ldl.clear();
        self.holds.clear();
        let scratch = self.junction_of.len();
        self.rhs[scratch] = 0.0;
        self.imbalance[scratch] = 0.0;
        self.diagonal_sum[scratch] = 0.0;
        let pda = matches!(network.options.demand_model, DemandModel::PressureDriven { .. });
        for j in 0..self.junction_of.len() {
            // A PDA demand is a virtual link's flow (below), not a fixed outflow.
            let d = if pda && self.demand[j] > 0.0 { 0.0 } else { self.demand[j] };
            self.rhs[j] = -d;
            self.imbalance[j] = d;
            self.diagonal_sum[j] = 0.0;
        }
        let mut residual: f64 = 0.0;
        for (k, link) in network.links.iter().enumerate() {
            let q = state.flows[k];
            let dh = state.heads[link.from] - state.heads[link.to];
            let elevations = || (network.nodes[link.from].elevation, network.nodes[link.to].elevation);
            let coefficients = link_coefficients(link, &network.options, settings[k], q, state.status[k], elevations);
            let (p, c) = match coefficients {
                Coefficients::Law(law) => {
                    let (mut h, mut g) = (law.head_loss, law.slope);
                    if let Some((inv_dt, q_old)) = inertia {
                        let i_dt = link.kind.inertance() * inv_dt;
                        h += i_dt * (q - q_old[k]);
                        g += i_dt;
                    }
                    residual = residual.max((h - dh).abs());
                    let p = 1.0 / g.max(self.floors[k]);
                    (p, q - p * h)
                }
                // Exact after every step (an FCV's flow, a PBV's loss): no residual to count.
                Coefficients::Linear { conductance, constant } => (conductance, constant),
                // Shut tight, or EPANET's leak Q = c ΔH (`HydraulicOptions::closed_link_conductance`).
                Coefficients::Closed => (network.options.closed_link_conductance, 0.0),
                Coefficients::Holds { end, head } => {
                    let plan = &self.plans[k];
                    let (diag, row) = match end {
                        End::To => (plan.to_diag, plan.to_row),
                        End::From => (plan.from_diag, plan.from_row),
                    };
                    self.ldl.add(diag, HOLD_WEIGHT);
                    self.rhs[row] += HOLD_WEIGHT * head;
                    self.holds.push((k, end));
                    (0.0, q.max(0.0))
                }
            };
            self.conductance[k] = p;
            self.constant[k] = c;
            let plan = &self.plans[k];
            self.ldl.add(plan.from_diag, p);
            self.ldl.add(plan.to_diag, p);
            self.ldl.add(plan.between, -p);
            self.rhs[plan.from_row] += p * state.heads[link.to] * plan.to_fixed - c;
            self.rhs[plan.to_row] += p * state.heads[link.from] * plan.from_fixed + c;
            self.imbalance[plan.from_row] += q;
            self.imbalance[plan.to_row] -= q;
            self.diagonal_sum[plan.from_row] += p;
            self.diagonal_sum[plan.to_row] += p;
        }
        residual = residual.max(self.linearise_virtuals(network, state));
        self.hold_sealed_zones(network, settings, state);
        for (j, &node) in self.junction_of.iter().enumerate() {
            let eps = opts.head_damping * self.diagonal_sum[j] + opts.head_anchor;
            self.ldl.add(self.diagonal[j], eps);
            self.rhs[j] += eps * state.heads[node];
        }
        residual
    }

    /// Bring back each sealed zone of this trial — junctions that no conducting link joins to a
    /// fixed head, an emitter, a PDA demand or a regulating valve's held head — whose level a
    /// trial has put more than [`SEALED_HEAD_MARGIN`] beyond the range of the fixed heads: one
    /// junction r of the zone gets w (H'_r − T_r) in its mass balance, w = Σ P_r + 1 (m³/h per
    /// bar), which fixes the zone's level and leaves its differences to its links. T_r is r's
    /// head at the start of the solve, moved (by the zone's present head differences) just as
    /// far as the zone's closed one-way links need to stay closed: a pump or check valve into
    /// the zone closed needs H ≥ H_up + its shut-off head, one out of it H ≤ H_down − that.
    /// A sealed zone within the margin keeps the level the proximal term holds it at.
    ///
    /// Without it only the proximal term (10⁻¹⁰) would hold the level, which then stays where
    /// a trial put it before the zone was cut off: a nearly closed valve's trial heads run to
    /// 10⁵–10⁷ bar, and at |H| ≈ 2·10⁶ bar one ulp of a head (2⁻³² bar) times a floored
    /// conductance (10⁴ m³/h per bar) is 2·10⁻⁶ m³/h of false flow (`fluidmas soak` of the
    /// 20-zone building found it). The row balances at convergence: the zone's rows sum to
    /// w (H'_r − T_r) = −Σ demand, 0 without demand.
    fn hold_sealed_zones(&mut self, network: &Network, settings: &[f64], state: &HydraulicState) {
        let n = self.junction_of.len();
        // Only a zone whose reference junction lies beyond the margin is held, so where no
        // junction does (nearly every trial) there is nothing to find: the union–find over every
        // link below was 8 % of a 30-minute run of the 1,000-agent district
        // (`cargo bench -p experiments --bench scale_constant_pressure -- district`, perf).
        let range = self.fixed_range;
        if !self.junction_of.iter().any(|&node| beyond_margin(state.heads[node], range)) {
            return;
        }
        self.sealed.reset();
        for (plan, &p) in self.plans.iter().zip(&self.conductance) {
            if p > 0.0 {
                self.sealed.join(plan.from_row, plan.to_row);
            }
        }
        for v in self.virtuals.iter().filter(|v| v.live) {
            self.sealed.join(v.row, n);
        }
        for &(k, end) in &self.holds {
            let plan = &self.plans[k];
            self.sealed.join(if end == End::To { plan.to_row } else { plan.from_row }, n);
        }
        // Each sealed zone's reference junction (its first) and the bounds on its level.
        let mut any = false;
        for j in 0..n {
            let root = self.sealed.root(j);
            if root != n && self.sealed.reference[root] == usize::MAX {
                self.sealed.reference[root] = j;
                self.sealed.bounds[root] = (f64::NEG_INFINITY, f64::INFINITY);
                any = true;
            }
        }
        if !any {
            return;
        }
        for (k, link) in network.links.iter().enumerate() {
            let forward = match self.direction[k] {
                _ if state.status[k] != LinkStatus::Closed || self.fixed[k] == ControlStatus::Closed => continue,
                Direction::Forward => true,
                Direction::Backward => false,
                _ => continue,
            };
            let opening = if forward { link.opening_head(settings[k]).unwrap_or(0.0) } else { 0.0 };
            let plan = &self.plans[k];
            // Stays closed while H_from − H_to + opening ≤ 0 (forward) or H_to − H_from ≤ 0.
            for (row, node, other, sign) in
                [(plan.from_row, link.from, link.to, 1.0), (plan.to_row, link.to, link.from, -1.0)]
            {
                if row == n {
                    continue;
                }
                let root = self.sealed.root(row);
                if root == n {
                    continue;
                }
                let r = self.junction_of[self.sealed.reference[root]];
                // The bound on this end's head, then on the reference's by their difference.
                let limit = state.heads[other] - sign * opening - (state.heads[node] - state.heads[r]);
                let (lo, hi) = &mut self.sealed.bounds[root];
                if (sign > 0.0) == forward {
                    *hi = hi.min(limit);
                } else {
                    *lo = lo.max(limit);
                }
            }
        }
        for j in 0..n {
            let root = self.sealed.root(j);
            if root == n || self.sealed.reference[root] != j {
                continue;
            }
            let (lo, hi) = self.sealed.bounds[root];
            if !beyond_margin(state.heads[self.junction_of[j]], range) {
                continue;
            }
            let target = self.start_heads[self.junction_of[j]].min(hi).max(lo);
            let w = self.diagonal_sum[j] + 1.0;
            self.ldl.add(self.diagonal[j], w);
            self.rhs[j] += w * target;
        }
    }

    /// Whether this trial's mass balance (and PDA demands) holds: at every junction j to
    /// [`SolverOptions::mass_tolerance`], or where that is beyond rounding, to what rounding
    /// allows there, 16 ε Σ P_j H_max, the error of the flows Q = c + P ΔH of its links (and
    /// emitter, PDA demand) with their conductances Σ P_j and the trial's highest head H_max.
    /// Junction by junction: one leak's emitter at nearly no flow (P = 10⁸ m³/h per bar, its
    /// floored slope) must not excuse an imbalance of 10⁻⁶ m³/h at a junction far from it.
    fn mass_balanced(&self, state: &HydraulicState) -> bool {
        let n = self.junction_of.len();
        let highest = state.heads.iter().fold(0.0f64, |h, x| h.max(x.abs()));
        let rounding = 16.0 * f64::EPSILON * highest;
        // A PDA demand's mismatch d(p) − d to the rounding of the largest virtual conductance.
        let virtual_conductance = self.virtuals.iter().fold(0.0f64, |p, v| p.max(v.conductance));
        if self.mismatch > self.options.mass_tolerance.max(rounding * virtual_conductance) {
            return false;
        }
        self.imbalance[..n]
            .iter()
            .zip(&self.diagonal_sum)
            .all(|(r, &p)| r.abs() <= self.options.mass_tolerance.max(rounding * p))
    }

    /// The emitters' and PDA demands' virtual links, each from its junction to a fixed head at
    /// its elevation (EPANET's `emittercoeffs`, `demandcoeffs`): an emitter by Newton on its
    /// head loss, a demand by Newton on d(p). Returns the emitters' largest energy residual
    /// (bar), and leaves the demands' largest mismatch |d(p) − d| (m³/h) in `self.mismatch`.
    fn linearise_virtuals(&mut self, network: &Network, state: &HydraulicState) -> f64 {
        let gamma = network.options.emitter_exponent;
        let model = network.options.demand_model;
        let floor = self.options.epanet_gradient_floor;
        let mut residual: f64 = 0.0;
        self.mismatch = 0.0;
        for v in &mut self.virtuals {
            let base = network.nodes[v.node].elevation * BAR_PER_METRE;
            let pressure = state.heads[v.node] - base;
            let q = match v.emitter {
                Some(c) => {
                    let q = state.emitter_flows[v.node];
                    let (h, g) = emitter_head_loss(q, c, gamma);
                    residual = residual.max((h - pressure).abs());
                    v.conductance = 1.0 / g.max(floor);
                    v.constant = q - v.conductance * h;
                    q
                }
                None if self.demand[v.row] > 0.0 => {
                    let q = state.demands[v.node];
                    let (d, slope) = model.demand_and_slope(self.demand[v.row], pressure);
                    self.mismatch = self.mismatch.max((d - q).abs());
                    v.conductance = slope.min(1.0 / floor);
                    v.constant = d - v.conductance * pressure;
                    q
                }
                None => {
                    (v.live, v.conductance, v.constant) = (false, 0.0, 0.0);
                    continue;
                }
            };
            v.live = true;
            self.ldl.add(self.diagonal[v.row], v.conductance);
            self.rhs[v.row] += v.conductance * base - v.constant;
            self.imbalance[v.row] += q;
            self.diagonal_sum[v.row] += v.conductance;
        }
        residual
    }

    /// The flows of the next trial into `self.next` from its `heads` (every node): each link's
    /// linearised law, then each active PRV (PSV) the flow that balances its held node.
    fn next_flows(&mut self, network: &Network, heads: &[f64]) {
        for (k, link) in network.links.iter().enumerate() {
            self.next[k] = self.constant[k] + self.conductance[k] * (heads[link.from] - heads[link.to]);
        }
        if !self.holds.is_empty() {
            let n = self.junction_of.len();
            self.net[..=n].fill(0.0);
            for (k, plan) in self.plans.iter().enumerate() {
                if !self.holds.iter().any(|&(h, _)| h == k) {
                    self.net[plan.from_row] -= self.next[k];
                    self.net[plan.to_row] += self.next[k];
                }
            }
            for (j, d) in self.demand.iter().enumerate() {
                self.net[j] -= d;
            }
            for v in self.virtuals.iter().filter(|v| v.live) {
                let q = v.constant + v.conductance * (heads[v.node] - virtual_base(network, v));
                self.net[v.row] -= q;
                if v.emitter.is_none() {
                    self.net[v.row] += self.demand[v.row]; // a virtual flow, not a fixed demand
                }
            }
            for &(k, end) in &self.holds {
                let plan = &self.plans[k];
                self.next[k] = match end {
                    End::To => -self.net[plan.to_row],
                    End::From => self.net[plan.from_row],
                };
            }
        }
    }

    /// Move `state` by `step` (1: Newton's full step) toward the trial's solution in `self.rhs`:
    /// heads, link flows and virtual flows. A convex combination of two mass-balanced states
    /// balances mass too. Returns the step's relative flow change Σ|ΔQ| / Σ|Q| over links and
    /// virtual links (Σ|ΔQ| alone where Σ|Q| ≤ 1e-9 m³/h: no flow to compare with), EPANET's
    /// measure of convergence (`newflows`).
    fn advance(&mut self, network: &Network, state: &mut HydraulicState, step: f64) -> f64 {
        let (mut change, mut total) = (0.0, 0.0);
        if step == 1.0 {
            for (j, &node) in self.junction_of.iter().enumerate() {
                state.heads[node] = self.rhs[j];
            }
            self.next_flows(network, &state.heads);
            for (q, &full) in state.flows.iter_mut().zip(&self.next) {
                change += (full - *q).abs();
                total += full.abs();
                *q = full;
            }
        } else {
            let mut trial = std::mem::take(&mut self.trial_heads);
            trial.copy_from_slice(&state.heads);
            for (j, &node) in self.junction_of.iter().enumerate() {
                trial[node] = self.rhs[j];
            }
            self.next_flows(network, &trial);
            for (q, &full) in state.flows.iter_mut().zip(&self.next) {
                let dq = step * (full - *q);
                *q += dq;
                change += dq.abs();
                total += q.abs();
            }
            for &node in &self.junction_of {
                state.heads[node] += step * (trial[node] - state.heads[node]);
            }
            self.trial_heads = trial;
        }
        for v in &self.virtuals {
            let full = v.constant + v.conductance * (self.rhs[v.row] - virtual_base(network, v));
            let flow = match v.emitter {
                Some(_) => &mut state.emitter_flows[v.node],
                None if v.live => &mut state.demands[v.node],
                None => continue,
            };
            let dq = step * (full - *flow);
            *flow += dq;
            change += dq.abs();
            total += flow.abs();
        }
        if total > NO_FLOW { change / total } else { change }
    }
}

/// The fixed head (bar) at the far end of a virtual link: the junction's elevation.
fn virtual_base(network: &Network, v: &VirtualLink) -> f64 {
    network.nodes[v.node].elevation * BAR_PER_METRE
}

/// A reopened control valve starts at no more than this times the flow it passed before it
/// shut ([`Solver::start_reopened_valves`]).
const REOPENED_FLOW_RATIO: f64 = 2.0;

/// How far beyond the range of the fixed heads (bar) a sealed zone's level may be left: far
/// above any head a rigid-column transient of a real plant reaches, and where a head's ulp
/// (1.4·10⁻¹⁴ bar) times a floored conductance (10⁴ m³/h per bar) is still 10⁻¹⁰ m³/h.
const SEALED_HEAD_MARGIN: f64 = 100.0;

/// Whether `head` (bar) is not within [`SEALED_HEAD_MARGIN`] of the range (low, high) of the
/// fixed heads (a head that is not a number is not within it).
fn beyond_margin(head: f64, (low, high): (f64, f64)) -> bool {
    !(head >= low - SEALED_HEAD_MARGIN && head <= high + SEALED_HEAD_MARGIN)
}

/// The junction rows joined by conducting links (union–find with path halving); row `n`, the
/// scratch row of the fixed-head ends, stands for every fixed head and stays its set's root.
/// Per root of a sealed zone: its reference row and the bounds on the reference's head (bar).
#[derive(Debug, Clone)]
struct SealedZones {
    parent: Vec<usize>,
    reference: Vec<usize>,
    bounds: Vec<(f64, f64)>,
}

impl SealedZones {
    fn new(rows: usize) -> Self {
        SealedZones {
            parent: (0..=rows).collect(),
            reference: vec![usize::MAX; rows + 1],
            bounds: vec![(f64::NEG_INFINITY, f64::INFINITY); rows + 1],
        }
    }

    fn reset(&mut self) {
        for (i, p) in self.parent.iter_mut().enumerate() {
            *p = i;
        }
        self.reference.fill(usize::MAX);
    }

    fn root(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    /// Join the sets of rows `a` and `b`, under the larger root (so the fixed row stays root).
    fn join(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.root(a), self.root(b));
        if ra != rb {
            self.parent[ra.min(rb)] = ra.max(rb);
        }
    }
}

/// Aitken extrapolation of a linearly converging tail. Where Newton cannot be used — a pump on
/// the rising branch of its curve (a floored slope, see the module docs), a link at the
/// zero-flow root of a quadratic law — the trials converge linearly, x_k − x* ≈ ρ^k e with one
/// slowest mode. The ratio is measured on successive changes of the flows,
/// ρ = ⟨δ_k, δ_{k−1}⟩ / ⟨δ_{k−1}, δ_{k−1}⟩; once two successive ratios agree, the limit
/// Q* ≈ Q_k + ρ/(1 − ρ) δ_k is taken in one jump, of the flows only: the next trial's heads
/// follow from them, and a junction cut off from every source (whose head only the proximal
/// term holds) is left where it is. An affine combination of two mass-balanced flow vectors
/// balances mass too; the jump is a first guess for the next trial, which tests it like any
/// other.
#[derive(Debug, Clone)]
struct LinearTail {
    /// Flows before the present trial's step.
    flows: Vec<f64>,
    /// The previous step of the flows, δ_{k−1}, and the ratio measured then.
    last_step: Vec<f64>,
    steps_seen: usize,
    last_ratio: f64,
}

impl LinearTail {
    /// Trials before the first jump is considered.
    const FIRST_TRIAL: usize = 50;
    /// Two ratios agree when within this fraction of each other.
    const AGREEMENT: f64 = 0.02;
    /// Largest ratio extrapolated (a jump of at most ρ/(1 − ρ) = 199 steps).
    const MAX_RATIO: f64 = 0.995;

    fn new(links: usize) -> Self {
        LinearTail { flows: vec![0.0; links], last_step: vec![0.0; links], steps_seen: 0, last_ratio: f64::NAN }
    }

    fn reset(&mut self) {
        self.steps_seen = 0;
    }

    /// Keep the state before a trial's step.
    fn remember(&mut self, state: &HydraulicState) {
        self.flows.copy_from_slice(&state.flows);
    }

    /// After a regular step: measure its ratio to the previous one and, where two ratios
    /// agree, jump `state` to the extrapolated limit.
    fn extrapolate(&mut self, state: &mut HydraulicState) {
        let (mut cross, mut last, mut now) = (0.0, 0.0, 0.0);
        for ((&q, &q0), &d0) in state.flows.iter().zip(&self.flows).zip(&self.last_step) {
            let d = q - q0;
            cross += d * d0;
            last += d0 * d0;
            now += d * d;
        }
        let ratio = if self.steps_seen > 0 && last > 0.0 { cross / last } else { f64::NAN };
        let agrees = (ratio - self.last_ratio).abs() <= Self::AGREEMENT * ratio;
        // Aligned steps only: a ratio of the norms far from |ρ| means several modes at once.
        let aligned = cross * cross >= (1.0 - Self::AGREEMENT) * last * now;
        if self.steps_seen >= 2 && agrees && aligned && ratio > 0.0 && ratio <= Self::MAX_RATIO {
            let jump = ratio / (1.0 - ratio);
            for (q, &q0) in state.flows.iter_mut().zip(&self.flows) {
                *q += jump * (*q - q0);
            }
            self.steps_seen = 0;
            return;
        }
        for ((d0, &q), &q0) in self.last_step.iter_mut().zip(&state.flows).zip(&self.flows) {
            *d0 = q - q0;
        }
        self.last_ratio = ratio;
        self.steps_seen += 1;
    }
}

/// Hysteresis of the status check, against chattering where a one-way link sits at exactly zero
/// flow with exactly its opening head across it (both statuses are then right, and rounding
/// would flip it every check): it closes only below −REVERSE_FLOW (m³/h) and opens only above
/// OPEN_MARGIN (bar). A converged open link's flow in [−REVERSE_FLOW, 0) is then set to 0.
const REVERSE_FLOW: f64 = 1e-10;
const OPEN_MARGIN: f64 = 1e-9;

/// What a status check does with the links whose status is wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StatusCheck {
    /// Only tell whether any is wrong.
    Test,
    /// Change all of them (the first rounds: most changes are plain).
    All,
    /// Change the worst one only, a reversed flow before a closed link that would open. Several
    /// changes at once can cycle, as one change alters what the others should be.
    Worst,
    /// Close every link with reversed flow, open none: once the rounds are spent. Closing only
    /// is monotone, so the solve ends, with no reverse flow, at worst with a link closed that a
    /// degenerate zero-flow zone would let open (rare: stopped pumps, zones without a source).
    CloseOnly,
}

/// Total flow (m³/h) below which a trial's flow change is not taken relative to it.
const NO_FLOW: f64 = 1e-9;

/// A status check every this many trials, whatever the residual: a solve that does not settle
/// for the present statuses may be waiting for one to change.
const STATUS_EVERY: usize = 10;

/// Rounds of a solve that change every wrong status at once before [`StatusCheck::Worst`].
const ROUNDS_ALL_AT_ONCE: usize = 5;

/// EPANET-style status check of the links whose flow direction is bounded (pumps, check
/// valves, links into outlets; links at a full or empty tank) after a trial; true if any status
/// is (`Test`) or was changed. A link closes when its flow runs a forbidden way, and opens when
/// the head across it (plus a pump's shut-off head) would drive flow an allowed way. Valves
/// closed by their setting are handled by the link law itself, links fixed closed not at all.
fn status_update(
    network: &Network,
    settings: &[f64],
    fixed: &[ControlStatus],
    direction: &[Direction],
    state: &mut HydraulicState,
    mode: StatusCheck,
) -> bool {
    let mut worst: Option<(usize, bool, f64)> = None;
    let mut changed = false;
    for (k, link) in network.links.iter().enumerate() {
        if direction[k] == Direction::Both || fixed[k] == ControlStatus::Closed {
            continue;
        }
        let (close, score) = match state.status[k] {
            LinkStatus::Open if direction[k].forbids(state.flows[k]) => (true, state.flows[k].abs()),
            LinkStatus::Closed if mode != StatusCheck::CloseOnly => {
                let dh = state.heads[link.from] - state.heads[link.to];
                let drive = match direction[k] {
                    Direction::Forward => dh + link.opening_head(settings[k]).unwrap_or(0.0),
                    Direction::Backward => -dh,
                    _ => continue,
                };
                if drive <= OPEN_MARGIN {
                    continue;
                }
                (false, drive)
            }
            _ => continue,
        };
        match mode {
            StatusCheck::Test => return true,
            StatusCheck::All | StatusCheck::CloseOnly => {
                set_status(network, settings, direction[k], state, k, close);
                changed = true;
            }
            StatusCheck::Worst => {
                if worst.is_none_or(|(_, c, s)| (close, score) > (c, s)) {
                    worst = Some((k, close, score));
                }
            }
        }
    }
    if let Some((k, close, _)) = worst {
        set_status(network, settings, direction[k], state, k, close);
        changed = true;
    }
    changed
}

/// Whether active EPANET valve `k` holds its `setting` in `state`: a PRV the head at its
/// downstream end, z₂ + setting (bar), a PSV at its upstream end, z₁ + setting, each within
/// [`HELD_HEAD_TOLERANCE`]; an FCV its flow, within [`HELD_FLOW_TOLERANCE`] of it. Other valves
/// hold no setting of their own.
fn holds_setting(network: &Network, k: usize, setting: f64, state: &HydraulicState) -> bool {
    let link = &network.links[k];
    let Some(valve) = link.kind.epanet_valve() else { return true };
    let held_head = |node: usize| (state.heads[node] - network.nodes[node].elevation * BAR_PER_METRE - setting).abs();
    match valve.kind {
        EpanetValveKind::PressureReducing => held_head(link.to) <= HELD_HEAD_TOLERANCE,
        EpanetValveKind::PressureSustaining => held_head(link.from) <= HELD_HEAD_TOLERANCE,
        EpanetValveKind::FlowControl => {
            (state.flows[k] - setting).abs() <= HELD_FLOW_TOLERANCE * setting.abs().max(1.0)
        }
        _ => true,
    }
}

/// How near (bar) an active PRV or PSV must hold its head to count as holding it at the start
/// of a solve ([`holds_setting`]); a nearer one only costs the solve a trial.
const HELD_HEAD_TOLERANCE: f64 = 1e-6;

/// How near, relative to the setting (or in m³/h below 1 m³/h), an active FCV must pass its
/// setting to count as holding it at the start of a solve.
const HELD_FLOW_TOLERANCE: f64 = 1e-6;

/// EPANET 2.2's status check of the PRVs, PSVs and FCVs that regulate (not fixed open or
/// closed): [`prv_status`], [`psv_status`], [`fcv_status`]. True if a status is (`test`) or
/// was changed. A valve that closes passes no flow; one that opens from closed starts at the
/// flow its open law drives.
fn valve_status_update(
    network: &Network,
    settings: &[f64],
    fixed: &[ControlStatus],
    regulating: &[usize],
    state: &mut HydraulicState,
    test: bool,
) -> bool {
    let mut changed = false;
    for &k in regulating {
        let link = &network.links[k];
        let Some(valve) = link.kind.epanet_valve().filter(|_| fixed[k] == ControlStatus::Active) else {
            continue;
        };
        let (q, h1, h2, s) = (state.flows[k], state.heads[link.from], state.heads[link.to], settings[k]);
        let z = |node: usize| network.nodes[node].elevation * BAR_PER_METRE;
        let open_loss = valve.open_loss() * q * q;
        let status = state.status[k];
        let next = match valve.kind {
            EpanetValveKind::PressureReducing => prv_status(status, q, h1, h2, z(link.to) + s, open_loss),
            EpanetValveKind::PressureSustaining => psv_status(status, q, h1, h2, z(link.from) + s, open_loss),
            EpanetValveKind::FlowControl => fcv_status(status, q, h1, h2, s, valve.open_loss()),
            _ => continue,
        };
        if next == status {
            continue;
        }
        if test {
            return true;
        }
        changed = true;
        state.status[k] = next;
        match (status, next) {
            (_, LinkStatus::Closed) => state.flows[k] = 0.0,
            (LinkStatus::Closed, _) => state.flows[k] = link.kind.flow_for_head_loss(s, h1 - h2).max(0.0),
            _ => {}
        }
    }
    changed
}

/// Close the open pump with the least flow among those on the rising branch of their curve
/// (Q < α2 n / (2 |α1|)); true if there was one.
fn close_marginal_pump(network: &Network, settings: &[f64], state: &mut HydraulicState) -> bool {
    let candidate = network
        .links
        .iter()
        .enumerate()
        .filter(|&(k, _)| state.status[k] == LinkStatus::Open)
        .filter_map(|(k, l)| match &l.kind {
            LinkKind::Pump(p) if p.pump_head_slope(state.flows[k], settings[k]) > 0.0 => {
                Some((k, state.flows[k].abs()))
            }
            _ => None,
        })
        .min_by(|a, b| a.1.total_cmp(&b.1));
    match candidate {
        Some((k, _)) => {
            set_status(network, settings, Direction::Forward, state, k, true);
            true
        }
        None => false,
    }
}

fn set_status(
    network: &Network,
    settings: &[f64],
    direction: Direction,
    state: &mut HydraulicState,
    k: usize,
    close: bool,
) {
    if close {
        state.status[k] = LinkStatus::Closed;
        state.flows[k] = 0.0;
    } else {
        let link = &network.links[k];
        let dh = state.heads[link.from] - state.heads[link.to];
        state.status[k] = LinkStatus::Open;
        // Start from the flow the present head difference would drive: from Q = 0 a Newton
        // step on a quadratic law would overshoot by orders of magnitude.
        let q = link.kind.flow_for_head_loss(settings[k], dh);
        state.flows[k] = if direction == Direction::Backward { q.min(0.0) } else { q.max(0.0) };
    }
}

/// The indices of the links for which `pick` holds.
fn links_where(network: &Network, pick: impl Fn(&crate::network::Link) -> bool) -> Vec<usize> {
    (0..network.links.len()).filter(|&k| pick(&network.links[k])).collect()
}

/// Largest mass imbalance |Σ Q_in − Σ Q_out − demand| over junctions (m³/h).
pub fn mass_imbalance(network: &Network, flows: &[f64]) -> f64 {
    let mut net = vec![0.0; network.nodes.len()];
    for (k, l) in network.links.iter().enumerate() {
        net[l.from] -= flows[k];
        net[l.to] += flows[k];
    }
    network
        .nodes
        .iter()
        .zip(&net)
        .filter(|(n, _)| n.fixed_head().is_none())
        .map(|(n, inflow)| (inflow - n.demand()).abs())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::file::parse_network;
    use crate::units::BAR_PER_METRE;
    use std::path::Path;

    const GF80: &str = r#"alpha_m = [-0.065158, 0.34196, 8.1602]
beta = [-0.14637, 1.1881, 23.0824, 53.0304, 6.0431]
n_min = 0.4
p_max = 250.0"#;

    fn net(toml: &str) -> Network {
        parse_network(toml, Path::new("test.toml")).unwrap_or_else(|e| panic!("{e}"))
    }

    fn steady(net: &Network, settings: &[f64]) -> (HydraulicState, SolveStats) {
        let mut state = HydraulicState::cold(net);
        let stats = Solver::new(net).solve_steady(net, settings, &mut state).unwrap_or_else(|e| panic!("{e}"));
        assert!(mass_imbalance(net, &state.flows) < 1e-9);
        (state, stats)
    }

    fn flow(net: &Network, state: &HydraulicState, id: &str) -> f64 {
        state.flows[net.link(id).unwrap()]
    }

    #[test]
    fn pipe_between_two_reservoirs() {
        // Two pipes in series through a junction: Q = sqrt(ΔH / (l1 + l2)).
        let n = net(r#"name = "t"
[[nodes]]
id = "a"
type = "reservoir"
elevation = 10.0
[[nodes]]
id = "m"
type = "junction"
elevation = 3.0
[[nodes]]
id = "b"
type = "reservoir"
elevation = 0.0
pressure = 0.2
[[links]]
id = "p1"
type = "pipe"
from = "a"
to = "m"
resistance = 0.01
[[links]]
id = "p2"
type = "pipe"
from = "m"
to = "b"
resistance = 0.03
[[links]]
id = "direct"
type = "pipe"
from = "b"
to = "a"
resistance = 0.5
"#);
        let (s, _) = steady(&n, &n.initial_settings());
        let dh = 10.0 * BAR_PER_METRE - 0.2;
        let q = (dh / 0.04).sqrt();
        assert!((flow(&n, &s, "p1") - q).abs() < 1e-9);
        assert!((flow(&n, &s, "p2") - q).abs() < 1e-9);
        assert!((flow(&n, &s, "direct") + (dh / 0.5).sqrt()).abs() < 1e-9, "reverse flow b → a");
        let hm = s.heads[n.node("m").unwrap()];
        assert!((hm - (10.0 * BAR_PER_METRE - 0.01 * q * q)).abs() < 1e-9);
    }

    fn pumps_into_riser(count: usize) -> Network {
        let mut t = String::from(
            r#"name = "parallel"
[[nodes]]
id = "sump"
type = "reservoir"
elevation = 0.0
[[nodes]]
id = "header"
type = "junction"
elevation = 0.0
[[nodes]]
id = "top"
type = "reservoir"
elevation = 3.0
[[links]]
id = "riser"
type = "pipe"
from = "header"
to = "top"
resistance = 0.002
"#,
        );
        for k in 0..count {
            t += &format!("[[links]]\nid = \"pump{k}\"\ntype = \"pump\"\nfrom = \"sump\"\nto = \"header\"\n{GF80}\n");
        }
        net(&t)
    }

    #[test]
    fn two_identical_pumps_in_parallel() {
        // Each pump: α1 Q² + α2 Q n + α3 n² = Δz + l (2Q)² → a quadratic in Q.
        let n = pumps_into_riser(2);
        let (s, _) = steady(&n, &n.initial_settings());
        let [a1, a2, a3] = [-0.065158, 0.34196, 8.1602].map(|x| x * BAR_PER_METRE);
        let (a, b, c) = (a1 - 4.0 * 0.002, a2, a3 - 3.0 * BAR_PER_METRE);
        let q = (-b - (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
        assert!((flow(&n, &s, "pump0") - q).abs() < 1e-8, "{} vs {q}", flow(&n, &s, "pump0"));
        assert!((flow(&n, &s, "pump1") - q).abs() < 1e-8);
        assert!((flow(&n, &s, "riser") - 2.0 * q).abs() < 1e-8);
        // A single pump working against the same header head delivers half the flow.
        let head = s.heads[n.node("header").unwrap()];
        let single = (-b - (b * b - 4.0 * a1 * (a3 - head)).sqrt()) / (2.0 * a1);
        assert!((single - q).abs() < 1e-8);
    }

    #[test]
    fn affinity_laws_against_a_pure_friction_system() {
        // Static head 0: the system curve Δp = k Q² passes through the origin, so the operating
        // point scales as Q ∝ n and Δp ∝ n².
        let n = net(&format!(
            r#"name = "affinity"
[[nodes]]
id = "sump"
type = "reservoir"
elevation = 0.0
[[nodes]]
id = "j"
type = "junction"
elevation = 0.0
[[nodes]]
id = "out"
type = "outlet"
elevation = 0.0
[[links]]
id = "pump"
type = "pump"
from = "sump"
to = "j"
{GF80}
[[links]]
id = "load"
type = "pipe"
from = "j"
to = "out"
resistance = 0.02
"#
        ));
        let pump = n.link("pump").unwrap();
        let at = |speed: f64| {
            let mut settings = n.initial_settings();
            settings[pump] = speed;
            let (s, _) = steady(&n, &settings);
            (s.flows[pump], s.heads[n.node("j").unwrap()])
        };
        let (q1, h1) = at(1.0);
        for speed in [0.4, 0.6, 0.85] {
            let (q, h) = at(speed);
            assert!((q / q1 - speed).abs() < 1e-9, "Q ratio {} at n = {speed}", q / q1);
            assert!((h / h1 - speed * speed).abs() < 1e-9);
        }
    }

    #[test]
    fn a_pump_that_cannot_lift_passes_no_flow() {
        // Lift 9 m > shut-off head 8.16 m: the non-return valve holds, flow exactly 0.
        let n = pumps_into_riser(1);
        let mut n2 = n.clone();
        let top = n2.node("top").unwrap();
        n2.nodes[top].elevation = 9.0;
        let (s, _) = steady(&n2, &n2.initial_settings());
        assert_eq!(flow(&n2, &s, "pump0"), 0.0);
        assert_eq!(s.status[n2.link("pump0").unwrap()], LinkStatus::Closed);
        assert!(flow(&n2, &s, "riser").abs() < 1e-9);
        // At 8 m it lifts.
        n2.nodes[top].elevation = 8.0;
        let (s, _) = steady(&n2, &n2.initial_settings());
        assert!(flow(&n2, &s, "pump0") > 0.1);
    }

    #[test]
    fn a_check_valve_blocks_reverse_flow() {
        let n = net(r#"name = "cv"
[[nodes]]
id = "low"
type = "reservoir"
elevation = 0.0
[[nodes]]
id = "high"
type = "reservoir"
elevation = 5.0
[[nodes]]
id = "j"
type = "junction"
elevation = 0.0
[[links]]
id = "cv"
type = "check_valve"
from = "low"
to = "j"
resistance = 0.01
[[links]]
id = "pipe"
type = "pipe"
from = "j"
to = "high"
resistance = 0.01
"#);
        let (s, _) = steady(&n, &n.initial_settings());
        assert_eq!(flow(&n, &s, "cv"), 0.0);
        assert!(flow(&n, &s, "pipe").abs() < 1e-9);
        // The junction sits at the high reservoir's head.
        assert!((s.heads[n.node("j").unwrap()] - 5.0 * BAR_PER_METRE).abs() < 1e-6);
    }

    #[test]
    fn a_warm_start_at_the_solution_takes_no_iteration() {
        let n = pumps_into_riser(2);
        let settings = n.initial_settings();
        let (mut s, stats) = steady(&n, &settings);
        assert!(stats.iterations > 2);
        let again = Solver::new(&n).solve_steady(&n, &settings, &mut s).unwrap();
        assert_eq!(again.iterations, 0);
    }

    #[test]
    fn a_nan_setting_is_a_typed_error() {
        let n = pumps_into_riser(1);
        let mut settings = n.initial_settings();
        settings[n.link("pump0").unwrap()] = f64::NAN;
        let mut s = HydraulicState::cold(&n);
        let err = Solver::new(&n).solve_steady(&n, &settings, &mut s).unwrap_err();
        assert!(matches!(err, SolveError::BadSetting { ref link, .. } if link == "pump0"), "{err}");
    }

    #[test]
    fn non_convergence_is_a_typed_error_with_the_residual() {
        let n = pumps_into_riser(2);
        let options = SolverOptions { max_iterations: 1, ..SolverOptions::default() };
        let mut s = HydraulicState::cold(&n);
        let err = Solver::with_options(&n, options).solve_steady(&n, &n.initial_settings(), &mut s).unwrap_err();
        match err {
            SolveError::NotConverged { iterations, residual } => {
                assert_eq!(iterations, 1);
                assert!(residual.is_finite() && residual > 0.0);
            }
            other => panic!("{other}"),
        }
    }

    /// A dead-end stub (floored slope, P = 10⁴ m³/h per bar) off a fed junction, and far from
    /// it a dead-end EPANET pipe (P = 10⁸, its floor 10⁻⁸): the rounding allowance of the
    /// pipe's conductance must not excuse 10⁻⁶ m³/h of false flow in the stub. Before the mass
    /// check went junction by junction, 16 ε 10⁸ · 3.9 bar = 1.4·10⁻⁶ m³/h did (the soak of the
    /// 20-zone building, period 5,472 after a leak's emitter had appeared: 1.2·10⁻⁶ m³/h).
    #[test]
    fn a_far_conductance_does_not_excuse_an_imbalance() {
        let n = net(r#"name = "stub"
[[nodes]]
id = "src"
type = "reservoir"
elevation = 40.0
[[nodes]]
id = "a"
type = "junction"
elevation = 0.0
[[nodes]]
id = "b"
type = "junction"
elevation = 0.0
[[nodes]]
id = "c"
type = "junction"
elevation = 0.0
[[nodes]]
id = "out"
type = "outlet"
elevation = 0.0
[[links]]
id = "feed"
type = "pipe"
from = "src"
to = "a"
resistance = 0.01
[[links]]
id = "draw"
type = "pipe"
from = "a"
to = "out"
resistance = 0.05
[[links]]
id = "stub"
type = "pipe"
from = "a"
to = "b"
resistance = 0.01
[[links]]
id = "far"
type = "pipe"
from = "src"
to = "c"
length = 10.0
diameter = 0.1
formula = "hazen-williams"
roughness = 100.0
"#);
        let settings = n.initial_settings();
        let mut s = HydraulicState::cold(&n);
        Solver::new(&n).solve_steady(&n, &settings, &mut s).unwrap();
        let b = n.node("b").unwrap();
        let stub_imbalance = |s: &HydraulicState| (s.net_inflows(&n)[b] - s.demands[b]).abs();
        assert!(flow(&n, &s, "draw") > 5.0);
        assert!(stub_imbalance(&s) < 1e-10, "{}", stub_imbalance(&s));
        s.flows[n.link("stub").unwrap()] += 1e-6;
        Solver::new(&n).solve_steady(&n, &settings, &mut s).unwrap();
        assert!(stub_imbalance(&s) < 1e-10, "{}", stub_imbalance(&s));
        assert!(flow(&n, &s, "stub").abs() < 1e-10, "{}", flow(&n, &s, "stub"));
    }

    /// A zone between a low source (check valve in) and a high outlet (a valve 0.1 % open,
    /// out): nothing can flow, and the zone's level is anywhere between the two. Once both
    /// links close, the zone is sealed and held at a level where both stay closed.
    #[test]
    fn a_sealed_zone_keeps_a_head_between_its_closed_links() {
        let n = net(r#"name = "sealed"
[[nodes]]
id = "src"
type = "reservoir"
elevation = 0.0
[[nodes]]
id = "j1"
type = "junction"
elevation = 0.0
[[nodes]]
id = "j2"
type = "junction"
elevation = 0.0
[[nodes]]
id = "out"
type = "outlet"
elevation = 20.0
[[links]]
id = "cv"
type = "check_valve"
from = "src"
to = "j1"
resistance = 0.01
[[links]]
id = "riser"
type = "pipe"
from = "j1"
to = "j2"
resistance = 0.01
[[links]]
id = "tap"
type = "valve"
from = "j2"
to = "out"
kvs = 5.0
opening = 0.001
"#);
        let settings = n.initial_settings();
        let mut s = HydraulicState::cold(&n);
        for q in &mut s.flows {
            *q = 3.0;
        }
        let (j1, j2) = (n.node("j1").unwrap(), n.node("j2").unwrap());
        s.heads[j1] = 1.0;
        s.heads[j2] = 1.0;
        Solver::new(&n).solve_steady(&n, &settings, &mut s).unwrap();
        assert!(s.flows.iter().all(|q| q.abs() < 1e-10), "{:?}", s.flows);
        assert!(s.mass_imbalance(&n) < 1e-12);
        let out = n.node("out").unwrap();
        for j in [j1, j2] {
            assert!(s.heads[j] >= -1e-9 && s.heads[j] <= s.heads[out] + 1e-9, "{:?}", s.heads);
        }
    }

    /// On a generated district (6 buildings × 8 zones × 4 consumers on a ring main: 240 one-way
    /// links) at rest, its pumps stopped, then one 25-ms step with them running: the rounds that change one link each come every second trial
    /// ([`SolverOptions::for_network`]): the solve ends in the same statuses and, to the
    /// tolerances, at the same heads and flows as with a round every tenth trial, in fewer trials.
    #[test]
    fn a_large_plants_one_link_status_rounds_come_every_second_trial() {
        let net = crate::generate::district(6, &crate::generate::BuildingSpec::new(8, 4, 1)).unwrap();
        let fast = SolverOptions::for_network(&net);
        assert_eq!(fast.one_link_round_every, 2);
        assert_eq!(SolverOptions::for_network(&crate::booster_station()).one_link_round_every, STATUS_EVERY);
        let slow = SolverOptions { one_link_round_every: STATUS_EVERY, ..fast };
        let settings = net.initial_settings();
        let mut dry = settings.clone();
        for (k, _) in net.pumps() {
            dry[k] = 0.0;
        }
        let mut at_rest = HydraulicState::cold(&net);
        Solver::with_options(&net, fast).solve_steady(&net, &dry, &mut at_rest).unwrap();
        let solve = |options: SolverOptions| {
            let mut state = at_rest.clone();
            let stats = Solver::with_options(&net, options)
                .solve_step(&net, &settings, 0.025, &at_rest.flows, &mut state)
                .unwrap();
            (state, stats.iterations)
        };
        let ((a, fast_trials), (b, slow_trials)) = (solve(fast), solve(slow));
        eprintln!("trials: {fast_trials} with a round every second trial, {slow_trials} every tenth");
        assert!(fast_trials <= slow_trials, "{fast_trials} > {slow_trials}");
        assert_eq!(a.status, b.status);
        for (x, y) in a.heads.iter().zip(&b.heads) {
            assert!((x - y).abs() < 1e-9, "heads {x} and {y}");
        }
        for (x, y) in a.flows.iter().zip(&b.flows) {
            assert!((x - y).abs() < 1e-7, "flows {x} and {y}");
        }
        assert!(a.mass_imbalance(&net) < 1e-9);
    }
}
