//! The study of the paper's section 3, as data: which controllers it compares (the names the
//! other modules use), what it sweeps ([`Study`]), the scenarios it runs on ([`Scenarios`]) and
//! its runs, each once, with the labels of the report ([`Plan`]). Nothing here runs anything;
//! [`crate::reproduce`] runs a plan.

use std::path::Path;

use serde::Serialize;

use crate::profile;
use crate::scenario::{Scenario, ScenarioError};

/// The paper's new approaches, in the order of its Fig. 6.
pub const NEW_APPROACHES: [&str; 5] = ["mpc", "dmpc", "madrl-central", "madrl-partial", "market"];
/// The controllers of the 30-s start-up study (Fig. 8).
pub const STARTUP: [&str; 3] = ["dmpc", "madrl-partial", "market"];
/// The conventional strategies, each run for every safety factor (Fig. 7).
pub const CONVENTIONAL: [&str; 2] = ["constant-pressure", "proportional-pressure"];
/// The reference without control: valves fully open, pumps at full speed.
pub const UNCONTROLLED: &str = "uncontrolled";
/// The controllers of the fault sweep ("Technical faults"): every controller of the day table at
/// its default parameters (the conventional strategies at S = 1.0), the reference first.
pub const FAULTED: [&str; 9] = [
    UNCONTROLLED,
    CONVENTIONAL[0],
    CONVENTIONAL[1],
    OPTIMAL,
    NEW_APPROACHES[0],
    NEW_APPROACHES[1],
    NEW_APPROACHES[2],
    NEW_APPROACHES[3],
    NEW_APPROACHES[4],
];
/// The central controllers: run behind a [`control::CentralUnit`] (unless they already talk as
/// one), so that the partition cuts the upper subsystem off their commands (paper §2.5).
pub const CENTRAL: [&str; 2] = ["mpc", "optimal"];
/// The controller every cost is normalised to when it is available (the paper's choice).
pub const MPC: &str = "mpc";
/// The exact per-step optimum: the second normalisation of Fig. 6.
pub const OPTIMAL: &str = "optimal";
/// The controller of the communication-round sweep, and its parameter.
pub const DMPC: (&str, &str) = ("dmpc", "rounds");
/// The market and its bidding-round parameter (the paper found it has no influence).
pub const MARKET: (&str, &str) = ("market", "bidding_rounds");

/// The optimum on the MADRL agents' grid of M action levels (`optimal` with `levels = M`): the
/// floor of any discrete policy, which MADRL is measured against beside MPC. Its label in the
/// day table, and M.
pub fn optimal_grid() -> (String, f64) {
    let m = learning::env::EnvConfig::default().levels;
    (format!("{OPTIMAL} levels={m}"), m as f64)
}

/// The label of a conventional strategy at safety factor `s` in the day table.
pub fn conventional_label(name: &str, s: f64) -> String {
    format!("{name} S={s:.1}")
}

/// What the study runs: the length of the day runs and the sweeps.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Study {
    pub quick: bool,
    /// Simulated time of the day runs (s): the whole profile, or its start in quick mode.
    pub day_duration_s: f64,
    /// Safety factors S of the conventional strategies.
    pub safety_factors: Vec<f64>,
    /// DMPC communication rounds.
    pub dmpc_rounds: Vec<u32>,
    /// Market bidding rounds.
    pub bidding_rounds: Vec<u32>,
    /// Failure times of the disruption sweep (min).
    pub t_fail_min: Vec<f64>,
    /// The technical faults of the fault sweep ([`crate::sweep::sweep_fault`]) and their onsets
    /// (min), each fault from its onset to the end of the day.
    pub faults: Vec<String>,
    pub fault_onsets_min: Vec<f64>,
}

impl Study {
    /// The whole study, as the issue and the paper ask for it.
    pub fn full(day_duration_s: f64) -> Self {
        Study {
            quick: false,
            day_duration_s,
            safety_factors: vec![1.0, 1.1, 1.2, 1.3, 1.4, 1.5],
            dmpc_rounds: (0..=9).collect(),
            bidding_rounds: vec![1, 3, 5],
            t_fail_min: vec![1.0, 2.0, 3.0, 5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0],
            faults: crate::sweep::STANDARD_SWEEP_FAULTS.map(String::from).to_vec(),
            fault_onsets_min: vec![10.0],
        }
    }

