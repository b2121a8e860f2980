//! Component laws: each equation once, named as in the literature (paper §2.1.1, DESIGN.md §2).
//!
//! Sign convention for every link from node a to node b: a flow Q > 0 runs a → b, and the link's
//! *head loss* h_L(Q) = H_a − H_b (bar) is positive for a resistance and negative for a pump, which
//! adds head. The solver only needs h_L and its slope dh_L/dQ, see [`LinkLaw`].
//!
//! Each component keeps the paper's law and can hold EPANET's as well: a [`Pipe`] may be a
//! [`Conduit`] (length, diameter, roughness, minor loss), a [`Pump`] an EPANET head curve or
//! constant power with an efficiency, a [`Valve`] one of EPANET's six kinds.

use crate::friction::{Conduit, WATER_VISCOSITY};
use crate::pump_curve::{Efficiency, HeadLaw, PumpHead, hydraulic_power};
use crate::units::pipe_inertance;
use crate::valves::{EpanetValve, ValveFunction};

/// A pump with a non-return valve (Q ≥ 0). The paper's pump: head rise
/// Δp = α1 Q² + α2 Q n + α3 n² (bar), electrical power
/// P = β1 Q³ + β2 Q² n + β3 Q n² + β4 n³ + β5 (W). An EPANET pump: a head curve or constant
/// power ([`PumpHead`]) scaled by the affinity laws, power γ Q Δp / η ([`Efficiency`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Pump {
    /// Head coefficients α1 (bar/(m³/h)²), α2 (bar/(m³/h)), α3 (bar) of the paper's curve
    /// ([`PumpHead::Quadratic`]); [0, 0, 0] for an EPANET pump.
    pub alpha: [f64; 3],
    /// Power coefficients β1 … β5 (W with Q in m³/h and n relative) of the paper's power curve
    /// ([`Efficiency::Polynomial`]); zeros for an EPANET pump.
    pub beta: [f64; 5],
    /// How the head rise is given.
    pub head: PumpHead,
    /// How the electrical power is found.
    pub efficiency: Efficiency,
    /// Lowest running speed n_min (relative); a speed command below it stops the drive.
    pub speed_min: f64,
    /// Highest speed n_max (relative).
    pub speed_max: f64,
    /// Standby power P_min (W): drawn at n = 0 and the floor of the power curve.
    pub power_min: f64,
    /// Rated power P_max (W): normalises the pump agent's cost.
    pub power_max: f64,
    /// Actuator lag: speed time constant τ_n (s) and rate limit (1/s).
    pub actuator: Actuator,
}

