//! Scenarios as data (TOML): the network, the demand profile, the controller with its
//! parameters, duration, physics step, control period, seed, cost weights, local loop gains and
//! initial state. Paths are relative to the scenario file. Documented in `docs/scenarios.md`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agents::{CostWeights, LocalGains};
use hydraulics::Network;
use serde::{Deserialize, Serialize};

use crate::faults::Fault;
use crate::profile::DemandProfile;

/// The grid on which costs are sampled, whatever a controller's period (DESIGN.md §4), s.
pub const METRIC_PERIOD: f64 = 0.5;

/// The most physics steps a run or a simulation may take: 10⁸ (about 29 days at the default
/// 0.025 s; the 30-minute day takes 72,000).
pub const MAX_PHYSICS_STEPS: f64 = 1e8;

/// The most samples of a run's record on the [`METRIC_PERIOD`] grid: 10⁶, a duration of at most
/// 500,000 s (about 5.8 days). The record holds nine numbers per agent and sample (about 0.5 kB
/// a sample for the booster station's seven agents), all in memory.
pub const MAX_SAMPLES: f64 = 1e6;

/// A number as a message shows it: in exponent form when very large or very small (`1e300`,
/// `1e-12`), as written otherwise.
fn shown(x: f64) -> String {
    if x != 0.0 && x.is_finite() && !(1e-4..1e9).contains(&x.abs()) { format!("{x:e}") } else { format!("{x}") }
}

/// The number of physics steps of `dt` (s) in `duration` (s, ≥ 0): `dt` must be a positive
/// time that divides `duration` into whole steps, at most [`MAX_PHYSICS_STEPS`] of them. The
/// error names the field at fault (`duration` or `dt`) and says why.
pub fn physics_steps(duration: f64, dt: f64) -> Result<u64, (&'static str, String)> {
    if !(duration.is_finite() && duration >= 0.0) {
        return Err(("duration", format!("must be a time ≥ 0 (s), got {}", shown(duration))));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(("dt", format!("must be a positive number of seconds, got {}", shown(dt))));
    }
    let steps = duration / dt;
    if steps > MAX_PHYSICS_STEPS {
        return Err((
            "dt",
            format!(
                "{} s makes {steps:.3e} physics steps of the {} s; at most {MAX_PHYSICS_STEPS:.0e} (dt ≥ {:.3e} s)",
                shown(dt),
                shown(duration),
                duration / MAX_PHYSICS_STEPS
            ),
        ));
    }
    if !is_multiple(duration, dt) {
        return Err((
            "duration",
            format!(
                "must be a whole number of physics steps of dt = {} s, got {} s ({steps:.4} steps)",
                shown(dt),
                shown(duration)
            ),
        ));
    }
    Ok(steps.round() as u64)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    #[serde(default)]
    description: String,
    network: PathBuf,
    profile: PathBuf,
    duration: Option<f64>,
    #[serde(default = "default_dt")]
    dt: f64,
    #[serde(default = "default_control_period")]
    control_period: f64,
    #[serde(default)]
    seed: u64,
    controller: ControllerSection,
    #[serde(default)]
    weights: CostWeights,
    #[serde(default)]
    local: LocalGains,
    #[serde(default)]
    initial: Initial,
    #[serde(default)]
    disruptions: Vec<DisruptionRecord>,
    #[serde(default)]
    faults: Vec<Fault>,
}

/// A communication disruption as the scenario file writes it (see `docs/scenarios.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum DisruptionRecord {
    /// The agents split into groups at `at` (s), healed at `heal` (s) if given. Without
    /// `groups`, the subsystems of the network: each pump with the valves it serves (the
    /// paper's lower and upper subsystem); the central unit stays with the first group.
    Partition {
        at: f64,
        #[serde(skip_serializing_if = "Option::is_none")]
        heal: Option<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        groups: Option<Vec<Vec<String>>>,
    },
    /// Loss with probability `loss` and a delay of `delay` + U(0, `jitter`) seconds, on the
    /// `links` given (pairs of ids, `central` for the central unit) or on all.
    Impairment {
        #[serde(default)]
        at: f64,
        #[serde(skip_serializing_if = "Option::is_none")]
        heal: Option<f64>,
        #[serde(default)]
        loss: f64,
        #[serde(default)]
        delay: f64,
        #[serde(default)]
        jitter: f64,
        #[serde(default)]
        links: Vec<(String, String)>,
    },
}

