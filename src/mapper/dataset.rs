//! Mapper datasets (docs/CONTRACT.md §4): x_m = [q^cmd, q̇^cmd, q^sim, q̇^sim, τ^sim] ∈ R^30 at 120 Hz and
//! the hardware current; windows of H inputs ending at t with targets I[t .. t+F) (the first
//! forecast step is the current at the window's last input sample); chronological split, first
//! 80 % train, last 20 % held out, no window crossing it; normalisation from the training part.

use super::kind::InvalidModel;
use serde::{Deserialize, Serialize};

use crate::record::paired::PairedRecording;

pub const X_DIM: usize = 30;

/// The most hysteresis widths a window encoding may carry ([`Normalization::hysteresis_widths`]).
pub const MAX_HYSTERESIS: usize = crate::config::MAX_HYSTERESIS_WIDTHS;

/// The velocity channels of x_m: q̇^cmd (6..12) and q̇^sim (18..24).
pub fn is_velocity(c: usize) -> bool {
    (6..12).contains(&c) || (18..24).contains(&c)
}

/// Which past samples a window's H rows are: the newest `recent` are consecutive samples, the
/// older ones `step` samples apart, so H rows reach back [`Dilation::span`] samples at the
/// cost of H. A hold of the arm outlasts a one-second window, and the twin's current in it
/// depends on how the arm came to rest (docs/MAPPER.md, "A longer history"). `step = 1` is
/// the contiguous window, the default and what folders that predate the setting hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dilation {
    /// Consecutive newest rows (≥ 1 when `step` > 1; unused when `step` = 1).
    pub recent: usize,
    /// Samples between the older rows (1 = contiguous).
    pub step: usize,
}

impl Default for Dilation {
    fn default() -> Self {
        Dilation::CONTIGUOUS
    }
}

impl Dilation {
    pub const CONTIGUOUS: Dilation = Dilation { recent: 0, step: 1 };

    pub fn is_contiguous(self) -> bool {
        self.step <= 1
    }

    fn is_contiguous_ref(&self) -> bool {
        self.is_contiguous()
    }

    /// Samples between row `i` of a window (counted from the newest, 0) and its newest row.
    #[inline]
    pub fn lag(self, i: usize) -> usize {
        if self.is_contiguous() || i < self.recent {
            i
        } else {
            i + (i + 1 - self.recent) * (self.step - 1)
        }
    }

    /// The newest rows of an `h`-row window that are consecutive samples (all `h` when
    /// contiguous).
    pub fn consecutive(self, h: usize) -> usize {
        if self.is_contiguous() {
            h
        } else {
            self.recent.min(h)
        }
    }

    /// Samples a window of `h` rows covers, from its oldest row to its newest.
    pub fn span(self, h: usize) -> usize {
        h.checked_sub(1).map_or(0, |i| self.lag(i) + 1)
    }

    /// The `h` rows of the window ending at sample `t` of `x`, oldest first, appended to `out`
    /// (`t + 1 ≥ span(h)`).
    pub fn gather(self, x: &[[f64; X_DIM]], t: usize, h: usize, out: &mut Vec<[f64; X_DIM]>) {
        out.extend((0..h).rev().map(|i| x[t - self.lag(i)]));
    }

    /// A dilation must keep its newest row the latest sample and fit the window.
    pub fn validate(self, h: usize) -> Result<(), InvalidModel> {
        if self.step == 0 {
            return Err(InvalidModel("dilation step must be ≥ 1".into()));
        }
        if !self.is_contiguous() && !(1..=h).contains(&self.recent) {
            return Err(InvalidModel(format!(
                "dilation: {} recent rows do not fit a history of {h} (1..={h})",
                self.recent
            )));
        }
        Ok(())
    }
}

