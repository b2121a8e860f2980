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
            let theta = (theta - (step * self.lr)?)?;
            if self.t.is_multiple_of(FLUSH_EVERY) {
                self.m[k] = flush_subnormals(&self.m[k])?;
                self.v[k] = flush_subnormals(&self.v[k])?;
                var.set(&flush_subnormals(&theta)?)?;
            } else {
                var.set(&theta)?;
            }
        }
        Ok(())
    }
}

/// Steps between two flushes of subnormal parameters and moments ([`flush_subnormals`]; also of
/// the target networks, which decay towards flushed weights by 1 − τ per step): they
/// take thousands of steps to decay that far, and flushing at every step makes training 1.7
/// times slower at its start.
pub const FLUSH_EVERY: u64 = 25;

/// `x` with its subnormal entries (0 < |x| < f32::MIN_POSITIVE ≈ 1.2·10⁻³⁸) set to 0.
///
/// A weight whose input is always 0 (a valve's power in the central observation, for one) gets
/// no gradient but the weight decay, and shrinks by a constant factor per step into the
/// subnormal range, where every multiply-add on it takes a slow microcode path. Measured on the
/// central variant trained without flushing: a quarter of the critic's key and query weights
/// are subnormal after 2,100 episodes, the matrix products take 76 % of the time against 16 %
/// at the start, and 300 episodes take 85 s against 22 s. Flushing them is what the CPU's
/// flush-to-zero mode would do, without setting it per thread.
pub fn flush_subnormals(x: &Tensor) -> Result<Tensor> {
    let normal = x.abs()?.ge(f32::MIN_POSITIVE as f64)?;
    normal.where_cond(x, &x.zeros_like()?)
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

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn subnormal_parameters_are_flushed_to_zero_every_few_steps_and_normal_ones_kept() {
        let tiny = f32::MIN_POSITIVE / 4.0;
        assert!(tiny > 0.0 && !tiny.is_normal());
        let x = Tensor::new(&[tiny, -tiny, 0.5, -1e-30, 0.0], &Device::Cpu).unwrap();
        let flushed: Vec<f32> = flush_subnormals(&x).unwrap().to_vec1().unwrap();
        assert_eq!(flushed, vec![0.0, 0.0, 0.5, -1e-30, 0.0]);
        // A parameter with no gradient but the weight decay, once it has decayed that far: it
        // is 0 after the next flush, and a normal one moves as Adam says.
        let vars = vec![("w".to_string(), Var::new(&[tiny, 1.0], &Device::Cpu).unwrap())];
        let mut adam = Adam::new(&vars, 1e-3, 0.0).unwrap();
        let zero = vec![Tensor::new(&[0.0f32, 0.0], &Device::Cpu).unwrap()];
        for _ in 0..FLUSH_EVERY {
            adam.step(&vars, &zero).unwrap();
        }
        let w: Vec<f32> = vars[0].1.as_tensor().to_vec1().unwrap();
        assert_eq!(w, vec![0.0, 1.0]);
    }
}