fn default_dt() -> f64 {
    hydraulics::DEFAULT_DT
}
fn default_control_period() -> f64 {
    control::DEFAULT_CONTROL_PERIOD
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerSection {
    name: String,
    /// Numbers, or text for text-valued parameters (e.g. `policy = "FILE"`).
    #[serde(default)]
    parameters: BTreeMap<String, ParameterValue>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum ParameterValue {
    Number(f64),
    Text(String),
}

/// The state a run starts from: the steady state of these settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Initial {
    /// Opening of every valve (0: consumers idle before their demand starts).
    pub valve_opening: f64,
    /// Speed of every pump; the network file's own speeds if absent.
    pub pump_speed: Option<f64>,
}

impl Default for Initial {
    fn default() -> Self {
        Initial { valve_opening: 0.0, pump_speed: None }
    }
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub path: PathBuf,
    pub network_path: PathBuf,
    pub profile_path: PathBuf,
    pub network: Network,
    pub profile: DemandProfile,
    /// Simulated time (s).
    pub duration: f64,
    /// Physics step (s).
    pub dt: f64,
    /// Control period of the system controller (s).
    pub control_period: f64,
    pub seed: u64,
    pub controller: String,
    pub parameters: Vec<(String, f64)>,
    /// Text-valued controller parameters (name, value), e.g. a policy file.
    pub text_parameters: Vec<(String, String)>,
    pub weights: CostWeights,
    pub local: LocalGains,
    pub initial: Initial,
    pub disruptions: Vec<DisruptionRecord>,
    /// Technical faults of the plant and its sensors (`crate::faults`).
    pub faults: Vec<Fault>,
}

/// A scenario file that cannot be used: names the file and the field.
#[derive(Debug, thiserror::Error)]
#[error("{path}: field '{field}': {message}")]
pub struct ScenarioError {
    pub path: PathBuf,
    pub field: String,
    pub message: String,
}

impl Scenario {
    /// A scenario for `network` through `profile` (read from the files `network_path` and
    /// `profile_path`, relative to the scenario file `path`): `duration` s (the profile's length
    /// if `None`), constant pressure at safety factor 1, the default physics step, control
    /// period, cost weights and local loops, consumers idle at the start (as
    /// `data/scenarios/day30min.toml`).
    #[allow(clippy::too_many_arguments)]
    pub fn for_plant(
        name: &str,
        description: &str,
        path: PathBuf,
        network_path: PathBuf,
        profile_path: PathBuf,
        network: Network,
        profile: DemandProfile,
        duration: Option<f64>,
        seed: u64,
    ) -> Result<Self, ScenarioError> {
        let scenario = Scenario {
            name: name.to_string(),
            description: description.to_string(),
            duration: duration.unwrap_or(profile.duration()),
            path,
            network_path,
            profile_path,
            network,
            profile,
            dt: default_dt(),
            control_period: default_control_period(),
            seed,
            controller: "constant-pressure".into(),
            parameters: vec![("safety_factor".into(), 1.0)],
            text_parameters: Vec::new(),
            weights: CostWeights::default(),
            local: LocalGains::default(),
            initial: Initial::default(),
            disruptions: Vec::new(),
            faults: Vec::new(),
        };
        scenario.validate().map_err(|(field, message)| ScenarioError {
            path: scenario.path.clone(),
            field,
            message,
        })?;
        Ok(scenario)
    }

    /// The scenario as scenario-file text, every field explicit, naming its network and profile
    /// files as `network` and `profile` (paths relative to where the file is written);
    /// [`Scenario::load`] reads it back to the same scenario.
    pub fn to_toml(&self, network: &Path, profile: &Path) -> String {
        #[derive(Serialize)]
        struct File<'a> {
            name: &'a str,
            description: &'a str,
            network: &'a Path,
            profile: &'a Path,
            duration: f64,
            dt: f64,
            control_period: f64,
            seed: u64,
            controller: Controller<'a>,
            weights: CostWeights,
            local: LocalGains,
            initial: Initial,
            disruptions: &'a [DisruptionRecord],
            #[serde(skip_serializing_if = "<[Fault]>::is_empty")]
            faults: &'a [Fault],
        }
        #[derive(Serialize)]
        struct Controller<'a> {
            name: &'a str,
            parameters: BTreeMap<&'a str, toml::Value>,
        }
        let numbers = self.parameters.iter().map(|(k, v)| (k.as_str(), toml::Value::Float(*v)));
        let texts = self.text_parameters.iter().map(|(k, v)| (k.as_str(), toml::Value::String(v.clone())));
        let file = File {
            name: &self.name,
            description: &self.description,
            network,
            profile,
            duration: self.duration,
            dt: self.dt,
            control_period: self.control_period,
            seed: self.seed,
            controller: Controller { name: &self.controller, parameters: numbers.chain(texts).collect() },
            weights: self.weights,
            local: self.local,
            initial: self.initial,
            disruptions: &self.disruptions,
            faults: &self.faults,
        };
        // Plain data of numbers, strings and tables: nothing TOML cannot hold.
        let text = toml::to_string(&file).expect("a scenario is TOML data");
        format!("# Field reference: docs/scenarios.md. Run: fluidmas run THIS_FILE --out DIR\n{text}")
    }

    /// Read and validate a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            path: path.to_path_buf(),
            field: "-".into(),
            message: format!("cannot read the file: {e}"),
        })?;
        Self::parse(&text, path)
    }

    /// Parse and validate scenario-file text as if read from `path`: the network and profile
    /// files it names are read relative to `path`'s folder, and errors name `path`.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let fail =
            |field: &str, message: String| ScenarioError { path: path.to_path_buf(), field: field.into(), message };
        let file: ScenarioFile = toml::from_str(text).map_err(|e| fail("-", e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let network_path = dir.join(&file.network);
        let network = hydraulics::load_network(&network_path).map_err(|e| fail("network", e.to_string()))?;
        let profile_path = dir.join(&file.profile);
        let profile = DemandProfile::load(&profile_path).map_err(|e| fail("profile", e.to_string()))?;
        let (mut parameters, mut text_parameters) = (Vec::new(), Vec::new());
        for (k, v) in file.controller.parameters {
            match v {
                ParameterValue::Number(x) => parameters.push((k, x)),
                ParameterValue::Text(t) => text_parameters.push((k, t)),
            }
        }
        let scenario = Scenario {
            name: file.name,
            description: file.description,
            path: path.to_path_buf(),
            network_path,
            profile_path,
            duration: file.duration.unwrap_or(profile.duration()),
            network,
            profile,
            dt: file.dt,
            control_period: file.control_period,
            seed: file.seed,
            controller: file.controller.name,
            parameters,
            text_parameters,
            weights: file.weights,
            local: file.local,
            initial: file.initial,
            disruptions: file.disruptions,
            faults: file.faults,
        };
        scenario.validate().map_err(|(field, message)| fail(&field, message))?;
        Ok(scenario)
    }

    /// Use controller `name` with `parameters` instead of the file's (the file's parameters are
    /// kept only if it names the same controller; `parameters` override them).
    pub fn with_controller(mut self, name: &str, parameters: &[(String, f64)]) -> Result<Self, ScenarioError> {
        if name != self.controller {
            self.controller = name.to_string();
            self.parameters.clear();
            self.text_parameters.clear();
        }
        for (k, v) in parameters {
            match self.parameters.iter_mut().find(|(key, _)| key == k) {
                Some(slot) => slot.1 = *v,
                None => self.parameters.push((k.clone(), *v)),
            }
        }
        self.validate().map_err(|(field, message)| ScenarioError { path: self.path.clone(), field, message })?;
        Ok(self)
    }

    /// Set text-valued controller parameters (they override the file's).
    pub fn with_text_parameters(mut self, parameters: &[(String, String)]) -> Self {
        for (k, v) in parameters {
            match self.text_parameters.iter_mut().find(|(key, _)| key == k) {
                Some(slot) => slot.1 = v.clone(),
                None => self.text_parameters.push((k.clone(), v.clone())),
            }
        }
        self
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let fail = |field: &str, message: String| Err((field.to_string(), message));
        let positive = |field: &str, v: f64| -> Result<(), (String, String)> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                fail(field, format!("must be a positive number of seconds, got {}", shown(v)))
            }
        };
        positive("duration", self.duration)?;
        positive("dt", self.dt)?;
        let longest = MAX_SAMPLES * METRIC_PERIOD;
        if self.duration > longest {
            return fail(
                "duration",
                format!(
                    "at most {longest} s (a record of {MAX_SAMPLES:.0e} samples of {METRIC_PERIOD} s), got {}",
                    shown(self.duration)
                ),
            );
        }
        physics_steps(self.duration, self.dt).map_err(|(field, message)| (field.to_string(), message))?;
        positive("control_period", self.control_period)?;
        positive("local.period", self.local.period)?;
        for (field, period) in [("control_period", self.control_period), ("local.period", self.local.period)] {
            if period < self.dt || !is_multiple(period, self.dt) {
                return fail(field, format!("must be a whole multiple of dt = {} s, got {period}", self.dt));
            }
        }
        if !is_multiple(METRIC_PERIOD, self.dt) {
            return fail("dt", format!("must divide the {METRIC_PERIOD} s cost grid, got {}", self.dt));
        }
        let known: Vec<&str> = control::catalogue().iter().map(|c| c.name).collect();
        if !known.contains(&self.controller.as_str()) {
            return fail(
                "controller.name",
                format!("unknown controller '{}'; available: {}", self.controller, known.join(", ")),
            );
        }
        control::check_controller_parameters(&self.controller, &self.parameters, &self.text_parameters)
            .or_else(|e| fail("controller.parameters", e.to_string()))?;
        self.local.check().or_else(|e| fail(&format!("local.{}", e.field), e.to_string()))?;
        for column in &self.profile.valves {
            let is_valve = self
                .network
                .link(column)
                .is_some_and(|k| matches!(self.network.links[k].kind, hydraulics::LinkKind::Valve(_)));
            if !is_valve {
                return fail("profile", format!("column '{column}' is not a valve of network '{}'", self.network.name));
            }
        }
        for (field, w) in [("weights.pump", self.weights.pump), ("weights.valve", self.weights.valve)] {
            if !(w.is_finite() && w >= 0.0) {
                return fail(field, format!("must be ≥ 0, got {w}"));
            }
        }
        let v = self.initial.valve_opening;
        if !(0.0..=1.0).contains(&v) {
            return fail("initial.valve_opening", format!("must be in [0, 1], got {v}"));
        }
        let ids: Vec<&str> = self
            .network
            .links
            .iter()
            .filter(|l| l.kind.settable().is_some())
            .map(|l| l.id.as_str())
            .chain([agents::CENTRAL])
            .collect();
        for (k, d) in self.disruptions.iter().enumerate() {
            let field = |f: &str| format!("disruptions[{k}].{f}");
            let (at, heal) = match d {
                DisruptionRecord::Partition { at, heal, .. } | DisruptionRecord::Impairment { at, heal, .. } => {
                    (*at, *heal)
                }
            };
            if !(at.is_finite() && at >= 0.0) {
                return fail(&field("at"), format!("must be a time ≥ 0 (s), got {at}"));
            }
            if let Some(h) = heal
                && !(h.is_finite() && h > at)
            {
                return fail(&field("heal"), format!("must be a time after at = {at} s, got {h}"));
            }
            let named: Vec<&String> = match d {
                DisruptionRecord::Partition { groups, .. } => groups.iter().flatten().flatten().collect(),
                DisruptionRecord::Impairment { links, .. } => links.iter().flat_map(|(a, b)| [a, b]).collect(),
            };
            let what = if matches!(d, DisruptionRecord::Partition { .. }) { "groups" } else { "links" };
            if let Some(bad) = named.iter().find(|id| !ids.contains(&id.as_str())) {
                return fail(&field(what), format!("'{bad}' is no agent (agents: {})", ids.join(", ")));
            }
            if let DisruptionRecord::Impairment { loss, delay, jitter, .. } = d {
                if !(0.0..=1.0).contains(loss) {
                    return fail(&field("loss"), format!("must be a probability in [0, 1], got {loss}"));
                }
                for (f, v) in [("delay", delay), ("jitter", jitter)] {
                    if !(v.is_finite() && *v >= 0.0) {
                        return fail(&field(f), format!("must be ≥ 0 (s), got {v}"));
                    }
                }
            }
        }
        if let Some(n) = self.initial.pump_speed
            && !(n.is_finite() && n >= 0.0)
        {
            return fail("initial.pump_speed", format!("must be ≥ 0, got {n}"));
        }
        for (k, f) in self.faults.iter().enumerate() {
            f.check(&self.network).or_else(|e| fail(&format!("faults[{k}].{}", e.field), e.message))?;
        }
        Ok(())
    }
}

