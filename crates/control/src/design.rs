//! Model-based design of the conventional pump set points (paper §2.3.4): the pressure each pump
//! must hold so that every valve it serves can pass its design flow Q_design = S · Q_max, found
//! with the steady-state solver — never typed in by hand.
//!
//! Each valve is served by the nearest pump upstream of it. Pumps in parallel — those whose
//! inlets meet through passive links (pipes, check valves) and whose outlets do too — form one
//! group, which serves every valve any of its pumps serves and runs at one relative speed
//! n = n_min + t (n_max − n_min), sharing the design flow. Groups are designed from the source
//! outwards: for a group, with the groups upstream at their designed speeds and those downstream
//! at full speed, every valve is throttled to its design flow (or opened fully if it cannot get
//! it) in one steady solve, each valve a flow-control valve at its design flow (see
//! [`flow_control_plant`]), and the group's speed is bisected to the lowest at which none of its
//! valves falls short, about an estimate from the head its valves have to spare at full speed.
//! Each pump's pressure rise there is its constant-pressure set point Δp_design (the same for
//! identical pumps in parallel, so their pressure loops hold the same speed). At vanishing flow
//! no link loses head, so Δp_0 is static: the lift from the pump's inlet head (the upstream
//! group's outlet head at zero flow, or a reservoir's) to the highest fixed head any of its
//! valves drains to, within the pump's shut-off heads at n_min and n_max, and at most
//! Δp_design. The proportional curve
//! is the line through (0, Δp_0) and (Q_pump,design, Δp_design), which lies above the (convex)
//! system curve in between.

use agents::{AgentKind, Agents};
use hydraulics::solver::Conditions;
use hydraulics::{
    ControlStatus, EpanetValve, EpanetValveKind, HydraulicState, LinkKind, LinkStatus, Network, NodeKind, SolveError,
    Solver, Valve,
};

/// A pump pressure set point Δp = slope · Q + constant (bar; Q in m³/h).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureCurve {
    pub constant: f64,
    pub slope: f64,
}

/// What the design found for one pump.
#[derive(Debug, Clone, PartialEq)]
pub struct PumpDesign {
    pub pump: String,
    /// The pump's flow at the design point (m³/h).
    pub flow: f64,
    /// Its pressure rise there (bar) and at vanishing flow.
    pub head: f64,
    pub zero_flow_head: f64,
    /// Its speed there.
    pub speed: f64,
    /// False if even n_max leaves one of its valves short of its design flow.
    pub feasible: bool,
    /// Its set of pumps in parallel (an index shared by the pumps of one set): a set holds one
    /// header pressure, so a proportional set point must follow the set's flow, not each
    /// pump's own (see [`crate::conventional`]).
    pub set: usize,
}

/// Design the pump pressure curves for design flows `design_flows` (one per agent, m³/h, 0 for
/// pumps). `proportional` selects Δp = l_prop Q + Δp_0 instead of Δp = Δp_design.
pub fn design_pressure_curves(
    network: &Network,
    agents: &Agents,
    design_flows: &[f64],
    proportional: bool,
) -> Result<Vec<(PressureCurve, PumpDesign)>, DesignError> {
    let mut plant = DesignPlant::new(network, agents);
    let full = plant.design(design_flows)?;
    if !proportional {
        return Ok(full.into_iter().map(|d| (PressureCurve { constant: d.head, slope: 0.0 }, d)).collect());
    }
    let zero = plant.zero_flow_heads();
    Ok(full
        .into_iter()
        .map(|mut d| {
            // The line starts at most at the design head, so that it never asks for more than
            // constant pressure does: a pump whose suction already receives surplus head from
            // the zone below (that zone's pump held above its own need by n_min) lifts less at
            // the design point than the static lift.
            let dp0 = agents.index(&d.pump).map_or(0.0, |i| zero[i]).min(d.head);
            d.zero_flow_head = dp0;
            let slope = if d.flow > 0.0 { ((d.head - dp0) / d.flow).max(0.0) } else { 0.0 };
            (PressureCurve { constant: dp0, slope }, d)
        })
        .collect())
}

/// Why a design failed: the steady solve at the design flows of a pump set's valves did not
/// converge. Where the plant with every consumer valve fully open and the set at full speed
/// leaves some of its valves short of their design flow, the design flows are more than its
/// pumps can deliver, and the error says so, naming the pumps and the valves.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    #[error(
        "pump set {pumps}: the design flows are more than it delivers: at full speed, with every consumer valve \
         fully open, {short} of its valves get less than their design flow (the worst, {valve}: {flow:.4} of \
         {design_flow:.4} m³/h), and the steady solve with every valve at its design flow did not converge \
         ({error}); lower the design flows (the controller's safety_factor or the scenario's demands) or give the \
         plant more lift (pumps in parallel, zones of fewer consumers)"
    )]
    Infeasible { pumps: String, short: usize, valve: String, flow: f64, design_flow: f64, error: SolveError },
    #[error("pump set {pumps}: {error}")]
    Solve { pumps: String, error: SolveError },
}

