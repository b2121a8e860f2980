//! A multi-layer perceptron with logistic-sigmoid hidden layers and a linear output layer,
//! y = W_L σ(… σ(W_1 x + b_1) …) + b_L, σ(z) = 1 / (1 + e^−z) — the paper's surrogate (a
//! scikit-learn `MLPRegressor` with `activation="logistic"`) — trained by Adam on the mean
//! squared error.
//!
//! Written by hand, not on a deep-learning framework: the MPC's inner loop evaluates g(u) and
//! ∂c/∂u thousands of times per control step, and a framework's per-call overhead (≈ 16 µs for
//! a single-sample forward pass) is eight times the 2 µs budget. This module trains;
//! [`crate::inference`] evaluates a trained network fast.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::LearningError;
use crate::kernels::{accumulate_rows, affine, axpy, sigmoid_in_place};

/// The network: layer sizes and all parameters in one flat vector (layer by layer: weights row
/// by row, outputs × inputs, then biases).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    pub sizes: Vec<usize>,
    pub params: Vec<f64>,
}

/// Activations and back-propagated signals of one evaluation.
#[derive(Debug, Clone)]
pub struct Workspace {
    /// a[0] = input, a[l] = output of layer l.
    a: Vec<Vec<f64>>,
    /// δ[l] = ∂(output signal)/∂z_l for layer l (index l − 1).
    delta: Vec<Vec<f64>>,
}

impl Mlp {
    /// Glorot-uniform weights, zero biases, from `seed`.
    pub fn new(sizes: &[usize], seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = Vec::new();
        for w in sizes.windows(2) {
            let limit = (6.0 / (w[0] + w[1]) as f64).sqrt();
            params.extend((0..w[0] * w[1]).map(|_| limit * (2.0 * rng.random::<f64>() - 1.0)));
            params.extend(std::iter::repeat_n(0.0, w[1]));
        }
        Mlp { sizes: sizes.to_vec(), params }
    }

    /// Number of parameters the layer sizes call for.
    pub fn parameter_count(sizes: &[usize]) -> usize {
        sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    pub fn inputs(&self) -> usize {
        self.sizes[0]
    }

    pub fn outputs(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    pub fn workspace(&self) -> Workspace {
        Workspace {
            a: self.sizes.iter().map(|&n| vec![0.0; n]).collect(),
            delta: self.sizes[1..].iter().map(|&n| vec![0.0; n]).collect(),
        }
    }

    /// y = f(x); the activations stay in `ws` for [`Mlp::input_gradient`].
    pub fn forward<'w>(&self, x: &[f64], ws: &'w mut Workspace) -> &'w [f64] {
        ws.a[0].copy_from_slice(x);
        let layers = self.sizes.len() - 1;
        let mut offset = 0;
        for l in 0..layers {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let (w, rest) = self.params[offset..].split_at(n_in * n_out);
            let b = &rest[..n_out];
            offset += n_in * n_out + n_out;
            let (before, after) = ws.a.split_at_mut(l + 1);
            let (input, out) = (&before[l], &mut after[0]);
            affine(w, b, input, out);
            if l + 1 < layers {
                sigmoid_in_place(out);
            }
        }
        &ws.a[layers]
    }

    /// Back-propagate the output signal `dy` (∂L/∂y) of the last [`Mlp::forward`] into the
    /// deltas δ_l of every layer.
    fn back_propagate(&self, ws: &mut Workspace, dy: &[f64]) {
        let layers = self.sizes.len() - 1;
        ws.delta[layers - 1].copy_from_slice(dy);
        let mut offset = self.params.len();
        for l in (1..layers).rev() {
            // δ_l = (W_{l+1}ᵀ δ_{l+1}) ⊙ a_l (1 − a_l), σ' = σ (1 − σ)
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            offset -= n_in * n_out + n_out;
            let w = &self.params[offset..offset + n_in * n_out];
            let (lower, upper) = ws.delta.split_at_mut(l);
            let (below, above) = (&mut lower[l - 1], &upper[0]);
            below.fill(0.0);
            accumulate_rows(w, n_in, above, below);
            for (d, &a) in below.iter_mut().zip(&ws.a[l]) {
                *d *= a * (1.0 - a);
            }
        }
    }

