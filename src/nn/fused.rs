//! Fused ops for the flex CPU backend, each one pass over memory in forward and one in backward,
//! row-parallel on rayon — where burn decomposes them into 5–8 scalar, single-threaded passes
//! (profiled: softmax and GELU took ~60 % of a Transformer-mapper training step).
//!
//! - [`causal_softmax`]: softmax over the last axis of `[…, Q, T]` scores (the last Q of T
//!   queries against all T keys) with the causal mask applied inside (query row i, token
//!   T − Q + i, keeps columns 0..=T − Q + i), so no mask tensor is added either.
//! - [`gelu`]: tanh-form GELU, x·σ(2√(2/π)(x + 0.044715x³)).
//! - [`elu`]: ELU(α = 1); burn's clamp-based form spends its backward in mask fills (a third of
//!   a PPO update, perf).
//! - [`sigmoid`], [`tanh`]: the GRU's gates (four and six burn passes each otherwise).
//!
//! The kernels are compiled for AVX-512 / AVX2 where the CPU has them and take `exp` and their
//! row reductions from `nn::vmath` (libm's scalar `expf` was ~10 % of a PPO update).
//!
//! On autodiff tensors they register their own backward (burn_autodiff's `Backward`); on plain
//! flex tensors they run the forward; on any other backend they fall back to burn's ops.

use burn::tensor::{Bytes, DType, Tensor};
use burn_autodiff::checkpoint::base::Checkpointer;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_autodiff::grads::Gradients;
use burn_autodiff::ops::{unary, Backward, Ops, OpsKind};
use burn_autodiff::Autodiff;
use burn_flex::{Flex, FlexTensor, Layout};
use rayon::prelude::*;

use super::vmath::{dot as vdot, exp as vexp, max as vmax, sum as vsum, vectorized};

type AdTensor = burn_backend::tensor::FloatTensor<Autodiff<Flex>>;

pub(crate) const GELU_C: f32 = 1.595_769; // 2·√(2/π) = 1.5957691…
pub(crate) const GELU_A: f32 = 0.044715;

fn f32_tensor(v: Vec<f32>, like: &FlexTensor) -> FlexTensor {
    FlexTensor::new(
        Bytes::from_elems(v),
        Layout::contiguous(like.layout().shape().clone()),
        DType::F32,
    )
}

type Uninit = std::mem::MaybeUninit<f32>;

/// An output buffer the kernels fill completely (no zeroing pass first: a zeroed large
/// allocation is served from fresh OS pages, which the kernel then has to clear).
fn out_buffer(n: usize) -> Vec<Uninit> {
    let mut v: Vec<Uninit> = Vec::with_capacity(n);
    // SAFETY: MaybeUninit<f32> needs no initialisation.
    unsafe { v.set_len(n) };
    v
}

/// The buffer as floats, once every element has been written.
fn assume_written(v: Vec<Uninit>) -> Vec<f32> {
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: every kernel below writes each element of its output exactly once before this is
    // called; MaybeUninit<f32> has the layout of f32; same pointer, length and capacity.
    unsafe { Vec::from_raw_parts(v.as_mut_ptr() as *mut f32, v.len(), v.capacity()) }
}

fn contiguous_f32(t: &FlexTensor) -> Option<FlexTensor> {
    (t.dtype() == DType::F32).then(|| t.to_contiguous())
}

/// (queries Q, keys T) of `[…, Q, T]` scores.
fn score_dims(x: &FlexTensor) -> (usize, usize) {
    let s = x.layout().shape();
    (s[s.len() - 2], s[s.len() - 1])
}

/// Rows per rayon task (whole Q×T blocks, so row indices stay aligned).
fn rows_per_task(q: usize, t: usize) -> usize {
    q * (1 + 4096 / (q * t).max(1))
}

/// Columns query row `r` of a task's chunk may see (0..n).
#[inline]
fn visible(r: usize, q: usize, t: usize) -> usize {
    r % q + (t - q) + 1
}