/// The network as the design solves it, with its solver, and which pump serves which valve.
struct DesignPlant<'a> {
    /// The plant with every consumer valve a flow-control valve (see [`flow_control_plant`]).
    network: Network,
    agents: &'a Agents,
    solver: Solver,
    state: HydraulicState,
    /// Per link: pump speeds, and each consumer valve's design flow (m³/h) as its FCV setting.
    settings: Vec<f64>,
    /// Per link: a valve without design flow is fixed closed, every other link as the file has it.
    statuses: Vec<ControlStatus>,
    /// Each node's component of junctions joined by passive links (see [`passive_components`]).
    components: Vec<usize>,
    /// Groups of pump agents in parallel, from the source outwards.
    groups: Vec<Vec<usize>>,
    /// For each agent that is a valve: the index in `groups` of the group that serves it.
    served_by: Vec<Option<usize>>,
    /// For each group: the junctions whose heads follow its pumps' head (see [`heads_downstream`]).
    downstream: Vec<Vec<usize>>,
}

impl<'a> DesignPlant<'a> {
    fn new(network: &Network, agents: &'a Agents) -> Self {
        let (_, depth) = agents::topology::shortest_path_tree(network);
        let components = passive_components(network, agents);
        let mut groups = parallel_groups(network, agents, &components);
        groups.sort_by_key(|g| g.iter().map(|&i| depth[network.links[agents.list[i].link].from]).min());
        let served_by = agents
            .serving_pumps(network)
            .into_iter()
            .zip(&agents.list)
            .map(|(p, a)| match (a.kind, p) {
                (AgentKind::Valve, Some(p)) => groups.iter().position(|g| g.contains(&p)),
                _ => None,
            })
            .collect();
        let links_at = links_but_valves(network, agents);
        let downstream = groups.iter().map(|g| heads_downstream(network, agents, &links_at, g)).collect();
        let network = flow_control_plant(network, agents);
        DesignPlant {
            solver: Solver::with_options(&network, hydraulics::SolverOptions::for_network(&network)),
            state: HydraulicState::cold(&network),
            settings: network.initial_settings(),
            statuses: network.initial_statuses(),
            network,
            agents,
            components,
            groups,
            served_by,
            downstream,
        }
    }

    fn design(&mut self, design_flows: &[f64]) -> Result<Vec<PumpDesign>, DesignError> {
        let agents = self.agents;
        for i in agents.pumps() {
            self.settings[agents.list[i].link] = self.speed_max(i);
        }
        for i in agents.valves() {
            let link = agents.list[i].link;
            self.settings[link] = design_flows[i].max(0.0);
            if design_flows[i] <= 0.0 {
                self.statuses[link] = ControlStatus::Closed;
            }
        }
        let mut designs = Vec::new();
        for (g, group) in self.groups.clone().iter().enumerate() {
            for &later in self.groups[g + 1..].iter().flatten() {
                self.settings[agents.list[later].link] = self.speed_max(later);
            }
            // Every pump of the group at n_min + t (n_max − n_min).
            let set = |plant: &mut Self, t: f64| {
                for &p in group {
                    let (lo, hi) = (plant.speed_min(p), plant.speed_max(p));
                    plant.settings[agents.list[p].link] = lo + t * (hi - lo);
                }
            };
            let short = |plant: &mut Self, t: f64| -> Result<bool, SolveError> {
                set(plant, t);
                plant.solve()?;
                Ok(agents
                    .valves()
                    .any(|i| plant.served_by[i] == Some(g) && plant.shortfall(i, design_flows) > SHORTFALL))
            };
            let feasible = match short(self, 1.0) {
                Ok(short) => !short,
                Err(error) => return Err(self.diagnose(group, g, design_flows, error)),
            };
            if feasible {
                self.least_speed(group, g, design_flows, short)
                    .map_err(|error| self.diagnose(group, g, design_flows, error))?;
            }
            for &p in group {
                let link = agents.list[p].link;
                let l = &self.network.links[link];
                designs.push(PumpDesign {
                    pump: agents.list[p].id.clone(),
                    flow: self.state.flows[link],
                    head: self.state.heads[l.to] - self.state.heads[l.from],
                    zero_flow_head: 0.0,
                    speed: self.settings[link],
                    feasible,
                    set: g,
                });
            }
        }
        // Report in agent order.
        designs.sort_by_key(|d| agents.index(&d.pump));
        Ok(designs)
    }

