//! The network model: a directed graph of nodes and links, plain data apart from the solver.
//!
//! Built only through [`Network::new`], which checks every value and the topology, so a
//! `Network` in hand is always one the solver can work on.

use std::collections::HashMap;

use crate::components::{Actuator, Pipe, Pump, Valve, ValveCharacteristic};
use crate::demand::DemandModel;
use crate::error::ModelError;
use crate::friction::{FOOT, Roughness, WATER_VISCOSITY};
use crate::pump_curve::{Efficiency, HeadLaw, PumpHead};
use crate::tank::Tank;
use crate::units::{BAR_PER_METRE, SECONDS_PER_HOUR};
use crate::valves::{ControlStatus, EpanetValve, EpanetValveKind, ValveFunction};

/// What a node is.
#[derive(Debug, Clone, PartialEq)]
pub enum NodeKind {
    /// A junction: head unknown; `demand` (m³/h) leaves the network here (its full demand under
    /// pressure-driven demand), and an emitter of coefficient `emitter` (m³/h per bar^γ, 0 for
    /// none) discharges q = C p^γ at pressure p, γ = [`HydraulicOptions::emitter_exponent`].
    Junction { demand: f64, emitter: f64 },
    /// A reservoir or break tank: fixed head, free surface at the node's elevation plus a gauge
    /// `pressure` (bar) above it (0 for an open tank). An EPANET reservoir of head H (m) is one
    /// at elevation H with pressure 0.
    Reservoir { pressure: f64 },
    /// An outlet to the atmosphere at the node's elevation (gauge pressure 0).
    Outlet,
    /// A storage tank: in a steady solve a fixed head at elevation + level (its initial level
    /// in [`Node::fixed_head`]; a solver reads the present one from `HydraulicState::heads`).
    Tank(Tank),
}

/// Network-wide options of the hydraulics (EPANET's `[OPTIONS]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HydraulicOptions {
    /// Kinematic viscosity ν of the water (m²/s), for Darcy–Weisbach pipes; EPANET's default
    /// 1.1e-5 ft²/s = 1.022e-6 m²/s.
    pub viscosity: f64,
    /// Emitter exponent γ in q = C p^γ (EPANET's `EMITTER EXPONENT`, default 0.5).
    pub emitter_exponent: f64,
    /// Demand-driven (default) or pressure-driven demands.
    pub demand_model: DemandModel,
    /// Conductance c (m³/h per bar) of a closed link, which then passes Q = c ΔH. 0 (the
    /// default): shut tight. A network read from EPANET's `.inp` has EPANET's
    /// [`crate::coefficients::epanet_closed_conductance`]: its tiny leak, integrated over hours,
    /// moves a tank's level, and with it the times of its level controls.
    pub closed_link_conductance: f64,
    /// EPANET's `ACCURACY`: where set (a network read from `.inp`), a steady solve stops as
    /// EPANET's does, at the first trial whose relative flow change Σ|ΔQ| / Σ|Q| (links,
    /// emitters and pressure-driven demands) is at most this and after which no status changes;
    /// `None` (fluidmas's own networks): once no open link's energy balance is off by more than
    /// `SolverOptions::head_tolerance`.
    pub accuracy: Option<f64>,
}

impl Default for HydraulicOptions {
    fn default() -> Self {
        HydraulicOptions {
            viscosity: WATER_VISCOSITY,
            emitter_exponent: 0.5,
            demand_model: DemandModel::DemandDriven,
            closed_link_conductance: 0.0,
            accuracy: None,
        }
    }
}

/// A node of the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    pub id: String,
    /// Height z (m).
    pub elevation: f64,
    pub kind: NodeKind,
}

impl Node {
    /// The fixed piezometric head H = p + ρ g z (bar) of a reservoir or outlet; `None` for a
    /// junction, whose head the solver finds.
    /// A tank's is its elevation plus its initial level.
    pub fn fixed_head(&self) -> Option<f64> {
        match &self.kind {
            NodeKind::Junction { .. } => None,
            NodeKind::Reservoir { pressure } => Some(pressure + self.elevation * BAR_PER_METRE),
            NodeKind::Outlet => Some(self.elevation * BAR_PER_METRE),
            NodeKind::Tank(t) => Some((self.elevation + t.initial_level) * BAR_PER_METRE),
        }
    }

    /// Demand drawn at the node (m³/h); 0 for fixed-head nodes.
    pub fn demand(&self) -> f64 {
        match self.kind {
            NodeKind::Junction { demand, .. } => demand,
            _ => 0.0,
        }
    }

    /// Emitter coefficient C (m³/h per bar^γ) of a junction; 0 for none and for other nodes.
    pub fn emitter(&self) -> f64 {
        match self.kind {
            NodeKind::Junction { emitter, .. } => emitter,
            _ => 0.0,
        }
    }

    /// Gauge pressure p = H − ρ g z (bar) for a piezometric head H (bar).
    pub fn pressure(&self, head: f64) -> f64 {
        head - self.elevation * BAR_PER_METRE
    }
}

/// What a link is.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkKind {
    Pipe(Pipe),
    Pump(Pump),
    Valve(Valve),
    /// A resistance that closes against reverse flow (Q ≥ 0).
    CheckValve(Pipe),
}

