//! EPANET's units and its own conversion constants (EPANET 2.2/2.3 `types.h`, `input1.c`).
//!
//! EPANET computes internally in US units (ft, ft³/s) and converts every input on read with the
//! constants below; a file's flow unit also fixes its unit system: CFS, GPM, MGD, IMGD and AFD
//! are US (lengths, heads and elevations in ft, diameters in inches, D-W roughness in millifeet,
//! power in hp), LPS, LPM, MLD, CMH, CMD and CMS are SI (m, mm, mm, kW).
//!
//! fluidmas converts along EPANET's own path, so that fluidmas and EPANET see the same flow in
//! ft³/s: a flow q in the file's unit is q / `per_cfs` ft³/s, and one ft³/s is
//! 0.3048³ m³ · 3600 s/h = 101.94065 m³/h ([`M3H_PER_CFS`], the exact foot that EPANET's
//! hydraulics and the model's EPANET laws use). Because EPANET's CMHperCFS is 101.94, one CMH
//! reads as 1.0000063 m³/h; writing converts back exactly.

use crate::units::BAR_PER_METRE;

/// US gallons per minute in one ft³/s.
pub const GPM_PER_CFS: f64 = 448.831;
/// Acre-feet per day in one ft³/s.
pub const AFD_PER_CFS: f64 = 1.9837;
/// Million US gallons per day in one ft³/s.
pub const MGD_PER_CFS: f64 = 0.64632;
/// Million imperial gallons per day in one ft³/s.
pub const IMGD_PER_CFS: f64 = 0.5382;
/// Litres per second in one ft³/s.
pub const LPS_PER_CFS: f64 = 28.317;
/// Litres per minute in one ft³/s.
pub const LPM_PER_CFS: f64 = 1699.0;
/// Cubic metres per second in one ft³/s.
pub const CMS_PER_CFS: f64 = 0.028317;
/// Cubic metres per hour in one ft³/s (EPANET's constant).
pub const CMH_PER_CFS: f64 = 101.94;
/// Cubic metres per day in one ft³/s.
pub const CMD_PER_CFS: f64 = 2446.6;
/// Megalitres per day in one ft³/s.
pub const MLD_PER_CFS: f64 = 2.4466;
/// Cubic metres in one ft³.
pub const M3_PER_FT3: f64 = 0.028317;
/// Metres in one foot.
pub const M_PER_FT: f64 = 0.3048;
/// psi of one foot of water (specific gravity 1).
pub const PSI_PER_FT: f64 = 0.4333;
/// kPa in one psi.
pub const KPA_PER_PSI: f64 = 6.895;
/// bar in one psi.
pub const BAR_PER_PSI: f64 = 0.068948;
/// kW in one horsepower.
pub const KW_PER_HP: f64 = 0.7457;
/// m³/h in one ft³/s: 0.3048³ m³ · 3600 s/h = 101.94065 (EPANET's M3perFT3 = 0.028317 is
/// rounded; its hydraulics work in ft³/s and never use it).
pub const M3H_PER_CFS: f64 = M_PER_FT * M_PER_FT * M_PER_FT * 3600.0;

/// EPANET's flow units (`[OPTIONS] UNITS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FlowUnits {
    /// ft³/s
    Cfs,
    /// US gal/min (EPANET's default)
    #[default]
    Gpm,
    /// million US gal/day
    Mgd,
    /// million imperial gal/day
    Imgd,
    /// acre-ft/day
    Afd,
    /// L/s
    Lps,
    /// L/min
    Lpm,
    /// ML/day
    Mld,
    /// m³/h
    Cmh,
    /// m³/day
    Cmd,
    /// m³/s
    Cms,
}

/// The unit system a flow unit implies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnitSystem {
    /// ft, in, psi, hp
    Us,
    /// m, mm, m of head, kW
    Si,
}

impl FlowUnits {
    /// Every flow unit, in EPANET's order.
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

