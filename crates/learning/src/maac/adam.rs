//! Adam with classic L2 weight decay (PyTorch's `Adam(weight_decay=…)`, as the reference MAAC
//! uses; not AdamW), and gradient-norm clipping.
//!
//! g ← g + λ θ; m ← β₁ m + (1 − β₁) g; v ← β₂ v + (1 − β₂) g²;
//! θ ← θ − η m̂ / (√v̂ + ε), m̂ = m / (1 − β₁ᵗ), v̂ = v / (1 − β₂ᵗ).

use candle_core::{Result, Tensor, Var};

#[derive(Debug, Clone)]
pub struct Adam {
    pub lr: f64,
    pub weight_decay: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    /// Steps taken.
    pub t: u64,
    pub m: Vec<Tensor>,
    pub v: Vec<Tensor>,
}

impl Adam {
    /// For parameters `vars`.
    pub fn new(vars: &[(String, Var)], lr: f64, weight_decay: f64) -> Result<Self> {
        let zeros = || vars.iter().map(|(_, v)| v.as_tensor().zeros_like()).collect::<Result<Vec<_>>>();
        Ok(Adam { lr, weight_decay, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: zeros()?, v: zeros()? })
    }

    /// One step with gradients `grads` (one per parameter).
    pub fn step(&mut self, vars: &[(String, Var)], grads: &[Tensor]) -> Result<()> {
        self.t += 1;
        let c1 = 1.0 - self.beta1.powi(self.t as i32);
        let c2 = 1.0 - self.beta2.powi(self.t as i32);
        for (k, ((_, var), g)) in vars.iter().zip(grads).enumerate() {
            let theta = var.as_tensor();
            let g = if self.weight_decay > 0.0 { (g + (theta * self.weight_decay)?)? } else { g.clone() };
            // Detached: the moments must not keep the history of every step's graph alive.
            let g = g.detach();
            self.m[k] = ((&self.m[k] * self.beta1)? + (&g * (1.0 - self.beta1))?)?.detach();
            self.v[k] = ((&self.v[k] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?.detach();
            let step = ((&self.m[k] / c1)? / ((&self.v[k] / c2)?.sqrt()? + self.eps)?)?;
            var.set(&(theta - (step * self.lr)?)?)?;
        }
        Ok(())
    }
}

/// The gradients of `vars` in `store` (zero where a parameter got none).
pub fn gradients(store: &candle_core::backprop::GradStore, vars: &[(String, Var)]) -> Result<Vec<Tensor>> {
    vars.iter().map(|(_, v)| store.get(v).cloned().map_or_else(|| v.as_tensor().zeros_like(), Ok)).collect()
}

/// Scale all `grads` together so that their global L2 norm is at most `max`; returns the norm
/// before clipping.
pub fn clip_global(grads: &mut [Tensor], max: f64) -> Result<f64> {
    let mut sq = 0.0;
    for g in grads.iter() {
        sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
    }
    let norm = sq.sqrt();
    if norm > max {
        let s = max / (norm + 1e-6);
        for g in grads.iter_mut() {
            *g = (&*g * s)?;
        }
    }
    Ok(norm)
}

/// Clip per agent: every gradient has the agent on its first axis; agent i's gradients are
/// scaled together so that their norm is at most `max`.
pub fn clip_per_agent(grads: &mut [Tensor], max: f64) -> Result<()> {
    let Some(first) = grads.first() else { return Ok(()) };
    let n = first.dim(0)?;
    let mut sq = Tensor::zeros(n, candle_core::DType::F32, first.device())?;
    for g in grads.iter() {
        sq = (sq + g.sqr()?.flatten_from(1)?.sum(1)?)?;
    }
    let norms: Vec<f32> = sq.sqrt()?.to_vec1()?;
    let scale: Vec<f32> =
        norms.iter().map(|&x| if x as f64 > max { (max / (x as f64 + 1e-6)) as f32 } else { 1.0 }).collect();
    let scale = Tensor::from_vec(scale, n, first.device())?;
    for g in grads.iter_mut() {
        let mut shape = vec![1usize; g.rank()];
        shape[0] = n;
        *g = g.broadcast_mul(&scale.reshape(shape)?)?;
    }
    Ok(())
}
