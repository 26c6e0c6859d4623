//! The student without burn, for the deploy loop and `calm bench student`: the weights copied
//! out once into flat buffers, o^D normalised with the student's statistics, and the forward of
//! one K-step history over scratch sized once — no allocation per step, the calling thread
//! only. Consecutive deploy steps share all but one history row: the first GRU layer's input
//! projections (encoder and `W_ih`, per row) are kept for the rows seen last step and only the
//! new row's are computed; the recurrences run over the whole window from a zero state, as in
//! training. The maths is [`StudentNet::forward`]'s (ELU encoder and heads, PyTorch-order GRU,
//! tanh actions); a test checks the two agree.

use super::model::StudentNet;
use super::train::StudentSpec;
use crate::nn::host::{elu, gru_layer, gru_recur, has_avx2, has_avx512, tanh, Dense, Isa};
use crate::task::{ObsHistory, OBS_D};

/// One frozen student for histories of `history` steps.
#[derive(Debug, Clone)]
pub struct FrozenStudent {
    encoder: Dense,
    ih: Vec<Dense>,
    hh: Vec<Dense>,
    act: Vec<Dense>,
    act_out: Dense,
    stage: Vec<Dense>,
    stage_out: Dense,
    mean: [f64; OBS_D],
    inv_std: [f64; OBS_D],
    history: usize,
    s: Scratch,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    /// This step's raw history rows, oldest first [t, OBS_D].
    raw: Vec<f32>,
    /// The rows `first_proj` was computed from, and whether it is valid.
    cached_raw: Vec<f32>,
    cached: bool,
    /// The first GRU layer's input projections of `cached_raw`'s rows [t, 3·hidden].
    first_proj: Vec<f32>,
    x: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    proj: Vec<f32>,
    hproj: Vec<f32>,
    h: Vec<f32>,
    u: Vec<f32>,
    v: Vec<f32>,
}

/// What one deploy step gives: the action in (−1, 1) and the stage logits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StudentStep {
    pub action: [f64; 6],
    pub stage_logits: [f32; 3],
}

impl StudentNet {
    /// The student as a burn-free [`FrozenStudent`] with `spec`'s normalisation.
    pub fn to_frozen(&self, spec: &StudentSpec) -> FrozenStudent {
        let d = crate::nn::host::dense;
        let (ih, hh) = self.gru().linears();
        let parts = self.parts();
        FrozenStudent::new(
            d(parts.encoder),
            ih.iter().map(d).collect(),
            hh.iter().map(d).collect(),
            (parts.act.iter().map(d).collect(), d(parts.act_out)),
            (parts.stage.iter().map(d).collect(), d(parts.stage_out)),
            spec,
        )
    }
}

impl FrozenStudent {
    fn new(
        encoder: Dense,
        ih: Vec<Dense>,
        hh: Vec<Dense>,
        act: (Vec<Dense>, Dense),
        stage: (Vec<Dense>, Dense),
        spec: &StudentSpec,
    ) -> Self {
        let t = spec.history;
        let hidden = hh.first().map(|l| l.d_in).unwrap_or(encoder.d_out);
        let widest_seq = encoder.d_out.max(hidden);
        let head_w = act
            .0
            .iter()
            .chain(&stage.0)
            .map(|l| l.d_out)
            .chain([hidden, 6])
            .max()
            .unwrap_or(hidden);
        let first_width = ih.first().map(|l| l.d_out).unwrap_or(0);
        let s = Scratch {
            raw: vec![0.0; t * OBS_D],
            cached_raw: vec![0.0; t * OBS_D],
            cached: false,
            first_proj: vec![0.0; t * first_width],
            x: vec![0.0; t * OBS_D],
            a: vec![0.0; t * widest_seq],
            b: vec![0.0; t * widest_seq],
            proj: vec![0.0; t * 3 * hidden],
            hproj: vec![0.0; 3 * hidden],
            h: vec![0.0; hidden],
            u: vec![0.0; head_w],
            v: vec![0.0; head_w],
        };
        FrozenStudent {
            encoder,
            ih,
            hh,
            act: act.0,
            act_out: act.1,
            stage: stage.0,
            stage_out: stage.1,
            mean: std::array::from_fn(|c| spec.obs_mean[c]),
            inv_std: std::array::from_fn(|c| 1.0 / spec.obs_std[c]),
            history: t,
            s,
        }
    }

    pub fn history(&self) -> usize {
        self.history
    }

    /// The student's step on `hist` (raw o^D rows, oldest first; an empty history reads as
    /// zeros, as in training). Allocates nothing.
    pub fn step(&mut self, hist: &ObsHistory) -> StudentStep {
        let t = self.history;
        for (i, row) in hist.oldest_first().enumerate().take(t) {
            self.s.raw[i * OBS_D..(i + 1) * OBS_D].copy_from_slice(row);
        }
        self.forward_raw()
    }

