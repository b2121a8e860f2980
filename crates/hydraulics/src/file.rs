//! The TOML network file format (documented field by field in `docs/network-format.md`).
//!
//! Parsing (serde) and physical validation ([`Network::new`]) are kept apart: this module maps
//! file records onto the model and names the file in every error. Each `[[nodes]]` and
//! `[[links]]` table is read on its own, so that an error in one names the component (its id,
//! or its place `links[k]` without one), the field and the line of the table.

use std::ops::Range;
use std::path::Path;

use serde::Deserialize;
use toml::Spanned;
use toml::de::{DeTable, DeValue, ValueDeserializer};

use crate::components::{Actuator, Pipe, Pump, Valve, ValveCharacteristic};
use crate::curve::Curve;
use crate::demand::DemandModel;
use crate::error::{ModelError, NetworkFileError};
use crate::friction::{Conduit, Roughness, WATER_VISCOSITY};
use crate::network::{HydraulicOptions, LinkDef, LinkKind, Network, Node, NodeKind};
use crate::pump_curve::{Efficiency, PumpHead};
use crate::tank::Tank;
use crate::units::{BAR_PER_METRE, pipe_inertance};
use crate::valves::{ControlStatus, EpanetValve, EpanetValveKind, ValveFunction};

/// The top level of a network file, its `nodes` and `links` taken out (read by [`records`]).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    name: String,
    #[serde(default)]
    #[allow(dead_code)] // documentation for the reader of the file
    description: String,
    #[serde(default)]
    options: OptionsRecord,
}

/// The `[options]` table: network-wide hydraulic options.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct OptionsRecord {
    #[serde(default = "water_viscosity")]
    viscosity: f64,
    #[serde(default = "half")]
    emitter_exponent: f64,
    #[serde(default)]
    demand_model: DemandModelName,
    #[serde(default)]
    minimum_pressure: f64,
    required_pressure: Option<f64>,
    #[serde(default = "half")]
    pressure_exponent: f64,
}

