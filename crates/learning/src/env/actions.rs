//! The discrete action spaces: M actions per agent.
//!
//! - **Levels** (the paper's, Eq. 8): action a sets the command of level a. A pump's levels are
//!   {0} ∪ M − 1 speeds evenly spaced in [n_min, n_max]; a valve's are M openings evenly spaced
//!   in [0, 1].
//! - **Δ-actions** (step δ > 0, M odd): action a changes the present command u by
//!   Δ_a = sign(k)·δ·3^(|k|−1), k = a − (M − 1)/2 (Δ = 0 for k = 0): with M = 7 and δ = 0.02,
//!   {−0.18, −0.06, −0.02, 0, +0.02, +0.06, +0.18}. A valve's opening is clamped to [0, 1]. A pump
//!   is off (0) or runs in [n_min, n_max]: from off, any Δ > 0 starts it at n_min; running, a
//!   speed that would fall below n_min stops it. The levels serve to draw start states.
//! - **Set points** (M ≥ 3) for the agents' local loops ([`agents::LocalLoops`], as the runner
//!   runs them): a valve's action a is the flow set point Q_set = f_a·d (m³/h) of its k_valve PI
//!   loop, d its own demand, with f_0 = 0 and f_j = 1 + ½·x_j·|x_j|, x_j evenly spaced in
//!   [−1, 1] for j = 1 … M − 1 (finer near 1; M = 10: 0.5, 0.72, 0.875, 0.97, 1, 1.03, 1.125,
//!   1.28, 1.5); a pump's action 0 stops it, action j ≥ 1 is the constant Δp set point (bar) of
//!   its pressure loop Δp_j = Δp(0, n_j), the shut-off head at the speed n_j of level j (so the
//!   set points are spaced like the levels' speeds, finer at low pressure). The levels serve to
//!   draw start states.
//! - **Pressure curves** (set points with proportional pump curves, M ≥ 3): the valves as for
//!   set points; a pump's action 0 stops it, action j ≥ 1 is the proportional pressure curve
//!   Δp_set = g_j·(Δp_0 + l_prop·Q) (bar, Q the pump's own flow in m³/h) of its pressure loop,
//!   (Δp_0, l_prop) a designed curve given per pump (proportional pressure's, from
//!   `control::design`) and g_j the valves' factors f_j (M = 10: 0.5 … 1.5, g_5 = 1: the
//!   designed curve itself).
//! - **Spans** ([`FactorSpans`]): the factors are f_j = 1 + s·x_j·|x_j| with a span s of their
//!   own for the valves and for the pumps' gains (default s = ½, the grid above). A smaller span
//!   puts the same M actions closer to 1: s = 0.1 gives the valves 0.9, 0.944, 0.975, 0.994, 1,
//!   1.006, 1.025, 1.056, 1.1 (M = 10), s = 0.25 the pumps 0.75, 0.859, 0.938, 0.984, 1, 1.016,
//!   1.063, 1.141, 1.25.

use agents::{Action, AgentKind, Agents};
use hydraulics::{LinkKind, Network};

use super::error::EnvError;

/// The spans s of the set points' factors f_j = 1 + s·x_j·|x_j| (module doc): the valves'
/// demand factors and the pumps' curve gains, each in (0, 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FactorSpans {
    pub valve: f64,
    pub pump: f64,
}

impl Default for FactorSpans {
    /// s = ½ for both: factors 0.5 … 1.5.
    fn default() -> Self {
        FactorSpans { valve: 0.5, pump: 0.5 }
    }
}

impl FactorSpans {
    /// Both spans in (0, 1) (so that every factor but f_0 is > 0), else the field that is not.
    pub fn check(&self) -> Result<(), EnvError> {
        for (field, s) in [("valve_span", self.valve), ("pump_span", self.pump)] {
            if !(s.is_finite() && s > 0.0 && s < 1.0) {
                return Err(EnvError::Config { field, value: s.to_string(), rule: "must be in (0, 1)" });
            }
        }
        Ok(())
    }
}

