//! Does the recording excite each effect kind enough to identify it, per joint?
//!
//! Each kind needs its own content in the motion: friction needs motion in both directions,
//! a Stribeck curve time at low speeds, viscous friction a spread of speeds, armature
//! acceleration, mass terms and a torque constant a varying gravity load, a current lag fast
//! changes of the torque. What a recording lacks cannot be found in it, and the report says so
//! beside what was found — with the excitation that would supply it (`calm collect-current
//! --excitation fourier|friction-sweeps`).

use serde::Serialize;

use super::features::REST_V;
use super::identify::MIN_GAIN_ABS;
use super::signals::{Signals, Splits};
use crate::robot::{RobotModel, DOF};

/// One (joint, kind) line: the measure, the threshold it needs, and whether it is met.
#[derive(Debug, Clone, Serialize)]
pub struct Excited {
    pub joint: usize,
    /// Whether the joint moves at all (a joint at rest gets a note instead, and nothing is
    /// identified on it).
    pub joint_moves: bool,
    pub kind: &'static str,
    pub measure: &'static str,
    pub value: f64,
    pub needed: f64,
    pub excited: bool,
    /// The excitation that supplies it where it is missing.
    pub remedy: &'static str,
}

/// The thresholds: seconds of motion, reversals, seconds at low speed (0.005–0.05 rad/s), the
/// speed range, RMS acceleration, gravity-torque std as a fraction of the joint's rated
/// torque, and the lag to resolve: a lag τ moves the current by about τ·dI/dt, visible once
/// that stands out of a UR drive's current noise (0.01 A at standstill, docs/ROBOT.md); the
/// regression pools every sample, so the smallest resolvable lag is taken as
/// 0.01 A / (20 · RMS(dI/dt)), with I the simulator's torque over the drive gain. The factor 20
/// was read off two 4 min twin recordings with a 6 ms lag on every joint (seed 3, random and
/// Fourier excitation): the lag was found exactly on the joints where this gives ≤ 6 ms and on
/// none where it gives more. And the lag's own signature, τ·mean|dI/dt|, must reach twice the
/// smallest reduction the selection admits (`identify::MIN_GAIN_ABS`, 0.1 mA — a tenth of a
/// UR drive's resolution): where the current barely changes (the wrists in free space carry
/// a few mA) no lag shows, however clean the signal.
const MOVING_S: f64 = 10.0;
const REVERSALS: f64 = 6.0;
const SLOW_S: f64 = 3.0;
const SPEED_RANGE: f64 = 0.3;
const ACC_RMS: f64 = 0.5;
const GRAVITY_FRACTION: f64 = 0.03;
const LAG_RESOLVED_S: f64 = 0.005;
const CURRENT_NOISE_A: f64 = 0.01;
const POOLING: f64 = 20.0;
const SIGNATURE_OVER_FLOOR: f64 = 2.0;

/// The excitation table of the training split.
pub fn assess(
    sig: &Signals,
    sp: &Splits,
    model: &RobotModel,
    k_drive: &[f64; DOF],
) -> Vec<Excited> {
    let mut out = Vec::new();
    let r = sp.train();
    let dt = sig.dt;
    for j in 0..DOF {
        let joint_moves = sig.moves(j, sp, false);
        let v = &sig.v[j][r.clone()];
        let moving_s = v.iter().filter(|x| x.abs() > REST_V).count() as f64 * dt;
        let slow_s = v
            .iter()
            .filter(|x| (0.005..0.05).contains(&x.abs()))
            .count() as f64
            * dt;
        let mut reversals = 0usize;
        let mut last = 0.0f64;
        for x in v {
            if x.abs() > REST_V {
                if last != 0.0 && x.signum() != last {
                    reversals += 1;
                }
                last = x.signum();
            }
        }
        let vmax = v.iter().map(|x| x.abs()).fold(0.0, f64::max);
        let acc = &sig.acc[j][r.clone()];
        let acc_rms = (acc.iter().map(|a| a * a).sum::<f64>() / acc.len().max(1) as f64).sqrt();
        let g = &sig.gravity[j][r.clone()];
        let g_mean = g.iter().sum::<f64>() / g.len().max(1) as f64;
        let g_std =
            (g.iter().map(|x| (x - g_mean).powi(2)).sum::<f64>() / g.len().max(1) as f64).sqrt();
        let tau_max = model.joints[j].limits.effort;
        // RMS rate of change of the nominal current τ / k_drive.
        let tau = &sig.tau[j][r.clone()];
        let di_rms = (tau
            .windows(2)
            .map(|w| ((w[1] - w[0]) / (dt * k_drive[j])).powi(2))
            .sum::<f64>()
            / tau.len().max(2) as f64)
            .sqrt();
        let di_mean = tau
            .windows(2)
            .map(|w| ((w[1] - w[0]) / (dt * k_drive[j])).abs())
            .sum::<f64>()
            / tau.len().max(2) as f64;
        let min_lag = if di_rms > 0.0 && di_mean > 0.0 {
            (CURRENT_NOISE_A / (POOLING * di_rms))
                .max(SIGNATURE_OVER_FLOOR * MIN_GAIN_ABS / di_mean)
        } else {
            f64::INFINITY
        };
        let mut push = |kind, measure, value: f64, needed: f64, at_least: bool, remedy| {
            out.push(Excited {
                joint: j,
                joint_moves,
                kind,
                measure,
                value,
                needed,
                excited: if at_least {
                    value >= needed
                } else {
                    value <= needed
                },
                remedy,
            })
        };
        push(
            "coulomb",
            "reversals while moving",
            reversals as f64,
            REVERSALS,
            true,
            "friction-sweeps or fourier",
        );
        push(
            "stribeck",
            "seconds at 0.005–0.05 rad/s",
            slow_s,
            SLOW_S,
            true,
            "friction-sweeps",
        );
        push(
            "viscous",
            "peak speed (rad/s)",
            vmax,
            SPEED_RANGE,
            true,
            "friction-sweeps or fourier",
        );
        push(
            "armature",
            "RMS acceleration (rad/s²)",
            acc_rms,
            ACC_RMS,
            true,
            "fourier",
        );
        push(
            "link_mass / payload / torque_constant",
            "gravity-torque std / rated torque",
            g_std / tau_max,
            GRAVITY_FRACTION,
            true,
            "fourier (shoulder and elbow swings)",
        );
        push(
            "current_lag",
            "smallest resolvable lag (s)",
            min_lag,
            LAG_RESOLVED_S,
            false,
            "fourier",
        );
        push(
            "ripple",
            "seconds moving",
            moving_s,
            MOVING_S,
            true,
            "friction-sweeps or fourier",
        );
    }
    out
}
