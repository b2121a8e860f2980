//! [`InpFile`]: a typed, lossless reading of an `.inp` file, in the file's own units.
//!
//! Every value is held as EPANET reads it, in the units of the file's `[OPTIONS] UNITS` (see
//! [`super::units`]): elevations, heads, levels and lengths in ft or m, diameters in in or mm,
//! flows in the flow unit, pressures in the pressure unit, times in whole seconds. Optional
//! fields hold EPANET's defaults once read. Sections fluidmas does not model are kept verbatim.

use super::section::Section;
use super::units::{FlowUnits, PressureUnits, UnitSystem};

/// A whole `.inp` file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct InpFile {
    /// `[TITLE]` lines, trimmed.
    pub title: Vec<String>,
    pub junctions: Vec<Junction>,
    pub reservoirs: Vec<Reservoir>,
    pub tanks: Vec<Tank>,
    pub pipes: Vec<Pipe>,
    pub pumps: Vec<Pump>,
    pub valves: Vec<Valve>,
    /// `[DEMANDS]`: where a junction has any, they replace its `[JUNCTIONS]` demand.
    pub demands: Vec<Demand>,
    pub patterns: Vec<Pattern>,
    pub curves: Vec<Curve>,
    pub emitters: Vec<Emitter>,
    pub statuses: Vec<Status>,
    pub controls: Vec<Control>,
    pub energy: Energy,
    pub options: Options,
    pub times: Times,
    pub coordinates: Vec<Coordinate>,
    pub vertices: Vec<Vertex>,
    pub tags: Vec<Tag>,
    /// Sections fluidmas does not model, verbatim, in the order they appear.
    pub kept: Vec<KeptSection>,
}

/// `[JUNCTIONS]`: `id elevation (demand) (pattern)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Junction {
    pub id: String,
    /// ft or m
    pub elevation: f64,
    /// Base demand in the flow unit (default 0).
    pub base_demand: f64,
    /// Demand pattern; `None` uses `[OPTIONS] PATTERN` (or pattern `1` if it exists).
    pub pattern: Option<String>,
}

/// `[RESERVOIRS]`: `id head (pattern)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Reservoir {
    pub id: String,
    /// Total head, ft or m.
    pub head: f64,
    /// Head pattern (multiplies the head).
    pub pattern: Option<String>,
}

/// `[TANKS]`: `id elevation init_level min_level max_level diameter (min_volume) (volume_curve)
/// (overflow)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tank {
    pub id: String,
    /// Bottom elevation, ft or m.
    pub elevation: f64,
    /// Levels above the bottom, ft or m.
    pub initial_level: f64,
    pub minimum_level: f64,
    pub maximum_level: f64,
    /// ft or m
    pub diameter: f64,
    /// ft³ or m³ (default 0)
    pub minimum_volume: f64,
    /// Volume against level; `None` is a cylinder.
    pub volume_curve: Option<String>,
    /// May it overflow when full (default no)?
    pub overflow: bool,
}

/// A pipe's status in `[PIPES]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PipeStatus {
    #[default]
    Open,
    Closed,
    /// A check valve: flow only from node 1 to node 2.
    CheckValve,
}

/// `[PIPES]`: `id node1 node2 (length) (diameter) (roughness) (minor_loss) (status)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Pipe {
    pub id: String,
    pub node1: String,
    pub node2: String,
    /// ft or m (default 330 ft / 100 m)
    pub length: f64,
    /// in or mm (default 10 in / 254 mm)
    pub diameter: f64,
    /// Hazen–Williams C, Darcy–Weisbach ε (millifeet or mm) or Manning n, per `[OPTIONS]
    /// HEADLOSS` (default 130, 0.0005, 0.01).
    pub roughness: f64,
    /// K of h = K v²/2g (default 0).
    pub minor_loss: f64,
    pub status: PipeStatus,
}

/// How a pump's head or power is given.
#[derive(Debug, Clone, PartialEq)]
pub enum PumpCurve {
    /// `HEAD curve_id`: a head (ft or m) against flow curve.
    Head(String),
    /// `POWER value`: constant power, hp or kW.
    Power(f64),
}

/// `[PUMPS]`: `id node1 node2 KEYWORD value ...` with HEAD, POWER, SPEED, PATTERN.
#[derive(Debug, Clone, PartialEq)]
pub struct Pump {
    pub id: String,
    pub node1: String,
    pub node2: String,
    pub curve: PumpCurve,
    /// Relative speed (default 1).
    pub speed: f64,
    /// Speed pattern.
    pub pattern: Option<String>,
}