/// The command (relative speed or opening) of every level of every agent.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionLevels {
    /// `values[i][a]`: agent i's command for level a.
    values: Vec<Vec<f64>>,
    /// Δ of each action (Δ-actions), or empty (levels).
    steps: Vec<f64>,
    /// The smallest step δ of Δ-actions (0 for levels).
    delta: f64,
    /// Each agent's speed range [n_min, n_max] (pumps) or [0, 1] (valves), and whether it is a
    /// pump.
    range: Vec<(f64, f64, bool)>,
    /// Set points (set-point actions): `set_points[i][a]` is agent i's Δp set point (bar; pumps,
    /// unused for a = 0: off) or demand factor f_a (valves) of action a; empty otherwise.
    set_points: Vec<Vec<f64>>,
    /// Pressure curves: `slopes[i][a]` is pump i's slope (bar per m³/h) of action a (0 for
    /// valves and constant set points); empty otherwise.
    slopes: Vec<Vec<f64>>,
}

impl ActionLevels {
    /// `m` levels for each agent of `agents` on `network`; `m` ≥ 2.
    pub fn new(network: &Network, agents: &Agents, m: usize) -> Result<Self, EnvError> {
        if m < 2 {
            return Err(EnvError::Config { field: "levels", value: m.to_string(), rule: "must be at least 2" });
        }
        let spaced = |lo: f64, hi: f64, k: usize| -> Vec<f64> {
            (0..k).map(|j| if k == 1 { hi } else { lo + (hi - lo) * j as f64 / (k - 1) as f64 }).collect()
        };
        let range: Vec<(f64, f64, bool)> = agents
            .list
            .iter()
            .map(|a| match (&network.links[a.link].kind, a.kind) {
                (LinkKind::Pump(p), AgentKind::Pump) => (p.speed_min, p.speed_max, true),
                _ => (0.0, 1.0, false),
            })
            .collect();
        let values = range
            .iter()
            .map(
                |&(lo, hi, pump)| {
                    if pump { std::iter::once(0.0).chain(spaced(lo, hi, m - 1)).collect() } else { spaced(lo, hi, m) }
                },
            )
            .collect();
        Ok(ActionLevels { values, steps: Vec::new(), delta: 0.0, range, set_points: Vec::new(), slopes: Vec::new() })
    }

    /// Set-point actions: `m` ≥ 3 set points for each agent's local loop (the module's f_a of
    /// span `spans.valve`, and Δp_j); start states are drawn from `m` levels. A pump whose
    /// shut-off head is not finite (a constant-power pump) has no set-point grid and is
    /// refused, naming it.
    pub fn set_points(network: &Network, agents: &Agents, m: usize, spans: FactorSpans) -> Result<Self, EnvError> {
        if m < 3 {
            return Err(EnvError::Config { field: "levels", value: m.to_string(), rule: "set points need M ≥ 3" });
        }
        spans.check()?;
        let mut levels = ActionLevels::new(network, agents, m)?;
        let factors = set_point_factors(m, spans.valve);
        let mut set_points = Vec::with_capacity(agents.len());
        for (i, a) in agents.list.iter().enumerate() {
            set_points.push(match (&network.links[a.link].kind, a.kind) {
                (LinkKind::Pump(p), AgentKind::Pump) => {
                    let heads: Vec<f64> = levels.values[i].iter().map(|&n| p.shutoff_head(n)).collect();
                    if heads.iter().any(|h| !h.is_finite()) {
                        return Err(EnvError::Config {
                            field: "actions",
                            value: a.id.clone(),
                            rule: "set points need pumps of finite shut-off head",
                        });
                    }
                    heads
                }
                _ => factors.clone(),
            });
        }
        levels.set_points = set_points;
        Ok(levels)
    }

