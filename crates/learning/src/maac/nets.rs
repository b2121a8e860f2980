//! The networks of MAAC, one copy per agent stacked along a leading agent axis so that all
//! agents go through one batched matrix product: tensors are `[agents, batch, features]`.
//!
//! - [`Actors`]: π_i(a | o_i) = softmax(W₃ σ(W₂ σ(W₁ o_i))), σ = LeakyReLU(0.01).
//! - [`Critic`]: the attention critic of Iqbal & Sha (2019) as their code has it: per agent an
//!   encoder e_i = σ(W (o_i ⊕ a_i)) and a state encoder s_i = σ(W o_i); per head h, shared by
//!   all agents, query q = W_q s_i, keys k_j = W_k e_j, values v_j = σ(W_v e_j + b); weights
//!   α_ij = softmax_{j ≠ i}(q·k_j / √d); x_i = Σ_j α_ij v_j; Q_i(o, ·) = W₂ σ(W₁ (s_i ⊕ x_i)) for
//!   every action of agent i (its own action enters only through the others' attention).

use candle_core::{D, DType, Device, Result, Tensor, Var};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Negative slope of the LeakyReLU.
const SLOPE: f64 = 0.01;

pub fn leaky_relu(x: &Tensor) -> Result<Tensor> {
    x.maximum(&(x * SLOPE)?)
}

/// Softmax over the last axis.
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    let e = x.broadcast_sub(&x.max_keepdim(D::Minus1)?)?.exp()?;
    e.broadcast_div(&e.sum_keepdim(D::Minus1)?)
}

/// Log-softmax over the last axis.
pub fn log_softmax(x: &Tensor) -> Result<Tensor> {
    let z = x.broadcast_sub(&x.max_keepdim(D::Minus1)?)?;
    z.broadcast_sub(&z.exp()?.sum_keepdim(D::Minus1)?.log()?)
}

/// Named trainable tensors, in a fixed order (for the optimiser, soft updates and files).
#[derive(Debug, Clone, Default)]
pub struct Params {
    pub vars: Vec<(String, Var)>,
}

impl Params {
    /// A new tensor of `shape` drawn from U(−bound, bound) (PyTorch's default for linear
    /// layers, bound = 1/√fan_in).
    fn uniform(&mut self, name: String, shape: &[usize], bound: f64, rng: &mut ChaCha8Rng) -> Result<Var> {
        let count: usize = shape.iter().product();
        let data: Vec<f32> = (0..count).map(|_| (bound * (2.0 * rng.random::<f64>() - 1.0)) as f32).collect();
        let var = Var::from_tensor(&Tensor::from_vec(data, shape, &Device::Cpu)?)?;
        self.vars.push((name, var.clone()));
        Ok(var)
    }

    pub fn tensors(&self) -> Vec<Tensor> {
        self.vars.iter().map(|(_, v)| v.as_tensor().clone()).collect()
    }

    /// Copy every value of `other` (same layout) into these.
    pub fn copy_from(&self, other: &Params) -> Result<()> {
        for ((_, t), (_, s)) in self.vars.iter().zip(&other.vars) {
            t.set(s.as_tensor())?;
        }
        Ok(())
    }

    /// θ̄ ← (1 − τ) θ̄ + τ θ, with subnormal entries set to 0 where `flush` (see
    /// [`crate::maac::adam::flush_subnormals`]).
    pub fn soft_update(&self, source: &Params, tau: f64, flush: bool) -> Result<()> {
        for ((_, t), (_, s)) in self.vars.iter().zip(&source.vars) {
            let mixed = ((t.as_tensor() * (1.0 - tau))? + (s.as_tensor() * tau)?)?;
            t.set(&if flush { super::adam::flush_subnormals(&mixed)? } else { mixed })?;
        }
        Ok(())
    }
}

/// One linear layer per agent: y_i = x_i W_i + b_i; x `[n, B, in]` → `[n, B, out]`.
#[derive(Debug, Clone)]
pub struct Stacked {
    w: Var,
    b: Var,
}