impl LinkKind {
    /// The name of the kind as the network file spells it (an EPANET valve by its kind, `prv`).
    pub fn name(&self) -> &'static str {
        match self {
            LinkKind::Pipe(_) => "pipe",
            LinkKind::Pump(_) => "pump",
            LinkKind::Valve(v) => match &v.function {
                ValveFunction::Control => "valve",
                ValveFunction::Epanet(e) => match e.kind {
                    EpanetValveKind::PressureReducing => "prv",
                    EpanetValveKind::PressureSustaining => "psv",
                    EpanetValveKind::PressureBreaker => "pbv",
                    EpanetValveKind::FlowControl => "fcv",
                    EpanetValveKind::Throttle => "tcv",
                    EpanetValveKind::GeneralPurpose(_) => "gpv",
                },
            },
            LinkKind::CheckValve(_) => "check_valve",
        }
    }

    /// The flow Q at which the link's head loss equals `head_loss` (bar): the inverse of
    /// [`LinkKind::law`]. For a pump the operating point on the falling branch of its curve
    /// (Q ≥ 0; 0 if the pump cannot reach that head); 0 for a closed valve.
    /// For a conduit the friction law alone (D-W at f = 0.02), for an EPANET valve its open
    /// law: a first guess, which Newton then refines.
    pub fn flow_for_head_loss(&self, setting: f64, head_loss: f64) -> f64 {
        match self {
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => {
                let l = match p.conduit.map(|c| c.roughness) {
                    Some(Roughness::DarcyWeisbach(_)) => 0.02 * p.resistance,
                    _ => p.resistance,
                };
                (head_loss.abs() / l).powf(1.0 / p.exponent).copysign(head_loss)
            }
            LinkKind::Valve(v) => match &v.function {
                ValveFunction::Control => match v.valve_resistance(setting) {
                    Some(l) => (head_loss.abs() / l).sqrt().copysign(head_loss),
                    None => 0.0,
                },
                ValveFunction::Epanet(e) => {
                    let l = e.open_loss();
                    if l > 0.0 { (head_loss.abs() / l).sqrt().copysign(head_loss) } else { 0.0 }
                }
            },
            LinkKind::Pump(p) if p.head == PumpHead::Quadratic => {
                // α1 Q² + α2 n Q + α3 n² = −h_L, larger root (α1 < 0).
                let [a1, a2, a3] = p.alpha;
                let b = a2 * setting;
                let c = a3 * setting * setting + head_loss;
                let disc = b * b - 4.0 * a1 * c;
                if disc < 0.0 { 0.0 } else { ((-b - disc.sqrt()) / (2.0 * a1)).max(0.0) }
            }
            LinkKind::Pump(p) => {
                // An EPANET curve falls with Q: bisect Δp(Q, n) = −h_L on [0, Q_hi], Q_hi doubled
                // until the head there is below the target.
                let law = p.head_law();
                let target = -head_loss;
                if setting <= 0.0 || law.head(0.0, setting).0 < target {
                    return 0.0;
                }
                let mut hi = 1.0;
                while law.head(hi, setting).0 > target && hi < 1e12 {
                    hi *= 2.0;
                }
                let mut lo = 0.0;
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if law.head(mid, setting).0 > target { lo = mid } else { hi = mid }
                }
                0.5 * (lo + hi)
            }
        }
    }

    /// What a controller sets on this kind of link, if anything.
    /// A GPV has none (its curve is its law); a pipe's status is set apart from settings
    /// ([`ControlStatus`]).
    pub fn settable(&self) -> Option<Quantity> {
        match self {
            LinkKind::Pump(_) => Some(Quantity::Speed),
            LinkKind::Valve(v) => match &v.function {
                ValveFunction::Control => Some(Quantity::Opening),
                ValveFunction::Epanet(e) if matches!(e.kind, EpanetValveKind::GeneralPurpose(_)) => None,
                ValveFunction::Epanet(_) => Some(Quantity::Setting),
            },
            LinkKind::Pipe(_) | LinkKind::CheckValve(_) => None,
        }
    }

    /// Whether this is an EPANET valve that acts on its setting (PRV, PSV, FCV, PBV, TCV; not
    /// a GPV): it is active unless its status is fixed, and fixed open it is only its minor loss.
    pub fn regulates(&self) -> bool {
        self.epanet_valve().is_some_and(|e| !matches!(e.kind, EpanetValveKind::GeneralPurpose(_)))
    }

    /// Where EPANET's solver starts the link's flow (m³/h; its `initlinkflow`): a conduit or an
    /// EPANET valve at a velocity of 1 ft/s, Q = 0.3048 m/s · π d² / 4; an EPANET pump at its
    /// design flow times its speed `setting` ([`PumpHead::design_flow`]). `None` for the paper's
    /// laws.
    pub fn epanet_initial_flow(&self, setting: f64) -> Option<f64> {
        let one_foot_per_second = |d: f64| FOOT * SECONDS_PER_HOUR * std::f64::consts::PI * d * d / 4.0;
        match self {
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => p.conduit.map(|c| one_foot_per_second(c.diameter)),
            LinkKind::Pump(p) => p.head.design_flow().map(|q| setting * q),
            LinkKind::Valve(_) => self.epanet_valve().map(|e| one_foot_per_second(e.diameter)),
        }
    }

    /// Whether the link follows one of EPANET's laws (a conduit pipe, an EPANET pump curve or
    /// power, an EPANET valve) rather than one of the paper's.
    pub fn is_epanet(&self) -> bool {
        match self {
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => p.conduit.is_some(),
            LinkKind::Pump(p) => p.head != PumpHead::Quadratic,
            LinkKind::Valve(v) => v.function != ValveFunction::Control,
        }
    }

    /// The EPANET valve this link is, if it is one.
    pub fn epanet_valve(&self) -> Option<&EpanetValve> {
        match self {
            LinkKind::Valve(Valve { function: ValveFunction::Epanet(e), .. }) => Some(e),
            _ => None,
        }
    }

    /// The link's water-column inertance (bar·s/(m³/h)); pumps and valves are taken as lumped.
    pub fn inertance(&self) -> f64 {
        match self {
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => p.inertance,
            LinkKind::Pump(_) | LinkKind::Valve(_) => 0.0,
        }
    }
}

/// A link from node `from` to node `to` (indices into [`Network::nodes`]); positive flow runs
/// from → to.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub id: String,
    pub from: usize,
    pub to: usize,
    pub kind: LinkKind,
    /// The setting the network file gives: speed command of a pump, opening of a control valve,
    /// an EPANET valve's setting in its own unit ([`crate::valves`]), 1 otherwise.
    pub initial_setting: f64,
    /// The status the network file fixes (EPANET's `[STATUS]`, a pipe's `CLOSED`); `Active`
    /// for none.
    pub initial_status: ControlStatus,
    /// Whether the link passes forward flow only: pumps and check valves by their non-return
    /// valve, and every link that discharges into an outlet (nothing flows back in from the
    /// atmosphere).
    pub one_way: bool,
}

