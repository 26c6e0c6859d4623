//! Streaming inference: a frozen mapper fed one x_m at a time at 120 Hz, returning the latest
//! mapped current every `decimation` updates (4: the student's 30 Hz). The samples a window
//! spans live in a preallocated ring and the network runs as a [`FrozenNet`] over scratch sized
//! once: no push allocates, and inference runs on the calling thread. Until the span has
//! arrived the window is padded with the episode's first sample.

use super::dataset::{Normalization, X_DIM};
use super::folder::MapperModel;
use super::frozen::FrozenNet;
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
        StreamingLinear {
            model,
            decimation: decimation.max(1),
            count: 0,
        }
    }
}

impl StreamingMapper for StreamingLinear {
    fn push(&mut self, x: &[f64; X_DIM]) -> Option<[f64; 6]> {
        self.count += 1;
        self.count
            .is_multiple_of(self.decimation)
            .then(|| self.model.predict(x))
    }
    fn reset(&mut self) {
        self.count = 0;
    }
}

/// A learned mapper run on its window every `decimation` pushes.
pub struct StreamingNet {
    net: FrozenNet,
    norm: Normalization,
    history: usize,
    decimation: usize,
    /// Ring of raw samples: the window's span ([`Normalization::span`]), `history` rows for a
    /// contiguous window.
    ring: Vec<[f64; X_DIM]>,
    /// Index of the oldest sample.
    head: usize,
    count: usize,
    /// The window's rows in time order (reused), and encoded for the network (reused).
    ordered: Vec<[f64; X_DIM]>,
    window: Vec<f32>,
}

impl StreamingNet {
    pub fn new(net: Net, norm: Normalization, history: usize, decimation: usize) -> Self {
        let (span, width) = (norm.span(history).max(1), norm.row_width());
        StreamingNet {
            net: net.freeze(history),
            norm,
            history,
            decimation: decimation.max(1),
            ring: vec![[0.0; X_DIM]; span],
            head: 0,
            count: 0,
            ordered: Vec::with_capacity(history),
            window: Vec::with_capacity(history * width),
        }
    }

    fn infer(&mut self) -> [f64; 6] {
        let (h, n) = (self.history, self.ring.len());
        // The newest sample sits just before the oldest; row i from the newest, lag(i) before it.
        let newest = self.head + n - 1;
        self.ordered.clear();
        let d = self.norm.dilation;
        self.ordered
            .extend((0..h).rev().map(|i| self.ring[(newest - d.lag(i)) % n]));
        self.window.clear();
        self.norm.encode_window(&self.ordered, &mut self.window);
        let y = self.net.forward_first(&self.window);
        std::array::from_fn(|j| y[j] as f64 * self.norm.y_std[j] + self.norm.y_mean[j])
    }
}

impl StreamingMapper for StreamingNet {
    fn push(&mut self, x: &[f64; X_DIM]) -> Option<[f64; 6]> {
        let n = self.ring.len();
        if self.count == 0 {
            self.ring.fill(*x);
            self.head = 0;
        } else {
            // Overwrite the oldest sample; it becomes the newest.
            self.ring[self.head] = *x;
            self.head = (self.head + 1) % n;
        }
        self.count += 1;
        self.count
            .is_multiple_of(self.decimation)
            .then(|| self.infer())
    }
    fn reset(&mut self) {
        self.count = 0;
    }
}

/// The streaming form of a loaded model.
pub fn streaming(model: MapperModel, decimation: usize) -> Box<dyn StreamingMapper + Send> {
    match model {
        MapperModel::Linear { weights, .. } => Box::new(StreamingLinear::new(weights, decimation)),
        MapperModel::Learned {
            history, norm, net, ..
        } => Box::new(StreamingNet::new(net, norm, history, decimation)),
    }
}