impl Default for OptionsRecord {
    fn default() -> Self {
        OptionsRecord {
            viscosity: WATER_VISCOSITY,
            emitter_exponent: 0.5,
            demand_model: DemandModelName::Dda,
            minimum_pressure: 0.0,
            required_pressure: None,
            pressure_exponent: 0.5,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
enum DemandModelName {
    #[default]
    Dda,
    Pda,
}

impl OptionsRecord {
    fn into_options(self, network: &str) -> Result<HydraulicOptions, ModelError> {
        let demand_model = match (self.demand_model, self.required_pressure) {
            (DemandModelName::Dda, None) => DemandModel::DemandDriven,
            (DemandModelName::Dda, Some(_)) => {
                return Err(ModelError::new(network, "required_pressure", "only with demand_model = \"pda\""));
            }
            (DemandModelName::Pda, None) => {
                return Err(ModelError::new(network, "required_pressure", "demand_model = \"pda\" needs it (bar)"));
            }
            (DemandModelName::Pda, Some(required_pressure)) => DemandModel::PressureDriven {
                minimum_pressure: self.minimum_pressure,
                required_pressure,
                exponent: self.pressure_exponent,
            },
        };
        Ok(HydraulicOptions {
            viscosity: self.viscosity,
            emitter_exponent: self.emitter_exponent,
            demand_model,
            accuracy: None,
        })
    }
}

/// A curve written inline: `{ id = "1", points = [[x0, y0], [x1, y1]] }`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CurveRecord {
    id: String,
    points: Vec<[f64; 2]>,
}

impl CurveRecord {
    fn into_curve(self) -> Curve {
        Curve { id: self.id, points: self.points.into_iter().map(|[x, y]| (x, y)).collect() }
    }
}

/// A link's fixed status as the file spells it.
#[derive(Debug, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
enum StatusName {
    #[default]
    Active,
    Open,
    Closed,
}

impl StatusName {
    fn status(self) -> ControlStatus {
        match self {
            StatusName::Active => ControlStatus::Active,
            StatusName::Open => ControlStatus::Open,
            StatusName::Closed => ControlStatus::Closed,
        }
    }
}

/// A `[[nodes]]` table, its `type` the variant.
#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum NodeRecord {
    Junction {
        id: String,
        elevation: f64,
        #[serde(default)]
        demand: f64,
        #[serde(default)]
        emitter: f64,
    },
    Reservoir {
        id: String,
        elevation: f64,
        #[serde(default)]
        pressure: f64,
    },
    Outlet {
        id: String,
        elevation: f64,
    },
    Tank {
        id: String,
        elevation: f64,
        initial_level: f64,
        #[serde(default)]
        min_level: f64,
        max_level: f64,
        #[serde(default)]
        diameter: f64,
        #[serde(default)]
        min_volume: f64,
        volume_curve: Option<CurveRecord>,
        #[serde(default)]
        overflow: bool,
    },
}

/// A `[[links]]` table, its `type` the variant.
#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum LinkRecord {
    Pipe(PipeRecord),
    CheckValve(PipeRecord),
    Pump(Box<PumpRecord>),
    Valve {
        id: String,
        from: String,
        to: String,
        kvs: f64,
        #[serde(default)]
        characteristic: Characteristic,
        #[serde(default = "default_rangeability")]
        rangeability: f64,
        #[serde(default)]
        tau: f64,
        #[serde(default = "infinite")]
        rate_limit: f64,
        #[serde(default = "one")]
        opening: f64,
        #[serde(default)]
        status: StatusName,
    },
    Prv(EpanetValveRecord),
    Psv(EpanetValveRecord),
    Pbv(EpanetValveRecord),
    Fcv(EpanetValveRecord),
    Tcv(EpanetValveRecord),
    Gpv(EpanetValveRecord),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PumpRecord {
    id: String,
    from: String,
    to: String,
    alpha: Option<[f64; 3]>,
    alpha_m: Option<[f64; 3]>,
    beta: Option<[f64; 5]>,
    head_curve: Option<CurveRecord>,
    power: Option<f64>,
    efficiency: Option<f64>,
    efficiency_curve: Option<CurveRecord>,
    #[serde(default)]
    n_min: f64,
    n_max: Option<f64>,
    p_min: Option<f64>,
    p_max: Option<f64>,
    #[serde(default)]
    tau: f64,
    #[serde(default = "infinite")]
    rate_limit: f64,
    speed: Option<f64>,
    #[serde(default)]
    status: StatusName,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PipeRecord {
    id: String,
    from: String,
    to: String,
    resistance: Option<f64>,
    exponent: Option<f64>,
    #[serde(default)]
    length: f64,
    area: Option<f64>,
    /// The water column's inertance (bar·s/(m³/h)) instead of `length` and `area`.
    inertance: Option<f64>,
    /// An EPANET pipe: its diameter (m), formula and roughness, and minor loss.
    diameter: Option<f64>,
    formula: Option<FormulaName>,
    roughness: Option<f64>,
    #[serde(default)]
    minor_loss: f64,
    #[serde(default)]
    status: StatusName,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum FormulaName {
    HazenWilliams,
    DarcyWeisbach,
    ChezyManning,
}

/// The fields of an EPANET valve (`prv`, `psv`, `pbv`, `fcv`, `tcv`, `gpv`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EpanetValveRecord {
    id: String,
    from: String,
    to: String,
    diameter: f64,
    #[serde(default)]
    minor_loss: f64,
    #[serde(default)]
    setting: f64,
    #[serde(default)]
    status: StatusName,
    /// A GPV's head-loss curve (Q m³/h, h bar).
    head_loss_curve: Option<CurveRecord>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum Characteristic {
    #[default]
    Linear,
    EqualPercentage,
}

fn one() -> f64 {
    1.0
}
fn half() -> f64 {
    0.5
}
fn water_viscosity() -> f64 {
    WATER_VISCOSITY
}
fn infinite() -> f64 {
    f64::INFINITY
}
fn default_rangeability() -> f64 {
    50.0
}

impl PipeRecord {
    fn into_def(self, kind: fn(Pipe) -> LinkKind) -> Result<LinkDef, ModelError> {
        let pipe = self.pipe()?;
        Ok(LinkDef {
            id: self.id,
            from: self.from,
            to: self.to,
            kind: kind(pipe),
            initial_setting: 1.0,
            initial_status: self.status.status(),
        })
    }

    fn pipe(&self) -> Result<Pipe, ModelError> {
        let id = &self.id;
        if self.length.is_nan() || self.length < 0.0 || self.length.is_infinite() {
            return Err(ModelError::new(id, "length", format!("must be ≥ 0 (m), got {}", self.length)));
        }
        if let Some(diameter) = self.diameter {
            return self.conduit(diameter);
        }
        for (field, given) in [("formula", self.formula.is_some()), ("roughness", self.roughness.is_some())] {
            if given {
                return Err(ModelError::new(id, field, "belongs to a pipe with a diameter (an EPANET pipe)"));
            }
        }
        if self.minor_loss != 0.0 {
            return Err(ModelError::new(id, "minor_loss", "belongs to a pipe with a diameter (an EPANET pipe)"));
        }
        let Some(resistance) = self.resistance else {
            return Err(ModelError::new(
                id,
                "resistance",
                "missing field `resistance` (or give diameter, formula and roughness)",
            ));
        };
        let exponent = self.exponent.unwrap_or(2.0);
        if let Some(i) = self.inertance {
            if self.length > 0.0 || self.area.is_some() {
                return Err(ModelError::new(id, "inertance", "give either inertance or length and area, not both"));
            }
            if !(i.is_finite() && i >= 0.0) {
                return Err(ModelError::new(id, "inertance", format!("must be ≥ 0 (bar·s/(m³/h)), got {i}")));
            }
            return Ok(Pipe::lumped(resistance, exponent, i));
        }
        let inertance = match (self.length > 0.0, self.area) {
            (false, _) => 0.0,
            (true, Some(a)) if a > 0.0 && a.is_finite() => pipe_inertance(self.length, a),
            (true, Some(a)) => {
                return Err(ModelError::new(id, "area", format!("must be > 0 (m²), got {a}")));
            }
            (true, None) => {
                return Err(ModelError::new(id, "area", "a pipe with a length needs its cross-section area (m²)"));
            }
        };
        Ok(Pipe::lumped(resistance, exponent, inertance))
    }

    /// An EPANET pipe: length, diameter, formula and roughness; its law follows from them.
    fn conduit(&self, diameter: f64) -> Result<Pipe, ModelError> {
        let id = &self.id;
        for (field, given) in [
            ("resistance", self.resistance.is_some()),
            ("exponent", self.exponent.is_some()),
            ("area", self.area.is_some()),
            ("inertance", self.inertance.is_some()),
        ] {
            if given {
                return Err(ModelError::new(
                    id,
                    field,
                    "a pipe with a diameter takes its law from formula and roughness",
                ));
            }
        }
        let (Some(formula), Some(value)) = (self.formula, self.roughness) else {
            return Err(ModelError::new(id, "formula", "a pipe with a diameter needs formula and roughness"));
        };
        let roughness = match formula {
            FormulaName::HazenWilliams => Roughness::HazenWilliams(value),
            FormulaName::DarcyWeisbach => Roughness::DarcyWeisbach(value),
            FormulaName::ChezyManning => Roughness::ChezyManning(value),
        };
        // The law needs finite positive sizes before it is computed; Network::new checks the rest.
        for (field, x) in [("length", self.length), ("diameter", diameter)] {
            if !(x.is_finite() && x > 0.0) {
                return Err(ModelError::new(id, field, format!("must be > 0 (m), got {x}")));
            }
        }
        Ok(Pipe::conduit(Conduit { length: self.length, diameter, roughness, minor_loss: self.minor_loss }))
    }
}

impl EpanetValveRecord {
    fn into_def(self, kind: EpanetValveKind) -> Result<LinkDef, ModelError> {
        let id = self.id;
        let kind = match (kind, self.head_loss_curve) {
            (EpanetValveKind::GeneralPurpose(_), Some(c)) => EpanetValveKind::GeneralPurpose(c.into_curve()),
            (EpanetValveKind::GeneralPurpose(_), None) => {
                return Err(ModelError::new(&id, "head_loss_curve", "a gpv needs its head-loss curve"));
            }
            (_, Some(_)) => return Err(ModelError::new(&id, "head_loss_curve", "only a gpv has a head-loss curve")),
            (kind, None) => kind,
        };
        let valve = Valve::epanet(EpanetValve { kind, diameter: self.diameter, minor_loss: self.minor_loss });
        Ok(LinkDef {
            id,
            from: self.from,
            to: self.to,
            kind: LinkKind::Valve(valve),
            initial_setting: self.setting,
            initial_status: self.status.status(),
        })
    }
}

impl NodeRecord {
    fn into_node(self) -> Node {
        match self {
            NodeRecord::Junction { id, elevation, demand, emitter } => {
                Node { id, elevation, kind: NodeKind::Junction { demand, emitter } }
            }
            NodeRecord::Reservoir { id, elevation, pressure } => {
                Node { id, elevation, kind: NodeKind::Reservoir { pressure } }
            }
            NodeRecord::Outlet { id, elevation } => Node { id, elevation, kind: NodeKind::Outlet },
            NodeRecord::Tank {
                id,
                elevation,
                initial_level,
                min_level,
                max_level,
                diameter,
                min_volume,
                volume_curve,
                overflow,
            } => Node {
                id,
                elevation,
                kind: NodeKind::Tank(Tank {
                    initial_level,
                    min_level,
                    max_level,
                    diameter,
                    min_volume,
                    volume_curve: volume_curve.map(CurveRecord::into_curve),
                    overflow,
                }),
            },
        }
    }
}

impl LinkRecord {
    fn into_def(self) -> Result<LinkDef, ModelError> {
        Ok(match self {
            LinkRecord::Pipe(p) => p.into_def(LinkKind::Pipe)?,
            LinkRecord::CheckValve(p) => p.into_def(LinkKind::CheckValve)?,
            LinkRecord::Prv(v) => v.into_def(EpanetValveKind::PressureReducing)?,
            LinkRecord::Psv(v) => v.into_def(EpanetValveKind::PressureSustaining)?,
            LinkRecord::Pbv(v) => v.into_def(EpanetValveKind::PressureBreaker)?,
            LinkRecord::Fcv(v) => v.into_def(EpanetValveKind::FlowControl)?,
            LinkRecord::Tcv(v) => v.into_def(EpanetValveKind::Throttle)?,
            LinkRecord::Gpv(v) => {
                v.into_def(EpanetValveKind::GeneralPurpose(Curve { id: String::new(), points: vec![] }))?
            }
            LinkRecord::Pump(pump) => {
                let PumpRecord {
                    id,
                    from,
                    to,
                    alpha,
                    alpha_m,
                    beta,
                    head_curve,
                    power,
                    efficiency,
                    efficiency_curve,
                    n_min,
                    n_max,
                    p_min,
                    p_max,
                    tau,
                    rate_limit,
                    speed,
                    status,
                } = *pump;
                let epanet_head = match (head_curve, power) {
                    (Some(c), None) => Some(PumpHead::Curve(c.into_curve())),
                    (None, Some(w)) => Some(PumpHead::ConstantPower(w)),
                    (None, None) => None,
                    (Some(_), Some(_)) => {
                        return Err(ModelError::new(&id, "power", "give a head_curve or a power, not both"));
                    }
                };
                let pump = match epanet_head {
                    None => {
                        let alpha = match (alpha, alpha_m) {
                            (Some(a), None) => a,
                            (None, Some(a)) => a.map(|x| x * BAR_PER_METRE),
                            _ => {
                                return Err(ModelError::new(
                                    &id,
                                    "alpha",
                                    "give exactly one of alpha (head curve in bar) or alpha_m (in m of water), \
                                     or an EPANET head_curve or power",
                                ));
                            }
                        };
                        let Some(beta) = beta else {
                            return Err(ModelError::new(&id, "beta", "missing field `beta` (the power curve)"));
                        };
                        let Some(p_max) = p_max else {
                            return Err(ModelError::new(&id, "p_max", "missing field `p_max` (rated power, W)"));
                        };
                        if efficiency.is_some() || efficiency_curve.is_some() {
                            return Err(ModelError::new(
                                &id,
                                "efficiency",
                                "a pump with alpha takes its power from beta",
                            ));
                        }
                        Pump {
                            alpha,
                            beta,
                            head: PumpHead::Quadratic,
                            efficiency: Efficiency::Polynomial,
                            speed_min: n_min,
                            speed_max: n_max.unwrap_or(1.0),
                            power_min: p_min.unwrap_or(beta[4]),
                            power_max: p_max,
                            actuator: Actuator { time_constant: tau, rate_limit },
                        }
                    }
                    Some(head) => {
                        for (field, given) in
                            [("alpha", alpha.is_some() || alpha_m.is_some()), ("beta", beta.is_some())]
                        {
                            if given {
                                return Err(ModelError::new(
                                    &id,
                                    field,
                                    "belongs to the paper's pump, not to one with an EPANET head_curve or power",
                                ));
                            }
                        }
                        let efficiency = match (efficiency, efficiency_curve) {
                            (Some(e), None) => Efficiency::Constant(e),
                            (None, Some(c)) => Efficiency::Curve(c.into_curve()),
                            (None, None) => Efficiency::Constant(75.0),
                            (Some(_), Some(_)) => {
                                return Err(ModelError::new(
                                    &id,
                                    "efficiency",
                                    "give an efficiency or an efficiency_curve, not both",
                                ));
                            }
                        };
                        let rated = p_max.unwrap_or_else(|| head.rated_power(&efficiency));
                        let mut pump = Pump::epanet(head, efficiency, rated);
                        pump.speed_min = n_min;
                        pump.speed_max = n_max.unwrap_or(f64::INFINITY);
                        pump.power_min = p_min.unwrap_or(0.0);
                        pump.actuator = Actuator { time_constant: tau, rate_limit };
                        pump
                    }
                };
                let initial_setting = speed.unwrap_or(pump.speed_max.min(1.0));
                LinkDef { id, from, to, kind: LinkKind::Pump(pump), initial_setting, initial_status: status.status() }
            }
            LinkRecord::Valve { id, from, to, kvs, characteristic, rangeability, tau, rate_limit, opening, status } => {
                let characteristic = match characteristic {
                    Characteristic::Linear => ValveCharacteristic::Linear,
                    Characteristic::EqualPercentage => ValveCharacteristic::EqualPercentage { rangeability },
                };
                let valve = Valve {
                    kvs,
                    characteristic,
                    actuator: Actuator { time_constant: tau, rate_limit },
                    function: ValveFunction::Control,
                };
                LinkDef {
                    id,
                    from,
                    to,
                    kind: LinkKind::Valve(valve),
                    initial_setting: opening,
                    initial_status: status.status(),
                }
            }
        })
    }
}

/// Parse a network from TOML text; `origin` names the source in errors.
pub fn parse_network(text: &str, origin: &Path) -> Result<Network, NetworkFileError> {
    let syntax = |mut error: toml::de::Error| {
        error.set_input(Some(text));
        NetworkFileError::Parse { path: origin.to_path_buf(), message: error.to_string().trim_end().to_string() }
    };
    let mut root = DeTable::parse(text).map_err(syntax)?;
    let source = Source { text, origin };
    let node_tables = source.tables(root.get_mut(), "nodes")?;
    let link_tables = source.tables(root.get_mut(), "links")?;
    let header = Header::deserialize(toml::de::Deserializer::from(root)).map_err(syntax)?;
    let nodes = source.records::<NodeRecord>("nodes", node_tables)?.into_iter().map(NodeRecord::into_node).collect();
    let invalid = |error| NetworkFileError::Invalid { path: origin.to_path_buf(), error };
    let links = source
        .records::<LinkRecord>("links", link_tables)?
        .into_iter()
        .map(LinkRecord::into_def)
        .collect::<Result<Vec<_>, _>>()
        .map_err(invalid)?;
    let options = header.options.into_options(&header.name).map_err(invalid)?;
    Network::with_options(header.name, nodes, links, options).map_err(invalid)
}

/// The network as network-file text, which [`parse_network`] reads back to the same network,
/// every number exact: each node and link with all its fields, pump head curves as `alpha`
/// (bar), pipe water columns as `inertance` (the file's `length` and `area` are not kept in a
/// [`Network`]); an EPANET pipe by its length, diameter, formula and roughness.
pub fn write_network(net: &Network, description: &str) -> String {
    let mut text = format!("name = {}\n", toml_string(&net.name));
    if !description.is_empty() {
        text += &format!("description = {}\n", toml_string(description));
    }
    text += &options(&net.options);
    for node in &net.nodes {
        let kind = match node.kind {
            NodeKind::Junction { .. } => "junction",
            NodeKind::Reservoir { .. } => "reservoir",
            NodeKind::Outlet => "outlet",
            NodeKind::Tank(_) => "tank",
        };
        text += &format!("\n[[nodes]]\nid = {}\ntype = \"{kind}\"\n", toml_string(&node.id));
        text += &field("elevation", node.elevation);
        match &node.kind {
            NodeKind::Junction { demand, emitter } => {
                if *demand != 0.0 {
                    text += &field("demand", *demand);
                }
                if *emitter != 0.0 {
                    text += &field("emitter", *emitter);
                }
            }
            NodeKind::Reservoir { pressure } => text += &field("pressure", *pressure),
            NodeKind::Outlet => {}
            NodeKind::Tank(t) => {
                text += &field("initial_level", t.initial_level);
                text += &field("min_level", t.min_level);
                text += &field("max_level", t.max_level);
                text += &field("diameter", t.diameter);
                text += &field("min_volume", t.min_volume);
                if let Some(c) = &t.volume_curve {
                    text += &curve("volume_curve", c);
                }
                if t.overflow {
                    text += "overflow = true\n";
                }
            }
        }
    }
    for link in &net.links {
        text += &format!(
            "\n[[links]]\nid = {}\ntype = \"{}\"\nfrom = {}\nto = {}\n",
            toml_string(&link.id),
            link.kind.name(),
            toml_string(&net.nodes[link.from].id),
            toml_string(&net.nodes[link.to].id)
        );
        match &link.kind {
            LinkKind::Pipe(p) | LinkKind::CheckValve(p) => match &p.conduit {
                None => {
                    text += &field("resistance", p.resistance);
                    text += &field("exponent", p.exponent);
                    if p.inertance != 0.0 {
                        text += &field("inertance", p.inertance);
                    }
                }
                Some(c) => {
                    let formula = match c.roughness {
                        Roughness::HazenWilliams(_) => "hazen-williams",
                        Roughness::DarcyWeisbach(_) => "darcy-weisbach",
                        Roughness::ChezyManning(_) => "chezy-manning",
                    };
                    text += &field("length", c.length);
                    text += &field("diameter", c.diameter);
                    text += &format!("formula = \"{formula}\"\n");
                    text += &field("roughness", c.roughness.value());
                    if c.minor_loss != 0.0 {
                        text += &field("minor_loss", c.minor_loss);
                    }
                }
            },
            LinkKind::Pump(p) => {
                match &p.head {
                    PumpHead::Quadratic => {
                        text += &format!("alpha = {}\n", toml_floats(&p.alpha));
                        text += &format!("beta = {}\n", toml_floats(&p.beta));
                    }
                    PumpHead::Curve(c) => text += &curve("head_curve", c),
                    PumpHead::ConstantPower(w) => text += &field("power", *w),
                }
                match &p.efficiency {
                    Efficiency::Polynomial => {}
                    Efficiency::Constant(e) => text += &field("efficiency", *e),
                    Efficiency::Curve(c) => text += &curve("efficiency_curve", c),
                }
                text += &field("n_min", p.speed_min);
                text += &field("n_max", p.speed_max);
                text += &field("p_min", p.power_min);
                text += &field("p_max", p.power_max);
                text += &actuator(&p.actuator);
                text += &field("speed", link.initial_setting);
            }
            LinkKind::Valve(v) => match &v.function {
                ValveFunction::Control => {
                    text += &field("kvs", v.kvs);
                    match v.characteristic {
                        ValveCharacteristic::Linear => text += "characteristic = \"linear\"\n",
                        ValveCharacteristic::EqualPercentage { rangeability } => {
                            text += "characteristic = \"equal-percentage\"\n";
                            text += &field("rangeability", rangeability);
                        }
                    }
                    text += &actuator(&v.actuator);
                    text += &field("opening", link.initial_setting);
                }
                ValveFunction::Epanet(e) => {
                    text += &field("diameter", e.diameter);
                    text += &field("minor_loss", e.minor_loss);
                    text += &field("setting", link.initial_setting);
                    if let EpanetValveKind::GeneralPurpose(c) = &e.kind {
                        text += &curve("head_loss_curve", c);
                    }
                }
            },
        }
        if link.initial_status != ControlStatus::Active {
            text += &format!("status = \"{}\"\n", link.initial_status.name());
        }
    }
    text
}

/// The `[options]` table, empty for the default options.
fn options(o: &HydraulicOptions) -> String {
    if *o == HydraulicOptions::default() {
        return String::new();
    }
    let mut text = "\n[options]\n".to_string() + &field("viscosity", o.viscosity);
    text += &field("emitter_exponent", o.emitter_exponent);
    if let DemandModel::PressureDriven { minimum_pressure, required_pressure, exponent } = o.demand_model {
        text += "demand_model = \"pda\"\n";
        text += &field("minimum_pressure", minimum_pressure);
        text += &field("required_pressure", required_pressure);
        text += &field("pressure_exponent", exponent);
    }
    text
}

/// `name = { id = "…", points = [[x, y], …] }` and a line break.
fn curve(name: &str, c: &Curve) -> String {
    let points: Vec<String> = c.points.iter().map(|&(x, y)| toml_floats(&[x, y])).collect();
    format!("{name} = {{ id = {}, points = [{}] }}\n", toml_string(&c.id), points.join(", "))
}

/// `name = VALUE` and a line break, the number as TOML writes it (shortest text that reads
/// back to the same f64; `inf` for an infinite one).
fn field(name: &str, value: f64) -> String {
    format!("{name} = {}\n", toml::Value::Float(value))
}

fn toml_floats(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|&x| toml::Value::Float(x).to_string()).collect();
    format!("[{}]", items.join(", "))
}

/// A TOML basic string, quoted and escaped.
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

fn actuator(a: &Actuator) -> String {
    field("tau", a.time_constant) + &field("rate_limit", a.rate_limit)
}

/// The text of a network file and where it comes from, for errors that point into it.
struct Source<'a> {
    text: &'a str,
    origin: &'a Path,
}

impl<'a> Source<'a> {
    /// The line (from 1) at byte `offset`.
    fn line(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())].matches('\n').count() + 1
    }

    /// Take the array of tables `section` (`nodes`, `links`) out of the top-level table; empty
    /// if absent.
    fn tables(&self, root: &mut DeTable<'a>, section: &str) -> Result<Vec<Spanned<DeValue<'a>>>, NetworkFileError> {
        let Some(value) = root.remove(section) else { return Ok(Vec::new()) };
        let span = value.span();
        match value.into_inner() {
            DeValue::Array(items) => Ok(items.into_iter().collect()),
            _ => Err(NetworkFileError::Parse {
                path: self.origin.to_path_buf(),
                message: format!(
                    "line {}: '{section}' must be an array of tables ([[{section}]])",
                    self.line(span.start)
                ),
            }),
        }
    }

    /// Read every table of `section` as a record `R`, whose variant is the table's `type`.
    fn records<R: Deserialize<'a>>(
        &self,
        section: &str,
        tables: Vec<Spanned<DeValue<'a>>>,
    ) -> Result<Vec<R>, NetworkFileError> {
        tables.into_iter().enumerate().map(|(k, table)| self.record(section, k, table)).collect()
    }

    /// Read table `k` of `section`: its `type` picks the variant of `R`, its other keys the
    /// variant's fields. An error names the component, the field and the table's line.
    fn record<R: Deserialize<'a>>(
        &self,
        section: &str,
        k: usize,
        table: Spanned<DeValue<'a>>,
    ) -> Result<R, NetworkFileError> {
        let span = table.span();
        let fail = |component: String, field: &str, message: String| NetworkFileError::Component {
            path: self.origin.to_path_buf(),
            line: self.line(span.start),
            component,
            field: field.to_string(),
            message,
        };
        let DeValue::Table(mut fields) = table.into_inner() else {
            return Err(fail(format!("{section}[{k}]"), "-", "must be a table".into()));
        };
        let component = match fields.get("id").map(|id| id.get_ref()) {
            Some(DeValue::String(id)) => id.to_string(),
            _ => format!("{section}[{k}]"),
        };
        let Some(kind) = fields.remove("type") else {
            return Err(fail(component, "type", "missing field `type`".into()));
        };
        let kind_span = kind.span();
        let DeValue::String(kind_name) = kind.into_inner() else {
            return Err(fail(component, "type", "must be a string".into()));
        };
        // Where each field's key and value stand, to name the field an error points at.
        let mut places: Vec<(String, Range<usize>)> = vec![("type".into(), kind_span.clone())];
        for (key, value) in fields.iter() {
            places.push((key.get_ref().to_string(), key.span()));
            places.push((key.get_ref().to_string(), value.span()));
        }
        let mut variant = DeTable::new();
        variant.insert(Spanned::new(kind_span, kind_name), Spanned::new(span.clone(), DeValue::Table(fields)));
        R::deserialize(ValueDeserializer::from(Spanned::new(span.clone(), DeValue::Table(variant)))).map_err(|e| {
            let message = e.message().trim_end().to_string();
            let at = e.span().and_then(|s| places.iter().find(|(_, p)| p.start <= s.start && s.end <= p.end));
            let field = match at {
                Some((key, _)) => key.clone(),
                // "missing field `kvs`": the field is named in the message.
                None => message.split('`').nth(1).unwrap_or("-").to_string(),
            };
            fail(component.clone(), &field, message)
        })
    }
}

