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

pub use hydraulics::inp::FlowUnits;
use hydraulics::inp::units::{M_PER_FT, M3_PER_FT3, UnitSystem};

/// m³/h per ft³/s along EPANET's path: 0.028317 · 3600 = 101.9412 (EPANET's rounded `M3perFT3`,
/// where fluidmas's reader takes the exact foot).
pub const M3H_PER_CFS: f64 = M3_PER_FT3 * 3600.0;

/// The unit of EPANET's code (`EN_getflowunits`, codes 0–10 in [`FlowUnits::ALL`]'s order),
/// `None` for a code it does not define.
pub fn flow_units_of_code(code: i32) -> Option<FlowUnits> {
    usize::try_from(code).ok().and_then(|code| FlowUnits::ALL.get(code).copied())
}

/// m³/h per one of `unit`, along EPANET's path: Q [m³/h] = Q [unit] · factor.
pub fn m3h_per_unit(unit: FlowUnits) -> f64 {
    M3H_PER_CFS / unit.per_cfs()
}

/// Metres per one of the file's length units (ft or m): heads, elevations, levels.
pub fn metres_per_length_unit(unit: FlowUnits) -> f64 {
    if unit.system() == UnitSystem::Us { M_PER_FT } else { 1.0 }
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
            let relative = (m3h_per_unit(unit) / exact - 1.0).abs();
            assert!(relative < 1.2e-4, "{}: {} against exact {exact}", unit.keyword(), m3h_per_unit(unit));
            worst = worst.max(relative);
        }
        assert!(worst > 1e-4, "AFD is the farthest: {worst}");
        assert!((m3h_per_unit(FlowUnits::Cmh) - 1.000_011_77).abs() < 1e-8);
    }

    #[test]
    fn codes_keywords_and_length_units() {
        for (code, unit) in FlowUnits::ALL.iter().enumerate() {
            assert_eq!(flow_units_of_code(code as i32), Some(*unit));
        }
        assert_eq!(flow_units_of_code(11), None);
        assert_eq!(flow_units_of_code(-1), None);
        assert_eq!(FlowUnits::Afd.keyword(), "AFD");
        assert_eq!(metres_per_length_unit(FlowUnits::Gpm), 0.3048);
        assert_eq!(metres_per_length_unit(FlowUnits::Lps), 1.0);
        assert!((m3h_per_unit(FlowUnits::Gpm) - 0.227_126_0).abs() < 1e-7);
    }
}
