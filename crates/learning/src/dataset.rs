//! Training data for the surrogate: random commands u within the actuator ranges — pump speeds
//! n ∈ {0} ∪ [n_min, n_max] (stopped pumps included), valve openings v ∈ [0, 1] — each with its
//! exact steady state y = g(u) from the hydraulic solver: the flow (m³/h) of every valve agent and
//! the electrical power (W) of every pump agent, in agent order (pumps first, then valves).
//!
//! Samples are drawn in fixed blocks, each with its own random stream (ChaCha8, stream = block
//! index) and its own solver, so the data set is the same for a seed whatever the thread count.

use std::path::Path;

use agents::{AgentKind, Agents};
use hydraulics::{HydraulicState, LinkKind, Network, Solver};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::error::LearningError;

/// How to sample a data set.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sampling {
    /// Number of samples (the paper: 150,000).
    pub samples: usize,
    pub seed: u64,
    /// Probability that a pump is stopped (n = 0) in a sample.
    pub pump_off_probability: f64,
    /// Probability that a valve is fully open (v = 1) in a sample: where an energy-optimal
    /// controller holds the valve that needs the most head (files without it: 0).
    #[serde(default)]
    pub valve_open_probability: f64,
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling { samples: 150_000, seed: 2026, pump_off_probability: 0.2, valve_open_probability: 0.1 }
    }
}

/// Samples per random stream and solver (fixed: the data do not depend on the thread count).
const BLOCK: usize = 2048;

/// Commands and steady-state outputs, row-major: sample k has inputs `x[k·n .. (k+1)·n]` and
/// outputs `y[k·n .. (k+1)·n]`, n = number of agents.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Agent ids, in column order.
    pub agents: Vec<String>,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// The actuator range of each agent: (n_min, n_max) for a pump (it may also be 0), (0, 1) for a
/// valve.
pub fn command_ranges(network: &Network, agents: &Agents) -> Vec<(f64, f64)> {
    agents
        .list
        .iter()
        .map(|a| match &network.links[a.link].kind {
            LinkKind::Pump(p) => (p.speed_min, p.speed_max),
            _ => (0.0, 1.0),
        })
        .collect()
}

/// The steady-state outputs y for commands u (one per agent): valve flows (m³/h) and pump
/// powers (W). `settings` is a per-link scratch vector (initial settings of the network), `state`
/// the warm start, replaced by the solution. `None` where the solver fails.
pub fn steady_outputs(
    network: &Network,
    agents: &Agents,
    solver: &mut Solver,
    settings: &mut [f64],
    state: &mut HydraulicState,
    u: &[f64],
    y: &mut [f64],
) -> Option<()> {
    for (a, &x) in agents.list.iter().zip(u) {
        settings[a.link] = network.links[a.link].actuator_target(x);
    }
    if solver.solve_steady(network, settings, state).is_err() {
        *state = HydraulicState::cold(network);
        solver.solve_steady(network, settings, state).ok()?;
    }
    for ((a, out), &x) in agents.list.iter().zip(y.iter_mut()).zip(u) {
        let q = state.flows[a.link];
        *out = match (&network.links[a.link].kind, a.kind) {
            (LinkKind::Pump(p), AgentKind::Pump) => p.pump_power(q, p.drive_speed(x)),
            _ => q,
        };
    }
    Some(())
}

impl Dataset {
    /// Sample a data set for `network` (in parallel, deterministic for `sampling.seed`).
    pub fn sample(network: &Network, agents: &Agents, sampling: &Sampling) -> Self {
        let n = agents.len();
        let ranges = command_ranges(network, agents);
        let blocks = sampling.samples.div_ceil(BLOCK);
        let parts: Vec<(Vec<f64>, Vec<f64>)> = (0..blocks)
            .into_par_iter()
            .map(|block| {
                let count = BLOCK.min(sampling.samples - block * BLOCK);
                let mut rng = ChaCha8Rng::seed_from_u64(sampling.seed);
                rng.set_stream(block as u64);
                let mut solver = Solver::new(network);
                let mut settings = network.initial_settings();
                let mut state = HydraulicState::cold(network);
                let (mut xs, mut ys) = (Vec::with_capacity(count * n), Vec::with_capacity(count * n));
                let (mut u, mut y) = (vec![0.0; n], vec![0.0; n]);
                while xs.len() < count * n {
                    for ((a, x), &(lo, hi)) in agents.list.iter().zip(u.iter_mut()).zip(&ranges) {
                        let pump = a.kind == AgentKind::Pump;
                        let off = pump && rng.random::<f64>() < sampling.pump_off_probability;
                        // No draw where the probability is 0: a sampling without fully open
                        // valves spends no random numbers on them.
                        let open = !pump
                            && sampling.valve_open_probability > 0.0
                            && rng.random::<f64>() < sampling.valve_open_probability;
                        *x = match (off, open) {
                            (true, _) => 0.0,
                            (_, true) => hi,
                            _ => lo + (hi - lo) * rng.random::<f64>(),
                        };
                    }
                    // A sample the solver cannot settle is drawn again (none did in testing).
                    if steady_outputs(network, agents, &mut solver, &mut settings, &mut state, &u, &mut y).is_some() {
                        xs.extend_from_slice(&u);
                        ys.extend_from_slice(&y);
                    }
                }
                (xs, ys)
            })
            .collect();
        let (mut x, mut y) = (Vec::with_capacity(sampling.samples * n), Vec::with_capacity(sampling.samples * n));
        for (xs, ys) in parts {
            x.extend(xs);
            y.extend(ys);
        }
        Dataset { agents: agents.list.iter().map(|a| a.id.clone()).collect(), x, y }
    }