/// The text of the reference booster station (DESIGN.md §3), `data/networks/booster_station.toml`
/// built into the crate.
pub const BOOSTER_STATION_TOML: &str = include_str!("../../../data/networks/booster_station.toml");

/// The built-in reference booster station (two pumps, five valves); the same network as the
/// shipped file.
pub fn booster_station() -> Network {
    // Built-in data, checked by the tests: not something a user can break.
    parse_network(BOOSTER_STATION_TOML, Path::new("booster_station.toml (built in)"))
        .expect("the built-in network is valid")
}

/// Read and validate a network file: fluidmas's TOML, or EPANET's `.inp` (by the extension,
/// any case), whose network at the start of its period this is — its extended-period schedule is
/// [`crate::inp::read_inp`]'s. The `.inp` reader's warnings (sections read but not applied) go
/// to standard error, each naming the file and the section.
pub fn load_network(path: impl AsRef<Path>) -> Result<Network, NetworkFileError> {
    let path = path.as_ref();
    if crate::inp::is_inp(path) {
        let model = crate::inp::read_inp(path).map_err(|e| NetworkFileError::Inp(Box::new(e)))?;
        for warning in &model.warnings {
            eprintln!("warning: {}: {warning}", path.display());
        }
        return Ok(model.network);
    }
    let text =
        std::fs::read_to_string(path).map_err(|error| NetworkFileError::Io { path: path.to_path_buf(), error })?;
    parse_network(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml");

    fn shipped() -> String {
        std::fs::read_to_string(SHIPPED).unwrap()
    }

    /// Parse a variant of the shipped file and return the error message.
    fn error_of(text: &str) -> String {
        match parse_network(text, Path::new("bad.toml")) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    fn assert_names(msg: &str, parts: &[&str]) {
        for p in parts {
            assert!(msg.contains(p), "message '{msg}' does not name '{p}'");
        }
    }

    #[test]
    fn the_shipped_booster_station_loads() {
        let net = load_network(SHIPPED).unwrap();
        assert_eq!(net, booster_station(), "the built-in network is the shipped file");
        assert_eq!(net.pumps().count(), 2);
        assert_eq!(net.valves().count(), 5);
        let p = net.pumps().next().unwrap().1;
        assert!((p.alpha[2] - 8.1602 * BAR_PER_METRE).abs() < 1e-12);
        assert_eq!(p.power_min, 6.0431);
    }

    #[test]
    fn rejects_an_unknown_node_reference() {
        let msg = error_of(&shipped().replacen("to = \"tap3\"", "to = \"tap33\"", 1));
        assert_names(&msg, &["bad.toml", "valve3", "to", "tap33"]);
    }

    #[test]
    fn rejects_duplicate_ids() {
        let msg = error_of(&shipped().replacen("id = \"valve2\"", "id = \"valve1\"", 1));
        assert_names(&msg, &["bad.toml", "valve1", "duplicate"]);
        let msg = error_of(&shipped().replacen("id = \"j2\"", "id = \"j1\"", 1));
        assert_names(&msg, &["j1", "duplicate"]);
    }

    #[test]
    fn rejects_non_physical_values() {
        let cases = [
            ("length = 0.5 ", "length = -0.5 ", "riser2", "length"),
            ("kvs = 3.0", "kvs = 0.0", "valve1", "kvs"),
            ("kvs = 3.0", "kvs = -1.0", "valve1", "kvs"),
            ("n_min = 0.4", "n_min = 1.4", "pump1", "n_min"),
            ("resistance = 0.005", "resistance = -0.005", "riser1", "resistance"),
            ("area = 4.91e-4", "area = 0.0", "riser1", "area"),
            ("opening = 1.0", "opening = 1.5", "valve1", "opening"),
            ("speed = 1.0", "speed = nan", "pump1", "speed"),
            ("tau = 0.5", "tau = -0.5", "pump1", "tau"),
        ];
        for (from, to, component, field) in cases {
            let text = shipped().replacen(from, to, 1);
            assert_ne!(text, shipped(), "pattern {from} not in the file");
            assert_names(&error_of(&text), &["bad.toml", component, field]);
        }
    }

    #[test]
    fn rejects_a_network_without_a_source() {
        let msg = error_of(&shipped().replacen("type = \"reservoir\"", "type = \"junction\"", 1));
        assert_names(&msg, &["bad.toml", "no source", "reservoir"]);
    }

    #[test]
    fn rejects_parts_not_connected_to_a_source() {
        let island = "\n[[nodes]]\nid = \"island\"\ntype = \"junction\"\nelevation = 1.0\n\n[[nodes]]\nid = \"island_out\"\ntype = \"outlet\"\nelevation = 0.0\n\n[[links]]\nid = \"island_pipe\"\ntype = \"pipe\"\nfrom = \"island\"\nto = \"island_out\"\nresistance = 0.1\n";
        let msg = error_of(&(shipped() + island));
        assert_names(&msg, &["bad.toml", "island", "not connected"]);
    }

    #[test]
    fn rejects_typos_and_syntax_errors_with_the_place() {
        let msg = error_of(&shipped().replacen("kvs = 3.0", "kvz = 3.0", 1));
        assert_names(&msg, &["bad.toml", "kvz"]);
        let msg = error_of(&shipped().replacen("type = \"pipe\"", "type = \"pipe_line\"", 1));
        assert_names(&msg, &["bad.toml", "pipe_line"]);
        let msg = error_of("name = \"x\"\n[[nodes]\n");
        assert_names(&msg, &["bad.toml", "line"]);
    }

    #[test]
    fn rejects_a_link_out_of_an_outlet_and_a_pump_with_two_curves() {
        let msg = error_of(&shipped().replacen("from = \"tap1\"\nto = \"out1\"", "from = \"out1\"\nto = \"tap1\"", 1));
        assert_names(&msg, &["consumer1", "from", "outlet"]);
        let msg = error_of(&shipped().replacen("alpha_m = ", "alpha = [-0.006, 0.03, 0.8]\nalpha_m = ", 1));
        assert_names(&msg, &["pump1", "alpha"]);
    }

    /// The text with the `[[links]]` table of `id` edited by `edit`, and that table's line.
    fn with_link_edited(id: &str, edit: impl Fn(&str) -> String) -> (String, usize) {
        let text = shipped();
        let start = text.find(&format!("[[links]]\nid = \"{id}\"")).expect("the link is in the file");
        let end = text[start + 1..].find("[[").map_or(text.len(), |e| start + 1 + e);
        let line = text[..start].matches('\n').count() + 1;
        (format!("{}{}{}", &text[..start], edit(&text[start..end]), &text[end..]), line)
    }

    fn component_error(text: &str) -> (usize, String, String, String) {
        match parse_network(text, Path::new("bad.toml")) {
            Err(NetworkFileError::Component { line, component, field, message, .. }) => {
                (line, component, field, message)
            }
            other => panic!("expected an error in a component table, got {other:?}"),
        }
    }

    #[test]
    fn a_missing_or_mistyped_field_names_the_component_the_field_and_its_line() {
        let (text, line) = with_link_edited("valve4", |t| t.replacen("kvs = 3.0", "", 1));
        assert!(line > 200, "valve4 sits deep in the file (line {line})");
        let (at, component, field, message) = component_error(&text);
        assert_eq!((at, component.as_str(), field.as_str()), (line, "valve4", "kvs"), "{message}");
        let shown = parse_network(&text, Path::new("bad.toml")).unwrap_err().to_string();
        assert_names(&shown, &["bad.toml", &format!("line {line}"), "valve4", "kvs", "missing"]);

        let (text, line) = with_link_edited("valve5", |t| t.replacen("tau = 0.2", "tau = \"fast\"", 1));
        let (at, component, field, message) = component_error(&text);
        assert_eq!((at, component.as_str(), field.as_str()), (line, "valve5", "tau"), "{message}");
        assert!(message.contains("fast"), "{message}");

        let (text, line) = with_link_edited("consumer4", |t| t.replacen("resistance", "resistanse", 1));
        let (at, component, field, _) = component_error(&text);
        assert_eq!((at, component.as_str(), field.as_str()), (line, "consumer4", "resistanse"));

        let (text, line) = with_link_edited("riser5", |t| t.replacen("type = \"pipe\"", "type = \"pipe_line\"", 1));
        let (at, component, field, message) = component_error(&text);
        assert_eq!((at, component.as_str(), field.as_str()), (line, "riser5", "type"), "{message}");
        assert!(message.contains("pipe_line"), "{message}");
    }

    #[test]
    fn a_table_without_an_id_is_named_by_its_place() {
        let (text, line) = with_link_edited("valve2", |t| t.replacen("id = \"valve2\"\n", "", 1));
        let (at, component, field, _) = component_error(&text);
        assert_eq!((at, component.as_str(), field.as_str()), (line, "links[9]", "id"));
    }

    #[test]
    fn reserved_empty_and_unprintable_ids_are_refused() {
        for (bad, shown) in [
            ("central", "central"),
            ("", "links[7]"),
            (" valve1", " valve1"),
            ("valve1 ", "valve1 "),
            ("val\\tve1", "val\tve1"),
            ("valve=1", "valve=1"),
            ("a/b", "a/b"),
        ] {
            let text = shipped().replacen("id = \"valve1\"", &format!("id = \"{bad}\""), 1);
            match parse_network(&text, Path::new("bad.toml")) {
                Err(NetworkFileError::Invalid { error, .. }) => {
                    assert_eq!((error.component.as_str(), error.field.as_str()), (shown, "id"), "{error}")
                }
                other => panic!("id {bad:?} accepted: {other:?}"),
            }
        }
        let node = shipped().replace("\"tap1\"", "\"central\"");
        assert_names(&error_of(&node), &["bad.toml", "central", "reserved"]);
    }

    #[test]
    fn ids_with_commas_quotes_and_dots_are_accepted() {
        let id = r#"valve "1", north.side"#;
        let text = shipped().replacen("id = \"valve1\"", &format!("id = {id:?}"), 1);
        let net = parse_network(&text, Path::new("ok.toml")).expect("a legal id");
        let k = net.link(id).expect("the link under its id");
        let mut settings = net.initial_settings();
        net.apply_setting(&mut settings, &format!("{id}.opening=0.25")).unwrap();
        assert_eq!(settings[k], 0.25);
    }

    #[test]
    fn written_networks_read_back_the_same_to_every_number() {
        use crate::generate::{BuildingSpec, building, district};
        let mut odd = booster_station();
        let k = odd.link("valve2").unwrap();
        if let LinkKind::Valve(v) = &mut odd.links[k].kind {
            v.characteristic = ValveCharacteristic::EqualPercentage { rangeability: 37.5 };
            v.actuator.rate_limit = f64::INFINITY;
        }
        odd.links[k].initial_setting = 0.123456789012345;
        let nets = [
            booster_station(),
            odd,
            building(&BuildingSpec::new(3, 4, 1)).unwrap(),
            building(&BuildingSpec::new(2, 3, 2)).unwrap(),
            district(3, &BuildingSpec::new(2, 2, 1)).unwrap(),
        ];
        for net in nets {
            let text = write_network(&net, "round trip");
            let back = parse_network(&text, Path::new("written.toml")).unwrap();
            assert_eq!(back, net, "{}", net.name);
            assert_eq!(write_network(&back, "round trip"), text, "{}: written twice, the same text", net.name);
        }
    }

    #[test]
    fn ids_that_need_quoting_are_written_so_they_read_back() {
        let id = r#"valve "1", north.side"#;
        let text = shipped().replacen("id = \"valve1\"", &format!("id = {id:?}"), 1);
        let net = parse_network(&text, Path::new("ok.toml")).unwrap();
        assert_eq!(parse_network(&write_network(&net, ""), Path::new("w.toml")).unwrap(), net);
    }

    #[test]
    fn inertance_is_given_alone_and_non_negative() {
        let (text, _) = with_link_edited("riser1", |t| t.replacen("length = 0.4 ", "inertance = 0.002 ", 1));
        assert_names(&error_of(&text), &["bad.toml", "riser1", "inertance", "not both"]);
        let (text, _) = with_link_edited("consumer1", |t| t.replacen("resistance", "inertance = -1.0\nresistance", 1));
        assert_names(&error_of(&text), &["bad.toml", "consumer1", "inertance", "≥ 0"]);
        let (text, _) = with_link_edited("consumer1", |t| t.replacen("resistance", "inertance = 0.003\nresistance", 1));
        let net = parse_network(&text, Path::new("ok.toml")).unwrap();
        assert_eq!(net.links[net.link("consumer1").unwrap()].kind.inertance(), 0.003);
    }

    const ELEMENTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/epanet_elements.toml");

    #[test]
    fn a_network_with_every_epanet_element_loads_and_writes_back_exactly() {
        let net = load_network(ELEMENTS).unwrap();
        assert_eq!(net.tanks().count(), 1);
        let kinds: Vec<&str> = net.links.iter().map(|l| l.kind.name()).collect();
        assert_eq!(kinds, ["pump", "pump", "pipe", "pipe", "pipe", "check_valve", "pipe", "prv", "gpv"]);
        assert!(matches!(net.options.demand_model, DemandModel::PressureDriven { required_pressure: 2.5, .. }));
        assert_eq!(net.nodes[net.node("j2").unwrap()].emitter(), 2.0);
        let closed = net.link("p5").unwrap();
        assert_eq!(net.initial_statuses()[closed], ControlStatus::Closed);
        let LinkKind::Pipe(p1) = &net.links[net.link("p1").unwrap()].kind else { panic!("p1 is a pipe") };
        assert_eq!(p1.exponent, 1.852);
        assert!(p1.inertance > 0.0 && p1.conduit.is_some_and(|c| c.minor_loss == 1.5));
        let text = write_network(&net, "");
        let back = parse_network(&text, Path::new("written.toml")).unwrap();
        assert_eq!(back, net);
        assert_eq!(back.fingerprint(), net.fingerprint());
        assert_eq!(write_network(&back, ""), text);
    }

    #[test]
    fn the_paper_plants_keep_their_fingerprints() {
        // The shipped surrogate was trained on this plant and names it by this fingerprint.
        assert_eq!(booster_station().fingerprint(), "fnv1a64:9756d06b35b312a2");
    }

    #[test]
    fn epanet_fields_are_checked_with_the_component_and_field() {
        let text = std::fs::read_to_string(ELEMENTS).unwrap();
        let cases = [
            ("roughness = 110.0", "roughness = 110.0\nresistance = 0.1", "p1", "resistance"),
            ("diameter = 0.2\n", "diameter = -0.2\n", "p1", "diameter"),
            ("roughness = 0.26", "roughness = -0.26", "p2", "roughness"),
            ("power = 2000.0", "power = 2000.0\nalpha = [-1.0, 0.0, 1.0]", "pump2", "alpha"),
            ("power = 2000.0", "power = -5.0", "pump2", "power"),
            ("efficiency = 75.0", "efficiency = 175.0", "pump1", "efficiency"),
            ("[120.0, 2.5]", "[120.0, 5.5]", "pump1", "head_curve"),
            ("head_loss_curve = { id = \"g1\", points = [[0.0, 0.0], [50.0, 0.5]] }\n", "", "gpv1", "head_loss_curve"),
            ("initial_level = 3.0", "initial_level = 9.0", "tank", "initial_level"),
            ("emitter = 2.0", "emitter = -2.0", "j2", "emitter"),
            ("required_pressure = 2.5", "required_pressure = 0.2", "epanet-elements", "required_pressure"),
            ("setting = 2.0", "setting = -2.0", "prv1", "setting"),
            ("status = \"open\"", "status = \"shut\"", "gpv1", "status"),
        ];
        for (from, to, component, field) in cases {
            let bad = text.replacen(from, to, 1);
            assert_ne!(bad, text, "pattern {from} not in the file");
            assert_names(&error_of(&bad), &["bad.toml", component, field]);
        }
    }

    #[test]
    fn a_missing_file_names_the_path() {
        let err = load_network("/nonexistent/net.toml").unwrap_err();
        assert_names(&err.to_string(), &["/nonexistent/net.toml"]);
    }
}
