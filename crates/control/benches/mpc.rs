//! Control-step times of central MPC [targets: median ≤ 5 ms, p99 ≤ 20 ms on the booster
//! station], DMPC [≤ 1 ms per agent per round] and the optimal benchmark, in closed loop with the
//! steady plant over a seeded sequence of demand vectors (a new one every 20 steps).
//!
//! Run: `cargo bench -p control --bench mpc` (prints the percentiles, then criterion's figures).

use std::hint::black_box;
use std::time::Instant;

use agents::{Action, AgentKind, Agents, Bus};
use control::{ControlInput, Controller, DesignContext};
use criterion::Criterion;
use hydraulics::Network;

fn demand_sequence(agents: &Agents, steps: usize) -> Vec<Vec<f64>> {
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
                    .map(|a| if a.kind == AgentKind::Valve { 0.8 * uniform() } else { 0.0 })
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

/// Per-step controller times (ms) over `steps` closed-loop steps.
fn step_times(name: &str, params: &[(&str, f64)], steps: usize) -> Vec<f64> {
    let (net, agents) = agents::booster_station();
    let mut c = build(name, params, &net, &agents);
    let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
    let mut bus = Bus::new(&ids, c.topology(), &[], 1).expect("no disruptions");
    let mut commands: Vec<f64> =
        agents.list.iter().map(|a| if a.kind == AgentKind::Pump { 0.6 } else { 0.3 }).collect();
    let mut times = Vec::with_capacity(steps);
    for (k, demands) in demand_sequence(&agents, steps).iter().enumerate() {
        let obs = agents.observe_steady(&net, &commands).expect("valid commands");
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
    let agents = 7.0;
    report("mpc (PANOC) step", step_times("mpc", &[], 400), 1.0);
    report("mpc (SLSQP) step", step_times("mpc", &[("solver", 1.0)], 400), 1.0);
    for rounds in [0.0, 4.0, 9.0] {
        // A DMPC step is `rounds + 1` local solves by each of the agents.
        report(
            &format!("dmpc rounds={rounds} step"),
            step_times("dmpc", &[("rounds", rounds)], 200),
            agents * (rounds + 1.0),
        );
    }
    report("optimal step", step_times("optimal", &[], 60), 1.0);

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
