//! [`InpModel`] → [`InpFile`] in the flow unit of the model's layout: the inverse of
//! `to_model`, and a documented mapping for the model's own components that EPANET lacks
//! (`docs/inp-format.md`, "fluidmas networks as .inp"):
//!
//! - an outlet is a reservoir of head z; a reservoir with a gauge pressure p one of head z + p/ρg;
//! - a lumped quadratic resistance Δp = l Q|Q| (the paper's pipes) and the paper's control valve
//!   at its opening (l = 1/Kv(v)²) are TCVs of bore [`LUMPED_BORE`], fixed OPEN, whose
//!   open-valve minor loss K gives the same l (exact in a steady state, in EPANET too, whatever
//!   its TCV logic; the water column's inertance is not carried);
//! - the paper's pump curve at n = 1 is a head table of [`PUMP_TABLE_POINTS`] points from its
//!   peak to zero head (EPANET reads it piecewise linearly and scales it by the affinity laws,
//!   which the paper's curve obeys exactly), its power polynomial an efficiency table on the
//!   same flows.

use std::collections::HashMap;

use super::error::InpError;
use super::model::{InpModel, Scale};
use super::records::{self as inp, ACCURACY_RANGE, InpFile, LinkAction, PipeStatus, PumpCurve, ValveKind};
use crate::components::{Pipe, Pump};
use crate::curve::Curve;
use crate::demand::DemandModel;
use crate::friction::{Roughness, WATER_VISCOSITY, minor_loss_coefficient};
use crate::network::{LinkKind, NodeKind};
use crate::period::{self, DEFAULT_PATTERN_ID};
use crate::pump_curve::{Efficiency, PumpHead};
use crate::units::BAR_PER_METRE;
use crate::valves::{ControlStatus, EpanetValveKind, ValveFunction};

/// Bore (m) of the TCV that stands for a lumped resistance or the paper's control valve.
pub const LUMPED_BORE: f64 = 0.1;
/// Points of the head table that stands for the paper's pump curve.
pub const PUMP_TABLE_POINTS: usize = 1001;

