//! Frozen inference without burn: a learned mapper's weights copied into flat row-major buffers
//! and its forward on one window written out over scratch allocated once, so the streaming
//! mapper allocates nothing per step and runs on the calling thread only. The maths is the
//! training network's (`nets.rs`): the same tanh-form GELU, ELU, PyTorch-order GRU gates,
//! LayerNorm (ε = 1e-5), causal attention, and the linear skip from the latest τ^sim; tests check
//! it against burn's forward. Only the first forecast step is computed (the one handed on).

use super::dataset::X_DIM;

use crate::nn::host::{
    elu, fast_exp, gelu, gru_layer, has_avx2, has_avx512, lanes_max, lanes_sum, Dense, Norm,
};
pub use crate::nn::host::{isa, Isa};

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

// Built once per model and never moved in a loop: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum FrozenCore {
    Mlp {
        layers: Vec<Dense>,
        head: Dense,
    },
    /// `encoder` (ELU, per step) before the GRU layers and `head_layers` (ELU) between the top
    /// state and `head`; both may be empty. `skip_input`: the head reads [top state, latest
    /// encoded row].
    Gru {
        encoder: Vec<Dense>,
        ih: Vec<Dense>,
        hh: Vec<Dense>,
        head_layers: Vec<Dense>,
        head: Dense,
        skip_input: bool,
    },
    /// `patch` window rows per token (`embed` takes p × W inputs, W values a row); the window's
    /// rows must be a multiple of it.
    Transformer {
        embed: Dense,
        embed_ln: Norm,
        pos: Vec<f32>,
        pos_rows: usize,
        patch: usize,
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
    /// The GRU's latest encoded row, kept for a head that reads it.
    latest: Vec<f32>,
    scores: Vec<f32>,
    kt: Vec<f32>,
}

/// A frozen learned mapper for windows of `history` steps of `width` values each (30, plus
/// six per hysteresis width; read from the first layer's inputs).
#[derive(Debug, Clone)]
pub struct FrozenNet {
    core: FrozenCore,
    skip_gain: [f32; 6],
    skip_bias: [f32; 6],
    history: usize,
    width: usize,
    scratch: Scratch,
}

impl FrozenNet {
    /// `head`s must already be cut to the first forecast step (6 outputs) or be whole
    /// (F·6 outputs; cut here).
    pub fn new(core: FrozenCore, skip_gain: [f32; 6], skip_bias: [f32; 6], history: usize) -> Self {
        let mut core = core;
        match &mut core {
            FrozenCore::Mlp { head, .. } | FrozenCore::Gru { head, .. } => {
                *head = head.first_outputs(6)
            }
            FrozenCore::Transformer { head, patch, .. } => {
                assert!(
                    *patch >= 1 && history.is_multiple_of(*patch),
                    "patch {patch} must divide the history ({history})"
                );
                *head = head.first_outputs(6);
            }
        }
        let t = history;
        let width = match &core {
            FrozenCore::Mlp { layers, head } => {
                let d_in = layers.first().unwrap_or(head).d_in;
                assert!(
                    t > 0 && d_in.is_multiple_of(t),
                    "an MLP of {d_in} inputs for windows of {t} rows"
                );
                d_in / t
            }
            FrozenCore::Gru { encoder, ih, .. } => {
                encoder.first().or(ih.first()).map_or(X_DIM, |l| l.d_in)
            }
            FrozenCore::Transformer { embed, patch, .. } => embed.d_in / patch,
        };
        assert!(
            width >= X_DIM,
            "a window row of {width} values, fewer than {X_DIM}"
        );
        let mut widest = 6usize;
        match &core {
            FrozenCore::Mlp { layers, .. } => {
                widest = layers
                    .iter()
                    .map(|l| l.d_out)
                    .chain([t * width])
                    .max()
                    .unwrap_or(widest)
            }
            FrozenCore::Gru {
                encoder,
                ih,
                head_layers,
                head,
                ..
            } => {
                let rows = encoder.iter().chain(ih).map(|l| l.d_out);
                let top = head_layers
                    .iter()
                    .chain([head])
                    .map(|l| l.d_in.max(l.d_out));
                let top = top.max().unwrap_or(0);
                widest = widest.max(t * rows.max().unwrap_or(0).max(width)).max(top)
            }
            FrozenCore::Transformer { embed, blocks, .. } => {
                let d = embed.d_out;
                widest = blocks
                    .iter()
                    .map(|b| t * b.qkv.d_out.max(b.ff1.d_out))
                    .chain([t * d, t * width])
                    .max()
                    .unwrap_or(widest);
            }
        }
        // Attention keeps one head's transposed keys and values ([`attend`]).
        let kt_len = match &core {
            FrozenCore::Transformer { embed, blocks, .. } => blocks
                .iter()
                .map(|b| {
                    let dk = embed.d_out / b.heads;
                    dk * t.next_multiple_of(16) + t * dk.next_multiple_of(16)
                })
                .max()
                .unwrap_or(0),
            _ => 0,
        };
        let scratch = Scratch {
            a: vec![0.0; widest],
            b: vec![0.0; widest],
            c: vec![0.0; widest],
            d: vec![0.0; widest],
            e: vec![0.0; widest],
            latest: match &core {
                FrozenCore::Gru {
                    encoder,
                    skip_input: true,
                    ..
                } => vec![0.0; encoder.last().map_or(width, |l| l.d_out)],
                _ => Vec::new(),
            },
            scores: vec![0.0; 8 * t.next_multiple_of(16)],
            kt: vec![0.0; widest.max(kt_len)],
        };
        FrozenNet {
            core,
            skip_gain,
            skip_bias,
            history,
            width,
            scratch,
        }
    }

