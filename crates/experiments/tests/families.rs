//! Every controller on every generated plant family (issue #19): 60 s of each plant's generated
//! day profile from 08:00 (1 h = 75 s), the plant at rest at the start (pumps stopped, valves
//! shut), run by each controller that applies.
//!
//! Checked for every run: it runs; no number in the record is NaN; every command and setting
//! within its actuator's range (pumps 0 … n_max, below n_min off; valves 0 … 1); MPC and DMPC,
//! which plan their moves within a rate limit δ per control step, keep it; no message breaks a
//! controller's own topology. The cost bound: the optimal benchmark at or below every other, and
//! MPC, DMPC and the market below the best of constant and proportional pressure at S ∈ {1.0, 1.2}
//! on every family where they apply. The market, where it applies (a tree-fed building, pumps in series
//! or in parallel), has every valve with a demand buy at every negotiation; on the district's ring
//! main it is refused by name; the MADRL controllers, without a policy trained for the plant, are
//! refused with how to train one.
//!
//! MPC and DMPC run on a small surrogate trained here ([`surrogate_file`]), on the district with
//! the release rule on (`release=1`, docs/mpc.md).
//!
//! Measured (total cost; `cargo test --release -p experiments --test families -- --nocapture`
//! prints them; conventional: the best of the four):
//!
//! | plant | conventional | optimal | mpc | dmpc | market | uncontrolled |
//! |---|---|---|---|---|---|---|
//! | building 3 × 3 | 3.749 | 2.543 | 3.457 | 3.420 | 3.458 | 90.16 |
//! | building 2 × 3, 2 pumps in parallel | 4.377 | 3.160 | 4.234 | 4.333 | 4.059 | 83.04 |
//! | district 3 × 1 × 3 (ring main) | 0.6601 | 0.2775 | 0.2903 | 0.5525 | refused | 55.12 |
//!
//! DMPC over neighbourhoods (`neighbourhood=1`, docs/mpc.md) on the building 4 × 3: 3.631
//! (plant-wide DMPC 3.229, conventional 3.784), 720 messages a step against 1,200.

use std::collections::BTreeMap;
use std::path::PathBuf;

use agents::{AgentKind, Agents, CostWeights};
use experiments::profile::{DayProfileParams, day_profile, scaled_peak};
use experiments::scenario::Initial;
use experiments::{RunResult, Scenario, run};
use hydraulics::generate::{BuildingSpec, building, district};
use hydraulics::{LinkKind, Network};

/// Where in the day profile the window starts (s): 08:00, 1 h being 75 s, demand near its
/// morning plateau.
const START_S: f64 = 600.0;
/// Length of the window (s).
const WINDOW_S: f64 = 60.0;
/// Seed of the profile and of the scenario.
const SEED: u64 = 2024;

/// A plant of a family and the consumers one of its pumps or feed mains carries at most (what
/// `fluidmas generate` scales the peak demand by).
struct Plant {
    network: Network,
    consumers_per_pump: f64,
}

fn building_plant(zones: usize, valves: usize, parallel: usize) -> Plant {
    let spec = BuildingSpec::new(zones, valves, parallel);
    Plant { network: building(&spec).unwrap(), consumers_per_pump: spec.consumers_per_pump() }
}

fn district_plant(buildings: usize, zones: usize, valves: usize) -> Plant {
    let spec = BuildingSpec::new(zones, valves, 1);
    Plant { network: district(buildings, &spec).unwrap(), consumers_per_pump: (buildings * zones * valves) as f64 }
}

/// The plant's scenario as `fluidmas generate` writes it, cut to [`WINDOW_S`] from [`START_S`],
/// run by `controller` with `parameters` and `text` parameters.
fn scenario(plant: &Plant, controller: &str, parameters: &[(&str, f64)], text: &[(&str, String)]) -> Scenario {
    let net = &plant.network;
    let mut profile = day_profile(&DayProfileParams::for_network(net, scaled_peak(plant.consumers_per_pump), SEED));
    let first = (START_S / profile.step).round() as usize;
    let rows = (WINDOW_S / profile.step).round() as usize;
    profile.rows = profile.rows[first..first + rows].to_vec();
    let dir = std::env::temp_dir();
    let parameters: Vec<(String, f64)> = parameters.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    let text: Vec<(String, String)> = text.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    let mut scenario = Scenario::for_plant(
        &net.name,
        "generated plant, a window of its day profile",
        dir.join("scenario.toml"),
        dir.join("network.toml"),
        dir.join("profile.csv"),
        net.clone(),
        profile,
        Some(WINDOW_S),
        SEED,
    )
    .unwrap()
    .with_controller(controller, &parameters)
    .unwrap()
    .with_text_parameters(&text);
    // The plant at rest: pumps stopped, consumers' valves shut.
    scenario.initial = Initial { valve_opening: 0.0, pump_speed: Some(0.0) };
    scenario
}