impl Scenario {
    /// The disruptions for the bus, with the default partition groups resolved for `agents`.
    pub fn bus_disruptions(&self, agents: &agents::Agents) -> Vec<agents::Disruption> {
        use agents::{Disruption, DisruptionKind};
        self.disruptions
            .iter()
            .map(|d| match d {
                DisruptionRecord::Partition { at, heal, groups } => Disruption {
                    from: *at,
                    until: *heal,
                    kind: DisruptionKind::Partition {
                        groups: groups.clone().unwrap_or_else(|| {
                            agents
                                .subsystems(&self.network)
                                .iter()
                                .map(|g| g.iter().map(|&i| agents.list[i].id.clone()).collect())
                                .collect()
                        }),
                    },
                },
                DisruptionRecord::Impairment { at, heal, loss, delay, jitter, links } => Disruption {
                    from: *at,
                    until: *heal,
                    kind: DisruptionKind::Impairment {
                        loss: *loss,
                        delay: *delay,
                        jitter: *jitter,
                        links: links.clone(),
                    },
                },
            })
            .collect()
    }
}

/// Whether `x` is a whole multiple of `step` (to rounding).
pub fn is_multiple(x: f64, step: f64) -> bool {
    let r = x / step;
    (r - r.round()).abs() < 1e-6
}