impl Pump {
    /// The pump's head law (the EPANET curve's fit found here).
    pub fn head_law(&self) -> HeadLaw<'_> {
        HeadLaw::new(&self.head, self.alpha)
    }

    /// Pressure rise Δp(Q, n) (bar): α1 Q² + α2 Q n + α3 n² for the paper's pump, the EPANET
    /// curve by the affinity laws otherwise ([`HeadLaw::head`]).
    pub fn pump_head(&self, flow: f64, speed: f64) -> f64 {
        match self.head {
            PumpHead::Quadratic => {
                let [a1, a2, a3] = self.alpha;
                a1 * flow * flow + a2 * flow * speed + a3 * speed * speed
            }
            _ => self.head_law().head(flow, speed).0,
        }
    }

    /// Slope of the head curve dΔp/dQ (bar/(m³/h)): 2 α1 Q + α2 n for the paper's pump.
    /// Positive on the rising part of a curve with α2 > 0, which the solver treats with a
    /// gradient floor.
    pub fn pump_head_slope(&self, flow: f64, speed: f64) -> f64 {
        match self.head {
            PumpHead::Quadratic => 2.0 * self.alpha[0] * flow + self.alpha[1] * speed,
            _ => self.head_law().head(flow, speed).1,
        }
    }

    /// Shut-off head Δp(0, n) (bar): the most head the pump can push against from rest (α3 n²
    /// for the paper's pump, infinite for a constant-power pump).
    pub fn shutoff_head(&self, speed: f64) -> f64 {
        match self.head {
            PumpHead::Quadratic => self.alpha[2] * speed * speed,
            _ => self.head_law().shutoff(speed),
        }
    }

    /// Electrical power (W): a running pump draws max(P(Q, n), P_min), a stopped one P_min.
    /// P(Q, n) is the paper's polynomial, or γ Q Δp(Q, n) / η for an efficiency
    /// ([`hydraulic_power`]).
    pub fn pump_power(&self, flow: f64, speed: f64) -> f64 {
        if speed <= 0.0 {
            return self.power_min;
        }
        let q = flow.max(0.0);
        let p = match self.efficiency.at(q, speed) {
            None => {
                let [b1, b2, b3, b4, b5] = self.beta;
                b1 * q * q * q + b2 * q * q * speed + b3 * q * speed * speed + b4 * speed.powi(3) + b5
            }
            Some(eta) => hydraulic_power(self.pump_head(q, speed).max(0.0), q, eta),
        };
        p.max(self.power_min)
    }

    /// Scale the head curve by `factor` f (dimensionless): Δp'(Q, n) = f Δp(Q, n) at every flow
    /// and speed — a worn impeller or a partly blocked suction (α scaled for the paper's pump,
    /// every head point of an EPANET curve, the power of a constant-power pump). The power
    /// curve is left as it is: a degraded pump draws the same power for less head.
    pub fn scale_head(&mut self, factor: f64) {
        match &mut self.head {
            PumpHead::Quadratic => self.alpha.iter_mut().for_each(|a| *a *= factor),
            PumpHead::Curve(curve) => curve.points.iter_mut().for_each(|p| p.1 *= factor),
            PumpHead::ConstantPower(power) => *power *= factor,
        }
    }

    /// The speed a drive runs at for a command: 0 below n_min (a drive cannot run slower, it
    /// stops), else the command limited to n_max.
    pub fn drive_speed(&self, command: f64) -> f64 {
        if command < self.speed_min || command <= 0.0 { 0.0 } else { command.min(self.speed_max) }
    }

    /// An EPANET pump with head `head` and `efficiency`: no speed limits (n in [0, ∞)), no
    /// standby power, rated power `rated_power` (W, > 0; it normalises an agent's cost), no
    /// actuator lag.
    pub fn epanet(head: PumpHead, efficiency: Efficiency, rated_power: f64) -> Pump {
        Pump {
            alpha: [0.0; 3],
            beta: [0.0; 5],
            head,
            efficiency,
            speed_min: 0.0,
            speed_max: f64::INFINITY,
            power_min: 0.0,
            power_max: rated_power,
            actuator: Actuator::IMMEDIATE,
        }
    }
}

/// The inherent flow characteristic of a valve: how Kv follows the opening v.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ValveCharacteristic {
    /// Kv = Kvs · v.
    Linear,
    /// Kv = Kvs · R^(v − 1) for v > 0 (closed at v = 0), R the rangeability.
    EqualPercentage { rangeability: f64 },
}

/// A valve. The paper's control valve ([`ValveFunction::Control`]): Δp = l(v) Q |Q| with
/// l(v) = 1 / Kv(v)² (bar/(m³/h)²); closed at v = 0. Or one of EPANET's valves
/// ([`ValveFunction::Epanet`], see [`crate::valves`]), made by [`Valve::epanet`].
#[derive(Debug, Clone, PartialEq)]
pub struct Valve {
    /// Kvs, the flow coefficient when fully open (m³/h at 1 bar). For an EPANET valve the open
    /// valve's, from its diameter and minor loss ([`EpanetValve::open_kv`]; infinite for K = 0).
    pub kvs: f64,
    /// Inherent characteristic (`Linear` for an EPANET valve, where it plays no part).
    pub characteristic: ValveCharacteristic,
    /// Actuator lag: opening time constant τ_v (s) and rate limit (1/s).
    pub actuator: Actuator,
    /// What the valve does with its setting.
    pub function: ValveFunction,
}

impl Valve {
    /// An EPANET valve, its `kvs` that of the open valve, no actuator lag.
    pub fn epanet(valve: EpanetValve) -> Valve {
        Valve {
            kvs: valve.open_kv(),
            characteristic: ValveCharacteristic::Linear,
            actuator: Actuator::IMMEDIATE,
            function: ValveFunction::Epanet(valve),
        }
    }