/// A small surrogate of the plant (8,000 samples, two hidden layers of 48, 100 epochs, seeded), written to a
/// file of the temporary folder for the registry's `surrogate` parameter.
fn surrogate_file(net: &Network) -> PathBuf {
    let agents = Agents::from_network(net, &CostWeights::default());
    let sampling = learning::Sampling { samples: 8000, seed: 7, ..learning::Sampling::default() };
    let options = learning::TrainOptions { hidden: vec![48, 48], epochs: 100, seed: 7, ..Default::default() };
    let s = learning::Surrogate::fit(net, &agents, &sampling, &options, &mut |_, _| {}).unwrap();
    eprintln!("{}: surrogate R² min {:.4}", net.name, s.r2_min);
    let path = std::env::temp_dir().join(format!("fluidmas-families-{}-{}.json", std::process::id(), net.name));
    s.save(&path).unwrap();
    path
}

/// Each agent's actuator range: (n_min, n_max) of a pump, (0, 1) of a valve.
fn ranges(net: &Network, agents: &Agents) -> Vec<(f64, f64)> {
    agents
        .list
        .iter()
        .map(|a| match &net.links[a.link].kind {
            LinkKind::Pump(p) => (p.speed_min, p.speed_max),
            _ => (0.0, 1.0),
        })
        .collect()
}

const TOLERANCE: f64 = 1e-9;

/// Every number of the record finite, every command and setting within its actuator's range, no
/// refused message.
fn assert_sane(label: &str, net: &Network, r: &RunResult) {
    let rec = &r.record;
    assert!(r.summary.total_cost.is_finite(), "{label}: total cost {}", r.summary.total_cost);
    assert_eq!(r.summary.messages_refused, 0, "{label}: a message broke the controller's topology");
    for (i, (lo, hi)) in ranges(net, &r.agents).into_iter().enumerate() {
        let id = &r.agents.list[i].id;
        for series in [&rec.demand, &rec.flow, &rec.pressure, &rec.power, &rec.cost] {
            assert!(series[i].iter().all(|x| x.is_finite()), "{label}: {id} has a number that is not finite");
        }
        // A pump's command is 0 … n_max (below n_min it stops); a valve's 0 … 1.
        let low = if r.agents.list[i].kind == AgentKind::Pump { 0.0 } else { lo };
        for (k, (&c, &s)) in rec.command[i].iter().zip(&rec.setting[i]).enumerate() {
            let t = rec.time[k];
            assert!((low - TOLERANCE..=hi + TOLERANCE).contains(&c), "{label}: {id} commanded {c} at t = {t}");
            assert!((low - TOLERANCE..=hi + TOLERANCE).contains(&s), "{label}: {id} at setting {s} at t = {t}");
        }
    }
}

/// The commands move by at most δ per control step (the record samples each step's command once):
/// a valve's opening, a running pump's speed; a pump starts at n_min + δ at most and may stop at
/// once.
fn assert_rate_limited(label: &str, scenario: &Scenario, r: &RunResult, delta: f64) {
    let net = &scenario.network;
    let initial = net.initial_settings();
    for (i, (lo, _)) in ranges(net, &r.agents).into_iter().enumerate() {
        let a = &r.agents.list[i];
        let mut previous = match a.kind {
            AgentKind::Valve => scenario.initial.valve_opening,
            AgentKind::Pump => scenario.initial.pump_speed.unwrap_or(initial[a.link]),
        };
        for (k, &c) in r.record.command[i].iter().enumerate() {
            let ok = match a.kind {
                AgentKind::Valve => (c - previous).abs() <= delta + TOLERANCE,
                AgentKind::Pump if c < lo => true,
                AgentKind::Pump if previous < lo => c <= lo + delta + TOLERANCE,
                AgentKind::Pump => (c - previous).abs() <= delta + TOLERANCE,
            };
            assert!(ok, "{label}: {} from {previous} to {c} at t = {}", a.id, r.record.time[k]);
            previous = c;
        }
    }
}

