//! EPANET's pump curves: how a pump's head curve is given (the paper's quadratic, an EPANET head
//! curve, or a constant power), how EPANET 2.2 fits a power function h = A − B Q^C to a 1- or
//! 3-point curve, and how a pump's speed n scales each by the affinity laws as EPANET applies
//! them (`pumpcoeff`). Electrical power from an efficiency curve or a constant efficiency.

use crate::curve::Curve;
use crate::error::ModelError;
use crate::friction::FOOT;
use crate::units::{BAR_PER_METRE, SECONDS_PER_HOUR};

/// How a pump's head rise is given.
#[derive(Debug, Clone, PartialEq)]
pub enum PumpHead {
    /// The paper's Eq. 1, Δp = α1 Q² + α2 Q n + α3 n², with the pump's `alpha`.
    Quadratic,
    /// An EPANET head curve at n = 1: points (Q m³/h, Δp bar). One point, or three starting at
    /// Q = 0, are fitted with a power function as EPANET does ([`PowerFunction::fit`]); any
    /// other curve is read piecewise linearly (its Δp must fall strictly).
    Curve(Curve),
    /// An EPANET constant-power pump (`POWER`): it adds the head that this power P (W) gives at
    /// its flow, Δp = P / Q at n = 1 (with EPANET's specific weight of water, see
    /// [`EPANET_SPECIFIC_WEIGHT`]), P n³ at speed n.
    ConstantPower(f64),
}

/// How a pump's electrical power is found.
#[derive(Debug, Clone, PartialEq)]
pub enum Efficiency {
    /// The paper's power polynomial with the pump's `beta` (and `p_min`).
    Polynomial,
    /// A constant wire-to-water efficiency η (%), EPANET's global `[ENERGY] GLOBAL EFFICIENCY`.
    Constant(f64),
    /// An EPANET efficiency curve η(Q) (Q m³/h, η %) at n = 1.
    Curve(Curve),
}

impl PumpHead {
    /// EPANET's design flow Q0 (m³/h) at n = 1, where its solver starts the pump (`Q0` of
    /// `validate.c`): a 1-point curve's flow, the middle point's of a 3-point curve from Q = 0,
    /// the mean of the first and last points' of any other curve, 1 cfs for a constant-power
    /// pump; `None` for the paper's quadratic.
    pub fn design_flow(&self) -> Option<f64> {
        match self {
            PumpHead::Quadratic => None,
            PumpHead::Curve(curve) => match curve.points.as_slice() {
                [] => None,
                [(q, _)] | [(0.0, _), (q, _), _] => Some(*q),
                [(first, _), .., (last, _)] => Some((first + last) / 2.0),
            },
            PumpHead::ConstantPower(_) => Some(FOOT.powi(3) * SECONDS_PER_HOUR),
        }
    }

    /// A rated electrical power (W) for an EPANET pump, which its description lacks (an agent's
    /// cost is normalised by it): the most the pump draws at the points of its head curve at
    /// n = 1, or its constant power over its best efficiency; 1 W where that gives nothing.
    pub fn rated_power(&self, efficiency: &Efficiency) -> f64 {
        let best = match efficiency {
            Efficiency::Polynomial => 1.0,
            Efficiency::Constant(e) => e / 100.0,
            Efficiency::Curve(c) => c.points.iter().map(|p| p.1).fold(1.0, f64::max) / 100.0,
        };
        let most = match self {
            PumpHead::Quadratic => 0.0,
            PumpHead::ConstantPower(p) => p / best.clamp(0.01, 1.0),
            PumpHead::Curve(c) => c
                .points
                .iter()
                .map(|&(q, h)| hydraulic_power(h.max(0.0), q.max(0.0), efficiency.at(q, 1.0).unwrap_or(best)))
                .fold(0.0, f64::max),
        };
        if most.is_finite() && most > 0.0 { most } else { 1.0 }
    }
}

/// The weight of a cubic metre of water (N/m³) that EPANET's constant-power and energy formulas
/// imply: 1 hp = 8.814 ft·cfs of water lifted, and 0.7457 kW per hp.
pub const EPANET_SPECIFIC_WEIGHT: f64 = 745.7 / (8.814 * FOOT * FOOT * FOOT * FOOT);

/// A power-function head curve Δp = A − B Q^C (bar, Q in m³/h) at n = 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PowerFunction {
    /// Shut-off head A (bar).
    pub shutoff: f64,
    /// B (bar/(m³/h)^C).
    pub coefficient: f64,
    /// C.
    pub exponent: f64,
}