    /// Openings below this are closed: a plug this close to its seat passes next to nothing
    /// (Kv < 1e-6 Kvs), and its resistance (≥ 1e12 Kvs⁻²) would leave the energy balance at the
    /// mercy of rounding.
    pub const MIN_OPENING: f64 = 1e-6;

    /// Flow coefficient Kv(v) (m³/h/√bar); 0 when closed (v < [`Valve::MIN_OPENING`]).
    pub fn kv(&self, opening: f64) -> f64 {
        if opening < Self::MIN_OPENING {
            return 0.0;
        }
        let v = opening.min(1.0);
        match self.characteristic {
            ValveCharacteristic::Linear => self.kvs * v,
            ValveCharacteristic::EqualPercentage { rangeability } => self.kvs * rangeability.powf(v - 1.0),
        }
    }

    /// The opening whose flow coefficient is `kv` (the inverse of [`Valve::kv`]): v = Kv / Kvs
    /// (linear) or v = 1 + ln(Kv / Kvs) / ln R (equal percentage), within
    /// [[`Valve::MIN_OPENING`], 1].
    pub fn opening_for_kv(&self, kv: f64) -> f64 {
        let ratio = kv / self.kvs;
        let v = match self.characteristic {
            ValveCharacteristic::Linear => ratio,
            ValveCharacteristic::EqualPercentage { rangeability } => 1.0 + ratio.ln() / rangeability.ln(),
        };
        if v.is_nan() { 1.0 } else { v.clamp(Self::MIN_OPENING, 1.0) }
    }

    /// Resistance l(v) = 1 / Kv(v)² (bar/(m³/h)²); `None` when the valve is closed (v = 0).
    pub fn valve_resistance(&self, opening: f64) -> Option<f64> {
        let kv = self.kv(opening);
        (kv > 0.0).then(|| 1.0 / (kv * kv))
    }
}

/// A pipe or fixed resistance: h_L = l |Q|^m sign(Q) (bar), m = 2 for turbulent losses. A pipe
/// that EPANET describes carries its [`Conduit`]; then l and m follow from it (H-W, C-M; D-W:
/// h_L = f(Re) l Q|Q|), and its minor loss K v²/2g is added. Build it with [`Pipe::conduit`].
#[derive(Debug, Clone, PartialEq)]
pub struct Pipe {
    /// Loss coefficient l (bar/(m³/h)^m).
    pub resistance: f64,
    /// Flow exponent m (2 for a quadratic loss, 1.852 for Hazen–Williams).
    pub exponent: f64,
    /// Inertance of the water column I = ρ L / A (bar·s/(m³/h)), 0 for a lumped resistance.
    pub inertance: f64,
    /// The EPANET description the law follows from; `None` for a lumped resistance.
    pub conduit: Option<Conduit>,
}

impl Pipe {
    /// A lumped resistance l |Q|^m with inertance I.
    pub fn lumped(resistance: f64, exponent: f64, inertance: f64) -> Pipe {
        Pipe { resistance, exponent, inertance, conduit: None }
    }

    /// A pipe of EPANET's description: l and m from its formula ([`Conduit::resistance`]),
    /// I = ρ L / A.
    pub fn conduit(conduit: Conduit) -> Pipe {
        let (resistance, exponent) = conduit.resistance();
        let inertance = pipe_inertance(conduit.length, conduit.area());
        Pipe { resistance, exponent, inertance, conduit: Some(conduit) }
    }

    /// Head loss h_L(Q) = l |Q|^m sign(Q) (bar) and its slope m l |Q|^(m−1), the minor loss
    /// added; a D-W pipe at EPANET's default viscosity (see [`Pipe::head_loss_at`]).
    pub fn head_loss(&self, flow: f64) -> (f64, f64) {
        self.head_loss_at(flow, WATER_VISCOSITY)
    }

