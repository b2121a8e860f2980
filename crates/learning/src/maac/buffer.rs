//! The experience replay buffer D: transitions ⟨o, a, r, o′, terminal⟩ of all agents, a ring of
//! fixed capacity, sampled uniformly with replacement; rewards come out normalised by the mean
//! and standard deviation of the rewards stored (as in the reference implementation).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// A batch laid out for the networks: agent-major, `[n, B, ·]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub size: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<u32>,
    pub next_obs: Vec<f32>,
    /// Normalised rewards, one per transition.
    pub rewards: Vec<f32>,
    /// 1 where the transition ended in a terminal state.
    pub terminal: Vec<f32>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Buffer {
    pub capacity: usize,
    pub agents: usize,
    pub dim: usize,
    /// `[slot][agent][dim]`
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// `[slot][agent]`
    pub actions: Vec<u32>,
    pub rewards: Vec<f32>,
    pub terminal: Vec<f32>,
    /// Transitions stored so far (the ring holds the last `capacity`).
    pub pushed: u64,
}

impl Buffer {
    pub fn new(capacity: usize, agents: usize, dim: usize) -> Self {
        Buffer {
            capacity,
            agents,
            dim,
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminal: Vec::new(),
            pushed: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Store one transition (`obs`, `next_obs`: `agents × dim`; `actions`: one per agent).
    pub fn push(&mut self, obs: &[f32], actions: &[u32], reward: f32, next_obs: &[f32], terminal: bool) {
        let (w, a) = (self.agents * self.dim, self.agents);
        if self.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.next_obs.extend_from_slice(next_obs);
            self.actions.extend_from_slice(actions);
            self.rewards.push(reward);
            self.terminal.push(terminal as u8 as f32);
        } else {
            let k = (self.pushed % self.capacity as u64) as usize;
            self.obs[k * w..(k + 1) * w].copy_from_slice(obs);
            self.next_obs[k * w..(k + 1) * w].copy_from_slice(next_obs);
            self.actions[k * a..(k + 1) * a].copy_from_slice(actions);
            self.rewards[k] = reward;
            self.terminal[k] = terminal as u8 as f32;
        }
        self.pushed += 1;
    }

    /// Mean and standard deviation of the stored rewards.
    fn reward_stats(&self) -> (f64, f64) {
        let n = self.rewards.len().max(1) as f64;
        let mean = self.rewards.iter().map(|&r| r as f64).sum::<f64>() / n;
        let var = self.rewards.iter().map(|&r| (r as f64 - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    /// `size` transitions drawn uniformly with replacement.
    pub fn sample(&self, size: usize, rng: &mut ChaCha8Rng) -> Batch {
        let (n, d) = (self.agents, self.dim);
        let picks: Vec<usize> = (0..size).map(|_| rng.random_range(0..self.len())).collect();
        let (mean, std) = self.reward_stats();
        let std = if std > 1e-8 { std } else { 1.0 };
        let mut b = Batch {
            size,
            obs: vec![0.0; n * size * d],
            actions: vec![0; n * size],
            next_obs: vec![0.0; n * size * d],
            rewards: picks.iter().map(|&k| ((self.rewards[k] as f64 - mean) / std) as f32).collect(),
            terminal: picks.iter().map(|&k| self.terminal[k]).collect(),
        };
        for (j, &k) in picks.iter().enumerate() {
            for i in 0..n {
                let src = (k * n + i) * d;
                let dst = (i * size + j) * d;
                b.obs[dst..dst + d].copy_from_slice(&self.obs[src..src + d]);
                b.next_obs[dst..dst + d].copy_from_slice(&self.next_obs[src..src + d]);
                b.actions[i * size + j] = self.actions[k * n + i];
            }
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_full_ring_overwrites_the_oldest_and_batches_are_agent_major() {
        let mut b = Buffer::new(3, 2, 1);
        for k in 0..5 {
            let x = k as f32;
            b.push(&[x, 10.0 + x], &[k, k + 1], x, &[x + 0.5, 10.5 + x], k == 4);
        }
        assert_eq!(b.len(), 3);
        assert_eq!(b.rewards, vec![3.0, 4.0, 2.0]);
        let batch = b.sample(4, &mut ChaCha8Rng::seed_from_u64(0));
        for j in 0..4 {
            let x = batch.obs[j];
            assert_eq!(batch.obs[4 + j], 10.0 + x, "agent 1 of the same transition");
            assert_eq!(batch.actions[j] as f32, x);
            assert_eq!(batch.terminal[j], if x == 4.0 { 1.0 } else { 0.0 });
            // normalised: rewards 2, 3, 4 have mean 3 and std √(2/3)
            assert!((batch.rewards[j] - ((x - 3.0) / (2.0f32 / 3.0).sqrt())).abs() < 1e-5);
        }
    }
}
