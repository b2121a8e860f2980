//! Physical constants and the few unit conversions the crate needs.
//!
//! The whole crate works in the project's units (DESIGN.md §2): flow Q in m³/h, pressure p in bar
//! (gauge), height z in m, power P in W, time t in s. The solver's head variable is the
//! *piezometric pressure* H = p + ρ g z (bar), so every link law, pumps included, reads in bar and
//! m³/h and a height enters only through [`BAR_PER_METRE`]. The one place SI units appear is the
//! inertance of a water column, see [`pipe_inertance`].

/// Density of water ρ (kg/m³).
pub const WATER_DENSITY: f64 = 998.0;
/// Gravitational acceleration g (m/s²).
pub const GRAVITY: f64 = 9.81;
/// Pa per bar.
pub const PA_PER_BAR: f64 = 1e5;
/// Seconds per hour, for m³/h ↔ m³/s.
pub const SECONDS_PER_HOUR: f64 = 3600.0;
/// Pressure of one metre of water column: ρ g · 1e-5 ≈ 0.0979 bar/m.
pub const BAR_PER_METRE: f64 = WATER_DENSITY * GRAVITY / PA_PER_BAR;

/// Inertance of a rigid water column, I = ρ L / A, converted so that Δp [bar] = I · dQ/dt with
/// Q in m³/h and t in s: I [bar·s/(m³/h)] = ρ L / A [kg/m⁴] / (1e5 Pa/bar · 3600 s/h).
pub fn pipe_inertance(length_m: f64, area_m2: f64) -> f64 {
    WATER_DENSITY * length_m / area_m2 / (PA_PER_BAR * SECONDS_PER_HOUR)
}

/// Metres of water column → bar.
pub fn metres_to_bar(head_m: f64) -> f64 {
    head_m * BAR_PER_METRE
}

/// Bar → metres of water column.
pub fn bar_to_metres(pressure_bar: f64) -> f64 {
    pressure_bar / BAR_PER_METRE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_metre_of_water_is_about_0_0979_bar() {
        assert!((BAR_PER_METRE - 0.097_903_8).abs() < 1e-7);
        assert!((bar_to_metres(metres_to_bar(3.7)) - 3.7).abs() < 1e-12);
    }

    #[test]
    fn dn25_riser_inertance() {
        // ρ L / A = 998 · 0.5 / 4.91e-4 = 1.0163e6 kg/m⁴ → 2.823e-3 bar·s/(m³/h)
        let i = pipe_inertance(0.5, 4.91e-4);
        assert!((i - 2.8231e-3).abs() < 1e-6, "{i}");
    }
}
