//! The fast path of a trained [`Mlp`]: y = f(x) and the vector–Jacobian product (∂y/∂x)ᵀ dy,
//! for the MPC's inner loop, which calls them thousands of times per control step (target: both
//! together ≤ 2 µs for the booster station's 7-64-64-7 surrogate, `cargo bench -p learning
//! --bench surrogate`).
//!
//! What makes it fast, against [`Mlp::forward`] which training uses:
//! - every layer is stored twice, as Wᵀ for the forward pass and as W for the backward pass, so
//!   that both are the column-by-column product [`accumulate_rows`] — one broadcast and a few
//!   vector multiply-adds per input, no horizontal sums;
//! - rows are padded to a multiple of eight entries, so that the 7-wide input and output layers
//!   vectorise as well as the 64-wide hidden ones, and every matrix starts on a cache line
//!   ([`Aligned`]), so that no vector load of a row spans two lines;
//! - an affine scaling of the inputs and outputs (the surrogate's standardisation) is folded into
//!   the first and last layers;
//! - the sigmoid is the vectorisable one of [`crate::kernels`].

use crate::kernels::{accumulate_rows, sigmoid_in_place};
use crate::mlp::Mlp;

/// Rows padded to a multiple of this many entries (one AVX-512 register of f64).
const LANES: usize = 8;

fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// Numbers that start on a 64-byte boundary (a cache line, one AVX-512 register). A vector load
/// that spans two lines costs two: the 64 × 64 layer product took 30 % longer from a buffer
/// that `Vec` happened to place 32 bytes off a line (`cargo bench -p learning --bench
/// surrogate`). The data sit at the first aligned entry of a slightly longer `Vec`; a clone
/// re-aligns in its own buffer.
#[derive(Debug)]
struct Aligned {
    buffer: Vec<f64>,
    len: usize,
}

impl Aligned {
    fn new(data: &[f64]) -> Self {
        let mut buffer = vec![0.0; data.len() + LANES];
        let start = Self::start_of(&buffer);
        buffer[start..start + data.len()].copy_from_slice(data);
        Aligned { buffer, len: data.len() }
    }

    /// The first entry of `buffer` on a 64-byte boundary (0 where there is none, which is only
    /// slower).
    fn start_of(buffer: &[f64]) -> usize {
        let offset = buffer.as_ptr().align_offset(64);
        if offset < LANES { offset } else { 0 }
    }

    fn as_slice(&self) -> &[f64] {
        let start = Self::start_of(&self.buffer);
        &self.buffer[start..start + self.len]
    }
}

impl Clone for Aligned {
    fn clone(&self) -> Self {
        Aligned::new(self.as_slice())
    }
}

impl PartialEq for Aligned {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

/// One layer: z = W x + b, with W of n_out rows and n_in columns.
#[derive(Debug, Clone, PartialEq)]
struct Layer {
    n_in: usize,
    n_out: usize,
    /// Wᵀ: n_in rows, padded(n_out) apart.
    forward: Aligned,
    /// W: n_out rows, padded(n_in) apart.
    backward: Aligned,
    /// b, padded with zeros.
    bias: Vec<f64>,
}

/// A trained network laid out for evaluation, with the affine input and output scalings
/// x_scaled = (x − x_mean) / x_std and y = y_mean + y_std · y_scaled folded in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Inference {
    layers: Vec<Layer>,
}

/// An affine scaling per entry: (mean, standard deviation).
pub type Scaling<'a> = (&'a [f64], &'a [f64]);

/// Activations and back-propagated signals of one evaluation, padded.
#[derive(Debug, Clone, Default)]
pub struct InferenceWorkspace {
    /// a[0] = input, a[l] = output of layer l.
    a: Vec<Vec<f64>>,
    /// δ[l] = ∂(output signal)/∂z of layer l.
    delta: Vec<Vec<f64>>,
    dx: Vec<f64>,
    /// The first layer's sum before the held input's block of rows ([`Inference::hold`]).
    held: Vec<f64>,
    /// The sums of the blocks of rows after it, one padded row each.
    later: Vec<f64>,
}

