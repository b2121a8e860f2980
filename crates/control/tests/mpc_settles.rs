//! MPC and DMPC against the optimal benchmark on the steady plant: for random constant demand
//! vectors (two seeded sets of 100) the closed loop (controller → commands → exact steady state →
//! observations) settles to a cost within 5 % of the per-step optimum in every case, MPC within
//! 2 % in at least 90 of each 100 (measured: 91 and 95; docs/mpc.md), relative to the optimum
//! itself (floored only at the benchmark's resolution); commands never leave the actuator ranges
//! or break the rate limit. `CASES=N` runs the first N cases of
//! each set, `DEBUG=1` prints each case's commands.

mod common;

use agents::{Action, AgentKind, Agents, Bus, Topology};
use common::{SETTLE_SEEDS, demand_cases, env_or, global_cost};
use control::mpc::MpcParams;
use control::nlp::NlpSolver;
use control::prediction::command_violation;
use control::{ControlInput, Controller, DesignContext};
use hydraulics::Network;

struct Settled {
    cost: f64,
    /// Largest move of a running pump or a valve between steps, and the worst range violation.
    largest_move: f64,
    range_violation: f64,
}

/// Run `controller` for `steps` control periods on the steady plant from all valves closed and
/// pumps at n_min.
fn settle(controller: &mut dyn Controller, net: &Network, agents: &Agents, demands: &[f64], steps: usize) -> Settled {
    let mut commands: Vec<f64> =
        agents.list.iter().map(|a| if a.kind == AgentKind::Pump { 0.4 } else { 0.0 }).collect();
    let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
    let mut bus = Bus::new(&ids, controller.topology(), &[], 1).expect("no disruptions");
    let (mut largest_move, mut range_violation) = (0.0f64, 0.0f64);
    let ranges = learning::dataset::command_ranges(net, agents);
    for step in 0..steps {
        bus.set_time(step as f64 * 0.5);
        let obs = agents.observe_steady(net, &commands).expect("valid commands");
        let out = controller.control(&ControlInput { time: step as f64 * 0.5, observations: &obs, demands }, &mut bus);
        for (i, a) in out.actions.iter().enumerate() {
            let Action::Direct(u) = *a else { continue };
            let (moved, outside) = command_violation(agents.list[i].kind, ranges[i], commands[i], u);
            largest_move = largest_move.max(moved);
            range_violation = range_violation.max(outside);
            commands[i] = u;
        }
    }
    let obs = agents.observe_steady(net, &commands).expect("valid commands");
    if std::env::var("DEBUG").is_ok() {
        eprintln!(
            "commands {commands:.3?} demands {demands:.3?} flows {:.3?}",
            obs.iter().map(|o| o.flow).collect::<Vec<_>>()
        );
    }
    Settled { cost: global_cost(agents, &obs, demands), largest_move, range_violation }
}

fn build(name: &str, params: &[(&str, f64)], net: &Network, agents: &Agents) -> Box<dyn Controller> {
    let max_demands = vec![0.8; agents.len()];
    let params: Vec<(String, f64)> = params.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    control::build(name, &params, &DesignContext::new(net, agents, &max_demands)).expect("controller builds")
}

/// The benchmark's steady optimum for `demands`, guided by the shipped surrogate.
fn optimum(net: &Network, agents: &Agents, demands: &[f64]) -> f64 {
    let (u, cost) = common::benchmark(net, agents, learning::Surrogate::shipped(&net.name).unwrap(), demands);
    if std::env::var("DEBUG").is_ok() {
        eprintln!("optimum {u:.3?}");
    }
    cost
}

/// What a set of settle cases must show: every case within `all` of the optimum, and at least
/// the share `most` of the cases within `close`.
struct Bound {
    all: f64,
    close: f64,
    most: f64,
}

