//! A data curve: points (x, y) with strictly increasing x, read piecewise linearly as EPANET
//! reads its `[CURVES]` (pump head, efficiency, valve head loss, tank volume curves).

use crate::error::ModelError;

/// A named table of points (x, y), x strictly increasing. The units are those of the use: pump
/// head curves (Q m³/h, Δp bar), efficiency curves (Q m³/h, η %), GPV head-loss curves
/// (Q m³/h, h bar), tank volume curves (level m, volume m³).
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// The curve's id (EPANET's curve label), kept so that a file written back names it again.
    pub id: String,
    pub points: Vec<(f64, f64)>,
}

impl Curve {
    /// The segment of the curve that EPANET uses at `x` (its `curvecoeff`): the one whose span
    /// holds x, the first below the first point and the last beyond the last. Returns its
    /// intercept y(0) and slope dy/dx, so that y = intercept + slope · x on it. A one-point curve
    /// is flat at its y.
    pub fn segment(&self, x: f64) -> (f64, f64) {
        let n = self.points.len();
        if n < 2 {
            return (self.points.first().map_or(0.0, |p| p.1), 0.0);
        }
        let upper = self.points.iter().position(|p| p.0 >= x).unwrap_or(n - 1).max(1);
        let (x1, y1) = self.points[upper - 1];
        let (x2, y2) = self.points[upper];
        let slope = (y2 - y1) / (x2 - x1);
        (y1 - slope * x1, slope)
    }

    /// y at `x` by linear interpolation within the curve, held at the end values outside it
    /// (EPANET's `interp`, used for efficiency and volume curves).
    pub fn interpolate(&self, x: f64) -> f64 {
        let (Some(&(x0, y0)), Some(&(xn, yn))) = (self.points.first(), self.points.last()) else {
            return 0.0;
        };
        if x <= x0 {
            return y0;
        }
        if x >= xn {
            return yn;
        }
        let (intercept, slope) = self.segment(x);
        intercept + slope * x
    }

    /// x at which the curve reaches `y`, for a curve whose y rises with x (a tank's volume
    /// curve): the inverse of [`Curve::interpolate`], held at the ends.
    pub fn inverse(&self, y: f64) -> f64 {
        let (Some(&(x0, y0)), Some(&(xn, yn))) = (self.points.first(), self.points.last()) else {
            return 0.0;
        };
        if y <= y0 {
            return x0;
        }
        if y >= yn {
            return xn;
        }
        let upper = self.points.iter().position(|p| p.1 >= y).unwrap_or(self.points.len() - 1).max(1);
        let (x1, y1) = self.points[upper - 1];
        let (x2, y2) = self.points[upper];
        if y2 == y1 { x1 } else { x1 + (y - y1) * (x2 - x1) / (y2 - y1) }
    }

    /// Check the curve for `component`'s `field`: at least one point, every number finite, x
    /// strictly increasing.
    pub fn validate(&self, component: &str, field: &str) -> Result<(), ModelError> {
        let fail = |msg: String| Err(ModelError::new(component, field, format!("curve '{}': {msg}", self.id)));
        if self.points.is_empty() {
            return fail("has no points".into());
        }
        if let Some((x, y)) = self.points.iter().find(|(x, y)| !x.is_finite() || !y.is_finite()) {
            return fail(format!("point ({x}, {y}) is not finite"));
        }
        if let Some(w) = self.points.windows(2).find(|w| w[1].0 <= w[0].0) {
            return fail(format!("x must increase strictly, got {} then {}", w[0].0, w[1].0));
        }
        Ok(())
    }

    /// Points as a flat list x0, y0, x1, y1, … (for the fingerprint).
    pub fn flat(&self) -> impl Iterator<Item = f64> + '_ {
        self.points.iter().flat_map(|&(x, y)| [x, y])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve() -> Curve {
        Curve { id: "c".into(), points: vec![(0.0, 10.0), (2.0, 8.0), (4.0, 2.0)] }
    }

    #[test]
    fn segments_extend_the_end_pieces_as_epanet_does() {
        let c = curve();
        assert_eq!(c.segment(1.0), (10.0, -1.0));
        assert_eq!(c.segment(3.0), (14.0, -3.0));
        assert_eq!(c.segment(-1.0), (10.0, -1.0), "below the first point: first segment");
        assert_eq!(c.segment(9.0), (14.0, -3.0), "beyond the last: last segment");
        assert_eq!(c.segment(2.0), (10.0, -1.0), "at a point: the segment that ends there");
    }

    #[test]
    fn interpolation_holds_the_ends_and_inverts() {
        let c = curve();
        assert_eq!(c.interpolate(3.0), 5.0);
        assert_eq!(c.interpolate(-1.0), 10.0);
        assert_eq!(c.interpolate(5.0), 2.0);
        let rising = Curve { id: "v".into(), points: vec![(0.0, 0.0), (1.0, 3.0), (2.0, 10.0)] };
        for x in [0.25, 1.0, 1.5] {
            assert!((rising.inverse(rising.interpolate(x)) - x).abs() < 1e-12);
        }
        assert_eq!(rising.inverse(20.0), 2.0);
    }

    #[test]
    fn validation_names_the_curve() {
        let bad = Curve { id: "h1".into(), points: vec![(1.0, 2.0), (1.0, 3.0)] };
        let err = bad.validate("pump9", "head_curve").unwrap_err();
        assert!(err.to_string().contains("curve 'h1'") && err.to_string().contains("pump9"), "{err}");
        assert!(Curve { id: "e".into(), points: vec![] }.validate("p", "f").is_err());
        assert!(curve().validate("p", "f").is_ok());
    }
}
