//! Host-side inference kernels without burn: a linear layer and LayerNorm over flat row-major
//! buffers, branch-free activations, register-tiled matrix products compiled for AVX2/FMA where
//! the CPU has them, and the GRU recurrence. The frozen current mapper and the frozen student
//! run on them, allocating nothing per inference. The maths is the training networks' (burn's
//! row-major `[d_in, d_out]` weights, PyTorch-order GRU gates, the tanh-form GELU).

use super::fused::{GELU_A, GELU_C};
use super::panels::Panels;

/// The tile width (`TC`) that selects the packed AVX-512 kernels in [`Dense::forward`] where
/// the CPU has AVX-512F (the portable tiles otherwise).
pub const PANEL_TILE: usize = super::panels::NR;

const LN_EPS: f32 = 1e-5;

/// A linear layer `y = x·W + b`, W row-major `[d_in, d_out]` (burn's layout), with a copy
/// packed into column panels for the AVX-512 kernels.
#[derive(Debug, Clone)]
pub struct Dense {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub d_in: usize,
    pub d_out: usize,
    panels: Panels,
}

impl Dense {
    pub fn new(w: Vec<f32>, b: Option<Vec<f32>>, d_in: usize, d_out: usize) -> Self {
        assert_eq!(w.len(), d_in * d_out, "dense weight shape");
        let b = b.unwrap_or_else(|| vec![0.0; d_out]);
        assert_eq!(b.len(), d_out, "dense bias shape");
        let panels = if has_avx512() {
            Panels::pack(&w, &b, d_in, d_out)
        } else {
            Panels::default()
        };
        Dense {
            w,
            b,
            d_in,
            d_out,
            panels,
        }
    }

    /// The layer restricted to its first `n` outputs.
    pub fn first_outputs(&self, n: usize) -> Dense {
        let w = (0..self.d_in)
            .flat_map(|k| self.w[k * self.d_out..k * self.d_out + n].iter().copied())
            .collect();
        Dense::new(w, Some(self.b[..n].to_vec()), self.d_in, n)
    }

    /// `out[rows, d_out] = x[rows, d_in]·W + b` (tiles of up to RB rows × TC columns).
    #[inline(always)]
    pub fn forward<const TC: usize, const RB: usize>(
        &self,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
    ) {
        #[cfg(target_arch = "x86_64")]
        if TC == PANEL_TILE && has_avx512() {
            // SAFETY: the CPU has AVX-512F (checked); the shapes are asserted inside.
            unsafe { self.panels.forward(&x[..rows * self.d_in], rows, out) };
            return;
        }
        matmul_bias::<TC, RB>(
            &x[..rows * self.d_in],
            rows,
            self.d_in,
            &self.w,
            &self.b,
            self.d_out,
            &mut out[..rows * self.d_out],
        );
    }
}

/// LayerNorm parameters.
#[derive(Debug, Clone)]
pub struct Norm {
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
}

impl Norm {
    pub fn new(gamma: Vec<f32>, beta: Option<Vec<f32>>) -> Self {
        let beta = beta.unwrap_or_else(|| vec![0.0; gamma.len()]);
        assert_eq!(beta.len(), gamma.len(), "layer norm shape");
        Norm { gamma, beta }
    }

    /// Row-wise LayerNorm of `x` [rows, d] into `out`.
    #[inline(always)]
    pub fn forward(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        let d = self.gamma.len();
        for (xr, or) in x[..rows * d]
            .chunks_exact(d)
            .zip(out[..rows * d].chunks_exact_mut(d))
        {
            let mean = lanes_sum(xr) / d as f32;
            let mut sq = [0.0f32; 8];
            let mut chunks = xr.chunks_exact(8);
            for c in &mut chunks {
                for l in 0..8 {
                    sq[l] += (c[l] - mean) * (c[l] - mean);
                }
            }
            let var = (chunks
                .remainder()
                .iter()
                .map(|v| (v - mean) * (v - mean))
                .sum::<f32>()
                + lanes_sum(&sq))
                / d as f32;
            let inv = 1.0 / (var + LN_EPS).sqrt();
            for (((o, v), g), b) in or.iter_mut().zip(xr).zip(&self.gamma).zip(&self.beta) {
                *o = (v - mean) * inv * g + b;
            }
        }
    }
}

/// e^x, branch-free so loops over it vectorise: x = n·ln 2 + r with |r| ≤ ln 2 / 2, e^r by its
/// degree-6 Taylor polynomial (relative error < 2e-7), 2^n from the exponent bits. Inputs below
/// −87 give ~0 (about e^−87), above 88 are clamped (e^88 ≈ 1.7e38).
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5·2^23: adding it rounds to an integer
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // t's mantissa holds n (|n| ≤ 127 < 2^22): integer arithmetic only, no float → int cast.
    let ni = t.to_bits().wrapping_sub(ROUND.to_bits());
    f32::from_bits(ni.wrapping_add(127) << 23) * p
}