    /// Bring group `g` to its least speed, t in [0, 1] with every valve of the group passing
    /// its design flow and the least throttled one [`HEAD_MARGIN`] to spare, and leave the
    /// plant solved there. From the last solve (t = 1, none short), each step goes to
    /// [`DesignPlant::speed_estimate`]'s t and solves there, until a step moves the speed by
    /// less than [`SPEED_TOLERANCE`]: one step for pumps in series, whose flows the valves fix,
    /// a few for pumps in parallel of different curves, whose shares move with the speed. A
    /// step that leaves a valve short (`short(t)`) is halved back toward the last good speed.
    /// Every solve but those halved steps has each valve regulating: no valve's status is left
    /// to change at the design point (a valve at exactly no spare head would flip between
    /// regulating and fully open as other zones' solves move its heads by rounding).
    fn least_speed(
        &mut self,
        group: &[usize],
        g: usize,
        design_flows: &[f64],
        mut short: impl FnMut(&mut Self, f64) -> Result<bool, SolveError>,
    ) -> Result<(), SolveError> {
        let span = group.iter().map(|&p| self.speed_max(p) - self.speed_min(p)).fold(0.0, f64::max);
        let (mut t, mut floor) = (1.0, f64::NEG_INFINITY);
        for _ in 0..DESIGN_STEPS {
            let mut next = self.speed_estimate(group, g, design_flows, t);
            if next <= floor {
                next = 0.5 * (floor + t);
            }
            if (next - t).abs() * span <= SPEED_TOLERANCE {
                return Ok(());
            }
            let before = self.state.clone();
            self.shift_heads(group, g, t, next);
            if short(self, next)? {
                floor = next;
                self.state = before;
                short(self, t)?;
            } else {
                t = next;
            }
        }
        Ok(())
    }

    /// Start the solve at speed `t_next` of group `g`, now at `t_now`, from the state it will
    /// have if every valve keeps passing its design flow: the pumps' flows stay, and every head
    /// downstream of them moves by the change of their head, Δp(Q, n_next) − Δp(Q, n_now). A
    /// solve started there takes a trial or two; one started from the heads at `t_now` would
    /// pass through states where a zone's top valve gets less head than it needs, and a pump on
    /// the rising branch of its curve (α2 > 0) then lifts less with less flow, so that the
    /// starved valve is a solution too.
    fn shift_heads(&mut self, group: &[usize], g: usize, t_now: f64, t_next: f64) {
        let Some(&p) = group.first() else { return };
        let (pump, q) = (self.pump(p), self.state.flows[self.agents.list[p].link]);
        let speed = |t: f64| self.speed_min(p) + t * (self.speed_max(p) - self.speed_min(p));
        let shift = pump.pump_head(q, speed(t_next)) - pump.pump_head(q, speed(t_now));
        for &node in &self.downstream[g] {
            self.state.heads[node] += shift;
        }
    }

    /// The speed t at which group `g`, now at `t_now` with every valve passing its design flow,
    /// leaves its least throttled valve [`HEAD_MARGIN`] to spare: the group can give up
    /// Δh_spare − HEAD_MARGIN, Δh_spare = min (H_from − H_to − Q² / Kv(1)²) over its valves
    /// (bar). While every valve passes its design flow the pump's flow stays, and so do the
    /// heads upstream of it, so each pump's head has to go from Δp(Q, n) to
    /// Δp(Q, n) − Δh_spare + HEAD_MARGIN at its flow Q: the largest t at which a pump of the
    /// group reaches that (bisected on its curve; 0 where n_min still lifts more).
    fn speed_estimate(&self, group: &[usize], g: usize, design_flows: &[f64], t_now: f64) -> f64 {
        let agents = self.agents;
        let spare = agents
            .valves()
            .filter(|&i| self.served_by[i] == Some(g) && design_flows[i] > 0.0)
            .map(|i| {
                let link = agents.list[i].link;
                let l = &self.network.links[link];
                let q = self.state.flows[link];
                let open_loss = l.kind.epanet_valve().map_or(0.0, |e| e.open_loss() * q * q);
                self.state.heads[l.from] - self.state.heads[l.to] - open_loss
            })
            .fold(f64::INFINITY, f64::min);
        group
            .iter()
            .map(|&p| {
                let (pump, q) = (self.pump(p), self.state.flows[agents.list[p].link]);
                let (lo, hi) = (self.speed_min(p), self.speed_max(p));
                let head = |t: f64| pump.pump_head(q, lo + t * (hi - lo));
                let target = head(t_now) - spare + HEAD_MARGIN;
                if head(0.0) >= target {
                    return 0.0;
                }
                if head(1.0) <= target {
                    return 1.0;
                }
                let (mut a, mut b) = (0.0, 1.0);
                for _ in 0..60 {
                    let mid = 0.5 * (a + b);
                    if head(mid) < target { a = mid } else { b = mid }
                }
                b
            })
            .fold(0.0, f64::max)
    }

