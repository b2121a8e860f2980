//! Reporting, apart from the solver (as in EPANET): derived quantities of a hydraulic state in
//! the project's units, keyed by component id. The JSON form of [`Report`] is an interface that
//! scripts rely on (`fluidmas solve --format json`).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::network::{LinkKind, Network};
use crate::solver::{HydraulicState, SolveStats};
use crate::units::bar_to_metres;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeReport {
    /// Piezometric head (m).
    pub head: f64,
    /// Gauge pressure (bar).
    pub pressure: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkReport {
    /// Flow (m³/h), positive from → to.
    pub flow: f64,
    /// Head loss H_from − H_to (bar); negative across a pump.
    pub head_loss: f64,
    /// "open", "closed" or "active" (an EPANET valve regulating).
    pub status: &'static str,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PumpReport {
    /// Actual relative speed n.
    pub speed: f64,
    /// Flow (m³/h).
    pub flow: f64,
    /// Pressure rise (bar).
    pub head: f64,
    /// Electrical power (W).
    pub power: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ValveReport {
    /// Actual relative opening v of a control valve; an EPANET valve's setting (its unit).
    pub opening: f64,
    /// Flow the valve lets through (m³/h).
    pub flow: f64,
    /// Pressure difference across the valve (bar).
    pub pressure_drop: f64,
}

/// A full steady-state (or instantaneous) result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub converged: bool,
    pub iterations: usize,
    /// Largest energy-balance residual of an open link (bar).
    pub residual: f64,
    pub nodes: BTreeMap<String, NodeReport>,
    pub links: BTreeMap<String, LinkReport>,
    pub pumps: BTreeMap<String, PumpReport>,
    pub valves: BTreeMap<String, ValveReport>,
}

impl Report {
    /// Report `state`, reached with actual `settings` (one per link) after `stats`.
    pub fn new(network: &Network, settings: &[f64], state: &HydraulicState, stats: SolveStats) -> Self {
        let nodes = network
            .nodes
            .iter()
            .zip(&state.heads)
            .map(|(n, &h)| (n.id.clone(), NodeReport { head: bar_to_metres(h), pressure: n.pressure(h) }))
            .collect();
        let mut links = BTreeMap::new();
        let mut pumps = BTreeMap::new();
        let mut valves = BTreeMap::new();
        for (k, link) in network.links.iter().enumerate() {
            let flow = state.flows[k];
            let head_loss = state.heads[link.from] - state.heads[link.to];
            let status = state.status[k].name();
            links.insert(link.id.clone(), LinkReport { flow, head_loss, status });
            match &link.kind {
                LinkKind::Pump(p) => {
                    let speed = settings[k];
                    pumps.insert(
                        link.id.clone(),
                        PumpReport { speed, flow, head: -head_loss, power: p.pump_power(flow, speed) },
                    );
                }
                LinkKind::Valve(_) => {
                    valves
                        .insert(link.id.clone(), ValveReport { opening: settings[k], flow, pressure_drop: head_loss });
                }
                LinkKind::Pipe(_) | LinkKind::CheckValve(_) => {}
            }
        }
        Report { converged: true, iterations: stats.iterations, residual: stats.residual, nodes, links, pumps, valves }
    }
}
