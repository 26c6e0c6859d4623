//! The position loop of the recording, and the kinematic replay used where it is not the
//! simulator's.
//!
//! Every effect the twin models makes the arm follow its command *less* closely than the
//! nominal simulator's PD (a delay, backlash, softer gains, friction). A recording whose joints
//! track the command markedly *closer* than the simulator does (a real UR's position loop is
//! far stiffer than the PD the policies train with) has a controller outside what the twin can
//! reproduce: re-simulating its commands gives the simulator's looser motion and the torques of
//! that motion, not the recording's. For such a recording the diagnosis fits the current
//! against the inverse dynamics of the *measured* motion, and the re-simulated twin replays
//! that motion kinematically: the twin's rigid-body model (link masses, payload), its armature
//! and viscous terms, dry friction and ripple give the drive torque, and the torque constant and
//! current lag turn it into current. The nominal simulator's PD stays as it is for training.

use serde::Serialize;

use super::features::{REST_V, SIGN_V};
use super::signals::{Signals, Splits};
use crate::actuator::models::{ripple, stribeck_magnitude, FirstOrderLag};
use crate::actuator::Effects;
use crate::config::Config;
use crate::robot::{Joints, RobotModel, DOF};
use crate::twin::{resolve, twin_config, twin_model};

/// The recording tracks its command this many times closer than the simulator (RMS over the
/// moving joints of the training split) before its position loop counts as not the simulator's.
/// Tracking error scales about as 1/kp; a loop up to ~5× stiffer is still a `controller_gains`
/// effect the twin can run (the explicit kp at 120 Hz stays stable there: ω·dt ≈ 1.4 on a big
/// joint), a stiffer one is not (a real UR3e's shoulder: ~20×).
pub const TIGHTER_FACTOR: f64 = 5.0;

/// The `controller_gains` kp scales the twin re-simulates: up to [`TIGHTER_FACTOR`] stiffer (and
/// down to a fifth). Beyond it the loop is replayed kinematically.
pub const KP_SCALE: [f64; 2] = [0.2, TIGHTER_FACTOR];

/// How the recording's position loop compares with the simulator's.
#[derive(Debug, Clone, Serialize)]
pub struct PositionLoop {
    /// RMS of command − position over the moving joints, training split (rad).
    pub sim_tracking_rms: f64,
    pub hw_tracking_rms: f64,
    /// sim / hw: above [`TIGHTER_FACTOR`] the recording's loop is stiffer than the simulator's.
    pub tighter_by: f64,
    /// The current was fitted against the measured motion's inverse dynamics and the twin
    /// replays the measured motion (true), or the simulator's PD re-simulates the commands.
    pub kinematic_replay: bool,
}

/// Compare the tracking of the recording and of the simulator on the moving joints.
pub fn position_loop(sig: &Signals, sp: &Splits, moving: &[bool; DOF]) -> PositionLoop {
    let (mut se_sim, mut se_hw, mut n) = (0.0, 0.0, 0usize);
    for j in (0..DOF).filter(|&j| moving[j]) {
        for k in sp.train() {
            se_sim += (sig.cmd_q[j][k] - sig.sim_q[j][k]).powi(2);
            se_hw += (sig.cmd_q[j][k] - sig.q[j][k]).powi(2);
            n += 1;
        }
    }
    let (sim, hw) = if n > 0 {
        ((se_sim / n as f64).sqrt(), (se_hw / n as f64).sqrt())
    } else {
        (0.0, 0.0)
    };
    let tighter_by = if hw > 0.0 { sim / hw } else { f64::INFINITY };
    PositionLoop {
        sim_tracking_rms: sim,
        hw_tracking_rms: hw,
        tighter_by: if n > 0 { tighter_by } else { 1.0 },
        kinematic_replay: n > 0 && tighter_by > TIGHTER_FACTOR,
    }
}

/// The nominal drive torque of the measured motion: the rigid-body inverse dynamics of the
/// recorded q, q̇, q̈ plus the simulator's armature and passive damping (what τ^sim would be if
/// the simulator moved exactly as the recording did).
pub fn measured_motion_torque(sig: &Signals, model: &RobotModel, cfg: &Config) -> [Vec<f64>; DOF] {
    let mut out: [Vec<f64>; DOF] = std::array::from_fn(|_| vec![0.0; sig.n]);
    for k in 0..sig.n {
        let (q, qd, qdd) = motion_at(sig, k);
        let tau = model.inverse_dynamics(&q, &qd, &qdd, None);
        for j in 0..DOF {
            out[j][k] = tau[j] + cfg.sim.armature[j] * qdd[j] + cfg.sim.joint_damping[j] * qd[j];
        }
    }
    out
}

fn motion_at(sig: &Signals, k: usize) -> (Joints, Joints, Joints) {
    (
        std::array::from_fn(|j| sig.q[j][k]),
        std::array::from_fn(|j| sig.v[j][k]),
        std::array::from_fn(|j| sig.acc[j][k]),
    )
}