impl Link {
    /// Where the link's actuator settles for a command: a pump's drive speed (0 below n_min,
    /// at most n_max), a valve's commanded opening.
    pub fn actuator_target(&self, command: f64) -> f64 {
        match &self.kind {
            LinkKind::Pump(p) => p.drive_speed(command),
            _ => command,
        }
    }

    /// The actuator that moves the link's setting: a pump's speed or a valve's opening.
    pub fn actuator(&self) -> Option<Actuator> {
        match &self.kind {
            LinkKind::Pump(p) => Some(p.actuator),
            LinkKind::Valve(v) => Some(v.actuator),
            LinkKind::Pipe(_) | LinkKind::CheckValve(_) => None,
        }
    }

    /// Where the actuator at `position` stands after `command` has been held for `duration` (s),
    /// stepped as the simulator steps it (physics step `dt`, s); [`Link::actuator_target`] at
    /// once for a link without an actuator, or where `duration` or `dt` is not a time.
    pub fn setting_after(&self, position: f64, command: f64, duration: f64, dt: f64) -> f64 {
        let target = self.actuator_target(command);
        let Some(actuator) = self.actuator().filter(|_| dt > 0.0 && duration.is_finite() && duration / dt < 1e9) else {
            return target;
        };
        (0..crate::dynamics::steps_in(duration, dt)).fold(position, |x, _| actuator.advance(x, target, dt))
    }

    /// The command in `range` that brings the actuator from `position` to `setting` in
    /// `duration` (s), the inverse of [`Link::setting_after`] found by bisection (the setting
    /// reached rises with the command). Of the commands that get there (a rate limit makes
    /// several do), the one nearest `position`; where `setting` is out of reach, the end of
    /// `range` nearest it.
    pub fn command_reaching(&self, position: f64, setting: f64, range: (f64, f64), duration: f64, dt: f64) -> f64 {
        let reached = |command: f64| self.setting_after(position, command, duration, dt);
        let (mut lo, mut hi) = range;
        // Moving up: the least command that gets there (kept in `hi`); moving down: the
        // greatest (kept in `lo`).
        let up = setting >= position;
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            let too_high = if up { reached(mid) >= setting } else { reached(mid) > setting };
            if too_high {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        if up { hi } else { lo }
    }

    /// For a one-way link: the head it adds at zero flow, so that it opens when
    /// H_from − H_to + that head > 0 (a pump's shut-off head α3 n², 0 otherwise). `None` for a
    /// two-way link.
    pub fn opening_head(&self, setting: f64) -> Option<f64> {
        match &self.kind {
            LinkKind::Pump(p) => Some(p.shutoff_head(setting)),
            _ => self.one_way.then_some(0.0),
        }
    }
}

/// A link as written in an input, its ends named by node id.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkDef {
    pub id: String,
    pub from: String,
    pub to: String,
    pub kind: LinkKind,
    pub initial_setting: f64,
    pub initial_status: ControlStatus,
}

/// What can be set on a link: a pump's speed, a control valve's opening or an EPANET valve's
/// setting (pressure bar, head loss bar, flow m³/h or loss coefficient, by its kind).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Speed,
    Opening,
    Setting,
}

impl Quantity {
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Speed => "speed",
            Quantity::Opening => "opening",
            Quantity::Setting => "setting",
        }
    }
}

/// The address of the central control unit on the agents' message bus (`agents::CENTRAL`),
/// which shares its address space with the components: no node or link may take it.
pub const CENTRAL_UNIT_ID: &str = "central";

/// Characters an id may not hold: `=` ends the id in `--set ID.QUANTITY=VALUE`, and `/`, `\`
/// would make a path of an id that names a file or folder.
const FORBIDDEN_IN_IDS: [char; 3] = ['=', '/', '\\'];

/// Check the id of node or link `place` (`nodes[k]`, `links[k]`): not empty, not
/// [`CENTRAL_UNIT_ID`], no control characters, no leading or trailing whitespace, none of
/// [`FORBIDDEN_IN_IDS`]. Commas, quotes and dots are allowed: the CSV outputs quote them, and
/// `--set` and the `ID.quantity` columns split at the last dot.
pub fn check_id(id: &str, place: &str) -> Result<(), ModelError> {
    let bad = |rule: &str| Err(ModelError::new(if id.is_empty() { place } else { id }, "id", rule));
    if id.is_empty() {
        return bad("must not be empty");
    }
    if id == CENTRAL_UNIT_ID {
        return bad("'central' is reserved for the central control unit of the agents; choose another id");
    }
    if id.chars().any(char::is_control) {
        return bad(&format!("must not hold control characters, got {id:?}"));
    }
    if id.trim() != id {
        return bad(&format!("must not start or end with whitespace, got {id:?}"));
    }
    if let Some(c) = id.chars().find(|c| FORBIDDEN_IN_IDS.contains(c)) {
        return bad(&format!("must not hold '{c}', got {id:?}"));
    }
    Ok(())
}

/// A validated hydraulic network.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    pub name: String,
    pub nodes: Vec<Node>,
    pub links: Vec<Link>,
    /// Network-wide hydraulic options.
    pub options: HydraulicOptions,
    node_index: HashMap<String, usize>,
    link_index: HashMap<String, usize>,
}

impl Network {
    /// Build and validate a network with the default [`HydraulicOptions`]: ids valid
    /// ([`check_id`]) and unique among the nodes and among the links (a link may share a node's
    /// id, as in EPANET), link ends known, every value physical,
    /// at least one reservoir or tank, and every node connected to one.
    pub fn new(name: impl Into<String>, nodes: Vec<Node>, link_defs: Vec<LinkDef>) -> Result<Self, ModelError> {
        Self::with_options(name, nodes, link_defs, HydraulicOptions::default())
    }

