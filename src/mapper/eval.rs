//! Held-out evaluation of mapper models (A): MAE/RMSE on the first forecast step, per joint, and
//! the MAE over the whole horizon; and the paper's Fig. 5-style figure.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::dataset::MapperData;
use super::folder::MapperModel;
use super::kind::Kind;
use super::train::TrainOutcome;

/// Held-out metrics of one model (A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// First-step MAE, mean over joints.
    pub mae: f64,
    /// First-step RMSE over all joints.
    pub rmse: f64,
    pub mae_per_joint: Vec<f64>,
    pub rmse_per_joint: Vec<f64>,
    /// MAE over the whole forecast horizon.
    pub horizon_mae: f64,
    /// Held-out windows evaluated.
    pub windows: usize,
    /// First-step MAE by what the arm was doing (`Motion`): where the error lies. Absent in
    /// metrics written before it existed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub by_motion: Vec<MotionMae>,
    /// First-step MAE per joint by that joint's commanded speed at the window's end
    /// ([`SPEED_EDGES`]): which speeds a model's error comes from. Absent in metrics written
    /// before it existed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub by_speed: Vec<SpeedBandMae>,
}

/// Edges (rad/s) of the commanded-speed bands of [`Metrics::by_speed`]: [0, 0.001),
/// [0.001, 0.05), [0.05, 0.2), [0.2, 0.5), [0.5, ∞).
pub const SPEED_EDGES: [f64; 4] = [STILL_SPEED, 0.05, 0.2, 0.5];

/// The band of a commanded speed `|v|` (index into [`SPEED_EDGES`]'s intervals).
pub fn speed_band(v: f64) -> usize {
    SPEED_EDGES.iter().take_while(|&&e| v.abs() >= e).count()
}

/// First-step MAE (A) of one joint-speed band, per joint: each joint's error is counted in the
/// band its own commanded speed falls in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedBandMae {
    /// Lower edge (rad/s).
    pub from: f64,
    /// Upper edge (rad/s); none for the open top band.
    pub to: Option<f64>,
    /// Windows per joint in the band.
    pub samples_per_joint: Vec<usize>,
    /// Per joint (0 where it has no samples in the band).
    pub mae_per_joint: Vec<f64>,
}

/// What the commanded arm does in a window: moving at its end, pausing (still at its end, but
/// not for the whole history), or holding (still for the whole history, so the window shows
/// nothing of how the arm came to rest).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    Moving,
    Pause,
    Hold,
}

impl Motion {
    pub const ALL: [Motion; 3] = [Motion::Moving, Motion::Pause, Motion::Hold];

