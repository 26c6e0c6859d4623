//! A multi-layer GRU over a `Vec` of time steps (burn's `nn::Gru` is single-layer and slicing a
//! tracked `[B, T, ·]` tensor per step zero-fills the whole tensor in backward). Per layer the
//! input and hidden projections are each one matmul to 3H, split by `chunk`; gates follow
//! PyTorch: r, z = σ(W_ir x + W_hr h), n = tanh(W_in x + r ⊙ (W_hn h)), h' = (1 − z) ⊙ n + z ⊙ h.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor};

use super::fused::{sigmoid, tanh};

#[derive(Debug, Clone)]
pub struct FusedGruConfig {
    pub input: usize,
    pub hidden: usize,
    pub layers: usize,
}

#[derive(Module, Debug)]
pub struct FusedGru {
    ih: Vec<Linear>,
    hh: Vec<Linear>,
    hidden: usize,
}

impl FusedGruConfig {
    pub fn init(&self, dev: &Device) -> FusedGru {
        let ih = (0..self.layers)
            .map(|l| {
                LinearConfig::new(
                    if l == 0 { self.input } else { self.hidden },
                    3 * self.hidden,
                )
                .init(dev)
            })
            .collect();
        let hh = (0..self.layers)
            .map(|_| LinearConfig::new(self.hidden, 3 * self.hidden).init(dev))
            .collect();
        FusedGru {
            ih,
            hh,
            hidden: self.hidden,
        }
    }
}

impl FusedGru {
    pub fn hidden(&self) -> usize {
        self.hidden
    }
    pub fn layers(&self) -> usize {
        self.ih.len()
    }
    /// Per layer, the input and the hidden projection (each to the 3H gates r, z, n).
    pub fn linears(&self) -> (&[Linear], &[Linear]) {
        (&self.ih, &self.hh)
    }

    /// One step of every layer: `x` [B, In], `h` one [B, H] per layer (updated in place).
    pub fn step(&self, x: Tensor<2>, h: &mut [Tensor<2>]) -> Tensor<2> {
        let mut inp = x;
        for (l, hl) in h.iter_mut().enumerate() {
            let gi = self.ih[l].forward(inp).chunk(3, 1);
            let gh = self.hh[l].forward(hl.clone()).chunk(3, 1);
            let r = sigmoid(gi[0].clone() + gh[0].clone());
            let z = sigmoid(gi[1].clone() + gh[1].clone());
            let n = tanh(gi[2].clone() + r * gh[2].clone());
            let next = n.clone() + z * (hl.clone() - n);
            *hl = next.clone();
            inp = next;
        }
        inp
    }

    /// Run over the steps from a zero state; returns the top layer's hidden state after each
    /// of the last `k` steps (oldest first).
    pub fn forward_tail(&self, steps: Vec<Tensor<2>>, k: usize) -> Vec<Tensor<2>> {
        let (n, b) = (steps.len(), steps[0].dims()[0]);
        let dev = steps[0].device();
        let mut h: Vec<Tensor<2>> = (0..self.layers())
            .map(|_| Tensor::zeros([b, self.hidden], &dev))
            .collect();
        let mut out = Vec::with_capacity(k);
        for (i, x) in steps.into_iter().enumerate() {
            let top = self.step(x, &mut h);
            if i + k >= n {
                out.push(top);
            }
        }
        out
    }
}