impl PowerFunction {
    /// EPANET 2.2's fit (`pumpcurvepump`, `powerfuncpump`): a 1-point curve (q1, h1) is taken
    /// with shut-off head h0 = 1.33334 h1 and zero head at q2 = 2 q1; a 3-point curve
    /// (0, h0), (q1, h1), (q2, h2) as given. Then A = h0, C = ln((h0 − h2)/(h0 − h1)) / ln(q2/q1),
    /// B = (h0 − h1) / q1^C. `None` for any other curve (a table), or a curve EPANET rejects
    /// (error 227: heads not falling, C outside (0, 20]).
    pub fn fit(curve: &Curve) -> Option<PowerFunction> {
        let (h0, q1, h1, q2, h2) = match *curve.points.as_slice() {
            [(q1, h1)] => (1.33334 * h1, q1, h1, 2.0 * q1, 0.0),
            [(0.0, h0), (q1, h1), (q2, h2)] => (h0, q1, h1, q2, h2),
            _ => return None,
        };
        const TINY: f64 = 1e-6;
        if h0 < TINY || h0 - h1 < TINY || h1 - h2 < TINY || q1 < TINY || q2 - q1 < TINY {
            return None;
        }
        let exponent = ((h0 - h2) / (h0 - h1)).ln() / (q2 / q1).ln();
        if exponent <= 0.0 || exponent > 20.0 {
            return None;
        }
        Some(PowerFunction { shutoff: h0, coefficient: (h0 - h1) / q1.powf(exponent), exponent })
    }
}

/// A pump's head law, ready for the solver: the fit done once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeadLaw<'a> {
    Quadratic([f64; 3]),
    PowerFunction(PowerFunction),
    Table(&'a Curve),
    ConstantPower(f64),
}

impl<'a> HeadLaw<'a> {
    /// The law of head `head` (with the paper's coefficients `alpha` for
    /// [`PumpHead::Quadratic`]): a 1- or 3-point curve that fits a power function is one, any
    /// other curve a table.
    pub fn new(head: &'a PumpHead, alpha: [f64; 3]) -> Self {
        match head {
            PumpHead::Quadratic => HeadLaw::Quadratic(alpha),
            PumpHead::ConstantPower(p) => HeadLaw::ConstantPower(*p),
            PumpHead::Curve(curve) => PowerFunction::fit(curve).map_or(HeadLaw::Table(curve), HeadLaw::PowerFunction),
        }
    }

    /// Check head `head` of pump `component` as EPANET does (its errors 227 and 230): a curve's
    /// flows increase; a 1- or 3-point curve (from Q = 0) fits a power function, any other
    /// falls strictly; a constant power is > 0 (W).
    pub fn validate(head: &PumpHead, component: &str) -> Result<(), ModelError> {
        match head {
            PumpHead::Quadratic => Ok(()),
            PumpHead::ConstantPower(p) => {
                if p.is_finite() && *p > 0.0 {
                    Ok(())
                } else {
                    Err(ModelError::new(component, "power", format!("must be > 0 (W), got {p}")))
                }
            }
            PumpHead::Curve(curve) => {
                curve.validate(component, "head_curve")?;
                let points = &curve.points;
                let fitted = points.len() == 1 || (points.len() == 3 && points[0].0 == 0.0);
                let fits = PowerFunction::fit(curve).is_some();
                if (fitted && !fits) || (!fitted && points.windows(2).any(|w| w[1].1 >= w[0].1)) {
                    return Err(ModelError::new(
                        component,
                        "head_curve",
                        format!(
                            "curve '{}' is not a pump curve EPANET accepts (its error 227): a 1- or 3-point curve \
                             needs falling heads that fit h = A − B Q^C, a longer one strictly falling heads",
                            curve.id
                        ),
                    ));
                }
                Ok(())
            }
        }
    }

