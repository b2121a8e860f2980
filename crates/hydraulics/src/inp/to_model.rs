//! [`InpFile`] → [`InpModel`]: EPANET's elements as the one network model, in fluidmas's units,
//! converted as EPANET's `convertunits` does (see [`Scale`]).

use std::collections::HashMap;
use std::path::Path;

use super::error::InpError;
use super::model::{InpModel, Scale};
use super::records::{self as inp, InpFile, InpWarning, LinkAction, PipeStatus, PumpCurve, ValveKind};
use super::section::Section;
use crate::coefficients::epanet_closed_conductance;
use crate::components::{Pipe, Pump, Valve};
use crate::curve::Curve;
use crate::demand::DemandModel;
use crate::error::ModelError;
use crate::friction::{Conduit, Roughness, WATER_VISCOSITY};
use crate::network::{HydraulicOptions, LinkDef, LinkKind, Network, Node, NodeKind};
use crate::period::{self, DEFAULT_PATTERN_ID, DemandCategory, HeadPattern, PeriodError, Schedule, SpeedPattern};
use crate::pump_curve::{Efficiency, PumpHead};
use crate::tank::Tank;
use crate::valves::{ControlStatus, EpanetValve, EpanetValveKind};

/// EPANET's relative viscosities are above this; at or below it a value is the kinematic
/// viscosity itself (ft²/s or m²/s), as EPANET's `adjustdata` reads `[OPTIONS] VISCOSITY`.
const ABSOLUTE_VISCOSITY_LIMIT: f64 = 1e-3;