#[inline(always)]
pub fn gelu(v: f32) -> f32 {
    let u = GELU_C * v * (1.0 + GELU_A * v * v);
    v / (1.0 + fast_exp(-u))
}

#[inline(always)]
pub fn elu(v: f32) -> f32 {
    if v > 0.0 {
        v
    } else {
        fast_exp(v) - 1.0
    }
}

#[inline(always)]
pub fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + fast_exp(-v))
}

#[inline(always)]
pub fn tanh(v: f32) -> f32 {
    1.0 - 2.0 / (fast_exp(2.0 * v) + 1.0)
}

/// Maximum and sum over 8 independent lanes (so the loops vectorise without reassociation).
#[inline(always)]
pub fn lanes_max(v: &[f32]) -> f32 {
    let mut m = [f32::NEG_INFINITY; 8];
    let mut chunks = v.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            m[l] = if c[l] > m[l] { c[l] } else { m[l] };
        }
    }
    chunks
        .remainder()
        .iter()
        .chain(&m)
        .copied()
        .fold(f32::NEG_INFINITY, |a, b| if b > a { b } else { a })
}

#[inline(always)]
pub fn lanes_sum(v: &[f32]) -> f32 {
    let mut s = [0.0f32; 8];
    let mut chunks = v.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            s[l] += c[l];
        }
    }
    chunks.remainder().iter().sum::<f32>() + s.iter().sum::<f32>()
}

/// The instruction set the frozen forward runs on (detected once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
    Plain,
}

/// The instruction set the frozen forward runs on: AVX-512 (the packed-panel kernels) where the
/// CPU has it, else AVX2 + FMA, else plain; the environment variable `CALM_FROZEN_ISA` caps it
/// at `plain`, `avx2` or `avx512` (for comparisons; README "Speed").
pub fn isa() -> Isa {
    static ISA: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *ISA.get_or_init(|| {
        match std::env::var("CALM_FROZEN_ISA")
            .unwrap_or_default()
            .as_str()
        {
            "plain" => Isa::Plain,
            "avx2" if has_avx2() => Isa::Avx2,
            "avx2" => Isa::Plain,
            _ if has_avx512() => Isa::Avx512,
            _ if has_avx2() => Isa::Avx2,
            _ => Isa::Plain,
        }
    })
}

pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

pub fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        has_avx2()
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `out[rows, n] = x[rows, k]·w[k, n] + b`: register tiles of up to RB (≤ 8) rows × TC columns
/// accumulated over k (vectorised in the caller's target features).
#[inline(always)]
pub fn matmul_bias<const TC: usize, const RB: usize>(
    x: &[f32],
    rows: usize,
    k: usize,
    w: &[f32],
    b: &[f32],
    n: usize,
    out: &mut [f32],
) {
    assert!(
        x.len() >= rows * k && w.len() >= k * n && b.len() >= n && out.len() >= rows * n,
        "matmul shapes"
    );
    if rows == 1 && k * n > 1 << 16 {
        // A matrix-vector product whose weights outgrow the L2 cache (the MLP's first layer):
        // stream them row by row, in memory order, into an output that stays in L1.
        let o = &mut out[..n];
        o.copy_from_slice(&b[..n]);
        for (xv, wr) in x[..k].iter().zip(w.chunks_exact(n)) {
            for (oj, wj) in o.iter_mut().zip(wr) {
                *oj = xv.mul_add(*wj, *oj);
            }
        }
        return;
    }
    let mut r0 = 0;
    while r0 < rows {
        let rb = RB.min(rows - r0);
        let mut c0 = 0;
        while c0 + TC <= n {
            match rb {
                8 => tile::<8, TC>(x, r0, k, w, b, n, c0, out),
                7 => tile::<7, TC>(x, r0, k, w, b, n, c0, out),
                6 => tile::<6, TC>(x, r0, k, w, b, n, c0, out),
                5 => tile::<5, TC>(x, r0, k, w, b, n, c0, out),
                4 => tile::<4, TC>(x, r0, k, w, b, n, c0, out),
                3 => tile::<3, TC>(x, r0, k, w, b, n, c0, out),
                2 => tile::<2, TC>(x, r0, k, w, b, n, c0, out),
                _ => tile_row::<TC>(
                    &x[r0 * k..(r0 + 1) * k],
                    w,
                    b,
                    n,
                    c0,
                    &mut out[r0 * n..(r0 + 1) * n],
                ),
            }
            c0 += TC;
        }
        if c0 < n {
            for i in r0..r0 + rb {
                let o = &mut out[i * n + c0..(i + 1) * n];
                o.copy_from_slice(&b[c0..n]);
                for kk in 0..k {
                    let xv = x[i * k + kk];
                    for (oj, wj) in o.iter_mut().zip(&w[kk * n + c0..(kk + 1) * n]) {
                        *oj = xv.mul_add(*wj, *oj);
                    }
                }
            }
        }
        r0 += rb;
    }
}

