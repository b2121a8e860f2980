//! A storage tank (EPANET's `[TANKS]`): in a steady solve a fixed head at its elevation plus its
//! level; over an extended period its level follows its net inflow (see `period`).

use crate::curve::Curve;
use crate::error::ModelError;

/// A tank's geometry and levels. Levels are water depths above the tank's node elevation (m).
#[derive(Debug, Clone, PartialEq)]
pub struct Tank {
    /// Level at the start (m).
    pub initial_level: f64,
    /// Lowest level (m): an empty tank gives no more outflow.
    pub min_level: f64,
    /// Highest level (m): a full tank takes no more inflow (unless it may overflow).
    pub max_level: f64,
    /// Diameter of a cylindrical tank (m); with a volume curve EPANET keeps it for reports only.
    pub diameter: f64,
    /// Volume at the lowest level (m³); 0: the cylinder's, A · min_level.
    pub min_volume: f64,
    /// Volume (m³) against level (m), for a tank that is not a cylinder.
    pub volume_curve: Option<Curve>,
    /// Whether a full tank spills its extra inflow (EPANET 2.2's `OVERFLOW YES`).
    pub overflow: bool,
}

impl Tank {
    /// Cross-section of the cylinder A = π d²/4 (m²).
    pub fn area(&self) -> f64 {
        std::f64::consts::PI * self.diameter * self.diameter / 4.0
    }

    /// Stored volume (m³) at `level` (m): from the volume curve, else
    /// V_min + A (level − min_level), V_min = min_volume or A · min_level.
    pub fn volume(&self, level: f64) -> f64 {
        match &self.volume_curve {
            Some(curve) => curve.interpolate(level),
            None => self.base_volume() + self.area() * (level - self.min_level),
        }
    }

    /// The level (m) that holds `volume` (m³): the inverse of [`Tank::volume`].
    pub fn level(&self, volume: f64) -> f64 {
        match &self.volume_curve {
            Some(curve) => curve.inverse(volume),
            None => self.min_level + (volume - self.base_volume()) / self.area(),
        }
    }

    fn base_volume(&self) -> f64 {
        if self.min_volume > 0.0 { self.min_volume } else { self.area() * self.min_level }
    }

    /// Check every value of tank `id`: levels finite, 0 ≤ min ≤ initial ≤ max, a positive
    /// diameter (or a volume curve), min_volume ≥ 0.
    pub fn validate(&self, id: &str) -> Result<(), ModelError> {
        let check = |field: &str, value: f64, ok: bool, rule: &str| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(ModelError::new(id, field, format!("{rule}, got {value}")))
            }
        };
        check("min_level", self.min_level, self.min_level >= 0.0, "must be ≥ 0 (m)")?;
        check("max_level", self.max_level, self.max_level >= self.min_level, "must be ≥ min_level (m)")?;
        check(
            "initial_level",
            self.initial_level,
            (self.min_level..=self.max_level).contains(&self.initial_level),
            &format!("must be within [min_level, max_level] = [{}, {}] (m)", self.min_level, self.max_level),
        )?;
        let needs_diameter = self.volume_curve.is_none();
        check(
            "diameter",
            self.diameter,
            self.diameter > 0.0 || (!needs_diameter && self.diameter >= 0.0),
            "must be > 0 (m) for a tank without a volume curve",
        )?;
        check("min_volume", self.min_volume, self.min_volume >= 0.0, "must be ≥ 0 (m³)")?;
        if let Some(curve) = &self.volume_curve {
            curve.validate(id, "volume_curve")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tank() -> Tank {
        Tank {
            initial_level: 3.0,
            min_level: 1.0,
            max_level: 6.0,
            diameter: 2.0,
            min_volume: 0.0,
            volume_curve: None,
            overflow: false,
        }
    }

    #[test]
    fn cylinder_volume_and_level() {
        let t = tank();
        let a = std::f64::consts::PI;
        assert!((t.volume(3.0) - 3.0 * a).abs() < 1e-12);
        assert!((t.level(t.volume(4.5)) - 4.5).abs() < 1e-12);
        let with_min = Tank { min_volume: 10.0, ..tank() };
        assert!((with_min.volume(2.0) - (10.0 + a)).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_field() {
        let bad = Tank { initial_level: 7.0, ..tank() };
        assert_eq!(bad.validate("t1").unwrap_err().field, "initial_level");
        let flat = Tank { diameter: 0.0, ..tank() };
        assert_eq!(flat.validate("t1").unwrap_err().field, "diameter");
    }
}