    /// The window ending at `t` (inputs `x[t + 1 − h ..= t]`).
    pub fn of(x: &[[f64; super::X_DIM]], t: usize, h: usize) -> Motion {
        let still = |r: &[f64; super::X_DIM]| r[6..12].iter().all(|v| v.abs() < STILL_SPEED);
        if !still(&x[t]) {
            Motion::Moving
        } else if x[t + 1 - h.min(t + 1)..=t].iter().all(still) {
            Motion::Hold
        } else {
            Motion::Pause
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// A commanded joint speed below this (rad/s) on every joint counts as still.
pub const STILL_SPEED: f64 = 1e-3;

/// First-step MAE (A) of the windows of one [`Motion`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionMae {
    pub motion: Motion,
    pub windows: usize,
    /// Mean over joints (0 where there are no such windows).
    pub mae: f64,
    pub mae_per_joint: Vec<f64>,
}

/// Error sums over windows, pooled across recordings before they become [`Metrics`].
#[derive(Debug, Clone, Default)]
struct Sums {
    ae: [f64; 6],
    se: [f64; 6],
    horizon_ae: f64,
    horizon_terms: f64,
    windows: usize,
    /// Per [`Motion`]: absolute first-step errors per joint, and windows.
    motion_ae: [[f64; 6]; 3],
    motion_n: [usize; 3],
    /// Per speed band (`SPEED_EDGES`) and joint: absolute first-step errors and samples.
    speed_ae: [[f64; 6]; SPEED_EDGES.len() + 1],
    speed_n: [[usize; 6]; SPEED_EDGES.len() + 1],
}

impl Sums {
    fn of(model: &MapperModel, data: &MapperData, wins: &[usize]) -> Sums {
        let mut s = Sums::default();
        let all = model.forecast_batch(&data.x, wins);
        let h = model.windows().0;
        for (&t, fc) in wins.iter().zip(&all) {
            let m = Motion::of(&data.x, t, h).index();
            s.motion_n[m] += 1;
            for j in 0..6 {
                let e = fc[0][j] - data.y[t][j];
                s.ae[j] += e.abs();
                s.se[j] += e * e;
                s.motion_ae[m][j] += e.abs();
                let band = speed_band(data.x[t][6 + j]);
                s.speed_ae[band][j] += e.abs();
                s.speed_n[band][j] += 1;
            }
            for (k, p) in fc.iter().enumerate() {
                for j in 0..6 {
                    s.horizon_ae += (p[j] - data.y[t + k][j]).abs();
                }
            }
            s.horizon_terms += 6.0 * fc.len() as f64;
        }
        s.windows = wins.len();
        s
    }

    fn add(&mut self, o: &Sums) {
        for j in 0..6 {
            self.ae[j] += o.ae[j];
            self.se[j] += o.se[j];
        }
        self.horizon_ae += o.horizon_ae;
        self.horizon_terms += o.horizon_terms;
        self.windows += o.windows;
        for m in 0..3 {
            for j in 0..6 {
                self.motion_ae[m][j] += o.motion_ae[m][j];
            }
            self.motion_n[m] += o.motion_n[m];
        }
        for b in 0..self.speed_n.len() {
            for j in 0..6 {
                self.speed_ae[b][j] += o.speed_ae[b][j];
                self.speed_n[b][j] += o.speed_n[b][j];
            }
        }
    }

    fn metrics(&self) -> Metrics {
        let n = self.windows.max(1) as f64;
        let mae_j: Vec<f64> = self.ae.iter().map(|v| v / n).collect();
        let rmse_j: Vec<f64> = self.se.iter().map(|v| (v / n).sqrt()).collect();
        Metrics {
            mae: mae_j.iter().sum::<f64>() / 6.0,
            rmse: (self.se.iter().sum::<f64>() / (6.0 * n)).sqrt(),
            mae_per_joint: mae_j,
            rmse_per_joint: rmse_j,
            horizon_mae: self.horizon_ae / self.horizon_terms.max(1.0),
            windows: self.windows,
            by_motion: Motion::ALL
                .iter()
                .map(|&motion| {
                    let i = motion.index();
                    let n = self.motion_n[i].max(1) as f64;
                    let per: Vec<f64> = self.motion_ae[i].iter().map(|v| v / n).collect();
                    MotionMae {
                        motion,
                        windows: self.motion_n[i],
                        mae: per.iter().sum::<f64>() / 6.0,
                        mae_per_joint: per,
                    }
                })
                .collect(),
            by_speed: (0..self.speed_n.len())
                .map(|b| SpeedBandMae {
                    from: if b == 0 { 0.0 } else { SPEED_EDGES[b - 1] },
                    to: SPEED_EDGES.get(b).copied(),
                    samples_per_joint: self.speed_n[b].to_vec(),
                    mae_per_joint: (0..6)
                        .map(|j| self.speed_ae[b][j] / self.speed_n[b][j].max(1) as f64)
                        .collect(),
                })
                .collect(),
        }
    }
}

/// Metrics of `model` on every `stride`-th held-out window of `data` (all its recordings).
pub fn evaluate(model: &MapperModel, data: &MapperData, stride: usize) -> Metrics {
    let f = model.windows().1;
    Sums::of(model, data, &data.held_windows(model.span(), f, stride)).metrics()
}

/// One recording's evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingEval {
    pub data: String,
    /// Windows evaluated (of the first model).
    pub windows: usize,
    pub models: BTreeMap<String, Metrics>,
    /// Each model's first-step MAE over the linear baseline's (when one was evaluated).
    pub ratio_to_linear: BTreeMap<String, f64>,
}

/// A model over several recordings.
#[derive(Debug, Clone, Serialize)]
pub struct MeanEval {
    /// Mean over recordings of the first-step MAE.
    pub mae: f64,
    /// Mean and largest over recordings of the MAE / linear MAE ratio.
    pub ratio_to_linear: Option<f64>,
    pub max_ratio_to_linear: Option<f64>,
}

/// `eval-mapper`'s report: metrics pooled over all windows (`samples`, `models`), per
/// recording, and the mean over recordings.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub samples: usize,
    pub models: BTreeMap<String, Metrics>,
    pub recordings: Vec<RecordingEval>,
    pub mean: BTreeMap<String, MeanEval>,
    /// The pooled metrics in the models' order (for plots).
    #[serde(skip)]
    pub pooled: Vec<(String, Metrics)>,
}