    /// How many of the newest rows of `s.raw` need their first-layer projections computed:
    /// 1 when the history moved on by one row since the last step (the rows compared bit for
    /// bit), else all of them.
    fn new_rows(&self) -> usize {
        let (t, s) = (self.history, &self.s);
        let same = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        if !self.ih.is_empty()
            && s.cached
            && t > 1
            && same(&s.raw[..(t - 1) * OBS_D], &s.cached_raw[OBS_D..])
        {
            1
        } else {
            t
        }
    }

    /// The forward of the raw history in `s.raw`, on the instruction set [`isa`] picks.
    fn forward_raw(&mut self) -> StudentStep {
        match crate::nn::host::isa() {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX-512F/VL, AVX2 and FMA (checked by the guard).
            Isa::Avx512 if has_avx512() => unsafe { self.forward_avx512() },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA, the features the function is compiled for
            // (checked by the guard).
            Isa::Avx512 | Isa::Avx2 if has_avx2() => unsafe { self.forward_avx2() },
            _ => self.forward_impl::<16, 4>(),
        }
    }

    /// The packed-panel kernels (tiles of 8 rows × 32 columns; the recurrence's
    /// matrix-vector products four panels at a time).
    ///
    /// # Safety
    /// The CPU must support AVX-512F/VL, AVX2 and FMA (`has_avx512()`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
    unsafe fn forward_avx512(&mut self) -> StudentStep {
        self.forward_impl::<{ crate::nn::host::PANEL_TILE }, 8>()
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA (`has_avx2()`); the body is safe code compiled for them.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_avx2(&mut self) -> StudentStep {
        self.forward_impl::<16, 4>()
    }

    #[inline(always)]
    fn forward_impl<const TC: usize, const RB: usize>(&mut self) -> StudentStep {
        let t = self.history;
        let fresh = self.new_rows();
        let s = &mut self.s;
        // The rows whose first-layer projections are new: normalised, encoded (ELU) and
        // projected by the first layer's W_ih; the kept rows' projections move up one.
        let from = t - fresh;
        if fresh < t {
            let w3 = s.first_proj.len() / t;
            s.first_proj.copy_within(w3.., 0);
        }
        for i in 0..fresh {
            for c in 0..OBS_D {
                let r = s.raw[(from + i) * OBS_D + c];
                s.x[i * OBS_D + c] = ((r as f64 - self.mean[c]) * self.inv_std[c]) as f32;
            }
        }
        s.cached_raw.copy_from_slice(&s.raw);
        s.cached = true;
        self.encoder.forward::<TC, RB>(&s.x, fresh, &mut s.a);
        for v in &mut s.a[..fresh * self.encoder.d_out] {
            *v = elu(*v);
        }
        let mut width = self.encoder.d_out;
        let layers = self.ih.iter().zip(&self.hh);
        for (k, (wi, wh)) in layers.enumerate() {
            if k == 0 {
                let w3 = wi.d_out;
                wi.forward::<TC, RB>(&s.a, fresh, &mut s.first_proj[from * w3..]);
                gru_recur::<TC, RB>(wh, &s.first_proj, t, &mut s.hproj, &mut s.h, &mut s.b);
            } else {
                gru_layer::<TC, RB>(
                    wi,
                    wh,
                    &s.a,
                    t,
                    &mut s.proj,
                    &mut s.hproj,
                    &mut s.h,
                    &mut s.b,
                );
            }
            std::mem::swap(&mut s.a, &mut s.b);
            width = wh.d_in;
        }
        let last = &s.a[(t - 1) * width..t * width];
        let head =
            |layers: &[Dense], out: &Dense, u: &mut Vec<f32>, v: &mut Vec<f32>, y: &mut [f32]| {
                u[..width].copy_from_slice(last);
                let mut w = width;
                for l in layers {
                    l.forward::<TC, RB>(&u[..w], 1, v);
                    for x in &mut v[..l.d_out] {
                        *x = elu(*x);
                    }
                    std::mem::swap(u, v);
                    w = l.d_out;
                }
                out.forward::<TC, RB>(&u[..w], 1, y);
            };
        let mut a = [0.0f32; 6];
        head(&self.act, &self.act_out, &mut s.u, &mut s.v, &mut a);
        let mut stage_logits = [0.0f32; 3];
        head(
            &self.stage,
            &self.stage_out,
            &mut s.u,
            &mut s.v,
            &mut stage_logits,
        );
        StudentStep {
            action: a.map(|v| tanh(v) as f64),
            stage_logits,
        }
    }
}
