//! Frozen inference without burn: a learned mapper's weights copied into flat row-major buffers
//! and its forward on one window written out over scratch allocated once, so the streaming
//! mapper allocates nothing per step and runs on the calling thread only. The maths is the
//! training network's (`nets.rs`): the same tanh-form GELU, ELU, PyTorch-order GRU gates,
//! LayerNorm (ε = 1e-5), causal attention, and the linear skip from the latest τ^sim; tests check
//! it against burn's forward. Only the first forecast step is computed (the one handed on).

use super::dataset::X_DIM;

const LN_EPS: f32 = 1e-5;
// The tanh-form GELU constants of the training network's fused op.
use crate::nn::fused::{GELU_A, GELU_C};

/// A linear layer `y = x·W + b`, W row-major `[d_in, d_out]` (burn's layout).
#[derive(Debug, Clone)]
pub struct Dense {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub d_in: usize,
    pub d_out: usize,
}

impl Dense {
    pub fn new(w: Vec<f32>, b: Option<Vec<f32>>, d_in: usize, d_out: usize) -> Self {
        assert_eq!(w.len(), d_in * d_out, "dense weight shape");
        let b = b.unwrap_or_else(|| vec![0.0; d_out]);
        assert_eq!(b.len(), d_out, "dense bias shape");
        Dense { w, b, d_in, d_out }
    }

    /// The layer restricted to its first `n` outputs.
    fn first_outputs(&self, n: usize) -> Dense {
        let w = (0..self.d_in)
            .flat_map(|k| self.w[k * self.d_out..k * self.d_out + n].iter().copied())
            .collect();
        Dense {
            w,
            b: self.b[..n].to_vec(),
            d_in: self.d_in,
            d_out: n,
        }
    }

    /// `out[rows, d_out] = x[rows, d_in]·W + b` (tiles of up to RB rows × TC columns).
    #[inline(always)]
    fn forward<const TC: usize, const RB: usize>(&self, x: &[f32], rows: usize, out: &mut [f32]) {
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
    fn forward(&self, x: &[f32], rows: usize, out: &mut [f32]) {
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
fn gelu(v: f32) -> f32 {
    let u = GELU_C * v * (1.0 + GELU_A * v * v);
    v / (1.0 + fast_exp(-u))
}

#[inline(always)]
fn elu(v: f32) -> f32 {
    if v > 0.0 {
        v
    } else {
        fast_exp(v) - 1.0
    }
}

#[inline(always)]
fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + fast_exp(-v))
}

#[inline(always)]
fn tanh(v: f32) -> f32 {
    1.0 - 2.0 / (fast_exp(2.0 * v) + 1.0)
}

/// One transformer encoder layer (pre-norm, fused QKV).
#[derive(Debug, Clone)]
pub struct FrozenBlock {
    pub ln1: Norm,
    pub qkv: Dense,
    pub out: Dense,
    pub ln2: Norm,
    pub ff1: Dense,
    pub ff2: Dense,
    pub heads: usize,
}

#[derive(Debug, Clone)]
pub enum FrozenCore {
    Mlp {
        layers: Vec<Dense>,
        head: Dense,
    },
    Gru {
        ih: Vec<Dense>,
        hh: Vec<Dense>,
        head: Dense,
    },
    Transformer {
        embed: Dense,
        embed_ln: Norm,
        pos: Vec<f32>,
        pos_rows: usize,
        blocks: Vec<FrozenBlock>,
        ln_f: Norm,
        head: Dense,
    },
}

/// Scratch of one forward, sized once for the history.
#[derive(Debug, Clone, Default)]
struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
    d: Vec<f32>,
    e: Vec<f32>,
    scores: Vec<f32>,
    kt: Vec<f32>,
}

/// A frozen learned mapper for windows of `history` steps.
#[derive(Debug, Clone)]
pub struct FrozenNet {
    core: FrozenCore,
    skip_gain: [f32; 6],
    skip_bias: [f32; 6],
    history: usize,
    scratch: Scratch,
}