/// How a model's windows are encoded ([`MapperData::normalization_for`]; the fields of
/// [`Normalization`] of the same names).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Encoding {
    /// asinh scale of the velocity channels (rad/s; `None` = plain z-score).
    pub velocity_scale: Option<f64>,
    /// Rows of a window.
    pub history: usize,
    pub relative_positions: bool,
    pub anchor_lag: usize,
    pub dilation: Dilation,
    pub hysteresis_widths: Vec<f64>,
    pub load_channel_velocity: Option<f64>,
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
    /// Which past samples the window's rows are (absent in older folders = contiguous).
    #[serde(default, skip_serializing_if = "Dilation::is_contiguous_ref")]
    pub dilation: Dilation,
    /// Widths (rad) of the play operators run over each window's q^sim rows, oldest first:
    /// after the 30 channels of x_m a row carries, for each width w and joint j (channel
    /// 30 + 6k + j, so a channel still belongs to joint c mod 6), (q_j − y)/(w/2) ∈ [−1, 1],
    /// where y starts at the window's oldest q_j and follows it only once it has moved w/2
    /// away. That is which way the joint last moved, and how far back into a dead band of w
    /// it has come since: the state of a dry friction or a backlash, which stays set through a
    /// hold however long ago the motion was (docs/MAPPER.md, "Hysteresis channels"). A pure
    /// function of the window's rows, so training, evaluation and streaming compute it alike.
    /// Absent in older folders = none (30 channels a row).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hysteresis_widths: Vec<f64>,
    /// Load channels: after the hysteresis channels a row carries, for each joint j (channel
    /// 30 + 6K + j for K hysteresis widths, so it still belongs to joint c mod 6),
    /// tanh(q̇^sim_j / v)·|τ^sim_j| with v this velocity (rad/s): the shape of a dry friction
    /// that grows with the torque the joint carries (a gear's load-dependent friction), a
    /// product of two channels that a network otherwise has to build from sums. Odd in the
    /// joint's motion, as the mirror augmentation needs. Absent (older folders) = none
    /// (docs/MAPPER.md, "Load channels").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_channel_velocity: Option<f64>,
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

    /// The encoding of `dilation`, `hysteresis_widths` and `load_channel_velocity` with zero
    /// means and unit deviations, absolute positions and plain velocities: windows of a
    /// profile's shape where the values do not matter (benchmarks).
    pub fn identity(
        dilation: Dilation,
        hysteresis_widths: Vec<f64>,
        load_channel_velocity: Option<f64>,
    ) -> Normalization {
        let mut n = Normalization {
            velocity_scale: None,
            relative_positions: false,
            anchor_lag: 0,
            dilation,
            hysteresis_widths,
            load_channel_velocity,
            x_mean: vec![],
            x_std: vec![],
            y_mean: vec![0.0; 6],
            y_std: vec![1.0; 6],
        };
        let w = n.row_width();
        (n.x_mean, n.x_std) = (vec![0.0; w], vec![1.0; w]);
        n
    }

    /// Values per encoded window row: x_m's 30 channels plus six per hysteresis width and six
    /// load channels when there are any.
    pub fn row_width(&self) -> usize {
        X_DIM
            + 6 * self.hysteresis_widths.len()
            + 6 * usize::from(self.load_channel_velocity.is_some())
    }

    /// The channels of a window (oldest first) computed from its rows beyond x_m's own, row
    /// by row: `f(row, channel, v)` before the z-score, the hysteresis channels then the load
    /// channels, joint j's negated where `signs[j]` = −1.
    #[inline]
    fn derived(
        &self,
        rows: &[[f64; X_DIM]],
        signs: &[f64; 6],
        mut f: impl FnMut(usize, usize, f64),
    ) {
        self.hysteresis(rows, signs, &mut f);
        if let Some(v) = self.load_channel_velocity {
            let c0 = X_DIM + 6 * self.hysteresis_widths.len();
            for (i, r) in rows.iter().enumerate() {
                for j in 0..6 {
                    f(
                        i,
                        c0 + j,
                        signs[j] * (r[18 + j] / v).tanh() * r[24 + j].abs(),
                    );
                }
            }
        }
    }

    /// The hysteresis channels of a window (oldest first), row by row: `f(row, channel, v)`
    /// for channel 30 + 6k + j with v = signs[j]·(q_j − y)/(w_k/2) before the z-score.
    #[inline]
    fn hysteresis(
        &self,
        rows: &[[f64; X_DIM]],
        signs: &[f64; 6],
        mut f: impl FnMut(usize, usize, f64),
    ) {
        let widths = &self.hysteresis_widths;
        let Some(first) = rows.first() else {
            return;
        };
        let mut y = [[0.0f64; MAX_HYSTERESIS]; 6];
        for (j, yj) in y.iter_mut().enumerate() {
            yj[..widths.len()].fill(first[12 + j]);
        }
        for (i, r) in rows.iter().enumerate() {
            for (k, w) in widths.iter().enumerate() {
                let half = 0.5 * w;
                for j in 0..6 {
                    let q = r[12 + j];
                    let yk = y[j][k].clamp(q - half, q + half);
                    y[j][k] = yk;
                    f(i, X_DIM + 6 * k + j, signs[j] * (q - yk) / half);
                }
            }
        }
    }

    /// One window (oldest first) encoded and z-scored into `out` (appended, rows ×
    /// [`Self::row_width`]): the single input encoding of training, evaluation and streaming.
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
        let (w, start) = (self.row_width(), out.len());
        for r in rows {
            out.extend((0..X_DIM).map(|c| {
                ((signs[c % 6] * self.encode(c, r[c] - refs[c]) - self.x_mean[c]) / self.x_std[c])
                    as f32
            }));
            out.resize(out.len() + w - X_DIM, 0.0);
        }
        let (mean, std) = (&self.x_mean, &self.x_std);
        self.derived(rows, signs, |i, c, v| {
            out[start + i * w + c] = ((v - mean[c]) / std[c]) as f32;
        });
    }

    /// Samples a window of `h` rows covers ([`Dilation::span`]).
    pub fn span(&self, h: usize) -> usize {
        self.dilation.span(h)
    }

    pub fn validate(&self) -> Result<(), InvalidModel> {
        if let Some(s) = self.velocity_scale {
            if !(s > 0.0 && s.is_finite()) {
                return Err(InvalidModel(format!("velocity_scale must be > 0, got {s}")));
            }
        }
        let widths = &self.hysteresis_widths;
        if widths.len() > MAX_HYSTERESIS {
            return Err(InvalidModel(format!(
                "{} hysteresis widths, at most {MAX_HYSTERESIS}",
                widths.len()
            )));
        }
        if let Some(w) = widths.iter().find(|w| !(**w > 0.0 && w.is_finite())) {
            return Err(InvalidModel(format!(
                "hysteresis widths must be > 0, got {w}"
            )));
        }
        if let Some(v) = self.load_channel_velocity {
            if !(v > 0.0 && v.is_finite()) {
                return Err(InvalidModel(format!(
                    "load_channel_velocity must be > 0, got {v}"
                )));
            }
        }
        let width = self.row_width();
        for (name, v, n) in [
            ("x_mean", &self.x_mean, width),
            ("x_std", &self.x_std, width),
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

/// One recording inside a [`MapperData`]: samples `start..end`, of which `start..train_end` may
/// be trained on (and give the normalisation) and `train_end..end` are held out. No window
/// crosses a part's boundaries or its split.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    pub start: usize,
    pub train_end: usize,
    pub end: usize,
}

/// Recordings that cannot be joined into one dataset.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DataError {
    #[error("no recording given")]
    Empty,
    #[error("recording {index} is sampled at {got} Hz, the first at {want} Hz")]
    Rate { index: usize, got: f64, want: f64 },
}