    /// [`Pipe::head_loss`] for kinematic viscosity `viscosity` (m²/s), which only a
    /// Darcy–Weisbach pipe feels.
    #[inline]
    pub fn head_loss_at(&self, flow: f64, viscosity: f64) -> (f64, f64) {
        if let Some(c) = &self.conduit {
            return self.conduit_loss(c, flow, viscosity);
        }
        let a = flow.abs();
        if self.exponent == 2.0 {
            (self.resistance * flow * a, 2.0 * self.resistance * a)
        } else {
            let h = self.resistance * a.powf(self.exponent);
            (h.copysign(flow), self.exponent * self.resistance * a.powf(self.exponent - 1.0))
        }
    }

    /// The law of a pipe of EPANET's description: D-W with its friction factor, or the lumped
    /// law of its l and m — with one power, r = l |Q|^(m−1), h_L = r Q and slope m r, as
    /// EPANET's `pipecoeff` takes it — and its minor loss.
    fn conduit_loss(&self, c: &Conduit, flow: f64, viscosity: f64) -> (f64, f64) {
        if let crate::friction::Roughness::DarcyWeisbach(_) = c.roughness {
            return c.darcy_weisbach(self.resistance, flow, viscosity);
        }
        let r = self.resistance * flow.abs().powf(self.exponent - 1.0);
        let (h, g) = (r * flow, self.exponent * r);
        if c.minor_loss > 0.0 {
            let (k, a) = (c.minor_loss_coefficient(), flow.abs());
            (h + k * flow * a, g + 2.0 * k * a)
        } else {
            (h, g)
        }
    }
}

/// A first-order actuator lag with a rate limit: dx/dt = (x_cmd − x)/τ, |dx/dt| ≤ rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// Time constant τ (s); 0 follows the command at once (still rate limited).
    pub time_constant: f64,
    /// Largest rate of change (1/s); `f64::INFINITY` for none.
    pub rate_limit: f64,
}

impl Actuator {
    /// No lag and no rate limit: the position follows the command at once.
    pub const IMMEDIATE: Actuator = Actuator { time_constant: 0.0, rate_limit: f64::INFINITY };

    /// Advance the actuator position by `dt` toward `command`: the exact solution of the lag over
    /// the step, then clamped to the rate limit.
    pub fn advance(&self, position: f64, command: f64, dt: f64) -> f64 {
        let gap = command - position;
        if gap == 0.0 {
            // At its command: no lag to compute (the exponential below was 1.3 % of the
            // 1,000-agent district's run, most of its actuators at rest).
            return command;
        }
        let lag = if self.time_constant > 0.0 { gap * (1.0 - (-dt / self.time_constant).exp()) } else { gap };
        let max_step = self.rate_limit * dt;
        let next = position + lag.clamp(-max_step, max_step);
        // A positioner has a dead band: within it the actuator is at its command. Without it an
        // exponential lag would leave a "closed" valve at v = 1e-11, a resistance of 1e21.
        if (command - next).abs() <= Self::DEAD_BAND { command } else { next }
    }

    /// Distance from the command (relative units) within which the actuator is at it.
    pub const DEAD_BAND: f64 = 1e-9;
}

