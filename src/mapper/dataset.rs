//! Mapper datasets (docs/CONTRACT.md §4): x_m = [q^cmd, q̇^cmd, q^sim, q̇^sim, τ^sim] ∈ R^30 at 120 Hz and
//! the hardware current; windows of H inputs ending at t with targets I[t .. t+F) (the first
//! forecast step is the current at the window's last input sample); chronological split, first
//! 80 % train, last 20 % held out, no window crossing it; normalisation from the training part.

use super::kind::InvalidModel;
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
    /// Position channels (q^cmd 0..6, q^sim 12..18) enter relative to the window's latest
    /// simulated position q^sim_t (so q^cmd_t − q^sim_t is the tracking error and q^sim_t
    /// itself is 0): the window carries the motion, not where on the trajectory it happened
    /// (gravity, the only pose effect, is already in τ^sim). Absent in older folders = absolute.
    #[serde(default)]
    pub relative_positions: bool,
    /// With relative positions: the reference is the row `anchor_lag` samples before the
    /// window's latest (0 = the latest). Dense supervision forecasts from each of the last k
    /// tokens, and a reference after a token would hand it its own future: it trains with
    /// k − 1, and so the deployed model reads its windows (absent in older folders = 0).
    #[serde(default)]
    pub anchor_lag: usize,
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

    /// The reference a window's position channel `c` is taken relative to (0 when absolute),
    /// from the window's anchor row.
    #[inline]
    fn reference(&self, c: usize, anchor: &[f64; X_DIM]) -> f64 {
        match c {
            _ if !self.relative_positions => 0.0,
            0..6 => anchor[12 + c],
            12..18 => anchor[c],
            _ => 0.0,
        }
    }

    /// The anchor row of a window (oldest first): `anchor_lag` rows before the latest, or the
    /// oldest in a shorter window.
    fn anchor<'a>(&self, rows: &'a [[f64; X_DIM]]) -> Option<&'a [f64; X_DIM]> {
        rows.len()
            .checked_sub(1)
            .map(|last| &rows[last.saturating_sub(self.anchor_lag)])
    }

    /// One window (oldest first) encoded and z-scored into `out` (appended, rows × X_DIM):
    /// the single input encoding of training, evaluation and streaming.
    pub fn encode_window(&self, rows: &[[f64; X_DIM]], out: &mut Vec<f32>) {
        self.encode_window_signed(rows, &[1.0; 6], out)
    }

    /// [`Self::encode_window`] with joint j's five channels negated before the z-score where
    /// `signs[j]` = −1 (the mirror augmentation; the encodings are odd). Channel c belongs to
    /// joint c mod 6.
    pub fn encode_window_signed(
        &self,
        rows: &[[f64; X_DIM]],
        signs: &[f64; 6],
        out: &mut Vec<f32>,
    ) {
        let Some(anchor) = self.anchor(rows) else {
            return;
        };
        let refs: [f64; X_DIM] = std::array::from_fn(|c| self.reference(c, anchor));
        for r in rows {
            out.extend((0..X_DIM).map(|c| {
                ((signs[c % 6] * self.encode(c, r[c] - refs[c]) - self.x_mean[c]) / self.x_std[c])
                    as f32
            }));
        }
    }

    pub fn validate(&self) -> Result<(), InvalidModel> {
        if let Some(s) = self.velocity_scale {
            if !(s > 0.0 && s.is_finite()) {
                return Err(InvalidModel(format!("velocity_scale must be > 0, got {s}")));
            }
        }
        for (name, v, n) in [
            ("x_mean", &self.x_mean, X_DIM),
            ("x_std", &self.x_std, X_DIM),
            ("y_mean", &self.y_mean, 6),
            ("y_std", &self.y_std, 6),
        ] {
            if v.len() != n {
                return Err(InvalidModel(format!(
                    "normalization '{name}' has {} values, expected {n}",
                    v.len()
                )));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(InvalidModel(format!(
                    "normalization '{name}' holds a non-finite value"
                )));
            }
        }
        if self.x_std.iter().chain(&self.y_std).any(|s| *s <= 0.0) {
            return Err(InvalidModel("normalization std must be > 0".into()));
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
                for (k, part) in [s.cmd_q, s.cmd_qd, s.sim_q, s.sim_qd, s.sim_tau]
                    .iter()
                    .enumerate()
                {
                    v[6 * k..6 * k + 6].copy_from_slice(part);
                }
                v
            })
            .collect::<Vec<_>>();
        let y = rec.samples.iter().map(|s| s.hw_current).collect();
        let n = rec.samples.len();
        MapperData {
            x,
            y,
            train_end: (n as f64 * 0.8) as usize,
            rate_hz: rec.info.rate_hz,
        }
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Window end indices t (inputs t−H+1..=t, targets t..t+F) inside the training part.
    pub fn train_windows(&self, h: usize, f: usize, stride: usize) -> Vec<usize> {
        (h.saturating_sub(1)..self.train_end.saturating_sub(f.saturating_sub(1)))
            .step_by(stride.max(1))
            .filter(|t| t + f <= self.train_end)
            .collect()
    }

    /// Window end indices entirely inside the held-out part.
    pub fn held_windows(&self, h: usize, f: usize, stride: usize) -> Vec<usize> {
        let start = self.train_end + h - 1;
        (start..self.len().saturating_sub(f - 1))
            .step_by(stride.max(1))
            .collect()
    }

    /// Statistics of the training part; velocity channels asinh-encoded with `velocity_scale`
    /// (rad/s) when given; with `relative_window = Some(H)` the position channels are taken
    /// relative to each window's latest q^sim, their statistics over the training windows of H.
    pub fn normalization(
        &self,
        velocity_scale: Option<f64>,
        relative_window: Option<usize>,
    ) -> Normalization {
        self.normalization_anchored(velocity_scale, relative_window, 0)
    }

    /// [`Self::normalization`] with positions relative to the row `anchor_lag` samples before
    /// each window's latest (see [`Normalization::anchor_lag`]).
    pub fn normalization_anchored(
        &self,
        velocity_scale: Option<f64>,
        relative_window: Option<usize>,
        anchor_lag: usize,
    ) -> Normalization {
        let enc = Normalization {
            velocity_scale,
            relative_positions: false,
            anchor_lag,
            x_mean: vec![],
            x_std: vec![],
            y_mean: vec![],
            y_std: vec![],
        };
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
        if let Some(h) = relative_window {
            // Every 8th training window; each row relative to its window's latest q^sim.
            let wins = self.train_windows(h, 1, 8);
            let rows = (wins.len() * h).max(1) as f64;
            let rel = Normalization {
                relative_positions: true,
                ..enc.clone()
            };
            let pos: Vec<usize> = (0..6).chain(12..18).collect();
            let (mut m, mut m2) = ([0.0; X_DIM], [0.0; X_DIM]);
            for &t in &wins {
                let win = &self.x[t + 1 - h..=t];
                let anchor = rel.anchor(win).expect("h ≥ 1");
                for r in win {
                    for &c in &pos {
                        let v = r[c] - rel.reference(c, anchor);
                        m[c] += v / rows;
                        m2[c] += v * v / rows;
                    }
                }
            }
            for &c in &pos {
                xm[c] = m[c];
                xs[c] = (m2[c] - m[c] * m[c]).max(0.0);
            }
        }
        let fix = |v: Vec<f64>| v.into_iter().map(|s| s.sqrt().max(1e-6)).collect();
        Normalization {
            velocity_scale: enc.velocity_scale,
            relative_positions: relative_window.is_some(),
            anchor_lag,
            x_mean: xm,
            x_std: fix(xs),
            y_mean: ym,
            y_std: fix(ys),
        }
    }
}
