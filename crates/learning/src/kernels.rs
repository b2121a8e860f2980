//! The numerical kernels of the networks: a vectorisable e^x and sigmoid, and the two
//! matrix–vector products (row by row, W x; and column by column, Wᵀ v) that training and the
//! fast inference path share.

use multiversion::multiversion;
use multiversion::target::target_cfg_f;

// The kernels are compiled for AVX-512 and AVX2 (with and without FMA) too and chosen at run
// time (`multiversion`): eight or four lanes instead of SSE2's two, and one fused multiply-add
// instead of two instructions. The order of every sum is fixed by the code, so machines with
// the same instruction set give the same bits (FMA rounds once where a·b + c rounds twice).

/// [`exp_with`] without FMA.
#[cfg(test)]
fn exp(x: f64) -> f64 {
    exp_with::<false>(x)
}

/// e^x for |x| ≤ 700, to within a few ulp: x = n ln 2 + r with |r| ≤ ln 2 / 2, e^r by its
/// Taylor polynomial of degree 13 (remainder < 10⁻¹⁷), 2ⁿ put into the exponent bits.
///
/// Written by hand because `f64::exp` is a libm call that stops the compiler from vectorising
/// the sigmoid layer: this function is plain arithmetic and bit operations, so a loop over it
/// runs two to eight lanes at a time (perf, on the surrogate bench: the sigmoids are 13 % of a
/// forward pass with gradient).
#[inline(always)]
fn exp_with<const FUSED: bool>(x: f64) -> f64 {
    // 1.5 · 2⁵²: adding it rounds to an integer, which then sits in the low mantissa bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    const LN2_HI: f64 = 0.693_147_180_369_123_8;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    let x = x.clamp(-700.0, 700.0);
    let shifted = x * std::f64::consts::LOG2_E + ROUND;
    let n = shifted - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0;
    for k in (1..13).rev() {
        p = mul_add::<FUSED>(p, r, INVERSE_FACTORIAL[k]);
    }
    let p = mul_add::<FUSED>(p, r, 1.0);
    let exponent = (shifted.to_bits() as i64 - ROUND.to_bits() as i64 + 1023) << 52;
    p * f64::from_bits(exponent as u64)
}

/// 1/k! for k = 0 … 12.
const INVERSE_FACTORIAL: [f64; 13] = {
    let mut f = [1.0; 13];
    let mut k = 1;
    while k < 13 {
        f[k] = f[k - 1] / k as f64;
        k += 1;
    }
    f
};

/// z ← σ(z) = 1 / (1 + e^−z), element-wise.
#[multiversion(targets("x86_64+avx512f+fma", "x86_64+avx2+fma", "x86_64+avx2"))]
pub fn sigmoid_in_place(z: &mut [f64]) {
    if target_cfg_f!(target_feature = "fma") {
        for z in z {
            *z = 1.0 / (1.0 + exp_with::<true>(-*z));
        }
    } else {
        for z in z {
            *z = 1.0 / (1.0 + exp_with::<false>(-*z));
        }
    }
}

/// out = W x + b for W with out.len() rows of x.len() entries (row-major).
#[multiversion(targets("x86_64+avx2"))]
pub fn affine(w: &[f64], b: &[f64], x: &[f64], out: &mut [f64]) {
    let n = x.len();
    for ((o, &b), row) in out.iter_mut().zip(b).zip(w.chunks_exact(n)) {
        *o = b + dot(row, x);
    }
}

/// Σ a_k b_k with eight independent partial sums: a single running sum is a chain of dependent
/// additions that the compiler may not reorder, and is 4× slower (the surrogate bench).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// out += Σ_r v_r M_r, with M_r = m[r·stride .. r·stride + out.len()] the rows of a row-major
/// matrix (v.len() rows, `stride` ≥ out.len() apart): out += Mᵀ v.
///
/// Four rows at a time: out_k += (v₀ M₀ₖ + v₁ M₁ₖ) + (v₂ M₂ₖ + v₃ M₃ₖ), a short chain per row
/// block, then the rows past the last block one by one. Register-blocked: a strip of 32 (then
/// 8, then 1) entries of `out` stays in registers while every row passes over it, so that `out`
/// is loaded and stored once per call; the same loop updating `out` in memory once per block
/// waits on those stores (with the aligned weights of [`crate::inference`] this blocking makes
/// the surrogate's forward pass with gradient about 1.6 times faster, docs/mpc.md). The order of
/// the operations on each entry is the same either way, so the results are the same to the bit.
#[multiversion(targets("x86_64+avx512f+fma", "x86_64+avx2+fma", "x86_64+avx2"))]
pub fn accumulate_rows(m: &[f64], stride: usize, v: &[f64], out: &mut [f64]) {
    if target_cfg_f!(target_feature = "fma") {
        accumulate_rows_with::<true>(m, stride, v, out)
    } else {
        accumulate_rows_with::<false>(m, stride, v, out)
    }
}