    /// Set points whose pump actions are pressure curves (the module's g_j·(Δp_0 + l_prop·Q),
    /// g of span `spans.pump`, the valves' f of span `spans.valve`): `curves[p]` = (Δp_0 bar,
    /// l_prop bar per m³/h) of the p-th pump in agent order, both finite and ≥ 0; `m` ≥ 3.
    pub fn pressure_curves(
        network: &Network,
        agents: &Agents,
        m: usize,
        curves: &[(f64, f64)],
        spans: FactorSpans,
    ) -> Result<Self, EnvError> {
        let pumps: Vec<usize> = agents.pumps().collect();
        if curves.len() != pumps.len() {
            return Err(EnvError::Config {
                field: "pump_curves",
                value: format!("{} curves", curves.len()),
                rule: "one (Δp_0, l_prop) per pump",
            });
        }
        if let Some((k, _)) =
            curves.iter().enumerate().find(|(_, (c, l))| !(c.is_finite() && l.is_finite() && *c >= 0.0 && *l >= 0.0))
        {
            return Err(EnvError::Config {
                field: "pump_curves",
                value: agents.list[pumps[k]].id.clone(),
                rule: "Δp_0 and l_prop must be finite and ≥ 0",
            });
        }
        if m < 3 {
            return Err(EnvError::Config { field: "levels", value: m.to_string(), rule: "set points need M ≥ 3" });
        }
        spans.check()?;
        let mut levels = ActionLevels::new(network, agents, m)?;
        levels.set_points = vec![set_point_factors(m, spans.valve); agents.len()];
        levels.slopes = vec![vec![0.0; m]; agents.len()];
        let gains = set_point_factors(m, spans.pump);
        for (&i, &(constant, slope)) in pumps.iter().zip(curves) {
            levels.set_points[i] = gains.iter().map(|g| g * constant).collect();
            levels.slopes[i] = gains.iter().map(|g| g * slope).collect();
        }
        Ok(levels)
    }

    /// Whether the actions are set points of the local loops.
    pub fn is_set_points(&self) -> bool {
        !self.set_points.is_empty()
    }

    /// What agent `agent` does for action `action`, given its own demand `demand` (m³/h) and its
    /// present command `present`: set points — a valve's flow set point f_a·d, a pump's stop or
    /// Δp set point ([`Action::Flow`], [`Action::PressureCurve`] of slope 0, [`Action::Direct`]
    /// 0); levels and Δ-actions — the command of [`ActionLevels::next`] ([`Action::Direct`]).
    pub fn action(&self, agent: usize, action: usize, demand: f64, present: f64) -> Action {
        let Some(points) = self.set_points.get(agent) else {
            return Action::Direct(self.next(agent, action, present));
        };
        let a = action.min(points.len() - 1);
        match (self.range[agent].2, a) {
            (true, 0) => Action::Direct(0.0),
            (true, _) => {
                Action::PressureCurve { constant: points[a], slope: self.slopes.get(agent).map_or(0.0, |s| s[a]) }
            }
            (false, _) => Action::Flow(points[a] * demand.max(0.0)),
        }
    }

    /// Δ-actions: `m` (odd, ≥ 3) changes of the present command with smallest step `delta` > 0
    /// (the module's Δ_a); start states are drawn from `m` levels.
    pub fn delta(network: &Network, agents: &Agents, m: usize, delta: f64) -> Result<Self, EnvError> {
        if m < 3 || m.is_multiple_of(2) {
            return Err(EnvError::Config {
                field: "levels",
                value: m.to_string(),
                rule: "Δ-actions need an odd M ≥ 3",
            });
        }
        if !(delta.is_finite() && delta > 0.0 && delta <= 1.0) {
            return Err(EnvError::Config { field: "delta", value: delta.to_string(), rule: "must be in (0, 1]" });
        }
        let mut levels = ActionLevels::new(network, agents, m)?;
        let half = (m - 1) / 2;
        levels.steps = (0..m)
            .map(|a| {
                let k = a as f64 - half as f64;
                if k == 0.0 { 0.0 } else { k.signum() * delta * 3f64.powf(k.abs() - 1.0) }
            })
            .collect();
        levels.delta = delta;
        Ok(levels)
    }

