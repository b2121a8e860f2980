//! Technical faults of a plant and of its agents' sensors: what breaks, when, and how the runner
//! (or any loop that steps a [`Simulator`], such as a soak test) applies it — to the plant and the
//! sensors, never through a controller. Scenario files list them as `[[faults]]`
//! (`docs/scenarios.md`, "Technical faults").
//!
//! A [`Fault`] is active from `at` (s) until `end` (s, exclusive; for ever without one):
//!
//! - actuators — [`FaultKind::PumpTrip`] (the drive is commanded to 0 and runs down through its
//!   actuator lag; it cannot restart until the end, or `lockout` s after `at`),
//!   [`FaultKind::PumpDegradation`] (head curve Δp'(Q, n) = f Δp(Q, n)),
//!   [`FaultKind::ValveStuck`] (held at its opening at onset, or moved to the given opening and
//!   held there), [`FaultKind::ValveFailsClosed`] and [`FaultKind::ValveFailsOpen`] (driven to
//!   0 or 1 through the actuator, as a spring return does). Every one but the degradation
//!   overrides the command the local loop gives, each physics step while active;
//! - sensors of one agent — bias (+b in the sensor's unit), drift (+r (t − at)), noise
//!   (+σ N(0, 1), seeded by the run's seed and the fault's place in the list), stuck (the given
//!   value, or the reading at onset) and dropout (NaN: the reading is missing), on one of
//!   [`Sensor`] (`dropout` without a sensor loses all four);
//! - the plant — [`FaultKind::Leak`] (an emitter q = C p^γ added at a junction) and
//!   [`FaultKind::DemandSurge`] (a consumer's demand × f);
//! - [`FaultKind::CentralCrash`]: the central unit is cut off the bus (a partition of the unit
//!   alone); agents behind it hear no command and hold their last one. Controllers without a
//!   central unit do not notice.
//!
//! Readings that are missing (not finite) after the sensor faults are replaced by the agent's
//! last good reading of that sensor (its signal conditioning: a PLC marks the value bad and
//! holds the last one); at the start of a run the plant's first reading is the last good one.
//! So no controller and no local loop ever sees NaN, and no NaN reaches a command or the solver.
//!
//! Use: [`FaultModel::new`] once, then per physics step at time t [`FaultModel::demands`] on the
//! demands, [`FaultModel::sense`] on each observation, [`FaultModel::plant`] after the commands
//! are set and before [`Simulator::step`]; [`FaultModel::disruptions`] for the bus;
//! [`FaultModel::windows`] says when each began and ended.

use agents::{AgentKind, Agents, CENTRAL, Disruption, DisruptionKind, Observation};
use hydraulics::{LinkKind, ModelError, Network, NodeKind, Quantity, Simulator};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::Error as _;
use serde::{Deserialize, Serialize};

/// One sensor of an agent (its [`Observation`] field).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensor {
    /// Flow Q (m³/h).
    Flow,
    /// Pressure difference (bar): rise across a pump, drop across a valve.
    Pressure,
    /// Electrical power (W).
    Power,
    /// Speed or opening (relative).
    Setting,
}

impl Sensor {
    const ALL: [Sensor; 4] = [Sensor::Flow, Sensor::Pressure, Sensor::Power, Sensor::Setting];

    /// Its name in a scenario file (`flow`, `pressure`, `power`, `setting`).
    pub fn name(self) -> &'static str {
        match self {
            Sensor::Flow => "flow",
            Sensor::Pressure => "pressure",
            Sensor::Power => "power",
            Sensor::Setting => "setting",
        }
    }

    fn reading(self, o: &mut Observation) -> &mut f64 {
        match self {
            Sensor::Flow => &mut o.flow,
            Sensor::Pressure => &mut o.pressure_difference,
            Sensor::Power => &mut o.power,
            Sensor::Setting => &mut o.setting,
        }
    }
}

/// What breaks (the `type` of a `[[faults]]` entry and its own fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum FaultKind {
    /// The pump's drive stops; it cannot restart while the fault lasts (`lockout` s after `at`
    /// if given instead of `end`).
    PumpTrip {
        pump: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lockout: Option<f64>,
    },
    /// Head curve scaled by `factor` f in (0, 1]: Δp'(Q, n) = f Δp(Q, n).
    PumpDegradation { pump: String, factor: f64 },
    /// The valve's actuator jams: at its opening at onset, or at `opening` (reached through its
    /// lag).
    ValveStuck {
        valve: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        opening: Option<f64>,
    },
    /// The valve is driven shut.
    ValveFailsClosed { valve: String },
    /// The valve is driven fully open.
    ValveFailsOpen { valve: String },
    /// The reading is off by `bias` (the sensor's unit).
    SensorBias { agent: String, sensor: Sensor, bias: f64 },
    /// The reading drifts by `rate` (the sensor's unit per s) from `at` on.
    SensorDrift { agent: String, sensor: Sensor, rate: f64 },
    /// Gaussian noise of standard deviation `std` (the sensor's unit) on the reading.
    SensorNoise { agent: String, sensor: Sensor, std: f64 },
    /// The reading freezes: at `value`, or at the reading at onset.
    SensorStuck {
        agent: String,
        sensor: Sensor,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        value: Option<f64>,
    },
    /// The reading is missing (NaN): of `sensor`, or of every sensor of the agent.
    SensorDropout {
        agent: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        sensor: Option<Sensor>,
    },
    /// A leak at a junction: an emitter of `coefficient` C (m³/h per bar^γ) added there.
    Leak { junction: String, coefficient: f64 },
    /// The consumer behind `valve` demands `factor` times its profile (≥ 0).
    DemandSurge { valve: String, factor: f64 },
    /// The central unit crashes: cut off the bus.
    CentralCrash,
}

/// A technical fault: what breaks, from `at` (s) until `end` (s, exclusive; for ever if none).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fault {
    pub at: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub end: Option<f64>,
    #[serde(flatten)]
    pub kind: FaultKind,
}