pub(crate) fn from_model(model: &InpModel) -> Result<InpFile, InpError> {
    let net = &model.network;
    let origin = std::path::Path::new(&net.name);
    let unsupported = |id: &str, field: &str, message: &str| InpError::component(origin, id, field, message);
    let mut options = model.layout.options.clone();
    options.headloss = headloss_formula(model).map_err(|id| {
        unsupported(
            &id,
            "formula",
            "pipes of different head-loss formulas cannot share one .inp file ([OPTIONS] HEADLOSS)",
        )
    })?;
    let s = Scale::of(&options);
    let gamma = net.options.emitter_exponent;
    let mut file = InpFile { title: model.layout.title.clone(), ..InpFile::default() };
    let mut curves = Curves::default();

    // Nodes.
    let mut categories_of: HashMap<&str, Vec<&period::DemandCategory>> = HashMap::new();
    for c in &model.schedule.demands {
        categories_of.entry(c.junction.as_str()).or_default().push(c);
    }
    let head_pattern: HashMap<&str, &str> =
        model.schedule.head_patterns.iter().map(|h| (h.reservoir.as_str(), h.pattern.as_str())).collect();
    let speed_pattern: HashMap<&str, &str> =
        model.schedule.speed_patterns.iter().map(|p| (p.pump.as_str(), p.pattern.as_str())).collect();
    for node in &net.nodes {
        check_id(&node.id).map_err(|m| unsupported(&node.id, "id", &m))?;
        let z = node.elevation / s.length;
        match &node.kind {
            NodeKind::Junction { demand, emitter } => {
                let categories = categories_of.remove(node.id.as_str()).unwrap_or_default();
                let (base, pattern) = match categories.first() {
                    Some(c) => (c.base / s.flow, c.pattern.clone()),
                    None => (demand / s.flow, None),
                };
                file.junctions.push(inp::Junction { id: node.id.clone(), elevation: z, base_demand: base, pattern });
                if categories.len() > 1 {
                    file.demands.extend(categories.iter().map(|c| inp::Demand {
                        junction: node.id.clone(),
                        base_demand: c.base / s.flow,
                        pattern: c.pattern.clone(),
                        category: None,
                    }));
                }
                if *emitter > 0.0 {
                    let coefficient = emitter * s.emitter_pressure.powf(gamma) / s.flow;
                    file.emitters.push(inp::Emitter { junction: node.id.clone(), coefficient });
                }
            }
            NodeKind::Reservoir { .. } | NodeKind::Outlet => {
                let pressure = if let NodeKind::Reservoir { pressure } = node.kind { pressure } else { 0.0 };
                let head = (node.elevation + pressure / BAR_PER_METRE) / s.length;
                let pattern = head_pattern.get(node.id.as_str()).map(|p| p.to_string());
                file.reservoirs.push(inp::Reservoir { id: node.id.clone(), head, pattern });
            }
            NodeKind::Tank(t) => {
                let volume_curve =
                    t.volume_curve.as_ref().map(|c| curves.add(c, s.length, s.volume(), Some(inp::CurveKind::Volume)));
                file.tanks.push(inp::Tank {
                    id: node.id.clone(),
                    elevation: z,
                    initial_level: t.initial_level / s.length,
                    minimum_level: t.min_level / s.length,
                    maximum_level: t.max_level / s.length,
                    diameter: t.diameter / s.length,
                    minimum_volume: t.min_volume / s.volume(),
                    volume_curve,
                    overflow: t.overflow,
                });
            }
        }
    }

    // Links.
    let lumped_tcv_k = |resistance: f64| resistance / minor_loss_coefficient(1.0, LUMPED_BORE);
    for link in &net.links {
        let id = link.id.clone();
        check_id(&id).map_err(|m| unsupported(&id, "id", &m))?;
        let (node1, node2) = (net.nodes[link.from].id.clone(), net.nodes[link.to].id.clone());
        let closed = link.initial_status == ControlStatus::Closed;
        // A TCV fixed OPEN, whose open-valve minor loss K (also its setting) is the resistance.
        let tcv = |k: f64, closed: bool, file: &mut InpFile| {
            file.valves.push(inp::Valve {
                id: id.clone(),
                node1: node1.clone(),
                node2: node2.clone(),
                diameter: LUMPED_BORE / s.diameter,
                kind: ValveKind::Tcv,
                setting: k,
                minor_loss: k,
                curve: None,
            });
            let action = if closed { LinkAction::Closed } else { LinkAction::Open };
            file.statuses.push(inp::Status { link: id.clone(), action });
        };
        match &link.kind {
            LinkKind::Pipe(pipe) | LinkKind::CheckValve(pipe) => {
                let check = matches!(link.kind, LinkKind::CheckValve(_));
                match &pipe.conduit {
                    Some(c) => {
                        let status = match (check, closed) {
                            (true, _) => PipeStatus::CheckValve,
                            (false, true) => PipeStatus::Closed,
                            (false, false) => PipeStatus::Open,
                        };
                        let roughness = match c.roughness {
                            Roughness::DarcyWeisbach(e) => e / s.roughness_mm,
                            other => other.value(),
                        };
                        file.pipes.push(inp::Pipe {
                            id,
                            node1,
                            node2,
                            length: c.length / s.length,
                            diameter: c.diameter / s.diameter,
                            roughness,
                            minor_loss: c.minor_loss,
                            status,
                        });
                    }
                    None if check => {
                        return Err(unsupported(
                            &id,
                            "type",
                            "a lumped check valve has no EPANET equivalent; describe it as a pipe (length, diameter, roughness)",
                        ));
                    }
                    None if pipe.exponent != 2.0 => {
                        return Err(unsupported(
                            &id,
                            "exponent",
                            "a lumped resistance with an exponent other than 2 has no EPANET equivalent",
                        ));
                    }
                    None => tcv(lumped_tcv_k(pipe.resistance), closed, &mut file),
                }
            }
            LinkKind::Valve(valve) => match &valve.function {
                ValveFunction::Control => match valve.valve_resistance(link.initial_setting) {
                    Some(r) => tcv(lumped_tcv_k(r), closed, &mut file),
                    None => tcv(0.0, true, &mut file),
                },
                ValveFunction::Epanet(v) => {
                    let (kind, curve) = match &v.kind {
                        EpanetValveKind::PressureReducing => (ValveKind::Prv, None),
                        EpanetValveKind::PressureSustaining => (ValveKind::Psv, None),
                        EpanetValveKind::PressureBreaker => (ValveKind::Pbv, None),
                        EpanetValveKind::FlowControl => (ValveKind::Fcv, None),
                        EpanetValveKind::Throttle => (ValveKind::Tcv, None),
                        EpanetValveKind::GeneralPurpose(c) => {
                            (ValveKind::Gpv, Some(curves.add(c, s.flow, s.head, Some(inp::CurveKind::Headloss))))
                        }
                    };
                    let setting =
                        if kind == ValveKind::Gpv { 0.0 } else { file_valve_setting(kind, link.initial_setting, &s) };
                    file.valves.push(inp::Valve {
                        id: id.clone(),
                        node1,
                        node2,
                        diameter: v.diameter / s.diameter,
                        kind,
                        setting,
                        minor_loss: v.minor_loss,
                        curve,
                    });
                    let action = match link.initial_status {
                        ControlStatus::Active => None,
                        ControlStatus::Open => Some(LinkAction::Open),
                        ControlStatus::Closed => Some(LinkAction::Closed),
                    };
                    file.statuses.extend(action.map(|action| inp::Status { link: id, action }));
                }
            },
            LinkKind::Pump(pump) => {
                let curve = match &pump.head {
                    PumpHead::Curve(c) => PumpCurve::Head(curves.add(c, s.flow, s.head, Some(inp::CurveKind::Pump))),
                    PumpHead::ConstantPower(w) => PumpCurve::Power(w / s.power),
                    PumpHead::Quadratic => {
                        let table = paper_head_table(pump, &id);
                        PumpCurve::Head(curves.add(&table, s.flow, s.head, Some(inp::CurveKind::Pump)))
                    }
                };
                let efficiency_curve = match &pump.efficiency {
                    Efficiency::Curve(c) => Some(curves.add(c, s.flow, 1.0, Some(inp::CurveKind::Efficiency))),
                    Efficiency::Constant(e) if *e == model.layout.energy.global_efficiency => None,
                    Efficiency::Constant(e) => {
                        let flat = Curve { id: format!("{id}-efficiency"), points: vec![(0.0, *e), (1.0, *e)] };
                        Some(curves.add(&flat, 1.0, 1.0, Some(inp::CurveKind::Efficiency)))
                    }
                    Efficiency::Polynomial => {
                        let table = paper_efficiency_table(pump, &paper_head_table(pump, &id), &id);
                        Some(curves.add(&table, s.flow, 1.0, Some(inp::CurveKind::Efficiency)))
                    }
                };
                let prices = model.layout.energy.pumps.iter().find(|e| e.pump == id);
                if efficiency_curve.is_some() || prices.is_some() {
                    file.energy.pumps.push(inp::PumpEnergy {
                        pump: id.clone(),
                        efficiency_curve,
                        price: prices.and_then(|p| p.price),
                        price_pattern: prices.and_then(|p| p.price_pattern.clone()),
                    });
                }
                let pattern = speed_pattern.get(id.as_str()).map(|p| p.to_string());
                file.pumps.push(inp::Pump {
                    id: id.clone(),
                    node1,
                    node2,
                    curve,
                    speed: link.initial_setting,
                    pattern,
                });
                if closed {
                    file.statuses.push(inp::Status { link: id, action: LinkAction::Closed });
                }
            }
        }
    }
    file.curves = curves.list;

    // The schedule.
    let sch = &model.schedule;
    file.patterns =
        sch.patterns.iter().map(|p| inp::Pattern { id: p.id.clone(), multipliers: p.multipliers().to_vec() }).collect();
    let junctions: std::collections::HashSet<&str> = file.junctions.iter().map(|j| j.id.as_str()).collect();
    let valve_kinds: HashMap<&str, ValveKind> = file.valves.iter().map(|v| (v.id.as_str(), v.kind)).collect();
    for c in &sch.controls {
        let value = |node: &str, v: f64| if junctions.contains(node) { v / s.pressure } else { v / s.length };
        let condition = match &c.condition {
            period::ControlCondition::NodeBelow { node, value: v } => {
                inp::ControlCondition::NodeBelow { node: node.clone(), value: value(node, *v) }
            }
            period::ControlCondition::NodeAbove { node, value: v } => {
                inp::ControlCondition::NodeAbove { node: node.clone(), value: value(node, *v) }
            }
            period::ControlCondition::AtTime(t) => inp::ControlCondition::AtTime(*t as i64),
            period::ControlCondition::AtClockTime(t) => inp::ControlCondition::AtClockTime(*t as i64),
        };
        let action = match c.action {
            period::ControlAction::Open => LinkAction::Open,
            period::ControlAction::Closed => LinkAction::Closed,
            period::ControlAction::Setting(y) => LinkAction::Setting(match valve_kinds.get(c.link.as_str()) {
                Some(kind) => file_valve_setting(*kind, y, &s),
                None => y,
            }),
        };
        file.controls.push(inp::Control { link: c.link.clone(), action, condition, enabled: c.enabled });
    }
    let t = &sch.times;
    file.times = inp::Times {
        duration: t.duration as i64,
        hydraulic_step: t.hydraulic_step as i64,
        pattern_step: t.pattern_step as i64,
        pattern_start: t.pattern_start as i64,
        report_step: t.report_step as i64,
        report_start: t.report_start as i64,
        start_clocktime: t.start_clock_time as i64,
        ..model.layout.times.clone()
    };

    // Options and energy from the model where it holds them, the layout for the rest.
    options.viscosity = net.options.viscosity / WATER_VISCOSITY;
    options.emitter_exponent = gamma;
    // A network of fluidmas's own, solved to its head tolerance, is written with the tightest
    // ACCURACY EPANET takes, so that the file solves as closely as it can to the same numbers.
    options.accuracy = net.options.accuracy.unwrap_or(ACCURACY_RANGE.0);
    match net.options.demand_model {
        DemandModel::DemandDriven => options.demand_model = inp::DemandModel::Dda,
        DemandModel::PressureDriven { minimum_pressure, required_pressure, exponent } => {
            options.demand_model = inp::DemandModel::Pda;
            options.minimum_pressure = minimum_pressure / s.pressure;
            options.required_pressure = required_pressure / s.pressure;
            options.pressure_exponent = exponent;
        }
    }
    options.demand_multiplier = sch.demand_multiplier;
    options.default_pattern = match (&model.layout.options.default_pattern, sch.default_pattern.as_str()) {
        (None, DEFAULT_PATTERN_ID) => None,
        (_, id) => Some(id.to_string()),
    };
    file.options = options;
    file.energy = inp::Energy { pumps: file.energy.pumps, ..model.layout.energy.clone() };

    // The drawing, for the elements that still exist.
    let nodes: std::collections::HashSet<&str> = net.nodes.iter().map(|n| n.id.as_str()).collect();
    let links: std::collections::HashSet<&str> = net.links.iter().map(|l| l.id.as_str()).collect();
    file.coordinates = model.layout.coordinates.iter().filter(|c| nodes.contains(c.node.as_str())).cloned().collect();
    file.vertices = model.layout.vertices.iter().filter(|v| links.contains(v.link.as_str())).cloned().collect();
    file.tags = model
        .layout
        .tags
        .iter()
        .filter(|t| match t.object {
            inp::TagObject::Node => nodes.contains(t.id.as_str()),
            inp::TagObject::Link => links.contains(t.id.as_str()),
        })
        .cloned()
        .collect();
    file.kept = model.layout.kept.clone();
    Ok(file)
}

