//! [`Reference`]: EPANET's toolkit run on an `.inp` file, every result at every hydraulic time.

use std::ffi::c_int;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::compare::Trajectory;
use crate::error::ReferenceError;
use crate::timing::{Start, Timing};
use crate::toolkit::{INIT_FLOWS, KEEP_FLOWS, LinkType, NodeType, Project, Toolkit};
use crate::units::FlowUnits;

// EPANET's property and count codes (`epanet2_enums.h`).
const NODE_COUNT: c_int = 0;
const LINK_COUNT: c_int = 2;
const ELEVATION: c_int = 0;
const DEMAND: c_int = 9;
const HEAD: c_int = 10;
const EMITTER_FLOW: c_int = 29;
const FLOW: c_int = 8;
const STATUS: c_int = 11;
const SETTING: c_int = 12;
const DURATION: c_int = 0;

/// A link's state after a solve, as `EN_getlinkvalue(EN_STATUS)` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// Closed (also a pump that cannot give the head, a check valve against reverse flow).
    Closed,
    /// Open.
    Open,
    /// A valve controlling its setting (PRV, PSV, FCV, …).
    Active,
}

/// A warning EPANET returned (codes 1–6: unbalanced, unstable, disconnected, pump or valve
/// cannot deliver, negative pressures).
#[derive(Debug, Clone, PartialEq)]
pub struct Warning {
    /// Hydraulic time (s) of the call that returned it.
    pub time_s: f64,
    /// The toolkit call.
    pub call: &'static str,
    /// EPANET's code.
    pub code: i32,
    /// EPANET's text for it.
    pub message: String,
}

/// Every result of one EPANET run, in fluidmas's units (m, m³/h), indexed `[time][node]` and
/// `[time][link]` in EPANET's node and link order.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceRun {
    /// The `.inp` file.
    pub file: PathBuf,
    /// The toolkit's version (20305 for 2.3.5).
    pub version: i32,
    /// The file's flow units (EPANET's results were converted from them).
    pub flow_units: FlowUnits,
    /// Node kinds, in EPANET's order.
    pub node_types: Vec<NodeType>,
    /// Link kinds, in EPANET's order.
    pub link_types: Vec<LinkType>,
    /// Node elevations z (m).
    pub elevations_m: Vec<f64>,
    /// Times, ids, heads H (m) and flows Q (m³/h): what the comparison checks.
    pub trajectory: Trajectory,
    /// `EN_DEMAND` (m³/h): a junction's consumer demand plus emitter outflow; a tank's or
    /// reservoir's net inflow from the network (a tank filling is positive, a reservoir
    /// supplying negative).
    pub demands_m3h: Vec<Vec<f64>>,
    /// `EN_EMITTERFLOW` (m³/h): the emitter's share of the outflow.
    pub emitter_flows_m3h: Vec<Vec<f64>>,
    /// Link states.
    pub statuses: Vec<Vec<LinkState>>,
    /// `EN_SETTING` as EPANET reports it, in the file's units: a pump's relative speed, a PRV's,
    /// PSV's or PBV's pressure, an FCV's flow, a TCV's loss coefficient, a pipe's roughness.
    pub settings: Vec<Vec<f64>>,
    /// Every warning EPANET returned, in time order (empty for a clean run).
    pub warnings: Vec<Warning>,
}

impl ReferenceRun {
    /// The water level in tank `node` at time index `time` (m above its elevation): H − z.
    /// `None` for a node that is not a tank or an index out of range.
    pub fn tank_level_m(&self, time: usize, node: usize) -> Option<f64> {
        match self.node_types.get(node) {
            Some(NodeType::Tank) => {
                self.trajectory.heads_m.get(time).map(|heads| heads[node] - self.elevations_m[node])
            }
            _ => None,
        }
    }

    /// Pressure head p = H − z (m of water) at `node`, time index `time`.
    pub fn pressure_head_m(&self, time: usize, node: usize) -> Option<f64> {
        let head = self.trajectory.heads_m.get(time)?.get(node)?;
        Some(head - self.elevations_m[node])
    }

    /// The index of a node by its id.
    pub fn node_index(&self, id: &str) -> Option<usize> {
        self.trajectory.node_ids.iter().position(|node| node == id)
    }

    /// The index of a link by its id.
    pub fn link_index(&self, id: &str) -> Option<usize> {
        self.trajectory.link_ids.iter().position(|link| link == id)
    }
}

/// EPANET's toolkit, loaded: runs `.inp` files and times them.
#[derive(Clone)]
pub struct Reference {
    toolkit: Arc<Toolkit>,
}

impl std::fmt::Debug for Reference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reference").field("version", &self.version()).finish()
    }
}

impl Reference {
    /// Finds and loads the toolkit (`EPANET_LIB`, else the `owa-epanet` Python package's copy).
    pub fn load() -> Result<Reference, ReferenceError> {
        Ok(Reference { toolkit: Toolkit::load()? })
    }

    /// The toolkit's version number (20305 for 2.3.5).
    pub fn version(&self) -> i32 {
        self.toolkit.version()
    }