fn softmax_fwd<const FAST: bool>(x: &FlexTensor) -> FlexTensor {
    let (q, t) = score_dims(x);
    let input: &[f32] = x.storage();
    let mut out = out_buffer(input.len());
    let chunk = rows_per_task(q, t) * t;
    out.par_chunks_mut(chunk)
        .zip(input.par_chunks(chunk))
        .for_each(|(o, i)| {
            vectorized(|| {
                for (r, (orow, irow)) in o.chunks_exact_mut(t).zip(i.chunks_exact(t)).enumerate() {
                    let n = visible(r, q, t);
                    let m = vmax(&irow[..n]);
                    for (ov, iv) in orow[..n].iter_mut().zip(&irow[..n]) {
                        ov.write(ex::<FAST>(iv - m));
                    }
                    // SAFETY: every element of orow[..n] was written in the loop above, and
                    // MaybeUninit<f32> has the layout of f32.
                    let row = unsafe { &mut *(&mut orow[..n] as *mut [Uninit] as *mut [f32]) };
                    let total = if FAST { vsum(row) } else { row.iter().sum() };
                    let inv = 1.0 / total;
                    row.iter_mut().for_each(|v| *v *= inv);
                    orow[n..].iter_mut().for_each(|v| {
                        v.write(0.0);
                    });
                }
            })
        });
    f32_tensor(assume_written(out), x)
}

/// dS = P ⊙ (dP − Σ_j dP_j P_j) on the unmasked part, 0 elsewhere.
fn softmax_bwd(p: &FlexTensor, grad: &FlexTensor) -> FlexTensor {
    let (q, t) = score_dims(p);
    let g = grad.to_contiguous();
    let (pv, gv): (&[f32], &[f32]) = (p.storage(), g.storage());
    let mut out = out_buffer(pv.len());
    let chunk = rows_per_task(q, t) * t;
    out.par_chunks_mut(chunk)
        .zip(pv.par_chunks(chunk).zip(gv.par_chunks(chunk)))
        .for_each(|(o, (pc, gc))| {
            vectorized(|| {
                for (r, ((orow, prow), grow)) in o
                    .chunks_exact_mut(t)
                    .zip(pc.chunks_exact(t))
                    .zip(gc.chunks_exact(t))
                    .enumerate()
                {
                    let n = visible(r, q, t);
                    let dot = vdot(&prow[..n], &grow[..n]);
                    for j in 0..n {
                        orow[j].write(prow[j] * (grow[j] - dot));
                    }
                    orow[n..].iter_mut().for_each(|v| {
                        v.write(0.0);
                    });
                }
            })
        });
    f32_tensor(assume_written(out), p)
}

fn gelu_fwd<const FAST: bool>(x: &FlexTensor) -> FlexTensor {
    map_unary(x, |v| {
        let u = GELU_C * v * (1.0 + GELU_A * v * v);
        v / (1.0 + ex::<FAST>(-u))
    })
}

fn gelu_bwd(x: &FlexTensor, grad: &FlexTensor) -> FlexTensor {
    map_grad(x, grad, |v| {
        let v2 = v * v;
        let u = GELU_C * v * (1.0 + GELU_A * v2);
        let s = 1.0 / (1.0 + vexp(-u));
        s + v * s * (1.0 - s) * GELU_C * (1.0 + 3.0 * GELU_A * v2)
    })
}

fn elu_fwd<const FAST: bool>(x: &FlexTensor) -> FlexTensor {
    map_unary(x, |v| if v > 0.0 { v } else { ex::<FAST>(v) - 1.0 })
}

/// d ELU = 1 where y > 0, else y + 1 (= exp x); from the output y.
fn elu_bwd(y: &FlexTensor, grad: &FlexTensor) -> FlexTensor {
    map_grad(y, grad, |v| if v > 0.0 { 1.0 } else { v + 1.0 })
}