/// An id EPANET can read: not empty, at most 31 characters, no `;` or `"`, not starting with `[`.
fn check_id(id: &str) -> Result<(), String> {
    if id.is_empty() || id.chars().count() > 31 || id.contains([';', '"']) || id.starts_with('[') {
        return Err("is not an EPANET id (1 to 31 characters, no ';' or '\"', not starting with '[')".into());
    }
    Ok(())
}

/// The file's head-loss formula: that of every conduit pipe (`Err(id)` of the first pipe that
/// differs), or the layout's where there is none.
fn headloss_formula(model: &InpModel) -> Result<inp::HeadlossFormula, String> {
    let mut formula = None;
    for link in &model.network.links {
        let (LinkKind::Pipe(Pipe { conduit: Some(c), .. }) | LinkKind::CheckValve(Pipe { conduit: Some(c), .. })) =
            &link.kind
        else {
            continue;
        };
        let f = match c.roughness {
            Roughness::HazenWilliams(_) => inp::HeadlossFormula::HazenWilliams,
            Roughness::DarcyWeisbach(_) => inp::HeadlossFormula::DarcyWeisbach,
            Roughness::ChezyManning(_) => inp::HeadlossFormula::ChezyManning,
        };
        match formula {
            None => formula = Some(f),
            Some(g) if g != f => return Err(link.id.clone()),
            Some(_) => {}
        }
    }
    Ok(formula.unwrap_or(model.layout.options.headloss))
}