pub(crate) fn to_model(file: &InpFile, origin: &Path) -> Result<InpModel, InpError> {
    let s = Scale::of(&file.options);
    let model_error = |e: ModelError| InpError::component(origin, &e.component, &e.field, e.message);
    let curves: HashMap<&str, &inp::Curve> = file.curves.iter().map(|c| (c.id.as_str(), c)).collect();
    // A curve in the model's units for one use: x and y scaled.
    let curve = |id: &str, x: f64, y: f64| -> Curve {
        let points =
            curves.get(id).map(|c| c.points.iter().map(|&(a, b)| (a * x, b * y)).collect()).unwrap_or_default();
        Curve { id: id.to_string(), points }
    };
    let schedule = schedule(file, &s, origin)?;

    // Nodes, in EPANET's order: junctions, reservoirs, tanks.
    let emitters: HashMap<&str, f64> = file.emitters.iter().map(|e| (e.junction.as_str(), e.coefficient)).collect();
    let gamma = file.options.emitter_exponent;
    let mut start_demand: HashMap<&str, f64> = HashMap::new();
    for c in &schedule.demands {
        *start_demand.entry(c.junction.as_str()).or_default() +=
            c.base * start_multiplier(&schedule, c.pattern.as_deref());
    }
    let mut nodes = Vec::new();
    for j in &file.junctions {
        // q = K p^γ in file units → q [m³/h] = K·flow (p [bar] / emitter_pressure)^γ.
        let emitter = emitters.get(j.id.as_str()).map_or(0.0, |k| k * s.flow / s.emitter_pressure.powf(gamma));
        let demand = start_demand.get(j.id.as_str()).copied().unwrap_or(0.0) * schedule.demand_multiplier;
        nodes.push(Node {
            id: j.id.clone(),
            elevation: j.elevation * s.length,
            kind: NodeKind::Junction { demand, emitter },
        });
    }
    for r in &file.reservoirs {
        nodes.push(Node {
            id: r.id.clone(),
            elevation: r.head * s.length,
            kind: NodeKind::Reservoir { pressure: 0.0 },
        });
    }
    for t in &file.tanks {
        let tank = Tank {
            initial_level: t.initial_level * s.length,
            min_level: t.minimum_level * s.length,
            max_level: t.maximum_level * s.length,
            diameter: t.diameter * s.length,
            min_volume: t.minimum_volume * s.volume(),
            volume_curve: t.volume_curve.as_deref().map(|c| curve(c, s.length, s.volume())),
            overflow: t.overflow,
        };
        nodes.push(Node { id: t.id.clone(), elevation: t.elevation * s.length, kind: NodeKind::Tank(tank) });
    }

    // Links: pipes, pumps, valves, then their [STATUS].
    let mut links = Vec::new();
    for p in &file.pipes {
        let roughness = match file.options.headloss {
            inp::HeadlossFormula::HazenWilliams => Roughness::HazenWilliams(p.roughness),
            inp::HeadlossFormula::DarcyWeisbach => Roughness::DarcyWeisbach(p.roughness * s.roughness_mm),
            inp::HeadlossFormula::ChezyManning => Roughness::ChezyManning(p.roughness),
        };
        let pipe = Pipe::conduit(Conduit {
            length: p.length * s.length,
            diameter: p.diameter * s.diameter,
            roughness,
            minor_loss: p.minor_loss,
        });
        let kind = if p.status == PipeStatus::CheckValve { LinkKind::CheckValve(pipe) } else { LinkKind::Pipe(pipe) };
        let initial_status = if p.status == PipeStatus::Closed { ControlStatus::Closed } else { ControlStatus::Active };
        links.push(LinkDef {
            id: p.id.clone(),
            from: p.node1.clone(),
            to: p.node2.clone(),
            kind,
            initial_setting: 1.0,
            initial_status,
        });
    }
    let efficiency_curves: HashMap<&str, &str> =
        file.energy.pumps.iter().filter_map(|e| e.efficiency_curve.as_deref().map(|c| (e.pump.as_str(), c))).collect();
    for p in &file.pumps {
        let head = match &p.curve {
            PumpCurve::Head(c) => PumpHead::Curve(curve(c, s.flow, s.head)),
            PumpCurve::Power(power) => PumpHead::ConstantPower(power * s.power),
        };
        let efficiency = match efficiency_curves.get(p.id.as_str()) {
            Some(c) => Efficiency::Curve(curve(c, s.flow, 1.0)),
            None => Efficiency::Constant(file.energy.global_efficiency),
        };
        let rated = head.rated_power(&efficiency);
        let pump = Pump::epanet(head, efficiency, rated);
        links.push(LinkDef {
            id: p.id.clone(),
            from: p.node1.clone(),
            to: p.node2.clone(),
            kind: LinkKind::Pump(pump),
            initial_setting: p.speed,
            initial_status: ControlStatus::Active,
        });
    }
    for v in &file.valves {
        let kind = match v.kind {
            ValveKind::Prv => EpanetValveKind::PressureReducing,
            ValveKind::Psv => EpanetValveKind::PressureSustaining,
            ValveKind::Pbv => EpanetValveKind::PressureBreaker,
            ValveKind::Fcv => EpanetValveKind::FlowControl,
            ValveKind::Tcv => EpanetValveKind::Throttle,
            ValveKind::Gpv => EpanetValveKind::GeneralPurpose(curve(v.curve.as_deref().unwrap_or(""), s.flow, s.head)),
            ValveKind::Pcv => {
                return Err(InpError::component(
                    origin,
                    &v.id,
                    "type",
                    "PCV (EPANET 2.3's positional control valve) is not supported; use a TCV",
                ));
            }
        };
        let valve = Valve::epanet(EpanetValve { kind, diameter: v.diameter * s.diameter, minor_loss: v.minor_loss });
        links.push(LinkDef {
            id: v.id.clone(),
            from: v.node1.clone(),
            to: v.node2.clone(),
            kind: LinkKind::Valve(valve),
            initial_setting: valve_setting(v.kind, v.setting, &s),
            initial_status: ControlStatus::Active,
        });
    }
    let valve_kinds: HashMap<&str, ValveKind> = file.valves.iter().map(|v| (v.id.as_str(), v.kind)).collect();
    let link_index: HashMap<String, usize> = links.iter().enumerate().map(|(k, l)| (l.id.clone(), k)).collect();
    for status in &file.statuses {
        let Some(link) = link_index.get(&status.link).map(|&k| &mut links[k]) else { continue };
        match (&link.kind, &status.action) {
            (LinkKind::Pump(_), LinkAction::Open) => {
                (link.initial_setting, link.initial_status) = (1.0, ControlStatus::Active)
            }
            (LinkKind::Pump(_), LinkAction::Closed) => {
                (link.initial_setting, link.initial_status) = (0.0, ControlStatus::Closed)
            }
            (LinkKind::Pump(_), LinkAction::Setting(y)) => {
                link.initial_setting = *y;
                link.initial_status = if *y == 0.0 { ControlStatus::Closed } else { ControlStatus::Active };
            }
            (LinkKind::Valve(_), LinkAction::Open) => link.initial_status = ControlStatus::Open,
            (LinkKind::Valve(_), LinkAction::Setting(y)) => {
                let kind = valve_kinds.get(link.id.as_str()).copied().unwrap_or(ValveKind::Tcv);
                (link.initial_setting, link.initial_status) = (valve_setting(kind, *y, &s), ControlStatus::Active);
            }
            (_, LinkAction::Closed) => link.initial_status = ControlStatus::Closed,
            (_, LinkAction::Open) => link.initial_status = ControlStatus::Active,
            // A pipe's numerical status is ignored, as in EPANET.
            (_, LinkAction::Setting(_)) => {}
        }
    }

    let options = HydraulicOptions {
        viscosity: viscosity(file.options.viscosity, s.system),
        emitter_exponent: gamma,
        demand_model: match file.options.demand_model {
            inp::DemandModel::Dda => DemandModel::DemandDriven,
            inp::DemandModel::Pda => DemandModel::PressureDriven {
                minimum_pressure: file.options.minimum_pressure * s.pressure,
                required_pressure: file.options.required_pressure * s.pressure,
                exponent: file.options.pressure_exponent,
            },
        },
        closed_link_conductance: epanet_closed_conductance(),
        accuracy: Some(file.options.accuracy),
    };
    let name = origin.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "network".into());
    let network = Network::with_options(name, nodes, links, options).map_err(model_error)?;
    let layout = InpFile {
        title: file.title.clone(),
        options: file.options.clone(),
        times: file.times.clone(),
        energy: inp::Energy { pumps: file.energy.pumps.clone(), ..file.energy.clone() },
        coordinates: file.coordinates.clone(),
        vertices: file.vertices.clone(),
        tags: file.tags.clone(),
        kept: file.kept.clone(),
        ..InpFile::default()
    };
    let mut warnings = file.warnings();
    if !file.options.emitter_backflow && !file.emitters.is_empty() {
        warnings.push(InpWarning {
            section: Section::Options,
            message: "BACKFLOW ALLOWED NO is not applied: emitters take water in at negative pressure".into(),
        });
    }
    Ok(InpModel { network, schedule, layout, warnings })
}