    /// The step δ of Δ-actions (0 for levels).
    pub fn step(&self) -> f64 {
        self.delta
    }

    /// Agent `agent`'s next command for action `action` when its present command is `present`:
    /// the level's command (levels), or the present one changed by Δ_action (Δ-actions).
    pub fn next(&self, agent: usize, action: usize, present: f64) -> f64 {
        let Some(&d) = self.steps.get(action.min(self.steps.len().saturating_sub(1))) else {
            return self.command(agent, action);
        };
        let (lo, hi, pump) = self.range[agent];
        if !pump {
            return (present + d).clamp(lo, hi);
        }
        if present < lo {
            // off: a rise starts the pump at n_min
            return if d > 0.0 { lo } else { 0.0 };
        }
        let u = present + d;
        if u < lo - 1e-12 { 0.0 } else { u.min(hi) }
    }

    /// Number of levels M (the same for every agent).
    pub fn levels(&self) -> usize {
        self.values.first().map_or(0, Vec::len)
    }

    /// Agent `agent`'s command for action `action` (clamped to the last level).
    pub fn command(&self, agent: usize, action: usize) -> f64 {
        let v = &self.values[agent];
        v[action.min(v.len() - 1)]
    }

    /// The level of agent `agent` nearest to command `u`.
    pub fn nearest(&self, agent: usize, u: f64) -> usize {
        let v = &self.values[agent];
        (0..v.len()).min_by(|&a, &b| (v[a] - u).abs().total_cmp(&(v[b] - u).abs())).unwrap_or(0)
    }
}