    /// Head rise Δp (bar) and its slope dΔp/dQ at flow `flow` ≥ 0 (m³/h) and speed n > 0, by
    /// the affinity laws as EPANET's `pumpcoeff` applies them: power function
    /// Δp = n² A − B n^(2−C) Q^C; a table segment Δp = n² h0 + n r Q (h0, r of the segment at
    /// Q/n); constant power Δp = P n³ / Q.
    pub fn head(&self, flow: f64, speed: f64) -> (f64, f64) {
        match *self {
            HeadLaw::Quadratic([a1, a2, a3]) => {
                (a1 * flow * flow + a2 * flow * speed + a3 * speed * speed, 2.0 * a1 * flow + a2 * speed)
            }
            HeadLaw::PowerFunction(f) => {
                // At Q = 0 the slope of Q^C is 0 (C > 1) or unbounded (C < 1): it is taken a
                // hair above zero, where it is finite.
                let q = flow.max(0.0);
                let b = f.coefficient * speed.powf(2.0 - f.exponent);
                let head = speed * speed * f.shutoff - b * q.powf(f.exponent);
                (head, -f.exponent * b * q.max(1e-12).powf(f.exponent - 1.0))
            }
            HeadLaw::Table(curve) => {
                let (intercept, slope) = curve.segment(flow / speed);
                (speed * speed * intercept + speed * slope * flow, speed * slope)
            }
            HeadLaw::ConstantPower(power) => {
                let k = constant_power_head(power) * speed.powi(3);
                let q = flow.max(f64::MIN_POSITIVE);
                (k / q, -k / (q * q))
            }
        }
    }

    /// Head at zero flow (bar) at speed n: what the pump can push against from rest (infinite
    /// for a constant-power pump).
    pub fn shutoff(&self, speed: f64) -> f64 {
        match *self {
            HeadLaw::Quadratic([_, _, a3]) => a3 * speed * speed,
            HeadLaw::PowerFunction(f) => f.shutoff * speed * speed,
            HeadLaw::Table(curve) => curve.segment(0.0).0 * speed * speed,
            HeadLaw::ConstantPower(_) => f64::INFINITY,
        }
    }
}

/// Δp Q (bar·m³/h) of a constant-power pump of power P (W), as EPANET has it:
/// h = P / (γ Q) with γ = [`EPANET_SPECIFIC_WEIGHT`].
fn constant_power_head(power: f64) -> f64 {
    power / EPANET_SPECIFIC_WEIGHT * SECONDS_PER_HOUR * BAR_PER_METRE
}

impl Efficiency {
    /// Wire-to-water efficiency (fraction) at flow `flow` (m³/h) and speed n, as EPANET's
    /// `getenergy`: the curve read at Q/n, corrected for speed by Sarbu and Borza,
    /// η = 100 − (100 − η₁) (1/n)^0.1, and held in [1, 100] %. `None` for the polynomial.
    pub fn at(&self, flow: f64, speed: f64) -> Option<f64> {
        let percent = match self {
            Efficiency::Polynomial => return None,
            Efficiency::Constant(e) => *e,
            Efficiency::Curve(c) => {
                let e = c.interpolate(flow.abs() / speed);
                100.0 - (100.0 - e) * (1.0 / speed).powf(0.1)
            }
        };
        Some(percent.clamp(1.0, 100.0) / 100.0)
    }
}

