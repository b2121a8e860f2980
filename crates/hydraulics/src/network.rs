//! The network model: a directed graph of nodes and links, plain data apart from the solver.
//!
//! Built only through [`Network::new`], which checks every value and the topology, so a
//! `Network` in hand is always one the solver can work on.

use std::collections::HashMap;

use crate::components::{Actuator, Pipe, Pump, Valve, ValveCharacteristic};
use crate::error::ModelError;
use crate::units::BAR_PER_METRE;

/// What a node is.
#[derive(Debug, Clone, PartialEq)]
pub enum NodeKind {
    /// A junction: head unknown; `demand` (m³/h) leaves the network here.
    Junction { demand: f64 },
    /// A reservoir or break tank: fixed head, free surface at the node's elevation plus a gauge
    /// `pressure` (bar) above it (0 for an open tank).
    Reservoir { pressure: f64 },
    /// An outlet to the atmosphere at the node's elevation (gauge pressure 0).
    Outlet,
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
    pub fn fixed_head(&self) -> Option<f64> {
        match self.kind {
            NodeKind::Junction { .. } => None,
            NodeKind::Reservoir { pressure } => Some(pressure + self.elevation * BAR_PER_METRE),
            NodeKind::Outlet => Some(self.elevation * BAR_PER_METRE),
        }
    }

    /// Demand drawn at the node (m³/h); 0 for fixed-head nodes.
    pub fn demand(&self) -> f64 {
        match self.kind {
            NodeKind::Junction { demand } => demand,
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
    /// The name of the kind as the network file spells it.
    pub fn name(&self) -> &'static str {
        match self {
            LinkKind::Pipe(_) => "pipe",
            LinkKind::Pump(_) => "pump",
            LinkKind::Valve(_) => "valve",
            LinkKind::CheckValve(_) => "check_valve",
        }
    }

    /// The flow Q at which the link's head loss equals `head_loss` (bar): the inverse of
    /// [`LinkKind::law`]. For a pump the operating point on the falling branch of its curve
    /// (Q ≥ 0; 0 if the pump cannot reach that head); 0 for a closed valve.
    pub fn flow_for_head_loss(&self, setting: f64, head_loss: f64) -> f64 {
        match self {
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => {
                (head_loss.abs() / p.resistance).powf(1.0 / p.exponent).copysign(head_loss)
            }
            LinkKind::Valve(v) => match v.valve_resistance(setting) {
                Some(l) => (head_loss.abs() / l).sqrt().copysign(head_loss),
                None => 0.0,
            },
            LinkKind::Pump(p) => {
                // α1 Q² + α2 n Q + α3 n² = −h_L, larger root (α1 < 0).
                let [a1, a2, a3] = p.alpha;
                let b = a2 * setting;
                let c = a3 * setting * setting + head_loss;
                let disc = b * b - 4.0 * a1 * c;
                if disc < 0.0 { 0.0 } else { ((-b - disc.sqrt()) / (2.0 * a1)).max(0.0) }
            }
        }
    }

    /// What a controller sets on this kind of link, if anything.
    pub fn settable(&self) -> Option<Quantity> {
        match self {
            LinkKind::Pump(_) => Some(Quantity::Speed),
            LinkKind::Valve(_) => Some(Quantity::Opening),
            LinkKind::Pipe(_) | LinkKind::CheckValve(_) => None,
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
    /// The setting the network file gives: speed command of a pump, opening of a valve, 1
    /// otherwise.
    pub initial_setting: f64,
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
}

/// What can be set on a link: a pump's speed or a valve's opening.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Speed,
    Opening,
}

impl Quantity {
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Speed => "speed",
            Quantity::Opening => "opening",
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
    node_index: HashMap<String, usize>,
    link_index: HashMap<String, usize>,
}

impl Network {
    /// Build and validate a network: ids valid ([`check_id`]) and unique (over nodes and links),
    /// link ends known, every value physical, at least one reservoir, and every node connected
    /// to one.
    pub fn new(name: impl Into<String>, nodes: Vec<Node>, link_defs: Vec<LinkDef>) -> Result<Self, ModelError> {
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
            if node_index.contains_key(&def.id) || link_index.contains_key(&def.id) {
                return Err(ModelError::new(&def.id, "id", "duplicate id (ids are unique over nodes and links)"));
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
            let link = Link { id: def.id, from, to, kind: def.kind, initial_setting: def.initial_setting, one_way };
            if let Some(q) = link.kind.settable() {
                validate_setting(&link, q, link.initial_setting, q.name())?;
            }
            links.push(link);
        }
        let net = Network { name: name.into(), nodes, links, node_index, link_index };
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
            })
            .collect()
    }