    /// One steady solve at the present speeds, warm from the last: every consumer valve, a
    /// flow-control valve at its design flow, either passes it (active: it takes whatever head
    /// is left across it) or is fully open and passes less. Its opening follows from its flow
    /// Q and head loss Δh as Kv = Q / √Δh, inverted by [`hydraulics::Valve::opening_for_kv`];
    /// the design needs only the pump heads and flows, so none is computed.
    ///
    /// A solve that does not converge from the last state (a cold start on a plant whose pumps
    /// fall short at the design flows: a tall stack of zones stalls with pumps closed and
    /// valves swinging between regulating and open) is reached by continuation in the flows
    /// instead: from the last state, each FCV at λ times its design flow, λ raised toward 1 in
    /// steps that double after a converged solve and halve after a failed one (restarting from
    /// the last converged state), down to [`CONTINUATION_STEP_MIN`]. Every λ < 1 solve only
    /// prepares the start; the result is the solve at λ = 1, as without continuation.
    fn solve(&mut self) -> Result<(), SolveError> {
        let before = self.state.clone();
        let Err(error) = self.solve_at_flows() else { return Ok(()) };
        self.state = before;
        let targets: Vec<(usize, f64)> = self
            .agents
            .valves()
            .map(|i| self.agents.list[i].link)
            .filter(|&link| self.statuses[link] != ControlStatus::Closed)
            .map(|link| (link, self.settings[link]))
            .collect();
        let (mut reached, mut step) = (0.0_f64, 0.5_f64);
        let mut converged = self.state.clone();
        let result = loop {
            let lambda = (reached + step).min(1.0);
            for &(link, q) in &targets {
                self.settings[link] = lambda * q;
            }
            if self.solve_at_flows().is_ok() {
                if lambda >= 1.0 {
                    break Ok(());
                }
                (reached, step, converged) = (lambda, 2.0 * step, self.state.clone());
            } else {
                self.state = converged.clone();
                step = 0.5 * (lambda - reached);
                if step < CONTINUATION_STEP_MIN {
                    break Err(error);
                }
            }
        };
        for &(link, q) in &targets {
            self.settings[link] = q;
        }
        result
    }

    /// What a design solve of group `g` that failed with `error` says: with the group at full
    /// speed and every consumer valve fully open (its FCV fixed open: a plain network, whose
    /// only statuses are the pumps' and outlets' non-return valves), a solve from rest; the
    /// group's valves that then pass less than their design flow make the design
    /// [`DesignError::Infeasible`]. Throttling the other valves to their design flows would
    /// leave more head to these, so a shortfall here is a likely, not a certain, verdict: the
    /// message says how it was found.
    fn diagnose(&mut self, group: &[usize], g: usize, design_flows: &[f64], error: SolveError) -> DesignError {
        let agents = self.agents;
        let pumps = group.iter().map(|&p| agents.list[p].id.as_str()).collect::<Vec<_>>().join(", ");
        let mut statuses = self.statuses.clone();
        for i in agents.valves() {
            let link = agents.list[i].link;
            if statuses[link] != ControlStatus::Closed {
                statuses[link] = ControlStatus::Open;
            }
        }
        let mut settings = self.settings.clone();
        for &p in group {
            settings[agents.list[p].link] = self.speed_max(p);
        }
        let mut state = HydraulicState::cold(&self.network);
        let conditions = Conditions { settings: &settings, statuses: Some(&statuses), demands: None };
        if self.solver.solve_steady_with(&self.network, &conditions, &mut state).is_err() {
            return DesignError::Solve { pumps, error };
        }
        let short: Vec<(usize, f64)> = agents
            .valves()
            .filter(|&i| self.served_by[i] == Some(g) && design_flows[i] > 0.0)
            .map(|i| (i, state.flows[agents.list[i].link]))
            .filter(|&(i, q)| q < design_flows[i] * (1.0 - SHORTFALL))
            .collect();
        let worst = short.iter().min_by(|a, b| (a.1 / design_flows[a.0]).total_cmp(&(b.1 / design_flows[b.0])));
        match worst {
            Some(&(i, flow)) => DesignError::Infeasible {
                pumps,
                short: short.len(),
                valve: agents.list[i].id.clone(),
                flow: flow.max(0.0),
                design_flow: design_flows[i],
                error,
            },
            None => DesignError::Solve { pumps, error },
        }
    }

    /// One steady solve at the present speeds and FCV settings, from the present state.
    fn solve_at_flows(&mut self) -> Result<(), SolveError> {
        let conditions = Conditions { settings: &self.settings, statuses: Some(&self.statuses), demands: None };
        self.solver.solve_steady_with(&self.network, &conditions, &mut self.state).map(|_| ())
    }

    /// A valve's relative shortfall at the last solve, (Q_design − Q) / Q_design where its FCV
    /// stands fully open (or its outlet's non-return closed), 0 where it regulates (passes its
    /// flow) or has none to pass.
    fn shortfall(&self, valve: usize, design_flows: &[f64]) -> f64 {
        let (link, target) = (self.agents.list[valve].link, design_flows[valve]);
        if target <= 0.0 || self.state.status[link] == LinkStatus::Active {
            return 0.0;
        }
        ((target - self.state.flows[link]) / target).max(0.0)
    }

