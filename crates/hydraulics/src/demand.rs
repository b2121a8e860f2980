//! Pressure-dependent outflows at junctions: emitters q = C p^γ and pressure-driven demand
//! (PDA). Each enters the GGA's node balance as a virtual link from the junction to a virtual
//! fixed head at the junction's elevation, linearised at every trial so that Newton keeps its
//! quadratic convergence: an emitter by its head loss h(q) and slope, as EPANET 2.2's
//! `emitterheadloss`; a PDA demand by d(p) and its slope dd/dp (EPANET 2.2 inverts it with
//! barrier functions instead, whose 1e9 slopes would leave a head residual of 1e-6 bar at
//! rounding — the solution is the same demand function).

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

    /// [`DemandModel::demand`] and its slope dd/dp (m³/h per bar): 0 where the demand is
    /// clipped (p ≤ p_min or p ≥ p_req) and under DDA; unbounded near p_min for e < 1.
    pub fn demand_and_slope(&self, full: f64, pressure: f64) -> (f64, f64) {
        match *self {
            DemandModel::PressureDriven { minimum_pressure, required_pressure, exponent } if full > 0.0 => {
                let range = required_pressure - minimum_pressure;
                let ratio = (pressure - minimum_pressure) / range;
                if ratio <= 0.0 {
                    (0.0, 0.0)
                } else if ratio >= 1.0 {
                    (full, 0.0)
                } else {
                    (full * ratio.powf(exponent), full * exponent * ratio.powf(exponent - 1.0) / range)
                }
            }
            _ => (self.demand(full, pressure), 0.0),
        }
    }
}

/// Smallest slope dh/dq of a virtual link's law (bar/(m³/h)), EPANET's `RQtol` role: below it
/// the law is taken as linear through zero.
const SLOPE_FLOOR: f64 = 1e-9;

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
    fn pda_slope_is_the_derivative_and_vanishes_where_clipped() {
        let m = pda();
        let (d, slope) = m.demand_and_slope(10.0, 1.0);
        assert!((d - 5.0).abs() < 1e-12);
        let eps = 1e-6;
        let numeric = (m.demand(10.0, 1.0 + eps) - m.demand(10.0, 1.0 - eps)) / (2.0 * eps);
        assert!((slope - numeric).abs() < 1e-6, "{slope} vs {numeric}");
        assert_eq!(m.demand_and_slope(10.0, 0.3), (0.0, 0.0));
        assert_eq!(m.demand_and_slope(10.0, 2.7), (10.0, 0.0));
        assert_eq!(DemandModel::DemandDriven.demand_and_slope(10.0, 0.3), (10.0, 0.0));
    }
}
