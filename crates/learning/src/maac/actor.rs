//! One agent's trained actor as plain arrays, for acting: the logits
//! z = W₃ σ(W₂ σ(W₁ o + b₁) + b₂) + b₃ of its observation o (`obs_dim` numbers, f32; σ =
//! LeakyReLU(0.01) as in training, [`super::nets::Actors`]) and the greedy action argmax_a z_a.
//!
//! Hand-written rather than candle because of a benchmark (`cargo bench -p learning --bench env
//! -- policy`, `docs/madrl.md`): candle hands even a 9-64-64-10 product to its thread pool, and
//! on a loaded machine an agent's decision waited 450–630 µs for busy worker threads (the 30-min
//! day of `madrl-central` took 15 s instead of 0.5 s). These loops run on the caller's thread,
//! in f32 as training does: the logits agree with candle's to rounding (the order of the sums
//! differs), the actions wherever the two best logits are not within that rounding.

use candle_core::Result;

use super::nets::Params;

/// One layer z = Wᵀ x + b, W stored as candle stores it: `inputs` rows of `outputs` entries.
#[derive(Debug, Clone, PartialEq)]
struct Layer {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Layer {
    /// Agent `agent`'s slice of the stacked layer `name` (`[agents, in, out]` weight, `[agents,
    /// 1, out]` bias) of `params`.
    fn of_agent(params: &Params, name: &str, agent: usize) -> Result<Self> {
        let tensor = |suffix: &str| {
            let key = format!("{name}.{suffix}");
            params
                .vars
                .iter()
                .find(|(n, _)| *n == key)
                .map(|(_, v)| v.as_tensor().clone())
                .ok_or_else(|| candle_core::Error::Msg(format!("the actor has no tensor {key}")))
        };
        let (weight, bias) = (tensor("weight")?, tensor("bias")?);
        let (_, inputs, outputs) = weight.dims3()?;
        let own = |t: &candle_core::Tensor| -> Result<Vec<f32>> { t.get(agent)?.flatten_all()?.to_vec1() };
        Ok(Layer { inputs, outputs, weight: own(&weight)?, bias: own(&bias)? })
    }

    /// z = Wᵀ x + b into `z` (`outputs` numbers), row by row: z += x_k · W[k, ·], which the
    /// compiler vectorises along the row.
    fn forward(&self, x: &[f32], z: &mut Vec<f32>) {
        z.clear();
        z.extend_from_slice(&self.bias);
        for (&xk, row) in x.iter().zip(self.weight.chunks_exact(self.outputs)) {
            for (zj, &w) in z.iter_mut().zip(row) {
                *zj += xk * w;
            }
        }
    }
}

/// Negative slope of the LeakyReLU, as in [`super::nets::leaky_relu`].
const SLOPE: f32 = 0.01;

fn leaky_relu_in_place(x: &mut [f32]) {
    for v in x {
        *v = v.max(*v * SLOPE);
    }
}

/// One agent's actor: observation → hidden → hidden → one logit per action level.
#[derive(Debug, Clone, PartialEq)]
pub struct ActorNet {
    layers: [Layer; 3],
}

impl ActorNet {
    /// Agent `agent`'s actor, its weights copied out of the stacked actors' `params`.
    pub fn of_agent(params: &Params, agent: usize) -> Result<Self> {
        let layers = [
            Layer::of_agent(params, "actor.fc1", agent)?,
            Layer::of_agent(params, "actor.fc2", agent)?,
            Layer::of_agent(params, "actor.out", agent)?,
        ];
        let chained = layers[0].outputs == layers[1].inputs && layers[1].outputs == layers[2].inputs;
        if !chained {
            candle_core::bail!(
                "the actor's layers do not chain: {:?}",
                layers.each_ref().map(|l| (l.inputs, l.outputs))
            );
        }
        Ok(ActorNet { layers })
    }

    /// Observation size D.
    pub fn obs_dim(&self) -> usize {
        self.layers[0].inputs
    }

    /// Its logits (one per action level) of `observation` (D numbers).
    pub fn logits(&self, observation: &[f32]) -> Result<Vec<f32>> {
        if observation.len() != self.obs_dim() {
            candle_core::bail!("an observation of {} numbers for an actor of {}", observation.len(), self.obs_dim());
        }
        let (mut a, mut b) = (Vec::new(), Vec::new());
        self.layers[0].forward(observation, &mut a);
        leaky_relu_in_place(&mut a);
        self.layers[1].forward(&a, &mut b);
        leaky_relu_in_place(&mut b);
        self.layers[2].forward(&b, &mut a);
        Ok(a)
    }

    /// Its most probable action: the first index of the largest logit (as candle's argmax).
    pub fn act(&self, observation: &[f32]) -> Result<usize> {
        let z = self.logits(observation)?;
        Ok(first_max(&z))
    }
}

/// Index of the first largest entry (0 for an empty slice).
fn first_max(z: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in z.iter().enumerate() {
        if v > z[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_of_equal_logits_is_chosen() {
        assert_eq!(first_max(&[0.0, 2.0, 2.0, 1.0]), 1);
        assert_eq!(first_max(&[3.0]), 0);
    }
}