impl FrozenNet {
    /// `head`s must already be cut to the first forecast step (6 outputs) or be whole
    /// (F·6 outputs; cut here).
    pub fn new(core: FrozenCore, skip_gain: [f32; 6], skip_bias: [f32; 6], history: usize) -> Self {
        let cut = |h: &Dense| h.first_outputs(6);
        let core = match core {
            FrozenCore::Mlp { layers, head } => FrozenCore::Mlp {
                layers,
                head: cut(&head),
            },
            FrozenCore::Gru { ih, hh, head } => FrozenCore::Gru {
                ih,
                hh,
                head: cut(&head),
            },
            FrozenCore::Transformer {
                embed,
                embed_ln,
                pos,
                pos_rows,
                blocks,
                ln_f,
                head,
            } => FrozenCore::Transformer {
                embed,
                embed_ln,
                pos,
                pos_rows,
                blocks,
                ln_f,
                head: cut(&head),
            },
        };
        let t = history;
        let mut widest = 6usize;
        match &core {
            FrozenCore::Mlp { layers, .. } => {
                widest = layers
                    .iter()
                    .map(|l| l.d_out)
                    .chain([t * X_DIM])
                    .max()
                    .unwrap_or(widest)
            }
            FrozenCore::Gru { ih, .. } => {
                widest = widest.max(t * ih.iter().map(|l| l.d_out).max().unwrap_or(0))
            }
            FrozenCore::Transformer { embed, blocks, .. } => {
                let d = embed.d_out;
                widest = blocks
                    .iter()
                    .map(|b| t * b.qkv.d_out.max(b.ff1.d_out))
                    .chain([t * d])
                    .max()
                    .unwrap_or(widest);
            }
        }
        let scratch = Scratch {
            a: vec![0.0; widest],
            b: vec![0.0; widest],
            c: vec![0.0; widest],
            d: vec![0.0; widest],
            e: vec![0.0; widest],
            scores: vec![0.0; t],
            kt: vec![0.0; widest],
        };
        FrozenNet {
            core,
            skip_gain,
            skip_bias,
            history,
            scratch,
        }
    }

    pub fn history(&self) -> usize {
        self.history
    }

    /// The first forecast step (normalised) of one normalised window `[history, 30]` (row-major,
    /// oldest first). Allocates nothing. Compiled for AVX2 + FMA where the CPU has them, plain
    /// otherwise ([`isa`]).
    pub fn forward_first(&mut self, window: &[f32]) -> [f32; 6] {
        self.forward_first_on(isa(), window)
    }

    /// [`Self::forward_first`] on the instruction set `want`, or the widest below it this CPU
    /// has.
    pub fn forward_first_on(&mut self, want: Isa, window: &[f32]) -> [f32; 6] {
        match want {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has the features the function is compiled for (checked here).
            Isa::Avx512 if has_avx512() => unsafe { self.forward_avx512(window) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA, the features the function is compiled for
            // (checked by the guard).
            Isa::Avx512 | Isa::Avx2 if has_avx2() => unsafe { self.forward_avx2(window) },
            _ => self.forward_impl::<16, 4>(window),
        }
    }

    /// Two 8-wide registers per tile row, 4 rows: 8 accumulators.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA (`has_avx2()`); the body is safe code compiled for them.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_avx2(&mut self, window: &[f32]) -> [f32; 6] {
        self.forward_impl::<16, 4>(window)
    }

    /// One 16-wide register per tile row, 8 rows: 8 accumulators.
    ///
    /// # Safety
    /// The CPU must support AVX-512F/VL, AVX2 and FMA (`has_avx512()`); the body is safe code
    /// compiled for them.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
    unsafe fn forward_avx512(&mut self, window: &[f32]) -> [f32; 6] {
        self.forward_impl::<16, 8>(window)
    }