impl Inference {
    /// The network `mlp` applied to (x − input.0) / input.1, its result scaled back to
    /// output.0 + output.1 · y.
    pub fn new(mlp: &Mlp, input: Scaling, output: Scaling) -> Self {
        let count = mlp.sizes.len() - 1;
        let mut offset = 0;
        let mut layers = Vec::with_capacity(count);
        for l in 0..count {
            let (n_in, n_out) = (mlp.sizes[l], mlp.sizes[l + 1]);
            let mut w = mlp.params[offset..offset + n_in * n_out].to_vec();
            let mut b = mlp.params[offset + n_in * n_out..offset + n_in * n_out + n_out].to_vec();
            offset += n_in * n_out + n_out;
            if l == 0 {
                // W (x − m)/s + b = (W/s) x + (b − Σ_i W_ji m_i / s_i)
                for j in 0..n_out {
                    for i in 0..n_in {
                        w[j * n_in + i] /= input.1[i];
                        b[j] -= w[j * n_in + i] * input.0[i];
                    }
                }
            }
            if l + 1 == count {
                // m + s (W a + b)
                for j in 0..n_out {
                    for i in 0..n_in {
                        w[j * n_in + i] *= output.1[j];
                    }
                    b[j] = output.0[j] + output.1[j] * b[j];
                }
            }
            let (p_in, p_out) = (padded(n_in), padded(n_out));
            let mut forward = vec![0.0; n_in * p_out];
            let mut backward = vec![0.0; n_out * p_in];
            for j in 0..n_out {
                for i in 0..n_in {
                    forward[i * p_out + j] = w[j * n_in + i];
                    backward[j * p_in + i] = w[j * n_in + i];
                }
            }
            b.resize(p_out, 0.0);
            layers.push(Layer {
                n_in,
                n_out,
                forward: Aligned::new(&forward),
                backward: Aligned::new(&backward),
                bias: b,
            });
        }
        Inference { layers }
    }

    /// The same network with only the outputs `outputs` (indices, in the order given) of its
    /// last layer: y′_k = y_{outputs[k]}, each to the bit of [`Inference::forward`]'s (the same
    /// sums in the same order), the last layer's product k rows long instead of n_out. A DMPC
    /// agent whose objective counts its neighbourhood's outputs only pays for those
    /// (docs/scale.md). An index past the outputs is left out.
    pub fn with_outputs(&self, outputs: &[usize]) -> Inference {
        let mut layers = self.layers.clone();
        if let Some(last) = layers.last_mut() {
            let kept: Vec<usize> = outputs.iter().copied().filter(|&j| j < last.n_out).collect();
            let (p_in, p_old, p_new) = (padded(last.n_in), padded(last.n_out), padded(kept.len()));
            let (old_forward, old_backward) = (last.forward.as_slice(), last.backward.as_slice());
            let mut forward = vec![0.0; last.n_in * p_new];
            let mut backward = vec![0.0; kept.len() * p_in];
            let mut bias = vec![0.0; p_new];
            for (k, &j) in kept.iter().enumerate() {
                for i in 0..last.n_in {
                    forward[i * p_new + k] = old_forward[i * p_old + j];
                }
                backward[k * p_in..k * p_in + last.n_in].copy_from_slice(&old_backward[j * p_in..j * p_in + last.n_in]);
                bias[k] = last.bias[j];
            }
            *last = Layer {
                n_in: last.n_in,
                n_out: kept.len(),
                forward: Aligned::new(&forward),
                backward: Aligned::new(&backward),
                bias,
            };
        }
        Inference { layers }
    }

    pub fn workspace(&self) -> InferenceWorkspace {
        let widths = || self.layers.iter().map(|l| vec![0.0; padded(l.n_out)]);
        let p_in = padded(self.layers.first().map_or(0, |l| l.n_in));
        InferenceWorkspace {
            a: std::iter::once(vec![0.0; p_in]).chain(widths()).collect(),
            delta: widths().collect(),
            dx: vec![0.0; p_in],
            held: self.layers.first().map_or_else(Vec::new, |l| vec![0.0; padded(l.n_out)]),
            later: Vec::new(),
        }
    }