    /// The keyword written in `[OPTIONS] UNITS`.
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

    /// The flow unit a `[OPTIONS] UNITS` word names, matched as EPANET does (the word starts with
    /// the keyword, any case; `SI` is LPS).
    pub fn from_keyword(word: &str) -> Option<FlowUnits> {
        let named = FlowUnits::ALL.into_iter().find(|u| super::lex::is_keyword(word, u.keyword()));
        named.or_else(|| super::lex::is_keyword(word, "SI").then_some(FlowUnits::Lps))
    }

    /// How many of this unit make one ft³/s (EPANET's `xxxPerCFS`).
    pub fn per_cfs(self) -> f64 {
        match self {
            FlowUnits::Cfs => 1.0,
            FlowUnits::Gpm => GPM_PER_CFS,
            FlowUnits::Mgd => MGD_PER_CFS,
            FlowUnits::Imgd => IMGD_PER_CFS,
            FlowUnits::Afd => AFD_PER_CFS,
            FlowUnits::Lps => LPS_PER_CFS,
            FlowUnits::Lpm => LPM_PER_CFS,
            FlowUnits::Mld => MLD_PER_CFS,
            FlowUnits::Cmh => CMH_PER_CFS,
            FlowUnits::Cmd => CMD_PER_CFS,
            FlowUnits::Cms => CMS_PER_CFS,
        }
    }

    /// m³/h in one of this unit: Q [m³/h] = q · [`M3H_PER_CFS`] / `per_cfs`.
    pub fn to_m3_per_h(self) -> f64 {
        M3H_PER_CFS / self.per_cfs()
    }

    /// US for CFS, GPM, MGD, IMGD, AFD; SI for the others.
    pub fn system(self) -> UnitSystem {
        match self {
            FlowUnits::Cfs | FlowUnits::Gpm | FlowUnits::Mgd | FlowUnits::Imgd | FlowUnits::Afd => UnitSystem::Us,
            _ => UnitSystem::Si,
        }
    }
}

impl UnitSystem {
    /// Metres in one unit of length, elevation, head and tank level (ft or m).
    pub fn length_to_m(self) -> f64 {
        match self {
            UnitSystem::Us => M_PER_FT,
            UnitSystem::Si => 1.0,
        }
    }

    /// Metres in one unit of pipe and valve diameter (in or mm).
    pub fn diameter_to_m(self) -> f64 {
        match self {
            UnitSystem::Us => M_PER_FT / 12.0,
            UnitSystem::Si => 1e-3,
        }
    }

    /// Metres in one unit of Darcy–Weisbach roughness (millifeet or mm).
    pub fn roughness_to_m(self) -> f64 {
        self.length_to_m() * 1e-3
    }

    /// W of water power a `[PUMPS] POWER` pump delivers per unit written (hp or kW), as EPANET
    /// 2.2/2.3 runs it. In SI files EPANET converts the kW to hp on reading and divides by the same
    /// factor again where it builds the pump's curve (input1.c `convertunits`, then
    /// `constpowerpump`), so `POWER 15` lifts water with 15/0.7457 = 20.1 kW; fluidmas follows,
    /// so that an `.inp` file gives the answers EPANET gives (checked by the agreement test on
    /// `pumps.inp`).
    pub fn power_to_w(self) -> f64 {
        match self {
            UnitSystem::Us => KW_PER_HP * 1e3,
            UnitSystem::Si => 1e3 / KW_PER_HP,
        }
    }

    /// The pressure unit EPANET uses when `[OPTIONS] PRESSURE` is not given: psi or m.
    pub fn default_pressure(self) -> PressureUnits {
        match self {
            UnitSystem::Us => PressureUnits::Psi,
            UnitSystem::Si => PressureUnits::Meters,
        }
    }
}