impl Stacked {
    fn new(p: &mut Params, name: &str, n: usize, inputs: usize, outputs: usize, rng: &mut ChaCha8Rng) -> Result<Self> {
        let bound = 1.0 / (inputs as f64).sqrt();
        let w = p.uniform(format!("{name}.weight"), &[n, inputs, outputs], bound, rng)?;
        let b = p.uniform(format!("{name}.bias"), &[n, 1, outputs], bound, rng)?;
        Ok(Stacked { w, b })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.matmul(self.w.as_tensor())?.broadcast_add(self.b.as_tensor())
    }
}

/// Sizes of the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    pub agents: usize,
    pub obs_dim: usize,
    pub actions: usize,
}

/// Every agent's policy network.
#[derive(Debug, Clone)]
pub struct Actors {
    pub params: Params,
    layers: [Stacked; 3],
}

impl Actors {
    pub fn new(shape: Shape, hidden: usize, rng: &mut ChaCha8Rng) -> Result<Self> {
        let mut p = Params::default();
        let Shape { agents: n, obs_dim, actions } = shape;
        let layers = [
            Stacked::new(&mut p, "actor.fc1", n, obs_dim, hidden, rng)?,
            Stacked::new(&mut p, "actor.fc2", n, hidden, hidden, rng)?,
            Stacked::new(&mut p, "actor.out", n, hidden, actions, rng)?,
        ];
        Ok(Actors { params: p, layers })
    }

    /// Action logits `[n, B, M]` of observations `[n, B, D]`.
    pub fn logits(&self, obs: &Tensor) -> Result<Tensor> {
        let h = leaky_relu(&self.layers[0].forward(obs)?)?;
        let h = leaky_relu(&self.layers[1].forward(&h)?)?;
        self.layers[2].forward(&h)
    }
}

/// What the critic computes for a batch.
#[derive(Debug, Clone)]
pub struct CriticOutput {
    /// Q_i(o, (a, a_−i)) for every action a of agent i: `[n, B, M]`.
    pub q_all: Tensor,
    /// The attention regulariser Σ_h mean(logits²) (without its factor).
    pub logit_penalty: Tensor,
    /// Attention weights `[B, heads, n, n]`: row i over the others j (0 on the diagonal).
    pub weights: Tensor,
}

/// The attention critic.
#[derive(Debug, Clone)]
pub struct Critic {
    pub params: Params,
    /// Indices in `params` of the parts every agent's Q uses (scaled by 1/n in the update).
    pub shared: Vec<usize>,
    heads: usize,
    sa_encoder: Stacked,
    s_encoder: Stacked,
    key: Var,
    query: Var,
    value_w: Var,
    value_b: Var,
    head1: Stacked,
    head2: Stacked,
    /// −1e9 on the diagonal, 0 elsewhere: `[n, n]`.
    mask: Tensor,
    /// 0 on the diagonal, 1 elsewhere: `[n, n]`.
    others: Tensor,
}

impl Critic {
    /// `hidden` must be a multiple of `heads`; at least two agents.
    pub fn new(shape: Shape, hidden: usize, heads: usize, rng: &mut ChaCha8Rng) -> Result<Self> {
        let Shape { agents: n, obs_dim, actions } = shape;
        if n < 2 || heads == 0 || !hidden.is_multiple_of(heads) {
            candle_core::bail!(
                "the attention critic needs ≥ 2 agents and hidden ({hidden}) a multiple of heads ({heads})"
            );
        }
        let mut p = Params::default();
        let sa_encoder = Stacked::new(&mut p, "critic.sa_encoder", n, obs_dim + actions, hidden, rng)?;
        let mut shared: Vec<usize> = (0..p.vars.len()).collect();
        let s_encoder = Stacked::new(&mut p, "critic.s_encoder", n, obs_dim, hidden, rng)?;
        let bound = 1.0 / (hidden as f64).sqrt();
        let first = p.vars.len();
        let key = p.uniform("critic.key".into(), &[hidden, hidden], bound, rng)?;
        let query = p.uniform("critic.query".into(), &[hidden, hidden], bound, rng)?;
        let value_w = p.uniform("critic.value.weight".into(), &[hidden, hidden], bound, rng)?;
        let value_b = p.uniform("critic.value.bias".into(), &[hidden], bound, rng)?;
        shared.extend(first..p.vars.len());
        let head1 = Stacked::new(&mut p, "critic.head1", n, 2 * hidden, hidden, rng)?;
        let head2 = Stacked::new(&mut p, "critic.head2", n, hidden, actions, rng)?;
        let eye: Vec<f32> = (0..n * n).map(|k| if k / n == k % n { 1.0 } else { 0.0 }).collect();
        let eye = Tensor::from_vec(eye, (n, n), &Device::Cpu)?;
        let mask = (&eye * -1e9)?;
        let others = (1.0 - &eye)?;
        Ok(Critic {
            params: p,
            shared,
            heads,
            sa_encoder,
            s_encoder,
            key,
            query,
            value_w,
            value_b,
            head1,
            head2,
            mask,
            others,
        })
    }