/// EPANET's valve types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValveKind {
    /// Pressure reducing: holds the downstream pressure.
    Prv,
    /// Pressure sustaining: holds the upstream pressure.
    Psv,
    /// Pressure breaker: a fixed head loss.
    Pbv,
    /// Flow control: limits the flow.
    Fcv,
    /// Throttle control: a minor-loss coefficient.
    Tcv,
    /// General purpose: head loss from a curve.
    Gpv,
    /// Positional control (EPANET 2.3): an opening in percent, loss from a curve.
    Pcv,
}

impl ValveKind {
    pub const ALL: [ValveKind; 7] = [
        ValveKind::Prv,
        ValveKind::Psv,
        ValveKind::Pbv,
        ValveKind::Fcv,
        ValveKind::Tcv,
        ValveKind::Gpv,
        ValveKind::Pcv,
    ];

    pub fn keyword(self) -> &'static str {
        match self {
            ValveKind::Prv => "PRV",
            ValveKind::Psv => "PSV",
            ValveKind::Pbv => "PBV",
            ValveKind::Fcv => "FCV",
            ValveKind::Tcv => "TCV",
            ValveKind::Gpv => "GPV",
            ValveKind::Pcv => "PCV",
        }
    }
}

/// `[VALVES]`: `id node1 node2 diameter type setting (minor_loss) (curve)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Valve {
    pub id: String,
    pub node1: String,
    pub node2: String,
    /// in or mm
    pub diameter: f64,
    pub kind: ValveKind,
    /// Pressure (PRV, PSV, PBV) in the pressure unit, flow (FCV) in the flow unit, K (TCV),
    /// percent open (PCV); 0 for a GPV, whose setting field is its curve.
    pub setting: f64,
    /// K of h = K v²/2g (default 0).
    pub minor_loss: f64,
    /// The head-loss curve of a GPV, the loss curve of a PCV.
    pub curve: Option<String>,
}

/// `[DEMANDS]`: `junction base_demand (pattern) (;category)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Demand {
    pub junction: String,
    /// In the flow unit.
    pub base_demand: f64,
    pub pattern: Option<String>,
    /// The demand category, from the line's comment.
    pub category: Option<String>,
}

/// `[PATTERNS]`: `id multiplier ...`, over as many lines as it takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Pattern {
    pub id: String,
    pub multipliers: Vec<f64>,
}

/// The type a `[CURVES]` line may name in its fourth field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CurveKind {
    Volume,
    Pump,
    Efficiency,
    Headloss,
    Generic,
    Valve,
}

impl CurveKind {
    pub const ALL: [CurveKind; 6] = [
        CurveKind::Volume,
        CurveKind::Pump,
        CurveKind::Efficiency,
        CurveKind::Headloss,
        CurveKind::Generic,
        CurveKind::Valve,
    ];

    pub fn keyword(self) -> &'static str {
        match self {
            CurveKind::Volume => "VOLUME",
            CurveKind::Pump => "PUMP",
            CurveKind::Efficiency => "EFFIC",
            CurveKind::Headloss => "HEADLOSS",
            CurveKind::Generic => "GENERIC",
            CurveKind::Valve => "VALVE",
        }
    }
}

/// `[CURVES]`: `id x y (type)`, one point a line.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub id: String,
    pub kind: Option<CurveKind>,
    /// (x, y) in the units of what the curve describes.
    pub points: Vec<(f64, f64)>,
}

/// `[EMITTERS]`: `junction coefficient` (flow unit per pressure unit^exponent).
#[derive(Debug, Clone, PartialEq)]
pub struct Emitter {
    pub junction: String,
    pub coefficient: f64,
}

/// An initial status or setting (`[STATUS]`) or a control's action.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkAction {
    Open,
    Closed,
    /// A pump's speed, a valve's setting (units as in [`Valve::setting`]), for a pipe 0 closes.
    Setting(f64),
}

/// `[STATUS]`: `link OPEN|CLOSED|setting`.
#[derive(Debug, Clone, PartialEq)]
pub struct Status {
    pub link: String,
    pub action: LinkAction,
}

/// When a simple control acts.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlCondition {
    /// `IF NODE id BELOW value`: a tank's level (ft or m) or a junction's pressure.
    NodeBelow { node: String, value: f64 },
    /// `IF NODE id ABOVE value`
    NodeAbove { node: String, value: f64 },
    /// `AT TIME t`: seconds from the start of the run.
    AtTime(i64),
    /// `AT CLOCKTIME t`: seconds after midnight (under one day).
    AtClockTime(i64),
}

/// `[CONTROLS]`: `LINK id action IF NODE id BELOW|ABOVE value` or `LINK id action AT TIME t`
/// or `... AT CLOCKTIME t`, optionally `DISABLED`.
#[derive(Debug, Clone, PartialEq)]
pub struct Control {
    pub link: String,
    pub action: LinkAction,
    pub condition: ControlCondition,
    pub enabled: bool,
}