    pub fn history(&self) -> usize {
        self.history
    }

    /// Values per window row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The first forecast step (normalised) of one normalised window `[history, width]`
    /// (row-major, oldest first). Allocates nothing. Compiled for AVX2 + FMA where the CPU has them, plain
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

    /// The packed-panel kernels: tiles of 8 rows × 32 columns (16 accumulators), matrix-vector
    /// products four panels at a time.
    ///
    /// # Safety
    /// The CPU must support AVX-512F/VL, AVX2 and FMA (`has_avx512()`); the body is safe code
    /// compiled for them.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
    unsafe fn forward_avx512(&mut self, window: &[f32]) -> [f32; 6] {
        self.forward_impl::<{ crate::nn::host::PANEL_TILE }, 8>(window)
    }

    #[inline(always)]
    fn forward_impl<const TC: usize, const RB: usize>(&mut self, window: &[f32]) -> [f32; 6] {
        let (t, w) = (self.history, self.width);
        assert_eq!(
            window.len(),
            t * w,
            "window of {} values, expected {t}×{w}",
            window.len()
        );
        let s = &mut self.scratch;
        let mut y = [0.0f32; 6];
        match &self.core {
            FrozenCore::Mlp { layers, head } => {
                s.a[..t * w].copy_from_slice(window);
                let width = elu_layers::<TC, RB>(layers, 1, t * w, &mut s.a, &mut s.b);
                head.forward::<TC, RB>(&s.a[..width], 1, &mut y);
            }
            FrozenCore::Gru {
                encoder,
                ih,
                hh,
                head_layers,
                head,
                skip_input,
            } => {
                // Layer by layer: the encoder on all steps at once, the GRU layers' input
                // projections of all steps in one matmul, then the recurrence; a holds the
                // layer's input sequence, b its output sequence.
                s.a[..t * w].copy_from_slice(window);
                let enc = elu_layers::<TC, RB>(encoder, t, w, &mut s.a, &mut s.b);
                if *skip_input {
                    s.latest[..enc].copy_from_slice(&s.a[(t - 1) * enc..t * enc]);
                }
                let mut d_in = enc;
                for (wi, wh) in ih.iter().zip(hh) {
                    gru_layer::<TC, RB>(wi, wh, &s.a, t, &mut s.c, &mut s.e, &mut s.d, &mut s.b);
                    std::mem::swap(&mut s.a, &mut s.b);
                    d_in = wh.d_in;
                }
                // The top state of the last step (and the latest encoded row), then the head's
                // layers on it alone.
                s.a.copy_within((t - 1) * d_in..t * d_in, 0);
                if *skip_input {
                    s.a[d_in..d_in + enc].copy_from_slice(&s.latest[..enc]);
                    d_in += enc;
                }
                let d_in = elu_layers::<TC, RB>(head_layers, 1, d_in, &mut s.a, &mut s.b);
                head.forward::<TC, RB>(&s.a[..d_in], 1, &mut y);
            }
            FrozenCore::Transformer {
                embed,
                embed_ln,
                pos,
                pos_rows,
                patch,
                blocks,
                ln_f,
                head,
            } => {
                let d = embed.d_out;
                // Tokens of `patch` consecutive rows: the row-major window is [t, patch·w].
                let t = t / patch;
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
        let tau = &window[(t - 1) * w + 24..(t - 1) * w + X_DIM];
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
    let a = Attn {
        heads: hd,
        dk,
        d,
        t,
        queries,
        q0: t - queries,
        scale,
    };
    if TC == crate::nn::host::PANEL_TILE {
        attention_blocked::<RB>(s, a);
    } else {
        attention_rowwise(s, a);
    }
    // x (d) = z[q0..] + ctx·W_o + b_o.
    blk.out.forward::<TC, RB>(&s.b, queries, &mut s.d);
    for (o, z) in s.d[..queries * d].iter_mut().zip(&s.a[a.q0 * d..t * d]) {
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

/// One attention call's shape: `heads` heads of width `dk` over d, `t` tokens, queries for the
/// last `queries` of them (from token `q0`), scores scaled by `scale`.
#[derive(Debug, Clone, Copy)]
struct Attn {
    heads: usize,
    dk: usize,
    d: usize,
    t: usize,
    queries: usize,
    q0: usize,
    scale: f32,
}

/// Causal attention of every head for the last `queries` of `t` tokens (qkv in `s.c`, context
/// into `s.b`), one query at a time: per head K transposed (kt `[dk, t]`) so each query's
/// scores are dk contiguous multiply-adds over keys. The form for 16 vector registers.
#[inline(always)]
fn attention_rowwise(s: &mut Scratch, a: Attn) {
    let Attn {
        heads: hd,
        dk,
        d,
        t,
        queries,
        q0,
        scale,
    } = a;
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
}

/// The same in blocks of up to RB queries ([`attend`]): with 32 vector registers (AVX-512)
/// the block's scores and contexts stay in registers (paper Transformer 2.5 → 1.9 ms per
/// inference with both cores loaded); with 16 it was slower than [`attention_rowwise`].
#[inline(always)]
fn attention_blocked<const RB: usize>(s: &mut Scratch, a: Attn) {
    let Attn {
        heads: hd,
        dk,
        d,
        t,
        queries,
        ..
    } = a;
    let w3 = 3 * d;
    // Keys padded to whole 16-lane blocks; padded keys are masked like future ones.
    let tp = t.next_multiple_of(16);
    let dkp = dk.next_multiple_of(16);
    for h in 0..hd {
        let (kt, vh) = s.kt.split_at_mut(dk * tp);
        for j in 0..t {
            for c in 0..dk {
                kt[c * tp + j] = s.c[j * w3 + d + h * dk + c];
            }
            vh[j * dkp..j * dkp + dk]
                .copy_from_slice(&s.c[j * w3 + 2 * d + h * dk..j * w3 + 2 * d + (h + 1) * dk]);
            vh[j * dkp + dk..(j + 1) * dkp].fill(0.0);
        }
        for c in 0..dk {
            kt[c * tp + t..(c + 1) * tp].fill(0.0);
        }
        let mut i0 = 0;
        while i0 < queries {
            let qb = RB.min(queries - i0);
            match qb {
                8 => attend::<8>(s, a, h, i0),
                7 => attend::<7>(s, a, h, i0),
                6 => attend::<6>(s, a, h, i0),
                5 => attend::<5>(s, a, h, i0),
                4 => attend::<4>(s, a, h, i0),
                3 => attend::<3>(s, a, h, i0),
                2 => attend::<2>(s, a, h, i0),
                _ => attend::<1>(s, a, h, i0),
            }
            i0 += qb;
        }
    }
}

/// Causal attention of head `h` for the Q queries i0..i0+Q (tokens q0 + i), into
/// `s.b[i·d + h·dk ..]`: scores over 16-key blocks with the Q queries in registers, a masked
/// softmax, then the values weighted with Q independent accumulators per 16 lanes. `s.kt`
/// holds the head's keys transposed (`[dk, tp]`, tp = t rounded up to 16, zero-padded)
/// followed by its values (`[t, dkp]`, dkp = dk rounded up to 16, zero-padded).
#[inline(always)]
fn attend<const Q: usize>(s: &mut Scratch, a: Attn, h: usize, i0: usize) {
    let Attn {
        dk,
        d,
        t,
        q0,
        scale,
        ..
    } = a;
    let tp = t.next_multiple_of(16);
    let dkp = dk.next_multiple_of(16);
    let w3 = 3 * d;
    let (kt, vh) = s.kt.split_at(dk * tp);
    // Keys the last query of the block sees, rounded up to a block of 16.
    let n = (q0 + i0 + Q).min(t);
    let nb = n.next_multiple_of(16);
    let q: [&[f32]; Q] = std::array::from_fn(|r| {
        let ti = q0 + i0 + r;
        &s.c[ti * w3 + h * dk..ti * w3 + (h + 1) * dk]
    });
    let sc = &mut s.scores[..Q * tp];
    let mut jb = 0;
    while jb < nb {
        let mut acc = [[0.0f32; 16]; Q];
        for c in 0..dk {
            let kv: &[f32; 16] = kt[c * tp + jb..c * tp + jb + 16].try_into().expect("block");
            for r in 0..Q {
                let qc = q[r][c] * scale;
                for l in 0..16 {
                    acc[r][l] = qc.mul_add(kv[l], acc[r][l]);
                }
            }
        }
        for (r, a) in acc.iter().enumerate() {
            sc[r * tp + jb..r * tp + jb + 16].copy_from_slice(a);
        }
        jb += 16;
    }
    for r in 0..Q {
        // Query r sees keys 0..=q0 + i0 + r.
        let seen = q0 + i0 + r + 1;
        let row = &mut sc[r * tp..r * tp + nb];
        let m = lanes_max(&row[..seen]);
        for p in row[..seen].iter_mut() {
            *p = fast_exp(*p - m);
        }
        let inv = 1.0 / lanes_sum(&row[..seen]);
        for p in row[..seen].iter_mut() {
            *p *= inv;
        }
        row[seen..].fill(0.0);
    }
    for cb in (0..dkp).step_by(16) {
        let mut ctx = [[0.0f32; 16]; Q];
        for j in 0..n {
            let v: &[f32; 16] = vh[j * dkp + cb..j * dkp + cb + 16]
                .try_into()
                .expect("block");
            for r in 0..Q {
                let p = sc[r * tp + j];
                for l in 0..16 {
                    ctx[r][l] = p.mul_add(v[l], ctx[r][l]);
                }
            }
        }
        let w = 16.min(dk - cb);
        for (r, cx) in ctx.iter().enumerate() {
            let o = (i0 + r) * d + h * dk + cb;
            s.b[o..o + w].copy_from_slice(&cx[..w]);
        }
    }
}

/// ELU(x·W + b) layer after layer on `rows` rows of `width` values held in `a` (the result ends
/// in `a`, `b` is scratch); returns the values per row of the result.
#[inline(always)]
fn elu_layers<const TC: usize, const RB: usize>(
    layers: &[Dense],
    rows: usize,
    width: usize,
    a: &mut Vec<f32>,
    b: &mut Vec<f32>,
) -> usize {
    let mut width = width;
    for l in layers {
        l.forward::<TC, RB>(&a[..rows * width], rows, b);
        for v in &mut b[..rows * l.d_out] {
            *v = elu(*v);
        }
        std::mem::swap(a, b);
        width = l.d_out;
    }
    width
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain, AVX2 and AVX-512 builds of one forward agree (each where the CPU has it): the
    /// portable tiles and row-wise attention against the packed panels (tiles of 8 rows, the
    /// one-row products) and the blocked attention.
    #[test]
    fn every_instruction_set_gives_the_same_forecast() {
        // dk = 16 (the profiles), and dk = 12 with a short window (padded lanes and keys).
        for (t, d, f, heads) in [(120, 64, 128, 4), (21, 48, 64, 4)] {
            same_forecast(t, d, f, heads);
        }
    }

    fn same_forecast(t: usize, d: usize, f: usize, heads: usize) {
        let mut seed = 1u32;
        let mut r = |n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    ((seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * scale
                })
                .collect()
        };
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
                heads,
            })
            .collect();
        let core = FrozenCore::Transformer {
            embed: dense(X_DIM, d),
            embed_ln: norm(d),
            pos: vec![0.1; t * d],
            pos_rows: t,
            patch: 1,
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
}