    /// For CI: the first 2 minutes of the day (night), two failure times within them, DMPC with
    /// 0 and its default 4 rounds, the market with 1 and 5 (DMPC takes about 0.15 s per control
    /// step, so each of its runs is the most expensive job), a pump trip and a lost pump sensor
    /// at 0.5 min.
    pub fn quick() -> Self {
        Study {
            quick: true,
            day_duration_s: 120.0,
            dmpc_rounds: vec![0, 4],
            bidding_rounds: vec![1, 5],
            t_fail_min: vec![0.5, 1.0],
            faults: vec!["pump_trip".into(), "sensor_dropout".into()],
            fault_onsets_min: vec![0.5],
            ..Study::full(120.0)
        }
    }
}

/// The two scenarios of the study: the booster station's from the data folder
/// ([`Scenarios::load`]), or another plant's day and the start-up derived from it
/// ([`Scenarios::for_plant`]).
#[derive(Debug, Clone)]
pub struct Scenarios {
    pub day: Scenario,
    pub startup: Scenario,
}

impl Scenarios {
    /// Load `scenarios/day30min.toml` and `scenarios/startup30s.toml` from `data`.
    pub fn load(data: &Path) -> Result<Self, ScenarioError> {
        Ok(Scenarios {
            day: Scenario::load(data.join("scenarios/day30min.toml"))?,
            startup: Scenario::load(data.join("scenarios/startup30s.toml"))?,
        })
    }

    /// The study on the plant of the day scenario `day` (its network, profile, physics step,
    /// weights and partition), with the start-up [`startup_for`] derived from it.
    pub fn for_plant(day: &Path) -> Result<Self, ScenarioError> {
        let day = Scenario::load(day)?;
        let startup = startup_for(&day);
        Ok(Scenarios { day, startup })
    }

    /// The day scenario as the study runs it: truncated to [`Study::day_duration_s`].
    pub fn day_as_run(&self, study: &Study) -> Scenario {
        let mut day = self.day.clone();
        day.duration = study.day_duration_s.min(day.duration);
        day
    }

    /// The simulated time of a run on `profile` (s).
    pub fn duration_s(&self, profile: Profile, study: &Study) -> f64 {
        match profile {
            Profile::Day => study.day_duration_s.min(self.day.duration),
            Profile::Startup => self.startup.duration,
        }
    }
}

/// The start-up demand of each started consumer on the booster station (m³/h):
/// `scenarios/startup30s.toml`.
pub const STARTUP_DEMAND: f64 = 0.5;

/// The 30-s start-up (paper Fig. 8) on the plant of `day`: the day scenario (its network, physics
/// step, weights, local loops, consumers idle at the start) for 30 s through
/// [`profile::staggered_startup`] of its consumer valves — every other one starting to demand,
/// one after the other from 1 s to 21 s. Each demands [`STARTUP_DEMAND`] scaled as the plant's day
/// profile is scaled against the booster station's: × (mean peak per valve of `day`'s profile) /
/// (mean peak per valve of the default day profile, [`profile::DayProfileParams::default`]). On
/// the booster station's own day profile this is `scenarios/startup30s.toml`: valves 1, 3 and 5
/// at 1, 11 and 21 s, 0.5 m³/h each.
pub fn startup_for(day: &Scenario) -> Scenario {
    let mean_peak = |p: &profile::DemandProfile| {
        let peaks = p.max_per_valve();
        peaks.iter().sum::<f64>() / peaks.len().max(1) as f64
    };
    let reference = mean_peak(&profile::day_profile(&profile::DayProfileParams::default()));
    let demand = STARTUP_DEMAND * mean_peak(&day.profile) / reference;
    let valves: Vec<String> = day.network.valves().map(|(k, _)| day.network.links[k].id.clone()).collect();
    let profile = profile::staggered_startup(&valves, demand);
    let started: Vec<&str> = valves.iter().step_by(2).map(String::as_str).collect();
    Scenario {
        name: format!("{}-startup30s", day.name),
        description: format!(
            "30-second start-up derived from {}: {} start demanding {demand:.3} m³/h one after the other from 1 s \
             to 21 s",
            day.name,
            started.join(", ")
        ),
        profile_path: day.path.clone(),
        duration: profile.duration(),
        profile,
        disruptions: Vec::new(),
        faults: Vec::new(),
        ..day.clone()
    }
}

/// Which standard scenario a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// The 30-minute day (`scenarios/day30min.toml`, or the plant's day scenario), truncated to
    /// [`Study::day_duration_s`].
    Day,
    /// The 30-second start-up (`scenarios/startup30s.toml`, or [`startup_for`] the plant).
    Startup,
}

/// One run of the study: a scenario, a controller with its parameters (defaults filled in), the
/// failure time of a partition, if any, and the technical fault, if any.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    pub profile: Profile,
    pub controller: String,
    pub parameters: Vec<(String, f64)>,
    pub t_fail_min: Option<f64>,
    pub fault: Option<FaultRun>,
}