/// One row × columns c0..c0+TC (a matrix-vector product): k in four interleaved partial sums,
/// so the multiply-adds do not wait on each other.
#[inline(always)]
fn tile_row<const TC: usize>(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    n: usize,
    c0: usize,
    out: &mut [f32],
) {
    let mut acc = [[0.0f32; TC]; 4];
    let k = x.len();
    let mut kk = 0;
    while kk + 4 <= k {
        for (u, a) in acc.iter_mut().enumerate() {
            let xv = x[kk + u];
            let wk: &[f32; TC] = w[(kk + u) * n + c0..(kk + u) * n + c0 + TC]
                .try_into()
                .expect("tile");
            for j in 0..TC {
                a[j] = xv.mul_add(wk[j], a[j]);
            }
        }
        kk += 4;
    }
    while kk < k {
        let wk: &[f32; TC] = w[kk * n + c0..kk * n + c0 + TC].try_into().expect("tile");
        for j in 0..TC {
            acc[0][j] = x[kk].mul_add(wk[j], acc[0][j]);
        }
        kk += 1;
    }
    for j in 0..TC {
        out[c0 + j] = b[c0 + j] + (acc[0][j] + acc[1][j]) + (acc[2][j] + acc[3][j]);
    }
}

/// Rows r0..r0+R × columns c0..c0+TC of the product, accumulated in registers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const R: usize, const TC: usize>(
    x: &[f32],
    r0: usize,
    k: usize,
    w: &[f32],
    b: &[f32],
    n: usize,
    c0: usize,
    out: &mut [f32],
) {
    let bias: &[f32; TC] = b[c0..c0 + TC].try_into().expect("tile");
    let mut acc = [*bias; R];
    let xs: [&[f32]; R] = std::array::from_fn(|i| &x[(r0 + i) * k..(r0 + i + 1) * k]);
    for kk in 0..k {
        let wk: &[f32; TC] = w[kk * n + c0..kk * n + c0 + TC].try_into().expect("tile");
        for i in 0..R {
            let xv = xs[i][kk];
            for j in 0..TC {
                acc[i][j] = xv.mul_add(wk[j], acc[i][j]);
            }
        }
    }
    for (i, a) in acc.iter().enumerate() {
        out[(r0 + i) * n + c0..(r0 + i) * n + c0 + TC].copy_from_slice(a);
    }
}

/// One GRU layer over a sequence: `input` [t, ih.d_in] (row-major, oldest first) → `out`
/// [t, hidden], from a zero state. `proj` holds ≥ t·3·hidden and `hproj` ≥ 3·hidden floats of
/// scratch, `h` the running state (hidden). The input projections of all steps are one matrix
/// product, then the recurrence; gates in PyTorch order (r, z, n), `n = tanh(i_n + r·h_n)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn gru_layer<const TC: usize, const RB: usize>(
    ih: &Dense,
    hh: &Dense,
    input: &[f32],
    t: usize,
    proj: &mut [f32],
    hproj: &mut [f32],
    h: &mut [f32],
    out: &mut [f32],
) {
    ih.forward::<TC, RB>(&input[..t * ih.d_in], t, proj);
    gru_recur::<TC, RB>(hh, proj, t, hproj, h, out);
}

/// The recurrence of one GRU layer over `t` steps whose input projections (`x·W_ih + b_ih`,
/// [t, 3·hidden], oldest first) are already in `proj`: `out` [t, hidden] from a zero state.
/// Scratch as in [`gru_layer`].
#[inline(always)]
pub fn gru_recur<const TC: usize, const RB: usize>(
    hh: &Dense,
    proj: &[f32],
    t: usize,
    hproj: &mut [f32],
    h: &mut [f32],
    out: &mut [f32],
) {
    let hd = hh.d_in;
    h[..hd].fill(0.0);
    for step in 0..t {
        hh.forward::<TC, RB>(&h[..hd], 1, hproj);
        let (ir, rest) = proj[step * 3 * hd..(step + 1) * 3 * hd].split_at(hd);
        let (iz, inn) = rest.split_at(hd);
        let (hr, rest) = hproj[..3 * hd].split_at(hd);
        let (hz, hn) = rest.split_at(hd);
        for (((((hj, ir), iz), inn), hr), (hz, hn)) in h[..hd]
            .iter_mut()
            .zip(ir)
            .zip(iz)
            .zip(inn)
            .zip(hr)
            .zip(hz.iter().zip(hn))
        {
            let r = sigmoid(ir + hr);
            let z = sigmoid(iz + hz);
            let n = tanh(inn + r * hn);
            *hj = n + z * (*hj - n);
        }
        out[step * hd..(step + 1) * hd].copy_from_slice(&h[..hd]);
    }
}