    /// Δp_0 of every pump agent (bar; 0 for a valve): with no flow, every junction of a passive
    /// component stands at one head; groups from the source outwards, each pump lifts its inlet
    /// head to the highest fixed head its group's valves drain to, within its shut-off heads
    /// α3 n_min² … α3 n_max².
    fn zero_flow_heads(&self) -> Vec<f64> {
        let (network, agents, component) = (&self.network, self.agents, &self.components);
        // The highest fixed head (reservoir, outlet) one passive link away from each component.
        let mut agent_link = vec![false; network.links.len()];
        for a in &agents.list {
            agent_link[a.link] = true;
        }
        let mut fixed_beside: Vec<Option<f64>> = vec![None; network.nodes.len()];
        for (_, l) in network.links.iter().enumerate().filter(|&(k, _)| !agent_link[k]) {
            let (a, b) = (&network.nodes[l.from], &network.nodes[l.to]);
            let (junction, h) = match (a.fixed_head(), b.fixed_head()) {
                (None, Some(h)) => (l.from, h),
                (Some(h), None) => (l.to, h),
                _ => continue,
            };
            let highest = &mut fixed_beside[component[junction]];
            *highest = Some(highest.map_or(h, |x| x.max(h)));
        }
        // The node's own fixed head, or the highest one beside its component.
        let fixed_near = |node: usize| network.nodes[node].fixed_head().or(fixed_beside[component[node]]);
        let static_head = |node: usize| network.nodes[node].elevation * hydraulics::units::BAR_PER_METRE;
        let mut dp0 = vec![0.0; agents.len()];
        // (component of a designed pump's outlet, its head at zero flow)
        let mut outlet_heads: Vec<(usize, f64)> = Vec::new();
        for (g, group) in self.groups.iter().enumerate() {
            let required = agents
                .valves()
                .filter(|&i| self.served_by[i] == Some(g))
                .map(|i| {
                    let to = network.links[agents.list[i].link].to;
                    fixed_near(to).unwrap_or_else(|| static_head(to))
                })
                .fold(f64::NEG_INFINITY, f64::max);
            for &p in group {
                let l = &network.links[agents.list[p].link];
                let inlet = network.nodes[l.from]
                    .fixed_head()
                    .or_else(|| outlet_heads.iter().find(|(c, _)| *c == component[l.from]).map(|&(_, h)| h))
                    .or_else(|| fixed_near(l.from))
                    .unwrap_or_else(|| static_head(l.from));
                let pump = self.pump(p);
                let lift = (required - inlet).max(pump.shutoff_head(self.speed_min(p)));
                dp0[p] = lift.min(pump.shutoff_head(self.speed_max(p)));
                outlet_heads.push((component[l.to], inlet + dp0[p]));
            }
        }
        dp0
    }

    fn speed_max(&self, agent: usize) -> f64 {
        self.pump(agent).speed_max
    }

    fn speed_min(&self, agent: usize) -> f64 {
        self.pump(agent).speed_min.max(1e-3)
    }

    fn pump(&self, agent: usize) -> &hydraulics::Pump {
        match &self.network.links[self.agents.list[agent].link].kind {
            LinkKind::Pump(p) => p,
            _ => unreachable!("pump agents drive pumps"),
        }
    }
}

/// A valve is short when its flow falls below its design flow by more than this fraction:
/// the solver's energy tolerance (1e-9 bar) fixes a small flow only to about 1e-6 of it (a head
/// error δh moves Q by δh / (2 l Q)), so a finer one would judge rounding.
const SHORTFALL: f64 = 1e-6;

/// A group's speed search stops when a step moves the speed by less than this. A speed step δn
/// moves a pump's head by about 2 α3 n δn (a few bar × δn): at δn = 1e-9, a few 1e-9 bar, below
/// the [`HEAD_MARGIN`] the design leaves.
const SPEED_TOLERANCE: f64 = 1e-9;

/// Head (bar) that the design leaves to spare across each group's least throttled valve, so
/// that it regulates at the design point rather than standing on the edge of fully open: 1e-8
/// bar, 0.1 mm of water, ten times the solver's energy tolerance.
const HEAD_MARGIN: f64 = 1e-8;

/// The smallest step of the design flows' continuation ([`DesignPlant::solve`]) before a
/// solve that does not converge is reported as such.
const CONTINUATION_STEP_MIN: f64 = 1.0 / 64.0;

/// Most steps of a group's speed search ([`DesignPlant::least_speed`]).
const DESIGN_STEPS: usize = 60;

/// The plant as the design solves it: every consumer valve (a valve agent) replaced by an
/// EPANET flow-control valve (FCV) that, fully open, loses what the valve does fully open,
/// h = Q|Q| / Kv(1)² (bar; Q m³/h). Set to a design flow, it passes that flow wherever the
/// head across it allows and is fully open where it does not: one steady solve finds the
/// throttled state of every valve at once, whatever the solves before it.
fn flow_control_plant(network: &Network, agents: &Agents) -> Network {
    let mut plant = network.clone();
    for i in agents.valves() {
        let link = &mut plant.links[agents.list[i].link];
        if let LinkKind::Valve(v) = &link.kind {
            let fcv = EpanetValve::with_open_kv(EpanetValveKind::FlowControl, v.kv(1.0));
            link.kind = LinkKind::Valve(Valve::epanet(fcv));
            link.initial_status = ControlStatus::Active;
        }
    }
    plant
}