pub struct MapperData {
    pub x: Vec<[f64; X_DIM]>,
    pub y: Vec<[f64; 6]>,
    /// The recordings, in order, each split chronologically.
    pub parts: Vec<Part>,
    pub rate_hz: f64,
}

/// The training fraction of each recording (its first 80 %).
pub const TRAIN_FRACTION: f64 = 0.8;

impl MapperData {
    /// One recording, its first 80 % for training and the last 20 % held out.
    pub fn from_recording(rec: &PairedRecording) -> Self {
        Self::from_recordings(&[rec], TRAIN_FRACTION).expect("one recording")
    }

    /// Recordings joined in order, each split at `train_fraction` (1: train on all of it, 0:
    /// hold all of it out — a test recording).
    pub fn from_recordings(
        recs: &[&PairedRecording],
        train_fraction: f64,
    ) -> Result<Self, DataError> {
        let first = recs.first().ok_or(DataError::Empty)?;
        let rate_hz = first.info.rate_hz;
        let mut data = MapperData {
            x: vec![],
            y: vec![],
            parts: vec![],
            rate_hz,
        };
        for (index, rec) in recs.iter().enumerate() {
            if (rec.info.rate_hz - rate_hz).abs() > 1e-9 {
                return Err(DataError::Rate {
                    index,
                    got: rec.info.rate_hz,
                    want: rate_hz,
                });
            }
            let start = data.x.len();
            data.x.extend(rec.samples.iter().map(|s| {
                let mut v = [0.0; X_DIM];
                for (k, part) in [s.cmd_q, s.cmd_qd, s.sim_q, s.sim_qd, s.sim_tau]
                    .iter()
                    .enumerate()
                {
                    v[6 * k..6 * k + 6].copy_from_slice(part);
                }
                v
            }));
            data.y.extend(rec.samples.iter().map(|s| s.hw_current));
            let n = rec.samples.len();
            data.parts.push(Part {
                start,
                train_end: start + (n as f64 * train_fraction.clamp(0.0, 1.0)) as usize,
                end: start + n,
            });
        }
        Ok(data)
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Samples in the training parts.
    pub fn train_len(&self) -> usize {
        self.parts.iter().map(|p| p.train_end - p.start).sum()
    }

    /// Indices of every training sample, part by part.
    pub fn train_samples(&self) -> impl Iterator<Item = usize> + '_ {
        self.parts.iter().flat_map(|p| p.start..p.train_end)
    }