/// An element-wise map of one f32 tensor (row-chunked on rayon, vectorised).
fn map_unary(x: &FlexTensor, f: impl Fn(f32) -> f32 + Sync) -> FlexTensor {
    let input: &[f32] = x.storage();
    let mut out = out_buffer(input.len());
    out.par_chunks_mut(8192)
        .zip(input.par_chunks(8192))
        .for_each(|(o, i)| {
            vectorized(|| {
                for (ov, &v) in o.iter_mut().zip(i) {
                    ov.write(f(v));
                }
            })
        });
    f32_tensor(assume_written(out), x)
}

/// `g ⊙ f(s)` for the saved state s (an op's input or output) and the incoming gradient g.
fn map_grad(y: &FlexTensor, grad: &FlexTensor, f: impl Fn(f32) -> f32 + Sync) -> FlexTensor {
    let g = grad.to_contiguous();
    let (yv, gv): (&[f32], &[f32]) = (y.storage(), g.storage());
    let mut out = out_buffer(yv.len());
    out.par_chunks_mut(8192)
        .zip(yv.par_chunks(8192).zip(gv.par_chunks(8192)))
        .for_each(|(o, (yc, gc))| {
            vectorized(|| {
                for ((ov, &v), &gr) in o.iter_mut().zip(yc).zip(gc) {
                    ov.write(gr * f(v));
                }
            })
        });
    f32_tensor(assume_written(out), y)
}

fn sigmoid_fwd<const FAST: bool>(x: &FlexTensor) -> FlexTensor {
    map_unary(x, |v| 1.0 / (1.0 + ex::<FAST>(-v)))
}

/// tanh x = 2σ(2x) − 1 (saturates to ±1 without overflow), in the operation order of
/// `act::tanh` (so the exact variant gives its values bit for bit).
fn tanh_fwd<const FAST: bool>(x: &FlexTensor) -> FlexTensor {
    map_unary(x, |v| (1.0 / (1.0 + ex::<FAST>(-(v * 2.0)))) * 2.0 - 1.0)
}

#[derive(Debug)]
struct SigmoidOp;

impl Backward<Flex, 1> for SigmoidOp {
    type State = FlexTensor; // the output y: σ' = y(1 − y)
    fn backward(self, ops: Ops<FlexTensor, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
        let y = ops.state;
        unary::<Flex, _>(ops.parents, ops.node, grads, |g| {
            map_grad(&y, &g, |v| v * (1.0 - v))
        });
    }
}

#[derive(Debug)]
struct TanhOp;

impl Backward<Flex, 1> for TanhOp {
    type State = FlexTensor; // the output y: tanh' = 1 − y²
    fn backward(self, ops: Ops<FlexTensor, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
        let y = ops.state;
        unary::<Flex, _>(ops.parents, ops.node, grads, |g| {
            map_grad(&y, &g, |v| 1.0 - v * v)
        });
    }
}

#[derive(Debug)]
struct EluOp;

impl Backward<Flex, 1> for EluOp {
    type State = FlexTensor; // the output y
    fn backward(self, ops: Ops<FlexTensor, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
        let y = ops.state;
        unary::<Flex, _>(ops.parents, ops.node, grads, |g| elu_bwd(&y, &g));
    }
}

#[derive(Debug)]
struct CausalSoftmaxOp;

impl Backward<Flex, 1> for CausalSoftmaxOp {
    type State = FlexTensor; // the output P
    fn backward(self, ops: Ops<FlexTensor, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
        let p = ops.state;
        unary::<Flex, _>(ops.parents, ops.node, grads, |g| softmax_bwd(&p, &g));
    }
}

#[derive(Debug)]
struct GeluOp;

impl Backward<Flex, 1> for GeluOp {
    type State = FlexTensor; // the input x
    fn backward(self, ops: Ops<FlexTensor, 1>, grads: &mut Gradients, _c: &mut Checkpointer) {
        let x = ops.state;
        unary::<Flex, _>(ops.parents, ops.node, grads, |g| gelu_bwd(&x, &g));
    }
}

/// eˣ: the polynomial of `nn::vmath` (`FAST`, training) or libm's (inference).
#[inline(always)]
fn ex<const FAST: bool>(x: f32) -> f32 {
    if FAST {
        vexp(x)
    } else {
        x.exp()
    }
}