/// A valve setting in the model's units: bar for PRV/PSV/PBV, m³/h for FCV, K for TCV.
pub(crate) fn valve_setting(kind: ValveKind, setting: f64, s: &Scale) -> f64 {
    match kind {
        ValveKind::Prv | ValveKind::Psv | ValveKind::Pbv => setting * s.pressure,
        ValveKind::Fcv => setting * s.flow,
        ValveKind::Tcv | ValveKind::Gpv | ValveKind::Pcv => setting,
    }
}

/// Kinematic viscosity (m²/s) from `[OPTIONS] VISCOSITY`: relative to EPANET's water above
/// 1e-3, else the value itself in ft²/s (US) or m²/s (SI).
fn viscosity(value: f64, system: super::units::UnitSystem) -> f64 {
    if value > ABSOLUTE_VISCOSITY_LIMIT { value * WATER_VISCOSITY } else { value * system.length_to_m().powi(2) }
}

/// The multiplier a demand of `pattern` (None: the default pattern) has at the run's start.
fn start_multiplier(schedule: &Schedule, pattern: Option<&str>) -> f64 {
    let id = pattern.unwrap_or(&schedule.default_pattern);
    let Some(p) = schedule.patterns.iter().find(|p| p.id == id) else { return 1.0 };
    let step = schedule.times.pattern_step.max(1);
    p.multiplier(schedule.times.pattern_start / step)
}