    /// The settings the file gives, one per link (speed for pumps, opening for valves, 1 else).
    pub fn initial_settings(&self) -> Vec<f64> {
        self.links.iter().map(|l| l.initial_setting).collect()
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
            other => {
                return Err(ModelError::new(id, other, "unknown quantity; use speed (pumps) or opening (valves)"));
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
    /// in file order every node (id, elevation, kind, demand or pressure) and every link (id,
    /// the ids of its ends, kind and every coefficient, actuator lag and rate limit included).
    /// The links' initial settings are left out: they are the state a run starts from, not the
    /// plant. Strings are written as their UTF-8 length (u64) and bytes, numbers as the IEEE 754
    /// bits of the f64 (−0 as +0), both little-endian, each field behind a one-byte tag.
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
            match node.kind {
                NodeKind::Junction { demand } => h.tag(b'J').number(demand),
                NodeKind::Reservoir { pressure } => h.tag(b'R').number(pressure),
                NodeKind::Outlet => h.tag(b'O'),
            };
        }
        for link in &self.links {
            h.text(&link.id).text(&self.nodes[link.from].id).text(&self.nodes[link.to].id);
            match &link.kind {
                LinkKind::Pipe(p) => h.tag(b'p').numbers(&[p.resistance, p.exponent, p.inertance]),
                LinkKind::CheckValve(p) => h.tag(b'c').numbers(&[p.resistance, p.exponent, p.inertance]),
                LinkKind::Pump(p) => h
                    .tag(b'P')
                    .numbers(&p.alpha)
                    .numbers(&p.beta)
                    .numbers(&[p.speed_min, p.speed_max, p.power_min, p.power_max])
                    .numbers(&[p.actuator.time_constant, p.actuator.rate_limit]),
                LinkKind::Valve(v) => {
                    h.tag(b'V').number(v.kvs);
                    match v.characteristic {
                        ValveCharacteristic::Linear => h.tag(b'l'),
                        ValveCharacteristic::EqualPercentage { rangeability } => h.tag(b'e').number(rangeability),
                    };
                    h.numbers(&[v.actuator.time_constant, v.actuator.rate_limit])
                }
            };
        }
        format!("fnv1a64:{:016x}", h.0)
    }

    fn check_connected(&self) -> Result<(), ModelError> {
        let sources: Vec<usize> =
            (0..self.nodes.len()).filter(|&i| matches!(self.nodes[i].kind, NodeKind::Reservoir { .. })).collect();
        if sources.is_empty() {
            return Err(ModelError::new(
                &self.name,
                "nodes",
                "the network has no source: add a node of type \"reservoir\"",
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
            Some(i) => Err(ModelError::new(&self.nodes[i].id, "links", "not connected to any reservoir")),
            None => Ok(()),
        }
    }
}

fn validate_setting(link: &Link, quantity: Quantity, value: f64, field: &str) -> Result<(), ModelError> {
    let max = match (&link.kind, quantity) {
        (LinkKind::Pump(p), Quantity::Speed) => p.speed_max,
        _ => 1.0,
    };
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
    match node.kind {
        NodeKind::Junction { demand } => require(id, "demand", demand, true, "must be a finite number (m³/h)"),
        NodeKind::Reservoir { pressure } => require(id, "pressure", pressure, true, "must be a finite number (bar)"),
        NodeKind::Outlet => Ok(()),
    }
}

fn validate_pipe(id: &str, p: &Pipe) -> Result<(), ModelError> {
    require(id, "resistance", p.resistance, p.resistance > 0.0, "must be > 0 (bar/(m³/h)²)")?;
    require(id, "exponent", p.exponent, (1.0..=3.0).contains(&p.exponent), "must be in [1, 3]")?;
    require(id, "inertance", p.inertance, p.inertance >= 0.0, "must be ≥ 0")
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
            require(id, "alpha", a1, a1 < 0.0, "alpha[0] (Q² term) must be < 0: head must fall at high flow")?;
            require(id, "alpha", a2, true, "alpha[1] must be finite")?;
            require(id, "alpha", a3, a3 > 0.0, "alpha[2] (shut-off head at n = 1) must be > 0")?;
            for (k, b) in p.beta.iter().enumerate() {
                require(id, "beta", *b, true, &format!("beta[{k}] must be finite"))?;
            }
            require(id, "n_min", p.speed_min, p.speed_min >= 0.0, "must be ≥ 0")?;
            require(id, "n_max", p.speed_max, p.speed_max > 0.0, "must be > 0")?;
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
            LinkKind::Valve(v) => v
                .valve_resistance(setting)
                .map(|l| LinkLaw { head_loss: l * flow * flow.abs(), slope: 2.0 * l * flow.abs() }),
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
}

#[cfg(test)]
mod tests {
    use super::*;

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
