//! The Global Gradient Algorithm (Todini & Pilati 1988, as in EPANET 2.2) for steady state and,
//! with the water-column inertia of each link, for one implicit time step: one solver for both.
//!
//! Unknowns are link flows Q (m³/h) and junction heads H (bar, piezometric). Each Newton trial
//! linearises every open link about its flow, h_L(Q) + g (Q' − Q) = H_a − H_b with g = dh_L/dQ,
//! plus I/Δt (Q' − Q_old) for a link of inertance I in a time step (implicit Euler), so that
//! Q' = c + P (H_a − H_b) with P = 1/g and c = Q − P h(Q). Mass balance at every junction then
//! gives the symmetric positive definite system A H = F (A_ii = Σ P, A_ij = −P), solved by a
//! sparse LDLᵀ; the flows follow from the heads and balance mass exactly. Closed links keep a tiny
//! conductance so A stays definite.
//!
//! Status logic as EPANET's: a pump or check valve closes when its flow would reverse, and reopens
//! when the head across it falls below what it can push at zero flow (shut-off head α3 n²); a
//! valve at v = 0 is closed. So a pump that cannot deliver the head passes exactly no flow.
//!
//! Departure from EPANET: our pump curves (paper Eq. 1) rise at low flow (α2 > 0), where
//! dh_L/dQ < 0 would make A indefinite. There the slope is floored at a small positive value, which
//! turns Newton into a fixed-point iteration for that link; it converges to the stable operating
//! point whenever the system curve is steeper than the pump curve, which is what a stable
//! operating point means.

use crate::error::SolveError;
use crate::network::Network;
use crate::sparse::{Slot, SparseLdl};

/// Tolerances and limits of the Newton iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    /// Converged when no open link's energy balance is off by more than this (bar).
    pub head_tolerance: f64,
    /// Newton trials before giving up with [`SolveError::NotConverged`].
    pub max_iterations: usize,
    /// Status changes (pumps, check valves) are allowed in the first this many trials.
    pub status_iterations: usize,
    /// Smallest slope dh_L/dQ used in the linearisation (bar/(m³/h)).
    pub gradient_floor: f64,
    /// Conductance of a closed link (m³/h per bar).
    pub closed_conductance: f64,
    /// Mass imbalance (m³/h) above which a warm start is not taken as converged.
    pub mass_tolerance: f64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            head_tolerance: 1e-9,
            max_iterations: 200,
            status_iterations: 60,
            gradient_floor: 1e-6,
            closed_conductance: 1e-12,
            mass_tolerance: 1e-10,
        }
    }
}

/// Whether a link passes flow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkStatus {
    Open,
    /// Closed by its setting (valve at v = 0) or by its non-return valve.
    Closed,
}

/// The hydraulic state: a head for every node and a flow and status for every link.
#[derive(Debug, Clone, PartialEq)]
pub struct HydraulicState {
    /// Piezometric head H = p + ρ g z (bar) per node; fixed for reservoirs and outlets.
    pub heads: Vec<f64>,
    /// Flow (m³/h) per link, positive from → to.
    pub flows: Vec<f64>,
    pub status: Vec<LinkStatus>,
}

impl HydraulicState {
    /// A cold start: 1 m³/h in every link, junction heads at the highest fixed head.
    pub fn cold(network: &Network) -> Self {
        let top = network.nodes.iter().filter_map(|n| n.fixed_head()).fold(f64::MIN, f64::max);
        HydraulicState {
            heads: network.nodes.iter().map(|n| n.fixed_head().unwrap_or(top)).collect(),
            flows: vec![1.0; network.links.len()],
            status: vec![LinkStatus::Open; network.links.len()],
        }
    }
}

/// What one solve took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveStats {
    /// Newton trials (linear solves) done; 0 when the start was already the solution.
    pub iterations: usize,
    /// Largest energy-balance residual over open links at the end (bar).
    pub residual: f64,
}

/// Where each link adds to the head matrix.
#[derive(Debug, Clone, Copy)]
struct LinkSlots {
    from: Option<(usize, Slot)>,
    to: Option<(usize, Slot)>,
    between: Option<Slot>,
}

