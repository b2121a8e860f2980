//! How each link enters one trial of the GGA (EPANET's `headlosscoeffs` and `valvecoeffs`):
//! its law's head loss and slope at the present flow, or — for an EPANET valve that regulates —
//! the coefficients that make it hold a head, a flow or a head loss.

use crate::components::LinkLaw;
use crate::friction::{from_us_units, minor_loss_coefficient};
use crate::network::{HydraulicOptions, Link, LinkKind};
use crate::pump_curve::PumpHead;
use crate::solver::LinkStatus;
use crate::units::BAR_PER_METRE;
use crate::valves::{EpanetValve, EpanetValveKind, ValveFunction, open_valve_law};

/// Conductance (m³/h per bar) of an active FCV between its ends, EPANET's 1/CBIG role: it keeps
/// the two sides of the valve in one system while the flow stays at the setting.
pub const FCV_CONDUCTANCE: f64 = 1e-10;

/// Slope (bar/(m³/h)) of an active PBV's law h = setting: flat, but steep enough that its
/// conductance 1/slope leaves the mass balance exact to rounding (EPANET's CBIG role).
pub const PBV_SLOPE: f64 = 1e-4;

/// Weight (m³/h per bar) with which an active PRV (PSV) holds its downstream (upstream) head.
pub const HOLD_WEIGHT: f64 = 1e10;

/// Conductance (m³/h per bar) of a closed link in EPANET (`hydcoeffs.c`): a linear resistance
/// of CBIG = 1e8 ft per ft³/s, so Q = ΔH / 1e8 ft³/s with ΔH in ft; 3.41e-5 m³/h per bar.
pub fn epanet_closed_conductance() -> f64 {
    1.0 / from_us_units(1e8, 1.0)
}

/// Which end of a valve holds its head.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    From,
    To,
}

/// How one link enters a trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Coefficients {
    /// A head-loss law h(Q) with its slope: conductance 1/max(slope, floor), Newton's step.
    Law(LinkLaw),
    /// Q' = constant + conductance · (H_from − H_to) exactly (an active FCV).
    Linear { conductance: f64, constant: f64 },
    /// No flow.
    Closed,
    /// An active PRV (`To`) or PSV (`From`): that end's head is held at `head` (bar) and the
    /// valve passes what balances that node.
    Holds { end: End, head: f64 },
}

/// The coefficients of `link` at flow `flow` (m³/h) for its actual `setting` and status, with
/// the network's `options`; `elevations` gives the heights of its ends (m), asked only of an
/// EPANET valve.
#[inline]
pub fn link_coefficients(
    link: &Link,
    options: &HydraulicOptions,
    setting: f64,
    flow: f64,
    status: LinkStatus,
    elevations: impl Fn() -> (f64, f64),
) -> Coefficients {
    if status == LinkStatus::Closed {
        return Coefficients::Closed;
    }
    let law = |(head_loss, slope): (f64, f64)| Coefficients::Law(LinkLaw { head_loss, slope });
    match &link.kind {
        LinkKind::Pipe(p) | LinkKind::CheckValve(p) => law(p.head_loss_at(flow, options.viscosity)),
        LinkKind::Pump(p) if p.head == PumpHead::Quadratic => {
            law((-p.pump_head(flow, setting), -p.pump_head_slope(flow, setting)))
        }
        // An EPANET pump at speed 0 is closed (EPANET's pumpcoeff).
        LinkKind::Pump(_) if setting <= 0.0 => Coefficients::Closed,
        LinkKind::Pump(p) => {
            let (head, slope) = p.head_law().head(flow, setting);
            law((-head, -slope))
        }
        LinkKind::Valve(v) => match &v.function {
            ValveFunction::Control => match v.valve_resistance(setting) {
                Some(l) => law((l * flow * flow.abs(), 2.0 * l * flow.abs())),
                None => Coefficients::Closed,
            },
            ValveFunction::Epanet(e) => epanet_valve(e, setting, flow, status, elevations()),
        },
    }
}

/// An EPANET valve's coefficients (`valvecoeff`, `prvcoeff`, `psvcoeff`, `fcvcoeff`,
/// `pbvcoeff`, `tcvcoeff`, `gpvcoeff`): open, it is its minor loss; active, it regulates.
fn epanet_valve(e: &EpanetValve, setting: f64, flow: f64, status: LinkStatus, (z1, z2): (f64, f64)) -> Coefficients {
    let open = Coefficients::Law(open_law(e.open_loss(), flow));
    let active = status == LinkStatus::Active;
    match &e.kind {
        EpanetValveKind::PressureReducing if active => {
            Coefficients::Holds { end: End::To, head: z2 * BAR_PER_METRE + setting }
        }
        EpanetValveKind::PressureSustaining if active => {
            Coefficients::Holds { end: End::From, head: z1 * BAR_PER_METRE + setting }
        }
        EpanetValveKind::FlowControl if active => {
            Coefficients::Linear { conductance: FCV_CONDUCTANCE, constant: setting }
        }
        EpanetValveKind::PressureReducing
        | EpanetValveKind::PressureSustaining
        | EpanetValveKind::FlowControl
        | EpanetValveKind::PressureBreaker
        | EpanetValveKind::Throttle
            if !active =>
        {
            open
        }
        EpanetValveKind::PressureReducing | EpanetValveKind::PressureSustaining | EpanetValveKind::FlowControl => open,
        EpanetValveKind::PressureBreaker => {
            // Open where the setting is 0 or the open valve alone loses more than it; else a
            // head loss of the setting whatever the flow.
            if setting == 0.0 || e.open_loss() * flow * flow > setting {
                open
            } else {
                Coefficients::Law(LinkLaw { head_loss: setting, slope: PBV_SLOPE })
            }
        }
        EpanetValveKind::Throttle => Coefficients::Law(open_law(minor_loss_coefficient(setting, e.diameter), flow)),
        EpanetValveKind::GeneralPurpose(curve) => {
            // The segment of the curve at |Q|, its slope kept positive (EPANET's TINY).
            const TINY: f64 = 1e-6;
            let q = flow.abs().max(TINY);
            let (intercept, slope) = curve.segment(q);
            let slope = slope.max(TINY);
            let sign = if flow < 0.0 { -1.0 } else { 1.0 };
            Coefficients::Law(LinkLaw { head_loss: (intercept + slope * q) * sign, slope })
        }
    }
}