    /// [`Network::new`] with network-wide `options`, which are checked too.
    pub fn with_options(
        name: impl Into<String>,
        nodes: Vec<Node>,
        link_defs: Vec<LinkDef>,
        options: HydraulicOptions,
    ) -> Result<Self, ModelError> {
        let name = name.into();
        validate_options(&name, &options)?;
        let mut node_index = HashMap::new();
        for (i, node) in nodes.iter().enumerate() {
            check_id(&node.id, &format!("nodes[{i}]"))?;
            if node_index.insert(node.id.clone(), i).is_some() {
                return Err(ModelError::new(&node.id, "id", "duplicate node id"));
            }
            validate_node(node)?;
        }
        let mut link_index = HashMap::new();
        let mut links = Vec::with_capacity(link_defs.len());
        for (k, def) in link_defs.into_iter().enumerate() {
            check_id(&def.id, &format!("links[{k}]"))?;
            // Nodes and links have a name space each, as in EPANET (Net1 has a node and a pipe
            // "10"): a link is only ever named where a link is meant.
            if link_index.contains_key(&def.id) {
                return Err(ModelError::new(&def.id, "id", "duplicate link id"));
            }
            let end = |field: &str, id: &str| {
                node_index
                    .get(id)
                    .copied()
                    .ok_or_else(|| ModelError::new(&def.id, field, format!("unknown node '{id}'")))
            };
            let from = end("from", &def.from)?;
            let to = end("to", &def.to)?;
            if from == to {
                return Err(ModelError::new(&def.id, "to", "a link must join two different nodes"));
            }
            validate_link_kind(&def.id, &def.kind)?;
            // EPANET's error 219: a PRV holds the head of its downstream node, a PSV of its
            // upstream one, which must therefore be junctions.
            let held = match def.kind.epanet_valve().map(|e| &e.kind) {
                Some(EpanetValveKind::PressureReducing) => Some(("to", to)),
                Some(EpanetValveKind::PressureSustaining) => Some(("from", from)),
                _ => None,
            };
            if let Some((field, node)) = held.filter(|&(_, node)| nodes[node].fixed_head().is_some()) {
                return Err(ModelError::new(
                    &def.id,
                    field,
                    format!("'{}' must be a junction: the valve holds its pressure", nodes[node].id),
                ));
            }
            if nodes[from].kind == NodeKind::Outlet {
                return Err(ModelError::new(
                    &def.id,
                    "from",
                    format!(
                        "'{}' is an outlet: links lead into an outlet (to = \"{}\"), never out of it",
                        def.from, def.from
                    ),
                ));
            }
            let discharges = nodes[to].kind == NodeKind::Outlet;
            let one_way = discharges || matches!(def.kind, LinkKind::Pump(_) | LinkKind::CheckValve(_));
            link_index.insert(def.id.clone(), links.len());
            let link = Link {
                id: def.id,
                from,
                to,
                kind: def.kind,
                initial_setting: def.initial_setting,
                initial_status: def.initial_status,
                one_way,
            };
            if let Some(q) = link.kind.settable() {
                validate_setting(&link, q, link.initial_setting, q.name())?;
            }
            links.push(link);
        }
        let net = Network { name, nodes, links, options, node_index, link_index };
        net.check_connected()?;
        Ok(net)
    }

    /// Index of the node with this id.
    pub fn node(&self, id: &str) -> Option<usize> {
        self.node_index.get(id).copied()
    }

    /// Index of the link with this id.
    pub fn link(&self, id: &str) -> Option<usize> {
        self.link_index.get(id).copied()
    }

    /// Indices of the pumps, in file order.
    pub fn pumps(&self) -> impl Iterator<Item = (usize, &Pump)> {
        self.links.iter().enumerate().filter_map(|(i, l)| match &l.kind {
            LinkKind::Pump(p) => Some((i, p)),
            _ => None,
        })
    }

    /// Indices of the valves, in file order.
    pub fn valves(&self) -> impl Iterator<Item = (usize, &Valve)> {
        self.links.iter().enumerate().filter_map(|(i, l)| match &l.kind {
            LinkKind::Valve(v) => Some((i, v)),
            _ => None,
        })
    }

    /// The links as [`Network::new`] takes them (ends by node id): to build an edited copy.
    pub fn link_defs(&self) -> Vec<LinkDef> {
        self.links
            .iter()
            .map(|l| LinkDef {
                id: l.id.clone(),
                from: self.nodes[l.from].id.clone(),
                to: self.nodes[l.to].id.clone(),
                kind: l.kind.clone(),
                initial_setting: l.initial_setting,
                initial_status: l.initial_status,
            })
            .collect()
    }

    /// The settings the file gives, one per link (speed for pumps, opening for valves, 1 else).
    pub fn initial_settings(&self) -> Vec<f64> {
        self.links.iter().map(|l| l.initial_setting).collect()
    }

    /// The statuses the file fixes, one per link ([`ControlStatus::Active`] where none).
    pub fn initial_statuses(&self) -> Vec<ControlStatus> {
        self.links.iter().map(|l| l.initial_status).collect()
    }

    /// The demands the file gives, one per node (m³/h; 0 for fixed-head nodes).
    pub fn base_demands(&self) -> Vec<f64> {
        self.nodes.iter().map(Node::demand).collect()
    }

    /// Indices of the tanks, in file order.
    pub fn tanks(&self) -> impl Iterator<Item = (usize, &Tank)> {
        self.nodes.iter().enumerate().filter_map(|(i, n)| match &n.kind {
            NodeKind::Tank(t) => Some((i, t)),
            _ => None,
        })
    }

    /// The actual settings that commands settle to in steady state (see [`Link::actuator_target`]).
    pub fn steady_settings(&self, commands: &[f64]) -> Vec<f64> {
        self.links.iter().zip(commands).map(|(l, &c)| l.actuator_target(c)).collect()
    }

    /// Check a setting for link `link` and return it: a pump speed in [0, n_max], a valve
    /// opening in [0, 1], finite. The error names the link and the quantity.
    pub fn check_setting(&self, link: usize, quantity: Quantity, value: f64) -> Result<f64, ModelError> {
        let l = &self.links[link];
        match l.kind.settable() {
            Some(q) if q == quantity => validate_setting(l, q, value, q.name()).map(|_| value),
            Some(q) => Err(ModelError::new(
                &l.id,
                quantity.name(),
                format!("a {} has no {}; set its {} instead", l.kind.name(), quantity.name(), q.name()),
            )),
            None => Err(ModelError::new(&l.id, quantity.name(), format!("a {} has nothing to set", l.kind.name()))),
        }
    }

