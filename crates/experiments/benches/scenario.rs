//! End-to-end benchmark [issue target ≤ 0.5 s]: the 30-minute day scenario under
//! constant-pressure control — load the scenario (network, profile), design the controller,
//! simulate 72,000 physics steps with the local loops and the controller, write
//! timeseries.csv, summary.json, timeseries.svg and .png.
//!
//! Run: `cargo bench -p experiments --bench scenario`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use experiments::{Scenario, run, write_outputs};

fn day30min(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml");
    let out = std::env::temp_dir().join(format!("fluidmas-bench-{}", std::process::id()));
    let mut group = c.benchmark_group("scenario");
    group.sample_size(10);
    group.bench_function("day30min_constant_pressure_end_to_end", |b| {
        b.iter(|| {
            let scenario = Scenario::load(path).expect("ships valid");
            let result = run(&scenario, &mut |_| {}).expect("runs");
            write_outputs(&result, &out).expect("writes");
            black_box(result.summary.total_cost)
        })
    });
    group.bench_function("day30min_constant_pressure_simulation_only", |b| {
        let scenario = Scenario::load(path).expect("ships valid");
        b.iter(|| black_box(run(&scenario, &mut |_| {}).expect("runs").summary.total_cost))
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, day30min);
criterion_main!(benches);