/// The current of the twin with `fx` replaying the measured motion of `sig` (A per sample):
/// drive torque = inverse dynamics of the twin's bodies + its armature and damping + viscous +
/// dry friction (Coulomb, Stribeck, load; the sign of the motion, held while the joint rests)
/// − ripple; current = the drive torque through k_drive × torque-constant scale and the current
/// lag. A command delay and the motion effects (backlash, gains) do not enter: the motion is
/// the measured one.
pub fn replay_current(
    sig: &Signals,
    base: &RobotModel,
    cfg: &Config,
    fx: &Effects,
    k_drive: &Joints,
) -> Vec<Joints> {
    let model = twin_model(base, fx);
    let tcfg = twin_config(cfg, fx);
    let r = resolve(fx);
    let mut lags: Vec<FirstOrderLag> = (0..DOF)
        .map(|j| FirstOrderLag::new(r.lag[j], sig.dt))
        .collect();
    let mut latched = [0.0f64; DOF];
    let mut out = Vec::with_capacity(sig.n);
    for k in 0..sig.n {
        let (q, qd, qdd) = motion_at(sig, k);
        let rigid = model.inverse_dynamics(&q, &qd, &qdd, None);
        let mut cur = [0.0; DOF];
        for j in 0..DOF {
            let body = rigid[j] + tcfg.sim.armature[j] * qdd[j] + tcfg.sim.joint_damping[j] * qd[j];
            let sgn = if qd[j].abs() > REST_V {
                latched[j] = qd[j].signum();
                (qd[j] / SIGN_V).tanh()
            } else {
                latched[j]
            };
            let strib = r.stribeck[j]
                .map(|(st, sc, sv)| stribeck_magnitude(qd[j], st, sc, sv))
                .unwrap_or(0.0);
            let dry = (r.coulomb[j] + strib + r.load[j] * body.abs()) * sgn;
            let drive = body + dry - ripple(q[j], r.ripple[j].0, r.ripple[j].1);
            cur[j] = lags[j].update(drive / (k_drive[j] * r.kt_scale[j]));
        }
        out.push(cur);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuator::drive_gains;
    use crate::collect::replay_config;
    use crate::hardware::{Hardware, JointCommand};
    use crate::record::paired::{PairedInfo, PairedRecording, PairedSample};
    use crate::robot::ModelName;
    use crate::twin::Twin;

    /// A robot whose position loop tracks its command exactly (far stiffer than the
    /// simulator's PD) swinging its shoulder, with Coulomb friction and a torque-constant error
    /// there: its current is the kinematic model of the measured motion.
    fn stiff_robot_recording(fx: &Effects) -> PairedRecording {
        let cfg = crate::config::Config::profile("quick").unwrap();
        let model = ModelName::Ur7e;
        let h = std::f64::consts::FRAC_PI_2;
        let home = [0.0, -1.2, 1.2, -h, -h, 0.0];
        let replay = replay_config(&cfg, model, home);
        let rate = cfg.sim.physics_hz;
        let n = (40.0 * rate) as usize;
        let mut sim = Twin::new(&replay, Effects::none(), 0).unwrap();
        let mut samples = Vec::with_capacity(n);
        for i in 0..n {
            let t = i as f64 / rate;
            // Shoulder and elbow swing with two frequencies; the rest hold.
            let (a1, w1, a2, w2) = (0.6, 0.9, 0.3, 1.7);
            let mut q = home;
            let mut qd = [0.0; DOF];
            q[1] += a1 * (w1 * t).sin();
            qd[1] = a1 * w1 * (w1 * t).cos();
            q[2] += a2 * (w2 * t).sin();
            qd[2] = a2 * w2 * (w2 * t).cos();
            let st = sim.exchange(&JointCommand { q, qd }).unwrap();
            // The robot follows to 0.05 mrad.
            let wobble = 5e-5 * (37.0 * t).sin();
            samples.push(PairedSample {
                t,
                cmd_q: q,
                cmd_qd: qd,
                sim_q: st.q,
                sim_qd: st.qd,
                sim_tau: *sim.world().tau(),
                hw_q: q.map(|v| v + wobble),
                hw_qd: qd,
                hw_current: [0.0; DOF],
            });
        }
        let mut rec = PairedRecording {
            info: PairedInfo {
                model: "ur7e".into(),
                hardware: "robot".into(),
                rate_hz: rate,
                k_drive: drive_gains(model),
                effects_toml: String::new(),
                seed: 0,
                source: "test: stiff position loop".into(),
                excitation: "robot".into(),
            },
            samples,
        };
        let base = RobotModel::builtin(model);
        let sig = Signals::from(&rec, &base);
        let cur = replay_current(&sig, &base, &replay, fx, &rec.info.k_drive);
        for (s, c) in rec.samples.iter_mut().zip(cur) {
            s.hw_current = c;
        }
        rec
    }

    #[test]
    fn a_stiffer_loop_is_replayed_kinematically_and_its_joint_effects_found() {
        let truth = Effects::parse(
            "[[effect]]\nkind = \"coulomb\"\njoints = [1]\ntorque = [4.0]\n\n\
             [[effect]]\nkind = \"torque_constant\"\njoints = [1]\nscale = [0.9]\n",
            "<test>",
        )
        .unwrap();
        let rec = stiff_robot_recording(&truth);
        let cfg = crate::config::Config::profile("quick").unwrap();
        let d = super::super::diagnose(&rec, &cfg).unwrap();
        assert!(d.position_loop.kinematic_replay, "{:?}", d.position_loop);
        assert!(d.position_loop.tighter_by > TIGHTER_FACTOR);
        let coulomb = d
            .effects
            .iter()
            .find(|e| e.kind == "coulomb" && e.joints.contains(&1))
            .unwrap_or_else(|| panic!("no Coulomb on the shoulder: {:?}", d.effects));
        let i = coulomb.joints.iter().position(|&j| j == 1).unwrap();
        let torque = coulomb.params["torque"][i].as_f64().unwrap();
        assert!((torque - 4.0).abs() < 0.4, "Coulomb {torque} N·m, true 4.0");
        // The kinematic re-simulation reproduces the current far better than the calibrated
        // simulator torque, and no motion error is claimed for a replayed motion.
        let s = &d.shrink;
        assert!(
            s.resim_current_mae_after < 0.3 * s.current_mae_before,
            "re-sim {} vs calibrated {}",
            s.resim_current_mae_after,
            s.current_mae_before
        );
        assert!(s.q_mae_after.is_nan());
    }
}
