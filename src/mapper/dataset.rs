//! Mapper datasets (CONTRACT §4): x_m = [q^cmd, q̇^cmd, q^sim, q̇^sim, τ^sim] ∈ R^30 at 120 Hz and
//! the hardware current; windows of H inputs ending at t with targets I[t .. t+F) (the first
//! forecast step is the current at the window's last input sample); chronological split, first
//! 80 % train, last 20 % held out, no window crossing it; normalisation from the training part.

use serde::{Deserialize, Serialize};

use crate::record::paired::PairedRecording;

pub const X_DIM: usize = 30;

/// The velocity channels of x_m: q̇^cmd (6..12) and q̇^sim (18..24).
pub fn is_velocity(c: usize) -> bool {
    (6..12).contains(&c) || (18..24).contains(&c)
}


/// Per-channel mean and standard deviation (from the training split only).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Normalization {
    /// Velocity channels (q̇^cmd, q̇^sim) enter as asinh(q̇ / scale) before the z-score, so the
    /// sign of slow motion — which decides friction — is not squashed to ~0 (rad/s; absent in
    /// folders that predate it = plain z-score).
    #[serde(default)]
    pub velocity_scale: Option<f64>,
    pub x_mean: Vec<f64>,
    pub x_std: Vec<f64>,
    pub y_mean: Vec<f64>,
    pub y_std: Vec<f64>,
}

impl Normalization {
    /// Channel `c` of a raw sample, encoded (before the z-score).
    #[inline]
    pub fn encode(&self, c: usize, v: f64) -> f64 {
        match self.velocity_scale {
            Some(s) if is_velocity(c) => (v / s).asinh(),
            _ => v,
        }
    }

    /// Channel `c` encoded and z-scored.
    #[inline]
    pub fn input(&self, c: usize, v: f64) -> f64 {
        (self.encode(c, v) - self.x_mean[c]) / self.x_std[c]
    }

    pub fn validate(&self) -> Result<(), String> {
        if let Some(s) = self.velocity_scale {
            if !(s > 0.0 && s.is_finite()) {
                return Err(format!("velocity_scale must be > 0, got {s}"));
            }
        }
        for (name, v, n) in [("x_mean", &self.x_mean, X_DIM), ("x_std", &self.x_std, X_DIM), ("y_mean", &self.y_mean, 6), ("y_std", &self.y_std, 6)] {
            if v.len() != n {
                return Err(format!("normalization '{name}' has {} values, expected {n}", v.len()));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(format!("normalization '{name}' holds a non-finite value"));
            }
        }
        if self.x_std.iter().chain(&self.y_std).any(|s| *s <= 0.0) {
            return Err("normalization std must be > 0".into());
        }
        Ok(())
    }
}

pub struct MapperData {
    pub x: Vec<[f64; X_DIM]>,
    pub y: Vec<[f64; 6]>,
    pub train_end: usize,
    pub rate_hz: f64,
}

impl MapperData {
    pub fn from_recording(rec: &PairedRecording) -> Self {
        let x = rec
            .samples
            .iter()
            .map(|s| {
                let mut v = [0.0; X_DIM];
                for j in 0..6 {
                    v[j] = s.cmd_q[j];
                    v[6 + j] = s.cmd_qd[j];
                    v[12 + j] = s.sim_q[j];
                    v[18 + j] = s.sim_qd[j];
                    v[24 + j] = s.sim_tau[j];
                }
                v
            })
            .collect::<Vec<_>>();
        let y = rec.samples.iter().map(|s| s.hw_current).collect();
        let n = rec.samples.len();
        MapperData { x, y, train_end: (n as f64 * 0.8) as usize, rate_hz: rec.info.rate_hz }
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Window end indices t (inputs t−H+1..=t, targets t..t+F) inside the training part.
    pub fn train_windows(&self, h: usize, f: usize, stride: usize) -> Vec<usize> {
        (h.saturating_sub(1)..self.train_end.saturating_sub(f.saturating_sub(1))).step_by(stride.max(1)).filter(|t| t + f <= self.train_end).collect()
    }

    /// Window end indices entirely inside the held-out part.
    pub fn held_windows(&self, h: usize, f: usize, stride: usize) -> Vec<usize> {
        let start = self.train_end + h - 1;
        (start..self.len().saturating_sub(f - 1)).step_by(stride.max(1)).collect()
    }

    /// Statistics of the training part; velocity channels asinh-encoded with `velocity_scale`
    /// (rad/s) when given.
    pub fn normalization(&self, velocity_scale: Option<f64>) -> Normalization {
        let enc = Normalization { velocity_scale, x_mean: vec![], x_std: vec![], y_mean: vec![], y_std: vec![] };
        let n = self.train_end.max(1) as f64;
        let mut xm = vec![0.0; X_DIM];
        let mut ym = vec![0.0; 6];
        for k in 0..self.train_end {
            for c in 0..X_DIM {
                xm[c] += enc.encode(c, self.x[k][c]) / n;
            }
            for j in 0..6 {
                ym[j] += self.y[k][j] / n;
            }
        }
        let mut xs = vec![0.0; X_DIM];
        let mut ys = vec![0.0; 6];
        for k in 0..self.train_end {
            for c in 0..X_DIM {
                xs[c] += (enc.encode(c, self.x[k][c]) - xm[c]).powi(2) / n;
            }
            for j in 0..6 {
                ys[j] += (self.y[k][j] - ym[j]).powi(2) / n;
            }
        }
        let fix = |v: Vec<f64>| v.into_iter().map(|s| s.sqrt().max(1e-6)).collect();
        Normalization { velocity_scale: enc.velocity_scale, x_mean: xm, x_std: fix(xs), y_mean: ym, y_std: fix(ys) }
    }
}