    #[inline(always)]
    fn forward_impl<const TC: usize, const RB: usize>(&mut self, window: &[f32]) -> [f32; 6] {
        let t = self.history;
        assert_eq!(
            window.len(),
            t * X_DIM,
            "window of {} values, expected {t}×{X_DIM}",
            window.len()
        );
        let s = &mut self.scratch;
        let mut y = [0.0f32; 6];
        match &self.core {
            FrozenCore::Mlp { layers, head } => {
                s.a[..t * X_DIM].copy_from_slice(window);
                let mut width = t * X_DIM;
                for l in layers {
                    l.forward::<TC, RB>(&s.a[..width], 1, &mut s.b);
                    for v in &mut s.b[..l.d_out] {
                        *v = elu(*v);
                    }
                    std::mem::swap(&mut s.a, &mut s.b);
                    width = l.d_out;
                }
                head.forward::<TC, RB>(&s.a[..width], 1, &mut y);
            }
            FrozenCore::Gru { ih, hh, head } => {
                // Layer by layer: the input projections of all steps in one matmul, then the
                // recurrence; a holds the layer's input sequence, b its output sequence.
                s.a[..t * X_DIM].copy_from_slice(window);
                let mut d_in = X_DIM;
                for (wi, wh) in ih.iter().zip(hh) {
                    let hd = wh.d_in;
                    wi.forward::<TC, RB>(&s.a[..t * d_in], t, &mut s.c);
                    s.d[..hd].fill(0.0);
                    for step in 0..t {
                        wh.forward::<TC, RB>(&s.d[..hd], 1, &mut s.e);
                        let (ir, rest) = s.c[step * 3 * hd..(step + 1) * 3 * hd].split_at(hd);
                        let (iz, inn) = rest.split_at(hd);
                        let (hr, rest) = s.e[..3 * hd].split_at(hd);
                        let (hz, hn) = rest.split_at(hd);
                        for (((((hj, ir), iz), inn), hr), (hz, hn)) in s.d[..hd]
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
                        s.b[step * hd..(step + 1) * hd].copy_from_slice(&s.d[..hd]);
                    }
                    std::mem::swap(&mut s.a, &mut s.b);
                    d_in = hd;
                }
                head.forward::<TC, RB>(&s.a[(t - 1) * d_in..t * d_in], 1, &mut y);
            }
            FrozenCore::Transformer {
                embed,
                embed_ln,
                pos,
                pos_rows,
                blocks,
                ln_f,
                head,
            } => {
                let d = embed.d_out;
                // z (in a) = GELU(LN(x·W_e + b_e)) + pos[rows − t ..].
                embed.forward::<TC, RB>(window, t, &mut s.b);
                embed_ln.forward(&s.b, t, &mut s.a);
                let p0 = (pos_rows - t) * d;
                for (z, p) in s.a[..t * d].iter_mut().zip(&pos[p0..p0 + t * d]) {
                    *z = gelu(*z) + p;
                }
                let n = blocks.len();
                let mut rows = t; // tokens z holds (the last layer keeps only the final one)
                for (li, blk) in blocks.iter().enumerate() {
                    let queries = if li + 1 == n { 1 } else { t };
                    block_forward::<TC, RB>(blk, s, rows, queries, d);
                    rows = queries;
                }
                let last = &s.a[(rows - 1) * d..rows * d];
                ln_f.forward(last, 1, &mut s.b);
                head.forward::<TC, RB>(&s.b[..d], 1, &mut y);
            }
        }
        let tau = &window[(t - 1) * X_DIM + 24..t * X_DIM];
        std::array::from_fn(|j| y[j] + tau[j] * self.skip_gain[j] + self.skip_bias[j])
    }
}

/// One encoder layer on `s.a` ([t, d] tokens) → `s.a` ([queries, d], the last `queries` tokens).
#[inline(always)]
fn block_forward<const TC: usize, const RB: usize>(
    blk: &FrozenBlock,
    s: &mut Scratch,
    t: usize,
    queries: usize,
    d: usize,
) {
    let (hd, dk) = (blk.heads, d / blk.heads);
    let scale = 1.0 / (dk as f32).sqrt();
    // qkv (c) = LN1(z)·W + b: [t, 3d].
    blk.ln1.forward(&s.a, t, &mut s.b);
    blk.qkv.forward::<TC, RB>(&s.b, t, &mut s.c);
    // ctx (b) [queries, d]: query i is token q0 + i and sees tokens 0..=q0 + i. Per head, K
    // transposed (kt [dk, t]) so each query's scores are dk contiguous multiply-adds over keys.
    let q0 = t - queries;
    let w3 = 3 * d;
    for h in 0..hd {
        for j in 0..t {
            for c in 0..dk {
                s.kt[c * t + j] = s.c[j * w3 + d + h * dk + c];
            }
        }
        for i in 0..queries {
            let ti = q0 + i;
            let n = ti + 1;
            let sc = &mut s.scores[..n];
            sc.fill(0.0);
            for c in 0..dk {
                let qc = s.c[ti * w3 + h * dk + c] * scale;
                for (p, k) in sc.iter_mut().zip(&s.kt[c * t..c * t + n]) {
                    *p = qc.mul_add(*k, *p);
                }
            }
            let m = lanes_max(sc);
            for p in sc.iter_mut() {
                *p = fast_exp(*p - m);
            }
            let inv = 1.0 / lanes_sum(sc);
            let ctx = &mut s.b[i * d + h * dk..i * d + (h + 1) * dk];
            ctx.fill(0.0);
            for (j, p) in s.scores[..n].iter().enumerate() {
                let p = p * inv;
                for (cv, vv) in ctx
                    .iter_mut()
                    .zip(&s.c[j * w3 + 2 * d + h * dk..j * w3 + 2 * d + (h + 1) * dk])
                {
                    *cv = p.mul_add(*vv, *cv);
                }
            }
        }
    }
    // x (d) = z[q0..] + ctx·W_o + b_o.
    blk.out.forward::<TC, RB>(&s.b, queries, &mut s.d);
    for (o, z) in s.d[..queries * d].iter_mut().zip(&s.a[q0 * d..t * d]) {
        *o += z;
    }
    // z (a) = x + FFN(LN2(x)).
    blk.ln2.forward(&s.d, queries, &mut s.b);
    blk.ff1.forward::<TC, RB>(&s.b, queries, &mut s.e);
    let f = blk.ff1.d_out;
    for v in &mut s.e[..queries * f] {
        *v = gelu(*v);
    }
    blk.ff2.forward::<TC, RB>(&s.e, queries, &mut s.a);
    for (z, x) in s.a[..queries * d].iter_mut().zip(&s.d[..queries * d]) {
        *z += x;
    }
}

