//! Mini-batches of normalised windows: inputs `[B, H, W]` (W the encoding's row width) ending at each t (their rows taken
//! as the normalisation's [`super::dataset::Dilation`] says), targets `[B, F, 6]`
//! starting at t; optionally mirrored (a joint's channels and current negated before the
//! z-score), window by window.

use burn::tensor::{Device, Tensor};

use super::dataset::{Normalization, X_DIM};

/// Per-joint signs of window `i`: bit j of `mirror[i]` set = joint j negated (`None`: all +1).
fn signs(mirror: Option<&[u8]>, i: usize) -> [f64; 6] {
    let m = mirror.map_or(0, |m| m[i]);
    std::array::from_fn(|j| if m >> j & 1 == 1 { -1.0 } else { 1.0 })
}

/// Normalised input windows ending at each `t`.
pub fn windows_tensor(
    x: &[[f64; X_DIM]],
    ts: &[usize],
    h: usize,
    norm: &Normalization,
    dev: &Device,
) -> Tensor<3> {
    windows_tensor_mirrored(x, ts, h, norm, None, dev)
}

/// Normalised input windows ending at each `t`, mirrored by the joint masks `mirror[i]`.
pub fn windows_tensor_mirrored(
    x: &[[f64; X_DIM]],
    ts: &[usize],
    h: usize,
    norm: &Normalization,
    mirror: Option<&[u8]>,
    dev: &Device,
) -> Tensor<3> {
    let w = norm.row_width();
    let mut v = Vec::with_capacity(ts.len() * h * w);
    let mut rows = Vec::with_capacity(h);
    for (i, &t) in ts.iter().enumerate() {
        rows.clear();
        norm.dilation.gather(x, t, h, &mut rows);
        norm.encode_window_signed(&rows, &signs(mirror, i), &mut v);
    }
    crate::nn::tensor3(v, [ts.len(), h, w], dev)
}

/// Normalised targets I[t .. t+F) for each `t`, mirrored by the joint masks `mirror[i]`.
pub fn targets_tensor(
    y: &[[f64; 6]],
    ts: &[usize],
    f: usize,
    norm: &Normalization,
    mirror: Option<&[u8]>,
    dev: &Device,
) -> Tensor<3> {
    targets_tensor_dense(y, ts, f, 1, norm, mirror, dev)
}

/// The targets of dense supervision, `[B·k, F, 6]` window-major: for window `t`, the
/// forecasts I[s .. s+F) of its last `k` tokens s = t − k + 1 ..= t (k = 1: [`targets_tensor`]).
pub fn targets_tensor_dense(
    y: &[[f64; 6]],
    ts: &[usize],
    f: usize,
    k: usize,
    norm: &Normalization,
    mirror: Option<&[u8]>,
    dev: &Device,
) -> Tensor<3> {
    let mut v = Vec::with_capacity(ts.len() * k * f * 6);
    for (i, &t) in ts.iter().enumerate() {
        let sg = signs(mirror, i);
        for s0 in t + 1 - k..=t {
            for s in &y[s0..s0 + f] {
                v.extend((0..6).map(|j| ((sg[j] * s[j] - norm.y_mean[j]) / norm.y_std[j]) as f32));
            }
        }
    }
    crate::nn::tensor3(v, [ts.len() * k, f, 6], dev)
}
