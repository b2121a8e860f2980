//! Benchmarks of the hydraulic engine (issue targets in brackets):
//! - `steady/warm`: one steady solve of the booster station from the previous solution after a
//!   change of commands [≤ 5 µs median];
//! - `steady/cold`: the same from a cold start;
//! - `steady/unchanged`: a warm solve whose start is already the solution (the convergence check);
//! - `dynamic/30min`: a 30-minute run at dt = 0.025 s, 72,000 steps, fixed commands [≤ 0.2 s].
//!
//! Run: `cargo bench -p hydraulics --bench solver`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hydraulics::{DEFAULT_DT, HydraulicState, Network, Simulator, Solver};

fn booster() -> Network {
    hydraulics::booster_station()
}

/// Two nearby command sets, as one control period apart: the warm start alternates between them.
fn two_commands(net: &Network) -> [Vec<f64>; 2] {
    let mut a = net.initial_settings();
    let mut b = a.clone();
    for (id, x, y) in [("pump1", 0.80, 0.82), ("pump2", 0.60, 0.61), ("valve1", 0.50, 0.52), ("valve4", 0.40, 0.38)] {
        let k = net.link(id).expect("booster ids");
        a[k] = x;
        b[k] = y;
    }
    [a, b]
}

fn steady(c: &mut Criterion) {
    let net = booster();
    let mut solver = Solver::new(&net);
    let [a, b] = two_commands(&net);
    let mut state = HydraulicState::cold(&net);
    solver.solve_steady(&net, &a, &mut state).expect("converges");
    let mut group = c.benchmark_group("steady");
    let mut flip = false;
    group.bench_function("warm", |bench| {
        bench.iter(|| {
            flip = !flip;
            let settings = if flip { &b } else { &a };
            black_box(solver.solve_steady(&net, settings, &mut state).expect("converges"))
        })
    });
    group.bench_function("cold", |bench| {
        bench.iter(|| {
            let mut s = HydraulicState::cold(&net);
            black_box(solver.solve_steady(&net, &a, &mut s).expect("converges"))
        })
    });
    solver.solve_steady(&net, &a, &mut state).expect("converges");
    group.bench_function("unchanged", |bench| {
        bench.iter(|| black_box(solver.solve_steady(&net, &a, &mut state).expect("converges")))
    });
    group.finish();
}

fn dynamic(c: &mut Criterion) {
    let net = booster();
    let [a, _] = two_commands(&net);
    let mut group = c.benchmark_group("dynamic");
    group.sample_size(20);
    group.bench_function("30min", |bench| {
        bench.iter(|| {
            // Start at the file's settings and step to `a`: a real transient, then a long steady run.
            let mut sim = Simulator::new(net.clone(), DEFAULT_DT).expect("starts");
            for (k, &x) in a.iter().enumerate() {
                if let Some(q) = net.links[k].kind.settable() {
                    sim.set_command(k, q, x).expect("in range");
                }
            }
            for _ in 0..72_000 {
                sim.step().expect("steps");
            }
            black_box(sim.state().flows[0])
        })
    });
    group.finish();
}

criterion_group!(benches, steady, dynamic);
criterion_main!(benches);