/// The GGA solver for one network: pattern analysis done once, buffers reused every solve.
#[derive(Debug, Clone)]
pub struct Solver {
    options: SolverOptions,
    /// Unknown index of each node (junctions only).
    unknown: Vec<Option<usize>>,
    junction_of: Vec<usize>,
    slots: Vec<LinkSlots>,
    ldl: SparseLdl,
    rhs: Vec<f64>,
    conductance: Vec<f64>,
    constant: Vec<f64>,
    passing: Vec<bool>,
    imbalance: Vec<f64>,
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
        let slot = |i: usize, j: usize| ldl.slot(i, j).expect("pattern holds every link");
        let slots = network
            .links
            .iter()
            .map(|l| {
                let (a, b) = (unknown[l.from], unknown[l.to]);
                LinkSlots {
                    from: a.map(|i| (i, slot(i, i))),
                    to: b.map(|j| (j, slot(j, j))),
                    between: a.zip(b).map(|(i, j)| slot(i, j)),
                }
            })
            .collect();
        let (n, m) = (junction_of.len(), network.links.len());
        Solver {
            options,
            unknown,
            junction_of,
            slots,
            ldl,
            rhs: vec![0.0; n],
            conductance: vec![0.0; m],
            constant: vec![0.0; m],
            passing: vec![false; m],
            imbalance: vec![0.0; n],
        }
    }

    pub fn options(&self) -> &SolverOptions {
        &self.options
    }

    /// Steady state for the actual `settings` (pump speeds, valve openings; one per link),
    /// starting from `state` and leaving the solution in it.
    pub fn solve_steady(
        &mut self,
        network: &Network,
        settings: &[f64],
        state: &mut HydraulicState,
    ) -> Result<SolveStats, SolveError> {
        self.solve(network, settings, None, state)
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
        self.solve(network, settings, Some((1.0 / dt, previous_flows)), state)
    }

    fn solve(
        &mut self,
        network: &Network,
        settings: &[f64],
        inertia: Option<(f64, &[f64])>,
        state: &mut HydraulicState,
    ) -> Result<SolveStats, SolveError> {
        if let Some((k, &value)) = settings.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SolveError::BadSetting { link: network.links[k].id.clone(), value });
        }
        let opts = self.options;
        let mut status_changed = false;
        let mut residual = f64::INFINITY;
        for iteration in 0..=opts.max_iterations {
            residual = self.linearise(network, settings, inertia, state);
            let mass_ok = iteration > 0 || self.imbalance.iter().all(|r| r.abs() <= opts.mass_tolerance);
            if residual <= opts.head_tolerance && mass_ok && !status_changed {
                return Ok(SolveStats { iterations: iteration, residual });
            }
            if iteration == opts.max_iterations {
                break;
            }
            self.ldl.factor().map_err(|k| SolveError::Singular {
                node: network.nodes[self.junction_of[k]].id.clone(),
            })?;
            self.ldl.solve(&mut self.rhs);
            for (j, &node) in self.junction_of.iter().enumerate() {
                state.heads[node] = self.rhs[j];
            }
            for (k, link) in network.links.iter().enumerate() {
                let dh = state.heads[link.from] - state.heads[link.to];
                // A closed link carries exactly no flow; its tiny conductance only keeps A definite
                // (the imbalance this leaves is below closed_conductance × Δh ≈ 1e-12 m³/h).
                state.flows[k] = if self.passing[k] { self.constant[k] + self.conductance[k] * dh } else { 0.0 };
            }
            status_changed = iteration < opts.status_iterations && update_status(network, settings, state);
        }
        Err(SolveError::NotConverged { iterations: opts.max_iterations, residual })
    }

    /// Assemble A and F about the current flows; return the largest energy residual of an open
    /// link, and leave each junction's mass imbalance in `self.imbalance`. Closed links get a
    /// tiny conductance, and a status check that fails is counted as unconverged.
    fn linearise(
        &mut self,
        network: &Network,
        settings: &[f64],
        inertia: Option<(f64, &[f64])>,
        state: &HydraulicState,
    ) -> f64 {
        let opts = &self.options;
        self.ldl.clear();
        for (j, &node) in self.junction_of.iter().enumerate() {
            let d = network.nodes[node].demand();
            self.rhs[j] = -d;
            self.imbalance[j] = d;
        }
        let mut residual: f64 = 0.0;
        for (k, link) in network.links.iter().enumerate() {
            let q = state.flows[k];
            let dh = state.heads[link.from] - state.heads[link.to];
            let law = match state.status[k] {
                LinkStatus::Open => link.kind.law(settings[k], q),
                LinkStatus::Closed => None,
            };
            let (p, c) = match law {
                Some(law) => {
                    let (mut h, mut g) = (law.head_loss, law.slope);
                    if let Some((inv_dt, q_old)) = inertia {
                        let i_dt = link.kind.inertance() * inv_dt;
                        h += i_dt * (q - q_old[k]);
                        g += i_dt;
                    }
                    residual = residual.max((h - dh).abs());
                    let p = 1.0 / g.max(opts.gradient_floor);
                    (p, q - p * h)
                }
                None => (opts.closed_conductance, 0.0),
            };
            self.conductance[k] = p;
            self.constant[k] = c;
            self.passing[k] = law.is_some();
            let s = self.slots[k];
            if let Some((i, d)) = s.from {
                self.ldl.add(d, p);
                self.rhs[i] -= c;
                self.imbalance[i] += q;
                if s.to.is_none() {
                    self.rhs[i] += p * state.heads[link.to];
                }
            }
            if let Some((j, d)) = s.to {
                self.ldl.add(d, p);
                self.rhs[j] += c;
                self.imbalance[j] -= q;
                if s.from.is_none() {
                    self.rhs[j] += p * state.heads[link.from];
                }
            }
            if let Some(b) = s.between {
                self.ldl.add(b, -p);
            }
        }
        residual
    }

    /// Unknown index of a node, `None` for fixed-head nodes.
    pub fn unknown_of(&self, node: usize) -> Option<usize> {
        self.unknown[node]
    }
}

/// EPANET-style status check of pumps and check valves after a trial; true if any changed.
/// Valves closed by their setting are handled by the link law itself.
fn update_status(network: &Network, settings: &[f64], state: &mut HydraulicState) -> bool {
    const OPEN_MARGIN: f64 = 1e-9; // bar: hysteresis against chattering at exactly zero flow
    let mut changed = false;
    for (k, link) in network.links.iter().enumerate() {
        let Some(push) = link.kind.opening_head(settings[k]) else { continue };
        let dh = state.heads[link.from] - state.heads[link.to];
        match state.status[k] {
            LinkStatus::Open if state.flows[k] < 0.0 => {
                state.status[k] = LinkStatus::Closed;
                state.flows[k] = 0.0;
                changed = true;
            }
            LinkStatus::Closed if dh + push > OPEN_MARGIN => {
                state.status[k] = LinkStatus::Open;
                state.flows[k] = 0.0;
                changed = true;
            }
            _ => {}
        }
    }
    changed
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