/// The forwards of an op: `[tracked, inference]`. A tracked forward (its gradient is wanted:
/// training) runs the polynomial `exp` and lane-parallel sums; an untracked one (evaluation,
/// rollouts) libm's `exp` and plain sums, so that inference gives the values it gave before the
/// kernels were vectorised, and shipped evaluations reproduce bit for bit.
type Forwards = [fn(&FlexTensor) -> FlexTensor; 2];

/// Apply a fused unary op with its backward; `None` when the tensor is not f32 on flex.
// The error hands the input tensor back to the caller's fallback path (a tensor is a handle,
// not a large value to move around).
#[allow(clippy::result_large_err)]
fn apply<const D: usize, O: Backward<Flex, 1, State = FlexTensor>>(
    x: Tensor<D>,
    op: O,
    [fwd, infer]: Forwards,
    state_is_output: bool,
) -> Result<Tensor<D>, Tensor<D>> {
    if let Ok(ad) = x.clone().try_into_primitive::<Autodiff<Flex>>() {
        let ad: AdTensor = ad;
        let Some(inp) = contiguous_f32(ad.primitive()) else {
            return Err(x);
        };
        let out = match op
            .prepare::<NoCheckpointing>([ad.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let y = fwd(&inp);
                let state = if state_is_output { y.clone() } else { inp };
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(infer(&inp)),
        };
        return Ok(Tensor::from_primitive::<Autodiff<Flex>>(out));
    }
    if let Ok(p) = x.clone().try_into_primitive::<Flex>() {
        if let Some(inp) = contiguous_f32(&p) {
            return Ok(Tensor::from_primitive::<Flex>(infer(&inp)));
        }
    }
    Err(x)
}

/// Causally masked softmax over the last axis of `[…, Q, T]`: the scores of the last Q of T
/// tokens against all T (row i, token T − Q + i, keeps columns 0..=T − Q + i; Q = T is the
/// square mask, Q = 1 the final token seeing everything).
pub fn causal_softmax<const D: usize>(scores: Tensor<D>) -> Tensor<D> {
    let dims = scores.dims();
    assert!(
        D >= 2 && dims[D - 2] >= 1 && dims[D - 2] <= dims[D - 1],
        "causal_softmax needs [.., Q, T] scores with 1 ≤ Q ≤ T, got {dims:?}"
    );
    apply(
        scores,
        CausalSoftmaxOp,
        [softmax_fwd::<true>, softmax_fwd::<false>],
        true,
    )
    .unwrap_or_else(|x| {
        let (q, t) = (dims[D - 2], dims[D - 1]);
        let mut m = vec![0.0f32; q * t];
        for i in 0..q {
            for j in t - q + i + 1..t {
                m[i * t + j] = -1.0e9;
            }
        }
        let mut shape = [1usize; D];
        shape[D - 2] = q;
        shape[D - 1] = t;
        let bias: Tensor<D> =
            Tensor::from_data(burn::tensor::TensorData::new(m, shape), &x.device());
        burn::tensor::activation::softmax(x + bias, D - 1)
    })
}

/// ELU (α = 1).
pub fn elu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    apply(x, EluOp, [elu_fwd::<true>, elu_fwd::<false>], true).unwrap_or_else(super::act::elu)
}

/// GELU, tanh form (PyTorch's `approximate="tanh"`).
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    apply(x, GeluOp, [gelu_fwd::<true>, gelu_fwd::<false>], false).unwrap_or_else(super::act::gelu)
}

/// σ(x) = 1 / (1 + e⁻ˣ).
pub fn sigmoid<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    apply(
        x,
        SigmoidOp,
        [sigmoid_fwd::<true>, sigmoid_fwd::<false>],
        true,
    )
    .unwrap_or_else(super::act::sigmoid)
}

/// tanh x.
pub fn tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    apply(x, TanhOp, [tanh_fwd::<true>, tanh_fwd::<false>], true).unwrap_or_else(super::act::tanh)
}