/// The extended-period part: patterns, demand categories, head and speed patterns, controls,
/// times, all in fluidmas's units.
fn schedule(file: &InpFile, s: &Scale, origin: &Path) -> Result<Schedule, InpError> {
    let period_error = |e: PeriodError| match e {
        PeriodError::Invalid { item, field, message } => InpError::component(origin, &item, &field, message),
        other => InpError::component(origin, "schedule", "", other.to_string()),
    };
    let t = &file.times;
    let seconds = |x: i64| x.max(0) as u64;
    let times = period::Times {
        duration: seconds(t.duration),
        hydraulic_step: seconds(t.hydraulic_step),
        pattern_step: seconds(t.pattern_step),
        pattern_start: seconds(t.pattern_start),
        report_step: seconds(t.report_step),
        report_start: seconds(t.report_start),
        start_clock_time: seconds(t.start_clocktime),
    };
    let patterns = file
        .patterns
        .iter()
        .map(|p| period::Pattern::new(p.id.clone(), p.multipliers.clone()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(period_error)?;
    // A junction's categories: its [DEMANDS] lines where it has any (EPANET 2.2 replaces the
    // [JUNCTIONS] demand with them), else its [JUNCTIONS] demand.
    let mut listed_of: HashMap<&str, Vec<&inp::Demand>> = HashMap::new();
    for d in &file.demands {
        listed_of.entry(d.junction.as_str()).or_default().push(d);
    }
    let mut demands = Vec::new();
    for j in &file.junctions {
        let listed = listed_of.remove(j.id.as_str()).unwrap_or_default();
        if listed.is_empty() {
            demands.push(DemandCategory {
                junction: j.id.clone(),
                base: j.base_demand * s.flow,
                pattern: j.pattern.clone(),
            });
        }
        for d in listed {
            demands.push(DemandCategory {
                junction: j.id.clone(),
                base: d.base_demand * s.flow,
                pattern: d.pattern.clone(),
            });
        }
    }
    let head_patterns = file
        .reservoirs
        .iter()
        .filter_map(|r| r.pattern.clone().map(|pattern| HeadPattern { reservoir: r.id.clone(), pattern }))
        .collect();
    let speed_patterns = file
        .pumps
        .iter()
        .filter_map(|p| p.pattern.clone().map(|pattern| SpeedPattern { pump: p.id.clone(), pattern }))
        .collect();
    let junctions: std::collections::HashSet<&str> = file.junctions.iter().map(|j| j.id.as_str()).collect();
    let valve_kinds: HashMap<&str, ValveKind> = file.valves.iter().map(|v| (v.id.as_str(), v.kind)).collect();
    let controls = file
        .controls
        .iter()
        .map(|c| {
            let value = |node: &str, v: f64| if junctions.contains(node) { v * s.pressure } else { v * s.length };
            let condition = match &c.condition {
                inp::ControlCondition::NodeBelow { node, value: v } => {
                    period::ControlCondition::NodeBelow { node: node.clone(), value: value(node, *v) }
                }
                inp::ControlCondition::NodeAbove { node, value: v } => {
                    period::ControlCondition::NodeAbove { node: node.clone(), value: value(node, *v) }
                }
                inp::ControlCondition::AtTime(t) => period::ControlCondition::AtTime(seconds(*t)),
                inp::ControlCondition::AtClockTime(t) => period::ControlCondition::AtClockTime(seconds(*t)),
            };
            let action = match c.action {
                LinkAction::Open => period::ControlAction::Open,
                LinkAction::Closed => period::ControlAction::Closed,
                LinkAction::Setting(y) => period::ControlAction::Setting(match valve_kinds.get(c.link.as_str()) {
                    Some(kind) => valve_setting(*kind, y, s),
                    None => y,
                }),
            };
            period::Control { link: c.link.clone(), action, condition, enabled: c.enabled }
        })
        .collect();
    Ok(Schedule {
        times,
        patterns,
        default_pattern: file.options.default_pattern.clone().unwrap_or_else(|| DEFAULT_PATTERN_ID.to_string()),
        demand_multiplier: file.options.demand_multiplier,
        demands,
        head_patterns,
        speed_patterns,
        controls,
    })
}