/// The junctions whose heads move by as much as the pump head of `group` (pump agents in
/// parallel) while every consumer valve passes its design flow: those reached from the group's
/// outlets through links other than its own pumps and the consumer valves (a valve that
/// regulates its flow takes up any change of head across it), not through a fixed head. Empty
/// where that reaches one of the group's inlets: a bypass around the group shares its head.
/// `links_at[node]`: the links at each node other than the consumer valves, with their far ends.
fn heads_downstream(
    network: &Network,
    agents: &Agents,
    links_at: &[Vec<(usize, usize)>],
    group: &[usize],
) -> Vec<usize> {
    let pumps: Vec<usize> = group.iter().map(|&p| agents.list[p].link).collect();
    let inlets: Vec<usize> = pumps.iter().map(|&k| network.links[k].from).collect();
    let mut reached = vec![false; network.nodes.len()];
    let mut stack: Vec<usize> = pumps.iter().map(|&k| network.links[k].to).collect();
    let mut found = Vec::new();
    while let Some(node) = stack.pop() {
        if reached[node] || network.nodes[node].fixed_head().is_some() {
            continue;
        }
        if inlets.contains(&node) {
            return Vec::new();
        }
        reached[node] = true;
        found.push(node);
        stack.extend(links_at[node].iter().filter(|(k, _)| !pumps.contains(k)).map(|&(_, far)| far));
    }
    found
}

/// The links at each node, with their far ends, leaving out the consumer valves (valve agents).
fn links_but_valves(network: &Network, agents: &Agents) -> Vec<Vec<(usize, usize)>> {
    let mut valve = vec![false; network.links.len()];
    for i in agents.valves() {
        valve[agents.list[i].link] = true;
    }
    let mut links_at = vec![Vec::new(); network.nodes.len()];
    for (k, l) in network.links.iter().enumerate().filter(|&(k, _)| !valve[k]) {
        links_at[l.from].push((k, l.to));
        links_at[l.to].push((k, l.from));
    }
    links_at
}

/// Each node's component: junctions joined by passive links (pipes, check valves: no agent's
/// component) share one. A fixed-head node (reservoir, outlet) joins nothing and is its own, so
/// that two consumers draining to one outlet do not join their zones.
fn passive_components(network: &Network, agents: &Agents) -> Vec<usize> {
    fn find(root: &mut [usize], mut u: usize) -> usize {
        while root[u] != u {
            root[u] = root[root[u]];
            u = root[u];
        }
        u
    }
    let mut root: Vec<usize> = (0..network.nodes.len()).collect();
    let junction = |u: usize| matches!(network.nodes[u].kind, NodeKind::Junction { .. });
    for (k, l) in network.links.iter().enumerate() {
        if agents.list.iter().any(|a| a.link == k) || !junction(l.from) || !junction(l.to) {
            continue;
        }
        let (a, b) = (find(&mut root, l.from), find(&mut root, l.to));
        root[a] = b;
    }
    (0..network.nodes.len()).map(|u| find(&mut root, u)).collect()
}