impl<'de> Deserialize<'de> for Fault {
    /// `at` and `end` (numbers of seconds) beside the fields of the [`FaultKind`] named by
    /// `type`; an unknown field is an error.
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let mut table = toml::Table::deserialize(deserializer)?;
        let mut time = |key: &str| match table.remove(key) {
            None => Ok(None),
            Some(toml::Value::Float(x)) => Ok(Some(x)),
            Some(toml::Value::Integer(i)) => Ok(Some(i as f64)),
            Some(v) => Err(D::Error::custom(format!("field '{key}': must be a time (s), got {v}"))),
        };
        let at = time("at")?.ok_or_else(|| D::Error::missing_field("at"))?;
        let end = time("end")?;
        let kind = FaultKind::deserialize(toml::Value::Table(table)).map_err(D::Error::custom)?;
        Ok(Fault { at, end, kind })
    }
}

/// A fault that does not fit the plant: the field at fault (`pump`, `at`, …) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("field '{field}': {message}")]
pub struct FaultError {
    pub field: String,
    pub message: String,
}

fn fault_error(field: &str, message: String) -> FaultError {
    FaultError { field: field.to_string(), message }
}

impl Fault {
    /// The name of its kind, as `type` writes it (`pump_trip`, …).
    pub fn name(&self) -> &'static str {
        match self.kind {
            FaultKind::PumpTrip { .. } => "pump_trip",
            FaultKind::PumpDegradation { .. } => "pump_degradation",
            FaultKind::ValveStuck { .. } => "valve_stuck",
            FaultKind::ValveFailsClosed { .. } => "valve_fails_closed",
            FaultKind::ValveFailsOpen { .. } => "valve_fails_open",
            FaultKind::SensorBias { .. } => "sensor_bias",
            FaultKind::SensorDrift { .. } => "sensor_drift",
            FaultKind::SensorNoise { .. } => "sensor_noise",
            FaultKind::SensorStuck { .. } => "sensor_stuck",
            FaultKind::SensorDropout { .. } => "sensor_dropout",
            FaultKind::Leak { .. } => "leak",
            FaultKind::DemandSurge { .. } => "demand_surge",
            FaultKind::CentralCrash => "central_crash",
        }
    }

    /// What it strikes: a component id, `agent.sensor` for a sensor, `central` for the unit.
    pub fn target(&self) -> String {
        match &self.kind {
            FaultKind::PumpTrip { pump, .. } | FaultKind::PumpDegradation { pump, .. } => pump.clone(),
            FaultKind::ValveStuck { valve, .. }
            | FaultKind::ValveFailsClosed { valve }
            | FaultKind::ValveFailsOpen { valve }
            | FaultKind::DemandSurge { valve, .. } => valve.clone(),
            FaultKind::SensorBias { agent, sensor, .. }
            | FaultKind::SensorDrift { agent, sensor, .. }
            | FaultKind::SensorNoise { agent, sensor, .. }
            | FaultKind::SensorStuck { agent, sensor, .. } => format!("{agent}.{}", sensor.name()),
            FaultKind::SensorDropout { agent, sensor } => match sensor {
                Some(s) => format!("{agent}.{}", s.name()),
                None => agent.clone(),
            },
            FaultKind::Leak { junction, .. } => junction.clone(),
            FaultKind::CentralCrash => CENTRAL.to_string(),
        }
    }

    /// When it stops (s): `end`, or `at` + `lockout` for a trip given a lock-out; `None`: never.
    pub fn end_time(&self) -> Option<f64> {
        match self.kind {
            FaultKind::PumpTrip { lockout: Some(l), .. } => Some(self.at + l),
            _ => self.end,
        }
    }

    /// Whether it is in force at time `t` (s): at ≤ t < end.
    pub fn active(&self, t: f64) -> bool {
        self.at <= t && self.end_time().is_none_or(|e| t < e)
    }

    /// Check it against `network`: its times, its numbers and that what it names is there.
    pub fn check(&self, network: &Network) -> Result<(), FaultError> {
        if !(self.at.is_finite() && self.at >= 0.0) {
            return Err(fault_error("at", format!("must be a time ≥ 0 (s), got {}", self.at)));
        }
        if let Some(e) = self.end
            && !(e.is_finite() && e > self.at)
        {
            return Err(fault_error("end", format!("must be a time after at = {} s, got {e}", self.at)));
        }
        let link_of = |field: &str, id: &str, want: AgentKind| {
            let ok = network.link(id).is_some_and(|k| {
                matches!(
                    (&network.links[k].kind, want),
                    (LinkKind::Pump(_), AgentKind::Pump) | (LinkKind::Valve(_), AgentKind::Valve)
                )
            });
            if ok {
                Ok(())
            } else {
                let names: Vec<&str> = match want {
                    AgentKind::Pump => network.pumps().map(|(k, _)| network.links[k].id.as_str()).collect(),
                    AgentKind::Valve => network.valves().map(|(k, _)| network.links[k].id.as_str()).collect(),
                };
                let kind = want.name();
                Err(fault_error(
                    field,
                    format!("'{id}' is no {kind} of network '{}' ({kind}s: {})", network.name, names.join(", ")),
                ))
            }
        };
        let agent = |id: &str| {
            let is_agent = network.link(id).is_some_and(|k| network.links[k].kind.settable().is_some());
            if is_agent {
                Ok(())
            } else {
                Err(fault_error("agent", format!("'{id}' is no agent (pump or valve) of network '{}'", network.name)))
            }
        };
        let finite = |field: &str, v: f64, unit: &str| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(fault_error(field, format!("must be a finite number ({unit}), got {v}")))
            }
        };
        match &self.kind {
            FaultKind::PumpTrip { pump, lockout } => {
                link_of("pump", pump, AgentKind::Pump)?;
                if let Some(l) = *lockout {
                    if self.end.is_some() {
                        return Err(fault_error("lockout", "give either end or lockout, not both".into()));
                    }
                    if !(l.is_finite() && l > 0.0) {
                        return Err(fault_error("lockout", format!("must be a positive time (s), got {l}")));
                    }
                }
                Ok(())
            }
            FaultKind::PumpDegradation { pump, factor } => {
                link_of("pump", pump, AgentKind::Pump)?;
                if *factor > 0.0 && *factor <= 1.0 {
                    Ok(())
                } else {
                    Err(fault_error("factor", format!("must be a head factor in (0, 1], got {factor}")))
                }
            }
            FaultKind::ValveStuck { valve, opening } => {
                link_of("valve", valve, AgentKind::Valve)?;
                match opening {
                    Some(u) if !(0.0..=1.0).contains(u) => {
                        Err(fault_error("opening", format!("must be an opening in [0, 1], got {u}")))
                    }
                    _ => Ok(()),
                }
            }
            FaultKind::ValveFailsClosed { valve } | FaultKind::ValveFailsOpen { valve } => {
                link_of("valve", valve, AgentKind::Valve)
            }
            FaultKind::SensorBias { agent: id, bias, .. } => {
                agent(id)?;
                finite("bias", *bias, "the sensor's unit")
            }
            FaultKind::SensorDrift { agent: id, rate, .. } => {
                agent(id)?;
                finite("rate", *rate, "the sensor's unit per s")
            }
            FaultKind::SensorNoise { agent: id, std, .. } => {
                agent(id)?;
                if std.is_finite() && *std >= 0.0 {
                    Ok(())
                } else {
                    Err(fault_error("std", format!("must be a standard deviation ≥ 0, got {std}")))
                }
            }
            FaultKind::SensorStuck { agent: id, value, .. } => {
                agent(id)?;
                value.map_or(Ok(()), |v| finite("value", v, "the sensor's unit"))
            }
            FaultKind::SensorDropout { agent: id, .. } => agent(id),
            FaultKind::Leak { junction, coefficient } => {
                let is_junction =
                    network.node(junction).is_some_and(|j| matches!(network.nodes[j].kind, NodeKind::Junction { .. }));
                if !is_junction {
                    return Err(fault_error(
                        "junction",
                        format!("'{junction}' is no junction of network '{}'", network.name),
                    ));
                }
                if coefficient.is_finite() && *coefficient > 0.0 {
                    Ok(())
                } else {
                    Err(fault_error(
                        "coefficient",
                        format!("must be a positive emitter coefficient (m³/h per bar^γ), got {coefficient}"),
                    ))
                }
            }
            FaultKind::DemandSurge { valve, factor } => {
                link_of("valve", valve, AgentKind::Valve)?;
                if factor.is_finite() && *factor >= 0.0 && *factor <= 100.0 {
                    Ok(())
                } else {
                    Err(fault_error("factor", format!("must be a demand factor in [0, 100], got {factor}")))
                }
            }
            FaultKind::CentralCrash => Ok(()),
        }
    }
}