#[cfg(test)]
mod tests {
    use super::*;

    const DAY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml");

    /// A variant of the shipped day scenario written beside it (so its relative paths hold).
    fn variant(tag: &str, edit: impl Fn(String) -> String) -> Result<Scenario, ScenarioError> {
        let text = edit(std::fs::read_to_string(DAY).unwrap());
        let path = Path::new(DAY).with_file_name(format!(".test-{tag}-{}.toml", std::process::id()));
        std::fs::write(&path, text).unwrap();
        let result = Scenario::load(&path);
        std::fs::remove_file(&path).unwrap();
        result
    }

    fn field_of(tag: &str, edit: impl Fn(String) -> String) -> (String, String) {
        let e = variant(tag, edit).expect_err("must be rejected");
        (e.field.clone(), e.to_string())
    }

    #[test]
    fn a_written_scenario_reads_back_the_same() {
        let mut day = Scenario::load(DAY).unwrap();
        day.disruptions = vec![
            DisruptionRecord::Partition { at: 300.0, heal: Some(600.0), groups: None },
            DisruptionRecord::Impairment {
                at: 0.0,
                heal: None,
                loss: 0.25,
                delay: 0.1,
                jitter: 0.05,
                links: vec![("pump1".into(), "valve2".into())],
            },
        ];
        day.faults = vec![
            Fault {
                at: 600.0,
                end: None,
                kind: crate::faults::FaultKind::PumpTrip { pump: "pump2".into(), lockout: Some(120.0) },
            },
            Fault {
                at: 60.0,
                end: Some(90.0),
                kind: crate::faults::FaultKind::SensorNoise {
                    agent: "valve1".into(),
                    sensor: crate::faults::Sensor::Flow,
                    std: 0.05,
                },
            },
        ];
        day.description = "a \"quoted\" description".into();
        day.weights.valve = 0.75;
        day.initial.pump_speed = Some(0.8);
        let text = day.to_toml(Path::new("../networks/booster_station.toml"), Path::new("../profiles/day30min.csv"));
        let path = Path::new(DAY).with_file_name(format!(".test-written-{}.toml", std::process::id()));
        std::fs::write(&path, &text).unwrap();
        let back = Scenario::load(&path);
        std::fs::remove_file(&path).unwrap();
        let back = back.unwrap();
        assert_eq!(back.network, day.network);
        assert_eq!(back.profile, day.profile);
        assert_eq!((back.name, back.description, back.controller), (day.name, day.description, day.controller));
        assert_eq!(
            (back.duration, back.dt, back.control_period, back.seed),
            (day.duration, day.dt, day.control_period, day.seed)
        );
        assert_eq!(back.parameters, day.parameters);
        assert_eq!(back.text_parameters, day.text_parameters);
        assert_eq!((back.weights, back.local, back.initial), (day.weights, day.local, day.initial));
        assert_eq!(back.disruptions, day.disruptions);
        assert_eq!(back.faults, day.faults);
    }

