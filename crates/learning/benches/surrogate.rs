//! The surrogate's fast path [target: a forward pass with the gradient w.r.t. u ≤ 2 µs] and
//! the sampling of training data (steady solves in parallel).
//!
//! Run: `cargo bench -p learning --bench surrogate`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use learning::{Dataset, Sampling, Surrogate};

fn benches(c: &mut Criterion) {
    let (net, agents) = agents::booster_station();
    let s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
    let mut ws = s.workspace();
    // Two inputs in turn: a workspace returns its last result again without a pass.
    let inputs = [[0.8, 0.6, 0.5, 0.3, 0.9, 0.7, 0.2], [0.7, 0.5, 0.4, 0.2, 0.8, 0.6, 0.1]];
    let dy = [1.0, -0.5, 0.3, 0.2, -0.7, 0.4, 0.9];
    let mut du = [0.0; 7];
    let mut k = 0;
    c.bench_function("surrogate/forward", |b| {
        b.iter(|| {
            k ^= 1;
            black_box(s.predict(black_box(&inputs[k]), &mut ws)[0])
        })
    });
    c.bench_function("surrogate/forward_with_gradient", |b| {
        b.iter(|| {
            k ^= 1;
            let y = s.predict(black_box(&inputs[k]), &mut ws)[0];
            s.input_gradient(&mut ws, black_box(&dy), &mut du);
            black_box(y + du[0])
        })
    });
    let mut group = c.benchmark_group("dataset");
    group.sample_size(10);
    group.bench_function("sample_10000", |b| {
        b.iter(|| {
            let sampling = Sampling { samples: 10_000, ..Sampling::default() };
            black_box(Dataset::sample(&net, &agents, &sampling).len())
        })
    });
    group.finish();
}

criterion_group!(surrogate, benches);
criterion_main!(surrogate);