/// When a fault of a run began and ended (s), as `faults.csv` and `summary.json` write it;
/// `None` where it did not begin, or did not end, within the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultWindow {
    /// Its place in the scenario's list (from 0).
    pub fault: usize,
    #[serde(rename = "type")]
    pub kind: String,
    pub target: String,
    pub began_s: Option<f64>,
    pub ended_s: Option<f64>,
}

/// A fault with what it names resolved to indices of the network and the agents, and its state.
#[derive(Debug, Clone)]
struct Armed {
    fault: Fault,
    /// The link it drives (actuator faults, a surge's valve) or the node (a leak).
    link: usize,
    node: usize,
    /// The agent whose sensor it strikes or whose demand it scales.
    agent: usize,
    /// A stuck valve's or sensor's value, taken at onset; `None` while inactive.
    held: Option<f64>,
    rng: ChaCha8Rng,
}

/// The faults of one run, armed against its network and agents.
#[derive(Debug, Clone)]
pub struct FaultModel {
    faults: Vec<Armed>,
    /// The plant as built, before any coefficient fault.
    original: Network,
    /// Which coefficient faults (degradations, leaks) the simulator has in force now.
    coefficients_in_force: Vec<bool>,
    /// Each agent's last good reading of each sensor ([`Sensor::ALL`] order); `None` before the
    /// first.
    last_good: Option<Vec<[f64; 4]>>,
}

