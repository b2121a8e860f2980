//! Control-step times of central MPC [targets: median ≤ 5 ms, p99 ≤ 20 ms on the booster
//! station; median ≤ 100 ms at 50 agents, a generated building of 10 zones × 4 consumers with a
//! surrogate trained here on 4,000 samples], DMPC [≤ 1 ms per agent per round] and the optimal
//! benchmark, in closed loop with the steady plant over a seeded sequence of demand vectors (a
//! new one every 20 steps).
//!
//! Run: `cargo bench -p control --bench mpc` (prints the percentiles, then criterion's figures).

use std::hint::black_box;
use std::time::Instant;

use agents::{Action, AgentKind, Agents, Bus};
use control::{ControlInput, Controller, DesignContext};
use criterion::Criterion;
use hydraulics::Network;

/// `steps` demand vectors, a new one every 20 steps: each valve 0 … `peak` m³/h.
fn demand_sequence(agents: &Agents, steps: usize, peak: f64) -> Vec<Vec<f64>> {
    let mut state: u64 = 7;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut current = vec![0.0; agents.len()];
    (0..steps)
        .map(|k| {
            if k % 20 == 0 {
                current = agents
                    .list
                    .iter()
                    .map(|a| if a.kind == AgentKind::Valve { peak * uniform() } else { 0.0 })
                    .collect();
            }
            current.clone()
        })
        .collect()
}

fn build(name: &str, params: &[(&str, f64)], net: &Network, agents: &Agents) -> Box<dyn Controller> {
    let max = vec![0.8; agents.len()];
    let params: Vec<(String, f64)> = params.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    control::build(name, &params, &DesignContext::new(net, agents, &max)).expect("builds")
}

/// Per-step controller times (ms) over `steps` closed-loop steps on the booster station.
fn step_times(name: &str, params: &[(&str, f64)], steps: usize) -> Vec<f64> {
    let (net, agents) = agents::booster_station();
    let mut c = build(name, params, &net, &agents);
    closed_loop(c.as_mut(), &net, &agents, &demand_sequence(&agents, steps, 0.8))
}

/// Per-step times (ms) of controller `c` in closed loop with the steady plant `net` over
/// `demands`.
fn closed_loop(c: &mut dyn Controller, net: &Network, agents: &Agents, demands: &[Vec<f64>]) -> Vec<f64> {
    let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
    let mut bus = Bus::new(&ids, c.topology(), &[], 1).expect("no disruptions");
    let mut commands: Vec<f64> =
        agents.list.iter().map(|a| if a.kind == AgentKind::Pump { 0.6 } else { 0.3 }).collect();
    let mut times = Vec::with_capacity(demands.len());
    for (k, demands) in demands.iter().enumerate() {
        let obs = agents.observe_steady(net, &commands).expect("valid commands");
        bus.set_time(k as f64 * 0.5);
        let started = Instant::now();
        let out = c.control(&ControlInput { time: k as f64 * 0.5, observations: &obs, demands }, &mut bus);
        times.push(started.elapsed().as_secs_f64() * 1e3);
        for (u, a) in commands.iter_mut().zip(&out.actions) {
            if let Action::Direct(x) = a {
                *u = *x;
            }
        }
    }
    times
}

/// Central MPC on a generated building of 10 zones × 4 consumers (10 pumps, 40 valves: 50
/// agents), with a surrogate trained for it here (4,000 samples, two hidden layers of 64, 40
/// epochs) and each consumer drawing up to twice the scaled peak of the generated day profile,
/// 2 × 3 m³/h / 40 consumers.
fn mpc_at_50_agents(steps: usize) -> Vec<f64> {
    let spec = hydraulics::generate::BuildingSpec::new(10, 4, 1);
    let net = hydraulics::generate::building(&spec).expect("a valid building");
    let agents = Agents::from_network(&net, &agents::CostWeights::default());
    let sampling = learning::Sampling { samples: 4000, ..learning::Sampling::default() };
    let training = learning::TrainOptions { epochs: 40, ..learning::TrainOptions::default() };
    let started = Instant::now();
    let surrogate = learning::Surrogate::fit(&net, &agents, &sampling, &training, &mut |_, _| {}).expect("trains");
    let worst = surrogate.r2.iter().min_by(|a, b| a.1.total_cmp(b.1)).map_or("", |(name, _)| name.as_str());
    println!(
        "surrogate of {} ({} agents): trained in {:.1} s, validation R² ≥ {:.3} ({worst})",
        net.name,
        agents.len(),
        started.elapsed().as_secs_f64(),
        surrogate.r2_min
    );
    let mut mpc = control::mpc::Mpc::new(&net, &agents, surrogate, control::mpc::MpcParams::default());
    let peak = 2.0 * 3.0 / spec.consumers_per_pump();
    closed_loop(&mut mpc, &net, &agents, &demand_sequence(&agents, steps, peak))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn report(label: &str, mut times: Vec<f64>, per: f64) {
    times.sort_by(f64::total_cmp);
    println!(
        "{label:<32} median {:8.3} ms  p99 {:8.3} ms  max {:8.3} ms{}",
        percentile(&times, 0.5),
        percentile(&times, 0.99),
        percentile(&times, 1.0),
        if per > 1.0 {
            format!("  median per agent and round {:.3} ms", percentile(&times, 0.5) / per)
        } else {
            String::new()
        }
    );
}

fn main() {
    // `cargo bench -p control --bench mpc -- FILTER`: only the figures whose label contains
    // FILTER (criterion takes the same filter).
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-')).unwrap_or_default();
    let wanted = |label: &str| label.contains(filter.as_str());
    let timed = |label: &str, times: &dyn Fn() -> Vec<f64>, per: f64| {
        if wanted(label) {
            report(label, times(), per);
        }
    };
    timed("mpc (PANOC) step", &|| step_times("mpc", &[], 400), 1.0);
    timed("mpc (SLSQP) step", &|| step_times("mpc", &[("solver", 1.0)], 400), 1.0);
    for rounds in [0.0, 4.0, 9.0] {
        // A DMPC step is `rounds + 1` local solves by each of the agents.
        timed(
            &format!("dmpc rounds={rounds} step"),
            &|| step_times("dmpc", &[("rounds", rounds)], 200),
            7.0 * (rounds + 1.0),
        );
    }
    timed("optimal step", &|| step_times("optimal", &[], 60), 1.0);
    timed("mpc (PANOC) step, 50 agents", &|| mpc_at_50_agents(60), 1.0);

    let mut criterion = Criterion::default().configure_from_args().sample_size(20);
    let (net, agents) = agents::booster_station();
    let mut mpc = build("mpc", &[], &net, &agents);
    let obs = agents.observe_steady(&net, &[0.6, 0.5, 0.4, 0.4, 0.5, 0.5, 0.5]).expect("valid commands");
    let demands = [0.0, 0.0, 0.3, 0.3, 0.4, 0.3, 0.3];
    let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
    let mut bus = Bus::new(&ids, mpc.topology(), &[], 1).expect("no disruptions");
    criterion.bench_function("mpc/step/booster_station", |b| {
        b.iter(|| black_box(mpc.control(&ControlInput { time: 0.0, observations: &obs, demands: &demands }, &mut bus)))
    });
    criterion.final_summary();
}