    /// y = f(x); the activations stay in `ws` for [`Inference::input_gradient`].
    pub fn forward<'w>(&self, x: &[f64], ws: &'w mut InferenceWorkspace) -> &'w [f64] {
        ws.a[0][..x.len()].copy_from_slice(x);
        let first = &self.layers[0];
        let z = &mut ws.a[1];
        z.copy_from_slice(&first.bias);
        accumulate_rows(first.forward.as_slice(), z.len(), &x[..first.n_in], z);
        self.forward_from_first(ws)
    }

    /// Hold every input at `x` but input i, for [`Inference::forward_along`]. [`accumulate_rows`]
    /// sums the first layer's rows four at a time, block after block, then the rows past the
    /// last block: what comes before input i's block (from b₁) and the sums of the blocks after
    /// it do not depend on x_i, and are kept in `ws` (one product of the first layer).
    pub fn hold(&self, x: &[f64], i: usize, ws: &mut InferenceWorkspace) {
        let first = &self.layers[0];
        let (stride, blocks_end) = (padded(first.n_out), first.n_in - first.n_in % 4);
        ws.a[0][..first.n_in].copy_from_slice(&x[..first.n_in]);
        let m = first.forward.as_slice();
        let start = i - i % 4;
        ws.held.copy_from_slice(&first.bias);
        accumulate_rows(m, stride, &x[..start], &mut ws.held);
        // −0 + s = s for every s, so each kept sum is the block's sum to the bit.
        let later = ((start + 4)..blocks_end).step_by(4);
        ws.later.resize(later.len() * stride, 0.0);
        for (sum, row) in ws.later.chunks_exact_mut(stride).zip(later) {
            sum.fill(-0.0);
            accumulate_rows(&m[row * stride..], stride, &x[row..row + 4], sum);
        }
    }

    /// y = f(x⁰ + (t − x⁰_i) e_i) for the inputs x⁰ held by [`Inference::hold`] with input i:
    /// the first layer's pre-activation from what `hold` kept, input i's block (4 rows) and the
    /// kept sums of the blocks after it (one addition per block and unit) — the same operations
    /// in the same order as [`Inference::forward`], so the same result to the bit, at most
    /// n_in / 4 + 7 operations per unit instead of n_in. The other layers as in `forward`; the
    /// activations stay in `ws` for [`Inference::input_gradient_along`].
    pub fn forward_along<'w>(&self, i: usize, t: f64, ws: &'w mut InferenceWorkspace) -> &'w [f64] {
        let first = &self.layers[0];
        let (stride, blocks_end) = (padded(first.n_out), first.n_in - first.n_in % 4);
        let m = first.forward.as_slice();
        let start = i - i % 4;
        let end = (start + 4).min(first.n_in);
        let (x, after) = ws.a.split_at_mut(1);
        let (x, z) = (&mut x[0], &mut after[0]);
        x[i] = t;
        z.copy_from_slice(&ws.held);
        accumulate_rows(&m[start * stride..], stride, &x[start..end], z);
        for sum in ws.later.chunks_exact(stride) {
            for (z, s) in z.iter_mut().zip(sum) {
                *z += s;
            }
        }
        if end <= blocks_end {
            accumulate_rows(&m[blocks_end * stride..], stride, &x[blocks_end..first.n_in], z);
        }
        self.forward_from_first(ws)
    }

    /// The layers after the first, from its pre-activation in `ws.a[1]`.
    fn forward_from_first<'w>(&self, ws: &'w mut InferenceWorkspace) -> &'w [f64] {
        let count = self.layers.len();
        for (l, layer) in self.layers.iter().enumerate() {
            if l > 0 {
                let (before, after) = ws.a.split_at_mut(l + 1);
                let z = &mut after[0];
                z.copy_from_slice(&layer.bias);
                accumulate_rows(layer.forward.as_slice(), z.len(), &before[l][..layer.n_in], z);
            }
            if l + 1 < count {
                sigmoid_in_place(&mut ws.a[l + 1]);
            }
        }
        &ws.a[count][..self.layers[count - 1].n_out]
    }

    /// dx = (∂y/∂x)ᵀ dy at the point of the last [`Inference::forward`]: the gradient w.r.t. the
    /// input of any scalar L(y) whose ∂L/∂y is `dy`.
    pub fn input_gradient(&self, ws: &mut InferenceWorkspace, dy: &[f64], dx: &mut [f64]) {
        self.backward_to_first(ws, dy);
        let first = &self.layers[0];
        ws.dx.fill(0.0);
        accumulate_rows(first.backward.as_slice(), ws.dx.len(), &ws.delta[0][..first.n_out], &mut ws.dx);
        dx.copy_from_slice(&ws.dx[..first.n_in]);
    }

    /// ∂L/∂x_i = W₁[:, i] · δ₁ at the point of the last [`Inference::forward_along`] (or
    /// [`Inference::forward`]) for ∂L/∂y = `dy`: entry i of [`Inference::input_gradient`]'s dx
    /// (to the bit), without the product of the whole first layer.
    pub fn input_gradient_along(&self, ws: &mut InferenceWorkspace, dy: &[f64], i: usize) -> f64 {
        self.backward_to_first(ws, dy);
        let first = &self.layers[0];
        // Column i of [`Inference::input_gradient`]'s product alone: the same sum to the bit.
        let mut dx = [0.0];
        accumulate_rows(&first.backward.as_slice()[i..], padded(first.n_in), &ws.delta[0][..first.n_out], &mut dx);
        dx[0]
    }

    /// δ of every layer for ∂L/∂y = `dy`, back to the first layer's δ₁ = ∂L/∂z₁.
    fn backward_to_first(&self, ws: &mut InferenceWorkspace, dy: &[f64]) {
        let count = self.layers.len();
        let last = &mut ws.delta[count - 1];
        last.fill(0.0);
        last[..dy.len()].copy_from_slice(dy);
        for l in (1..count).rev() {
            // δ_{l−1} = (W_lᵀ δ_l) ⊙ a_l (1 − a_l), σ' = σ (1 − σ)
            let layer = &self.layers[l];
            let (lower, upper) = ws.delta.split_at_mut(l);
            let below = &mut lower[l - 1];
            below.fill(0.0);
            accumulate_rows(layer.backward.as_slice(), below.len(), &upper[0][..layer.n_out], below);
            for (d, &a) in below.iter_mut().zip(&ws.a[l]) {
                *d *= a * (1.0 - a);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INPUT: ([f64; 3], [f64; 3]) = ([0.2, -1.0, 3.0], [0.5, 2.0, 1.5]);
    const OUTPUT: ([f64; 2], [f64; 2]) = ([10.0, -4.0], [3.0, 0.25]);

    fn network() -> (Mlp, Inference) {
        let mlp = Mlp::new(&[3, 5, 6, 2], 3);
        let fast = Inference::new(&mlp, (&INPUT.0, &INPUT.1), (&OUTPUT.0, &OUTPUT.1));
        (mlp, fast)
    }

    #[test]
    fn matrices_start_on_a_cache_line_and_keep_their_numbers_when_cloned() {
        let data: Vec<f64> = (0..100).map(|k| k as f64 * 0.5).collect();
        let a = Aligned::new(&data);
        let b = a.clone();
        for x in [&a, &b] {
            assert_eq!(x.as_slice(), &data[..]);
            assert_eq!(x.as_slice().as_ptr() as usize % 64, 0);
        }
        assert_eq!(a, b);
    }

    #[test]
    fn forward_equals_the_scaled_training_network() {
        let (mlp, fast) = network();
        let (mut ws, mut fast_ws) = (mlp.workspace(), fast.workspace());
        for x in [[0.3, -0.7, 1.1], [2.0, 0.0, -3.0], [-0.2, 5.0, 0.4]] {
            let scaled: Vec<f64> = (0..3).map(|i| (x[i] - INPUT.0[i]) / INPUT.1[i]).collect();
            let y = mlp.forward(&scaled, &mut ws).to_vec();
            let fast_y = fast.forward(&x, &mut fast_ws);
            for j in 0..2 {
                let expected = OUTPUT.0[j] + OUTPUT.1[j] * y[j];
                assert!((fast_y[j] - expected).abs() < 1e-12 * (1.0 + expected.abs()), "{j}: {}", fast_y[j]);
            }
        }
    }

    #[test]
    fn forward_along_one_input_equals_the_full_forward_pass_to_the_bit() {
        // 11 inputs: two blocks of four rows in the first layer's sums, then three rows.
        let n = 11;
        let mlp = Mlp::new(&[n, 13, 9, 5], 7);
        let mean: Vec<f64> = (0..n).map(|k| 0.1 * k as f64).collect();
        let std: Vec<f64> = (0..n).map(|k| 0.5 + 0.1 * k as f64).collect();
        let fast = Inference::new(&mlp, (&mean, &std), (&[1.0, -2.0, 0.5, 3.0, 0.0], &[2.0, 0.5, 1.0, 4.0, 1.5]));
        let (mut ws, mut held) = (fast.workspace(), fast.workspace());
        let x: Vec<f64> = (0..n).map(|k| (k as f64 * 0.9).sin()).collect();
        let dy = [0.6, -1.3, 0.2, 1.1, -0.4];
        for i in 0..n {
            fast.hold(&x, i, &mut held);
            for t in [-0.4, 0.0, 2.5] {
                let mut moved = x.clone();
                moved[i] = t;
                let y = fast.forward(&moved, &mut ws).to_vec();
                let along = fast.forward_along(i, t, &mut held);
                assert_eq!(along, &y[..], "input {i} at {t}");
                let mut dx = vec![0.0; n];
                fast.input_gradient(&mut ws, &dy, &mut dx);
                assert_eq!(fast.input_gradient_along(&mut held, &dy, i), dx[i], "input {i} at {t}");
            }
        }
    }

    #[test]
    fn a_network_with_some_outputs_gives_those_outputs_and_their_gradient_to_the_bit() {
        let (_, full) = network();
        let some = full.with_outputs(&[1, 5]);
        let (mut ws, mut ws_some) = (full.workspace(), some.workspace());
        let x = [0.3, -0.7, 2.1];
        let y = full.forward(&x, &mut ws).to_vec();
        let y_some = some.forward(&x, &mut ws_some).to_vec();
        // Index 5 is past the two outputs: left out.
        assert_eq!(y_some, vec![y[1]]);
        let (mut dx, mut dx_some) = ([0.0; 3], [0.0; 3]);
        full.input_gradient(&mut ws, &[0.0, 1.5], &mut dx);
        some.input_gradient(&mut ws_some, &[1.5], &mut dx_some);
        assert_eq!(dx, dx_some);
    }

    #[test]
    fn input_gradient_matches_finite_differences() {
        let (_, fast) = network();
        let mut ws = fast.workspace();
        let x = [0.3, -0.7, 1.1];
        let dy = [0.6, -1.3];
        let mut loss = |x: &[f64]| -> f64 {
            let y = fast.forward(x, &mut ws);
            dy[0] * y[0] + dy[1] * y[1]
        };
        let mut fd = [0.0; 3];
        for (i, g) in fd.iter_mut().enumerate() {
            let h = 1e-6;
            let (mut up, mut down) = (x, x);
            up[i] += h;
            down[i] -= h;
            *g = (loss(&up) - loss(&down)) / (2.0 * h);
        }
        let mut ws = fast.workspace();
        fast.forward(&x, &mut ws);
        let mut dx = [0.0; 3];
        fast.input_gradient(&mut ws, &dy, &mut dx);
        for i in 0..3 {
            assert!((fd[i] - dx[i]).abs() < 1e-7 * (1.0 + fd[i].abs()), "input {i}: {} vs {}", fd[i], dx[i]);
        }
    }
}