impl FaultModel {
    /// Arm `faults` (each checked by [`Fault::check`]; the error says which, from 0) for a run
    /// of `network` with `agents`; the noise is seeded by `seed`.
    pub fn new(faults: &[Fault], network: &Network, agents: &Agents, seed: u64) -> Result<Self, (usize, FaultError)> {
        let armed = faults
            .iter()
            .enumerate()
            .map(|(i, f)| {
                f.check(network).map_err(|e| (i, e))?;
                let (mut link, mut node) = (usize::MAX, usize::MAX);
                let id = match &f.kind {
                    FaultKind::PumpTrip { pump: id, .. }
                    | FaultKind::PumpDegradation { pump: id, .. }
                    | FaultKind::ValveStuck { valve: id, .. }
                    | FaultKind::ValveFailsClosed { valve: id }
                    | FaultKind::ValveFailsOpen { valve: id }
                    | FaultKind::DemandSurge { valve: id, .. }
                    | FaultKind::SensorBias { agent: id, .. }
                    | FaultKind::SensorDrift { agent: id, .. }
                    | FaultKind::SensorNoise { agent: id, .. }
                    | FaultKind::SensorStuck { agent: id, .. }
                    | FaultKind::SensorDropout { agent: id, .. } => {
                        link = network.link(id).unwrap_or(usize::MAX);
                        Some(id)
                    }
                    FaultKind::Leak { junction, .. } => {
                        node = network.node(junction).unwrap_or(usize::MAX);
                        None
                    }
                    FaultKind::CentralCrash => None,
                };
                let agent = id.and_then(|id| agents.index(id)).unwrap_or(usize::MAX);
                Ok(Armed { fault: f.clone(), link, node, agent, held: None, rng: noise_rng(seed, i) })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(FaultModel {
            coefficients_in_force: vec![false; armed.len()],
            faults: armed,
            original: network.clone(),
            last_good: None,
        })
    }

    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// The model as [`FaultModel::new`] armed it, its noise seeded by `seed`: nothing held, no
    /// last good reading, no coefficient fault in force (for a simulator built anew from the
    /// intact network).
    pub fn restart(&mut self, seed: u64) {
        for (i, a) in self.faults.iter_mut().enumerate() {
            a.held = None;
            a.rng = noise_rng(seed, i);
        }
        self.coefficients_in_force.fill(false);
        self.last_good = None;
    }

    /// Scale the demands (one per agent, m³/h) in force at `t` by the surges active then.
    pub fn demands(&self, t: f64, demands: &mut [f64]) {
        for a in &self.faults {
            if let FaultKind::DemandSurge { factor, .. } = a.fault.kind
                && a.fault.active(t)
            {
                demands[a.agent] *= factor;
            }
        }
    }

    /// Turn what the sensors of every agent would read at `t` (`observations`, the plant's true
    /// values, one per agent) into what they do read: the active sensor faults, then every
    /// missing reading replaced by the last good one.
    pub fn sense(&mut self, t: f64, observations: &mut [Observation]) {
        let last_good = self.last_good.get_or_insert_with(|| {
            observations
                .iter()
                .map(|o| {
                    let mut o = *o;
                    Sensor::ALL.map(|s| *s.reading(&mut o))
                })
                .collect()
        });
        for a in &mut self.faults {
            if !a.fault.active(t) {
                a.held = None;
                continue;
            }
            let Some(o) = observations.get_mut(a.agent) else { continue };
            match a.fault.kind {
                FaultKind::SensorBias { sensor, bias, .. } => *sensor.reading(o) += bias,
                FaultKind::SensorDrift { sensor, rate, .. } => *sensor.reading(o) += rate * (t - a.fault.at),
                FaultKind::SensorNoise { sensor, std, .. } => *sensor.reading(o) += std * standard_normal(&mut a.rng),
                FaultKind::SensorStuck { sensor, value, .. } => {
                    let x = sensor.reading(o);
                    *x = *a.held.get_or_insert(value.unwrap_or(*x));
                }
                FaultKind::SensorDropout { sensor, .. } => match sensor {
                    Some(s) => *s.reading(o) = f64::NAN,
                    None => Sensor::ALL.iter().for_each(|s| *s.reading(o) = f64::NAN),
                },
                _ => {}
            }
        }
        for (o, good) in observations.iter_mut().zip(last_good.iter_mut()) {
            for (s, g) in Sensor::ALL.iter().zip(good.iter_mut()) {
                let x = s.reading(o);
                if x.is_finite() {
                    *g = *x;
                } else {
                    *x = *g;
                }
            }
        }
    }

    /// Apply the plant's faults at `t` to `sim`: the head curves and emitters of the faults in
    /// force (the solver set up again when that set changes), and the commands of tripped pumps
    /// and failed valves over whatever the local loops commanded. Call it after the commands of
    /// the step are set, before [`Simulator::step`].
    pub fn plant(&mut self, t: f64, sim: &mut Simulator) -> Result<(), ModelError> {
        let mut changed = false;
        for (a, in_force) in self.faults.iter().zip(&mut self.coefficients_in_force) {
            if matches!(a.fault.kind, FaultKind::PumpDegradation { .. } | FaultKind::Leak { .. }) {
                let active = a.fault.active(t);
                changed |= active != *in_force;
                *in_force = active;
            }
        }
        if changed {
            let mut network = self.original.clone();
            for (a, _) in self.faults.iter().zip(&self.coefficients_in_force).filter(|(_, on)| **on) {
                match a.fault.kind {
                    FaultKind::PumpDegradation { factor, .. } => {
                        if let LinkKind::Pump(pump) = &mut network.links[a.link].kind {
                            pump.scale_head(factor);
                        }
                    }
                    FaultKind::Leak { coefficient, .. } => {
                        if let NodeKind::Junction { emitter, .. } = &mut network.nodes[a.node].kind {
                            *emitter += coefficient;
                        }
                    }
                    _ => {}
                }
            }
            sim.set_coefficients(network)?;
        }
        for a in &mut self.faults {
            if !a.fault.active(t) {
                if matches!(a.fault.kind, FaultKind::ValveStuck { .. }) {
                    a.held = None;
                }
                continue;
            }
            let (quantity, command) = match a.fault.kind {
                FaultKind::PumpTrip { .. } => (Quantity::Speed, 0.0),
                FaultKind::ValveStuck { opening, .. } => {
                    let present = sim.actual_settings()[a.link];
                    (Quantity::Opening, *a.held.get_or_insert(opening.unwrap_or(present)))
                }
                FaultKind::ValveFailsClosed { .. } => (Quantity::Opening, 0.0),
                FaultKind::ValveFailsOpen { .. } => (Quantity::Opening, 1.0),
                _ => continue,
            };
            sim.set_command(a.link, quantity, command)?;
        }
        Ok(())
    }

    /// The bus disruptions of the faults: a central crash cuts the central unit off every agent
    /// from its `at` to its `end`.
    pub fn disruptions(&self) -> Vec<Disruption> {
        self.faults
            .iter()
            .filter(|a| a.fault.kind == FaultKind::CentralCrash)
            .map(|a| Disruption {
                from: a.fault.at,
                until: a.fault.end_time(),
                kind: DisruptionKind::Partition { groups: vec![Vec::new(), vec![CENTRAL.to_string()]] },
            })
            .collect()
    }

    /// When each fault began and ended within a run of `duration` s.
    pub fn windows(&self, duration: f64) -> Vec<FaultWindow> {
        self.faults
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let f = &a.fault;
                let began = (f.at < duration).then_some(f.at);
                FaultWindow {
                    fault: i,
                    kind: f.name().to_string(),
                    target: f.target(),
                    began_s: began,
                    ended_s: began.and(f.end_time().filter(|&e| e <= duration)),
                }
            })
            .collect()
    }
}