/// A technical fault of the fault sweep: its type ([`crate::sweep::sweep_fault`]) and onset
/// (min), lasting to the end of the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultRun {
    pub fault: String,
    pub onset_min: f64,
}

/// A controller's runs of the fault sweep: its name, its undisturbed run (its day run) and one
/// run per fault and onset.
pub type FaultRuns = (String, usize, Vec<(FaultRun, usize)>);

/// A controller's runs of the disruption sweep: its name, its undisrupted run and one run per
/// failure time (min).
pub type DisruptionRuns = (String, usize, Vec<(f64, usize)>);

/// The runs of the study, each once (a run asked for twice, e.g. the disruption sweep's
/// undisrupted run and the day run, is shared), and what each part of the study is made of
/// (indices into `runs`).
#[derive(Debug, Clone, Default)]
pub struct Plan {
    /// Each run with its folder below the output folder.
    pub runs: Vec<(RunSpec, String)>,
    /// The day table: a label per entry (`constant-pressure S=1.2`, `market`, …).
    pub day: Vec<(String, usize)>,
    pub startup: Vec<(String, usize)>,
    pub dmpc_rounds: Vec<(u32, usize)>,
    pub bidding_rounds: Vec<(u32, usize)>,
    pub disruption: Vec<DisruptionRuns>,
    pub faults: Vec<FaultRuns>,
}

impl Plan {
    /// Every run of `study`.
    pub fn new(study: &Study) -> Self {
        let mut plan = Plan::default();
        let day = |controller: &str, parameters: &[(&str, f64)]| RunSpec {
            profile: Profile::Day,
            controller: controller.to_string(),
            parameters: normalised(controller, parameters),
            t_fail_min: None,
            fault: None,
        };
        let day_entry = |plan: &mut Plan, label: String, spec: RunSpec| {
            let k = plan.add(spec, format!("runs/day/{}", folder_name(&label)));
            plan.day.push((label, k));
        };
        day_entry(&mut plan, UNCONTROLLED.into(), day(UNCONTROLLED, &[]));
        for name in CONVENTIONAL {
            for &s in &study.safety_factors {
                day_entry(&mut plan, conventional_label(name, s), day(name, &[("safety_factor", s)]));
            }
        }
        for name in NEW_APPROACHES.iter().chain(&[OPTIMAL]) {
            day_entry(&mut plan, name.to_string(), day(name, &[]));
        }
        let (grid, levels) = optimal_grid();
        day_entry(&mut plan, grid, day(OPTIMAL, &[("levels", levels)]));
        for name in STARTUP {
            let spec = RunSpec { profile: Profile::Startup, ..day(name, &[]) };
            let k = plan.add(spec, format!("runs/startup/{name}"));
            plan.startup.push((name.to_string(), k));
        }
        for &r in &study.dmpc_rounds {
            let k = plan.add(day(DMPC.0, &[(DMPC.1, r.into())]), format!("runs/dmpc-rounds/rounds_{r}"));
            plan.dmpc_rounds.push((r, k));
        }
        for &r in &study.bidding_rounds {
            let k = plan.add(day(MARKET.0, &[(MARKET.1, r.into())]), format!("runs/market-bidding/rounds_{r}"));
            plan.bidding_rounds.push((r, k));
        }
        for name in NEW_APPROACHES {
            let undisrupted = plan.add(day(name, &[]), format!("runs/day/{name}"));
            let failures = study
                .t_fail_min
                .iter()
                .map(|&t| {
                    let spec = RunSpec { t_fail_min: Some(t), ..day(name, &[]) };
                    (t, plan.add(spec, format!("runs/disruption/{name}/t_fail_{t}min")))
                })
                .collect();
            plan.disruption.push((name.to_string(), undisrupted, failures));
        }
        for name in FAULTED {
            let undisturbed = plan.add(day(name, &[]), format!("runs/day/{name}"));
            let mut faulted = Vec::new();
            for fault in &study.faults {
                for &onset_min in &study.fault_onsets_min {
                    let run = FaultRun { fault: fault.clone(), onset_min };
                    let spec = RunSpec { fault: Some(run.clone()), ..day(name, &[]) };
                    faulted.push((run, plan.add(spec, format!("runs/faults/{name}/{fault}_{onset_min}min"))));
                }
            }
            plan.faults.push((name.to_string(), undisturbed, faulted));
        }
        plan
    }

    /// The index of `spec`, added with `folder` if it is new.
    fn add(&mut self, spec: RunSpec, folder: String) -> usize {
        if let Some(k) = self.runs.iter().position(|(s, _)| *s == spec) {
            return k;
        }
        self.runs.push((spec, folder));
        self.runs.len() - 1
    }
}