    /// Runs the file's extended period (a single time for a steady network, duration 0) and
    /// records every result at every hydraulic time EPANET solves at, pattern, tank and control
    /// times included.
    pub fn run(&self, path: impl AsRef<Path>) -> Result<ReferenceRun, ReferenceError> {
        let file = path.as_ref();
        let mut project = Project::open(self.toolkit.clone(), file)?;
        let code = project.flow_units_code()?;
        let flow_units = crate::units::flow_units_of_code(code)
            .ok_or_else(|| ReferenceError::FlowUnits { file: file.to_path_buf(), code })?;
        let (metres, m3h) = (crate::units::metres_per_length_unit(flow_units), crate::units::m3h_per_unit(flow_units));
        let (nodes, links) = (project.count(NODE_COUNT)?, project.count(LINK_COUNT)?);
        let mut run = ReferenceRun {
            file: file.to_path_buf(),
            version: self.version(),
            flow_units,
            node_types: (1..=nodes).map(|i| project.node_type(i)).collect::<Result<_, _>>()?,
            link_types: (1..=links).map(|i| project.link_type(i)).collect::<Result<_, _>>()?,
            elevations_m: (1..=nodes)
                .map(|i| Ok(project.node_value(i, ELEVATION)? * metres))
                .collect::<Result<_, _>>()?,
            trajectory: Trajectory {
                times_s: Vec::new(),
                node_ids: (1..=nodes).map(|i| project.node_id(i)).collect::<Result<_, _>>()?,
                link_ids: (1..=links).map(|i| project.link_id(i)).collect::<Result<_, _>>()?,
                heads_m: Vec::new(),
                flows_m3h: Vec::new(),
            },
            demands_m3h: Vec::new(),
            emitter_flows_m3h: Vec::new(),
            statuses: Vec::new(),
            settings: Vec::new(),
            warnings: Vec::new(),
        };
        project.open_hydraulics()?;
        let mut warnings = Vec::new();
        let mut warn = |time_s: f64, call: &'static str, code: Option<i32>, project: &Project| {
            if let Some(code) = code {
                warnings.push(Warning { time_s, call, code, message: project.toolkit().message(code) });
            }
        };
        let initialised = project.init_hydraulics(INIT_FLOWS)?;
        warn(0.0, "EN_initH", initialised, &project);
        loop {
            let (time_s, solved) = project.run_hydraulics()?;
            warn(time_s, "EN_runH", solved, &project);
            let node_values = |property, factor| -> Result<Vec<f64>, ReferenceError> {
                (1..=nodes).map(|i| Ok(project.node_value(i, property)? * factor)).collect()
            };
            let link_values = |property, factor| -> Result<Vec<f64>, ReferenceError> {
                (1..=links).map(|i| Ok(project.link_value(i, property)? * factor)).collect()
            };
            run.trajectory.times_s.push(time_s);
            run.trajectory.heads_m.push(node_values(HEAD, metres)?);
            run.trajectory.flows_m3h.push(link_values(FLOW, m3h)?);
            run.demands_m3h.push(node_values(DEMAND, m3h)?);
            run.emitter_flows_m3h.push(node_values(EMITTER_FLOW, m3h)?);
            run.settings.push(link_values(SETTING, 1.0)?);
            run.statuses.push(link_values(STATUS, 1.0)?.into_iter().map(link_state).collect());
            let (step_s, advanced) = project.next_hydraulics()?;
            warn(time_s, "EN_nextH", advanced, &project);
            if step_s <= 0.0 {
                break;
            }
        }
        run.warnings = warnings;
        Ok(run)
    }

    /// The file's simulation duration (s), 0 for a steady network.
    pub fn duration_s(&self, path: impl AsRef<Path>) -> Result<f64, ReferenceError> {
        Project::open(self.toolkit.clone(), path.as_ref())?.time_parameter(DURATION)
    }

    /// Times `repeats` steady solves at t = 0 of one opened project (`EN_initH` + `EN_runH`;
    /// the file is read once). [`Start::Warm`] solves once untimed first.
    pub fn steady_solve_time(
        &self,
        path: impl AsRef<Path>,
        repeats: usize,
        start: Start,
    ) -> Result<Timing, ReferenceError> {
        let mut project = Project::open(self.toolkit.clone(), path.as_ref())?;
        project.open_hydraulics()?;
        let flag = match start {
            Start::Cold => INIT_FLOWS,
            Start::Warm => {
                project.init_hydraulics(INIT_FLOWS)?;
                project.run_hydraulics()?;
                KEEP_FLOWS
            }
        };
        Timing::measure(repeats, || {
            project.init_hydraulics(flag)?;
            project.run_hydraulics()?;
            project.trials()
        })
    }

    /// Times `repeats` whole extended-period runs of one opened project, each from its initial
    /// flows and tank levels (`EN_initH`, then `EN_runH`/`EN_nextH` to the end).
    pub fn period_run_time(&self, path: impl AsRef<Path>, repeats: usize) -> Result<Timing, ReferenceError> {
        let mut project = Project::open(self.toolkit.clone(), path.as_ref())?;
        project.open_hydraulics()?;
        Timing::measure(repeats, || {
            project.init_hydraulics(INIT_FLOWS)?;
            let mut trials = 0;
            loop {
                project.run_hydraulics()?;
                trials += project.trials()?;
                if project.next_hydraulics()?.0 <= 0.0 {
                    return Ok(trials);
                }
            }
        })
    }
}

fn link_state(status: f64) -> LinkState {
    match status.round() as i64 {
        0 => LinkState::Closed,
        1 => LinkState::Open,
        _ => LinkState::Active,
    }
}
