//! Environment throughput: agent-steps per second of the MADRL environment on the booster
//! station (7 agents, one step = one 0.5 s control period = 20 physics steps), one environment
//! and a set stepped in parallel with rayon as training does, on levels and on set points of the
//! local loops (`…-setpoint`: the loops run every 0.1 s); and policy inference: one agent's
//! greedy action from its observation with a shipped policy (`policy/act/…`, the time per agent
//! and control period; target ≤ 20 µs).
//! Run: `cargo bench -p learning --bench env`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use learning::env::Task;
use learning::env::{EnvConfig, MultiAgentEnv, ObservationSet};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

fn envs(k: usize, set: ObservationSet, set_points: bool) -> Vec<MultiAgentEnv> {
    let config = EnvConfig { observation: set, set_points, ..EnvConfig::default() };
    (0..k)
        .map(|e| {
            let mut env = MultiAgentEnv::new(hydraulics::booster_station(), config).expect("env");
            env.reset(e as u64).expect("reset");
            env
        })
        .collect()
}

/// Random actions, resetting at the end of each episode.
fn step(env: &mut MultiAgentEnv, rng: &mut ChaCha8Rng) {
    let a: Vec<usize> = (0..7).map(|_| rng.random_range(0..10)).collect();
    if env.step(&a).expect("step").done {
        env.reset(rng.random()).expect("reset");
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("env");
    for (set, set_points) in
        [ObservationSet::Partial, ObservationSet::Central].into_iter().flat_map(|set| [(set, false), (set, true)])
    {
        let name = if set_points { format!("{}-setpoint", set.name()) } else { set.name().to_string() };
        let mut one = envs(1, set, set_points);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        g.throughput(Throughput::Elements(7));
        g.bench_function(format!("one/{name}"), |b| b.iter(|| step(&mut one[0], &mut rng)));
        let k = 12;
        let mut many = envs(k, set, set_points);
        let mut rngs: Vec<ChaCha8Rng> = (0..k).map(|e| ChaCha8Rng::seed_from_u64(e as u64)).collect();
        g.throughput(Throughput::Elements(7 * k as u64));
        g.bench_function(format!("parallel{k}/{name}"), |b| {
            b.iter(|| many.par_iter_mut().zip(rngs.par_iter_mut()).for_each(|(e, r)| step(e, r)))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("policy");
    for set in ["partial", "central"] {
        let file = format!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/policies/madrl-{}.safetensors"), set);
        let policy = learning::maac::policy::Policy::load(std::path::Path::new(&file)).expect("shipped policy");
        let actor = policy.actor(0).expect("actor");
        let mut env = envs(1, policy.meta.observation, policy.set_points).remove(0);
        env.step(&[5; 7]).expect("step");
        let obs = env.observations()[..policy.meta.obs_dim].to_vec();
        g.throughput(Throughput::Elements(1));
        g.bench_function(format!("act/{set}"), |b| b.iter(|| actor.act(std::hint::black_box(&obs)).expect("act")));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