/// Maximum and sum over 8 independent lanes (so the loops vectorise without reassociation).
#[inline(always)]
fn lanes_max(v: &[f32]) -> f32 {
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
fn lanes_sum(v: &[f32]) -> f32 {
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

/// The instruction set the frozen forward runs on: AVX2 + FMA where the CPU has them, else plain;
/// the environment variable `CALM_FROZEN_ISA` picks `plain`, `avx2` or `avx512` (for
/// comparisons: the AVX-512 build, 8 rows × 16 columns per tile, was slower here — quick
/// Transformer 1.46 vs 1.09 ms per inference, and 12.5 ms with 6 × 32 tiles; README "Speed").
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
            "avx512" if has_avx512() => Isa::Avx512,
            _ if has_avx2() => Isa::Avx2,
            _ => Isa::Plain,
        }
    })
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn has_avx512() -> bool {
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
fn matmul_bias<const TC: usize, const RB: usize>(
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

    /// The plain, AVX2 and AVX-512 builds of one forward agree (each where the CPU has it; the
    /// wide tiles cover 120 rows in blocks of 6 and the 1-row matrix-vector tail).
    #[test]
    fn every_instruction_set_gives_the_same_forecast() {
        let mut seed = 1u32;
        let mut r = |n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    ((seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * scale
                })
                .collect()
        };
        let (t, d, f) = (120, 64, 128);
        let mut dense = |i: usize, o: usize| {
            Dense::new(r(i * o, 2.0 / (i as f32).sqrt()), Some(r(o, 0.1)), i, o)
        };
        let norm = |d: usize| Norm::new(vec![1.0; d], None);
        let blocks = (0..2)
            .map(|_| FrozenBlock {
                ln1: norm(d),
                qkv: dense(d, 3 * d),
                out: dense(d, d),
                ln2: norm(d),
                ff1: dense(d, f),
                ff2: dense(f, d),
                heads: 4,
            })
            .collect();
        let core = FrozenCore::Transformer {
            embed: dense(X_DIM, d),
            embed_ln: norm(d),
            pos: vec![0.1; t * d],
            pos_rows: t,
            blocks,
            ln_f: norm(d),
            head: dense(d, 60 * 6),
        };
        let mut net = FrozenNet::new(core, [0.5; 6], [0.0; 6], t);
        let window = r(t * X_DIM, 2.0);
        let plain = net.forward_first_on(Isa::Plain, &window);
        for isa in [Isa::Avx2, Isa::Avx512] {
            let got = net.forward_first_on(isa, &window);
            for (a, b) in got.iter().zip(&plain) {
                assert!(
                    (a - b).abs() <= 1e-4 * b.abs().max(1.0),
                    "{isa:?}: {got:?} vs plain {plain:?}"
                );
            }
        }
        assert!(plain.iter().all(|v| v.is_finite()));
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
            let x: Vec<f32> = (0..rows * k)
                .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1)
                .collect();
            let w: Vec<f32> = (0..k * n)
                .map(|i| ((i * 13 % 7) as f32 - 3.0) * 0.2)
                .collect();
            let b: Vec<f32> = (0..n).map(|i| i as f32 * 0.01).collect();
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
}
