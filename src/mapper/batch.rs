//! Mini-batches of normalised windows: inputs `[B, H, 30]` ending at each t, targets `[B, F, 6]`
//! starting at t.

use burn::tensor::{Device, Tensor};

use super::dataset::{Normalization, X_DIM};

/// Normalised input windows ending at each `t`.
pub fn windows_tensor(x: &[[f64; X_DIM]], ts: &[usize], h: usize, norm: &Normalization, dev: &Device) -> Tensor<3> {
    let mut v = Vec::with_capacity(ts.len() * h * X_DIM);
    for &t in ts {
        for s in &x[t + 1 - h..=t] {
            v.extend((0..X_DIM).map(|c| norm.input(c, s[c]) as f32));
        }
    }
    crate::nn::tensor3(v, [ts.len(), h, X_DIM], dev)
}

/// Normalised targets I[t .. t+F) for each `t`.
pub fn targets_tensor(y: &[[f64; 6]], ts: &[usize], f: usize, norm: &Normalization, dev: &Device) -> Tensor<3> {
    let mut v = Vec::with_capacity(ts.len() * f * 6);
    for &t in ts {
        for s in &y[t..t + f] {
            v.extend((0..6).map(|j| ((s[j] - norm.y_mean[j]) / norm.y_std[j]) as f32));
        }
    }
    crate::nn::tensor3(v, [ts.len(), f, 6], dev)
}
