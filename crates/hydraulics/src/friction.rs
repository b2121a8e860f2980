//! Pipe friction as EPANET computes it: a pipe described by its length, diameter, roughness and
//! minor-loss coefficient (a [`Conduit`]) gets the head-loss law of its formula — Hazen–Williams,
//! Darcy–Weisbach (friction factor by Hagen–Poiseuille, Dunlop's transition polynomial and
//! Swamee–Jain, as EPANET 2.2) or Chezy–Manning — plus the minor loss h_m = K v²/2g.
//!
//! EPANET works in US units internally (ft, cfs) with its own constants (4.727, 32.2 ft/s²,
//! 0.02517, 1.49). Each coefficient here is EPANET's, converted exactly to the model's units
//! (bar, m³/h), so that the heads agree with EPANET's to rounding.

use crate::units::{BAR_PER_METRE, SECONDS_PER_HOUR};

/// One foot in metres (EPANET's `MperFT`).
pub const FOOT: f64 = 0.3048;

/// EPANET's default kinematic viscosity of water, 1.1e-5 ft²/s, in m²/s.
pub const WATER_VISCOSITY: f64 = 1.1e-5 * FOOT * FOOT;

/// The Hazen–Williams flow exponent.
pub const HAZEN_WILLIAMS_EXPONENT: f64 = 1.852;

/// A pipe's roughness, which also names its head-loss formula.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Roughness {
    /// Hazen–Williams C (dimensionless): h = 10.67 L Q^1.852 / (C^1.852 d^4.871) (SI).
    HazenWilliams(f64),
    /// Darcy–Weisbach absolute roughness ε (mm): h = f(Re, ε/d) L/d v²/2g.
    DarcyWeisbach(f64),
    /// Chezy–Manning n (s/m^⅓): h = 10.29 n² L Q² / d^5.33 (SI).
    ChezyManning(f64),
}

impl Roughness {
    /// The number itself (C, ε in mm or n).
    pub fn value(self) -> f64 {
        match self {
            Roughness::HazenWilliams(x) | Roughness::DarcyWeisbach(x) | Roughness::ChezyManning(x) => x,
        }
    }

    /// The formula's name as EPANET's `HEADLOSS` option spells it.
    pub fn formula(self) -> &'static str {
        match self {
            Roughness::HazenWilliams(_) => "H-W",
            Roughness::DarcyWeisbach(_) => "D-W",
            Roughness::ChezyManning(_) => "C-M",
        }
    }
}

/// A pipe as EPANET describes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conduit {
    /// Length L (m).
    pub length: f64,
    /// Inner diameter d (m).
    pub diameter: f64,
    pub roughness: Roughness,
    /// Minor-loss coefficient K (dimensionless): h_m = K v²/2g.
    pub minor_loss: f64,
}

/// Head loss (bar) of a US-unit law h = r Q^m (ft, cfs) as a model coefficient (bar/(m³/h)^m).
pub(crate) fn from_us_units(r_ft: f64, exponent: f64) -> f64 {
    let cfs_per_m3h = 1.0 / (SECONDS_PER_HOUR * FOOT.powi(3));
    BAR_PER_METRE * FOOT * r_ft * cfs_per_m3h.powf(exponent)
}

/// Minor-loss coefficient of a coefficient K in a bore of diameter d (m): h_m = k Q|Q| with
/// k = 0.02517 K / d⁴ in ft and cfs (EPANET's 8/(π² g)), in bar/(m³/h)². Also the loss of a
/// TCV whose setting is K.
pub fn minor_loss_coefficient(k: f64, diameter: f64) -> f64 {
    from_us_units(0.02517 * k / (diameter / FOOT).powi(4), 2.0)
}

impl Conduit {
    /// The friction law's coefficient and exponent: h = l |Q|^m (H-W, C-M), or the D-W factor
    /// l with h = f l Q|Q| (l = L / (2 g d A²)). In bar and m³/h.
    pub fn resistance(&self) -> (f64, f64) {
        let (l, d) = (self.length / FOOT, self.diameter / FOOT);
        match self.roughness {
            Roughness::HazenWilliams(c) => {
                let m = HAZEN_WILLIAMS_EXPONENT;
                (from_us_units(4.727 * l / c.powf(m) / d.powf(4.871), m), m)
            }
            Roughness::DarcyWeisbach(_) => {
                let area = std::f64::consts::PI * d * d / 4.0;
                (from_us_units(l / 2.0 / 32.2 / d / (area * area), 2.0), 2.0)
            }
            Roughness::ChezyManning(n) => {
                let r = (4.0 * n / (1.49 * std::f64::consts::PI * d * d)).powi(2) * (d / 4.0).powf(-1.333) * l;
                (from_us_units(r, 2.0), 2.0)
            }
        }
    }

    /// Minor-loss coefficient k = K 8/(π² g d⁴) (bar/(m³/h)²): h_m = k Q|Q|.
    pub fn minor_loss_coefficient(&self) -> f64 {
        minor_loss_coefficient(self.minor_loss, self.diameter)
    }

