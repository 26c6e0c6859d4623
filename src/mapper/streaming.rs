//! Streaming inference: a frozen mapper fed one x_m at a time at 120 Hz, returning the latest
//! mapped current every `decimation` updates (4: the student's 30 Hz), without allocating.

use super::dataset::X_DIM;
use super::linear::LinearMapper;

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