    /// Q values for observations `[n, B, D]` and one-hot actions `[n, B, M]`.
    pub fn forward(&self, obs: &Tensor, actions: &Tensor) -> Result<CriticOutput> {
        let (n, b, _) = obs.dims3()?;
        let h = self.heads;
        let e = leaky_relu(&self.sa_encoder.forward(&Tensor::cat(&[obs, actions], 2)?)?)?;
        let s = leaky_relu(&self.s_encoder.forward(obs)?)?;
        let hidden = e.dim(2)?;
        let d = hidden / h;
        // [n, B, H] → [B, heads, n, d]
        let split = |x: Tensor| -> Result<Tensor> { x.reshape((n, b, h, d))?.permute((1, 2, 0, 3))?.contiguous() };
        let keys = split(e.broadcast_matmul(self.key.as_tensor())?)?;
        let queries = split(s.broadcast_matmul(self.query.as_tensor())?)?;
        let values = split(leaky_relu(
            &e.broadcast_matmul(self.value_w.as_tensor())?.broadcast_add(self.value_b.as_tensor())?,
        )?)?;
        let logits = (queries.matmul(&keys.transpose(2, 3)?.contiguous()?)? / (d as f64).sqrt())?;
        let weights = softmax(&logits.broadcast_add(&self.mask)?)?;
        let attended = weights.matmul(&values)?.permute((2, 0, 1, 3))?.reshape((n, b, hidden))?;
        let x = Tensor::cat(&[&s, &attended], 2)?;
        let q_all = self.head2.forward(&leaky_relu(&self.head1.forward(&x)?)?)?;
        let count = (b * n * (n - 1)) as f64;
        let logit_penalty = (logits.sqr()?.broadcast_mul(&self.others)?.sum_all()? / count)?;
        Ok(CriticOutput { q_all, logit_penalty, weights })
    }
}

/// One-hot encoding `[n, B, M]` of actions given agent-major (`actions[i * B + b]`).
pub fn one_hot(actions: &[u32], n: usize, b: usize, m: usize) -> Result<Tensor> {
    let mut data = vec![0f32; n * b * m];
    for (k, &a) in actions.iter().enumerate() {
        data[k * m + a as usize] = 1.0;
    }
    Tensor::from_vec(data, (n, b, m), &Device::Cpu)
}

/// Draw one action per row of `probs` `[n, B, M]` (agent-major result).
pub fn sample(probs: &Tensor, rng: &mut ChaCha8Rng) -> Result<Vec<u32>> {
    let m = probs.dim(D::Minus1)?;
    let flat: Vec<f32> = probs.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
    Ok(flat
        .chunks_exact(m)
        .map(|p| {
            let u = rng.random::<f32>() * p.iter().sum::<f32>();
            let mut acc = 0.0;
            for (a, &pa) in p.iter().enumerate() {
                acc += pa;
                if u < acc {
                    return a as u32;
                }
            }
            (m - 1) as u32
        })
        .collect())
}