    /// Cross-section A = π d²/4 (m²).
    pub fn area(&self) -> f64 {
        std::f64::consts::PI * self.diameter * self.diameter / 4.0
    }

    /// Head loss h (bar) and slope dh/dQ (bar/(m³/h)) at flow `flow` (m³/h) of the D-W law,
    /// l = [`Conduit::resistance`], for kinematic viscosity `viscosity` (m²/s), minor loss
    /// included. Laminar (Re ≤ 2000): h = (64/Re) l Q|Q| = 16π ν d l Q (in m³/s), linear in Q.
    pub fn darcy_weisbach(&self, resistance: f64, flow: f64, viscosity: f64) -> (f64, f64) {
        let q = flow.abs();
        let minor = self.minor_loss_coefficient();
        // s = ν d in m³/h: w = q / s is Re · π/4.
        let s = viscosity * self.diameter * SECONDS_PER_HOUR;
        if q <= LAMINAR_LIMIT * s {
            let r = 16.0 * std::f64::consts::PI * s * resistance;
            return (flow * (r + minor * q), r + 2.0 * minor * q);
        }
        let (f, dfdq) = friction_factor(q, self.roughness.value() / 1000.0 / self.diameter, s);
        let r1 = f * resistance + minor;
        (r1 * q * flow, 2.0 * r1 * q + dfdq * resistance * q * q)
    }
}

/// w = Re π/4 at Re = 2000 (EPANET's A2 = 500 π).
const LAMINAR_LIMIT: f64 = 500.0 * std::f64::consts::PI;
/// w at Re = 4000 (A1 = 1000 π).
const TURBULENT_LIMIT: f64 = 1000.0 * std::f64::consts::PI;