/// A pump's `[ENERGY]` lines.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PumpEnergy {
    pub pump: String,
    /// Efficiency (%) against flow.
    pub efficiency_curve: Option<String>,
    pub price: Option<f64>,
    pub price_pattern: Option<String>,
}

/// `[ENERGY]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Energy {
    /// Pump efficiency (%) where a pump has no curve (default 75).
    pub global_efficiency: f64,
    pub global_price: f64,
    pub global_price_pattern: Option<String>,
    pub demand_charge: f64,
    pub pumps: Vec<PumpEnergy>,
}

impl Default for Energy {
    fn default() -> Energy {
        Energy {
            global_efficiency: 75.0,
            global_price: 0.0,
            global_price_pattern: None,
            demand_charge: 0.0,
            pumps: vec![],
        }
    }
}

/// `[OPTIONS] HEADLOSS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HeadlossFormula {
    /// Hazen–Williams (EPANET's default)
    #[default]
    HazenWilliams,
    /// Darcy–Weisbach
    DarcyWeisbach,
    /// Chezy–Manning
    ChezyManning,
}

impl HeadlossFormula {
    pub const ALL: [HeadlossFormula; 3] =
        [HeadlossFormula::HazenWilliams, HeadlossFormula::DarcyWeisbach, HeadlossFormula::ChezyManning];

    pub fn keyword(self) -> &'static str {
        match self {
            HeadlossFormula::HazenWilliams => "H-W",
            HeadlossFormula::DarcyWeisbach => "D-W",
            HeadlossFormula::ChezyManning => "C-M",
        }
    }

    /// EPANET's default pipe roughness for this formula.
    pub fn default_roughness(self) -> f64 {
        match self {
            HeadlossFormula::HazenWilliams => 130.0,
            HeadlossFormula::DarcyWeisbach => 0.0005,
            HeadlossFormula::ChezyManning => 0.01,
        }
    }
}

/// `[OPTIONS] UNBALANCED`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Unbalanced {
    #[default]
    Stop,
    /// Go on with this many more trials.
    Continue(i32),
}

/// `[OPTIONS] DEMAND MODEL`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DemandModel {
    /// Demand driven
    #[default]
    Dda,
    /// Pressure driven
    Pda,
}

/// `[OPTIONS]`: the hydraulic options, with EPANET's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub flow_units: FlowUnits,
    /// `None`: psi for US flow units, m for SI.
    pub pressure_units: Option<PressureUnits>,
    pub headloss: HeadlossFormula,
    pub specific_gravity: f64,
    /// Relative to water at 20 °C when > 1e-3, else the kinematic viscosity (ft²/s or m²/s).
    pub viscosity: f64,
    pub trials: i32,
    /// Convergence: total |ΔQ| / total Q, clipped to [1e-5, 0.1].
    pub accuracy: f64,
    pub unbalanced: Unbalanced,
    /// Default demand pattern id.
    pub default_pattern: Option<String>,
    pub demand_multiplier: f64,
    /// γ of q = C p^γ.
    pub emitter_exponent: f64,
    pub emitter_backflow: bool,
    pub demand_model: DemandModel,
    /// PDA pressures in the pressure unit; required ≥ minimum + 0.1.
    pub minimum_pressure: f64,
    pub required_pressure: f64,
    pub pressure_exponent: f64,
    pub check_frequency: i32,
    pub maximum_check: i32,
    pub damp_limit: f64,
    /// Extra convergence limits (0: not used); head in ft or m, flow in the flow unit.
    pub head_error: f64,
    pub flow_change: f64,
    /// EPANET's undocumented HTOL, QTOL, RQTOL.
    pub head_tolerance: f64,
    pub flow_tolerance: f64,
    pub resistance_tolerance: f64,
    /// Options that do not touch the hydraulics (QUALITY, DIFFUSIVITY, TOLERANCE, MAP, HYDRAULICS,
    /// SEGMENTS, VERIFY), verbatim.
    pub kept: Vec<String>,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            flow_units: FlowUnits::Gpm,
            pressure_units: None,
            headloss: HeadlossFormula::HazenWilliams,
            specific_gravity: 1.0,
            viscosity: 1.0,
            trials: 200,
            accuracy: 0.001,
            unbalanced: Unbalanced::Stop,
            default_pattern: None,
            demand_multiplier: 1.0,
            emitter_exponent: 0.5,
            emitter_backflow: true,
            demand_model: DemandModel::Dda,
            minimum_pressure: 0.0,
            required_pressure: MIN_PDA_PRESSURE_DIFFERENCE,
            pressure_exponent: 0.5,
            check_frequency: 2,
            maximum_check: 10,
            damp_limit: 0.0,
            head_error: 0.0,
            flow_change: 0.0,
            head_tolerance: 0.0005,
            flow_tolerance: 0.0001,
            resistance_tolerance: 1e-7,
            kept: vec![],
        }
    }
}

