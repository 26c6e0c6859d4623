//! Streaming inference: a frozen mapper fed one x_m at a time at 120 Hz, returning the latest
//! mapped current every `decimation` updates (4: the student's 30 Hz). The history lives in a
//! preallocated ring; pushes between inferences allocate nothing. Until H samples have arrived
//! the window is padded with the episode's first sample.

use super::dataset::{Normalization, X_DIM};
use super::folder::{MapperModel, ModelSpec};
use super::linear::LinearMapper;
use super::nets::Net;

pub trait StreamingMapper {
    /// Push one sample; `Some(current)` on every `decimation`-th push.
    fn push(&mut self, x: &[f64; X_DIM]) -> Option<[f64; 6]>;
    /// Forget the history (episode start).
    fn reset(&mut self);
}

pub struct StreamingLinear {
    model: LinearMapper,
    decimation: usize,
    count: usize,
}

impl StreamingLinear {
    pub fn new(model: LinearMapper, decimation: usize) -> Self {
        StreamingLinear { model, decimation: decimation.max(1), count: 0 }
    }
}

impl StreamingMapper for StreamingLinear {
    fn push(&mut self, x: &[f64; X_DIM]) -> Option<[f64; 6]> {
        self.count += 1;
        (self.count % self.decimation == 0).then(|| self.model.predict(x))
    }
    fn reset(&mut self) {
        self.count = 0;
    }
}

/// A learned mapper run on its window every `decimation` pushes.
pub struct StreamingNet {
    net: Net,
    norm: Normalization,
    history: usize,
    decimation: usize,
    /// Ring of normalised samples, `history` rows of X_DIM.
    ring: Vec<f32>,
    /// Index of the oldest row.
    head: usize,
    count: usize,
    /// The window handed to the network, oldest first (reused).
    window: Vec<f32>,
    device: burn::tensor::Device,
}

impl StreamingNet {
    pub fn new(net: Net, norm: Normalization, history: usize, decimation: usize) -> Self {
        StreamingNet { net, norm, history, decimation: decimation.max(1), ring: vec![0.0; history * X_DIM], head: 0, count: 0, window: vec![0.0; history * X_DIM], device: crate::nn::cpu() }
    }

    fn infer(&mut self) -> [f64; 6] {
        let h = self.history;
        for r in 0..h {
            let src = (self.head + r) % h;
            self.window[r * X_DIM..(r + 1) * X_DIM].copy_from_slice(&self.ring[src * X_DIM..(src + 1) * X_DIM]);
        }
        let x = crate::nn::tensor3(self.window.clone(), [1, h, X_DIM], &self.device);
        let y = crate::nn::to_vec(self.net.forward(x).narrow(1, 0, 1));
        std::array::from_fn(|j| y[j] as f64 * self.norm.y_std[j] + self.norm.y_mean[j])
    }
}

impl StreamingMapper for StreamingNet {
    fn push(&mut self, x: &[f64; X_DIM]) -> Option<[f64; 6]> {
        let h = self.history;
        let mut row = [0.0f32; X_DIM];
        for c in 0..X_DIM {
            row[c] = self.norm.input(c, x[c]) as f32;
        }
        if self.count == 0 {
            for r in 0..h {
                self.ring[r * X_DIM..(r + 1) * X_DIM].copy_from_slice(&row);
            }
            self.head = 0;
        } else {
            // Overwrite the oldest row; it becomes the newest.
            self.ring[self.head * X_DIM..(self.head + 1) * X_DIM].copy_from_slice(&row);
            self.head = (self.head + 1) % h;
        }
        self.count += 1;
        (self.count % self.decimation == 0).then(|| self.infer())
    }
    fn reset(&mut self) {
        self.count = 0;
    }
}

/// The streaming form of a loaded model.
pub fn streaming(model: MapperModel, decimation: usize) -> Box<dyn StreamingMapper + Send> {
    match (model.spec, model.net) {
        (ModelSpec::Linear { weights, .. }, _) => Box::new(StreamingLinear::new(weights, decimation)),
        (ModelSpec::Learned { history, .. }, Some(net)) => Box::new(StreamingNet::new(net, model.norm, history, decimation)),
        (ModelSpec::Learned { .. }, None) => unreachable!("learned model without its network"),
    }
}