/// The faults act in every episode of the MADRL environment as in a run, at times into the
/// episode, their noise seeded by the episode's seed.
impl learning::env::EnvFaults for FaultModel {
    fn reset(&mut self, seed: u64) {
        self.restart(seed);
    }

    fn demands(&mut self, t: f64, demands: &mut [f64]) {
        FaultModel::demands(self, t, demands);
    }

    fn sense(&mut self, t: f64, observations: &mut [Observation]) {
        FaultModel::sense(self, t, observations);
    }

    fn plant(&mut self, t: f64, sim: &mut Simulator) -> Result<(), ModelError> {
        FaultModel::plant(self, t, sim)
    }

    fn boxed_clone(&self) -> Box<dyn learning::env::EnvFaults> {
        Box::new(self.clone())
    }
}

/// The noise generator of the fault at place `i` of a run (or episode) seeded by `seed`.
fn noise_rng(seed: u64, i: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// A draw of the standard normal distribution N(0, 1) (Box–Muller).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // in (0, 1]: ln stays finite
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Fault>, toml::de::Error> {
        #[derive(Deserialize)]
        struct File {
            faults: Vec<Fault>,
        }
        toml::from_str::<File>(text).map(|f| f.faults)
    }

    #[test]
    fn faults_read_from_toml_and_write_back() {
        let text = r#"
[[faults]]
type = "pump_trip"
pump = "pump2"
at = 600
lockout = 300.0

[[faults]]
type = "sensor_dropout"
agent = "valve3"
at = 10.0
end = 20.0

[[faults]]
type = "central_crash"
at = 5.0
"#;
        let faults = parse(text).unwrap();
        assert_eq!(
            faults[0],
            Fault { at: 600.0, end: None, kind: FaultKind::PumpTrip { pump: "pump2".into(), lockout: Some(300.0) } }
        );
        assert_eq!(faults[0].end_time(), Some(900.0));
        assert!(faults[0].active(600.0) && faults[0].active(899.9) && !faults[0].active(900.0));
        assert_eq!(faults[1].target(), "valve3");
        assert_eq!(faults[2].target(), "central");
        #[derive(Serialize)]
        struct File<'a> {
            faults: &'a [Fault],
        }
        let written = toml::to_string(&File { faults: &faults }).unwrap();
        assert_eq!(parse(&written).unwrap(), faults, "{written}");
        let unknown = parse("[[faults]]\ntype = \"leak\"\njunction = \"j1\"\ncoefficient = 1.0\nat = 0\nsize = 3\n");
        assert!(unknown.unwrap_err().to_string().contains("size"));
        let no_time = parse("[[faults]]\ntype = \"central_crash\"\n");
        assert!(no_time.unwrap_err().to_string().contains("at"));
        let bad_type = parse("[[faults]]\ntype = \"meteor\"\nat = 1\n");
        assert!(bad_type.unwrap_err().to_string().contains("meteor"));
    }

    #[test]
    fn a_fault_naming_what_is_not_there_or_a_bad_number_is_refused_by_field() {
        let net = hydraulics::booster_station();
        let check = |kind: FaultKind, end: Option<f64>| Fault { at: 10.0, end, kind }.check(&net);
        let e = check(FaultKind::PumpTrip { pump: "valve1".into(), lockout: None }, None).unwrap_err();
        assert_eq!(e.field, "pump");
        assert!(e.to_string().contains("'valve1' is no pump") && e.to_string().contains("pump1, pump2"), "{e}");
        let e = check(FaultKind::PumpTrip { pump: "pump1".into(), lockout: Some(5.0) }, Some(20.0)).unwrap_err();
        assert_eq!(e.field, "lockout");
        assert_eq!(check(FaultKind::CentralCrash, Some(5.0)).unwrap_err().field, "end");
        let e = check(FaultKind::PumpDegradation { pump: "pump1".into(), factor: 1.5 }, None).unwrap_err();
        assert!(e.field == "factor" && e.message.contains("1.5"), "{e}");
        let e = check(FaultKind::ValveStuck { valve: "valve1".into(), opening: Some(-0.1) }, None).unwrap_err();
        assert_eq!(e.field, "opening");
        let e = check(FaultKind::SensorNoise { agent: "j1".into(), sensor: Sensor::Flow, std: 0.1 }, None);
        assert_eq!(e.unwrap_err().field, "agent");
        let e = check(FaultKind::SensorBias { agent: "pump1".into(), sensor: Sensor::Flow, bias: f64::NAN }, None);
        assert_eq!(e.unwrap_err().field, "bias");
        let e = check(FaultKind::Leak { junction: "pump1".into(), coefficient: 1.0 }, None).unwrap_err();
        assert_eq!(e.field, "junction");
        let e = check(FaultKind::DemandSurge { valve: "valve1".into(), factor: -2.0 }, None).unwrap_err();
        assert_eq!(e.field, "factor");
        assert!(check(FaultKind::SensorDropout { agent: "pump2".into(), sensor: None }, Some(20.0)).is_ok());
    }

    #[test]
    fn sensors_lie_as_told_and_a_missing_reading_is_the_last_good_one() {
        let (net, agents) = agents::booster_station();
        let faults = [
            Fault {
                at: 1.0,
                end: Some(3.0),
                kind: FaultKind::SensorBias { agent: "valve1".into(), sensor: Sensor::Flow, bias: 0.2 },
            },
            Fault {
                at: 1.0,
                end: None,
                kind: FaultKind::SensorDrift { agent: "pump1".into(), sensor: Sensor::Pressure, rate: 0.01 },
            },
            Fault { at: 2.0, end: None, kind: FaultKind::SensorDropout { agent: "valve2".into(), sensor: None } },
            Fault {
                at: 0.0,
                end: None,
                kind: FaultKind::SensorStuck { agent: "valve3".into(), sensor: Sensor::Setting, value: None },
            },
        ];
        let mut model = FaultModel::new(&faults, &net, &agents, 7).unwrap();
        let truth = |x: f64| vec![Observation { flow: x, pressure_difference: x, power: x, setting: x }; agents.len()];
        let (v1, v2, v3, p1) = (2, 3, 4, 0);
        let mut o = truth(0.5);
        model.sense(0.0, &mut o);
        assert_eq!((o[v1].flow, o[v3].setting), (0.5, 0.5));
        let mut o = truth(0.6);
        model.sense(1.5, &mut o);
        assert!((o[v1].flow - 0.8).abs() < 1e-12 && (o[p1].pressure_difference - 0.605).abs() < 1e-12);
        assert_eq!((o[v2].flow, o[v3].setting), (0.6, 0.5), "stuck at the reading at onset");
        let mut o = truth(0.7);
        model.sense(2.5, &mut o);
        assert_eq!((o[v2].flow, o[v2].power, o[v2].setting), (0.6, 0.6, 0.6), "held at the last good");
        let mut o = truth(0.9);
        model.sense(3.0, &mut o);
        assert_eq!(o[v1].flow, 0.9, "the bias ended");
        assert!(o.iter().all(|o| [o.flow, o.pressure_difference, o.power, o.setting].iter().all(|x| x.is_finite())));
    }

    /// The MADRL environment of `net` with `faults` at times into every episode, stepped from a
    /// reset of seed 5 with every agent at level 9 for four periods: the observations after
    /// the reset and after each step, and the rewards.
    fn env_episode(net: &Network, faults: &[Fault]) -> (Vec<Vec<f32>>, Vec<f64>) {
        use learning::env::{EnvConfig, MultiAgentEnv, Task};
        let agents = Agents::from_network(net, &agents::CostWeights::default());
        let mut env = MultiAgentEnv::new(net.clone(), EnvConfig::default()).unwrap();
        if !faults.is_empty() {
            env = env.with_faults(Box::new(FaultModel::new(faults, net, &agents, 0).unwrap()));
        }
        env.reset(5).unwrap();
        let mut obs = vec![env.observations().to_vec()];
        let mut rewards = Vec::new();
        for _ in 0..4 {
            rewards.push(env.step(&vec![9; agents.len()]).unwrap().reward);
            obs.push(env.observations().to_vec());
        }
        (obs, rewards)
    }

    #[test]
    fn faults_act_in_the_madrl_environment_from_their_time_into_the_episode_on() {
        let building = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 2, 1)).unwrap();
        for net in [hydraulics::booster_station(), building] {
            let agents = Agents::from_network(&net, &agents::CostWeights::default());
            let pump = agents.list[agents.pumps().next().unwrap()].id.clone();
            let v = agents.valves().next().unwrap();
            let (intact_obs, intact_rewards) = env_episode(&net, &[]);
            // a trip at 1 s: the periods ending at 0.5 s and 1 s are the intact plant's
            let trip = Fault { at: 1.0, end: None, kind: FaultKind::PumpTrip { pump, lockout: None } };
            let (obs, rewards) = env_episode(&net, &[trip]);
            assert_eq!(obs[..3], intact_obs[..3], "{}", net.name);
            assert_eq!(rewards[..2], intact_rewards[..2]);
            assert!(obs[3] != intact_obs[3] && (rewards[2] - intact_rewards[2]).abs() > 1e-6, "{}", net.name);
            // every sensor of a valve lost from 1 s: it observes its last good readings (those at
            // 0.5 s), never NaN; the reward stays the plant's
            let dropout = Fault {
                at: 1.0,
                end: None,
                kind: FaultKind::SensorDropout { agent: agents.list[v].id.clone(), sensor: None },
            };
            let (obs, rewards) = env_episode(&net, &[dropout]);
            assert!(obs.iter().flatten().all(|x| x.is_finite()));
            assert_eq!(rewards, intact_rewards);
            let dim = obs[0].len() / agents.len();
            let own = |o: &[f32]| o[v * dim..v * dim + 4].to_vec();
            assert_eq!(own(&obs[1]), own(&intact_obs[1]));
            for o in &obs[2..] {
                assert_eq!(own(o), own(&intact_obs[1]), "{}: held at the reading at 0.5 s", net.name);
            }
            assert_ne!(own(&intact_obs[3]), own(&intact_obs[1]), "{}: the true readings move", net.name);
        }
    }

    #[test]
    fn noise_is_seeded_and_of_its_standard_deviation() {
        let (net, agents) = agents::booster_station();
        let fault = Fault {
            at: 0.0,
            end: None,
            kind: FaultKind::SensorNoise { agent: "pump2".into(), sensor: Sensor::Flow, std: 0.1 },
        };
        let draws = |seed: u64| {
            let mut model = FaultModel::new(std::slice::from_ref(&fault), &net, &agents, seed).unwrap();
            (0..4000)
                .map(|_| {
                    let mut o = vec![Observation::default(); agents.len()];
                    model.sense(1.0, &mut o);
                    o[1].flow
                })
                .collect::<Vec<f64>>()
        };
        let x = draws(3);
        assert_eq!(x, draws(3));
        assert_ne!(x, draws(4));
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let std = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
        assert!(mean.abs() < 0.01 && (std - 0.1).abs() < 0.005, "mean {mean}, std {std}");
    }

    #[test]
    fn a_tripped_pump_runs_down_and_a_leak_draws_water_until_repaired() {
        let (net, agents) = agents::booster_station();
        let (p2, v5) = (net.link("pump2").unwrap(), net.link("valve5").unwrap());
        let j = net.node("j3").unwrap();
        let faults = [
            Fault { at: 1.0, end: Some(6.0), kind: FaultKind::PumpTrip { pump: "pump2".into(), lockout: None } },
            Fault { at: 1.0, end: Some(6.0), kind: FaultKind::Leak { junction: "j3".into(), coefficient: 0.5 } },
            Fault { at: 0.0, end: None, kind: FaultKind::ValveStuck { valve: "valve5".into(), opening: None } },
        ];
        let mut model = FaultModel::new(&faults, &net, &agents, 0).unwrap();
        let mut settings = net.initial_settings();
        settings[v5] = 0.6;
        let mut sim = Simulator::with_settings(net.clone(), &settings, 0.025).unwrap();
        let mut leak_at_3 = 0.0;
        for k in 0..400 {
            let t = k as f64 * 0.025;
            // What the local loops ask: pump 2 at its speed, valve 5 wide open.
            sim.set_command(p2, Quantity::Speed, settings[p2]).unwrap();
            sim.set_command(v5, Quantity::Opening, 1.0).unwrap();
            model.plant(t, &mut sim).unwrap();
            sim.step().unwrap();
            if (t - 3.0).abs() < 1e-9 {
                leak_at_3 = sim.state().emitter_flows[j];
                assert!(sim.actual_settings()[p2] < 0.05, "tripped, running down: {}", sim.actual_settings()[p2]);
            }
        }
        assert!(leak_at_3 > 0.0);
        assert_eq!(sim.state().emitter_flows[j], 0.0, "repaired");
        assert_eq!(sim.network().nodes[j].emitter(), 0.0);
        assert!(sim.actual_settings()[p2] > 0.5, "released, the pump runs again");
        assert!((sim.actual_settings()[v5] - 0.6).abs() < 1e-12, "stuck where it was");
        let windows = model.windows(8.0);
        assert_eq!((windows[0].began_s, windows[0].ended_s), (Some(1.0), Some(6.0)));
        assert_eq!((windows[2].began_s, windows[2].ended_s), (Some(0.0), None));
        assert_eq!(model.windows(0.5)[0].began_s, None);
    }
}

