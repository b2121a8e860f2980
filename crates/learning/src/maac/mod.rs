//! MAAC — multi-agent actor-attention-critic (Iqbal & Sha, ICML 2019), as the paper uses it
//! (§2.3.2) and as the authors' code does it (see `docs/madrl.md` for where that differs from
//! their paper's figure):
//!
//! - critic (soft, entropy-regularised target with temperature 1/reward_scale):
//!   y_i = r̂ + γ (1 − terminal) Q̄_i(o′, a′) − log π̄_i(a′_i | o′_i) / reward_scale, a′ ~ π̄(o′);
//!   L_Q = Σ_i E[(Q_i(o, a) − y_i)²] + c_att Σ_h mean(attention logits²); gradients of the
//!   parts all agents share are scaled by 1/n, the global gradient norm is clipped at
//!   `critic_clip · n`; Adam with L2 weight decay;
//! - actors: a ~ π(o) fresh, advantage A_i = Q_i(o, a) − Σ_b π_i(b | o_i) Q_i(o, (b, a_−i))
//!   (the counterfactual baseline), L_π = Σ_i E[log π_i(a_i) · (log π_i(a_i) / reward_scale −
//!   A_i)] (the bracket held constant) + c_logit · mean(logits²); each agent's gradient norm
//!   clipped at `policy_clip`;
//! - target networks θ̄ ← (1 − τ) θ̄ + τ θ after every update.
//!
//! [`train::Trainer`] trains on any [`Task`](crate::env::Task) (the environment API of [`crate::env`]): it
//! collects experience from many copies in parallel and updates.

pub mod actor;
pub mod adam;
pub mod buffer;
pub mod nets;
pub mod policy;
pub mod train;

use candle_core::{Device, Result, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use adam::{Adam, clip_global, clip_per_agent, gradients};
use buffer::Batch;
use nets::{Actors, Critic, Shape, log_softmax, one_hot, sample, softmax};

/// The hyperparameters; defaults are the reference implementation's (`main.py`) except where
/// noted in `docs/madrl.md`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaacConfig {
    /// Environments stepped in parallel (rollout threads).
    pub envs: usize,
    pub buffer: usize,
    pub batch: usize,
    /// One update cycle per this many environment steps (counted over environments).
    pub steps_per_update: usize,
    pub updates_per_cycle: usize,
    pub pi_lr: f64,
    pub q_lr: f64,
    pub tau: f64,
    pub gamma: f64,
    /// Temperature = 1 / reward_scale.
    pub reward_scale: f64,
    pub heads: usize,
    pub actor_hidden: usize,
    pub critic_hidden: usize,
    pub critic_weight_decay: f64,
    /// Factor of the attention-logit regulariser.
    pub attention_penalty: f64,
    /// Factor of the policy-logit regulariser.
    pub logit_penalty: f64,
    pub policy_clip: f64,
    /// The critic's gradient norm is clipped at this × agents.
    pub critic_clip: f64,
    pub seed: u64,
}

impl Default for MaacConfig {
    fn default() -> Self {
        MaacConfig {
            envs: 12,
            buffer: 1_000_000,
            batch: 1024,
            steps_per_update: 100,
            updates_per_cycle: 4,
            pi_lr: 1e-3,
            q_lr: 1e-3,
            tau: 1e-3,
            gamma: 0.99,
            reward_scale: 100.0,
            heads: 4,
            actor_hidden: 128,
            critic_hidden: 128,
            critic_weight_decay: 1e-3,
            attention_penalty: 1e-3,
            logit_penalty: 1e-3,
            policy_clip: 0.5,
            critic_clip: 10.0,
            seed: 0,
        }
    }
}

impl MaacConfig {
    /// Every hyperparameter within its meaningful range; the first one that is not, named.
    pub fn check(&self) -> std::result::Result<(), String> {
        let whole = [
            ("envs", self.envs),
            ("batch", self.batch),
            ("steps_per_update", self.steps_per_update),
            ("updates_per_cycle", self.updates_per_cycle),
            ("heads", self.heads),
            ("actor_hidden", self.actor_hidden),
            ("critic_hidden", self.critic_hidden),
        ];
        if let Some((name, _)) = whole.iter().find(|(_, v)| *v == 0) {
            return Err(format!("{name} must be at least 1"));
        }
        if self.buffer < self.batch {
            return Err(format!("buffer ({}) must hold at least one batch ({})", self.buffer, self.batch));
        }
        if !self.critic_hidden.is_multiple_of(self.heads) {
            return Err(format!("critic_hidden ({}) must be a multiple of heads ({})", self.critic_hidden, self.heads));
        }
        let unit = [("gamma", self.gamma, false), ("tau", self.tau, true)];
        for (name, v, open_at_zero) in unit {
            if !(v <= 1.0 && (v > 0.0 || (!open_at_zero && v == 0.0))) {
                return Err(format!("{name} must lie in {}0, 1], got {v}", if open_at_zero { "(" } else { "[" }));
            }
        }
        let positive = [
            ("pi_lr", self.pi_lr),
            ("q_lr", self.q_lr),
            ("reward_scale", self.reward_scale),
            ("policy_clip", self.policy_clip),
            ("critic_clip", self.critic_clip),
        ];
        if let Some((name, v)) = positive.iter().find(|(_, v)| !(*v > 0.0 && v.is_finite())) {
            return Err(format!("{name} must be a positive number, got {v}"));
        }
        let non_negative = [
            ("critic_weight_decay", self.critic_weight_decay),
            ("attention_penalty", self.attention_penalty),
            ("logit_penalty", self.logit_penalty),
        ];
        if let Some((name, v)) = non_negative.iter().find(|(_, v)| !(*v >= 0.0 && v.is_finite())) {
            return Err(format!("{name} must be zero or positive, got {v}"));
        }
        Ok(())
    }
}