/// Run `controller` on the plant and check it ([`assert_sane`]; MPC and DMPC also
/// [`assert_rate_limited`] at their δ).
fn checked_run(plant: &Plant, controller: &str, parameters: &[(&str, f64)], text: &[(&str, String)]) -> RunResult {
    let label = format!("{} {controller} {parameters:?}", plant.network.name);
    let scenario = scenario(plant, controller, parameters, text);
    let r = run(&scenario, &mut |_| {}).unwrap_or_else(|e| panic!("{label}: {e}"));
    assert_sane(&label, &plant.network, &r);
    if matches!(controller, "mpc" | "dmpc") {
        assert_rate_limited(&label, &scenario, &r, control::mpc::MpcParams::default().delta);
    }
    eprintln!("{label}: total cost {:.4}", r.summary.total_cost);
    r
}

/// The total costs of one plant's runs.
#[derive(Debug)]
struct Costs {
    /// The best of constant and proportional pressure at S = 1.0 and 1.2.
    conventional: f64,
    uncontrolled: f64,
    optimal: f64,
    mpc: f64,
    dmpc: f64,
    /// `None` where the market does not apply (a meshed network).
    market: Option<f64>,
}

/// Every controller that applies on `plant`, checked, MPC and DMPC with the parameters `model`; the MADRL
/// controllers refused (no policy is trained for a generated plant), and the market on a meshed
/// network; on a tree-fed one, every valve with a demand served at every negotiation.
fn every_controller(plant: &Plant, model: &[(&str, f64)]) -> Costs {
    let net = &plant.network;
    let surrogate = vec![("surrogate", surrogate_file(net).display().to_string())];
    let cost = |controller: &str, parameters: &[(&str, f64)], text: &[(&str, String)]| {
        checked_run(plant, controller, parameters, text).summary.total_cost
    };
    let conventional = ["constant-pressure", "proportional-pressure"]
        .iter()
        .flat_map(|c| [1.0, 1.2].map(|s| cost(c, &[("safety_factor", s)], &[])))
        .fold(f64::INFINITY, f64::min);
    for name in ["madrl-central", "madrl-partial"] {
        let err = run(&scenario(plant, name, &[], &[]), &mut |_| {}).expect_err("no policy for this plant");
        let text = err.to_string();
        assert!(text.contains("train madrl --network"), "{name} on {}: {text}", net.name);
    }
    let market = if control::market::supply_loop(net).is_some() {
        let err = run(&scenario(plant, "market", &[], &[]), &mut |_| {}).expect_err("refused on a loop");
        assert!(err.to_string().contains("not fed along a tree"), "{err}");
        None
    } else {
        let r = checked_run(plant, "market", &[], &[]);
        assert_every_valve_buys_at_every_negotiation(&scenario(plant, "market", &[], &[]), &r);
        Some(r.summary.total_cost)
    };
    let costs = Costs {
        conventional,
        uncontrolled: cost("uncontrolled", &[], &[]),
        optimal: cost("optimal", &[], &surrogate),
        mpc: cost("mpc", model, &surrogate),
        dmpc: cost("dmpc", model, &surrogate),
        market,
    };
    eprintln!("{}: {costs:?}", net.name);
    let others = [costs.conventional, costs.uncontrolled, costs.mpc, costs.dmpc, costs.market.unwrap_or(f64::INFINITY)];
    assert!(
        others.iter().all(|&c| costs.optimal <= c),
        "{}: the optimal benchmark is not the lowest: {costs:?}",
        net.name
    );
    costs
}

