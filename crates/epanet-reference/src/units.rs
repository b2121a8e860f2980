//! EPANET's flow units and the conversions of its results into fluidmas's units.
//!
//! EPANET reports every result in the units of the file: flows in the `[OPTIONS] UNITS` flow
//! unit, heads and levels in ft when that unit is US customary (CFS, GPM, MGD, IMGD, AFD), in m
//! when it is SI. Inside, EPANET computes in ft and ft³/s and converts with its own table
//! (`types.h`: `GPMperCFS = 448.831`, `AFDperCFS = 1.9837`, …, `M3perFT3 = 0.028317`,
//! `MperFT = 0.3048`). A reported flow is converted here along that same path, so that the m³/h
//! are the ft³/s EPANET solved for: Q [m³/h] = Q [unit] / (unit per ft³/s) · 0.028317 · 3600.
//! EPANET's table rounds the exact factors to 5 digits (AFD is the farthest, 1.1e-4 relative;
//! see the test), so a CMH file's 1 m³/h is 1.0000118 m³/h of EPANET's physics.

/// Metres per foot (EPANET's `MperFT`, exact).
pub const METRES_PER_FOOT: f64 = 0.3048;
/// Cubic metres per cubic foot (EPANET's `M3perFT3`).
pub const CUBIC_METRES_PER_CUBIC_FOOT: f64 = 0.028317;
/// m³/h per ft³/s along EPANET's path: 0.028317 · 3600 = 101.9412.
pub const M3H_PER_CFS: f64 = CUBIC_METRES_PER_CUBIC_FOOT * 3600.0;

/// The flow units of an EPANET file (`EN_FlowUnits`, codes 0–10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlowUnits {
    /// Cubic feet per second.
    Cfs,
    /// US gallons per minute.
    Gpm,
    /// Million US gallons per day.
    Mgd,
    /// Million imperial gallons per day.
    Imgd,
    /// Acre-feet per day.
    Afd,
    /// Litres per second.
    Lps,
    /// Litres per minute.
    Lpm,
    /// Million litres per day.
    Mld,
    /// Cubic metres per hour.
    Cmh,
    /// Cubic metres per day.
    Cmd,
    /// Cubic metres per second.
    Cms,
}

impl FlowUnits {
    /// Every flow unit, in EPANET's code order.
    pub const ALL: [FlowUnits; 11] = [
        FlowUnits::Cfs,
        FlowUnits::Gpm,
        FlowUnits::Mgd,
        FlowUnits::Imgd,
        FlowUnits::Afd,
        FlowUnits::Lps,
        FlowUnits::Lpm,
        FlowUnits::Mld,
        FlowUnits::Cmh,
        FlowUnits::Cmd,
        FlowUnits::Cms,
    ];

    /// The unit of EPANET's code (`EN_getflowunits`), `None` for a code it does not define.
    pub fn from_code(code: i32) -> Option<FlowUnits> {
        usize::try_from(code).ok().and_then(|code| FlowUnits::ALL.get(code).copied())
    }

    /// The keyword of `[OPTIONS] UNITS`.
    pub fn keyword(self) -> &'static str {
        match self {
            FlowUnits::Cfs => "CFS",
            FlowUnits::Gpm => "GPM",
            FlowUnits::Mgd => "MGD",
            FlowUnits::Imgd => "IMGD",
            FlowUnits::Afd => "AFD",
            FlowUnits::Lps => "LPS",
            FlowUnits::Lpm => "LPM",
            FlowUnits::Mld => "MLD",
            FlowUnits::Cmh => "CMH",
            FlowUnits::Cmd => "CMD",
            FlowUnits::Cms => "CMS",
        }
    }

    /// Whether the file is in US customary units (lengths and heads in ft).
    pub fn is_us_customary(self) -> bool {
        matches!(self, FlowUnits::Cfs | FlowUnits::Gpm | FlowUnits::Mgd | FlowUnits::Imgd | FlowUnits::Afd)
    }

    /// One ft³/s in this unit (EPANET's `types.h` table).
    pub fn per_cfs(self) -> f64 {
        match self {
            FlowUnits::Cfs => 1.0,
            FlowUnits::Gpm => 448.831,
            FlowUnits::Mgd => 0.64632,
            FlowUnits::Imgd => 0.5382,
            FlowUnits::Afd => 1.9837,
            FlowUnits::Lps => 28.317,
            FlowUnits::Lpm => 1699.0,
            FlowUnits::Mld => 2.4466,
            FlowUnits::Cmh => 101.94,
            FlowUnits::Cmd => 2446.6,
            FlowUnits::Cms => 0.028317,
        }
    }

    /// m³/h per one of this unit, along EPANET's path: Q [m³/h] = Q [unit] · factor.
    pub fn m3h_per_unit(self) -> f64 {
        M3H_PER_CFS / self.per_cfs()
    }

    /// Metres per one of the file's length units (ft or m): heads, elevations, levels.
    pub fn metres_per_length_unit(self) -> f64 {
        if self.is_us_customary() { METRES_PER_FOOT } else { 1.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// EPANET's table against the exact definitions of the units (1 ft = 0.3048 m, 1 US gal =
    /// 3.785411784 L, 1 imp. gal = 4.54609 L, 1 acre-ft = 43,560 ft³): within 1.2e-4.
    #[test]
    fn epanets_table_is_the_units_to_five_digits() {
        let exact_m3h = [
            (FlowUnits::Cfs, 0.3048_f64.powi(3) * 3600.0),
            (FlowUnits::Gpm, 3.785_411_784e-3 * 60.0),
            (FlowUnits::Mgd, 3_785.411_784 / 24.0),
            (FlowUnits::Imgd, 4_546.09 / 24.0),
            (FlowUnits::Afd, 43_560.0 * 0.3048_f64.powi(3) / 24.0),
            (FlowUnits::Lps, 3.6),
            (FlowUnits::Lpm, 0.06),
            (FlowUnits::Mld, 1000.0 / 24.0),
            (FlowUnits::Cmh, 1.0),
            (FlowUnits::Cmd, 1.0 / 24.0),
            (FlowUnits::Cms, 3600.0),
        ];
        let mut worst: f64 = 0.0;
        for (unit, exact) in exact_m3h {
            let relative = (unit.m3h_per_unit() / exact - 1.0).abs();
            assert!(relative < 1.2e-4, "{}: {} against exact {exact}", unit.keyword(), unit.m3h_per_unit());
            worst = worst.max(relative);
        }
        assert!(worst > 1e-4, "AFD is the farthest: {worst}");
        assert!((FlowUnits::Cmh.m3h_per_unit() - 1.000_011_77).abs() < 1e-8);
    }

    #[test]
    fn codes_keywords_and_length_units() {
        for (code, unit) in FlowUnits::ALL.iter().enumerate() {
            assert_eq!(FlowUnits::from_code(code as i32), Some(*unit));
        }
        assert_eq!(FlowUnits::from_code(11), None);
        assert_eq!(FlowUnits::from_code(-1), None);
        assert_eq!(FlowUnits::Afd.keyword(), "AFD");
        assert_eq!(FlowUnits::Gpm.metres_per_length_unit(), 0.3048);
        assert_eq!(FlowUnits::Lps.metres_per_length_unit(), 1.0);
        assert!((FlowUnits::Gpm.m3h_per_unit() - 0.227_126_0).abs() < 1e-7);
    }
}