    #[test]
    fn the_shipped_scenarios_load() {
        let s = Scenario::load(DAY).unwrap();
        assert_eq!((s.duration, s.dt, s.control_period), (1800.0, 0.025, 0.5));
        assert_eq!(s.controller, "constant-pressure");
        let s = Scenario::load(Path::new(DAY).with_file_name("startup30s.toml")).unwrap();
        assert_eq!(s.duration, 30.0);
    }

    #[test]
    fn rejects_an_unknown_controller() {
        let (field, msg) = field_of("ctl", |t| t.replace("name = \"constant-pressure\"", "name = \"pid-magic\""));
        assert_eq!(field, "controller.name");
        assert!(msg.contains("pid-magic") && msg.contains("constant-pressure"), "{msg}");
    }

    #[test]
    fn rejects_a_profile_for_a_valve_that_does_not_exist() {
        let csv = "time_s,valve1,valve9\n0,0.1,0.2\n0.5,0.1,0.2\n";
        let path = Path::new(DAY).with_file_name(format!(".test-profile-{}.csv", std::process::id()));
        std::fs::write(&path, csv).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let (field, msg) = field_of("prof", |t| t.replace("../profiles/day30min.csv", &name));
        std::fs::remove_file(&path).unwrap();
        assert_eq!(field, "profile");
        assert!(msg.contains("valve9"), "{msg}");
    }

