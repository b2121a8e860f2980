//! The agents' cost functions (paper Eq. 3 and 4, DESIGN.md §4).

use serde::{Deserialize, Serialize};

/// Cost weights λ: the paper's λ_pump = 2, λ_valve = 1 (1/(m³/h))².
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostWeights {
    #[serde(default = "default_pump")]
    pub pump: f64,
    #[serde(default = "default_valve")]
    pub valve: f64,
}

fn default_pump() -> f64 {
    2.0
}
fn default_valve() -> f64 {
    1.0
}

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights { pump: default_pump(), valve: default_valve() }
    }
}

/// Pump agent cost c = λ ((P − P_min) / P_max)² (paper Eq. 3); P, P_min, P_max in W.
pub fn pump_cost(weight: f64, power: f64, power_min: f64, power_max: f64) -> f64 {
    let x = (power - power_min) / power_max;
    weight * x * x
}

/// Valve agent cost c = λ (Q_demand − Q_actual)² (paper Eq. 4); flows in m³/h.
pub fn valve_cost(weight: f64, demand: f64, actual: f64) -> f64 {
    let d = demand - actual;
    weight * d * d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pump_cost_by_hand() {
        // GF80 at full load: P = 233.1 W, P_min = 6.0431 W, P_max = 250 W:
        // 2 · ((233.1 − 6.0431) / 250)² = 2 · 0.9082276² = 1.6497547
        assert!((pump_cost(2.0, 233.1, 6.0431, 250.0) - 1.649_754_7).abs() < 1e-6);
        assert_eq!(pump_cost(2.0, 6.0431, 6.0431, 250.0), 0.0, "standby costs nothing");
    }

    #[test]
    fn valve_cost_by_hand() {
        // demand 0.5, delivered 0.3: 1 · 0.2² = 0.04; over-supply costs the same as under-supply
        assert!((valve_cost(1.0, 0.5, 0.3) - 0.04).abs() < 1e-15);
        assert!((valve_cost(1.0, 0.5, 0.7) - 0.04).abs() < 1e-15);
        assert!((valve_cost(3.0, 0.8, 0.0) - 1.92).abs() < 1e-12);
    }
}
