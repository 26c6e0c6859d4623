//! Running mean / variance of observations (parallel Welford merge), saved with the policy.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunningNorm {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
    /// Normalised values are clipped to ±clip.
    pub clip: f64,
}

impl RunningNorm {
    pub fn new(dim: usize, clip: f64) -> Self {
        RunningNorm {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
            clip,
        }
    }
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merge the statistics of a batch of rows (`[n, dim]`, row-major).
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.dim();
        let n = rows.len() / d;
        if n == 0 {
            return;
        }
        let mut bm = vec![0.0; d];
        for r in rows.chunks_exact(d) {
            for (m, v) in bm.iter_mut().zip(r) {
                *m += *v as f64 / n as f64;
            }
        }
        let mut bv = vec![0.0; d];
        for r in rows.chunks_exact(d) {
            for ((s, v), m) in bv.iter_mut().zip(r).zip(&bm) {
                *s += (*v as f64 - m).powi(2) / n as f64;
            }
        }
        let (na, nb) = (self.count, n as f64);
        let tot = na + nb;
        for k in 0..d {
            let delta = bm[k] - self.mean[k];
            self.mean[k] += delta * nb / tot;
            self.var[k] = (self.var[k] * na + bv[k] * nb + delta * delta * na * nb / tot) / tot;
        }
        self.count = tot;
    }

    /// Normalise rows in place into `out`.
    pub fn apply(&self, rows: &[f32]) -> Vec<f32> {
        let d = self.dim();
        let inv: Vec<f64> = self.var.iter().map(|v| 1.0 / (v + 1e-8).sqrt()).collect();
        rows.chunks_exact(d)
            .flat_map(|r| {
                r.iter()
                    .enumerate()
                    .map(|(k, v)| {
                        ((*v as f64 - self.mean[k]) * inv[k]).clamp(-self.clip, self.clip) as f32
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    pub fn validate(&self) -> Result<(), super::PpoError> {
        if self.mean.len() != self.var.len() {
            return Err(super::PpoError::Invalid(
                "normalizer mean and var differ in length".into(),
            ));
        }
        if self.mean.iter().chain(&self.var).any(|v| !v.is_finite())
            || self.var.iter().any(|v| *v < 0.0)
            || !(self.count > 0.0)
        {
            return Err(super::PpoError::Invalid(
                "normalizer holds non-finite or negative statistics".into(),
            ));
        }
        Ok(())
    }
}