/// `parameters` with the catalogue's defaults filled in, sorted by name, so that a run asked for
/// with and without its default values is the same run. A controller this build does not have
/// keeps what was given.
fn normalised(controller: &str, parameters: &[(&str, f64)]) -> Vec<(String, f64)> {
    let mut all: Vec<(String, f64)> = parameters.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    if let Some(info) = control::catalogue().into_iter().find(|c| c.name == controller) {
        for p in info.parameters {
            if !all.iter().any(|(k, _)| k == p.name) {
                all.push((p.name.to_string(), p.default));
            }
        }
    }
    all.sort_by(|a, b| a.0.cmp(&b.0));
    all
}

/// A label as a folder name: `constant-pressure S=1.2` → `constant-pressure_S1.2`.
fn folder_name(label: &str) -> String {
    label.replace(" S=", "_S").replace(' ', "_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_start_up_derived_from_the_booster_stations_day_is_the_shipped_one() {
        let data = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data"));
        let shipped = Scenarios::load(data).unwrap();
        let derived = startup_for(&shipped.day);
        assert_eq!(derived.duration, shipped.startup.duration);
        assert_eq!((derived.dt, derived.control_period), (shipped.startup.dt, shipped.startup.control_period));
        assert_eq!(derived.profile.valves, shipped.startup.profile.valves);
        assert_eq!(derived.profile.rows.len(), shipped.startup.profile.rows.len());
        for (a, b) in derived.profile.rows.iter().zip(&shipped.startup.profile.rows) {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-3, "{a:?} against {b:?}");
            }
        }
        assert!(derived.description.contains("valve1, valve3, valve5"), "{}", derived.description);
    }

    #[test]
    fn a_generated_building_starts_up_one_consumer_per_zone() {
        let spec = hydraulics::generate::BuildingSpec::new(2, 2, 1);
        let net = hydraulics::generate::building(&spec).unwrap();
        let peak = profile::scaled_peak(spec.consumers_per_pump());
        let day_profile = profile::day_profile(&profile::DayProfileParams::for_network(&net, peak, 3));
        let path = std::path::PathBuf::from("building.toml");
        let day = Scenario::for_plant("b", "", path.clone(), path.clone(), path, net, day_profile, None, 3).unwrap();
        let s = startup_for(&day);
        assert_eq!(s.profile.valves, ["zone1.valve1", "zone1.valve2", "zone2.valve1", "zone2.valve2"]);
        let start = |j: usize| s.profile.rows.iter().position(|r| r[j] > 0.0).map(|k| k as f64 * s.profile.step);
        assert_eq!((0..4).map(start).collect::<Vec<_>>(), [Some(1.0), None, Some(21.0), None]);
        // the demand scales with the plant's day profile against the booster station's
        let demand = s.profile.rows.last().unwrap()[0];
        assert!((0.3..0.7).contains(&demand), "{demand}");
        assert_eq!(s.duration, 30.0);
        assert!(s.disruptions.is_empty());
    }

    #[test]
    fn each_run_is_planned_once() {
        let study = Study::full(1800.0);
        let plan = Plan::new(&study);
        for (i, (a, _)) in plan.runs.iter().enumerate() {
            assert!(plan.runs[i + 1..].iter().all(|(b, _)| a != b), "{a:?} twice");
        }
        // the market's day run is its undisrupted run and its bidding_rounds = 1 run
        let market = plan.day.iter().find(|(l, _)| l == "market").unwrap().1;
        let (_, undisrupted, failures) = plan.disruption.iter().find(|(n, ..)| n == "market").unwrap();
        assert_eq!(*undisrupted, market);
        assert_eq!(plan.bidding_rounds[0], (1, market));
        assert_eq!(failures.len(), 10);
        assert_eq!(plan.day.len(), 1 + 12 + 6 + 1);
        // the fault sweep's undisturbed runs are the day runs: constant pressure's at S = 1.0
        let (_, undisturbed, faulted) = plan.faults.iter().find(|(n, ..)| n == "constant-pressure").unwrap();
        assert_eq!(plan.day.iter().find(|(l, _)| l == "constant-pressure S=1.0").unwrap().1, *undisturbed);
        assert_eq!(faulted.len(), study.faults.len() * study.fault_onsets_min.len());
        assert_eq!(plan.runs[faulted[0].1].1, "runs/faults/constant-pressure/pump_trip_10min");
        let folders: Vec<&String> = plan.runs.iter().map(|(_, f)| f).collect();
        assert!(folders.contains(&&"runs/day/constant-pressure_S1.2".to_string()), "{folders:?}");
    }
}