    /// Add ∂L/∂θ for the output signal `dy` of the last forward pass to `grad` (one per
    /// parameter).
    fn accumulate_gradient(&self, ws: &mut Workspace, dy: &[f64], grad: &mut [f64]) {
        self.back_propagate(ws, dy);
        let mut offset = 0;
        for l in 0..self.sizes.len() - 1 {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let (gw, rest) = grad[offset..].split_at_mut(n_in * n_out);
            for (j, &d) in ws.delta[l].iter().enumerate() {
                axpy(d, &ws.a[l], &mut gw[j * n_in..(j + 1) * n_in]);
                rest[j] += d;
            }
            offset += n_in * n_out + n_out;
        }
    }
}

/// Adam on the mean squared error, with a cosine-decaying learning rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    pub epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    /// Learning rate at the last epoch (cosine schedule from `learning_rate`).
    pub final_learning_rate: f64,
    pub seed: u64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            hidden: vec![64, 64],
            epochs: 150,
            batch: 128,
            learning_rate: 3e-3,
            final_learning_rate: 3e-5,
            seed: 1,
        }
    }
}

/// Rows of a batch handled by one task; fixed, so the summed gradient — and the trained network —
/// do not depend on the number of threads.
const CHUNK: usize = 32;

/// Train an MLP on rows `x` (n_in each) → `y` (n_out each), already scaled, on the squared error
/// weighted entry by entry with `weights` (shaped as `y`; all 1 if `None`). `on_epoch(epoch,
/// training MSE)` is called after every epoch. A batch whose loss or step is not finite (a NaN
/// or ∞ in the rows, or a diverging step) stops training with [`LearningError::NotFinite`].
pub fn train(
    x: &[f64],
    y: &[f64],
    weights: Option<&[f64]>,
    n_in: usize,
    n_out: usize,
    options: &TrainOptions,
    on_epoch: &mut dyn FnMut(usize, f64),
) -> Result<Mlp, LearningError> {
    let sizes: Vec<usize> = std::iter::once(n_in).chain(options.hidden.iter().copied()).chain([n_out]).collect();
    let mut mlp = Mlp::new(&sizes, options.seed);
    let rows = x.len() / n_in;
    let p = mlp.params.len();
    let (mut m, mut v) = (vec![0.0; p], vec![0.0; p]);
    let (beta1, beta2, eps) = (0.9f64, 0.999f64, 1e-8);
    let mut order: Vec<usize> = (0..rows).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed.wrapping_add(1));
    let mut t = 0i32;
    for epoch in 0..options.epochs {
        // Fisher–Yates shuffle.
        for i in (1..rows).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let progress = epoch as f64 / (options.epochs.max(2) - 1) as f64;
        let lr = options.final_learning_rate
            + 0.5
                * (options.learning_rate - options.final_learning_rate)
                * (1.0 + (std::f64::consts::PI * progress).cos());
        let mut sse = 0.0;
        for (index, batch) in order.chunks(options.batch).enumerate() {
            let parts: Vec<(Vec<f64>, f64)> = batch
                .par_chunks(CHUNK)
                .map(|rows| {
                    let mut ws = mlp.workspace();
                    let mut grad = vec![0.0; p];
                    let mut dy = vec![0.0; n_out];
                    let mut sse = 0.0;
                    for &r in rows {
                        let out = mlp.forward(&x[r * n_in..(r + 1) * n_in], &mut ws);
                        for (j, (d, &o)) in dy.iter_mut().zip(out).enumerate() {
                            let k = r * n_out + j;
                            let w = weights.map_or(1.0, |w| w[k]);
                            let e = o - y[k];
                            *d = w * e;
                            sse += w * e * e;
                        }
                        mlp.accumulate_gradient(&mut ws, &dy, &mut grad);
                    }
                    (grad, sse)
                })
                .collect();
            let mut grad = vec![0.0; p];
            let mut batch_sse = 0.0;
            for (g, s) in parts {
                axpy(1.0, &g, &mut grad);
                sse += s;
                batch_sse += s;
            }
            let not_finite = |what, value| LearningError::NotFinite { epoch, batch: index, what, value };
            let batch_mse = batch_sse / (batch.len() * n_out) as f64;
            if !batch_mse.is_finite() {
                return Err(not_finite("training loss", batch_mse));
            }
            // ∂/∂θ of the batch's mean of ½ Σ w (y − t)², one Adam step.
            t += 1;
            let scale = 1.0 / batch.len() as f64;
            let (c1, c2) = (1.0 - beta1.powi(t), 1.0 - beta2.powi(t));
            for i in 0..p {
                let g = grad[i] * scale;
                m[i] = beta1 * m[i] + (1.0 - beta1) * g;
                v[i] = beta2 * v[i] + (1.0 - beta2) * g * g;
                mlp.params[i] -= lr * (m[i] / c1) / ((v[i] / c2).sqrt() + eps);
            }
            if let Some(&w) = mlp.params.iter().find(|w| !w.is_finite()) {
                return Err(not_finite("updated weight", w));
            }
        }
        on_epoch(epoch, sse / (rows * n_out) as f64);
    }
    Ok(mlp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameter_gradient_matches_finite_differences() {
        let mut mlp = Mlp::new(&[2, 3, 2], 4);
        let x = [0.4, -0.2];
        let target = [0.5, 1.5];
        let loss = |mlp: &Mlp| -> f64 {
            let mut ws = mlp.workspace();
            let y = mlp.forward(&x, &mut ws);
            0.5 * y.iter().zip(&target).map(|(a, b)| (a - b) * (a - b)).sum::<f64>()
        };
        let mut ws = mlp.workspace();
        let y = mlp.forward(&x, &mut ws).to_vec();
        let dy: Vec<f64> = y.iter().zip(&target).map(|(a, b)| a - b).collect();
        let mut grad = vec![0.0; mlp.params.len()];
        mlp.accumulate_gradient(&mut ws, &dy, &mut grad);
        for (i, &expected) in grad.iter().enumerate() {
            let h = 1e-6;
            let keep = mlp.params[i];
            mlp.params[i] = keep + h;
            let up = loss(&mlp);
            mlp.params[i] = keep - h;
            let down = loss(&mlp);
            mlp.params[i] = keep;
            assert!(((up - down) / (2.0 * h) - expected).abs() < 1e-8, "parameter {i}");
        }
        assert_eq!(mlp.params.len(), Mlp::parameter_count(&mlp.sizes));
    }

    #[test]
    fn learns_a_smooth_function_deterministically() {
        // y = (sin 3x₁ · x₂, x₁ + x₂²) on [0, 1]²
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let x: Vec<f64> = (0..4000).map(|_| rng.random::<f64>()).collect();
        let y: Vec<f64> = x.chunks(2).flat_map(|p| [(3.0 * p[0]).sin() * p[1], p[0] + p[1] * p[1]]).collect();
        let options = TrainOptions { hidden: vec![16, 16], epochs: 100, batch: 32, ..TrainOptions::default() };
        let mut curve = Vec::new();
        let a = train(&x, &y, None, 2, 2, &options, &mut |_, mse| curve.push(mse)).unwrap();
        // The targets' variance is about 0.16; the first epoch ends near it.
        let (first, last) = (curve[0], curve[curve.len() - 1]);
        assert!(last < 0.1 * first && last < 0.03, "training MSE {first} → {last}");
        let b = train(&x, &y, None, 2, 2, &options, &mut |_, _| {}).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn a_nan_in_the_data_stops_training_with_an_error_naming_where() {
        let mut x: Vec<f64> = (0..400).map(|k| (k % 37) as f64 / 37.0).collect();
        let y: Vec<f64> = x.iter().map(|v| 2.0 * v).collect();
        let options = TrainOptions { hidden: vec![4], epochs: 3, batch: 400, ..TrainOptions::default() };
        let mut epochs = 0;
        assert!(train(&x, &y, None, 1, 1, &options, &mut |_, _| epochs += 1).is_ok());
        assert_eq!(epochs, 3);
        // one NaN input: the first batch's loss is NaN, and no epoch completes
        x[123] = f64::NAN;
        let mut epochs = 0;
        let e = train(&x, &y, None, 1, 1, &options, &mut |_, _| epochs += 1).unwrap_err();
        assert!(
            matches!(e, LearningError::NotFinite { epoch: 0, batch: 0, what: "training loss", value } if value.is_nan()),
            "{e}"
        );
        assert_eq!(epochs, 0);
        // an infinite weight: the loss is not finite
        let weights: Vec<f64> = (0..400).map(|k| if k == 7 { f64::INFINITY } else { 1.0 }).collect();
        let x: Vec<f64> = (0..400).map(|k| (k % 37) as f64 / 37.0).collect();
        let e = train(&x, &y, Some(&weights), 1, 1, &options, &mut |_, _| {}).unwrap_err();
        assert!(e.to_string().contains("epoch 0, batch 0: the training loss is"), "{e}");
        // a step that throws the weights out of range
        let options = TrainOptions { learning_rate: f64::INFINITY, final_learning_rate: 1.0, ..options };
        let e = train(&x, &y, None, 1, 1, &options, &mut |_, _| {}).unwrap_err();
        assert!(matches!(e, LearningError::NotFinite { epoch: 0, batch: 0, what: "updated weight", .. }), "{e}");
    }
}