/// Every controller through every kind of fault on a short window of the day, on the booster
/// station and on a generated building: the run completes, the outputs mark when the fault
/// began and ended, nothing is NaN, and the unmet demand is reported.
#[cfg(test)]
mod runs {
    use super::*;
    use crate::runner::{RunResult, run, run_with};
    use crate::scenario::{METRIC_PERIOD, Scenario};
    use rayon::prelude::*;

    const DAY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml");
    /// The window of the day the runs take: from 10 min (the morning rise) on, 30 s.
    const WINDOW_START: f64 = 600.0;
    const WINDOW: f64 = 30.0;
    /// Every fault starts at 8 s and ends at 22 s.
    const AT: f64 = 8.0;
    const END: f64 = 22.0;

    /// `scenario` from `WINDOW_START` s of its profile on, `WINDOW` s long.
    fn window(mut scenario: Scenario) -> Scenario {
        let skip = (WINDOW_START / scenario.profile.step).round() as usize;
        scenario.profile.rows.drain(..skip);
        scenario.duration = WINDOW;
        scenario
    }

    /// One fault of every kind, striking `pump` (a pump), `valve` (a consumer valve),
    /// `junction`; sensor faults on `valve`'s flow and `pump`'s pressure.
    fn every_kind(pump: &str, valve: &str, junction: &str) -> Vec<FaultKind> {
        let (p, v) = (pump.to_string(), valve.to_string());
        vec![
            FaultKind::PumpTrip { pump: p.clone(), lockout: None },
            FaultKind::PumpDegradation { pump: p.clone(), factor: 0.6 },
            FaultKind::ValveStuck { valve: v.clone(), opening: None },
            FaultKind::ValveFailsClosed { valve: v.clone() },
            FaultKind::ValveFailsOpen { valve: v.clone() },
            FaultKind::SensorBias { agent: v.clone(), sensor: Sensor::Flow, bias: 0.2 },
            FaultKind::SensorDrift { agent: p.clone(), sensor: Sensor::Pressure, rate: 0.01 },
            FaultKind::SensorNoise { agent: v.clone(), sensor: Sensor::Flow, std: 0.05 },
            FaultKind::SensorStuck { agent: p.clone(), sensor: Sensor::Pressure, value: None },
            FaultKind::SensorDropout { agent: v.clone(), sensor: None },
            FaultKind::Leak { junction: junction.to_string(), coefficient: 0.3 },
            FaultKind::DemandSurge { valve: v, factor: 1.5 },
            FaultKind::CentralCrash,
        ]
    }

