//! Storage tanks over time, as EPANET 2.2 moves them (`hydraul.c`: `tanklevels`,
//! `tanktimestep`; the tank's volume–level relation is the model's [`Tank::volume`]).
//!
//! A tank's state is its water volume V (m³); its level y (m above the tank's elevation) is
//! [`Tank::level`] of it. Over a step Δt (s) the volume changes by q Δt, q the net inflow
//! (m³/h ÷ 3600), and snaps to V_max where V + q·1 s ≥ V_max, to V_min where V − q·1 s ≤ V_min:
//! EPANET's `tanklevels` test as written, so a draining tank (q < 0) may end up to one second of
//! flow below its minimum.

use crate::tank::Tank;
use crate::units::{BAR_PER_METRE, SECONDS_PER_HOUR};

/// A net inflow at or below this (m³/h) leaves a tank as it is: EPANET's QZERO, 1e-6 ft³/s.
pub(crate) const NO_FLOW: f64 = 1e-6 * 0.028_316_846_592 * SECONDS_PER_HOUR;

/// A tank as a run moves it: its node, the model's tank, its present volume V (m³) and the net
/// inflow q (m³/h) of the last solve.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct StoredTank {
    pub node: usize,
    pub tank: Tank,
    /// Elevation of the tank's bottom (m).
    pub elevation: f64,
    pub volume: f64,
    pub net_inflow: f64,
    min_volume: f64,
    max_volume: f64,
}

impl StoredTank {
    /// Tank `tank` at node `node` (elevation `elevation`, m) at its initial level, at rest.
    pub(crate) fn new(node: usize, elevation: f64, tank: &Tank) -> Self {
        StoredTank {
            node,
            elevation,
            volume: tank.volume(tank.initial_level),
            net_inflow: 0.0,
            min_volume: tank.volume(tank.min_level),
            max_volume: tank.volume(tank.max_level),
            tank: tank.clone(),
        }
    }

    /// The level y(V) (m above the tank's elevation): exactly the maximum (minimum) level at
    /// V_max (V_min), so that the solver sees a full (empty) tank as one (it closes the links
    /// that would overfill or overdraw it, EPANET's `tankstatus`).
    pub(crate) fn level(&self) -> f64 {
        if self.volume == self.max_volume {
            self.tank.max_level
        } else if self.volume == self.min_volume {
            self.tank.min_level
        } else {
            self.tank.level(self.volume)
        }
    }

    /// The head of the water surface, H = ρ g (z + y) (bar).
    pub(crate) fn head(&self) -> f64 {
        (self.elevation + self.level()) * BAR_PER_METRE
    }

    /// Move the volume on by the net inflow over `step` (s), kept within V_min … V_max as
    /// EPANET keeps it (see the module docs).
    pub(crate) fn advance(&mut self, step: u64) {
        let q = self.net_inflow;
        if q.abs() <= NO_FLOW {
            return;
        }
        let per_second = q / SECONDS_PER_HOUR;
        let v = self.volume + per_second * step as f64;
        self.volume = if v + per_second >= self.max_volume {
            self.max_volume
        } else if v - per_second <= self.min_volume {
            self.min_volume
        } else {
            v
        };
    }

    /// The time (s, rounded) until the tank fills or empties at its net inflow, where that is
    /// within `step` + 1 s; `None` for a tank that does not move, or is already full (empty)
    /// and still filling (draining).
    pub(crate) fn time_to_limit(&self, step: u64) -> Option<u64> {
        let q = self.net_inflow;
        if q.abs() <= NO_FLOW {
            return None;
        }
        let level = self.level();
        let room = if q > 0.0 && level < self.tank.max_level {
            self.max_volume - self.volume
        } else if q < 0.0 && level > self.tank.min_level {
            self.min_volume - self.volume
        } else {
            return None;
        };
        let t = room / (q / SECONDS_PER_HOUR);
        (t <= step as f64 + 1.0).then(|| t.round() as u64)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// D = 10 m (A = 78.54 m²) at elevation 100 m, levels 1 … 6 m, at `level` with `net_inflow`.
    pub(crate) fn stored(level: f64, net_inflow: f64) -> StoredTank {
        let tank = Tank {
            initial_level: level,
            min_level: 1.0,
            max_level: 6.0,
            diameter: 10.0,
            min_volume: 0.0,
            volume_curve: None,
            overflow: false,
        };
        StoredTank { net_inflow, ..StoredTank::new(0, 100.0, &tank) }
    }

    pub(crate) const AREA: f64 = std::f64::consts::PI * 25.0;

    #[test]
    fn a_constant_inflow_raises_the_level_by_q_dt_over_a() {
        let mut t = stored(2.0, 36.0); // 36 m³/h for 30 min = 18 m³
        t.advance(1800);
        assert!((t.level() - (2.0 + 18.0 / AREA)).abs() < 1e-12);
        assert!((t.head() - (100.0 + t.level()) * BAR_PER_METRE).abs() < 1e-12);
    }

    #[test]
    fn volume_snaps_to_the_limits_within_a_second() {
        let q = 3600.0; // 1 m³/s
        let mut t = stored(6.0 - 10.5 / AREA, q);
        t.advance(10);
        assert_eq!(t.volume, t.max_volume);
        assert_eq!(t.level(), 6.0);
        let mut t = stored(6.0 - 10.5 / AREA, q);
        let v = t.volume;
        t.advance(9);
        assert!((t.volume - (v + 9.0)).abs() < 1e-9 && t.level() < 6.0);
    }

    #[test]
    fn time_to_fill_or_drain_is_rounded_and_bounded_by_the_step() {
        // 100 m³ to go at 0.3 m³/s: 333 s.
        assert_eq!(stored(6.0 - 100.0 / AREA, 3600.0 * 0.3).time_to_limit(3600), Some(333));
        assert_eq!(stored(6.0 - 100.0 / AREA, 3600.0 * 0.01).time_to_limit(3600), None); // 10⁴ s > step
        assert_eq!(stored(1.0 + 50.0 / AREA, -3600.0 * 0.2).time_to_limit(3600), Some(250));
        assert_eq!(stored(6.0, 10.0).time_to_limit(3600), None); // full and filling
        assert_eq!(stored(3.0, 1e-5).time_to_limit(3600), None); // no flow
    }
}
