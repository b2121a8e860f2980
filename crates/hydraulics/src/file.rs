//! The TOML network file format (documented field by field in `docs/network-format.md`).
//!
//! Parsing (serde) and physical validation ([`Network::new`]) are kept apart: this module maps
//! file records onto the model and names the file in every error.

use std::path::Path;

use serde::Deserialize;

use crate::components::{Actuator, Pipe, Pump, Valve, ValveCharacteristic};
use crate::error::{ModelError, NetworkFileError};
use crate::network::{LinkDef, LinkKind, Network, Node, NodeKind};
use crate::units::{BAR_PER_METRE, pipe_inertance};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NetworkFile {
    name: String,
    #[serde(default)]
    #[allow(dead_code)] // documentation for the reader of the file
    description: String,
    #[serde(default)]
    nodes: Vec<NodeRecord>,
    #[serde(default)]
    links: Vec<LinkRecord>,
}

#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum NodeRecord {
    Junction {
        id: String,
        elevation: f64,
        #[serde(default)]
        demand: f64,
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
}

#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum LinkRecord {
    Pipe(PipeRecord),
    CheckValve(PipeRecord),
    Pump {
        id: String,
        from: String,
        to: String,
        alpha: Option<[f64; 3]>,
        alpha_m: Option<[f64; 3]>,
        beta: [f64; 5],
        #[serde(default)]
        n_min: f64,
        #[serde(default = "one")]
        n_max: f64,
        p_min: Option<f64>,
        p_max: f64,
        #[serde(default)]
        tau: f64,
        #[serde(default = "infinite")]
        rate_limit: f64,
        speed: Option<f64>,
    },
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
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PipeRecord {
    id: String,
    from: String,
    to: String,
    resistance: f64,
    #[serde(default = "two")]
    exponent: f64,
    #[serde(default)]
    length: f64,
    area: Option<f64>,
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
fn two() -> f64 {
    2.0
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
        Ok(LinkDef { id: self.id, from: self.from, to: self.to, kind: kind(pipe), initial_setting: 1.0 })
    }

    fn pipe(&self) -> Result<Pipe, ModelError> {
        let id = &self.id;
        if !(self.length >= 0.0) || !self.length.is_finite() {
            return Err(ModelError::new(id, "length", format!("must be ≥ 0 (m), got {}", self.length)));
        }
        let inertance = match (self.length > 0.0, self.area) {
            (false, _) => 0.0,
            (true, Some(a)) if a > 0.0 && a.is_finite() => pipe_inertance(self.length, a),
            (true, Some(a)) => return Err(ModelError::new(id, "area", format!("must be > 0 (m²), got {a}"))),
            (true, None) => {
                return Err(ModelError::new(id, "area", "a pipe with a length needs its cross-section area (m²)"));
            }
        };
        Ok(Pipe { resistance: self.resistance, exponent: self.exponent, inertance })
    }
}

impl NodeRecord {
    fn into_node(self) -> Node {
        match self {
            NodeRecord::Junction { id, elevation, demand } => Node { id, elevation, kind: NodeKind::Junction { demand } },
            NodeRecord::Reservoir { id, elevation, pressure } => {
                Node { id, elevation, kind: NodeKind::Reservoir { pressure } }
            }
            NodeRecord::Outlet { id, elevation } => Node { id, elevation, kind: NodeKind::Outlet },
        }
    }
}

impl LinkRecord {
    fn into_def(self) -> Result<LinkDef, ModelError> {
        Ok(match self {
            LinkRecord::Pipe(p) => p.into_def(LinkKind::Pipe)?,
            LinkRecord::CheckValve(p) => p.into_def(LinkKind::CheckValve)?,
            LinkRecord::Pump { id, from, to, alpha, alpha_m, beta, n_min, n_max, p_min, p_max, tau, rate_limit, speed } => {
                let alpha = match (alpha, alpha_m) {
                    (Some(a), None) => a,
                    (None, Some(a)) => a.map(|x| x * BAR_PER_METRE),
                    _ => {
                        return Err(ModelError::new(
                            &id,
                            "alpha",
                            "give exactly one of alpha (head curve in bar) or alpha_m (in m of water)",
                        ));
                    }
                };
                let pump = Pump {
                    alpha,
                    beta,
                    speed_min: n_min,
                    speed_max: n_max,
                    power_min: p_min.unwrap_or(beta[4]),
                    power_max: p_max,
                    actuator: Actuator { time_constant: tau, rate_limit },
                };
                LinkDef { id, from, to, kind: LinkKind::Pump(pump), initial_setting: speed.unwrap_or(n_max) }
            }
            LinkRecord::Valve { id, from, to, kvs, characteristic, rangeability, tau, rate_limit, opening } => {
                let characteristic = match characteristic {
                    Characteristic::Linear => ValveCharacteristic::Linear,
                    Characteristic::EqualPercentage => ValveCharacteristic::EqualPercentage { rangeability },
                };
                let valve = Valve { kvs, characteristic, actuator: Actuator { time_constant: tau, rate_limit } };
                LinkDef { id, from, to, kind: LinkKind::Valve(valve), initial_setting: opening }
            }
        })
    }
}

/// Parse a network from TOML text; `origin` names the source in errors.
pub fn parse_network(text: &str, origin: &Path) -> Result<Network, NetworkFileError> {
    let file: NetworkFile = toml::from_str(text)
        .map_err(|e| NetworkFileError::Parse { path: origin.to_path_buf(), message: e.to_string() })?;
    let invalid = |source| NetworkFileError::Invalid { path: origin.to_path_buf(), source };
    let nodes = file.nodes.into_iter().map(NodeRecord::into_node).collect();
    let links = file.links.into_iter().map(LinkRecord::into_def).collect::<Result<Vec<_>, _>>().map_err(invalid)?;
    Network::new(file.name, nodes, links).map_err(invalid)
}

/// Read and validate a network file.
pub fn load_network(path: impl AsRef<Path>) -> Result<Network, NetworkFileError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| NetworkFileError::Io { path: path.to_path_buf(), source })?;
    parse_network(&text, path)
}
