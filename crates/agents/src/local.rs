//! Local controllers: a PID with output limits and anti-windup, and the local loops that turn an
//! agent's [`Action`] into a speed or opening command every local period — k_valve (flow set
//! point → opening), k_pump (flow set point → speed, with the on/off step at n_min) and pump
//! pressure control (Δp set point, constant or proportional to flow → speed).

use hydraulics::{LinkKind, Network};
use serde::{Deserialize, Serialize};

use crate::agent::{Action, AgentKind, Agents, Observation};

/// Gains of one PID: u = kp e + ki ∫e dt + kd de/dt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    pub kp: f64,
    /// 1/s
    pub ki: f64,
    /// s
    #[serde(default)]
    pub kd: f64,
}

/// A discrete PID in position form with output limits and anti-windup by conditional
/// integration: the integral is not advanced while the output is saturated and the error would
/// drive it further into saturation.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    pub gains: PidGains,
    pub out_min: f64,
    pub out_max: f64,
    integral: f64,
    previous_error: Option<f64>,
}

impl Pid {
    pub fn new(gains: PidGains, out_min: f64, out_max: f64) -> Self {
        Pid { gains, out_min, out_max, integral: out_min, previous_error: None }
    }

    /// Bumpless start: the next output continues from `output`.
    pub fn reset_to(&mut self, output: f64) {
        self.integral = output.clamp(self.out_min, self.out_max);
        self.previous_error = None;
    }

    /// One update with control error `error` after `dt` seconds; returns the limited output.
    pub fn update(&mut self, error: f64, dt: f64) -> f64 {
        let g = self.gains;
        let derivative = self.previous_error.map_or(0.0, |e| (error - e) / dt);
        self.previous_error = Some(error);
        let integral = self.integral + g.ki * error * dt;
        let raw = g.kp * error + integral + g.kd * derivative;
        let out = raw.clamp(self.out_min, self.out_max);
        let winding_up = (raw > self.out_max && error > 0.0) || (raw < self.out_min && error < 0.0);
        if !winding_up {
            self.integral = integral.clamp(self.out_min, self.out_max);
        }
        out
    }
}

/// Gains and period of the local loops (scenario section `[local]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalGains {
    /// Period of the local loops (s), a PLC cycle.
    pub period: f64,
    /// k_valve: flow error (m³/h) → opening.
    pub valve_flow: PidGains,
    /// Pump pressure control: Δp error (bar) → speed.
    pub pump_pressure: PidGains,
    /// k_pump: flow error (m³/h) → speed.
    pub pump_flow: PidGains,
    /// k_pump stops the pump for a flow set point at or below this (m³/h).
    pub pump_off_flow: f64,
}

impl Default for LocalGains {
    fn default() -> Self {
        LocalGains {
            period: 0.1,
            valve_flow: PidGains { kp: 0.1, ki: 2.0, kd: 0.0 },
            pump_pressure: PidGains { kp: 0.3, ki: 1.0, kd: 0.0 },
            pump_flow: PidGains { kp: 0.05, ki: 0.3, kd: 0.0 },
            pump_off_flow: 1e-3,
        }
    }
}

/// A local-loop setting that is negative, NaN or infinite: its field (e.g. `valve_flow.kp`) and
/// value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("field '{field}': must be a finite number ≥ 0, got {value}")]
pub struct GainError {
    pub field: String,
    pub value: f64,
}

impl LocalGains {
    /// Check the gains of every loop and `pump_off_flow`: finite and ≥ 0 (a negative gain turns
    /// the loop's feedback positive). The period is checked with the scenario's time step.
    pub fn check(&self) -> Result<(), GainError> {
        let loops =
            [("valve_flow", self.valve_flow), ("pump_pressure", self.pump_pressure), ("pump_flow", self.pump_flow)];
        let values = loops
            .iter()
            .flat_map(|(name, g)| [("kp", g.kp), ("ki", g.ki), ("kd", g.kd)].map(|(k, v)| (format!("{name}.{k}"), v)))
            .chain([("pump_off_flow".to_string(), self.pump_off_flow)]);
        for (field, value) in values {
            if !(value.is_finite() && value >= 0.0) {
                return Err(GainError { field, value });
            }
        }
        Ok(())
    }
}

/// Which local loop an agent's PID is running, so that a change of mode restarts it bumplessly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Direct,
    Flow,
    Pressure,
}

