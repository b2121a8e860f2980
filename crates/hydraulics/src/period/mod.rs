//! Extended-period hydraulics as EPANET 2.2 runs them: demand, head and speed patterns, storage
//! tanks that fill and drain, simple controls, and EPANET's hydraulic time step.
//!
//! The data of a run is a [`Schedule`] (by component id, in fluidmas's units: m³/h, bar, m, s),
//! read from an `.inp` file's `[PATTERNS] [DEMANDS] [CONTROLS] [TIMES] [OPTIONS]` or built by
//! hand. See `docs/extended-period.md`.

pub mod control;
pub mod error;
pub mod pattern;
pub mod runner;
pub mod storage;
pub mod times;

pub use control::{Control, ControlAction, ControlCondition, LinkCommand, LinkMode};
pub use error::PeriodError;
pub use pattern::{DemandCategory, HeadPattern, Pattern, SpeedPattern};
pub use runner::{PeriodRun, RunOptions, Snapshot, run};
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
