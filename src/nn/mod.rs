//! Neural building blocks on burn shared by the mapper, the PPO teachers and the student:
//! branch-free activations (flex runs element-wise ops scalar and single-threaded, so fewer and
//! simpler ops are faster — `docs/NN.md`), a fused multi-layer GRU, host ↔ tensor conversion,
//! weights files and the trainers' one checkpoint type.

mod act;
mod checkpoint;
mod ema;
pub mod fused;
mod gru;
pub mod host;
mod io;
mod panels;
mod parallel;
pub mod vmath;

pub use checkpoint::{Checkpoint, CheckpointError, CheckpointWriter, STATE_FILE};
pub use ema::Ema;
pub use fused::{causal_softmax, elu, gelu, sigmoid, tanh};
pub use gru::{FusedGru, FusedGruConfig};
pub use io::{
    module_finite, read_module, tensor1, tensor2, tensor3, to_vec, write_module_atomic,
    WeightsError,
};
pub use parallel::{mean_grads, parallel_parts};

/// The CPU device (burn's pure-Rust flex backend) and its autodiff twin.
pub fn cpu() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}
pub fn cpu_autodiff() -> burn::tensor::Device {
    burn::tensor::Device::flex().autodiff()
}

/// Linear layers of the given widths after an input of `input` features; returns them and the
/// output width.
pub fn linear_stack(
    input: usize,
    hidden: &[usize],
    dev: &burn::tensor::Device,
) -> (Vec<burn::nn::Linear>, usize) {
    let mut d = input;
    let layers = hidden
        .iter()
        .map(|&h| {
            let l = burn::nn::LinearConfig::new(d, h).init(dev);
            d = h;
            l
        })
        .collect();
    (layers, d)
}
