//! Controllers by name: the catalogue `fluidmas controllers` prints and the factory
//! `fluidmas run --controller NAME` uses.

use agents::{AgentKind, Agents};
use hydraulics::{LinkKind, Network, SolveError};

use crate::Controller;
use crate::conventional::{Conventional, PumpMode};
use crate::design::design_pressure_curves;

/// One parameter of a controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterInfo {
    pub name: &'static str,
    pub default: f64,
    pub description: &'static str,
}

/// One controller of the catalogue.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerInfo {
    pub name: &'static str,
    pub description: &'static str,
    pub parameters: Vec<ParameterInfo>,
}

/// What a controller may be designed from: the plant model and the expected demands.
#[derive(Debug, Clone, Copy)]
pub struct DesignContext<'a> {
    pub network: &'a Network,
    pub agents: &'a Agents,
    /// Largest expected demand of each valve agent (m³/h), Q_max; 0 for pumps.
    pub max_demands: &'a [f64],
}

/// Why a controller could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("unknown controller '{name}'; available: {available}")]
    UnknownController { name: String, available: String },
    #[error("controller '{name}' is planned but not implemented yet; available: {available}")]
    NotYetImplemented { name: String, available: String },
    #[error("controller '{controller}' has no parameter '{name}'; its parameters: {known}")]
    UnknownParameter { controller: String, name: String, known: String },
    #[error("controller '{controller}', parameter '{name}': {rule}, got {value}")]
    BadParameter { controller: String, name: String, value: f64, rule: String },
    #[error("designing controller '{controller}': {error}")]
    Design { controller: String, error: SolveError },
}

const SAFETY_FACTOR: ParameterInfo =
    ParameterInfo {
        name: "safety_factor", default: 1.0, description: "S in Q_design = S · Q_max, 1.0 … 1.5 typical"
    };

/// Names taken by controllers of later issues.
const PLANNED: [&str; 6] = ["mpc", "dmpc", "optimal", "madrl-central", "madrl-partial", "market"];

/// Every available controller with its parameters and defaults.
pub fn catalogue() -> Vec<ControllerInfo> {
    vec![
        ControllerInfo {
            name: "uncontrolled",
            description: "pumps at full speed, valves under local PI flow control",
            parameters: vec![],
        },
        ControllerInfo {
            name: "constant-pressure",
            description: "pumps hold Δp = const designed at Q_design = S·Q_max, valves under local PI flow control",
            parameters: vec![SAFETY_FACTOR],
        },
        ControllerInfo {
            name: "proportional-pressure",
            description: "pumps hold Δp = l_prop·Q + const designed at Q_design = S·Q_max, valves under local PI flow control",
            parameters: vec![SAFETY_FACTOR],
        },
    ]
}

fn available() -> String {
    catalogue().iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
}

/// Make the controller `name` with `parameters` (others at their defaults), designed for `ctx`.
pub fn build(
    name: &str,
    parameters: &[(String, f64)],
    ctx: &DesignContext,
) -> Result<Box<dyn Controller>, ControlError> {
    let Some(info) = catalogue().into_iter().find(|c| c.name == name) else {
        return Err(if PLANNED.contains(&name) {
            ControlError::NotYetImplemented { name: name.to_string(), available: available() }
        } else {
            ControlError::UnknownController { name: name.to_string(), available: available() }
        });
    };
    let mut values: Vec<(String, f64)> = info.parameters.iter().map(|p| (p.name.to_string(), p.default)).collect();
    for (key, value) in parameters {
        let Some(slot) = values.iter_mut().find(|(k, _)| k == key) else {
            let known = info.parameters.iter().map(|p| p.name).collect::<Vec<_>>();
            return Err(ControlError::UnknownParameter {
                controller: name.to_string(),
                name: key.clone(),
                known: if known.is_empty() { "none".to_string() } else { known.join(", ") },
            });
        };
        slot.1 = *value;
    }
    let get = |key: &str| values.iter().find(|(k, _)| k == key).map(|(_, v)| *v);
    match name {
        "uncontrolled" => {
            let speed = ctx
                .agents
                .pumps()
                .map(|i| match &ctx.network.links[ctx.agents.list[i].link].kind {
                    LinkKind::Pump(p) => p.speed_max,
                    _ => 1.0,
                })
                .collect();
            Ok(Box::new(Conventional::new("uncontrolled", ctx.agents, PumpMode::Uncontrolled { speed }, values)))
        }
        "constant-pressure" | "proportional-pressure" => {
            let s = get("safety_factor").unwrap_or(1.0);
            if !(s.is_finite() && s > 0.0) {
                return Err(ControlError::BadParameter {
                    controller: name.to_string(),
                    name: "safety_factor".into(),
                    value: s,
                    rule: "must be a positive number".into(),
                });
            }
            let design_flows: Vec<f64> = ctx
                .agents
                .list
                .iter()
                .zip(ctx.max_demands)
                .map(|(a, &q)| if a.kind == AgentKind::Valve { s * q } else { 0.0 })
                .collect();
            let proportional = name == "proportional-pressure";
            let designed = design_pressure_curves(ctx.network, ctx.agents, &design_flows, proportional)
                .map_err(|error| ControlError::Design { controller: name.to_string(), error })?;
            let mut params = values;
            for (curve, d) in &designed {
                params.push((format!("{}.dp_const_bar", d.pump), curve.constant));
                params.push((format!("{}.l_prop_bar_per_m3h", d.pump), curve.slope));
                params.push((format!("{}.design_flow_m3h", d.pump), d.flow));
                params.push((format!("{}.design_speed", d.pump), d.speed));
            }
            let name: &'static str = if proportional { "proportional-pressure" } else { "constant-pressure" };
            let curves = designed.into_iter().map(|(c, _)| c).collect();
            Ok(Box::new(Conventional::new(name, ctx.agents, PumpMode::Pressure { curves }, params)))
        }
        _ => unreachable!("every catalogue entry is built above"),
    }
}
