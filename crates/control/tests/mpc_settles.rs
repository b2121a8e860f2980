//! MPC and DMPC against the optimal benchmark on the steady plant: for random constant demand
//! vectors the closed loop (controller → commands → exact steady state → observations) settles
//! to a cost within 2 % (MPC) and 5 % (DMPC, 9 rounds) of the per-step optimum; commands never
//! leave the actuator ranges or break the rate limit. `CASES=N` runs the first N cases, `SEED=S`
//! another set of demand vectors, `DEBUG=1` prints each case's commands.

use agents::{Action, AgentKind, Agents, Bus, Observation, Topology};
use control::mpc::MpcParams;
use control::nlp::NlpSolver;
use control::prediction::command_violation;
use control::{ControlInput, Controller, DesignContext};
use hydraulics::Network;

fn global_cost(agents: &Agents, obs: &[Observation], demands: &[f64]) -> f64 {
    let mut c = Vec::new();
    agents.costs(obs, demands, &mut c);
    c.iter().sum()
}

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

/// Random demand vectors, 0 … 0.8 m³/h per valve, seeded (20261213, or `SEED`).
fn demand_cases(agents: &Agents, count: usize) -> Vec<Vec<f64>> {
    let mut state: u64 = env_or("SEED", 20261213);
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..count)
        .map(|_| agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.8 * uniform() } else { 0.0 }).collect())
        .collect()
}

fn optimum(net: &Network, agents: &Agents, demands: &[f64]) -> f64 {
    let mut opt = control::optimal::Optimal::new(net, agents, learning::Surrogate::shipped(&net.name).unwrap());
    let obs = vec![Observation::default(); agents.len()];
    let out = opt.control(&ControlInput { time: 0.0, observations: &obs, demands }, &mut agents::NoTransport);
    let u: Vec<f64> = out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
    if std::env::var("DEBUG").is_ok() {
        eprintln!("optimum {u:.3?}");
    }
    global_cost(agents, &agents.observe_steady(net, &u).expect("valid commands"), demands)
}

/// The smallest cost a relative excess is measured against (about the median optimum of the 100
/// cases).
const COST_FLOOR: f64 = 0.0125;

/// `share` of the cases (all: 1.0) must settle within `tolerance` of the optimum and every case
/// within `cap`; no case may settle below the optimum (it is the floor), and every case must keep
/// the ranges and the rate limit.
fn check(name: &str, params: &[(&str, f64)], (tolerance, share, cap): (f64, f64, f64), cases: usize, steps: usize) {
    let (net, agents) = agents::booster_station();
    let mut worst: f64 = 0.0;
    let mut below = 0;
    let mut within = 0;
    let mut report = String::new();
    for (k, demands) in demand_cases(&agents, cases).iter().enumerate() {
        let mut c = build(name, params, &net, &agents);
        let s = settle(c.as_mut(), &net, &agents, demands, steps);
        let best = optimum(&net, &agents, demands);
        // Relative to the optimum, or to 0.0125 where it is lower (night-time demands: the
        // optimum tends to 0 with the demands, and 2 % of it to nothing).
        let excess = (s.cost - best) / best.max(COST_FLOOR);
        worst = worst.max(excess);
        within += usize::from(excess <= tolerance);
        // Below by more than the solver's tolerance.
        below += usize::from(s.cost < best - 1e-9);
        report.push_str(&format!("case {k}: {name} {:.5} optimum {:.5} ({:+.2} %)\n", s.cost, best, 100.0 * excess));
        assert!(s.largest_move <= 0.1 + 1e-12, "case {k}: a command moved {} > δ", s.largest_move);
        assert!(s.range_violation <= 1e-12, "case {k}: a command left its range by {}", s.range_violation);
    }
    eprintln!("{report}worst excess over the optimum: {:.2} %; {below} cases below the benchmark", 100.0 * worst);
    assert_eq!(below, 0, "{name}: {below} cases settle below the benchmark, which is then no floor");
    assert!(
        worst <= cap,
        "{name}: a case settles {:.2} % above the optimum, more than {:.0} %",
        100.0 * worst,
        100.0 * cap
    );
    assert!(
        within as f64 >= share * cases as f64,
        "{name}: {within} of {cases} cases settle within {:.0} % of the optimum (worst {:.2} %), {:.0} % required",
        100.0 * tolerance,
        100.0 * worst,
        100.0 * share
    );
}

/// The environment variable `name` as a number, or `default` where it is not one.
fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|c| c.parse().ok()).unwrap_or(default)
}

/// 100 demand vectors, or `CASES` (for a quicker look); `SEED` draws another set of them.
fn cases() -> usize {
    env_or("CASES", 100)
}

#[test]
fn slow_mpc_settles_within_2_percent_of_the_optimum_for_all_100_demand_vectors() {
    // Measured (2026-12-14, the surrogate with gated valve flows and fully open valves in its
    // data): worst +1.82 %, no case below the benchmark; with `SEED=99`, another 100 vectors,
    // 99 within 2 %, the other at +2.55 % (docs/mpc.md).
    check("mpc", &[], (0.02, 1.0, 0.02), cases(), 120);
}

#[test]
fn topology_of_mpc_is_central() {
    let (net, agents) = agents::booster_station();
    assert_eq!(build("mpc", &[], &net, &agents).topology(), Topology::Central);
}

#[test]
fn slow_dmpc_with_9_rounds_settles_within_5_percent_of_the_optimum_for_all_100_demand_vectors() {
    // Measured (2026-12-14): worst +1.71 %, median +0.04 %; with `SEED=99` worst +1.88 %
    // (docs/mpc.md). 120 steps, as for MPC: after 60, one case (9) was still on its way down.
    // Valves behind a stopped pump anticipate it running, and a running pump tries moving up:
    // before those rules, cases missed by far more (deadlocks at lift thresholds).
    check("dmpc", &[("rounds", 9.0)], (0.05, 1.0, 0.05), cases(), 120);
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
    let settled = settle(&mut d, &net, &agents, &demand_cases(&agents, 1)[0], 20);
    let (iterations, evaluations) = d.take_counts();
    eprintln!(
        "{solver:?}: cost {:.5}, {iterations:.1} iterations and {evaluations:.1} evaluations per local solve, {:?} per step",
        settled.cost,
        started.elapsed() / 20
    );
}