    /// Window end indices t (inputs from t − span + 1 to t, targets t..t+F) inside a training
    /// part; `span` is the samples a window covers (H for a contiguous one, [`Dilation::span`]).
    pub fn train_windows(&self, span: usize, f: usize, stride: usize) -> Vec<usize> {
        self.windows(span, f, stride, |p| (p.start, p.train_end))
    }

    /// Window end indices entirely inside a held-out part (`span` as for
    /// [`Self::train_windows`]).
    pub fn held_windows(&self, span: usize, f: usize, stride: usize) -> Vec<usize> {
        self.windows(span, f, stride, |p| (p.train_end, p.end))
    }

    /// The held-out windows of part `k` only.
    pub fn held_windows_of(&self, k: usize, span: usize, f: usize, stride: usize) -> Vec<usize> {
        let p = &self.parts[k];
        Self::range_windows(p.train_end, p.end, span, f, stride)
    }

    fn windows(
        &self,
        h: usize,
        f: usize,
        stride: usize,
        range: impl Fn(&Part) -> (usize, usize),
    ) -> Vec<usize> {
        self.parts
            .iter()
            .flat_map(|p| {
                let (a, b) = range(p);
                Self::range_windows(a, b, h, f, stride)
            })
            .collect()
    }

    /// Window ends t with inputs and targets inside `a..b`: t − span + 1 ≥ a and t + F ≤ b.
    fn range_windows(a: usize, b: usize, h: usize, f: usize, stride: usize) -> Vec<usize> {
        let first = a + h.saturating_sub(1);
        let last = b.saturating_sub(f.max(1)); // t + F ≤ b
        if first > last {
            return vec![];
        }
        (first..=last).step_by(stride.max(1)).collect()
    }

    /// Statistics of the training part; velocity channels asinh-encoded with `velocity_scale`
    /// (rad/s) when given; with `relative_window = Some(H)` the position channels are taken
    /// relative to each window's latest q^sim, their statistics over the training windows of H.
    pub fn normalization(
        &self,
        velocity_scale: Option<f64>,
        relative_window: Option<usize>,
    ) -> Normalization {
        self.normalization_for(&Encoding {
            velocity_scale,
            history: relative_window.unwrap_or(1),
            relative_positions: relative_window.is_some(),
            ..Encoding::default()
        })
    }

