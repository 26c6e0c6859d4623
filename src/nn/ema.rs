//! An exponential moving average of a module's weights (Polyak averaging): after every optimiser
//! step `shadow ← d·shadow + (1 − d)·θ`, with the warm-up `d_t = min(decay, (1 + t)/(10 + t))` so
//! the first steps do not drag the initial weights along. The averaged weights are evaluated,
//! kept as the best and shipped; the raw ones keep training.
//!
//! The shadow is host memory in the module's visiting order (identical for every copy of one
//! architecture), so it works on the autodiff net it follows and on a plain copy it is written
//! into alike.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};

#[derive(Debug, Clone)]
pub struct Ema {
    decay: f64,
    steps: u64,
    shadow: Vec<Vec<f32>>,
}

/// Every float parameter's values, in visiting order.
fn values<M: Module>(module: &M) -> Vec<Vec<f32>> {
    struct Collect(Vec<Vec<f32>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push(super::to_vec(param.val()));
        }
    }
    let mut c = Collect(Vec::new());
    module.visit(&mut c);
    c.0
}

impl Ema {
    /// A shadow starting at `module`'s weights, `steps` updates into the warm-up (0 for a fresh
    /// run; a resumed run passes the count it had reached).
    pub fn new<M: Module>(module: &M, decay: f64, steps: u64) -> Ema {
        Ema {
            decay,
            steps,
            shadow: values(module),
        }
    }

    /// Updates done so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The decay of the next update.
    fn next_decay(&self) -> f64 {
        let t = self.steps as f64;
        self.decay.min((1.0 + t) / (10.0 + t))
    }

    /// One update towards `module`'s current weights (same architecture as the shadow's).
    pub fn update<M: Module>(&mut self, module: &M) {
        let d = self.next_decay() as f32;
        let now = values(module);
        assert_eq!(
            now.len(),
            self.shadow.len(),
            "EMA: module with another parameter count"
        );
        for (s, v) in self.shadow.iter_mut().zip(&now) {
            assert_eq!(s.len(), v.len(), "EMA: parameter of another size");
            for (a, &b) in s.iter_mut().zip(v) {
                *a = d * *a + (1.0 - d) * b;
            }
        }
        self.steps += 1;
    }

    /// `module` with the averaged weights (same ids, device and shapes).
    pub fn apply<M: Module>(&self, module: M) -> M {
        struct Write<'a> {
            shadow: &'a [Vec<f32>],
            i: usize,
        }
        impl ModuleMapper for Write<'_> {
            fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
                let values = self.shadow[self.i].clone();
                self.i += 1;
                param.map(|t| {
                    let (shape, dev) = (t.shape(), t.device());
                    Tensor::from_data(TensorData::new(values, shape), &dev)
                })
            }
        }
        let mut w = Write {
            shadow: &self.shadow,
            i: 0,
        };
        let out = module.map(&mut w);
        assert_eq!(
            w.i,
            self.shadow.len(),
            "EMA: module with another parameter count"
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;

    fn weights(l: &burn::nn::Linear) -> Vec<f32> {
        values(l).concat()
    }

    #[test]
    fn average_follows_the_weights_with_the_warm_up_decay() {
        let dev = crate::nn::cpu();
        let a = LinearConfig::new(3, 2).init(&dev);
        let b = LinearConfig::new(3, 2).init(&dev);
        let mut ema = Ema::new(&a, 0.9, 0);
        // First decay: min(0.9, 1/10) = 0.1.
        ema.update(&b);
        let got = weights(&ema.apply(a.clone()));
        let want: Vec<f32> = weights(&a)
            .iter()
            .zip(weights(&b))
            .map(|(x, y)| 0.1 * x + 0.9 * y)
            .collect();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6, "{g} vs {w}");
        }
        // Far into the run the decay is `decay`, and a constant target is a fixed point.
        let mut late = Ema::new(&b, 0.9, 1_000);
        assert!((late.next_decay() - 0.9).abs() < 1e-12);
        late.update(&b);
        // Up to rounding: 0.9·w + 0.1·w is not always w in f32 (a last-place difference).
        for (g, w) in weights(&late.apply(a.clone())).iter().zip(weights(&b)) {
            assert!((g - w).abs() <= 1e-6 * w.abs().max(1.0), "{g} vs {w}");
        }
        assert_eq!(late.steps(), 1_001);
    }
}