/// The most probable action of each row of `logits` `[n, B, M]`.
pub fn greedy(logits: &Tensor) -> Result<Vec<u32>> {
    logits.argmax(D::Minus1)?.flatten_all()?.to_vec1()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_attention_critic_has_the_right_shapes_weights_that_sum_to_one_and_gradients_everywhere() {
        let shape = Shape { agents: 3, obs_dim: 5, actions: 4 };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let critic = Critic::new(shape, 16, 4, &mut rng).unwrap();
        let b = 6;
        let obs = Tensor::from_vec((0..3 * b * 5).map(|k| (k as f32 * 0.37).sin()).collect(), (3, b, 5), &Device::Cpu)
            .unwrap();
        let acts: Vec<u32> = (0..3 * b).map(|k| (k % 4) as u32).collect();
        let onehot = one_hot(&acts, 3, b, 4).unwrap();
        let out = critic.forward(&obs, &onehot).unwrap();
        assert_eq!(out.q_all.dims(), &[3, b, 4]);
        assert_eq!(out.weights.dims(), &[b, 4, 3, 3]);
        let flat: Vec<f32> = out.weights.flatten_all().unwrap().to_vec1().unwrap();
        for (k, r) in flat.chunks_exact(3).enumerate() {
            let i = k % 3;
            assert!((r.iter().sum::<f32>() - 1.0).abs() < 1e-5, "row {k}: {r:?}");
            assert!(r[i] < 1e-6, "an agent does not attend to itself: {r:?}");
        }
        // gradients of Σ Q_taken reach every part of the critic: encoders, attention and heads
        let q = out.q_all.broadcast_mul(&onehot).unwrap().sum_all().unwrap();
        let loss = (q + out.logit_penalty).unwrap();
        let grads = loss.backward().unwrap();
        for (name, v) in &critic.params.vars {
            let g = grads.get(v).unwrap_or_else(|| panic!("no gradient for {name}"));
            let norm: f32 = g.sqr().unwrap().sum_all().unwrap().to_scalar().unwrap();
            assert!(norm > 0.0 && norm.is_finite(), "{name}: |g|² = {norm}");
        }
        // an agent's own action does not enter its own Q head: change agent 0's action only
        let mut other = acts.clone();
        other[0] = (other[0] + 1) % 4;
        let q2 = critic.forward(&obs, &one_hot(&other, 3, b, 4).unwrap()).unwrap().q_all;
        let (a, c): (Vec<f32>, Vec<f32>) = (
            out.q_all.narrow(0, 0, 1).unwrap().flatten_all().unwrap().to_vec1().unwrap(),
            q2.narrow(0, 0, 1).unwrap().flatten_all().unwrap().to_vec1().unwrap(),
        );
        assert_eq!(a, c);
        let (a1, c1): (Vec<f32>, Vec<f32>) = (
            out.q_all.narrow(0, 1, 1).unwrap().flatten_all().unwrap().to_vec1().unwrap(),
            q2.narrow(0, 1, 1).unwrap().flatten_all().unwrap().to_vec1().unwrap(),
        );
        assert_ne!(a1, c1, "but it enters the others'");
    }

    #[test]
    fn actors_give_distributions_and_sampling_follows_them() {
        let shape = Shape { agents: 2, obs_dim: 3, actions: 5 };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let actors = Actors::new(shape, 8, &mut rng).unwrap();
        let obs = Tensor::ones((2, 4, 3), DType::F32, &Device::Cpu).unwrap();
        let logits = actors.logits(&obs).unwrap();
        assert_eq!(logits.dims(), &[2, 4, 5]);
        let p: Vec<f32> = softmax(&logits).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let lp: Vec<f32> = log_softmax(&logits).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        for (x, y) in p.iter().zip(&lp) {
            assert!((x.ln() - y).abs() < 1e-5);
        }
        let probs = Tensor::from_vec(vec![0.0f32, 0.25, 0.75, 0.0], (1, 1, 4), &Device::Cpu).unwrap();
        let mut counts = [0usize; 4];
        for _ in 0..4000 {
            counts[sample(&probs, &mut rng).unwrap()[0] as usize] += 1;
        }
        assert_eq!((counts[0], counts[3]), (0, 0));
        assert!((counts[2] as f64 / 4000.0 - 0.75).abs() < 0.03, "{counts:?}");
    }
}
