//! Training: many copies of a [`Task`] stepped in parallel (rayon), their transitions in the
//! replay buffer, an update cycle every `steps_per_update` environment steps; the training
//! curve; checkpoints from which training resumes exactly where it stopped.
//!
//! Every random choice is drawn from the seed: episode k of the run resets with seed
//! mix(seed, k), and the actions and batches of round r from mix(seed, r) — so a run is
//! deterministic for a fixed seed and thread count, and a resumed run continues as if it had
//! never stopped.

use std::path::Path;
use std::time::Instant;

use candle_core::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::buffer::Buffer;
use super::nets::Shape;
use super::policy::{PolicyError, TensorFile};
use super::{Losses, Maac, MaacConfig};
use crate::env::{EnvError, Task};

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("neural network: {0}")]
    Net(#[from] candle_core::Error),
    #[error(transparent)]
    File(#[from] PolicyError),
    #[error("{0}")]
    Setup(String),
    /// A reward, an observation or a loss that is not finite: training stops instead of
    /// carrying it into the replay buffer or the networks.
    #[error("training stopped in round {round}: the {what} is {value}")]
    NotFinite { round: u64, what: &'static str, value: f64 },
}

/// One point of the training curve: a round of parallel episodes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurvePoint {
    /// Episodes finished so far (over all environments).
    pub episode: u64,
    /// Mean return Σ_t r_t of this round's episodes.
    pub reward: f64,
    pub env_steps: u64,
    pub updates: u64,
    /// Wall time of training so far, over resumes (s).
    pub wall_s: f64,
    pub critic_loss: f64,
    pub policy_loss: f64,
    /// Total cost of the actors on the evaluation day, where evaluated after this round (set by
    /// the caller, e.g. `experiments::madrl`; training never reads it).
    #[serde(default)]
    pub day_cost: Option<f64>,
    /// Mean flow deviation |Q − d| on the evaluation day (m³/h), where evaluated.
    #[serde(default)]
    pub day_flow_deviation: Option<f64>,
    /// Total cost of the target actors (the soft-updated average of the actors) on the
    /// evaluation day, where evaluated.
    #[serde(default)]
    pub target_day_cost: Option<f64>,
}

impl CurvePoint {
    /// The columns of the curve's CSV file.
    pub const CSV_HEADER: [&str; 10] = [
        "episode",
        "reward",
        "env_steps",
        "updates",
        "wall_s",
        "critic_loss",
        "policy_loss",
        "day_cost",
        "day_flow_deviation",
        "target_day_cost",
    ];

    /// The point as the fields of a CSV record (columns: [`Self::CSV_HEADER`]; the day's
    /// columns empty where not evaluated).
    pub fn csv_record(&self) -> [String; 10] {
        let or_empty = |x: Option<f64>| x.map_or_else(String::new, |x| format!("{x:.6}"));
        [
            self.episode.to_string(),
            format!("{:.6}", self.reward),
            self.env_steps.to_string(),
            self.updates.to_string(),
            format!("{:.3}", self.wall_s),
            format!("{:.6}", self.critic_loss),
            format!("{:.6}", self.policy_loss),
            or_empty(self.day_cost),
            or_empty(self.day_flow_deviation),
            or_empty(self.target_day_cost),
        ]
    }
}

/// SplitMix64 of `seed` and `k`: independent streams from one seed.
pub fn mix(seed: u64, k: u64) -> u64 {
    let mut z = seed ^ k.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The learner with its environments and its history.
pub struct Trainer<T: Task> {
    pub maac: Maac,
    envs: Vec<T>,
    pub buffer: Buffer,
    pub round: u64,
    pub env_steps: u64,
    pub updates: u64,
    since_update: u64,
    pub curve: Vec<CurvePoint>,
    pub wall_s: f64,
}

impl<T: Task> Trainer<T> {
    /// `envs`: `config.envs` copies of the task.
    pub fn new(envs: Vec<T>, config: MaacConfig) -> Result<Self, TrainError> {
        let Some(first) = envs.first() else { return Err(TrainError::Setup("no environments".into())) };
        let shape = Shape { agents: first.agents(), obs_dim: first.obs_dim(), actions: first.actions() };
        config.check().map_err(TrainError::Setup)?;
        Ok(Trainer {
            maac: Maac::new(shape, config)?,
            buffer: Buffer::new(config.buffer, shape.agents, shape.obs_dim),
            envs,
            round: 0,
            env_steps: 0,
            updates: 0,
            since_update: 0,
            curve: Vec::new(),
            wall_s: 0.0,
        })
    }

    pub fn config(&self) -> MaacConfig {
        self.maac.config
    }

    /// Episodes finished so far.
    pub fn episodes(&self) -> u64 {
        self.round * self.envs.len() as u64
    }

    /// One round: every environment plays one episode with the exploring policies; the
    /// update cycles fall due on the way.
    pub fn round(&mut self) -> Result<CurvePoint, TrainError> {
        let started = Instant::now();
        let c = self.maac.config;
        let Shape { agents: n, obs_dim: d, .. } = self.maac.shape;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(c.seed, self.round));
        let first = self.episodes();
        self.envs
            .par_iter_mut()
            .enumerate()
            .map(|(e, env)| env.reset(mix(c.seed ^ 0xE9, first + e as u64)))
            .collect::<Result<Vec<()>, EnvError>>()?;
        let e_count = self.envs.len();
        let mut returns = vec![0.0; e_count];
        let mut active: Vec<usize> = (0..e_count).collect();
        let mut losses = Losses::default();
        let mut counted = 0usize;
        let round = self.round;
        let not_finite = |what, value| TrainError::NotFinite { round, what, value };
        let finite_observations = |o: &[f32]| match o.iter().find(|x| !x.is_finite()) {
            Some(&x) => Err(not_finite("observation", f64::from(x))),
            None => Ok(()),
        };
        while !active.is_empty() {
            let b = active.len();
            let before: Vec<Vec<f32>> = active.iter().map(|&e| self.envs[e].observations().to_vec()).collect();
            before.iter().try_for_each(|o| finite_observations(o))?;
            let mut batch_obs = vec![0.0f32; n * b * d];
            for (j, o) in before.iter().enumerate() {
                for i in 0..n {
                    batch_obs[(i * b + j) * d..(i * b + j + 1) * d].copy_from_slice(&o[i * d..(i + 1) * d]);
                }
            }
            let chosen = self.maac.explore(&batch_obs, b, &mut rng)?;
            let per_env: Vec<Vec<usize>> =
                (0..b).map(|j| (0..n).map(|i| chosen[i * b + j] as usize).collect()).collect();
            let mut stepping: Vec<&mut T> = Vec::with_capacity(b);
            let mut wanted = active.iter().peekable();
            for (e, env) in self.envs.iter_mut().enumerate() {
                if wanted.peek() == Some(&&e) {
                    wanted.next();
                    stepping.push(env);
                }
            }
            let outcomes = stepping
                .into_par_iter()
                .zip(per_env.par_iter())
                .map(|(env, a)| env.step(a).map(|o| (o, env.observations().to_vec())))
                .collect::<Result<Vec<_>, EnvError>>()?;
            let mut still = Vec::with_capacity(b);
            for (j, (&e, (out, after))) in active.iter().zip(&outcomes).enumerate() {
                // (f32 in the buffer: a reward beyond its range is not finite there.)
                if !(out.reward as f32).is_finite() {
                    return Err(not_finite("reward", out.reward));
                }
                finite_observations(after)?;
                let actions: Vec<u32> = per_env[j].iter().map(|&a| a as u32).collect();
                self.buffer.push(&before[j], &actions, out.reward as f32, after, out.terminal);
                returns[e] += out.reward;
                if !out.done {
                    still.push(e);
                }
            }
            active = still;
            self.env_steps += b as u64;
            self.since_update += b as u64;
            if self.since_update >= c.steps_per_update as u64 && self.buffer.len() >= c.batch {
                self.since_update = 0;
                for _ in 0..c.updates_per_cycle {
                    let batch = self.buffer.sample(c.batch, &mut rng);
                    let l = self.maac.update(&batch, &mut rng)?;
                    for (what, value) in [("critic loss", l.critic), ("policy loss", l.policy)] {
                        if !value.is_finite() {
                            return Err(not_finite(what, value));
                        }
                    }
                    losses.critic += l.critic;
                    losses.policy += l.policy;
                    counted += 1;
                    self.updates += 1;
                }
            }
        }
        self.round += 1;
        self.wall_s += started.elapsed().as_secs_f64();
        let k = counted.max(1) as f64;
        let point = CurvePoint {
            episode: self.episodes(),
            reward: returns.iter().sum::<f64>() / e_count as f64,
            env_steps: self.env_steps,
            updates: self.updates,
            wall_s: self.wall_s,
            critic_loss: losses.critic / k,
            policy_loss: losses.policy / k,
            day_cost: None,
            day_flow_deviation: None,
            target_day_cost: None,
        };
        self.curve.push(point);
        Ok(point)
    }

    /// Save everything needed to resume: networks, optimiser states, replay buffer, counters,
    /// curve and configuration.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        let m = &self.maac;
        let mut f = TensorFile::default();
        f.insert_params("actors/", &m.actors.params)?;
        f.insert_params("target_actors/", &m.target_actors.params)?;
        f.insert_params("critic/", &m.critic.params)?;
        f.insert_params("target_critic/", &m.target_critic.params)?;
        for (prefix, opt) in [("actor_opt", &m.actor_opt), ("critic_opt", &m.critic_opt)] {
            for (k, (mk, vk)) in opt.m.iter().zip(&opt.v).enumerate() {
                f.insert(&format!("{prefix}/m/{k}"), mk)?;
                f.insert(&format!("{prefix}/v/{k}"), vk)?;
            }
            f.meta(&format!("{prefix}.t"), opt.t);
        }
        let b = &self.buffer;
        let (len, n, d) = (b.len(), b.agents, b.dim);
        let dev = &candle_core::Device::Cpu;
        if len > 0 {
            f.insert("buffer/obs", &Tensor::from_slice(&b.obs, (len, n, d), dev)?)?;
            f.insert("buffer/next_obs", &Tensor::from_slice(&b.next_obs, (len, n, d), dev)?)?;
            let actions: Vec<f32> = b.actions.iter().map(|&a| a as f32).collect();
            f.insert("buffer/actions", &Tensor::from_vec(actions, (len, n), dev)?)?;
            f.insert("buffer/rewards", &Tensor::from_slice(&b.rewards, len, dev)?)?;
            f.insert("buffer/terminal", &Tensor::from_slice(&b.terminal, len, dev)?)?;
        }
        f.meta("format", "fluidmas-maac-checkpoint");
        f.meta("buffer.pushed", b.pushed);
        f.meta("round", self.round);
        f.meta("env_steps", self.env_steps);
        f.meta("updates", self.updates);
        f.meta("since_update", self.since_update);
        f.meta("wall_s", self.wall_s);
        f.meta("envs", self.envs.len());
        f.meta("config", serde_json::to_string(&m.config).map_err(|e| TrainError::Setup(e.to_string()))?);
        f.meta("curve", serde_json::to_string(&self.curve).map_err(|e| TrainError::Setup(e.to_string()))?);
        f.write(path)?;
        Ok(())
    }

    /// Resume from a checkpoint written by [`save_checkpoint`](Self::save_checkpoint) with the
    /// same kind and number of environments.
    pub fn resume(envs: Vec<T>, path: &Path) -> Result<Self, TrainError> {
        let f = TensorFile::read(path)?;
        let field = |field: &str, value: String, rule: &str| {
            TrainError::File(PolicyError::Field {
                path: path.to_path_buf(),
                field: field.into(),
                value,
                rule: rule.into(),
            })
        };
        let text: String = f.field(path, "config")?;
        let config: MaacConfig =
            serde_json::from_str(&text).map_err(|e| field("config", text.clone(), &e.to_string()))?;
        let count: usize = f.field(path, "envs")?;
        if count != envs.len() {
            return Err(field(
                "envs",
                count.to_string(),
                &format!("resume with the same number of environments, not {}", envs.len()),
            ));
        }
        let mut t = Trainer::new(envs, config)?;
        let m = &mut t.maac;
        f.load_params(path, "actors/", &m.actors.params)?;
        f.load_params(path, "target_actors/", &m.target_actors.params)?;
        f.load_params(path, "critic/", &m.critic.params)?;
        f.load_params(path, "target_critic/", &m.target_critic.params)?;
        let dev = &candle_core::Device::Cpu;
        for (prefix, opt) in [("actor_opt", &mut m.actor_opt), ("critic_opt", &mut m.critic_opt)] {
            opt.t = f.field(path, &format!("{prefix}.t"))?;
            for k in 0..opt.m.len() {
                for (which, slot) in [("m", &mut opt.m[k]), ("v", &mut opt.v[k])] {
                    let key = format!("{prefix}/{which}/{k}");
                    let (shape, data) =
                        f.tensors.get(&key).ok_or_else(|| field(&key, "absent".into(), "missing tensor"))?;
                    if shape.as_slice() != slot.dims() {
                        return Err(field(&key, format!("{shape:?}"), "wrong shape"));
                    }
                    *slot = Tensor::from_slice(data, shape.as_slice(), dev)?;
                }
            }
        }
        let b = &mut t.buffer;
        let get = |key: &str| f.tensors.get(key).map(|(_, d)| d.clone()).unwrap_or_default();
        b.obs = get("buffer/obs");
        b.next_obs = get("buffer/next_obs");
        b.actions = get("buffer/actions").iter().map(|&a| a as u32).collect();
        b.rewards = get("buffer/rewards");
        b.terminal = get("buffer/terminal");
        b.pushed = f.field(path, "buffer.pushed")?;
        let len = b.rewards.len();
        let (n, d) = (b.agents, b.dim);
        if b.obs.len() != len * n * d
            || b.next_obs.len() != len * n * d
            || b.actions.len() != len * n
            || b.terminal.len() != len
        {
            return Err(field("buffer", len.to_string(), "inconsistent replay buffer"));
        }
        t.round = f.field(path, "round")?;
        t.env_steps = f.field(path, "env_steps")?;
        t.updates = f.field(path, "updates")?;
        t.since_update = f.field(path, "since_update")?;
        t.wall_s = f.field(path, "wall_s")?;
        let curve: String = f.field(path, "curve")?;
        t.curve = serde_json::from_str(&curve).map_err(|e| field("curve", "…".into(), &e.to_string()))?;
        Ok(t)
    }
}