    /// Parse and apply `ID.QUANTITY=VALUE` (e.g. `pump1.speed=0.8`, `valve3.opening=0.5`).
    pub fn apply_setting(&self, settings: &mut [f64], spec: &str) -> Result<(), ModelError> {
        let bad = |msg: &str| ModelError::new(spec, "setting", msg.to_string());
        let (target, value) =
            spec.split_once('=').ok_or_else(|| bad("expected ID.QUANTITY=VALUE, e.g. pump1.speed=0.8"))?;
        let (id, quantity) =
            target.trim().rsplit_once('.').ok_or_else(|| bad("expected ID.QUANTITY=VALUE, e.g. valve1.opening=0.5"))?;
        let link = self.link(id).ok_or_else(|| {
            let settable: Vec<&str> =
                self.links.iter().filter(|l| l.kind.settable().is_some()).map(|l| l.id.as_str()).collect();
            ModelError::new(id, "id", format!("no such link; links with a setting: {}", settable.join(", ")))
        })?;
        let quantity = match quantity {
            "speed" => Quantity::Speed,
            "opening" => Quantity::Opening,
            "setting" => Quantity::Setting,
            other => {
                return Err(ModelError::new(
                    id,
                    other,
                    "unknown quantity; use speed (pumps), opening (control valves) or setting (EPANET valves)",
                ));
            }
        };
        let value: f64 = value
            .trim()
            .parse()
            .map_err(|_| ModelError::new(id, quantity.name(), format!("'{}' is not a number", value.trim())))?;
        settings[link] = self.check_setting(link, quantity, value)?;
        Ok(())
    }

    /// A content fingerprint of the plant: `fnv1a64:` and 16 hex digits of the 64-bit FNV-1a
    /// hash of a canonical serialisation of everything that sets its hydraulics — the name, and
    /// in file order every node (id, elevation, kind, demand or pressure, emitter, tank) and every
    /// link (id, the ids of its ends, kind and every coefficient, actuator lag and rate limit,
    /// EPANET conduit, curves and valve included), and the options. The links' initial settings
    /// and statuses are left out: they are the state a run starts from, not the plant. Strings
    /// are written as their UTF-8 length (u64) and bytes, numbers as the IEEE 754 bits of the
    /// f64 (−0 as +0), both little-endian, each field behind a one-byte tag. What EPANET added
    /// to the model is written only where it differs from what the paper's plants have (no
    /// emitter, no conduit, the paper's pump and valve laws, default options), so that their
    /// fingerprints are those of before.
    ///
    /// FNV-1a, hand-written here, because the fingerprint must not change with a dependency's
    /// version or the platform (std's `Hasher`s promise neither) and tells models of different
    /// plants apart — it guards against mistakes, not an adversary, so a cryptographic hash would
    /// buy nothing.
    pub fn fingerprint(&self) -> String {
        let mut h = Fnv1a::default();
        h.text(&self.name);
        for node in &self.nodes {
            h.text(&node.id);
            h.number(node.elevation);
            match &node.kind {
                NodeKind::Junction { demand, emitter } => {
                    h.tag(b'J').number(*demand);
                    if *emitter != 0.0 {
                        h.tag(b'E').number(*emitter);
                    }
                }
                NodeKind::Reservoir { pressure } => {
                    h.tag(b'R').number(*pressure);
                }
                NodeKind::Outlet => {
                    h.tag(b'O');
                }
                NodeKind::Tank(t) => {
                    h.tag(b'T')
                        .numbers(&[t.initial_level, t.min_level, t.max_level, t.diameter, t.min_volume])
                        .tag(u8::from(t.overflow));
                    if let Some(c) = &t.volume_curve {
                        h.curve(c);
                    }
                }
            };
        }
        for link in &self.links {
            h.text(&link.id).text(&self.nodes[link.from].id).text(&self.nodes[link.to].id);
            match &link.kind {
                LinkKind::Pipe(p) => h.tag(b'p').pipe(p),
                LinkKind::CheckValve(p) => h.tag(b'c').pipe(p),
                LinkKind::Pump(p) => {
                    h.tag(b'P')
                        .numbers(&p.alpha)
                        .numbers(&p.beta)
                        .numbers(&[p.speed_min, p.speed_max, p.power_min, p.power_max])
                        .numbers(&[p.actuator.time_constant, p.actuator.rate_limit]);
                    match &p.head {
                        PumpHead::Quadratic => {}
                        PumpHead::Curve(c) => {
                            h.tag(b'H').curve(c);
                        }
                        PumpHead::ConstantPower(w) => {
                            h.tag(b'W').number(*w);
                        }
                    }
                    match &p.efficiency {
                        Efficiency::Polynomial => &mut h,
                        Efficiency::Constant(e) => h.tag(b'n').number(*e),
                        Efficiency::Curve(c) => h.tag(b'N').curve(c),
                    }
                }
                LinkKind::Valve(v) => {
                    h.tag(b'V').number(v.kvs);
                    match v.characteristic {
                        ValveCharacteristic::Linear => h.tag(b'l'),
                        ValveCharacteristic::EqualPercentage { rangeability } => h.tag(b'e').number(rangeability),
                    };
                    h.numbers(&[v.actuator.time_constant, v.actuator.rate_limit]);
                    if let ValveFunction::Epanet(e) = &v.function {
                        h.tag(b'X').text(e.kind.code()).numbers(&[e.diameter, e.minor_loss]);
                        if let EpanetValveKind::GeneralPurpose(c) = &e.kind {
                            h.curve(c);
                        }
                    }
                    &mut h
                }
            };
        }
        if self.options != HydraulicOptions::default() {
            let o = &self.options;
            h.tag(b'o').numbers(&[o.viscosity, o.emitter_exponent]);
            if let DemandModel::PressureDriven { minimum_pressure, required_pressure, exponent } = o.demand_model {
                h.tag(b'd').numbers(&[minimum_pressure, required_pressure, exponent]);
            }
        }
        format!("fnv1a64:{:016x}", h.0)
    }

