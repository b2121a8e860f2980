//! Time patterns (EPANET's `[PATTERNS]`): multipliers that step once per pattern time step.
//!
//! At run time t (s) the pattern period is p = ⌊(t + t_pattern_start) / Δt_pattern⌋ and a
//! pattern of n multipliers f₀ … f_{n−1} gives f_{p mod n}: it repeats when it runs out, as
//! EPANET's `demands()` does.

use super::error::PeriodError;

/// A named sequence of multipliers (dimensionless), one per pattern time step.
#[derive(Debug, Clone, PartialEq)]
pub struct Pattern {
    pub id: String,
    multipliers: Vec<f64>,
}

impl Pattern {
    /// A pattern of at least one finite multiplier (EPANET allows negative ones: a demand
    /// pattern may turn a demand into an inflow).
    pub fn new(id: impl Into<String>, multipliers: Vec<f64>) -> Result<Self, PeriodError> {
        let id = id.into();
        let item = format!("pattern '{id}'");
        if id.trim().is_empty() {
            return Err(PeriodError::invalid(item, "id", "must not be empty"));
        }
        if multipliers.is_empty() {
            return Err(PeriodError::invalid(item, "multipliers", "needs at least one multiplier"));
        }
        if let Some((k, m)) = multipliers.iter().enumerate().find(|(_, m)| !m.is_finite()) {
            return Err(PeriodError::invalid(item, "multipliers", format!("multiplier {k} is not a number ({m})")));
        }
        Ok(Pattern { id, multipliers })
    }

    pub fn multipliers(&self) -> &[f64] {
        &self.multipliers
    }

    /// The multiplier f_{p mod n} for pattern period `period` (see the module docs).
    pub fn multiplier(&self, period: u64) -> f64 {
        // `multipliers` is never empty (checked in `new`); the length fits a u64.
        self.multipliers[(period % self.multipliers.len() as u64) as usize]
    }
}

/// One demand category of a junction (EPANET's `[DEMANDS]`, or the demand of `[JUNCTIONS]`):
/// at pattern period p it draws base × f_p × the global demand multiplier (m³/h).
#[derive(Debug, Clone, PartialEq)]
pub struct DemandCategory {
    /// Id of the junction.
    pub junction: String,
    /// Base demand (m³/h); negative for an inflow.
    pub base: f64,
    /// The pattern's id; `None` takes the default pattern ([`super::Schedule::default_pattern`]).
    pub pattern: Option<String>,
}

/// A reservoir whose head follows a pattern: H(t) = H₀ × f_p, H₀ the reservoir's head in the
/// network (EPANET multiplies the reservoir's total head the same way).
#[derive(Debug, Clone, PartialEq)]
pub struct HeadPattern {
    pub reservoir: String,
    pub pattern: String,
}

/// A pump whose relative speed follows a pattern: n(t) = f_p; 0 stops the pump (EPANET's pump
/// `PATTERN`, applied at every hydraulic time before the controls).
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedPattern {
    pub pump: String,
    pub pattern: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multiplier_repeats_when_the_pattern_runs_out() {
        let p = Pattern::new("1", vec![1.0, 1.5, 0.5]).unwrap();
        let got: Vec<f64> = (0..7).map(|k| p.multiplier(k)).collect();
        assert_eq!(got, vec![1.0, 1.5, 0.5, 1.0, 1.5, 0.5, 1.0]);
    }

    #[test]
    fn empty_and_non_finite_patterns_are_rejected_by_name() {
        let e = Pattern::new("day", vec![]).unwrap_err().to_string();
        assert!(e.contains("pattern 'day'") && e.contains("multipliers"), "{e}");
        let e = Pattern::new("day", vec![1.0, f64::NAN]).unwrap_err().to_string();
        assert!(e.contains("multiplier 1"), "{e}");
    }
}