#[inline(always)]
fn accumulate_rows_with<const FUSED: bool>(m: &[f64], stride: usize, v: &[f64], out: &mut [f64]) {
    let mut column = 0;
    let mut strips = out.chunks_exact_mut(32);
    for strip in &mut strips {
        accumulate_strip::<FUSED, 32>(m, stride, column, v, strip);
        column += 32;
    }
    let mut strips = strips.into_remainder().chunks_exact_mut(8);
    for strip in &mut strips {
        accumulate_strip::<FUSED, 8>(m, stride, column, v, strip);
        column += 8;
    }
    for strip in strips.into_remainder().chunks_exact_mut(1) {
        accumulate_strip::<FUSED, 1>(m, stride, column, v, strip);
        column += 1;
    }
}

/// out[k] += Σ_r v_r m[r·stride + column + k] for the W entries k of the strip `out`, in the
/// order of [`accumulate_rows`]. Every index into `acc` is a constant, so that it lives in
/// registers.
#[inline(always)]
fn accumulate_strip<const FUSED: bool, const W: usize>(
    m: &[f64],
    stride: usize,
    column: usize,
    v: &[f64],
    out: &mut [f64],
) {
    let mut acc = [0.0; W];
    acc.copy_from_slice(&out[..W]);
    let (blocks, rest) = v.as_chunks::<4>();
    let mut base = column;
    for v in blocks {
        let (r0, r1) = (&m[base..][..W], &m[base + stride..][..W]);
        let (r2, r3) = (&m[base + 2 * stride..][..W], &m[base + 3 * stride..][..W]);
        for k in 0..W {
            let sum = mul_add::<FUSED>(v[0], r0[k], v[1] * r1[k]);
            let sum = mul_add::<FUSED>(v[2], r2[k], mul_add::<FUSED>(v[3], r3[k], sum));
            acc[k] += sum;
        }
        base += 4 * stride;
    }
    for &v in rest {
        let row = &m[base..][..W];
        for k in 0..W {
            acc[k] = mul_add::<FUSED>(v, row[k], acc[k]);
        }
        base += stride;
    }
    out[..W].copy_from_slice(&acc);
}

/// a·b + c: one fused instruction (one rounding) where the CPU has FMA — `f64::mul_add` without
/// it would be a slow library call.
#[inline(always)]
fn mul_add<const FUSED: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FUSED { a.mul_add(b, c) } else { a * b + c }
}

/// y += α x
#[inline(always)]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_within_a_few_ulp_of_libm() {
        let mut worst = 0.0f64;
        for k in -138_000..=138_000 {
            let x = k as f64 * 0.005 + 0.000_123;
            worst = worst.max((exp(x) / x.exp() - 1.0).abs());
        }
        assert!(worst < 1e-15, "relative error {worst}");
        assert_eq!(exp(0.0), 1.0);
        // Saturates instead of overflowing; σ stays in [0, 1].
        assert!(exp(1e6).is_finite() && exp(-1e6) > 0.0);
        let mut z = [-1e6, -3.0, 0.0, 3.0, 1e6];
        sigmoid_in_place(&mut z);
        assert!(z.iter().all(|s| (0.0..=1.0).contains(s)) && z[2] == 0.5);
    }

    #[test]
    fn products_match_their_definitions() {
        // M: 5 rows of 3 entries, 4 apart (the fourth column is padding and must be ignored).
        let m: Vec<f64> = (0..20).map(|k| if k % 4 == 3 { 99.0 } else { 0.5 * k as f64 - 3.0 }).collect();
        let v = [1.0, -2.0, 0.5, 3.0, -1.5];
        let mut out = [1.0, 2.0, 3.0];
        accumulate_rows(&m, 4, &v, &mut out);
        for (k, o) in out.iter().enumerate() {
            let expected = (k + 1) as f64 + (0..5).map(|r| v[r] * m[r * 4 + k]).sum::<f64>();
            assert!((o - expected).abs() < 1e-12, "{k}: {o} vs {expected}");
        }
        // Every strip width (32, 8, 1) and rows past the last full group of partial sums: 43
        // entries, 13 rows, 48 apart.
        let (rows, n, stride) = (13, 43, 48);
        let m: Vec<f64> = (0..rows * stride).map(|k| ((k * 37) % 101) as f64 / 50.0 - 1.0).collect();
        let v: Vec<f64> = (0..rows).map(|r| 0.3 * r as f64 - 1.7).collect();
        let mut out: Vec<f64> = (0..n).map(|k| k as f64).collect();
        accumulate_rows(&m, stride, &v, &mut out);
        for (k, o) in out.iter().enumerate() {
            let expected = k as f64 + (0..rows).map(|r| v[r] * m[r * stride + k]).sum::<f64>();
            assert!((o - expected).abs() < 1e-12, "{k}: {o} vs {expected}");
        }
        let w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut z = [0.0; 2];
        affine(&w, &[0.5, -0.5], &[1.0, 0.0, -1.0], &mut z);
        assert_eq!(z, [-1.5, -2.5]);
    }
}