/// The local loops of all agents.
#[derive(Debug, Clone)]
pub struct LocalLoops {
    gains: LocalGains,
    actions: Vec<Action>,
    modes: Vec<Mode>,
    pids: Vec<Pid>,
    /// Speed range [n_min, n_max] of each pump agent ([0, 1] for valves).
    range: Vec<(f64, f64)>,
    commands: Vec<f64>,
}

impl LocalLoops {
    /// Loops for `agents`, starting from `initial` commands (one per link).
    pub fn new(network: &Network, agents: &Agents, gains: LocalGains, initial: &[f64]) -> Self {
        let range: Vec<(f64, f64)> = agents
            .list
            .iter()
            .map(|a| match &network.links[a.link].kind {
                LinkKind::Pump(p) => (p.speed_min, p.speed_max),
                _ => (0.0, 1.0),
            })
            .collect();
        let commands: Vec<f64> = agents.list.iter().map(|a| initial[a.link]).collect();
        LocalLoops {
            gains,
            actions: commands.iter().map(|&c| Action::Direct(c)).collect(),
            modes: vec![Mode::Direct; agents.len()],
            pids: agents.list.iter().map(|_| Pid::new(gains.valve_flow, 0.0, 1.0)).collect(),
            range,
            commands,
        }
    }

    pub fn period(&self) -> f64 {
        self.gains.period
    }

    /// The actions now in force, one per agent.
    pub fn actions(&self) -> &[Action] {
        &self.actions
    }

    /// Take a controller's new actions (`Hold` keeps the previous one).
    pub fn set_actions(&mut self, actions: &[Action]) {
        for (mine, new) in self.actions.iter_mut().zip(actions) {
            if *new != Action::Hold {
                *mine = *new;
            }
        }
    }

    /// One local period: the command (speed or opening) of every agent from its action and its
    /// observation.
    pub fn step(&mut self, agents: &Agents, observations: &[Observation]) -> &[f64] {
        let dt = self.gains.period;
        for (i, agent) in agents.list.iter().enumerate() {
            let o = observations[i];
            let (lo, hi) = self.range[i];
            let (mode, gains, error, limits) = match (self.actions[i], agent.kind) {
                (Action::Hold, _) => continue,
                (Action::Direct(u), _) => {
                    self.modes[i] = Mode::Direct;
                    self.commands[i] = u.clamp(0.0, hi);
                    continue;
                }
                (Action::Flow(q), AgentKind::Valve) => (Mode::Flow, self.gains.valve_flow, q - o.flow, (0.0, 1.0)),
                (Action::Flow(q), AgentKind::Pump) if q <= self.gains.pump_off_flow => {
                    // k_pump's discontinuity: no flow wanted, the pump stops.
                    self.modes[i] = Mode::Direct;
                    self.commands[i] = 0.0;
                    continue;
                }
                (Action::Flow(q), AgentKind::Pump) => (Mode::Flow, self.gains.pump_flow, q - o.flow, (lo, hi)),
                (Action::PressureCurve { constant, slope }, AgentKind::Pump) => {
                    let target = constant + slope * o.flow.max(0.0);
                    (Mode::Pressure, self.gains.pump_pressure, target - o.pressure_difference, (lo, hi))
                }
                (Action::PressureCurve { .. }, AgentKind::Valve) => continue, // not a valve's action
            };
            if self.modes[i] != mode {
                self.modes[i] = mode;
                self.pids[i] = Pid::new(gains, limits.0, limits.1);
                self.pids[i].reset_to(o.setting.max(limits.0));
            }
            self.commands[i] = self.pids[i].update(error, dt);
        }
        &self.commands
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pi_reaches_a_static_plant_and_limits_its_output() {
        // plant y = 2 u; set point 1 → u = 0.5
        let mut pid = Pid::new(PidGains { kp: 0.1, ki: 2.0, kd: 0.0 }, 0.0, 1.0);
        let mut u = 0.0;
        for _ in 0..200 {
            u = pid.update(1.0 - 2.0 * u, 0.1);
        }
        assert!((u - 0.5).abs() < 1e-9);
        // unreachable set point: output sits at its limit
        for _ in 0..200 {
            u = pid.update(5.0 - 2.0 * u, 0.1);
        }
        assert_eq!(u, 1.0);
    }

    #[test]
    fn anti_windup_lets_the_output_leave_saturation_at_once() {
        let mut pid = Pid::new(PidGains { kp: 0.0, ki: 1.0, kd: 0.0 }, 0.0, 1.0);
        for _ in 0..1000 {
            pid.update(10.0, 0.1); // long saturation at the top
        }
        // the error reverses: without anti-windup the integral (≈ 1000) would hold u at 1
        let u = pid.update(-1.0, 0.1);
        assert!(u < 1.0 && (u - 0.9).abs() < 1e-12, "{u}");
    }

    #[test]
    fn negative_nan_and_infinite_gains_are_refused_by_name() {
        assert_eq!(LocalGains::default().check(), Ok(()));
        let mut g = LocalGains::default();
        g.pump_pressure.ki = -1.0;
        assert_eq!(g.check(), Err(GainError { field: "pump_pressure.ki".into(), value: -1.0 }));
        let mut g = LocalGains::default();
        g.valve_flow.kp = f64::NAN;
        assert_eq!(g.check().unwrap_err().field, "valve_flow.kp");
        let mut g = LocalGains::default();
        g.pump_flow.kd = f64::INFINITY;
        assert_eq!(g.check().unwrap_err().field, "pump_flow.kd");
        let g = LocalGains { pump_off_flow: -1e-3, ..LocalGains::default() };
        assert_eq!(g.check().unwrap_err().field, "pump_off_flow");
    }

    #[test]
    fn reset_is_bumpless() {
        let mut pid = Pid::new(PidGains { kp: 0.5, ki: 1.0, kd: 0.0 }, 0.0, 1.0);
        pid.reset_to(0.37);
        assert!((pid.update(0.0, 0.1) - 0.37).abs() < 1e-15);
    }
}

#[cfg(test)]
mod loop_tests {
    use super::*;
    use crate::Observation;

