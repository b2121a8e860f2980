//! What the headline tests share: the paper's global cost on the exact steady plant, seeded
//! random demand vectors, and the optimal benchmark's steady optimum.

use agents::{Action, AgentKind, Agents, Observation};
use control::optimal::Optimal;
use control::{ControlInput, Controller};
use hydraulics::Network;

/// The global cost Σ c_i (paper Eqs. 3–4) of the observations `obs` for `demands`.
pub fn global_cost(agents: &Agents, obs: &[Observation], demands: &[f64]) -> f64 {
    let mut c = Vec::new();
    agents.costs(obs, demands, &mut c);
    c.iter().sum()
}

/// The global cost of holding `commands` (one per agent; a pump below n_min is off) on the exact
/// steady plant; infinite where the steady state cannot be found.
pub fn steady_cost(net: &Network, agents: &Agents, commands: &[f64], demands: &[f64]) -> f64 {
    agents.observe_steady(net, commands).map_or(f64::INFINITY, |obs| global_cost(agents, &obs, demands))
}

/// A xorshift64 stream of uniform numbers in [0, 1) from `seed` (not 0).
pub fn uniform(mut state: u64) -> impl FnMut() -> f64 {
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The environment variable `name` as a number, or `default` where it is not one.
pub fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|c| c.parse().ok()).unwrap_or(default)
}

/// How precisely the optimal benchmark finds the steady optimum (global cost), measured against
/// the exhaustive search of optimal_exhaustive.rs on all 200 settle cases (`CASES=100`): at most
/// 5.1e-7 above the search's best (one case, a valve that barely moves the cost left
/// part-closed), at most 5.1e-10 in the other 199, the median 2e-12.
pub const RESOLUTION: f64 = 5e-7;

/// The seeds of the settle test's two sets of demand vectors.
pub const SETTLE_SEEDS: [u64; 2] = [20261213, 99];

/// `count` random demand vectors from `seed`: 0 … 0.8 m³/h per valve, 0 for a pump.
pub fn demand_cases(agents: &Agents, seed: u64, count: usize) -> Vec<Vec<f64>> {
    let mut uniform = uniform(seed);
    (0..count)
        .map(|_| agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.8 * uniform() } else { 0.0 }).collect())
        .collect()
}

/// The optimal benchmark's steady optimum for `demands` (a fresh benchmark, guided by
/// `surrogate` if given): its commands and their global cost on the exact steady plant.
pub fn benchmark(
    net: &Network,
    agents: &Agents,
    surrogate: Option<learning::Surrogate>,
    demands: &[f64],
) -> (Vec<f64>, f64) {
    steady_optimum(&mut Optimal::new(net, agents, surrogate), net, agents, demands)
}

/// The steady optimum that `benchmark` (warm-started from what it found last) finds for
/// `demands`: its commands and their global cost on the exact steady plant.
pub fn steady_optimum(benchmark: &mut Optimal, net: &Network, agents: &Agents, demands: &[f64]) -> (Vec<f64>, f64) {
    let obs = vec![Observation::default(); agents.len()];
    let out = benchmark.control(&ControlInput { time: 0.0, observations: &obs, demands }, &mut agents::NoTransport);
    let u: Vec<f64> = out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
    let cost = steady_cost(net, agents, &u, demands);
    (u, cost)
}