/// Electrical power (W) of a pump adding head `head` (bar) to flow `flow` (m³/h) at wire-to-water
/// efficiency η: P = γ h Q / η, with EPANET's specific weight γ so that figures agree with its
/// energy report.
pub fn hydraulic_power(head: f64, flow: f64, efficiency: f64) -> f64 {
    EPANET_SPECIFIC_WEIGHT * (head / BAR_PER_METRE) * (flow / SECONDS_PER_HOUR) / efficiency
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(points: &[(f64, f64)]) -> Curve {
        Curve { id: "c".into(), points: points.to_vec() }
    }

    #[test]
    fn one_point_curve_fits_as_epanet() {
        // (q1, h1) = (600, 150): h0 = 200.001, q2 = 1200, h2 = 0;
        // C = ln(h0 / (h0 − h1)) / ln 2, B = (h0 − h1) / 600^C.
        let f = PowerFunction::fit(&curve(&[(600.0, 150.0)])).unwrap();
        let h0: f64 = 1.33334 * 150.0;
        let c = (h0 / (h0 - 150.0)).ln() / 2f64.ln();
        assert!((f.shutoff - 200.001).abs() < 1e-9);
        assert!((f.exponent - c).abs() < 1e-12 && (f.exponent - 2.0).abs() < 1e-3, "C = {}", f.exponent);
        assert!((f.coefficient - (h0 - 150.0) / 600f64.powf(c)).abs() < 1e-15);
        let law = HeadLaw::PowerFunction(f);
        assert!((law.head(600.0, 1.0).0 - 150.0).abs() < 1e-9, "passes its design point");
        assert!(law.head(1200.0, 1.0).0.abs() < 1e-9, "and zero head at twice the flow");
    }

    #[test]
    fn three_point_curve_fits_as_epanet() {
        let f = PowerFunction::fit(&curve(&[(0.0, 104.0), (2000.0, 92.0), (4000.0, 63.0)])).unwrap();
        let c = ((104.0f64 - 63.0) / (104.0 - 92.0)).ln() / 2f64.ln();
        assert_eq!(f.shutoff, 104.0);
        assert!((f.exponent - c).abs() < 1e-12, "C = {} vs {c}", f.exponent);
        assert!((f.coefficient - 12.0 / 2000f64.powf(c)).abs() < 1e-15);
        let law = HeadLaw::PowerFunction(f);
        assert!((law.head(4000.0, 1.0).0 - 63.0).abs() < 1e-9);
        // Affinity: at speed n the curve passes (n Q, n² h).
        let n = 0.8;
        assert!((law.head(n * 2000.0, n).0 - n * n * 92.0).abs() < 1e-9);
    }

    #[test]
    fn curves_epanet_rejects_or_reads_as_tables() {
        assert_eq!(PowerFunction::fit(&curve(&[(1.0, 5.0), (2.0, 4.0), (3.0, 2.0)])), None, "no shut-off point");
        assert_eq!(PowerFunction::fit(&curve(&[(0.0, 5.0), (2.0, 6.0), (3.0, 2.0)])), None, "rising");
        let table = PumpHead::Curve(curve(&[(0.0, 10.0), (1.0, 9.0), (2.0, 7.0), (3.0, 4.0)]));
        assert!(HeadLaw::validate(&table, "p").is_ok());
        let law = HeadLaw::new(&table, [0.0; 3]);
        assert!(matches!(law, HeadLaw::Table(_)));
        // Segment 2..3 at n = 1: Δp = 13 − 3 Q; at n = 0.5 and Q = 1.25 (Q/n = 2.5): 0.25·13 − 0.5·3·1.25.
        assert_eq!(law.head(2.5, 1.0), (5.5, -3.0));
        assert_eq!(law.head(1.25, 0.5), (0.25 * 13.0 - 1.5 * 1.25, -1.5));
        let rising = PumpHead::Curve(curve(&[(0.0, 10.0), (1.0, 11.0), (2.0, 7.0), (3.0, 4.0)]));
        assert!(HeadLaw::validate(&rising, "p9").unwrap_err().to_string().contains("p9"));
        let unfit = PumpHead::Curve(curve(&[(0.0, 5.0), (2.0, 6.0), (3.0, 2.0)]));
        assert_eq!(HeadLaw::validate(&unfit, "p").unwrap_err().field, "head_curve");
    }

    #[test]
    fn constant_power_adds_power_over_flow() {
        // 10 kW at 36 m³/h (0.01 m³/s): h = P / (γ Q) = 10000 / (γ 0.01) ≈ 102.0 m.
        let law = HeadLaw::ConstantPower(10_000.0);
        let (dp, slope) = law.head(36.0, 1.0);
        let h = dp / BAR_PER_METRE;
        assert!((h - 10_000.0 / (EPANET_SPECIFIC_WEIGHT * 0.01)).abs() < 1e-9 && (h - 102.0).abs() < 0.1, "{h}");
        assert!((slope + dp / 36.0).abs() < 1e-12);
        assert!((law.head(36.0, 0.5).0 - dp / 8.0).abs() < 1e-12, "P n³");
        assert!((EPANET_SPECIFIC_WEIGHT - 9802.5).abs() < 0.5, "{EPANET_SPECIFIC_WEIGHT}");
    }

    #[test]
    fn efficiency_from_a_curve_with_the_speed_correction() {
        let e = Efficiency::Curve(curve(&[(0.0, 50.0), (10.0, 80.0)]));
        assert!((e.at(5.0, 1.0).unwrap() - 0.65).abs() < 1e-12);
        // n = 0.5: read at Q/n = 10 → 80 %, then 100 − 20 · 2^0.1.
        assert!((e.at(5.0, 0.5).unwrap() - (100.0 - 20.0 * 2f64.powf(0.1)) / 100.0).abs() < 1e-12);
        assert_eq!(Efficiency::Constant(75.0).at(3.0, 1.0), Some(0.75));
        assert_eq!(Efficiency::Polynomial.at(3.0, 1.0), None);
        // 10 m at 36 m³/h and 75 %: γ · 10 · 0.01 / 0.75 ≈ 1307 W.
        let p = hydraulic_power(10.0 * BAR_PER_METRE, 36.0, 0.75);
        assert!((p - EPANET_SPECIFIC_WEIGHT * 0.1 / 0.75).abs() < 1e-9);
    }
}
