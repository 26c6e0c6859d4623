//! Held-out evaluation of mapper models (A): MAE/RMSE on the first forecast step, per joint, and
//! the MAE over the whole horizon; and the paper's Fig. 5-style figure.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::dataset::MapperData;
use super::folder::MapperModel;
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
}

pub fn evaluate(model: &MapperModel, data: &MapperData, stride: usize) -> Metrics {
    let (h, f) = model.windows();
    let wins = data.held_windows(h, f, stride);
    let (mut ae, mut se, mut hz) = ([0.0; 6], [0.0; 6], 0.0);
    let all = model.forecast_batch(&data.x, &wins);
    for (&t, fc) in wins.iter().zip(&all) {
        for j in 0..6 {
            let e = fc[0][j] - data.y[t][j];
            ae[j] += e.abs();
            se[j] += e * e;
        }
        for (k, p) in fc.iter().enumerate() {
            for j in 0..6 {
                hz += (p[j] - data.y[t + k][j]).abs();
            }
        }
    }
    let n = wins.len().max(1) as f64;
    let mae_j: Vec<f64> = ae.iter().map(|v| v / n).collect();
    let rmse_j: Vec<f64> = se.iter().map(|v| (v / n).sqrt()).collect();
    Metrics {
        mae: mae_j.iter().sum::<f64>() / 6.0,
        rmse: (se.iter().sum::<f64>() / (6.0 * n)).sqrt(),
        mae_per_joint: mae_j,
        rmse_per_joint: rmse_j,
        horizon_mae: hz / (n * 6.0 * f as f64),
        windows: wins.len(),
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
    let start = data.train_end + 240;
    let end = (start + (15.0 * data.rate_hz) as usize).min(data.len());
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