    /// Whether every number of the record and of the summary is finite.
    fn all_finite(r: &RunResult) -> bool {
        let rec = &r.record;
        let series = [&rec.demand, &rec.flow, &rec.command, &rec.setting, &rec.pressure, &rec.power, &rec.cost];
        let s = &r.summary;
        series.iter().all(|x| x.iter().flatten().all(|v| v.is_finite()))
            && rec.global_cost.iter().all(|v| v.is_finite())
            && [s.total_cost, s.energy_kwh, s.flow_deviation_mean, s.flow_deviation_std, s.unmet_demand_m3]
                .iter()
                .all(|v| v.is_finite())
    }

    /// Run `base` with `controller` (and `text` parameters) once per fault of `kinds`, in
    /// parallel; panics naming the controller and the fault where a run fails a check.
    fn check_every_fault(base: &Scenario, controller: &str, text: &[(String, String)], kinds: &[FaultKind]) {
        let scenario = base.clone().with_controller(controller, &[]).unwrap().with_text_parameters(text);
        kinds.par_iter().for_each(|kind| {
            let mut s = scenario.clone();
            s.faults = vec![Fault { at: AT, end: Some(END), kind: kind.clone() }];
            let what = format!("{controller} / {}", s.faults[0].name());
            let result = if *kind == FaultKind::CentralCrash {
                run_with(&s, &crate::runner::behind_central_unit, &mut |_| {})
            } else {
                run(&s, &mut |_| {})
            };
            let r = result.unwrap_or_else(|e| panic!("{what}: {e}"));
            let w = &r.summary.faults;
            assert_eq!(w.len(), 1, "{what}");
            assert_eq!((w[0].began_s, w[0].ended_s), (Some(AT), Some(END)), "{what}");
            assert!(all_finite(&r), "{what}: a number is not finite");
            assert!(r.summary.unmet_demand_m3 >= 0.0, "{what}");
        });
    }

