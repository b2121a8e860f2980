//! Component laws: each equation once, named as in the literature (paper §2.1.1, DESIGN.md §2).
//!
//! Sign convention for every link from node a to node b: a flow Q > 0 runs a → b, and the link's
//! *head loss* h_L(Q) = H_a − H_b (bar) is positive for a resistance and negative for a pump, which
//! adds head. The solver only needs h_L and its slope dh_L/dQ, see [`LinkLaw`].

/// A pump: head rise Δp = α1 Q² + α2 Q n + α3 n² (bar), electrical power
/// P = β1 Q³ + β2 Q² n + β3 Q n² + β4 n³ + β5 (W), with a non-return valve (Q ≥ 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Pump {
    /// Head coefficients α1 (bar/(m³/h)²), α2 (bar/(m³/h)), α3 (bar).
    pub alpha: [f64; 3],
    /// Power coefficients β1 … β5 (W with Q in m³/h and n relative).
    pub beta: [f64; 5],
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
    /// Pressure rise Δp(Q, n) = α1 Q² + α2 Q n + α3 n² (bar).
    pub fn pump_head(&self, flow: f64, speed: f64) -> f64 {
        let [a1, a2, a3] = self.alpha;
        a1 * flow * flow + a2 * flow * speed + a3 * speed * speed
    }

    /// Slope of the head curve dΔp/dQ = 2 α1 Q + α2 n (bar/(m³/h)). Positive on the rising part
    /// of a curve with α2 > 0, which the solver treats with a gradient floor.
    pub fn pump_head_slope(&self, flow: f64, speed: f64) -> f64 {
        2.0 * self.alpha[0] * flow + self.alpha[1] * speed
    }

    /// Shut-off head Δp(0, n) = α3 n² (bar): the most head the pump can push against from rest.
    pub fn shutoff_head(&self, speed: f64) -> f64 {
        self.alpha[2] * speed * speed
    }

    /// Electrical power (W): a running pump draws max(P(Q, n), P_min), a stopped one P_min.
    pub fn pump_power(&self, flow: f64, speed: f64) -> f64 {
        if speed <= 0.0 {
            return self.power_min;
        }
        let [b1, b2, b3, b4, b5] = self.beta;
        let q = flow.max(0.0);
        let p = b1 * q * q * q + b2 * q * q * speed + b3 * q * speed * speed + b4 * speed.powi(3) + b5;
        p.max(self.power_min)
    }

    /// The speed a drive runs at for a command: 0 below n_min (a drive cannot run slower, it
    /// stops), else the command limited to n_max.
    pub fn drive_speed(&self, command: f64) -> f64 {
        if command < self.speed_min || command <= 0.0 { 0.0 } else { command.min(self.speed_max) }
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

/// A control valve: Δp = l(v) Q |Q| with l(v) = 1 / Kv(v)² (bar/(m³/h)²); closed at v = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Valve {
    /// Kvs, the flow coefficient when fully open (m³/h at 1 bar).
    pub kvs: f64,
    /// Inherent characteristic.
    pub characteristic: ValveCharacteristic,
    /// Actuator lag: opening time constant τ_v (s) and rate limit (1/s).
    pub actuator: Actuator,
}

impl Valve {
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

/// A pipe or fixed resistance: h_L = l |Q|^m sign(Q) (bar), m = 2 for turbulent losses.
#[derive(Debug, Clone, PartialEq)]
pub struct Pipe {
    /// Loss coefficient l (bar/(m³/h)^m).
    pub resistance: f64,
    /// Flow exponent m (2 for a quadratic loss, 1.852 for Hazen–Williams).
    pub exponent: f64,
    /// Inertance of the water column I = ρ L / A (bar·s/(m³/h)), 0 for a lumped resistance.
    pub inertance: f64,
}

impl Pipe {
    /// Head loss h_L(Q) = l |Q|^m sign(Q) (bar) and its slope m l |Q|^(m−1).
    pub fn head_loss(&self, flow: f64) -> (f64, f64) {
        let a = flow.abs();
        if self.exponent == 2.0 {
            (self.resistance * flow * a, 2.0 * self.resistance * a)
        } else {
            let h = self.resistance * a.powf(self.exponent);
            (h.copysign(flow), self.exponent * self.resistance * a.powf(self.exponent - 1.0))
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
    /// Advance the actuator position by `dt` toward `command`: the exact solution of the lag over
    /// the step, then clamped to the rate limit.
    pub fn advance(&self, position: f64, command: f64, dt: f64) -> f64 {
        let gap = command - position;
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
        };
        assert!((lin.valve_resistance(1.0).unwrap() - 1.0 / 9.0).abs() < 1e-15);
        assert!((lin.valve_resistance(0.5).unwrap() - 4.0 / 9.0).abs() < 1e-15);
        assert_eq!(lin.valve_resistance(0.0), None);
        let eq = Valve { characteristic: ValveCharacteristic::EqualPercentage { rangeability: 50.0 }, ..lin };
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
        let p = Pipe { resistance: 0.005, exponent: 2.0, inertance: 0.0 };
        assert_eq!(p.head_loss(2.0), (0.02, 0.02));
        assert_eq!(p.head_loss(-2.0), (-0.02, 0.02));
        let hw = Pipe { exponent: 1.852, ..p };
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