/// The pump agents in groups of pumps in parallel: two pumps are in one group when their inlets
/// share a passive component and so do their outlets. Groups in the order of their first pump.
fn parallel_groups(network: &Network, agents: &Agents, component: &[usize]) -> Vec<Vec<usize>> {
    let mut groups: Vec<((usize, usize), Vec<usize>)> = Vec::new();
    for p in agents.pumps() {
        let l = &network.links[agents.list[p].link];
        let ends = (component[l.from], component[l.to]);
        match groups.iter_mut().find(|(e, _)| *e == ends) {
            Some((_, group)) => group.push(p),
            None => groups.push((ends, vec![p])),
        }
    }
    groups.into_iter().map(|(_, group)| group).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::CostWeights;

    fn booster() -> Network {
        hydraulics::booster_station()
    }

    fn flows(agents: &Agents, q: f64) -> Vec<f64> {
        agents.list.iter().map(|a| if a.kind == AgentKind::Valve { q } else { 0.0 }).collect()
    }

    /// Design both strategies on a generated plant with `q` m³/h at every valve: every pump can
    /// serve its valves below full speed, each lowest-zone pump carries its whole building's
    /// design flow (every valve got its own), the pumps of a parallel set match, and the
    /// proportional line meets the constant set point at the design flow.
    fn design_generated(net: &Network, q: f64, zones: usize, valves_per_zone: usize) {
        let agents = Agents::from_network(net, &CostWeights::default());
        let design = flows(&agents, q);
        let constant = design_pressure_curves(net, &agents, &design, false).unwrap_or_else(|e| panic!("{e}"));
        let proportional = design_pressure_curves(net, &agents, &design, true).unwrap_or_else(|e| panic!("{e}"));
        let per_zone = valves_per_zone as f64 * q;
        for ((c, d), (p, dp)) in constant.iter().zip(&proportional) {
            assert!(d.feasible && d.speed < 1.0 && c.constant > 0.0, "{d:?}");
            assert_eq!((d.flow, d.head, d.speed), (dp.flow, dp.head, dp.speed));
            assert!(p.slope >= 0.0 && p.constant <= d.head + 1e-12, "{}: {p:?} {d:?}", d.pump);
            assert!((p.constant + p.slope * d.flow - d.head).abs() < 1e-9, "{}: {p:?} {d:?}", d.pump);
            // zone Z of a building carries its own and every zone above: (zones − Z + 1) zones
            let zone: usize = d.pump.split("zone").nth(1).and_then(|t| t.split('.').next()).unwrap().parse().unwrap();
            let share = constant.iter().filter(|(_, e)| e.set == d.set).count() as f64;
            let expected = (zones - zone + 1) as f64 * per_zone / share;
            assert!((d.flow - expected).abs() < 1e-5 * expected, "{}: {} m³/h, expected {expected}", d.pump, d.flow);
            for (_, e) in constant.iter().filter(|(_, e)| e.set == d.set) {
                assert!((e.head - d.head).abs() < 1e-9 && e.speed == d.speed, "{} vs {}", e.pump, d.pump);
            }
        }
    }

    #[test]
    fn a_twenty_zone_building_is_designed_for_both_strategies() {
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(20, 4, 1)).unwrap();
        design_generated(&net, 0.0375, 20, 4);
    }

    /// Tall buildings, their zone-1 pump carrying the booster station's 3 m³/h: 50 zones of 9
    /// consumers (4.5 m each, 500 agents) and the 1,000-agent building of the scaling study,
    /// 200 zones of 4 consumers (2 m each). Every valve gets its design flow below full speed.
    #[test]
    fn tall_buildings_are_designed_for_both_strategies() {
        use hydraulics::generate::{BuildingSpec, building};
        for (zones, v) in [(50, 9), (200, 4)] {
            let q = 3.0 / (zones * v) as f64;
            design_generated(&building(&BuildingSpec::new(zones, v, 1)).unwrap(), q, zones, v);
        }
    }

    /// A building whose lower pumps cannot lift its design flows: 50 zones of 9 consumers, the
    /// zone-1 pump carrying 3.2 and 3.4 m³/h. From a cold start the design's first solve
    /// at 3.4 m³/h stalls (pumps closed, valves swinging between regulating and open);
    /// reached by continuation in the flows, the design reports the lowest pumps short at
    /// full speed and the others feasible below it, more of them short as the flow grows.
    #[test]
    fn a_building_short_of_head_is_designed_with_its_short_pumps_at_full_speed() {
        use hydraulics::generate::{BuildingSpec, building};
        let net = building(&BuildingSpec::new(50, 9, 1)).unwrap();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let mut short_before = 0;
        for total in [3.2, 3.4] {
            let design = flows(&agents, total / 450.0);
            let designed =
                design_pressure_curves(&net, &agents, &design, false).unwrap_or_else(|e| panic!("{total} m³/h: {e}"));
            let short = designed.iter().take_while(|(_, d)| !d.feasible).count();
            assert!(short > short_before && short < 50, "{total} m³/h: {short} short");
            assert!(designed[0].1.pump == "zone1.pump", "{:?}", designed[0].1);
            for (k, (_, d)) in designed.iter().enumerate() {
                assert_eq!(d.feasible, k >= short, "{total} m³/h: {d:?}");
                if d.feasible { assert!(d.speed < 1.0, "{d:?}") } else { assert_eq!(d.speed, 1.0, "{d:?}") }
            }
            short_before = short;
        }
    }

    /// Past what continuation reaches (50 zones × 9 consumers, 3.6 m³/h in all: the lower
    /// zones' pumps fall short), the design is an error that names the pump set whose solve
    /// failed and its valves that get less than their design flow, and says what to change.
    #[test]
    fn a_design_the_pumps_cannot_deliver_is_an_error_naming_the_pumps_and_valves() {
        use hydraulics::generate::{BuildingSpec, building};
        let net = building(&BuildingSpec::new(50, 9, 1)).unwrap();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let error = design_pressure_curves(&net, &agents, &flows(&agents, 3.6 / 450.0), false).unwrap_err();
        let DesignError::Infeasible { pumps, short, valve, flow, design_flow, .. } = &error else { panic!("{error}") };
        assert!(pumps.starts_with("zone") && pumps.ends_with(".pump"), "{error}");
        let zone = pumps.trim_end_matches(".pump");
        assert!(valve.starts_with(&format!("{zone}.valve")) && *short >= 1 && *short <= 9, "{error}");
        assert!(*flow < *design_flow && (*design_flow - 0.008).abs() < 1e-12, "{error}");
        let text = error.to_string();
        for part in ["less than their design flow", "safety_factor", "did not converge"] {
            assert!(text.contains(part), "{text}");
        }
    }

    /// The 1,000-agent district of the scaling study (25 buildings × 8 zones × 4 consumers),
    /// its main carrying the booster station's 3 m³/h: 800 consumers at 0.00375 m³/h.
    #[test]
    fn a_thousand_agent_district_is_designed_for_both_strategies() {
        use hydraulics::generate::{BuildingSpec, district};
        design_generated(&district(25, &BuildingSpec::new(8, 4, 1)).unwrap(), 0.00375, 8, 4);
    }

    #[test]
    fn districts_on_a_ring_main_are_designed_for_both_strategies() {
        use hydraulics::generate::{BuildingSpec, district};
        design_generated(&district(5, &BuildingSpec::new(4, 4, 1)).unwrap(), 0.0375, 4, 4);
        design_generated(&district(8, &BuildingSpec::new(2, 3, 2)).unwrap(), 0.0625, 2, 3);
    }

    #[test]
    fn every_valve_gets_its_design_flow_at_the_designed_heads() {
        let net = booster();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let design = flows(&agents, 0.8);
        let curves = design_pressure_curves(&net, &agents, &design, false).unwrap();
        assert_eq!(curves.len(), 2);
        for (c, d) in &curves {
            assert!(d.feasible && d.speed > 0.4 && d.speed < 1.0, "{d:?}");
            assert!(c.constant > 0.1 && c.constant < 0.85 && c.slope == 0.0, "{c:?}");
        }
        // pump 1 carries all five design flows, pump 2 the upper two
        assert!((curves[0].1.flow - 4.0).abs() < 1e-6, "{:?}", curves[0].1);
        assert!((curves[1].1.flow - 1.6).abs() < 1e-6);
    }

    /// The openings the design's flow-control valves stand for, Kv = Q / √Δh inverted on each
    /// valve's characteristic (fully open where its FCV is), on the plant itself at the
    /// designed speeds: every valve passes its design flow and every pump holds its designed
    /// head, on a generated building and on the booster station.
    #[test]
    fn the_designed_openings_pass_the_design_flows_on_the_plant_itself() {
        let building = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(6, 4, 1)).unwrap();
        for (net, q) in [(booster(), 0.8), (building, 0.0375)] {
            let agents = Agents::from_network(&net, &CostWeights::default());
            let design = flows(&agents, q);
            let mut plant = DesignPlant::new(&net, &agents);
            let pumps = plant.design(&design).unwrap();
            let mut settings = net.initial_settings();
            for d in &pumps {
                settings[agents.list[agents.index(&d.pump).unwrap()].link] = d.speed;
            }
            for i in agents.valves() {
                let link = agents.list[i].link;
                let l = &net.links[link];
                let LinkKind::Valve(valve) = &l.kind else { unreachable!() };
                let (flow, drop) = (plant.state.flows[link], plant.state.heads[l.from] - plant.state.heads[l.to]);
                settings[link] = match plant.state.status[link] {
                    LinkStatus::Active => valve.opening_for_kv(flow / drop.sqrt()),
                    _ => 1.0,
                };
            }
            let mut state = HydraulicState::cold(&net);
            Solver::new(&net).solve_steady(&net, &settings, &mut state).unwrap();
            // A fully open valve passing 0.0375 m³/h through Kvs 3 loses 1.6e-4 bar: the
            // solver's 1e-9 bar fixes its flow to δh / (2 Δh) ≈ 3e-6 of it.
            for i in agents.valves() {
                let got = state.flows[agents.list[i].link];
                assert!((got - q).abs() < 1e-5 * q, "{} {}: {got} m³/h, design {q}", net.name, agents.list[i].id);
            }
            for d in &pumps {
                let l = &net.links[agents.list[agents.index(&d.pump).unwrap()].link];
                let head = state.heads[l.to] - state.heads[l.from];
                assert!((head - d.head).abs() < 1e-6, "{} {}: {head} bar, designed {}", net.name, d.pump, d.head);
            }
        }
    }

    #[test]
    fn the_proportional_curves_start_at_the_static_lift_of_each_zone() {
        let net = booster();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let plant = DesignPlant::new(&net, &agents);
        assert_eq!(plant.groups.len(), 2, "pumps 1 and 2 are in series: {:?}", plant.groups);
        let curves = design_pressure_curves(&net, &agents, &flows(&agents, 0.8), true).unwrap();
        // pump 1 lifts from the tank (0 m) to valve 3's outlet (1.4 m), pump 2 on to valve 5's (3.0 m)
        let bar = hydraulics::units::BAR_PER_METRE;
        assert!((curves[0].0.constant - 1.4 * bar).abs() < 1e-12, "{:?}", curves[0]);
        assert!((curves[1].0.constant - 1.6 * bar).abs() < 1e-12, "{:?}", curves[1]);
        assert!(curves.iter().all(|(c, d)| c.slope > 0.0 && d.zero_flow_head == c.constant));
    }

    #[test]
    fn a_larger_safety_factor_asks_for_more_pressure_and_proportional_starts_lower() {
        let net = booster();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let at = |s: f64, prop: bool| design_pressure_curves(&net, &agents, &flows(&agents, 0.6 * s), prop).unwrap();
        let (c10, c15) = (at(1.0, false), at(1.5, false));
        for k in 0..2 {
            assert!(c15[k].0.constant > c10[k].0.constant);
        }
        let p = at(1.2, true);
        let c = at(1.2, false);
        for k in 0..2 {
            // the line meets the constant-pressure set point at the design flow
            let at_design = p[k].0.constant + p[k].0.slope * p[k].1.flow;
            assert!((at_design - c[k].0.constant).abs() < 1e-6);
            assert!(p[k].0.constant < c[k].0.constant && p[k].0.slope > 0.0);
        }
    }
}