/// EPANET's pressure units (`[OPTIONS] PRESSURE`): the unit of PRV/PSV/PBV settings, of
/// pressure-based controls, of the PDA pressures and of emitter coefficients' pressure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PressureUnits {
    Psi,
    Kpa,
    Meters,
    Bar,
    Feet,
}

impl PressureUnits {
    /// Every pressure unit.
    pub const ALL: [PressureUnits; 5] =
        [PressureUnits::Psi, PressureUnits::Kpa, PressureUnits::Meters, PressureUnits::Bar, PressureUnits::Feet];

    /// The keyword written in `[OPTIONS] PRESSURE`.
    pub fn keyword(self) -> &'static str {
        match self {
            PressureUnits::Psi => "PSI",
            PressureUnits::Kpa => "KPA",
            PressureUnits::Meters => "METERS",
            PressureUnits::Bar => "BAR",
            PressureUnits::Feet => "FEET",
        }
    }

    /// The pressure unit a word names (starts with the keyword, any case).
    pub fn from_keyword(word: &str) -> Option<PressureUnits> {
        PressureUnits::ALL.into_iter().find(|u| super::lex::is_keyword(word, u.keyword()))
    }

    /// Units of this pressure in one foot of water at specific gravity `sg` (EPANET's `pcf`):
    /// psi 0.4333·sg, kPa 6.895·0.4333·sg, bar 0.068948·0.4333·sg, m 0.3048, ft 1.
    pub fn per_ft(self, specific_gravity: f64) -> f64 {
        match self {
            PressureUnits::Psi => PSI_PER_FT * specific_gravity,
            PressureUnits::Kpa => KPA_PER_PSI * PSI_PER_FT * specific_gravity,
            PressureUnits::Bar => BAR_PER_PSI * PSI_PER_FT * specific_gravity,
            PressureUnits::Meters => M_PER_FT,
            PressureUnits::Feet => 1.0,
        }
    }

    /// Metres of water column in one unit of this pressure, as EPANET converts it.
    pub fn to_metres(self, specific_gravity: f64) -> f64 {
        M_PER_FT / self.per_ft(specific_gravity)
    }

    /// fluidmas bar in one unit of this pressure: EPANET's metres of head, then ρ g (DESIGN.md §2).
    pub fn to_bar(self, specific_gravity: f64) -> f64 {
        self.to_metres(specific_gravity) * BAR_PER_METRE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each EPANET factor against the physical value of the unit in m³/h (1 US gal = 3.785411784 L,
    /// 1 imp gal = 4.54609 L, 1 acre-ft = 1233.48184 m³): EPANET's constants hold 4–5 digits.
    #[test]
    fn every_flow_factor_is_epanets_and_close_to_the_physical_unit() {
        let physical = [
            (FlowUnits::Cfs, 0.028_316_846_592 * 3600.0),
            (FlowUnits::Gpm, 3.785_411_784e-3 * 60.0),
            (FlowUnits::Mgd, 3.785_411_784e3 / 24.0),
            (FlowUnits::Imgd, 4.546_09e3 / 24.0),
            (FlowUnits::Afd, 1_233.481_84 / 24.0),
            (FlowUnits::Lps, 3.6),
            (FlowUnits::Lpm, 0.06),
            (FlowUnits::Mld, 1e3 / 24.0),
            (FlowUnits::Cmh, 1.0),
            (FlowUnits::Cmd, 1.0 / 24.0),
            (FlowUnits::Cms, 3600.0),
        ];
        for (units, m3h) in physical {
            let f = units.to_m3_per_h();
            assert!(((f - m3h) / m3h).abs() < 3e-4, "{units:?}: {f} vs {m3h}");
            assert_eq!(f, 0.3048 * 0.3048 * 0.3048 * 3600.0 / units.per_cfs(), "{units:?}");
        }
        assert_eq!(FlowUnits::Gpm.per_cfs(), 448.831);
        assert_eq!(FlowUnits::Afd.per_cfs(), 1.9837);
        assert_eq!(FlowUnits::Mgd.per_cfs(), 0.64632);
        assert_eq!(FlowUnits::Imgd.per_cfs(), 0.5382);
        assert_eq!(FlowUnits::Lps.per_cfs(), 28.317);
        assert_eq!(FlowUnits::Lpm.per_cfs(), 1699.0);
        assert_eq!(FlowUnits::Mld.per_cfs(), 2.4466);
        assert_eq!(FlowUnits::Cmh.per_cfs(), 101.94);
        assert_eq!(FlowUnits::Cmd.per_cfs(), 2446.6);
        assert_eq!(FlowUnits::Cms.per_cfs(), 0.028317);
        // One CMH along EPANET's path is 101.94065 / 101.94 m³/h.
        assert!((FlowUnits::Cmh.to_m3_per_h() - 1.000_006_3).abs() < 1e-7);
    }

    #[test]
    fn unit_systems_and_keywords() {
        for units in FlowUnits::ALL {
            assert_eq!(FlowUnits::from_keyword(units.keyword()), Some(units));
            assert_eq!(FlowUnits::from_keyword(&units.keyword().to_lowercase()), Some(units));
        }
        assert_eq!(FlowUnits::from_keyword("si"), Some(FlowUnits::Lps));
        assert_eq!(FlowUnits::from_keyword("litres"), None);
        assert_eq!(FlowUnits::Gpm.system(), UnitSystem::Us);
        assert_eq!(FlowUnits::Afd.system(), UnitSystem::Us);
        assert_eq!(FlowUnits::Lps.system(), UnitSystem::Si);
        assert_eq!(FlowUnits::Cms.system(), UnitSystem::Si);
        assert_eq!(UnitSystem::Us.length_to_m(), 0.3048);
        assert!((UnitSystem::Us.diameter_to_m() - 0.0254).abs() < 1e-15);
        assert_eq!(UnitSystem::Si.diameter_to_m(), 1e-3);
        assert!((UnitSystem::Us.roughness_to_m() - 0.3048e-3).abs() < 1e-18);
        assert!((UnitSystem::Us.power_to_w() - 745.7).abs() < 1e-9);
        assert!((UnitSystem::Si.power_to_w() - 1e3 / 0.7457).abs() < 1e-9, "EPANET's kW, divided by 0.7457 twice");
        assert_eq!(UnitSystem::Us.default_pressure(), PressureUnits::Psi);
        assert_eq!(UnitSystem::Si.default_pressure(), PressureUnits::Meters);
    }

    #[test]
    fn pressure_factors() {
        // 1 psi = 1 / 0.4333 ft = 0.70344 m of water; 1 m = 1 m; 1 kPa = 0.10202 m; 1 bar = 10.202 m.
        assert!((PressureUnits::Psi.to_metres(1.0) - 0.3048 / 0.4333).abs() < 1e-12);
        assert!((PressureUnits::Psi.to_metres(1.0) - 0.703_439).abs() < 1e-6);
        assert_eq!(PressureUnits::Meters.to_metres(1.0), 1.0);
        assert_eq!(PressureUnits::Feet.to_metres(1.0), 0.3048);
        assert!((PressureUnits::Kpa.to_metres(1.0) - 0.102_021).abs() < 1e-6);
        assert!((PressureUnits::Bar.to_metres(1.0) - 10.2025).abs() < 1e-3);
        // Specific gravity 2: a psi is half the column.
        assert!((PressureUnits::Psi.to_metres(2.0) - 0.5 * 0.3048 / 0.4333).abs() < 1e-12);
        // To fluidmas bar through ρ g: 1 m → 0.0979 bar.
        assert!((PressureUnits::Meters.to_bar(1.0) - BAR_PER_METRE).abs() < 1e-15);
        for units in PressureUnits::ALL {
            assert_eq!(PressureUnits::from_keyword(units.keyword()), Some(units));
        }
    }
}