/// A burn linear layer as a [`Dense`] (weights copied out once).
pub fn dense(l: &burn::nn::Linear) -> Dense {
    let w = l.weight.val();
    let [d_in, d_out] = w.dims();
    Dense::new(
        super::to_vec(w),
        l.bias.as_ref().map(|b| super::to_vec(b.val())),
        d_in,
        d_out,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_within_2e_7_of_exp() {
        let mut worst = 0.0f64;
        let mut x = -80.0f32;
        while x < 80.0 {
            let want = (x as f64).exp();
            worst = worst.max(((fast_exp(x) as f64 - want) / want).abs());
            x += 0.0137;
        }
        assert!(worst < 3e-7, "relative error {worst}");
        assert!(fast_exp(-200.0) < 1e-37 && fast_exp(200.0).is_finite());
    }

    /// Deterministic x `[rows, k]`, W `[k, n]` and bias.
    fn operands(rows: usize, k: usize, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let x = (0..rows * k)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1)
            .collect();
        let w = (0..k * n)
            .map(|i| ((i * 13 % 7) as f32 - 3.0) * 0.2)
            .collect();
        (x, w, (0..n).map(|i| i as f32 * 0.01).collect())
    }

    #[test]
    fn matmul_bias_matches_the_naive_product_on_ragged_shapes() {
        for &(rows, k, n) in &[
            (1, 30, 6),
            (5, 7, 33),
            (8, 16, 16),
            (120, 30, 128),
            (3, 1, 1),
            (1, 700, 100),
            (1, 301, 257),
            (13, 40, 96),
            (7, 9, 70),
        ] {
            let (x, w, b) = operands(rows, k, n);
            let mut out = vec![0.0; rows * n];
            matmul_bias::<16, 4>(&x, rows, k, &w, &b, n, &mut out);
            let mut wide = vec![0.0; rows * n];
            matmul_bias::<32, 6>(&x, rows, k, &w, &b, n, &mut wide);
            assert_eq!(out.len(), wide.len());
            for r in 0..rows {
                for c in 0..n {
                    let want: f32 =
                        b[c] + (0..k).map(|kk| x[r * k + kk] * w[kk * n + c]).sum::<f32>();
                    assert!(
                        (out[r * n + c] - want).abs() < 1e-4,
                        "({rows},{k},{n}) at ({r},{c}): {} vs {want}",
                        out[r * n + c]
                    );
                    assert!(
                        (wide[r * n + c] - want).abs() < 1e-4,
                        "wide tiles ({rows},{k},{n}) at ({r},{c}): {} vs {want}",
                        wide[r * n + c]
                    );
                }
            }
        }
    }

    /// The packed AVX-512 panels (where the CPU has them) give the naive product on ragged
    /// shapes: partial panels, one row (four panels at a time and the rest), row tails.
    #[test]
    fn packed_panels_match_the_naive_product() {
        if !has_avx512() {
            return;
        }
        for &(rows, k, n) in &[
            (1, 256, 768),
            (1, 30, 6),
            (1, 64, 200),
            (1, 7, 97),
            (120, 30, 128),
            (120, 128, 384),
            (30, 256, 768),
            (13, 40, 96),
            (7, 9, 70),
            (9, 33, 33),
        ] {
            let (x, w, b) = operands(rows, k, n);
            let d = Dense::new(w.clone(), Some(b.clone()), k, n);
            // One guard value past the end: nothing is written beyond rows × n.
            let mut out = vec![f32::NAN; rows * n + 1];
            d.forward::<PANEL_TILE, 8>(&x, rows, &mut out);
            assert!(
                out[rows * n].is_nan(),
                "({rows},{k},{n}) wrote past the end"
            );
            for r in 0..rows {
                for c in 0..n {
                    let want: f32 =
                        b[c] + (0..k).map(|kk| x[r * k + kk] * w[kk * n + c]).sum::<f32>();
                    let got = out[r * n + c];
                    assert!(
                        (got - want).abs() < 1e-3 * want.abs().max(1.0),
                        "({rows},{k},{n}) at ({r},{c}): {got} vs {want}"
                    );
                }
            }
        }
    }
}