/// The valves' demand factors f_a of set points (and the pumps' curve gains g_a): f_0 = 0,
/// f_j = 1 + s·x_j·|x_j|, x_j evenly spaced in [−1, 1] for j = 1 … m − 1, s the span; `m` ≥ 3.
fn set_point_factors(m: usize, span: f64) -> Vec<f64> {
    std::iter::once(0.0)
        .chain((1..m).map(|j| {
            let x = -1.0 + 2.0 * (j - 1) as f64 / (m - 2) as f64;
            1.0 + span * x * x.abs()
        }))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pumps_have_zero_and_the_speed_range_valves_the_opening_range() {
        let net = hydraulics::booster_station();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let l = ActionLevels::new(&net, &agents, 10).unwrap();
        assert_eq!(l.levels(), 10);
        let p = agents.pumps().next().unwrap();
        let v = agents.valves().next().unwrap();
        assert_eq!(l.command(p, 0), 0.0);
        assert!((l.command(p, 1) - 0.4).abs() < 1e-12 && (l.command(p, 9) - 1.0).abs() < 1e-12);
        assert!((l.command(p, 2) - 0.475).abs() < 1e-12);
        assert_eq!((l.command(v, 0), l.command(v, 9)), (0.0, 1.0));
        assert!((l.command(v, 3) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(l.nearest(v, 0.34), 3);
        assert!(ActionLevels::new(&net, &agents, 1).is_err());
        assert_eq!(l.next(v, 4, 0.7), l.command(v, 4), "levels ignore the present command");
    }

    #[test]
    fn delta_actions_change_the_present_command_and_switch_pumps_at_n_min() {
        let check = |net: &Network| {
            let agents = Agents::from_network(net, &agents::CostWeights::default());
            let l = ActionLevels::delta(net, &agents, 7, 0.02).unwrap();
            let (p, v) = (agents.pumps().next().unwrap(), agents.valves().next().unwrap());
            let LinkKind::Pump(pump) = &net.links[agents.list[p].link].kind else { panic!("not a pump") };
            let (lo, hi) = (pump.speed_min, pump.speed_max);
            assert!((l.step() - 0.02).abs() < 1e-15);
            let changes: Vec<f64> = (0..7).map(|a| l.next(v, a, 0.5) - 0.5).collect();
            for (c, want) in changes.iter().zip([-0.18, -0.06, -0.02, 0.0, 0.02, 0.06, 0.18]) {
                assert!((c - want).abs() < 1e-12, "{changes:?}");
            }
            assert_eq!((l.next(v, 0, 0.1), l.next(v, 6, 0.9)), (0.0, 1.0));
            // pumps: off stays off or starts at n_min; below n_min stops; n_max caps
            assert_eq!((l.next(p, 2, 0.0), l.next(p, 3, 0.0), l.next(p, 4, 0.0)), (0.0, 0.0, lo));
            assert_eq!(l.next(p, 2, lo + 0.01), 0.0);
            assert!((l.next(p, 4, lo) - (lo + 0.02)).abs() < 1e-12);
            assert_eq!(l.next(p, 6, hi - 0.01), hi);
            assert!(ActionLevels::delta(net, &agents, 6, 0.02).is_err());
            assert!(ActionLevels::delta(net, &agents, 5, 0.0).is_err());
        };
        check(&hydraulics::booster_station());
        check(&hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap());
    }

    #[test]
    fn set_points_scale_a_valves_demand_and_give_pumps_the_shut_off_heads_of_the_speed_levels() {
        let check = |net: &Network| {
            let agents = Agents::from_network(net, &agents::CostWeights::default());
            let l = ActionLevels::set_points(net, &agents, 10, FactorSpans::default()).unwrap();
            assert!(l.is_set_points() && !ActionLevels::new(net, &agents, 10).unwrap().is_set_points());
            let (p, v) = (agents.pumps().next().unwrap(), agents.valves().next().unwrap());
            let LinkKind::Pump(pump) = &net.links[agents.list[p].link].kind else { panic!("not a pump") };
            assert_valve_factors(&l, v, [0.0, 0.5, 0.71875, 0.875, 0.96875, 1.0, 1.03125, 1.125, 1.28125, 1.5]);
            assert_eq!(l.action(p, 0, 0.0, 0.7), Action::Direct(0.0), "action 0 stops the pump");
            for a in 1..10 {
                let Action::PressureCurve { constant, slope } = l.action(p, a, 0.0, 0.7) else { panic!("{a}") };
                let n = l.command(p, a);
                assert!((constant - pump.shutoff_head(n)).abs() < 1e-12 && slope == 0.0);
            }
            assert!(ActionLevels::set_points(net, &agents, 2, FactorSpans::default()).is_err());
        };
        check(&hydraulics::booster_station());
        check(&hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap());
    }

    /// The plants the pump-curve tests run on: the booster station and a 2 × 2 building.
    fn curve_plants() -> [Network; 2] {
        [
            hydraulics::booster_station(),
            hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap(),
        ]
    }

    /// The agents of `net`, its pump agents, and one test curve per pump: Δp₀ = 0.1 + 0.01 k bar,
    /// slope 0.05 bar/(m³/h).
    fn with_test_curves(net: &Network) -> (Agents, Vec<usize>, Vec<(f64, f64)>) {
        let agents = Agents::from_network(net, &agents::CostWeights::default());
        let pumps: Vec<usize> = agents.pumps().collect();
        let curves = (0..pumps.len()).map(|k| (0.1 + 0.01 * k as f64, 0.05)).collect();
        (agents, pumps, curves)
    }

    /// Actions 0 … 9 of valve agent `v` set its flow to `factors` times its demand (0.4 m³/h).
    fn assert_valve_factors(l: &ActionLevels, v: usize, factors: [f64; 10]) {
        let got: Vec<f64> = (0..10)
            .map(|a| match l.action(v, a, 0.4, 0.3) {
                Action::Flow(q) => q / 0.4,
                other => panic!("{other:?}"),
            })
            .collect();
        for (f, w) in got.iter().zip(factors) {
            assert!((f - w).abs() < 1e-12, "{got:?}");
        }
    }

    /// Actions 1 … 9 of every pump scale its curve by `gains`.
    fn assert_gains(l: &ActionLevels, pumps: &[usize], curves: &[(f64, f64)], gains: [f64; 9]) {
        for (&p, &(c, s)) in pumps.iter().zip(curves) {
            for (a, g) in (1..10).zip(gains) {
                let Action::PressureCurve { constant, slope } = l.action(p, a, 0.0, 0.7) else { panic!("{a}") };
                assert!((constant - g * c).abs() < 1e-15 && (slope - g * s).abs() < 1e-15, "{a}");
            }
        }
    }

    #[test]
    fn pressure_curves_scale_the_designed_curve_and_keep_the_valves_set_points() {
        for net in &curve_plants() {
            let (agents, pumps, curves) = with_test_curves(net);
            let l = ActionLevels::pressure_curves(net, &agents, 10, &curves, FactorSpans::default()).unwrap();
            let constant = ActionLevels::set_points(net, &agents, 10, FactorSpans::default()).unwrap();
            assert!(l.is_set_points());
            let v = agents.valves().next().unwrap();
            for a in 0..10 {
                assert_eq!(l.action(v, a, 0.4, 0.3), constant.action(v, a, 0.4, 0.3));
            }
            assert_gains(&l, &pumps, &curves, [0.5, 0.71875, 0.875, 0.96875, 1.0, 1.03125, 1.125, 1.28125, 1.5]);
            for (&p, &(c, s)) in pumps.iter().zip(&curves) {
                assert_eq!(l.action(p, 0, 0.0, 0.7), Action::Direct(0.0), "action 0 stops the pump");
                assert_eq!(l.action(p, 5, 0.0, 0.7), Action::PressureCurve { constant: c, slope: s }, "g = 1");
            }
            assert!(
                ActionLevels::pressure_curves(net, &agents, 10, &curves[1..], FactorSpans::default()).is_err(),
                "one curve per pump"
            );
            let mut bad = curves.clone();
            bad[0].1 = f64::NAN;
            assert!(ActionLevels::pressure_curves(net, &agents, 10, &bad, FactorSpans::default()).is_err());
            assert!(ActionLevels::pressure_curves(net, &agents, 2, &curves, FactorSpans::default()).is_err());
        }
    }

    #[test]
    fn spans_put_the_valves_factors_and_the_pumps_gains_closer_to_one() {
        for net in &curve_plants() {
            let (agents, pumps, curves) = with_test_curves(net);
            let spans = FactorSpans { valve: 0.1, pump: 0.25 };
            let l = ActionLevels::pressure_curves(net, &agents, 10, &curves, spans).unwrap();
            let v = agents.valves().next().unwrap();
            assert_valve_factors(&l, v, [0.0, 0.9, 0.94375, 0.975, 0.99375, 1.0, 1.00625, 1.025, 1.05625, 1.1]);
            assert_gains(
                &l,
                &pumps,
                &curves,
                [0.75, 0.859375, 0.9375, 0.984375, 1.0, 1.015625, 1.0625, 1.140625, 1.25],
            );
            let constant = ActionLevels::set_points(net, &agents, 10, spans).unwrap();
            assert_eq!(constant.action(v, 3, 0.4, 0.3), l.action(v, 3, 0.4, 0.3), "the valves' span alone");
            for bad in [FactorSpans { valve: 0.0, pump: 0.5 }, FactorSpans { valve: 0.5, pump: 1.0 }] {
                let e = ActionLevels::pressure_curves(net, &agents, 10, &curves, bad).unwrap_err().to_string();
                assert!(e.contains("span"), "{e}");
            }
        }
    }
}