/// Every case of set `seed` must settle within `bound`, no case below the optimum by more than the
/// benchmark's resolution (it is the floor), and every case must keep the ranges and the rate
/// limit. The excess is (cost − optimum) / max(optimum, `common::RESOLUTION`).
fn check(name: &str, params: &[(&str, f64)], bound: Bound, seed: u64) {
    let (net, agents) = agents::booster_station();
    let cases = env_or("CASES", 100);
    let mut excesses = Vec::new();
    let mut below = Vec::new();
    let mut report = String::new();
    for (k, demands) in demand_cases(&agents, seed, cases).iter().enumerate() {
        let mut c = build(name, params, &net, &agents);
        let s = settle(c.as_mut(), &net, &agents, demands, STEPS);
        let best = optimum(&net, &agents, demands);
        let excess = (s.cost - best) / best.max(common::RESOLUTION);
        excesses.push((k, excess));
        if s.cost < best - common::RESOLUTION {
            below.push(k);
        }
        report.push_str(&format!("case {k}: {name} {:.6} optimum {:.6} ({:+.3} %)\n", s.cost, best, 100.0 * excess));
        assert!(s.largest_move <= 0.1 + 1e-12, "case {k}: a command moved {} > δ", s.largest_move);
        assert!(s.range_violation <= 1e-12, "case {k}: a command left its range by {}", s.range_violation);
    }
    let mut sorted: Vec<f64> = excesses.iter().map(|e| e.1).collect();
    sorted.sort_by(f64::total_cmp);
    let share = |limit: f64| sorted.iter().filter(|&&e| e <= limit).count() as f64 / cases as f64;
    let failed: Vec<String> =
        excesses.iter().filter(|e| e.1 > bound.all).map(|(k, e)| format!("case {k} {:+.2} %", 100.0 * e)).collect();
    let not_close: Vec<String> =
        excesses.iter().filter(|e| e.1 > bound.close).map(|(k, e)| format!("case {k} {:+.2} %", 100.0 * e)).collect();
    eprintln!(
        "{report}{name} seed {seed}: worst {:+.2} %, median {:+.3} %, within 2 % {:.0} %, within 5 % {:.0} %, \
         {} below the benchmark (by more than {:.0e})",
        100.0 * sorted[cases - 1],
        100.0 * sorted[cases / 2],
        100.0 * share(0.02),
        100.0 * share(0.05),
        below.len(),
        common::RESOLUTION
    );
    assert!(below.is_empty(), "{name} seed {seed}: cases {below:?} settle below the benchmark, which is then no floor");
    assert!(
        failed.is_empty(),
        "{name} seed {seed}: {} of {cases} cases settle more than {:.0} % above the optimum: {}",
        failed.len(),
        100.0 * bound.all,
        failed.join(", ")
    );
    assert!(
        share(bound.close) >= bound.most,
        "{name} seed {seed}: only {:.0} % of the cases within {:.0} % (at least {:.0} % asked); above it: {}",
        100.0 * share(bound.close),
        100.0 * bound.close,
        100.0 * bound.most,
        not_close.join(", ")
    );
}

/// MPC: every case within 5 %, 90 % of them within 2 %.
const MPC_BOUND: Bound = Bound { all: 0.05, close: 0.02, most: 0.9 };
/// DMPC with 9 rounds: every case within 5 %.
const DMPC_BOUND: Bound = Bound { all: 0.05, close: 0.05, most: 1.0 };

/// Control periods to steady state: after 60, DMPC's case 9 of the first set was still on its way
/// down.
const STEPS: usize = 120;

#[test]
fn slow_mpc_settles_within_5_percent_of_the_optimum_and_90_of_100_within_2_percent_first_set() {
    check("mpc", &[], MPC_BOUND, SETTLE_SEEDS[0]);
}

#[test]
fn slow_mpc_settles_within_5_percent_of_the_optimum_and_90_of_100_within_2_percent_second_set() {
    check("mpc", &[], MPC_BOUND, SETTLE_SEEDS[1]);
}

#[test]
fn slow_dmpc_with_9_rounds_settles_within_5_percent_of_the_optimum_for_all_100_demand_vectors_of_the_first_set() {
    check("dmpc", &[("rounds", 9.0)], DMPC_BOUND, SETTLE_SEEDS[0]);
}

#[test]
fn slow_dmpc_with_9_rounds_settles_within_5_percent_of_the_optimum_for_all_100_demand_vectors_of_the_second_set() {
    check("dmpc", &[("rounds", 9.0)], DMPC_BOUND, SETTLE_SEEDS[1]);
}

#[test]
fn topology_of_mpc_is_central() {
    let (net, agents) = agents::booster_station();
    assert_eq!(build("mpc", &[], &net, &agents).topology(), Topology::Central);
}

/// How much work a DMPC local solve is, by solver: `SLSQP=1` for SLSQP (docs/mpc.md).
#[test]
#[ignore = "diagnostics"]
fn dmpc_solver_work() {
    let (net, agents) = agents::booster_station();
    let s = learning::Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
    let solver = if std::env::var("SLSQP").is_ok() { NlpSolver::Slsqp } else { NlpSolver::Panoc };
    let mut d = control::dmpc::Dmpc::new(&net, &agents, s, MpcParams { solver, ..MpcParams::default() }, 4);
    let started = std::time::Instant::now();
    let settled = settle(&mut d, &net, &agents, &demand_cases(&agents, SETTLE_SEEDS[0], 1)[0], 20);
    let (iterations, evaluations) = d.take_counts();
    eprintln!(
        "{solver:?}: cost {:.5}, {iterations:.1} iterations and {evaluations:.1} evaluations per local solve, {:?} per step",
        settled.cost,
        started.elapsed() / 20
    );
}
