//! Pressure-dependent outflows at junctions, as EPANET 2.2 models them: emitters q = C p^γ and
//! pressure-driven demand (PDA). Both are virtual links from the junction to a virtual fixed
//! head, the emitter's at the junction's elevation, the demand's at elevation + p_min, each
//! with its own head loss h(q) and slope, so that they enter the GGA's node balance like any
//! link and Newton keeps its quadratic convergence.

/// How a junction's demand depends on its pressure.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum DemandModel {
    /// Demand-driven (EPANET's DDA, the default): the full demand is drawn whatever the pressure.
    #[default]
    DemandDriven,
    /// Pressure-driven (PDA): d = D ((p − p_min)/(p_req − p_min))^e, clipped to [0, D].
    PressureDriven {
        /// p_min (bar): no demand at or below it.
        minimum_pressure: f64,
        /// p_req (bar): the full demand from it on; p_req > p_min.
        required_pressure: f64,
        /// e (EPANET's default 0.5).
        exponent: f64,
    },
}

impl DemandModel {
    /// The demand (m³/h) a junction of full demand D draws at pressure p (bar): D under DDA;
    /// under PDA D ((p − p_min)/(p_req − p_min))^e clipped to [0, D] (0 for D ≤ 0 below p_min).
    pub fn demand(&self, full: f64, pressure: f64) -> f64 {
        match *self {
            DemandModel::DemandDriven => full,
            DemandModel::PressureDriven { minimum_pressure, required_pressure, exponent } => {
                if full <= 0.0 {
                    return full;
                }
                let ratio = (pressure - minimum_pressure) / (required_pressure - minimum_pressure);
                full * ratio.clamp(0.0, 1.0).powf(exponent)
            }
        }
    }
}

/// Smallest slope dh/dq of a virtual link's law (bar/(m³/h)), EPANET's `RQtol` role: below it
/// the law is taken as linear through zero.
const SLOPE_FLOOR: f64 = 1e-9;

/// Steepness of the barriers that hold a PDA demand in [0, D] (bar/(m³/h)), EPANET's
/// `addlowerbarrier` / `addupperbarrier` (1e9 ft/cfs there).
const BARRIER: f64 = 1e9;

/// The head loss h (bar) and slope of an emitter's virtual link carrying `flow` q (m³/h) for
/// coefficient C (m³/h per bar^γ) and exponent γ: h = (|q|/C)^(1/γ) sign(q), the inverse of
/// q = C p^γ; EPANET's `emitterheadloss` (backflow allowed, as EPANET's default).
pub fn emitter_head_loss(flow: f64, coefficient: f64, exponent: f64) -> (f64, f64) {
    let n = 1.0 / exponent;
    let k = coefficient.powf(-n);
    let slope = n * k * flow.abs().powf(n - 1.0);
    if slope < SLOPE_FLOOR {
        let slope = SLOPE_FLOOR / n;
        return (slope * flow, slope);
    }
    (slope * flow / n, slope)
}

/// The head loss h (bar) above p_min and slope of a PDA demand's virtual link delivering `flow`
/// d (m³/h) of a full demand D > 0: h = (p_req − p_min)(d/D)^(1/e), with EPANET's barriers that
/// keep d in [0, D] (`demandheadloss`).
pub fn demand_head_loss(flow: f64, full: f64, pressure_range: f64, exponent: f64) -> (f64, f64) {
    let n = 1.0 / exponent;
    let r = flow.abs() / full;
    let mut slope = n * pressure_range * r.powf(n - 1.0) / full;
    let mut head = slope * flow / n;
    // Lower barrier at d = 0, upper at d = D: smooth ramps of slope BARRIER beyond them.
    for (dq, side) in [(flow, -1.0), (flow - full, 1.0)] {
        let a = BARRIER * dq;
        let b = (a * a + 1e-6).sqrt();
        head += (a + side * b) / 2.0;
        slope += BARRIER / 2.0 * (1.0 + side * a / b);
    }
    (head, slope)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emitter_flow_at_a_known_pressure() {
        // C = 2 m³/h/bar^0.5 at p = 2.25 bar: q = 2 · 1.5 = 3 m³/h, so h(3) = 2.25 bar.
        let (h, g) = emitter_head_loss(3.0, 2.0, 0.5);
        assert!((h - 2.25).abs() < 1e-12, "{h}");
        assert!((g - 2.0 * 2.25 / 3.0).abs() < 1e-12, "dh/dq = (1/γ) h / q");
        let (h, _) = emitter_head_loss(-3.0, 2.0, 0.5);
        assert!((h + 2.25).abs() < 1e-12, "backflow mirrors");
    }

    fn pda() -> DemandModel {
        DemandModel::PressureDriven { minimum_pressure: 0.5, required_pressure: 2.5, exponent: 0.5 }
    }

    #[test]
    fn pda_below_between_and_above() {
        let m = pda();
        assert_eq!(m.demand(10.0, 0.2), 0.0, "below p_min");
        assert_eq!(m.demand(10.0, 3.0), 10.0, "above p_req");
        // p = 1 bar: 10 · (0.5/2)^0.5 = 5.
        assert!((m.demand(10.0, 1.0) - 5.0).abs() < 1e-12);
        assert_eq!(DemandModel::DemandDriven.demand(10.0, -5.0), 10.0);
    }

    #[test]
    fn pda_virtual_link_inverts_the_demand_function() {
        // Between p_min and p_req the barriers vanish: h(d) = 2 (d/10)^2 above p_min.
        let (h, g) = demand_head_loss(5.0, 10.0, 2.0, 0.5);
        assert!((h - 0.5).abs() < 1e-9, "h = {h}: p = p_min + 0.5 = 1 bar gives d = 5");
        assert!((g - 2.0 * 2.0 * 0.5 / 10.0).abs() < 1e-6, "{g}");
        // Beyond D the upper barrier makes h climb steeply; below 0 the lower one drops it.
        assert!(demand_head_loss(10.001, 10.0, 2.0, 0.5).0 > 1e5);
        assert!(demand_head_loss(-0.001, 10.0, 2.0, 0.5).0 < -1e5);
    }
}
