//! Per-joint signals of a paired recording, and the chronological splits.

use crate::record::paired::PairedRecording;
use crate::robot::{Joints, RobotModel, DOF};

/// Split points: fitting [start, fit_end), selection/validation [fit_end, train_end) — both
/// inside the training 80 % — and the held-out last 20 % [train_end, n).
#[derive(Debug, Clone, Copy)]
pub struct Splits {
    pub start: usize,
    pub fit_end: usize,
    pub train_end: usize,
    pub n: usize,
}

impl Splits {
    pub fn new(n: usize, skip: usize) -> Self {
        let train_end = (n as f64 * 0.8) as usize;
        let start = skip.min(train_end / 4);
        let fit_end = start + ((train_end - start) as f64 * 0.75) as usize;
        Splits {
            start,
            fit_end,
            train_end,
            n,
        }
    }
    pub fn fit(&self) -> std::ops::Range<usize> {
        self.start..self.fit_end
    }
    pub fn val(&self) -> std::ops::Range<usize> {
        self.fit_end..self.train_end
    }
    pub fn train(&self) -> std::ops::Range<usize> {
        self.start..self.train_end
    }
    pub fn held(&self) -> std::ops::Range<usize> {
        self.train_end..self.n
    }
}

/// Everything the diagnosis reads, as columns.
pub struct Signals {
    pub dt: f64,
    pub n: usize,
    pub y: [Vec<f64>; DOF],
    pub tau: [Vec<f64>; DOF],
    pub v: [Vec<f64>; DOF],
    pub q: [Vec<f64>; DOF],
    pub acc: [Vec<f64>; DOF],
    pub cmd_q: [Vec<f64>; DOF],
    pub cmd_qd: [Vec<f64>; DOF],
    pub sim_q: [Vec<f64>; DOF],
    pub gravity: [Vec<f64>; DOF],
    pub hw_q_rows: Vec<Joints>,
}

/// Above this peak speed (rad/s) over the training split a joint counts as moving.
pub const MOVING_V: f64 = 0.05;

impl Signals {
    /// Whether joint `j` moves over the training split: its measured speed (`commanded`: false)
    /// or its commanded speed exceeds [`MOVING_V`] somewhere.
    pub fn moves(&self, j: usize, sp: &Splits, commanded: bool) -> bool {
        let v = if commanded {
            &self.cmd_qd[j]
        } else {
            &self.v[j]
        };
        sp.train().map(|k| v[k].abs()).fold(0.0, f64::max) > MOVING_V
    }

    pub fn from(rec: &PairedRecording, model: &RobotModel) -> Self {
        let n = rec.samples.len();
        let dt = 1.0 / rec.info.rate_hz;
        let col = |f: &dyn Fn(&crate::record::paired::PairedSample) -> Joints| -> [Vec<f64>; DOF] {
            std::array::from_fn(|j| rec.samples.iter().map(|s| f(s)[j]).collect())
        };
        let y = col(&|s| s.hw_current);
        let tau = col(&|s| s.sim_tau);
        let v = col(&|s| s.hw_qd);
        let q = col(&|s| s.hw_q);
        let cmd_q = col(&|s| s.cmd_q);
        let cmd_qd = col(&|s| s.cmd_qd);
        let sim_q = col(&|s| s.sim_q);
        let acc = std::array::from_fn(|j| {
            (0..n)
                .map(|k| {
                    let a = v[j][k.saturating_sub(1)];
                    let b = v[j][(k + 1).min(n - 1)];
                    (b - a) / (2.0 * dt)
                })
                .collect()
        });
        let hw_q_rows: Vec<Joints> = rec.samples.iter().map(|s| s.hw_q).collect();
        let g: Vec<Joints> = hw_q_rows
            .iter()
            .map(|q| model.gravity_torque(q, None))
            .collect();
        let gravity = std::array::from_fn(|j| g.iter().map(|r| r[j]).collect());
        Signals {
            dt,
            n,
            y,
            tau,
            v,
            q,
            acc,
            cmd_q,
            cmd_qd,
            sim_q,
            gravity,
            hw_q_rows,
        }
    }
}