fn open_law(loss: f64, flow: f64) -> LinkLaw {
    let (head_loss, slope) = open_valve_law(loss, flow);
    LinkLaw { head_loss, slope }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::Valve;
    use crate::curve::Curve;
    use crate::valves::ControlStatus;

    fn valve(kind: EpanetValveKind) -> Link {
        let v = Valve::epanet(EpanetValve { kind, diameter: 0.2, minor_loss: 1.0 });
        Link {
            id: "v".into(),
            from: 0,
            to: 1,
            kind: LinkKind::Valve(v),
            initial_setting: 0.0,
            initial_status: ControlStatus::Active,
            one_way: false,
        }
    }

    fn of(link: &Link, setting: f64, flow: f64, status: LinkStatus) -> Coefficients {
        link_coefficients(link, &HydraulicOptions::default(), setting, flow, status, || (10.0, 5.0))
    }

    #[test]
    fn epanet_closes_a_link_with_a_resistance_of_1e8_ft_per_cfs() {
        // 1 ft of head drives 1e-8 ft³/s = 1.0194e-6 m³/h; 1 ft is 0.029891 bar.
        let per_foot = 1e-8 * 0.3048_f64.powi(3) * 3600.0;
        let foot = 0.3048 * BAR_PER_METRE;
        assert!((epanet_closed_conductance() * foot / per_foot - 1.0).abs() < 1e-12);
        assert!((epanet_closed_conductance() - 3.41e-5).abs() < 1e-7, "{}", epanet_closed_conductance());
    }

    #[test]
    fn an_active_prv_holds_its_downstream_head_and_a_psv_its_upstream() {
        let prv = valve(EpanetValveKind::PressureReducing);
        assert_eq!(
            of(&prv, 2.0, 30.0, LinkStatus::Active),
            Coefficients::Holds { end: End::To, head: 5.0 * BAR_PER_METRE + 2.0 }
        );
        assert!(matches!(of(&prv, 2.0, 30.0, LinkStatus::Open), Coefficients::Law(_)));
        assert_eq!(of(&prv, 2.0, 30.0, LinkStatus::Closed), Coefficients::Closed);
        let psv = valve(EpanetValveKind::PressureSustaining);
        assert_eq!(
            of(&psv, 1.5, 30.0, LinkStatus::Active),
            Coefficients::Holds { end: End::From, head: 10.0 * BAR_PER_METRE + 1.5 }
        );
    }

    #[test]
    fn fcv_pbv_tcv_and_gpv_laws() {
        let fcv = valve(EpanetValveKind::FlowControl);
        assert_eq!(
            of(&fcv, 40.0, 12.0, LinkStatus::Active),
            Coefficients::Linear { conductance: FCV_CONDUCTANCE, constant: 40.0 }
        );
        let pbv = valve(EpanetValveKind::PressureBreaker);
        let holding = Coefficients::Law(LinkLaw { head_loss: 0.5, slope: PBV_SLOPE });
        assert_eq!(of(&pbv, 0.5, 10.0, LinkStatus::Active), holding);
        let open_loss = minor_loss_coefficient(1.0, 0.2) * 100.0;
        let Coefficients::Law(l) = of(&pbv, 0.5, 10.0, LinkStatus::Open) else { panic!("a law") };
        assert!((l.head_loss - open_loss).abs() < 1e-15, "fixed open: its minor loss K = 1");
        // A TCV of setting K loses K v²/2g in its bore.
        let tcv = valve(EpanetValveKind::Throttle);
        let Coefficients::Law(l) = of(&tcv, 4.0, 30.0, LinkStatus::Active) else { panic!("a law") };
        assert!((l.head_loss - minor_loss_coefficient(4.0, 0.2) * 900.0).abs() < 1e-15);
        let Coefficients::Law(l) = of(&tcv, 4.0, 30.0, LinkStatus::Open) else { panic!("a law") };
        assert!((l.head_loss - minor_loss_coefficient(1.0, 0.2) * 900.0).abs() < 1e-15, "fixed open");
        let gpv = valve(EpanetValveKind::GeneralPurpose(Curve {
            id: "g".into(),
            points: vec![(0.0, 0.1), (50.0, 0.6), (100.0, 2.1)],
        }));
        let Coefficients::Law(l) = of(&gpv, 0.0, 75.0, LinkStatus::Open) else { panic!("a law") };
        assert!((l.head_loss - 1.35).abs() < 1e-12 && (l.slope - 0.03).abs() < 1e-15, "{l:?}");
        let Coefficients::Law(l) = of(&gpv, 0.0, -25.0, LinkStatus::Open) else { panic!("a law") };
        assert!((l.head_loss + 0.35).abs() < 1e-12, "odd in Q: {l:?}");
    }
}