    fn setup() -> (Network, Agents, LocalLoops) {
        let (net, agents) = crate::booster_station();
        let loops = LocalLoops::new(&net, &agents, LocalGains::default(), &net.initial_settings());
        (net, agents, loops)
    }

    fn obs(flow: f64, dp: f64, setting: f64) -> Observation {
        Observation { flow, pressure_difference: dp, power: 0.0, setting }
    }

    #[test]
    fn k_pump_stops_the_pump_for_no_flow_and_runs_it_within_its_range_otherwise() {
        let (_, agents, mut loops) = setup();
        let p1 = agents.index("pump1").unwrap();
        let mut actions = vec![Action::Hold; agents.len()];
        actions[p1] = Action::Flow(0.0);
        loops.set_actions(&actions);
        let o = vec![obs(1.0, 0.5, 0.8); agents.len()];
        assert_eq!(loops.step(&agents, &o)[p1], 0.0, "no flow wanted: off, not n_min");
        actions[p1] = Action::Flow(0.01);
        loops.set_actions(&actions);
        let o = vec![obs(0.0, 0.0, 0.0); agents.len()];
        let n = loops.step(&agents, &o)[p1];
        assert!((0.4..=1.0).contains(&n), "a running pump is at least at n_min: {n}");
        // a flow far above what it delivers: full speed, and no wind-up beyond it
        actions[p1] = Action::Flow(50.0);
        loops.set_actions(&actions);
        for _ in 0..100 {
            loops.step(&agents, &o);
        }
        assert_eq!(loops.step(&agents, &o)[p1], 1.0);
    }

    #[test]
    fn k_valve_opens_for_more_flow_and_pressure_control_follows_its_curve() {
        let (_, agents, mut loops) = setup();
        let (v1, p1) = (agents.index("valve1").unwrap(), agents.index("pump1").unwrap());
        let mut actions = vec![Action::Hold; agents.len()];
        actions[v1] = Action::Flow(0.5);
        actions[p1] = Action::PressureCurve { constant: 0.2, slope: 0.05 };
        loops.set_actions(&actions);
        let mut o = vec![obs(0.2, 0.3, 0.3); agents.len()];
        o[p1] = obs(2.0, 0.25, 0.7); // set point 0.2 + 0.05·2 = 0.3 > 0.25: speed up
        let c = loops.step(&agents, &o).to_vec();
        assert!(c[v1] > 0.3, "short of flow: opens ({})", c[v1]);
        assert!(c[p1] > 0.7, "short of pressure: speeds up ({})", c[p1]);
        o[p1] = obs(2.0, 0.35, c[p1]);
        let c2 = loops.step(&agents, &o)[p1];
        assert!(c2 < c[p1], "over pressure: slows down");
        // a direct command is passed through, limited to the range
        actions[v1] = Action::Direct(1.7);
        loops.set_actions(&actions);
        assert_eq!(loops.step(&agents, &o)[v1], 1.0);
    }
}
