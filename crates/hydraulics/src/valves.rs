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
use crate::solver::LinkStatus;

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

    /// An EPANET valve of `kind` that, fully open, loses what a valve of flow coefficient `kv`
    /// (m³/h at 1 bar) does: k = 1/Kv² (bar/(m³/h)²), in a bore of 1 m with K = k / k(K = 1).
    pub fn with_open_kv(kind: EpanetValveKind, kv: f64) -> EpanetValve {
        const BORE: f64 = 1.0;
        let minor_loss = 1.0 / (kv * kv * minor_loss_coefficient(1.0, BORE));
        EpanetValve { kind, diameter: BORE, minor_loss }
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

/// EPANET's head tolerance of its status checks, 0.0005 ft, in bar.
pub const HEAD_TOLERANCE: f64 = 0.0005 * crate::friction::FOOT * crate::units::BAR_PER_METRE;

/// EPANET's flow tolerance of its status checks, 1e-4 cfs, in m³/h.
pub const FLOW_TOLERANCE: f64 =
    1e-4 * crate::friction::FOOT * crate::friction::FOOT * crate::friction::FOOT * crate::units::SECONDS_PER_HOUR;

/// The next status of an active-able PRV (EPANET 2.2's `prvstatus`) from `status`, its `flow`
/// (m³/h), the heads `h1` upstream and `h2` downstream and its head setting `hset` (bar), and
/// `open_loss` = k Q² of the open valve (bar). Active: closes on reverse flow, opens fully when
/// the upstream head less the open loss falls below the setting. Open: closes on reverse flow,
/// regulates once the downstream head reaches the setting. Closed: regulates when upstream is
/// above and downstream below the setting, opens when upstream is below it but above downstream.
pub fn prv_status(status: LinkStatus, flow: f64, h1: f64, h2: f64, hset: f64, open_loss: f64) -> LinkStatus {
    let (htol, reverse) = (HEAD_TOLERANCE, flow < -FLOW_TOLERANCE);
    match status {
        LinkStatus::Active if reverse => LinkStatus::Closed,
        LinkStatus::Active if h1 - open_loss < hset - htol => LinkStatus::Open,
        LinkStatus::Open if reverse => LinkStatus::Closed,
        LinkStatus::Open if h2 >= hset + htol => LinkStatus::Active,
        LinkStatus::Closed if h1 >= hset + htol && h2 < hset - htol => LinkStatus::Active,
        LinkStatus::Closed if h1 < hset - htol && h1 > h2 + htol => LinkStatus::Open,
        s => s,
    }
}

/// The next status of a PSV (EPANET 2.2's `psvstatus`), arguments as [`prv_status`], `hset`
/// the upstream head it holds. Active: closes on reverse flow, opens fully when the downstream
/// head plus the open loss exceeds the setting. Open: closes on reverse flow, regulates once the
/// upstream head falls below the setting. Closed: opens when downstream is above the setting
/// and below upstream, regulates when upstream is above the setting and above downstream.
pub fn psv_status(status: LinkStatus, flow: f64, h1: f64, h2: f64, hset: f64, open_loss: f64) -> LinkStatus {
    let (htol, reverse) = (HEAD_TOLERANCE, flow < -FLOW_TOLERANCE);
    match status {
        LinkStatus::Active if reverse => LinkStatus::Closed,
        LinkStatus::Active if h2 + open_loss > hset + htol => LinkStatus::Open,
        LinkStatus::Open if reverse => LinkStatus::Closed,
        LinkStatus::Open if h1 < hset - htol => LinkStatus::Active,
        LinkStatus::Closed if h2 > hset + htol && h1 > h2 + htol => LinkStatus::Open,
        LinkStatus::Closed if h1 >= hset + htol && h1 > h2 + htol => LinkStatus::Active,
        s => s,
    }
}

/// The next status of an FCV (EPANET 2.2's `fcvstatus`; its XFCV is `Open`): fully open when the
/// head falls across it the wrong way or the flow reverses; active again once the open valve
/// passes at least the setting; and open when an active valve's loss coefficient (h1 − h2)/Q²
/// would be below the open valve's `open_coefficient` k (bar/(m³/h)²).
pub fn fcv_status(status: LinkStatus, flow: f64, h1: f64, h2: f64, setting: f64, open_coefficient: f64) -> LinkStatus {
    if h1 - h2 < -HEAD_TOLERANCE || flow < -FLOW_TOLERANCE {
        LinkStatus::Open
    } else if status == LinkStatus::Open && flow >= setting {
        LinkStatus::Active
    } else if status == LinkStatus::Active && (h1 - h2) / (flow * flow) < open_coefficient {
        LinkStatus::Open
    } else {
        status
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prv_status_follows_epanet() {
        let hset = 5.0;
        // Active, upstream too low to hold: opens; reverse flow: closes.
        assert_eq!(prv_status(LinkStatus::Active, 10.0, 4.9, 4.8, hset, 0.0), LinkStatus::Open);
        assert_eq!(prv_status(LinkStatus::Active, -1.0, 9.0, 5.0, hset, 0.0), LinkStatus::Closed);
        assert_eq!(prv_status(LinkStatus::Active, 10.0, 9.0, 5.0, hset, 0.5), LinkStatus::Active);
        // Open, downstream above the setting: regulates.
        assert_eq!(prv_status(LinkStatus::Open, 10.0, 9.0, 5.1, hset, 0.0), LinkStatus::Active);
        // Closed: upstream above, downstream below → active; both below, falling → open.
        assert_eq!(prv_status(LinkStatus::Closed, 0.0, 9.0, 4.0, hset, 0.0), LinkStatus::Active);
        assert_eq!(prv_status(LinkStatus::Closed, 0.0, 4.5, 4.0, hset, 0.0), LinkStatus::Open);
        assert_eq!(prv_status(LinkStatus::Closed, 0.0, 4.0, 4.5, hset, 0.0), LinkStatus::Closed);
    }

    #[test]
    fn psv_and_fcv_status_follow_epanet() {
        let hset = 5.0;
        assert_eq!(psv_status(LinkStatus::Active, 10.0, 5.0, 4.9, hset, 0.2), LinkStatus::Open);
        assert_eq!(psv_status(LinkStatus::Open, 10.0, 4.8, 4.0, hset, 0.0), LinkStatus::Active);
        assert_eq!(psv_status(LinkStatus::Closed, 0.0, 6.0, 4.0, hset, 0.0), LinkStatus::Active);
        assert_eq!(psv_status(LinkStatus::Closed, 0.0, 7.0, 6.0, hset, 0.0), LinkStatus::Open);
        assert_eq!(fcv_status(LinkStatus::Active, 10.0, 4.0, 5.0, 10.0, 0.01), LinkStatus::Open, "head rises across");
        assert_eq!(fcv_status(LinkStatus::Open, 12.0, 6.0, 5.0, 10.0, 0.001), LinkStatus::Active);
        assert_eq!(fcv_status(LinkStatus::Active, 10.0, 5.5, 5.0, 10.0, 0.01), LinkStatus::Open, "below the open loss");
        assert!((FLOW_TOLERANCE - 0.010194).abs() < 1e-5 && (HEAD_TOLERANCE - 1.492e-5).abs() < 1e-8);
    }

    #[test]
    fn a_valve_made_for_an_open_kv_has_it() {
        for kv in [0.5, 3.0, 40.0] {
            let v = EpanetValve::with_open_kv(EpanetValveKind::FlowControl, kv);
            assert!((v.open_kv() - kv).abs() < 1e-12 * kv, "{kv}: {}", v.open_kv());
            // 1 m³/h through Kv loses 1/Kv² bar
            assert!((open_valve_law(v.open_loss(), 1.0).0 - 1.0 / (kv * kv)).abs() < 1e-12 / (kv * kv));
        }
    }
}