    /// Number of columns (agents).
    pub fn width(&self) -> usize {
        self.agents.len()
    }

    pub fn len(&self) -> usize {
        self.x.len() / self.width().max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The first `fraction` of the samples (training) and the rest (validation); the samples are
    /// independent, so the split needs no shuffle.
    pub fn split(&self, fraction: f64) -> (Dataset, Dataset) {
        let cut = ((self.len() as f64 * fraction).round() as usize).min(self.len()) * self.width();
        let part = |r: std::ops::Range<usize>| Dataset {
            agents: self.agents.clone(),
            x: self.x[r.clone()].to_vec(),
            y: self.y[r].to_vec(),
        };
        (part(0..cut), part(cut..self.x.len()))
    }

    /// Write as CSV: `u_<agent>` columns then `y_<agent>` columns, one row per sample.
    pub fn write_csv(&self, path: &Path) -> Result<(), LearningError> {
        let n = self.width();
        let write = || -> Result<(), csv::Error> {
            let mut w = csv::Writer::from_path(path)?;
            let inputs = self.agents.iter().map(|a| format!("u_{a}"));
            w.write_record(inputs.chain(self.agents.iter().map(|a| format!("y_{a}"))))?;
            for k in 0..self.len() {
                let (u, y) = (&self.x[k * n..(k + 1) * n], &self.y[k * n..(k + 1) * n]);
                w.write_record(u.iter().chain(y).map(f64::to_string))?;
            }
            Ok(w.flush()?)
        };
        write().map_err(|e| LearningError::io(path, e.into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_is_deterministic_and_within_ranges() {
        let (net, agents) = agents::booster_station();
        let s = Sampling { samples: 3000, seed: 5, pump_off_probability: 0.25, valve_open_probability: 0.1 };
        let a = Dataset::sample(&net, &agents, &s);
        let b = Dataset::sample(&net, &agents, &s);
        assert_eq!(a, b);
        assert_eq!(a.len(), 3000);
        let ranges = command_ranges(&net, &agents);
        let mut stopped = 0;
        for k in 0..a.len() {
            for (j, &(lo, hi)) in ranges.iter().enumerate() {
                let u = a.x[k * a.width() + j];
                assert!(u == 0.0 && agents.list[j].kind == AgentKind::Pump || (lo..=hi).contains(&u), "{u}");
                stopped += usize::from(u == 0.0 && agents.list[j].kind == AgentKind::Pump);
            }
        }
        // 2 pumps × 3000 samples × 0.25, binomial: ± 4 σ ≈ ± 100.
        assert!((stopped as f64 - 1500.0).abs() < 100.0, "{stopped} stopped pumps");
        // 5 valves × 3000 samples × 0.1 fully open (and a uniform opening of exactly 1 never):
        // ± 4 σ ≈ ± 150.
        let open = (0..a.len() * a.width()).filter(|&k| k % a.width() >= 2 && a.x[k] == 1.0).count();
        assert!((open as f64 - 1500.0).abs() < 150.0, "{open} fully open valves");
        // A sampling file without `valve_open_probability` draws no fully open valve.
        let old: Sampling =
            serde_json::from_str(r#"{"samples": 10, "seed": 5, "pump_off_probability": 0.25}"#).unwrap();
        assert_eq!(old.valve_open_probability, 0.0);
        let before = Dataset::sample(&net, &agents, &old);
        assert!(before.x.iter().all(|&u| u < 1.0));
        let other = Dataset::sample(&net, &agents, &Sampling { seed: 6, ..s });
        assert_ne!(a.x, other.x);
    }

    #[test]
    fn outputs_are_the_exact_steady_state() {
        let (net, agents) = agents::booster_station();
        let d = Dataset::sample(
            &net,
            &agents,
            &Sampling { samples: 50, seed: 1, pump_off_probability: 0.2, ..Sampling::default() },
        );
        let n = d.width();
        let mut solver = Solver::new(&net);
        for k in 0..d.len() {
            let mut settings = net.initial_settings();
            for (a, &u) in agents.list.iter().zip(&d.x[k * n..(k + 1) * n]) {
                settings[a.link] = u;
            }
            let mut state = HydraulicState::cold(&net);
            solver.solve_steady(&net, &settings, &mut state).expect("solves");
            for (j, a) in agents.list.iter().enumerate() {
                let expect = match &net.links[a.link].kind {
                    LinkKind::Pump(p) => p.pump_power(state.flows[a.link], settings[a.link]),
                    _ => state.flows[a.link],
                };
                assert!((d.y[k * n + j] - expect).abs() < 1e-6, "sample {k} agent {j}");
            }
            // A stopped pump draws P_min and the valves it feeds get nothing when both stop.
            if d.x[k * n] == 0.0 && d.x[k * n + 1] == 0.0 {
                assert!(d.y[k * n + 2..(k + 1) * n].iter().all(|q| q.abs() < 1e-6));
            }
        }
    }

    #[test]
    fn split_keeps_every_sample_once() {
        let (net, agents) = agents::booster_station();
        let d = Dataset::sample(
            &net,
            &agents,
            &Sampling { samples: 101, seed: 2, pump_off_probability: 0.2, ..Sampling::default() },
        );
        let (t, v) = d.split(0.8);
        assert_eq!((t.len(), v.len()), (81, 20));
        assert_eq!([t.x.clone(), v.x.clone()].concat(), d.x);
    }
}