/// EPANET's least difference between PDA required and minimum pressure (MINPDIFF, psi or m).
pub const MIN_PDA_PRESSURE_DIFFERENCE: f64 = 0.1;

/// The range EPANET clips `ACCURACY` to.
pub const ACCURACY_RANGE: (f64, f64) = (1e-5, 1e-1);

impl Options {
    /// The unit system of the flow unit.
    pub fn system(&self) -> UnitSystem {
        self.flow_units.system()
    }

    /// The pressure unit in force: the given one or the unit system's default.
    pub fn pressure(&self) -> PressureUnits {
        self.pressure_units.unwrap_or(self.system().default_pressure())
    }
}

/// `[TIMES] STATISTIC`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Statistic {
    #[default]
    None,
    Average,
    Minimum,
    Maximum,
    Range,
}

impl Statistic {
    pub const ALL: [Statistic; 5] =
        [Statistic::None, Statistic::Average, Statistic::Minimum, Statistic::Maximum, Statistic::Range];

    pub fn keyword(self) -> &'static str {
        match self {
            Statistic::None => "NONE",
            Statistic::Average => "AVERAGE",
            Statistic::Minimum => "MINIMUM",
            Statistic::Maximum => "MAXIMUM",
            Statistic::Range => "RANGE",
        }
    }
}

/// `[TIMES]`, every time in whole seconds, with EPANET's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Times {
    /// 0: a single steady state.
    pub duration: i64,
    pub hydraulic_step: i64,
    /// 0: a tenth of the hydraulic step.
    pub quality_step: i64,
    /// 0: a tenth of the hydraulic step.
    pub rule_step: i64,
    pub pattern_step: i64,
    pub pattern_start: i64,
    pub report_step: i64,
    pub report_start: i64,
    /// Clock time of the start, seconds after midnight.
    pub start_clocktime: i64,
    pub statistic: Statistic,
}

impl Default for Times {
    fn default() -> Times {
        Times {
            duration: 0,
            hydraulic_step: 3600,
            quality_step: 0,
            rule_step: 0,
            pattern_step: 3600,
            pattern_start: 0,
            report_step: 3600,
            report_start: 0,
            start_clocktime: 0,
            statistic: Statistic::None,
        }
    }
}

/// `[COORDINATES]`: `node x y`.
#[derive(Debug, Clone, PartialEq)]
pub struct Coordinate {
    pub node: String,
    pub x: f64,
    pub y: f64,
}

/// `[VERTICES]`: `link x y`, in order along the link.
#[derive(Debug, Clone, PartialEq)]
pub struct Vertex {
    pub link: String,
    pub x: f64,
    pub y: f64,
}

/// What a `[TAGS]` line tags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TagObject {
    Node,
    Link,
}

/// `[TAGS]`: `NODE|LINK id tag`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tag {
    pub object: TagObject,
    pub id: String,
    pub tag: String,
}

/// A section fluidmas keeps verbatim: its lines, comments included, blank lines left out.
#[derive(Debug, Clone, PartialEq)]
pub struct KeptSection {
    pub section: Section,
    pub lines: Vec<String>,
}

/// A named warning: something in the file fluidmas reads but does not apply.
#[derive(Debug, Clone, PartialEq)]
pub struct InpWarning {
    pub section: Section,
    pub message: String,
}

impl std::fmt::Display for InpWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.section, self.message)
    }
}

impl InpFile {
    /// The warnings this file raises: each kept section with data in it, and energy prices.
    pub fn warnings(&self) -> Vec<InpWarning> {
        let mut warnings = Vec::new();
        for kept in &self.kept {
            let has_data = kept.lines.iter().any(|l| !super::lex::tokenize(l).0.is_empty());
            let reason = kept.section.kept_because();
            if let (true, Some(reason)) = (has_data, reason) {
                let warning = InpWarning { section: kept.section, message: reason.to_string() };
                if !warnings.contains(&warning) {
                    warnings.push(warning);
                }
            }
        }
        let e = &self.energy;
        let priced = e.global_price != 0.0
            || e.global_price_pattern.is_some()
            || e.demand_charge != 0.0
            || e.pumps.iter().any(|p| p.price.is_some() || p.price_pattern.is_some());
        if priced {
            warnings.push(InpWarning {
                section: Section::Energy,
                message: "energy prices and the demand charge are kept but not used; efficiencies are".to_string(),
            });
        }
        warnings
    }
}