    /// The statistics of the training part for windows encoded as `e` says: positions
    /// relative to the row `anchor_lag` samples before each window's latest (see
    /// [`Normalization::anchor_lag`]), rows laid out by `dilation`, the hysteresis channels of
    /// `hysteresis_widths`; the statistics of relative positions and of hysteresis channels
    /// are over every 8th training window of `e.history` rows.
    pub fn normalization_for(&self, e: &Encoding) -> Normalization {
        let (velocity_scale, anchor_lag, dilation) = (e.velocity_scale, e.anchor_lag, e.dilation);
        let relative_window = e.relative_positions.then_some(e.history);
        let hysteresis_widths = &e.hysteresis_widths[..];
        let enc = Normalization {
            velocity_scale,
            relative_positions: false,
            anchor_lag,
            dilation,
            hysteresis_widths: hysteresis_widths.to_vec(),
            load_channel_velocity: e.load_channel_velocity,
            x_mean: vec![],
            x_std: vec![],
            y_mean: vec![],
            y_std: vec![],
        };
        let n = self.train_len().max(1) as f64;
        let mut xm = vec![0.0; X_DIM];
        let mut ym = vec![0.0; 6];
        for k in self.train_samples() {
            for c in 0..X_DIM {
                xm[c] += enc.encode(c, self.x[k][c]) / n;
            }
            for j in 0..6 {
                ym[j] += self.y[k][j] / n;
            }
        }
        let mut xs = vec![0.0; X_DIM];
        let mut ys = vec![0.0; 6];
        for k in self.train_samples() {
            for c in 0..X_DIM {
                xs[c] += (enc.encode(c, self.x[k][c]) - xm[c]).powi(2) / n;
            }
            for j in 0..6 {
                ys[j] += (self.y[k][j] - ym[j]).powi(2) / n;
            }
        }
        // The channels a window's own rows decide (positions relative to its anchor, the
        // hysteresis and load channels) take their statistics over the rows of every 8th training
        // window, in one pass.
        let width = enc.row_width();
        let pos = relative_window.map_or(vec![], |_| (0..6).chain(12..18).collect());
        let windowed: Vec<usize> = pos.iter().copied().chain(X_DIM..width).collect();
        if !windowed.is_empty() {
            let h = e.history.max(1);
            let wins = self.train_windows(dilation.span(h), 1, 8);
            let rows = (wins.len() * h).max(1) as f64;
            let rel = Normalization {
                relative_positions: true,
                ..enc.clone()
            };
            let (mut m, mut m2) = (vec![0.0; width], vec![0.0; width]);
            let mut win = Vec::with_capacity(h);
            for &t in &wins {
                win.clear();
                dilation.gather(&self.x, t, h, &mut win);
                let anchor = rel.anchor(&win).expect("h ≥ 1");
                for r in &win {
                    for &c in &pos {
                        let v = r[c] - rel.reference(c, anchor);
                        m[c] += v / rows;
                        m2[c] += v * v / rows;
                    }
                }
                enc.derived(&win, &[1.0; 6], |_, c, v| {
                    m[c] += v / rows;
                    m2[c] += v * v / rows;
                });
            }
            xm.resize(width, 0.0);
            xs.resize(width, 0.0);
            for &c in &windowed {
                xm[c] = m[c];
                xs[c] = (m2[c] - m[c] * m[c]).max(0.0);
            }
        }
        let fix = |v: Vec<f64>| v.into_iter().map(|s| s.sqrt().max(1e-6)).collect();
        Normalization {
            velocity_scale: enc.velocity_scale,
            relative_positions: relative_window.is_some(),
            anchor_lag,
            dilation,
            hysteresis_widths: enc.hysteresis_widths,
            load_channel_velocity: enc.load_channel_velocity,
            x_mean: xm,
            x_std: fix(xs),
            y_mean: ym,
            y_std: fix(ys),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dilation_keeps_its_recent_rows_consecutive_and_spaces_the_rest() {
        let d = Dilation { recent: 3, step: 4 };
        let lags: Vec<usize> = (0..6).map(|i| d.lag(i)).collect();
        assert_eq!(lags, [0, 1, 2, 6, 10, 14]);
        assert_eq!(d.span(6), 15);
        assert_eq!(Dilation::CONTIGUOUS.span(6), 6);
        assert_eq!(Dilation::CONTIGUOUS.lag(5), 5);
        assert_eq!(
            (d.consecutive(6), Dilation::CONTIGUOUS.consecutive(6)),
            (3, 6)
        );
        let x: Vec<[f64; X_DIM]> = (0..20).map(|k| [k as f64; X_DIM]).collect();
        let mut rows = vec![];
        d.gather(&x, 19, 6, &mut rows);
        let firsts: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        assert_eq!(firsts, [5.0, 9.0, 13.0, 17.0, 18.0, 19.0], "oldest first");
        assert!(d.validate(6).is_ok());
        assert!(Dilation { recent: 0, step: 4 }.validate(6).is_err());
        assert!(Dilation { recent: 7, step: 4 }.validate(6).is_err());
        assert!(Dilation { recent: 3, step: 0 }.validate(6).is_err());
        assert!(Dilation::CONTIGUOUS.validate(6).is_ok());
    }
}