/// What the solver needs of one link at its current flow: h_L (bar) and dh_L/dQ (bar/(m³/h)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkLaw {
    pub head_loss: f64,
    pub slope: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::BAR_PER_METRE;

    fn gf80() -> Pump {
        Pump {
            alpha: [-0.065158 * BAR_PER_METRE, 0.34196 * BAR_PER_METRE, 8.1602 * BAR_PER_METRE],
            beta: [-0.14637, 1.1881, 23.0824, 53.0304, 6.0431],
            head: PumpHead::Quadratic,
            efficiency: Efficiency::Polynomial,
            speed_min: 0.4,
            speed_max: 1.0,
            power_min: 6.0431,
            power_max: 250.0,
            actuator: Actuator { time_constant: 0.5, rate_limit: 1.0 },
        }
    }

    #[test]
    fn gf80_shutoff_power_and_head() {
        let p = gf80();
        // P(0, 1) = β4 + β5 = 59.0735 W; H(0, 1) = 8.1602 m.
        assert!((p.pump_power(0.0, 1.0) - 59.0735).abs() < 1e-9);
        assert!((p.shutoff_head(1.0) / BAR_PER_METRE - 8.1602).abs() < 1e-12);
        assert_eq!(p.pump_power(3.0, 0.0), 6.0431);
        // hand value: Q = 2, n = 0.5: −0.14637·8 + 1.1881·4·0.5 + 23.0824·2·0.25 + 53.0304·0.125 + 6.0431
        let hand = -0.14637 * 8.0 + 1.1881 * 2.0 + 23.0824 * 0.5 + 53.0304 * 0.125 + 6.0431;
        assert!((p.pump_power(2.0, 0.5) - hand).abs() < 1e-12);
    }

    #[test]
    fn pump_head_follows_affinity_laws() {
        // Δp(Q n, n) = n² Δp(Q, 1) for the quadratic-in-(Q, n) head curve.
        let p = gf80();
        for &(q, n) in &[(1.0, 0.5), (4.0, 0.7), (7.0, 0.9)] {
            let scaled = p.pump_head(q * n, n);
            assert!((scaled - n * n * p.pump_head(q, 1.0)).abs() < 1e-12);
        }
    }

    #[test]
    fn drive_speed_stops_below_minimum() {
        let p = gf80();
        assert_eq!(p.drive_speed(0.3), 0.0);
        assert_eq!(p.drive_speed(0.4), 0.4);
        assert_eq!(p.drive_speed(1.2), 1.0);
        assert_eq!(p.drive_speed(0.0), 0.0);
    }

    #[test]
    fn valve_resistance_linear_and_equal_percentage() {
        let lin = Valve {
            kvs: 3.0,
            characteristic: ValveCharacteristic::Linear,
            actuator: Actuator { time_constant: 0.2, rate_limit: 2.0 },
            function: ValveFunction::Control,
        };
        assert!((lin.valve_resistance(1.0).unwrap() - 1.0 / 9.0).abs() < 1e-15);
        assert!((lin.valve_resistance(0.5).unwrap() - 4.0 / 9.0).abs() < 1e-15);
        assert_eq!(lin.valve_resistance(0.0), None);
        let eq = Valve { characteristic: ValveCharacteristic::EqualPercentage { rangeability: 50.0 }, ..lin.clone() };
        for v in [0.05, 0.3, 1.0] {
            assert!((lin.opening_for_kv(lin.kv(v)) - v).abs() < 1e-12);
            assert!((eq.opening_for_kv(eq.kv(v)) - v).abs() < 1e-12);
        }
        assert_eq!(eq.opening_for_kv(1e-9), Valve::MIN_OPENING);
        assert_eq!(lin.opening_for_kv(10.0), 1.0);
        assert!((eq.kv(1.0) - 3.0).abs() < 1e-15);
        assert!((eq.kv(0.5) - 3.0 / 50f64.sqrt()).abs() < 1e-12);
        assert_eq!(eq.valve_resistance(0.0), None);
    }

    #[test]
    fn pipe_head_loss_is_odd_and_its_slope_is_right() {
        let p = Pipe::lumped(0.005, 2.0, 0.0);
        assert_eq!(p.head_loss(2.0), (0.02, 0.02));
        assert_eq!(p.head_loss(-2.0), (-0.02, 0.02));
        let hw = Pipe { exponent: 1.852, ..p.clone() };
        let (h, s) = hw.head_loss(3.0);
        let eps = 1e-6;
        let numeric = (hw.head_loss(3.0 + eps).0 - hw.head_loss(3.0 - eps).0) / (2.0 * eps);
        assert!((s - numeric).abs() < 1e-8 && h > 0.0);
    }

    #[test]
    fn actuator_lag_and_rate_limit() {
        let a = Actuator { time_constant: 0.5, rate_limit: 1.0 };
        // rate limited: at most 0.025 per 25 ms step
        assert!((a.advance(0.0, 1.0, 0.025) - 0.025).abs() < 1e-15);
        // small gaps follow the lag exactly
        let x = a.advance(0.99, 1.0, 0.025);
        assert!((x - (0.99 + 0.01 * (1.0 - (-0.05f64).exp()))).abs() < 1e-15);
        let free = Actuator { time_constant: 0.0, rate_limit: f64::INFINITY };
        assert_eq!(free.advance(0.2, 0.7, 0.01), 0.7);
    }
}