    #[test]
    fn rejects_bad_times_and_values() {
        let (field, msg) = field_of("dur", |t| t.replace("duration = 1800.0", "duration = -5.0"));
        assert_eq!(field, "duration");
        assert!(msg.contains("-5"), "{msg}");
        let (field, _) = field_of("cp", |t| t.replace("control_period = 0.5", "control_period = 0.03"));
        assert_eq!(field, "control_period");
        let (field, _) = field_of("dt", |t| t.replace("dt = 0.025", "dt = 0.0"));
        assert_eq!(field, "dt");
        let (field, _) = field_of("init", |t| t.replace("valve_opening = 0.0", "valve_opening = 2.0"));
        assert_eq!(field, "initial.valve_opening");
        let (field, msg) = field_of("typo", |t| t.replace("seed = 2024", "sead = 2024"));
        assert!(field == "-" && msg.contains("sead"), "{msg}");
        let (field, _) = field_of("net", |t| t.replace("booster_station.toml", "nowhere.toml"));
        assert_eq!(field, "network");
    }

    #[test]
    fn rejects_durations_and_steps_a_run_cannot_take() {
        let (field, msg) = field_of("huge", |t| t.replace("duration = 1800.0", "duration = 1e300"));
        assert_eq!(field, "duration");
        assert!(msg.contains("1e300") && msg.contains("at most 500000"), "{msg}");
        let (field, msg) = field_of("tiny", |t| t.replace("dt = 0.025", "dt = 1e-12"));
        assert_eq!(field, "dt");
        assert!(msg.contains("1e-12") && msg.contains("1e8"), "{msg}");
        let (field, msg) = field_of("uneven", |t| t.replace("duration = 1800.0", "duration = 1800.01"));
        assert_eq!(field, "duration");
        assert!(msg.contains("whole number of physics steps"), "{msg}");
        assert_eq!(physics_steps(1800.0, 0.025), Ok(72_000));
        assert_eq!(physics_steps(0.0, 0.5), Ok(0));
        assert_eq!(physics_steps(10.0, 0.3).unwrap_err().0, "duration");
        assert_eq!(physics_steps(0.1, 0.5).unwrap_err().0, "duration");
        assert_eq!(physics_steps(10.0, 1e-12).unwrap_err().0, "dt");
    }