    fn check_connected(&self) -> Result<(), ModelError> {
        let sources: Vec<usize> = (0..self.nodes.len())
            .filter(|&i| matches!(self.nodes[i].kind, NodeKind::Reservoir { .. } | NodeKind::Tank(_)))
            .collect();
        if sources.is_empty() {
            return Err(ModelError::new(
                &self.name,
                "nodes",
                "the network has no source: add a node of type \"reservoir\" or \"tank\"",
            ));
        }
        let mut adjacency = vec![Vec::new(); self.nodes.len()];
        for l in &self.links {
            adjacency[l.from].push(l.to);
            adjacency[l.to].push(l.from);
        }
        let mut seen = vec![false; self.nodes.len()];
        let mut stack = sources;
        for &s in &stack {
            seen[s] = true;
        }
        while let Some(n) = stack.pop() {
            for &m in &adjacency[n] {
                if !seen[m] {
                    seen[m] = true;
                    stack.push(m);
                }
            }
        }
        match seen.iter().position(|s| !s) {
            Some(i) => Err(ModelError::new(&self.nodes[i].id, "links", "not connected to any reservoir or tank")),
            None => Ok(()),
        }
    }
}

fn validate_setting(link: &Link, quantity: Quantity, value: f64, field: &str) -> Result<(), ModelError> {
    let max = match (&link.kind, quantity) {
        (LinkKind::Pump(p), Quantity::Speed) => p.speed_max,
        (_, Quantity::Setting) => f64::INFINITY,
        _ => 1.0,
    };
    if value.is_infinite() {
        return Err(ModelError::new(&link.id, field, format!("must be finite, got {value}")));
    }
    if !value.is_finite() || !(0.0..=max).contains(&value) {
        return Err(ModelError::new(&link.id, field, format!("must be in [0, {max}], got {value}")));
    }
    Ok(())
}

/// A check that a value is finite and satisfies `ok`, else an error naming component and field.
fn require(id: &str, field: &str, value: f64, ok: bool, rule: &str) -> Result<(), ModelError> {
    if value.is_finite() && ok { Ok(()) } else { Err(ModelError::new(id, field, format!("{rule}, got {value}"))) }
}

fn validate_node(node: &Node) -> Result<(), ModelError> {
    let id = &node.id;
    require(id, "elevation", node.elevation, true, "must be a finite number (m)")?;
    match &node.kind {
        NodeKind::Junction { demand, emitter } => {
            require(id, "demand", *demand, true, "must be a finite number (m³/h)")?;
            require(id, "emitter", *emitter, *emitter >= 0.0, "must be ≥ 0 (m³/h per bar^γ)")
        }
        NodeKind::Reservoir { pressure } => require(id, "pressure", *pressure, true, "must be a finite number (bar)"),
        NodeKind::Outlet => Ok(()),
        NodeKind::Tank(t) => t.validate(id),
    }
}

fn validate_options(name: &str, o: &HydraulicOptions) -> Result<(), ModelError> {
    require(name, "viscosity", o.viscosity, o.viscosity > 0.0, "must be > 0 (m²/s)")?;
    require(name, "emitter_exponent", o.emitter_exponent, o.emitter_exponent > 0.0, "must be > 0")?;
    if let DemandModel::PressureDriven { minimum_pressure, required_pressure, exponent } = o.demand_model {
        require(name, "minimum_pressure", minimum_pressure, true, "must be a finite number (bar)")?;
        require(
            name,
            "required_pressure",
            required_pressure,
            required_pressure > minimum_pressure,
            &format!("must exceed minimum_pressure = {minimum_pressure} (bar)"),
        )?;
        require(name, "pressure_exponent", exponent, exponent > 0.0, "must be > 0")?;
    }
    Ok(())
}

fn validate_pipe(id: &str, p: &Pipe) -> Result<(), ModelError> {
    require(id, "resistance", p.resistance, p.resistance > 0.0, "must be > 0 (bar/(m³/h)²)")?;
    require(id, "exponent", p.exponent, (1.0..=3.0).contains(&p.exponent), "must be in [1, 3]")?;
    require(id, "inertance", p.inertance, p.inertance >= 0.0, "must be ≥ 0")?;
    let Some(c) = &p.conduit else { return Ok(()) };
    require(id, "length", c.length, c.length > 0.0, "must be > 0 (m)")?;
    require(id, "diameter", c.diameter, c.diameter > 0.0, "must be > 0 (m)")?;
    require(id, "minor_loss", c.minor_loss, c.minor_loss >= 0.0, "must be ≥ 0")?;
    let (field, rule, ok) = match c.roughness {
        Roughness::HazenWilliams(x) => ("roughness", "Hazen–Williams C must be > 0", x > 0.0),
        Roughness::DarcyWeisbach(x) => ("roughness", "Darcy–Weisbach ε must be ≥ 0 (mm)", x >= 0.0),
        Roughness::ChezyManning(x) => ("roughness", "Chezy–Manning n must be > 0", x > 0.0),
    };
    require(id, field, c.roughness.value(), ok, rule)?;
    let derived = Pipe::conduit(*c);
    if (derived.resistance, derived.exponent, derived.inertance) != (p.resistance, p.exponent, p.inertance) {
        return Err(ModelError::new(
            id,
            "resistance",
            format!(
                "resistance {}, exponent {} and inertance {} do not follow from the pipe's length, diameter and \
                 roughness ({}, {}, {} expected): build it with Pipe::conduit",
                p.resistance, p.exponent, p.inertance, derived.resistance, derived.exponent, derived.inertance
            ),
        ));
    }
    Ok(())
}

fn validate_actuator(id: &str, a: &crate::components::Actuator, tau: &str, rate: &str) -> Result<(), ModelError> {
    require(id, tau, a.time_constant, a.time_constant >= 0.0, "must be ≥ 0 (s)")?;
    if a.rate_limit.is_nan() || a.rate_limit <= 0.0 {
        return Err(ModelError::new(id, rate, format!("must be > 0 (1/s), got {}", a.rate_limit)));
    }
    Ok(())
}