impl EvalReport {
    /// A plain-text table: MAE per recording and model, the mean, and × linear.
    pub fn table(&self) -> String {
        let names: Vec<&String> = self.pooled.iter().map(|(n, _)| n).collect();
        let w: Vec<usize> = names.iter().map(|n| n.len().max(15)).collect();
        let rw = self
            .recordings
            .iter()
            .map(|r| r.data.len())
            .chain([24])
            .max()
            .unwrap_or(24);
        let mut out = format!("{:<rw$}", "recording (MAE, A)");
        for (n, w) in names.iter().zip(&w) {
            out += &format!(" {n:>w$}");
        }
        out.push('\n');
        let row = |label: &str, cells: Vec<String>| {
            let mut line = format!("{label:<rw$}");
            for (c, w) in cells.iter().zip(&w) {
                line += &format!(" {c:>w$}");
            }
            line + "\n"
        };
        for r in &self.recordings {
            out += &row(
                &r.data,
                names
                    .iter()
                    .map(|n| format!("{:.4}", r.models[*n].mae))
                    .collect(),
            );
        }
        out += &row(
            "mean",
            names
                .iter()
                .map(|n| format!("{:.4}", self.mean[*n].mae))
                .collect(),
        );
        out += &row(
            "mean × linear (worst)",
            names
                .iter()
                .map(|n| {
                    match (
                        self.mean[*n].ratio_to_linear,
                        self.mean[*n].max_ratio_to_linear,
                    ) {
                        (Some(r), Some(x)) => format!("{r:.3} ({x:.3})"),
                        _ => "-".into(),
                    }
                })
                .collect(),
        );
        for motion in Motion::ALL {
            let cell = |m: &Metrics| {
                m.by_motion
                    .iter()
                    .find(|b| b.motion == motion)
                    .map(|b| format!("{:.4} ({})", b.mae, b.windows))
                    .unwrap_or_else(|| "-".into())
            };
            out += &row(
                &format!("all, {motion:?} (windows)").to_lowercase(),
                self.pooled.iter().map(|(_, m)| cell(m)).collect(),
            );
        }
        out
    }
}