/// Darcy friction factor f and its derivative df/dq for |flow| `q`, relative roughness
/// `relative` = ε/d and `s` = ν d (in the units of q), as EPANET 2.2's `frictionFactor`:
/// Swamee–Jain f = 0.25 / log10(ε/(3.7 d) + 5.74/Re^0.9)² from Re = 4000, Dunlop's cubic
/// interpolation between Re = 2000 and 4000 (the laminar part is the caller's).
pub fn friction_factor(q: f64, relative: f64, s: f64) -> (f64, f64) {
    // 5.74 (π/4)^0.9, −2/ln 10, and 5.74/4000^0.9 with its product by −3.6/ln 10.
    let a8 = 5.74 * (std::f64::consts::PI / 4.0).powf(0.9);
    let a9 = -2.0 / std::f64::consts::LN_10;
    let ab = 5.74 / 4000f64.powf(0.9);
    let ac = -1.8 * 2.0 / std::f64::consts::LN_10 * ab;
    let w = q / s;
    if w >= TURBULENT_LIMIT {
        let y1 = a8 / w.powf(0.9);
        let y2 = relative / 3.7 + y1;
        let y3 = a9 * y2.ln();
        let f = 1.0 / (y3 * y3);
        return (f, 1.8 * f * y1 * a9 / y2 / y3 / q);
    }
    let y2 = relative / 3.7 + ab;
    let y3 = a9 * y2.ln();
    let fa = 1.0 / (y3 * y3);
    let fb = (2.0 + ac / (y2 * y3)) * fa;
    let r = w / LAMINAR_LIMIT;
    let x1 = 7.0 * fa - fb;
    let x2 = 0.128 - 17.0 * fa + 2.5 * fb;
    let x3 = -0.128 + 13.0 * fa - 2.0 * fb;
    let x4 = 0.032 - 3.0 * fa + 0.5 * fb;
    let f = x1 + r * (x2 + r * (x3 + r * x4));
    (f, (x2 + r * (2.0 * x3 + r * 3.0 * x4)) / s / LAMINAR_LIMIT)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m3h(q_m3s: f64) -> f64 {
        q_m3s * SECONDS_PER_HOUR
    }

    #[test]
    fn hazen_williams_matches_the_si_formula() {
        // 1000 m of DN300, C = 100, 0.1 m³/s: h = 10.67 L Q^1.852 / (C^1.852 d^4.871) ≈ 10.45 m
        // (EPANET's 4.727 ft constant is 10.667 in SI).
        let c = Conduit { length: 1000.0, diameter: 0.3, roughness: Roughness::HazenWilliams(100.0), minor_loss: 0.0 };
        let (l, m) = c.resistance();
        let h_m = l * m3h(0.1).powf(m) / BAR_PER_METRE;
        let hand = 10.667 * 1000.0 * 0.1f64.powf(1.852) / (100f64.powf(1.852) * 0.3f64.powf(4.871));
        assert!((h_m / hand - 1.0).abs() < 2e-4, "{h_m} vs {hand}");
        assert!((h_m - 10.45).abs() < 0.01, "{h_m}");
    }

    #[test]
    fn chezy_manning_matches_the_si_formula() {
        // Manning in SI, h = L (n Q / (A R^⅔))², R = d/4: n = 0.012, L = 500 m, d = 0.25 m,
        // Q = 0.05 m³/s. EPANET's US constant 1.49 (for 1.4859 = 3.2808^⅓) makes its head loss
        // (1.4859/1.49)² = 0.9945 of that, and its exponent 1.333 for 4/3 another 0.9995 here.
        let c = Conduit { length: 500.0, diameter: 0.25, roughness: Roughness::ChezyManning(0.012), minor_loss: 0.0 };
        let (l, m) = c.resistance();
        assert_eq!(m, 2.0);
        let h_m = l * m3h(0.05).powi(2) / BAR_PER_METRE;
        let hand = 500.0 * (0.012 * 0.05 / (c.area() * (0.25f64 / 4.0).powf(2.0 / 3.0))).powi(2);
        let epanet = (1.0 / FOOT).powf(1.0 / 3.0) / 1.49;
        assert!((h_m / hand - epanet * epanet).abs() < 1e-3, "{h_m} vs {hand}");
    }

    #[test]
    fn minor_loss_is_k_v2_over_2g() {
        // K = 2, d = 0.2 m, Q = 0.04 m³/s: v = 1.273 m/s, h = K v²/2g = 0.1652 m (g = 32.2 ft/s²).
        let c = Conduit { length: 1.0, diameter: 0.2, roughness: Roughness::HazenWilliams(100.0), minor_loss: 2.0 };
        let v: f64 = 0.04 / c.area();
        let hand = 2.0 * v * v / (2.0 * 32.2 * FOOT);
        let h_m = c.minor_loss_coefficient() * m3h(0.04).powi(2) / BAR_PER_METRE;
        assert!((h_m / hand - 1.0).abs() < 2e-4, "{h_m} vs {hand}");
    }

    fn dw(roughness_mm: f64) -> Conduit {
        Conduit { length: 100.0, diameter: 0.1, roughness: Roughness::DarcyWeisbach(roughness_mm), minor_loss: 0.0 }
    }

    /// Flow (m³/h) at Reynolds number `re` in a 0.1 m bore: Q = Re π d ν / 4.
    fn flow_at(re: f64) -> f64 {
        m3h(re * std::f64::consts::PI * 0.1 * WATER_VISCOSITY / 4.0)
    }

    #[test]
    fn darcy_weisbach_laminar_is_64_over_re() {
        let c = dw(0.1);
        let (l, _) = c.resistance();
        let q = flow_at(1000.0);
        let (h, g) = c.darcy_weisbach(l, q, WATER_VISCOSITY);
        let f = h / (l * q * q);
        assert!((f - 64.0 / 1000.0).abs() < 1e-12, "{f}");
        assert!((g - h / q).abs() < 1e-15, "linear in Q");
    }

    #[test]
    fn darcy_weisbach_turbulent_is_swamee_jain() {
        let c = dw(0.5);
        let (l, _) = c.resistance();
        let re = 1e5;
        let q = flow_at(re);
        let (h, g) = c.darcy_weisbach(l, q, WATER_VISCOSITY);
        let sj = 0.25 / ((0.5e-3 / 0.1 / 3.7 + 5.74 / re.powf(0.9)).log10()).powi(2);
        assert!((h / (l * q * q) - sj).abs() < 1e-12, "{} vs {sj}", h / (l * q * q));
        assert!((sj - 0.0313).abs() < 5e-4, "published value for ε/d = 0.005, Re = 1e5: {sj}");
        let eps = 1e-6 * q;
        let numeric = (c.darcy_weisbach(l, q + eps, WATER_VISCOSITY).0
            - c.darcy_weisbach(l, q - eps, WATER_VISCOSITY).0)
            / (2.0 * eps);
        assert!((g / numeric - 1.0).abs() < 1e-6, "slope {g} vs {numeric}");
    }

    #[test]
    fn darcy_weisbach_transition_joins_both_ends() {
        let c = dw(0.2);
        let (l, _) = c.resistance();
        let f = |re: f64| {
            let q = flow_at(re);
            c.darcy_weisbach(l, q, WATER_VISCOSITY).0 / (l * q * q)
        };
        // Dunlop's cubic meets Swamee–Jain at Re = 4000 (value) and 64/Re at 2000 only roughly
        // (EPANET's polynomial is anchored at 0.032 = 64/2000).
        assert!((f(4000.0 - 1e-6) - f(4000.0)).abs() < 1e-8, "{} {}", f(3999.999), f(4000.0));
        assert!((f(2000.0 + 1e-6) - 0.032).abs() < 1e-6, "{}", f(2000.000001));
        let (q, dq) = (flow_at(3000.0), 1e-7);
        let numeric = (c.darcy_weisbach(l, q + dq, WATER_VISCOSITY).0 - c.darcy_weisbach(l, q - dq, WATER_VISCOSITY).0)
            / (2.0 * dq);
        let g = c.darcy_weisbach(l, q, WATER_VISCOSITY).1;
        assert!((g / numeric - 1.0).abs() < 1e-6, "slope {g} vs {numeric}");
        let reverse = c.darcy_weisbach(l, -q, WATER_VISCOSITY);
        assert_eq!(reverse.0, -c.darcy_weisbach(l, q, WATER_VISCOSITY).0, "odd in Q");
    }
}
