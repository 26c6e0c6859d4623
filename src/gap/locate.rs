//! Where the gap lies: the residual of the calibrated baseline (per-joint a·τ^sim + c fitted on
//! the training split) by joint and motion regime, its lag, and the motion gap.

use serde::Serialize;
use serde_json::{Map, Value};

use super::linalg::{lstsq, quantile, xcorr_lag};
use super::signals::{Signals, Splits};
use crate::robot::DOF;

pub const REGIMES: [&str; 7] = [
    "standstill",
    "slow",
    "fast",
    "reversal",
    "high_acceleration",
    "high_gravity",
    "contact",
];

#[derive(Debug, Clone, Serialize)]
pub struct JointWhere {
    pub joint: usize,
    pub mae: f64,
    /// This joint's share of the total absolute residual over all joints.
    pub share: f64,
    /// Per regime: MAE, share of the total absolute residual, and sample count. Regimes overlap
    /// (a reversal is also slow), so shares need not add up.
    pub regimes: Map<String, Value>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Where {
    pub per_joint: Vec<JointWhere>,
    /// Lag of the hardware current behind the calibrated prediction (s), from the
    /// cross-correlation peak.
    pub lag_s: [f64; DOF],
    /// Mean |q_hw − q_sim| per joint (rad).
    pub q_mae: [f64; DOF],
    /// The calibrated baseline per joint: current ≈ slope·τ^sim + offset.
    pub calibration: Vec<[f64; 2]>,
}

pub fn locate(sig: &Signals, sp: &Splits, _k: &[f64; DOF]) -> Where {
    let n = sig.n;
    let range = sp.start..n;
    let mut resid: Vec<Vec<f64>> = Vec::new();
    let mut calib = Vec::new();
    let mut lag_s = [0.0; DOF];
    for j in 0..DOF {
        let cols = vec![sig.tau[j].clone(), vec![1.0; n]];
        let th = lstsq(&cols, &sig.y[j], sp.train()).unwrap_or(vec![0.0, 0.0]);
        calib.push([th[0], th[1]]);
        let pred: Vec<f64> = (0..n).map(|k| th[0] * sig.tau[j][k] + th[1]).collect();
        resid.push((0..n).map(|k| sig.y[j][k] - pred[k]).collect());
        // Lag of the changes (first differences): the levels are dominated by slow content whose
        // correlation is flat over a few samples.
        let a: Vec<f64> = range
            .clone()
            .skip(1)
            .map(|k| pred[k] - pred[k - 1])
            .collect();
        let b: Vec<f64> = range
            .clone()
            .skip(1)
            .map(|k| sig.y[j][k] - sig.y[j][k - 1])
            .collect();
        lag_s[j] = xcorr_lag(&a, &b, 12) as f64 * sig.dt;
    }
    let total: f64 = (0..DOF)
        .map(|j| range.clone().map(|k| resid[j][k].abs()).sum::<f64>())
        .sum::<f64>()
        .max(1e-300);
    let mut per_joint = Vec::new();
    for j in 0..DOF {
        let v = &sig.v[j];
        let acc_abs: Vec<f64> = range.clone().map(|k| sig.acc[j][k].abs()).collect();
        let g_abs: Vec<f64> = range.clone().map(|k| sig.gravity[j][k].abs()).collect();
        let acc_hi = quantile(&acc_abs, 0.9);
        let g_hi = quantile(&g_abs, 0.75).max(1e-9);
        // Reversal: within 0.1 s of a sign change of the commanded velocity between motions.
        let cmd = &sig.cmd_qd[j];
        let mut near_rev = vec![false; n];
        let win = (0.1 / sig.dt) as usize;
        let mut last_sign = 0.0;
        for k in 0..n {
            if cmd[k].abs() > 0.02 {
                let s = cmd[k].signum();
                if last_sign != 0.0 && s != last_sign {
                    for m in k.saturating_sub(win)..(k + win).min(n) {
                        near_rev[m] = true;
                    }
                }
                last_sign = s;
            }
        }
        let in_regime = |name: &str, k: usize| -> bool {
            match name {
                "standstill" => v[k].abs() < 0.02,
                "slow" => v[k].abs() >= 0.02 && v[k].abs() < 0.5,
                "fast" => v[k].abs() >= 0.5,
                "reversal" => near_rev[k],
                "high_acceleration" => sig.acc[j][k].abs() > acc_hi && acc_hi > 0.0,
                "high_gravity" => sig.gravity[j][k].abs() > g_hi,
                _ => false, // contact: paired current recordings have none
            }
        };
        let mut regimes = Map::new();
        for name in REGIMES {
            let (mut s, mut c) = (0.0, 0usize);
            for k in range.clone() {
                if in_regime(name, k) {
                    s += resid[j][k].abs();
                    c += 1;
                }
            }
            regimes.insert(
                name.to_string(),
                serde_json::json!({"mae": if c > 0 { Some(s / c as f64) } else { None }, "share": s / total, "samples": c}),
            );
        }
        let sum: f64 = range.clone().map(|k| resid[j][k].abs()).sum();
        per_joint.push(JointWhere {
            joint: j,
            mae: sum / range.len().max(1) as f64,
            share: sum / total,
            regimes,
        });
    }
    let q_mae = std::array::from_fn(|j| {
        range
            .clone()
            .map(|k| (sig.q[j][k] - sig.sim_q[j][k]).abs())
            .sum::<f64>()
            / range.len().max(1) as f64
    });
    Where {
        per_joint,
        lag_s,
        q_mae,
        calibration: calib,
    }
}