/// Every model on every recording of `data` (its held-out parts), named by `names`.
pub fn evaluate_recordings(
    models: &[(String, MapperModel)],
    data: &MapperData,
    names: &[&str],
    stride: usize,
) -> EvalReport {
    // One window set for every model (the longest span and horizon among them), so that the
    // models are compared on the same windows.
    let span = models.iter().map(|(_, m)| m.span()).max().unwrap_or(1);
    let f = models.iter().map(|(_, m)| m.windows().1).max().unwrap_or(1);
    let wins: Vec<Vec<usize>> = (0..data.parts.len())
        .map(|k| data.held_windows_of(k, span, f, stride))
        .collect();
    let sums: Vec<Vec<Sums>> = models
        .iter()
        .map(|(_, m)| wins.iter().map(|w| Sums::of(m, data, w)).collect())
        .collect();
    let linear = models.iter().position(|(_, m)| m.kind() == Kind::Linear);
    let recordings: Vec<RecordingEval> = (0..data.parts.len())
        .map(|k| {
            let ms: BTreeMap<String, Metrics> = models
                .iter()
                .zip(&sums)
                .map(|((n, _), s)| (n.clone(), s[k].metrics()))
                .collect();
            let ratio = linear
                .map(|l| {
                    let lin = sums[l][k].metrics().mae;
                    ms.iter().map(|(n, m)| (n.clone(), m.mae / lin)).collect()
                })
                .unwrap_or_default();
            RecordingEval {
                data: names.get(k).map(|s| s.to_string()).unwrap_or_default(),
                windows: sums.first().map(|s| s[k].windows).unwrap_or(0),
                models: ms,
                ratio_to_linear: ratio,
            }
        })
        .collect();
    let pooled: Vec<(String, Metrics)> = models
        .iter()
        .zip(&sums)
        .map(|((n, _), s)| {
            let mut all = Sums::default();
            for p in s {
                all.add(p);
            }
            (n.clone(), all.metrics())
        })
        .collect();
    let nr = recordings.len().max(1) as f64;
    let mean = models
        .iter()
        .map(|(n, _)| {
            let mae = recordings.iter().map(|r| r.models[n].mae).sum::<f64>() / nr;
            let ratios: Vec<f64> = recordings
                .iter()
                .filter_map(|r| r.ratio_to_linear.get(n).copied())
                .collect();
            let (ratio, worst) = if ratios.is_empty() {
                (None, None)
            } else {
                (
                    Some(ratios.iter().sum::<f64>() / ratios.len() as f64),
                    Some(ratios.iter().copied().fold(f64::MIN, f64::max)),
                )
            };
            (
                n.clone(),
                MeanEval {
                    mae,
                    ratio_to_linear: ratio,
                    max_ratio_to_linear: worst,
                },
            )
        })
        .collect();
    EvalReport {
        samples: pooled.last().map(|(_, m)| m.windows).unwrap_or(0),
        models: pooled.iter().cloned().collect(),
        recordings,
        mean,
        pooled,
    }
}

/// (a) 15 s of simulated effort, measured current and each model's prediction per joint;
/// (b) MAE per joint per model.
pub fn plot(
    models: &[(String, MapperModel)],
    metrics: &[(String, Metrics)],
    data: &MapperData,
    path_a: &Path,
    path_b: &Path,
) -> Result<(), crate::report::PlotError> {
    // 15 s from 2 s into the first recording's held-out part, or later where a model's window
    // reaches further back than that (a whole test recording's part starts at its first sample).
    let part = &data.parts[0];
    let span = models.iter().map(|(_, m)| m.span()).max().unwrap_or(1);
    let first = part.start + span.saturating_sub(1);
    let start = (part.train_end + 240).max(first).min(part.end);
    let end = (start + (15.0 * data.rate_hz) as usize).min(part.end);
    let t: Vec<f64> = (start..end).map(|k| k as f64 / data.rate_hz).collect();
    let k_scale: Vec<f64> = (0..6)
        .map(|j| {
            models
                .iter()
                .find_map(|(_, m)| m.linear_weights().map(|w| w.slope[j]))
                .unwrap_or(1.0)
        })
        .collect();
    let ks: Vec<usize> = (start..end).collect();
    let preds: Vec<Vec<Vec<[f64; 6]>>> = models
        .iter()
        .map(|(_, m)| m.forecast_batch(&data.x, &ks))
        .collect();
    let panels: Vec<crate::report::Panel> = (0..6)
        .map(|j| {
            let mut series = vec![
                (
                    "measured current".to_string(),
                    (start..end).map(|k| data.y[k][j]).collect(),
                ),
                (
                    "simulated effort × slope".to_string(),
                    (start..end)
                        .map(|k| data.x[k][24 + j] * k_scale[j])
                        .collect(),
                ),
            ];
            for ((name, _), p) in models.iter().zip(&preds) {
                series.push((
                    format!("{name} prediction"),
                    p.iter().map(|fc| fc[0][j]).collect(),
                ));
            }
            (crate::robot::joint_label(j), series)
        })
        .collect();
    crate::report::line_panels(
        path_a,
        "Held-out current: measured vs mapper predictions",
        &t,
        &panels,
        "current [A]",
    )?;
    let joints: Vec<String> = (0..6).map(crate::robot::joint_label).collect();
    let series: Vec<(String, Vec<f64>)> = metrics
        .iter()
        .map(|(n, v)| (n.clone(), v.mae_per_joint.clone()))
        .collect();
    crate::report::grouped_bars(
        path_b,
        "Held-out current MAE per joint",
        "MAE [A]",
        &joints,
        &series,
    )
}