/// A valve setting in the file's units (the inverse of `to_model::valve_setting`).
fn file_valve_setting(kind: ValveKind, setting: f64, s: &Scale) -> f64 {
    setting / super::to_model::valve_setting(kind, 1.0, s)
}

/// The paper's head curve Δp = α1 Q² + α2 Q + α3 at n = 1 as a table (m³/h, bar) of
/// [`PUMP_TABLE_POINTS`] points, evenly spaced from its peak (Q = α2 / (2|α1|), or 0) to the
/// flow of zero head, where it falls strictly, as EPANET's tables must.
fn paper_head_table(pump: &Pump, id: &str) -> Curve {
    let [a1, a2, a3] = pump.alpha;
    let peak = if a1 < 0.0 && a2 > 0.0 { a2 / (-2.0 * a1) } else { 0.0 };
    // Zero head: the positive root of a1 Q² + a2 Q + a3 = 0 (a1 < 0), or a linear fall.
    let end = if a1 < 0.0 {
        (-a2 - (a2 * a2 - 4.0 * a1 * a3).sqrt()) / (2.0 * a1)
    } else if a2 < 0.0 {
        -a3 / a2
    } else {
        peak + 1.0
    };
    let n = PUMP_TABLE_POINTS - 1;
    let points = (0..=n)
        .map(|k| {
            let q = peak + (end - peak) * k as f64 / n as f64;
            (q, pump.pump_head(q, 1.0))
        })
        .collect();
    Curve { id: format!("{id}-head"), points }
}