    #[test]
    fn every_controller_rides_out_every_fault_on_the_booster_station() {
        let day = window(Scenario::load(DAY).unwrap());
        let kinds = every_kind("pump2", "valve4", "j3");
        let names: Vec<&str> = control::catalogue().iter().map(|c| c.name).collect();
        for name in names {
            check_every_fault(&day, name, &[], &kinds);
        }
    }

    #[test]
    fn the_conventional_and_optimising_controllers_ride_out_every_fault_on_a_generated_building() {
        let spec = hydraulics::generate::BuildingSpec::new(2, 2, 1);
        let net = hydraulics::generate::building(&spec).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let peak = crate::profile::scaled_peak(spec.consumers_per_pump());
        let profile = crate::profile::day_profile(&crate::profile::DayProfileParams::for_network(&net, peak, 3));
        let path = std::path::PathBuf::from("building.toml");
        let day =
            Scenario::for_plant("b", "", path.clone(), path.clone(), path, net.clone(), profile, None, 3).unwrap();
        // A tiny surrogate of the building for MPC and DMPC (seeded; enough to plan with).
        let sampling = learning::Sampling { samples: 300, seed: 3, ..learning::Sampling::default() };
        let options = learning::TrainOptions { hidden: vec![8], epochs: 3, seed: 3, ..Default::default() };
        let surrogate = learning::Surrogate::fit(&net, &agents, &sampling, &options, &mut |_, _| {}).unwrap();
        let file = std::env::temp_dir().join(format!("fluidmas-faults-building-{}.safetensors", std::process::id()));
        surrogate.save(&file).unwrap();
        let text = [("surrogate".to_string(), file.to_string_lossy().to_string())];
        let day = window(day);
        let kinds = every_kind("zone2.pump", "zone2.valve1", "zone1.j2");
        for name in ["uncontrolled", "constant-pressure", "proportional-pressure", "market", "optimal"] {
            check_every_fault(&day, name, &[], &kinds);
        }
        for name in ["mpc", "dmpc"] {
            check_every_fault(&day, name, &text, &kinds);
        }
        std::fs::remove_file(&file).ok();
    }

    /// A controller that counts the non-finite numbers it is shown and that it commands.
    struct Watched {
        inner: Box<dyn control::Controller>,
        non_finite: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    }

    impl control::Controller for Watched {
        fn name(&self) -> &str {
            self.inner.name()
        }
        fn parameters(&self) -> Vec<(String, f64)> {
            self.inner.parameters()
        }
        fn topology(&self) -> agents::Topology {
            self.inner.topology()
        }
        fn control(
            &mut self,
            input: &control::ControlInput,
            bus: &mut dyn agents::Transport,
        ) -> control::ControlOutput {
            use agents::Action;
            let seen = input.observations.iter().flat_map(|o| [o.flow, o.pressure_difference, o.power, o.setting]);
            let out = self.inner.control(input, bus);
            let commanded = out.actions.iter().flat_map(|a| match *a {
                Action::Hold => vec![],
                Action::Direct(x) | Action::Flow(x) => vec![x],
                Action::PressureCurve { constant, slope } => vec![constant, slope],
            });
            let bad = seen.chain(input.demands.iter().copied()).chain(commanded).filter(|x| !x.is_finite()).count();
            self.non_finite.fetch_add(bad, std::sync::atomic::Ordering::Relaxed);
            out
        }
    }

    #[test]
    fn a_sensor_dropout_never_reaches_a_controller_a_command_or_the_solver() {
        let mut day = window(Scenario::load(DAY).unwrap());
        day.duration = 10.0;
        let agents = Agents::from_network(&day.network, &day.weights);
        // Every sensor of every agent lost from 2 s on.
        day.faults = agents
            .list
            .iter()
            .map(|a| Fault { at: 2.0, end: None, kind: FaultKind::SensorDropout { agent: a.id.clone(), sensor: None } })
            .collect();
        let names: Vec<&str> = control::catalogue().iter().map(|c| c.name).collect();
        names.par_iter().for_each(|name| {
            let s = day.clone().with_controller(name, &[]).unwrap();
            let non_finite = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
            let counter = non_finite.clone();
            let watch = move |inner: Box<dyn control::Controller>, _: &Agents| {
                Ok(Box::new(Watched { inner, non_finite: counter.clone() }) as Box<dyn control::Controller>)
            };
            let r = run_with(&s, &watch, &mut |_| {}).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(non_finite.load(std::sync::atomic::Ordering::Relaxed), 0, "{name}");
            assert!(all_finite(&r), "{name}");
        });
    }

    #[test]
    fn mpc_dmpc_and_optimal_find_a_tripped_pump_and_plan_it_stopped() {
        let mut day = window(Scenario::load(DAY).unwrap());
        day.faults =
            vec![Fault { at: AT, end: None, kind: FaultKind::PumpTrip { pump: "pump2".into(), lockout: None } }];
        ["mpc", "dmpc", "optimal"].par_iter().for_each(|name| {
            let r = run(&day.clone().with_controller(name, &[]).unwrap(), &mut |_| {}).unwrap();
            let p2 = r.agents.index("pump2").unwrap();
            let command_at = |t: f64| r.record.command[p2][(t / METRIC_PERIOD).round() as usize - 1];
            assert!(command_at(AT) > 0.3, "{name}: pump 2 runs before the trip ({})", command_at(AT));
            // Found out within a period or two of its fall, then planned stopped.
            for t in [AT + 2.0, AT + 5.0, WINDOW] {
                assert_eq!(command_at(t), 0.0, "{name} at {t} s");
            }
        });
    }
}
