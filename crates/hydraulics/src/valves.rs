//! EPANET's valves: what each does with its setting, and how a caller fixes a link's status.
//!
//! A [`crate::Valve`] is either the paper's control valve (its setting is the opening v) or one
//! of EPANET's six kinds, each with a diameter, a minor-loss coefficient K for the fully open
//! valve, and a setting in the kind's own unit:
//!
//! | kind | setting | active, it holds |
//! | --- | --- | --- |
//! | PRV | pressure (bar) | the downstream pressure at the setting |
//! | PSV | pressure (bar) | the upstream pressure at the setting |
//! | PBV | head loss (bar) | the head loss across it at the setting |
//! | FCV | flow (m³/h) | the flow at the setting |
//! | TCV | loss coefficient K | a minor loss K v²/2g (v in the valve's bore) |
//! | GPV | — | the head loss of its curve at its flow |

use crate::curve::Curve;
use crate::friction::{from_us_units, minor_loss_coefficient};

/// The linear resistance (bar/(m³/h)) of an open valve without a minor loss: EPANET's CSMALL,
/// 1e-6 ft/cfs.
pub fn open_valve_resistance() -> f64 {
    from_us_units(1e-6, 1.0)
}

/// Head loss (bar) and slope of a fully open EPANET valve of open-loss coefficient `loss`
/// (bar/(m³/h)², [`EpanetValve::open_loss`]) at `flow` (m³/h): h = k Q|Q|, or EPANET's tiny
/// linear resistance for k = 0 (`valvecoeff`).
pub fn open_valve_law(loss: f64, flow: f64) -> (f64, f64) {
    if loss > 0.0 {
        (loss * flow * flow.abs(), 2.0 * loss * flow.abs())
    } else {
        let r = open_valve_resistance();
        (r * flow, r)
    }
}

/// What a valve does with its setting.
#[derive(Debug, Clone, PartialEq)]
pub enum ValveFunction {
    /// The paper's control valve: the setting is its opening v, Kv(v) from `kvs` and the
    /// characteristic.
    Control,
    /// One of EPANET's valves.
    Epanet(EpanetValve),
}

/// An EPANET valve: its kind, bore and open-valve minor loss.
#[derive(Debug, Clone, PartialEq)]
pub struct EpanetValve {
    pub kind: EpanetValveKind,
    /// Diameter d (m).
    pub diameter: f64,
    /// Minor-loss coefficient K of the open valve (dimensionless): h = K v²/2g. With K = 0 an
    /// open valve is a tiny linear resistance, as in EPANET.
    pub minor_loss: f64,
}

/// EPANET's six valve kinds.
#[derive(Debug, Clone, PartialEq)]
pub enum EpanetValveKind {
    /// PRV: holds the downstream pressure at its setting (bar).
    PressureReducing,
    /// PSV: holds the upstream pressure at its setting (bar).
    PressureSustaining,
    /// PBV: a head loss equal to its setting (bar).
    PressureBreaker,
    /// FCV: limits the flow to its setting (m³/h).
    FlowControl,
    /// TCV: a minor loss whose coefficient K is its setting.
    Throttle,
    /// GPV: the head loss of its curve (Q m³/h, h bar) at its flow.
    GeneralPurpose(Curve),
}

impl EpanetValveKind {
    /// EPANET's three-letter name.
    pub fn code(&self) -> &'static str {
        match self {
            EpanetValveKind::PressureReducing => "PRV",
            EpanetValveKind::PressureSustaining => "PSV",
            EpanetValveKind::PressureBreaker => "PBV",
            EpanetValveKind::FlowControl => "FCV",
            EpanetValveKind::Throttle => "TCV",
            EpanetValveKind::GeneralPurpose(_) => "GPV",
        }
    }
}

impl EpanetValve {
    /// Open-valve minor-loss coefficient k (bar/(m³/h)²): h = k Q|Q|.
    pub fn open_loss(&self) -> f64 {
        minor_loss_coefficient(self.minor_loss, self.diameter)
    }

    /// The Kv (m³/h at 1 bar) of the fully open valve, Kv = 1/√k; infinite for K = 0. This is
    /// the `kvs` that [`crate::Valve::epanet`] gives the valve.
    pub fn open_kv(&self) -> f64 {
        let k = self.open_loss();
        if k > 0.0 { 1.0 / k.sqrt() } else { f64::INFINITY }
    }
}

/// A link's status as a control, the `[STATUS]` section or a caller fixes it for a solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ControlStatus {
    /// Nothing fixed: the link follows its law and setting (an EPANET valve regulates, a pump
    /// runs at its speed, a check valve checks). The default.
    #[default]
    Active,
    /// Fixed open: an EPANET valve passes as a fully open valve (its minor loss); for a pipe or
    /// pump the same as `Active`.
    Open,
    /// Fixed closed: no flow, whatever the setting.
    Closed,
}

impl ControlStatus {
    pub fn name(self) -> &'static str {
        match self {
            ControlStatus::Active => "active",
            ControlStatus::Open => "open",
            ControlStatus::Closed => "closed",
        }
    }
}