fn validate_link_kind(id: &str, kind: &LinkKind) -> Result<(), ModelError> {
    match kind {
        LinkKind::Pipe(p) | LinkKind::CheckValve(p) => validate_pipe(id, p),
        LinkKind::Pump(p) => {
            let [a1, a2, a3] = p.alpha;
            if p.head == PumpHead::Quadratic {
                require(id, "alpha", a1, a1 < 0.0, "alpha[0] (Q² term) must be < 0: head must fall at high flow")?;
                require(id, "alpha", a2, true, "alpha[1] must be finite")?;
                require(id, "alpha", a3, a3 > 0.0, "alpha[2] (shut-off head at n = 1) must be > 0")?;
            } else if p.alpha != [0.0; 3] {
                return Err(ModelError::new(
                    id,
                    "alpha",
                    "a pump with an EPANET head curve or power has alpha = [0, 0, 0]",
                ));
            }
            HeadLaw::validate(&p.head, id)?;
            match &p.efficiency {
                Efficiency::Polynomial => {}
                Efficiency::Constant(e) => {
                    require(id, "efficiency", *e, *e > 0.0 && *e <= 100.0, "must be in (0, 100] (%)")?;
                }
                Efficiency::Curve(c) => c.validate(id, "efficiency_curve")?,
            }
            if p.efficiency != Efficiency::Polynomial && p.beta != [0.0; 5] {
                return Err(ModelError::new(id, "beta", "a pump with an efficiency has beta = [0, 0, 0, 0, 0]"));
            }
            for (k, b) in p.beta.iter().enumerate() {
                require(id, "beta", *b, true, &format!("beta[{k}] must be finite"))?;
            }
            require(id, "n_min", p.speed_min, p.speed_min >= 0.0, "must be ≥ 0")?;
            if p.speed_max.is_nan() || p.speed_max <= 0.0 {
                return Err(ModelError::new(id, "n_max", format!("must be > 0, got {}", p.speed_max)));
            }
            if p.speed_min > p.speed_max {
                return Err(ModelError::new(
                    id,
                    "n_min",
                    format!("n_min = {} exceeds n_max = {}", p.speed_min, p.speed_max),
                ));
            }
            require(id, "p_min", p.power_min, p.power_min >= 0.0, "must be ≥ 0 (W)")?;
            require(id, "p_max", p.power_max, p.power_max > p.power_min, "must exceed p_min (W)")?;
            validate_actuator(id, &p.actuator, "tau", "rate_limit")
        }
        LinkKind::Valve(v) => {
            if let ValveFunction::Epanet(e) = &v.function {
                require(id, "diameter", e.diameter, e.diameter > 0.0, "must be > 0 (m)")?;
                require(id, "minor_loss", e.minor_loss, e.minor_loss >= 0.0, "must be ≥ 0")?;
                if let EpanetValveKind::GeneralPurpose(c) = &e.kind {
                    c.validate(id, "head_loss_curve")?;
                }
                if v.kvs != e.open_kv() {
                    return Err(ModelError::new(
                        id,
                        "kvs",
                        format!(
                            "{} does not follow from the valve's diameter and minor loss ({} expected): build it \
                             with Valve::epanet",
                            v.kvs,
                            e.open_kv()
                        ),
                    ));
                }
                return validate_actuator(id, &v.actuator, "tau", "rate_limit");
            }
            require(id, "kvs", v.kvs, v.kvs > 0.0, "must be > 0 (m³/h/√bar)")?;
            if let crate::components::ValveCharacteristic::EqualPercentage { rangeability } = v.characteristic {
                require(id, "rangeability", rangeability, rangeability > 1.0, "must be > 1")?;
            }
            validate_actuator(id, &v.actuator, "tau", "rate_limit")
        }
    }
}

impl LinkKind {
    /// The link law at flow `flow` (m³/h) for the link's actual `setting` (pump speed, valve
    /// opening): h_L (bar) and dh_L/dQ. `None` when the setting closes the link (valve at v = 0).
    /// A Darcy–Weisbach pipe at EPANET's default viscosity; an EPANET valve as fully open (its
    /// regulating states are the solver's).
    pub fn law(&self, setting: f64, flow: f64) -> Option<crate::components::LinkLaw> {
        use crate::components::LinkLaw;
        match self {
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => {
                let (head_loss, slope) = p.head_loss(flow);
                Some(LinkLaw { head_loss, slope })
            }
            LinkKind::Pump(p) => {
                Some(LinkLaw { head_loss: -p.pump_head(flow, setting), slope: -p.pump_head_slope(flow, setting) })
            }
            LinkKind::Valve(v) => match &v.function {
                ValveFunction::Control => v
                    .valve_resistance(setting)
                    .map(|l| LinkLaw { head_loss: l * flow * flow.abs(), slope: 2.0 * l * flow.abs() }),
                ValveFunction::Epanet(e) => {
                    let (head_loss, slope) = crate::valves::open_valve_law(e.open_loss(), flow);
                    Some(LinkLaw { head_loss, slope })
                }
            },
        }
    }
}

