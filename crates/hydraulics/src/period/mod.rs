//! Extended-period hydraulics as EPANET 2.2 runs them: demand, head and speed patterns, storage
//! tanks that fill and drain, simple controls, and EPANET's hydraulic time step.
//!
//! The data of a run is a [`Schedule`] (by component id, in fluidmas's units: m³/h, bar, m, s),
//! read from an `.inp` file's `[PATTERNS] [DEMANDS] [CONTROLS] [TIMES] [OPTIONS]` or built by
//! hand. See `docs/extended-period.md`.
//!
//! ```
//! use hydraulics::period::{self, Control, ControlAction, ControlCondition, RunOptions, Schedule, Times};
//! use hydraulics::{ControlStatus, LinkDef, LinkKind, Network, Node, NodeKind, Pipe, Tank};
//!
//! // A reservoir 60 m up fills a tank (D = 8 m, 2 m of water) through one pipe, closed at 5 m.
//! let tank = Tank { initial_level: 2.0, min_level: 0.0, max_level: 10.0, diameter: 8.0,
//!                   min_volume: 0.0, volume_curve: None, overflow: false };
//! let nodes = vec![
//!     Node { id: "R".into(), elevation: 60.0, kind: NodeKind::Reservoir { pressure: 0.0 } },
//!     Node { id: "T".into(), elevation: 0.0, kind: NodeKind::Tank(tank) },
//! ];
//! let pipe = LinkDef { id: "p".into(), from: "R".into(), to: "T".into(),
//!                      kind: LinkKind::Pipe(Pipe::lumped(2e-3, 2.0, 0.0)),
//!                      initial_setting: 1.0, initial_status: ControlStatus::Active };
//! let network = Network::new("fill", nodes, vec![pipe])?;
//! let schedule = Schedule {
//!     times: Times { duration: 6 * 3600, ..Times::default() },
//!     controls: vec![Control { link: "p".into(), action: ControlAction::Closed,
//!         condition: ControlCondition::NodeAbove { node: "T".into(), value: 5.0 }, enabled: true }],
//!     ..Schedule::default()
//! };
//! let run = period::run(&network, &schedule, RunOptions::default())?;
//! let last = run.snapshots.last().unwrap();
//! assert!((last.tank_levels[0] - 5.0).abs() < 1e-3); // closed as it reached 5 m
//! assert!(run.times().any(|t| t % 3600 != 0)); // at the time it did, between the hours
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod control;
pub mod error;
pub mod pattern;
pub mod runner;
pub mod storage;
pub mod times;

pub use control::{Control, ControlAction, ControlCondition, LinkCommand, LinkMode};
pub use error::PeriodError;
pub use pattern::{DemandCategory, HeadPattern, Pattern, SpeedPattern};
pub use runner::{PeriodRun, RunOptions, Snapshot, run, run_with};
pub use times::{Clock, SECONDS_PER_DAY, Times};

/// EPANET's default pattern id (`[OPTIONS] PATTERN` overrides it).
pub const DEFAULT_PATTERN_ID: &str = "1";

/// Everything an extended-period run needs beyond the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    pub times: Times,
    pub patterns: Vec<Pattern>,
    /// The pattern of a demand that names none (EPANET: `[OPTIONS] PATTERN`, else "1"); where
    /// no pattern has this id, such demands take the multiplier 1.
    pub default_pattern: String,
    /// Global demand multiplier (`[OPTIONS] DEMAND MULTIPLIER`), applied to every demand.
    pub demand_multiplier: f64,
    /// Demand categories. A junction listed here draws the sum of its categories; a junction
    /// not listed draws the network's demand as one category with the default pattern.
    pub demands: Vec<DemandCategory>,
    pub head_patterns: Vec<HeadPattern>,
    pub speed_patterns: Vec<SpeedPattern>,
    pub controls: Vec<Control>,
}

impl Default for Schedule {
    /// A single steady solve at t = 0 with EPANET's defaults and no patterns.
    fn default() -> Self {
        Schedule {
            times: Times::default(),
            patterns: Vec::new(),
            default_pattern: DEFAULT_PATTERN_ID.to_string(),
            demand_multiplier: 1.0,
            demands: Vec::new(),
            head_patterns: Vec::new(),
            speed_patterns: Vec::new(),
            controls: Vec::new(),
        }
    }
}