    #[test]
    fn rejects_negative_gains_and_parameters_of_the_wrong_kind() {
        let local = "\n[local]\nvalve_flow = { kp = -0.1, ki = 2.0 }\n";
        let (field, msg) = field_of("gain", |t| t + local);
        assert_eq!(field, "local.valve_flow.kp");
        assert!(msg.contains("-0.1"), "{msg}");
        let (field, msg) = field_of("param", |t| t.replace("safety_factor = 1.0", "safety_factor = \"big\""));
        assert_eq!(field, "controller.parameters");
        assert!(msg.contains("parameter 'safety_factor' of constant-pressure must be a number, got 'big'"), "{msg}");
    }

    #[test]
    fn reads_and_checks_disruptions() {
        let partition = "\n[[disruptions]]\ntype = \"partition\"\nat = 300.0\nheal = 600.0\n";
        let s = variant("dis", |t| t + partition).unwrap();
        assert_eq!(s.disruptions, vec![DisruptionRecord::Partition { at: 300.0, heal: Some(600.0), groups: None }]);
        let agents = agents::Agents::from_network(&s.network, &s.weights);
        let bus = s.bus_disruptions(&agents);
        let agents::DisruptionKind::Partition { groups } = &bus[0].kind else { panic!() };
        assert_eq!(groups[1], ["pump2", "valve4", "valve5"]);
        let (field, msg) = field_of("dis2", |t| t + &partition.replace("heal = 600.0", "heal = 100.0"));
        assert_eq!(field, "disruptions[0].heal", "{msg}");
        let (field, msg) =
            field_of("dis3", |t| t + &partition.replace("heal = 600.0", "groups = [[\"pump1\"], [\"pump7\"]]"));
        assert_eq!(field, "disruptions[0].groups");
        assert!(msg.contains("pump7"));
        let loss = "\n[[disruptions]]\ntype = \"impairment\"\nloss = 1.5\n";
        let (field, _) = field_of("dis4", |t| t + loss);
        assert_eq!(field, "disruptions[0].loss");
        let delay = "\n[[disruptions]]\ntype = \"impairment\"\ndelay = 0.1\nlinks = [[\"pump1\", \"central\"]]\n";
        assert!(variant("dis5", |t| t + delay).is_ok());
    }

    #[test]
    fn reads_and_checks_faults_naming_the_entry_and_field() {
        let trip = "\n[[faults]]\ntype = \"pump_trip\"\npump = \"pump2\"\nat = 600.0\n";
        let s = variant("fault", |t| t + trip).unwrap();
        assert_eq!(s.faults[0].name(), "pump_trip");
        let (field, msg) = field_of("fault2", |t| t + &trip.replace("pump2", "pump9"));
        assert_eq!(field, "faults[0].pump");
        assert!(msg.contains("'pump9' is no pump") && msg.contains("pump1, pump2"), "{msg}");
        let leak = "\n[[faults]]\ntype = \"leak\"\njunction = \"j3\"\ncoefficient = -1.0\nat = 0\n";
        let (field, msg) = field_of("fault3", |t| t + trip + leak);
        assert_eq!(field, "faults[1].coefficient");
        assert!(msg.contains("-1"), "{msg}");
        let (field, _) = field_of("fault4", |t| t + &trip.replace("at = 600.0", "at = 600.0\nend = 100.0"));
        assert_eq!(field, "faults[0].end");
        let (field, msg) = field_of("fault5", |t| t + &trip.replace("pump = ", "pmup = "));
        assert!(field == "-" && msg.contains("pmup"), "{msg}");
    }
}