/// Every valve with a demand buys in every negotiation round of the market's log (none is left
/// without an offer).
fn assert_every_valve_buys_at_every_negotiation(scenario: &Scenario, r: &RunResult) {
    let log = &r.report.files.iter().find(|(n, _)| n == "negotiation.csv").expect("a negotiation log").1;
    let mut reader = csv::Reader::from_reader(log.as_bytes());
    let mut bought: BTreeMap<(u64, String), f64> = BTreeMap::new();
    let mut rounds: BTreeMap<u64, f64> = BTreeMap::new();
    for row in reader.records().map(Result::unwrap).filter(|c| &c[8] == "1") {
        let round: u64 = row[1].parse().unwrap();
        rounds.insert(round, row[0].parse().unwrap());
        *bought.entry((round, row[3].to_string())).or_default() += row[5].parse::<f64>().unwrap();
    }
    let negotiations = (scenario.duration / control::DEFAULT_CONTROL_PERIOD).round() as usize;
    assert_eq!(rounds.len(), negotiations, "{}: a purchase in every negotiation", scenario.name);
    for (column, id) in scenario.profile.valves.iter().enumerate() {
        for (&round, &t) in &rounds {
            let demand = scenario.profile.at(t)[column];
            let got = bought.get(&(round, id.clone())).copied().unwrap_or(0.0);
            assert!(demand <= 0.0 || got > 0.0, "{}: {id} bought nothing at t = {t} s, demand {demand}", scenario.name);
        }
    }
}

#[test]
fn every_controller_on_a_building_of_three_zones_of_three() {
    let c = every_controller(&building_plant(3, 3, 1), &[]);
    for (name, cost) in [("mpc", c.mpc), ("dmpc", c.dmpc), ("market", c.market.unwrap())] {
        assert!(cost < c.conventional, "{name} {cost} ≥ conventional {}: {c:?}", c.conventional);
    }
}

#[test]
fn every_controller_on_a_building_with_two_pumps_in_parallel_per_zone() {
    let c = every_controller(&building_plant(2, 3, 2), &[]);
    for (name, cost) in [("mpc", c.mpc), ("dmpc", c.dmpc), ("market", c.market.unwrap())] {
        assert!(cost < c.conventional, "{name} {cost} ≥ conventional {}: {c:?}", c.conventional);
    }
}

#[test]
fn every_controller_on_a_district_of_three_buildings_on_a_ring_main() {
    // MPC and DMPC with the release rule (off by default; docs/mpc.md): on the surrogate alone
    // they keep the pumps at n_min, where the benchmark stops them (docs/families.md).
    let c = every_controller(&district_plant(3, 1, 3), &[("release", 1.0)]);
    for (name, cost) in [("mpc", c.mpc), ("dmpc", c.dmpc)] {
        assert!(cost < c.conventional, "{name} {cost} ≥ conventional {}: {c:?}", c.conventional);
    }
}

#[test]
fn dmpc_over_neighbourhoods_on_a_building_of_four_zones_of_three() {
    // 16 agents in zones of 4: with `neighbourhood=1` an agent of an end zone counts and tells
    // 2 zones (8 agents), the others 3 (12). Its cost: below the best conventional strategy, and
    // within 15 % of plant-wide DMPC's (measured: 3.631 against 3.229, 1.125 ×; conventional
    // 3.784); its messages 8 · 7 + 8 · 11 = 144 a round where
    // plant-wide DMPC's are 16 · 15 = 240: with 4 rounds and the plans, 720 against 1,200 a step.
    let plant = building_plant(4, 3, 1);
    let surrogate = vec![("surrogate", surrogate_file(&plant.network).display().to_string())];
    let conventional = ["constant-pressure", "proportional-pressure"]
        .iter()
        .flat_map(|c| [1.0, 1.2].map(|s| checked_run(&plant, c, &[("safety_factor", s)], &[]).summary.total_cost))
        .fold(f64::INFINITY, f64::min);
    let plant_wide = checked_run(&plant, "dmpc", &[], &surrogate).summary;
    let local = checked_run(&plant, "dmpc", &[("neighbourhood", 1.0)], &surrogate).summary;
    let steps = (WINDOW_S / control::DEFAULT_CONTROL_PERIOD).round() as u64;
    eprintln!(
        "conventional {conventional:.4}, dmpc {:.4} ({} messages), neighbourhood=1 {:.4} ({} messages)",
        plant_wide.total_cost, plant_wide.messages, local.total_cost, local.messages
    );
    assert_eq!((plant_wide.messages, local.messages), (1_200 * steps, 720 * steps));
    assert!(local.total_cost < conventional, "{} ≥ conventional {conventional}", local.total_cost);
    assert!(
        local.total_cost <= 1.15 * plant_wide.total_cost,
        "{} > 1.15 × {}",
        local.total_cost,
        plant_wide.total_cost
    );
}