/// Losses of one update, for the log.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Losses {
    pub critic: f64,
    pub policy: f64,
}

/// The learner: actors, attention critic, their targets and optimisers.
#[derive(Debug, Clone)]
pub struct Maac {
    pub config: MaacConfig,
    pub shape: Shape,
    pub actors: Actors,
    pub target_actors: Actors,
    pub critic: Critic,
    pub target_critic: Critic,
    pub actor_opt: Adam,
    pub critic_opt: Adam,
}

fn tensor(data: &[f32], shape: (usize, usize, usize)) -> Result<Tensor> {
    Tensor::from_slice(data, shape, &Device::Cpu)
}

impl Maac {
    pub fn new(shape: Shape, config: MaacConfig) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let actors = Actors::new(shape, config.actor_hidden, &mut rng)?;
        let critic = Critic::new(shape, config.critic_hidden, config.heads, &mut rng)?;
        let target_actors = Actors::new(shape, config.actor_hidden, &mut rng)?;
        let target_critic = Critic::new(shape, config.critic_hidden, config.heads, &mut rng)?;
        target_actors.params.copy_from(&actors.params)?;
        target_critic.params.copy_from(&critic.params)?;
        Ok(Maac {
            actor_opt: Adam::new(&actors.params.vars, config.pi_lr, 0.0)?,
            critic_opt: Adam::new(&critic.params.vars, config.q_lr, config.critic_weight_decay)?,
            config,
            shape,
            actors,
            target_actors,
            critic,
            target_critic,
        })
    }

    /// Actions sampled from the current policies for observations `[n, B, D]` (agent-major).
    pub fn explore(&self, obs: &[f32], b: usize, rng: &mut ChaCha8Rng) -> Result<Vec<u32>> {
        let obs = tensor(obs, (self.shape.agents, b, self.shape.obs_dim))?;
        sample(&softmax(&self.actors.logits(&obs)?)?, rng)
    }

    /// One critic update, one policy update and the soft target updates on `batch`.
    pub fn update(&mut self, batch: &Batch, rng: &mut ChaCha8Rng) -> Result<Losses> {
        let Shape { agents: n, obs_dim: d, actions: m } = self.shape;
        let c = self.config;
        let b = batch.size;
        let obs = tensor(&batch.obs, (n, b, d))?;
        let next_obs = tensor(&batch.next_obs, (n, b, d))?;
        let taken = one_hot(&batch.actions, n, b, m)?;
        let rewards = Tensor::from_slice(&batch.rewards, (1, b, 1), &Device::Cpu)?;
        let continues =
            Tensor::from_vec(batch.terminal.iter().map(|t| 1.0 - t).collect::<Vec<f32>>(), (1, b, 1), &Device::Cpu)?;

        // critic
        let next_logits = self.target_actors.logits(&next_obs)?;
        let next_actions = one_hot(&sample(&softmax(&next_logits)?, rng)?, n, b, m)?;
        let next_logp = (log_softmax(&next_logits)? * &next_actions)?.sum_keepdim(2)?;
        let next_q = (self.target_critic.forward(&next_obs, &next_actions)?.q_all * &next_actions)?.sum_keepdim(2)?;
        let target = (rewards.broadcast_add(&next_q.broadcast_mul(&continues)?.affine(c.gamma, 0.0)?)?
            - (next_logp / c.reward_scale)?)?
            .detach();
        let out = self.critic.forward(&obs, &taken)?;
        let q = (out.q_all * &taken)?.sum_keepdim(2)?;
        let td = (q - target)?.sqr()?.sum_all()?.affine(1.0 / b as f64, 0.0)?;
        let critic_loss = (&td + (out.logit_penalty * (c.attention_penalty * c.heads as f64))?)?;
        let mut grads = gradients(&critic_loss.backward()?, &self.critic.params.vars)?;
        for &k in &self.critic.shared {
            grads[k] = (&grads[k] / n as f64)?;
        }
        clip_global(&mut grads, c.critic_clip * n as f64)?;
        self.critic_opt.step(&self.critic.params.vars, &grads)?;

        // actors
        let logits = self.actors.logits(&obs)?;
        let probs = softmax(&logits)?;
        let logp_all = log_softmax(&logits)?;
        let fresh = one_hot(&sample(&probs, rng)?, n, b, m)?;
        let logp = (&logp_all * &fresh)?.sum_keepdim(2)?;
        let q_all = self.critic.forward(&obs, &fresh)?.q_all.detach();
        let q = (&q_all * &fresh)?.sum_keepdim(2)?;
        let baseline = (&q_all * probs.detach())?.sum_keepdim(2)?;
        let advantage = (q - baseline)?;
        let weight = ((logp.detach() / c.reward_scale)? - advantage)?.detach();
        let policy_loss = ((&logp * weight)?.sum_all()?.affine(1.0 / b as f64, 0.0)?
            + (logits.sqr()?.mean_all()?.affine(c.logit_penalty * n as f64, 0.0))?)?;
        let mut grads = gradients(&policy_loss.backward()?, &self.actors.params.vars)?;
        clip_per_agent(&mut grads, c.policy_clip)?;
        self.actor_opt.step(&self.actors.params.vars, &grads)?;

        let flush = self.critic_opt.t.is_multiple_of(adam::FLUSH_EVERY);
        self.target_critic.params.soft_update(&self.critic.params, c.tau, flush)?;
        self.target_actors.params.soft_update(&self.actors.params, c.tau, flush)?;
        Ok(Losses { critic: td.to_scalar::<f32>()? as f64, policy: policy_loss.to_scalar::<f32>()? as f64 })
    }
}