/// The 64-bit FNV-1a hash (offset basis 0xcbf29ce484222325, prime 0x100000001b3) of the fields
/// fed to it, for [`Network::fingerprint`].
struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    fn bytes(&mut self, bytes: &[u8]) -> &mut Self {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
        self
    }

    fn tag(&mut self, tag: u8) -> &mut Self {
        self.bytes(&[tag])
    }

    fn text(&mut self, text: &str) -> &mut Self {
        self.tag(b's').bytes(&(text.len() as u64).to_le_bytes()).bytes(text.as_bytes())
    }

    fn number(&mut self, x: f64) -> &mut Self {
        let x = if x == 0.0 { 0.0 } else { x };
        self.tag(b'f').bytes(&x.to_bits().to_le_bytes())
    }

    fn numbers(&mut self, xs: &[f64]) -> &mut Self {
        for &x in xs {
            self.number(x);
        }
        self
    }

    fn curve(&mut self, c: &crate::curve::Curve) -> &mut Self {
        self.tag(b'C').text(&c.id).bytes(&(c.points.len() as u64).to_le_bytes());
        for x in c.flat() {
            self.number(x);
        }
        self
    }

    /// A pipe: l, m, I as the paper's plants have them, then the conduit if any.
    fn pipe(&mut self, p: &Pipe) -> &mut Self {
        self.numbers(&[p.resistance, p.exponent, p.inertance]);
        if let Some(c) = &p.conduit {
            self.tag(b'D').text(c.roughness.formula()).numbers(&[
                c.length,
                c.diameter,
                c.roughness.value(),
                c.minor_loss,
            ]);
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An edit of a network's parts, for rebuilding it changed.
    type PartsEdit<'a> = &'a dyn Fn(&mut Vec<Node>, &mut Vec<LinkDef>, &mut HydraulicOptions);

    #[test]
    fn the_fingerprint_follows_every_epanet_number() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/epanet_elements.toml");
        let net = crate::load_network(path).expect("the test network");
        let print = net.fingerprint();
        let rebuilt = |edit: PartsEdit| {
            let (mut nodes, mut defs, mut options) = (net.nodes.clone(), net.link_defs(), net.options);
            edit(&mut nodes, &mut defs, &mut options);
            Network::with_options(net.name.clone(), nodes, defs, options).expect("still a network").fingerprint()
        };
        let link = |id: &str| net.link(id).expect("in the network");
        let node = |id: &str| net.node(id).expect("in the network");
        let conduit = |d: &mut Vec<LinkDef>, k: usize, edit: &dyn Fn(&mut crate::friction::Conduit)| {
            if let LinkKind::Pipe(p) = &mut d[k].kind {
                let mut c = p.conduit.expect("a conduit");
                edit(&mut c);
                *p = Pipe::conduit(c);
            }
        };
        let changed = [
            rebuilt(&|_, _, o| o.viscosity *= 1.01),
            rebuilt(&|_, _, o| o.emitter_exponent = 0.6),
            rebuilt(&|n, _, _| n[node("j2")].kind = NodeKind::Junction { demand: 15.0, emitter: 2.5 }),
            rebuilt(&|n, _, _| {
                if let NodeKind::Tank(t) = &mut n[node("tank")].kind {
                    t.max_level += 0.5;
                }
            }),
            rebuilt(&|_, d, _| conduit(d, link("p1"), &|c| c.minor_loss += 0.1)),
            rebuilt(&|_, d, _| conduit(d, link("p2"), &|c| c.length += 1.0)),
            rebuilt(&|_, d, _| {
                if let LinkKind::Pump(p) = &mut d[link("pump1")].kind
                    && let PumpHead::Curve(c) = &mut p.head
                {
                    c.points[1].1 *= 0.99;
                }
            }),
            rebuilt(&|_, d, _| {
                if let LinkKind::Pump(p) = &mut d[link("pump1")].kind {
                    p.efficiency = Efficiency::Constant(70.0);
                }
            }),
            rebuilt(&|_, d, _| {
                if let LinkKind::Valve(v) = &mut d[link("prv1")].kind
                    && let ValveFunction::Epanet(e) = &v.function
                {
                    *v = Valve::epanet(EpanetValve { minor_loss: 0.7, ..e.clone() });
                }
            }),
        ];
        for (k, c) in changed.iter().enumerate() {
            assert_ne!(*c, print, "change {k} leaves the fingerprint");
        }
        assert_eq!(rebuilt(&|_, d, _| d[link("prv1")].initial_setting = 3.0), print, "a setting is not the plant");
        assert_eq!(rebuilt(&|_, d, _| d[link("p1")].initial_status = ControlStatus::Closed), print, "nor a status");
    }

    #[test]
    fn a_link_may_share_a_node_id_but_not_another_link_id() {
        let net = crate::booster_station();
        let mut defs = net.link_defs();
        defs[0].id = net.nodes[1].id.clone();
        let renamed = Network::new("same ids", net.nodes.clone(), defs.clone()).expect("EPANET's two name spaces");
        assert_eq!(renamed.link(&net.nodes[1].id), Some(0));
        assert_eq!(renamed.node(&net.nodes[1].id), Some(1));
        defs[1].id = defs[0].id.clone();
        let err = Network::new("twice", net.nodes.clone(), defs).unwrap_err();
        assert_eq!((err.field.as_str(), err.message.as_str()), ("id", "duplicate link id"));
    }

    #[test]
    fn fnv1a_gives_the_published_test_vectors() {
        // From the FNV reference (Fowler, Noll, Vo): "" and "a".
        assert_eq!(Fnv1a::default().0, 0xcbf2_9ce4_8422_2325);
        assert_eq!(Fnv1a::default().bytes(b"a").0, 0xaf63_dc4c_8601_ec8c);
        assert_eq!(Fnv1a::default().bytes(b"foobar").0, 0x8594_4171_f739_67e8);
    }

    #[test]
    fn the_fingerprint_follows_every_hydraulic_number_and_id_but_not_the_initial_settings() {
        let net = crate::booster_station();
        let print = net.fingerprint();
        assert!(print.starts_with("fnv1a64:") && print.len() == 24, "{print}");
        assert_eq!(print, crate::booster_station().fingerprint(), "stable");
        let rebuilt = |edit: &dyn Fn(&mut Vec<Node>, &mut Vec<LinkDef>)| {
            let mut nodes = net.nodes.clone();
            let mut defs = net.link_defs();
            edit(&mut nodes, &mut defs);
            Network::new(net.name.clone(), nodes, defs).expect("still a network").fingerprint()
        };
        assert_eq!(rebuilt(&|_, _| {}), print, "the same content, rebuilt");
        let pipe = net.links.iter().position(|l| matches!(l.kind, LinkKind::Pipe(_))).expect("a pipe");
        let pump = net.pumps().next().expect("a pump").0;
        let valve = net.valves().next().expect("a valve").0;
        let changed = [
            rebuilt(&|_, d| {
                if let LinkKind::Pipe(p) = &mut d[pipe].kind {
                    p.resistance *= 1.0 + 1e-12;
                }
            }),
            rebuilt(&|_, d| {
                if let LinkKind::Pump(p) = &mut d[pump].kind {
                    p.actuator.rate_limit *= 2.0;
                }
            }),
            rebuilt(&|_, d| {
                if let LinkKind::Valve(v) = &mut d[valve].kind {
                    v.kvs += 0.1;
                }
            }),
            rebuilt(&|n, _| n[1].elevation += 0.5),
            rebuilt(&|_, d| d[valve].id = format!("{}b", d[valve].id)),
        ];
        for (k, c) in changed.iter().enumerate() {
            assert_ne!(*c, print, "change {k} leaves the fingerprint");
        }
        let started_elsewhere = rebuilt(&|_, d| d[valve].initial_setting = 0.25);
        assert_eq!(started_elsewhere, print, "an initial setting is not the plant");
    }
}