/// The paper's power polynomial at n = 1 as an efficiency table η = Δp Q / P (%) on the flows
/// of the head table, where both are positive.
fn paper_efficiency_table(pump: &Pump, head: &Curve, id: &str) -> Curve {
    let points = head
        .points
        .iter()
        .filter(|(q, h)| *q > 0.0 && *h > 0.0)
        .map(|&(q, h)| {
            let hydraulic = h * crate::units::PA_PER_BAR * q / crate::units::SECONDS_PER_HOUR;
            (q, 100.0 * hydraulic / pump.pump_power(q, 1.0))
        })
        .collect();
    Curve { id: format!("{id}-efficiency"), points }
}

/// The curves the writer collects, each under a unique id.
#[derive(Default)]
struct Curves {
    list: Vec<inp::Curve>,
}

impl Curves {
    /// Add `curve` divided by (x, y) into the file's units; the id it is written under (the
    /// curve's own, or with a suffix where another curve of that id differs).
    fn add(&mut self, curve: &Curve, x: f64, y: f64, kind: Option<inp::CurveKind>) -> String {
        let points: Vec<(f64, f64)> = curve.points.iter().map(|&(a, b)| (a / x, b / y)).collect();
        let mut id = curve.id.clone();
        let mut k = 1;
        loop {
            match self.list.iter().find(|c| c.id == id) {
                Some(c) if c.points == points => return id,
                Some(_) => {
                    k += 1;
                    id = format!("{}~{k}", curve.id);
                }
                None => break,
            }
        }
        self.list.push(inp::Curve { id: id.clone(), kind, points });
        id
    }
}