/// learning_curve.png: training and held-out loss, and the learning rate, per epoch.
pub fn plot_learning_curve(path: &Path, o: &TrainOutcome) -> Result<(), crate::report::PlotError> {
    if o.curve.len() < 2 {
        return Ok(());
    }
    let t: Vec<f64> = o.curve.iter().map(|c| c.epoch as f64).collect();
    let panels = vec![
        (
            "loss (normalised units)".to_string(),
            vec![
                (
                    "train".to_string(),
                    o.curve.iter().map(|c| c.train_loss).collect(),
                ),
                (
                    "held-out".to_string(),
                    o.curve.iter().map(|c| c.heldout_loss).collect(),
                ),
            ],
        ),
        (
            "learning rate".to_string(),
            vec![("lr".to_string(), o.curve.iter().map(|c| c.lr).collect())],
        ),
    ];
    crate::report::line_panels_x(path, "Mapper training", "epoch", &t, &panels, "loss / lr")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A window is a hold only when its whole history is still, a pause when only its end is,
    /// and any joint's commanded speed above the threshold makes it moving.
    #[test]
    fn motion_of_a_window_reads_the_commanded_speeds_of_its_history() {
        let h = 5;
        let mut x = vec![[0.0; super::super::X_DIM]; 12];
        // Moving until sample 6, then still.
        for r in x.iter_mut().take(7) {
            r[6 + 3] = 0.2;
        }
        assert_eq!(Motion::of(&x, 6, h), Motion::Moving);
        assert_eq!(Motion::of(&x, 7, h), Motion::Pause);
        assert_eq!(Motion::of(&x, 10, h), Motion::Pause, "x[6] is in view");
        assert_eq!(Motion::of(&x, 11, h), Motion::Hold, "x[7..=11] all still");
        x[6][6 + 3] = 0.5 * STILL_SPEED;
        assert_eq!(Motion::of(&x, 10, h), Motion::Hold, "below the threshold");
        // Position and torque channels do not count, only commanded speeds.
        x[11][0] = 1.0;
        x[11][24] = 30.0;
        assert_eq!(Motion::of(&x, 11, h), Motion::Hold);
        x[11][6] = -2.0 * STILL_SPEED;
        assert_eq!(Motion::of(&x, 11, h), Motion::Moving);
        // A window longer than the data so far looks at what there is.
        assert_eq!(Motion::of(&x, 1, h), Motion::Moving);
    }

    /// Speed bands are closed below and open above, by magnitude, with an open top band.
    #[test]
    fn speed_bands_split_at_their_edges_by_magnitude() {
        assert_eq!(speed_band(0.0), 0);
        assert_eq!(speed_band(-0.5 * STILL_SPEED), 0);
        assert_eq!(speed_band(STILL_SPEED), 1);
        assert_eq!(speed_band(-0.049), 1);
        assert_eq!(speed_band(0.05), 2);
        assert_eq!(speed_band(0.3), 3);
        assert_eq!(speed_band(-0.5), 4);
        assert_eq!(speed_band(3.0), SPEED_EDGES.len());
    }
}
