//! The position loop of the recording, and the model-based servo the twin re-simulates it with
//! where it is not the simulator's PD.
//!
//! Every joint effect the twin models makes the arm follow its command *less* closely than the
//! nominal simulator's PD (a delay, backlash, softer gains, friction). A recording whose joints
//! track the command markedly *closer* than the simulator does has another kind of position
//! loop: a real UR's servo adds the model torque of the commanded motion to its feedback, so
//! its feedback only corrects what the model misses (a real UR3e's shoulder: 0.4 mrad RMS at
//! 1.5 rad/s, ~20× closer than the PD; a 20× stiffer PD would not be stable at 120 Hz). For
//! such a recording:
//! - the current is fitted against the torque of the nominal simulator run with such a servo
//!   (`gap::diagnose`), which is what a loop that tracks this closely applies;
//! - the re-simulated twin runs the recorded commands through the twin's `feedforward` servo
//!   (`twin::TwinActuation`: the PD tracks the commanded trajectory and the drive adds the model
//!   torque of the commanded motion) with the identified joint effects, so its motion is
//!   *simulated* and compared with the recording's;
//! - the servo's one parameter, the share of the model torque it feeds forward, is identified
//!   from the motion channel ([`fit_feedforward`]): the scale whose re-simulated motion is
//!   closest to the recording's on the training split.
//!
//! The nominal simulator's own PD stays as it is for training.

use serde::Serialize;

use super::signals::{Signals, Splits};
use crate::robot::{Joints, DOF};

/// The recording tracks its command this many times closer than the simulator (RMS over the
/// moving joints of the training split) before its position loop counts as not the simulator's.
/// Tracking error scales about as 1/kp; a loop up to ~5× stiffer is still a `controller_gains`
/// effect the twin can run (the explicit kp at 120 Hz stays stable there: ω·dt ≈ 1.4 on a big
/// joint), a stiffer one is not (a real UR3e's shoulder: ~20×).
pub const TIGHTER_FACTOR: f64 = 5.0;

/// The `controller_gains` kp scales the twin re-simulates: up to [`TIGHTER_FACTOR`] stiffer (and
/// down to a fifth). Beyond it the loop is a model-based servo (`feedforward`).
pub const KP_SCALE: [f64; 2] = [0.2, TIGHTER_FACTOR];

/// The `feedforward` scales the servo is identified over (and their plausible range): a servo
/// feeds forward about its whole model torque; a half or one and a half would be a model
/// error the joint effects should carry instead.
pub const FF_SCALE: [f64; 2] = [0.5, 1.5];

/// Golden-section steps of [`fit_feedforward`]: the bracket shrinks to 0.618⁹ ≈ 1.3 % of
/// [`FF_SCALE`], a scale to ±0.007.
const FF_STEPS: usize = 9;

/// How the recording's position loop compares with the simulator's.
#[derive(Debug, Clone, Serialize)]
pub struct PositionLoop {
    /// RMS of command − position over the moving joints, training split (rad).
    pub sim_tracking_rms: f64,
    pub hw_tracking_rms: f64,
    /// sim / hw: above [`TIGHTER_FACTOR`] the recording's loop is stiffer than the simulator's.
    pub tighter_by: f64,
    /// The loop tracks more than [`TIGHTER_FACTOR`] closer than the simulator's PD: the current
    /// was fitted against the torque of the nominal simulator with a model-based servo and the
    /// twin re-simulates the commands through that servo (true), or through the simulator's PD
    /// (false).
    pub servo: bool,
    /// The delay (s) of the command that the recording's motion follows most closely
    /// ([`best_delay`]), and the RMS left with the recording's and the simulator's own best
    /// delays (rad).
    pub motion_delay: f64,
    pub sim_delayed_rms: f64,
    pub hw_delayed_rms: f64,
    /// A servo's command delay (s): [`Self::motion_delay`] where it is at least
    /// [`SERVO_DELAY_MIN`]; re-simulated as a `delay` on every joint.
    pub command_delay: Option<f64>,
    /// The servo's identified feed-forward scale ([`fit_feedforward`]; `None` without a servo).
    pub feedforward_scale: Option<f64>,
    /// RMS of recording − re-simulated motion over the moving joints, training split, with
    /// that scale (rad; `None` without a servo).
    pub servo_tracking_rms: Option<f64>,
}

/// Compare the tracking of the recording and of the simulator on the moving joints.
///
/// A servo behind a command delay (an interface's latency) trails its command by the delay and
/// still follows the *delayed* command closely; a PD behind the same delay does not. So the
/// loop is a servo when the recording tracks its command more than [`TIGHTER_FACTOR`] closer
/// than the simulator, or when, each compared with the command delayed by its own best-fitting
/// delay ([`best_delay`]), it does and its delay is at least [`SERVO_DELAY_MIN`] (which is then
/// the servo's command delay).
pub fn position_loop(sig: &Signals, sp: &Splits, moving: &[bool; DOF]) -> PositionLoop {
    let sim = delayed_rms(sig, sp, moving, &sig.sim_q, 0.0);
    let hw = delayed_rms(sig, sp, moving, &sig.q, 0.0);
    let any = moving.iter().any(|&m| m);
    let tighter_by = if !any {
        1.0
    } else if hw > 0.0 {
        sim / hw
    } else {
        f64::INFINITY
    };
    let (_, sim_d) = best_delay(sig, sp, moving, &sig.sim_q);
    let (d_hw, hw_d) = best_delay(sig, sp, moving, &sig.q);
    let tighter_delayed = if hw_d > 0.0 {
        sim_d / hw_d
    } else {
        f64::INFINITY
    };
    let delayed_servo = any && d_hw >= SERVO_DELAY_MIN && tighter_delayed > TIGHTER_FACTOR;
    let servo = any && tighter_by > TIGHTER_FACTOR || delayed_servo;
    PositionLoop {
        sim_tracking_rms: sim,
        hw_tracking_rms: hw,
        tighter_by,
        motion_delay: d_hw,
        sim_delayed_rms: sim_d,
        hw_delayed_rms: hw_d,
        servo,
        command_delay: (servo && d_hw >= SERVO_DELAY_MIN).then_some(d_hw),
        feedforward_scale: None,
        servo_tracking_rms: None,
    }
}

/// A servo's motion that trails its command by less than this (s) has no command delay: the
/// trail is its own tracking lag (a real UR3e's: ~0.5 ms at 1.5 rad/s). One 500 Hz controller
/// cycle.
pub const SERVO_DELAY_MIN: f64 = 0.002;

/// The longest command delay [`best_delay`] searches (s), and its step (samples).
const DELAY_SEARCH_S: f64 = 0.05;
const DELAY_STEP: f64 = 0.1;

/// RMS over the moving joints' training split of `q` − the command delayed by `d` samples.
fn delayed_rms(
    sig: &Signals,
    sp: &Splits,
    moving: &[bool; DOF],
    q: &[Vec<f64>; DOF],
    d: f64,
) -> f64 {
    let (mut se, mut n) = (0.0, 0usize);
    for j in (0..DOF).filter(|&j| moving[j]) {
        let cmd = if d > 0.0 {
            super::linalg::shift(&sig.cmd_q[j], d)
        } else {
            sig.cmd_q[j].clone()
        };
        for k in sp.train() {
            se += (cmd[k] - q[j][k]).powi(2);
            n += 1;
        }
    }
    if n > 0 {
        (se / n as f64).sqrt()
    } else {
        0.0
    }
}

/// The delay (s, 0–[`DELAY_SEARCH_S`] in steps of a tenth of a sample) of the command that `q`
/// follows most closely over the moving joints, and the RMS left at it.
pub fn best_delay(
    sig: &Signals,
    sp: &Splits,
    moving: &[bool; DOF],
    q: &[Vec<f64>; DOF],
) -> (f64, f64) {
    let steps = (DELAY_SEARCH_S / sig.dt / DELAY_STEP).round() as usize;
    (0..=steps)
        .map(|i| {
            let d = i as f64 * DELAY_STEP;
            (d * sig.dt, delayed_rms(sig, sp, moving, q, d))
        })
        .fold(
            (0.0, f64::INFINITY),
            |best, c| if c.1 < best.1 { c } else { best },
        )
}

/// RMS of the recording's motion − `q` (one joint vector per sample) over the moving joints of
/// the training split (rad).
pub fn motion_rms(sig: &Signals, sp: &Splits, moving: &[bool; DOF], q: &[Joints]) -> f64 {
    let (mut se, mut n) = (0.0, 0usize);
    for j in (0..DOF).filter(|&j| moving[j]) {
        for k in sp.train() {
            se += (sig.q[j][k] - q[k][j]).powi(2);
            n += 1;
        }
    }
    if n > 0 {
        (se / n as f64).sqrt()
    } else {
        0.0
    }
}

/// The feed-forward scale in [`FF_SCALE`] whose re-simulated motion is closest to the
/// recording's: golden-section search over `motion_error(scale)` (the training split's motion
/// RMS of a re-simulation, [`motion_rms`]), which is unimodal in the scale — too little feed-
/// forward leaves the PD a lag, too much drives the arm ahead of its command. Returns the scale
/// and its error.
pub fn fit_feedforward<E>(
    mut motion_error: impl FnMut(f64) -> Result<f64, E>,
) -> Result<(f64, f64), E> {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let [mut a, mut b] = FF_SCALE;
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (motion_error(c)?, motion_error(d)?);
    for _ in 0..FF_STEPS {
        if fc <= fd {
            b = d;
            (d, fd) = (c, fc);
            c = b - g * (b - a);
            fc = motion_error(c)?;
        } else {
            a = c;
            (c, fc) = (d, fd);
            d = a + g * (b - a);
            fd = motion_error(d)?;
        }
    }
    Ok(if fc <= fd { (c, fc) } else { (d, fd) })
}

/// The recording's position loop as the twin's model-based servo: `feedforward` with `scale` on
/// every joint (a controller-wide effect; its uncertainty is the search's resolution).
pub fn servo_effect(scale: f64) -> super::IdentifiedEffect {
    effect_on_all("feedforward", "scale", scale, resolution_of_scale())
}

/// The servo and its command delay where it has one ([`PositionLoop::command_delay`], its
/// uncertainty the delay search's step).
pub fn servo_loop(scale: f64, command_delay: Option<f64>, dt: f64) -> Vec<super::IdentifiedEffect> {
    let mut out = vec![servo_effect(scale)];
    if let Some(d) = command_delay {
        out.push(effect_on_all("delay", "seconds", d, DELAY_STEP * dt / 2.0));
    }
    out
}

fn resolution_of_scale() -> f64 {
    (FF_SCALE[1] - FF_SCALE[0]) * 0.618f64.powi(FF_STEPS as i32) / 2.0
}

/// One effect with one parameter, the same value and uncertainty on every joint.
fn effect_on_all(kind: &str, param: &str, value: f64, sd: f64) -> super::IdentifiedEffect {
    let mut params = serde_json::Map::new();
    params.insert(param.into(), serde_json::json!(vec![value; DOF]));
    let mut uncertainty = serde_json::Map::new();
    uncertainty.insert(param.into(), serde_json::json!(vec![sd; DOF]));
    super::IdentifiedEffect {
        kind: kind.into(),
        joints: (0..DOF).collect(),
        params,
        uncertainty,
        heldout_mae_before: f64::NAN,
        heldout_mae_after: f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuator::{drive_gains, Effects};
    use crate::collect::replay_config;
    use crate::hardware::{Hardware, JointCommand};
    use crate::record::paired::{PairedInfo, PairedRecording, PairedSample};
    use crate::robot::{ModelName, RobotModel};
    use crate::twin::Twin;

    /// A robot with a model-based servo (the twin with `feedforward` and the joint effects
    /// `fx`) and the nominal simulator, both swinging the shoulder and elbow.
    fn servo_robot_recording(fx: &str) -> PairedRecording {
        let cfg = crate::config::Config::profile("quick").unwrap();
        let model = ModelName::Ur7e;
        let h = std::f64::consts::FRAC_PI_2;
        let home = [0.0, -1.2, 1.2, -h, -h, 0.0];
        let replay = replay_config(&cfg, model, home);
        let rate = cfg.sim.physics_hz;
        let n = (40.0 * rate) as usize;
        let truth =
            format!("[[effect]]\nkind = \"feedforward\"\nscale = [1, 1, 1, 1, 1, 1]\n\n{fx}");
        let mut sim = Twin::new(&replay, Effects::none(), 0).unwrap();
        let mut robot = Twin::new(&replay, Effects::parse(&truth, "<test>").unwrap(), 0).unwrap();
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
            let cmd = JointCommand { q, qd };
            let st = sim.exchange(&cmd).unwrap();
            let hw = robot.exchange(&cmd).unwrap();
            samples.push(PairedSample {
                t,
                cmd_q: q,
                cmd_qd: qd,
                sim_q: st.q,
                sim_qd: st.qd,
                sim_tau: *sim.world().tau(),
                hw_q: hw.q,
                hw_qd: hw.qd,
                hw_current: hw.current,
            });
        }
        PairedRecording {
            info: PairedInfo {
                model: "ur7e".into(),
                hardware: "twin".into(),
                rate_hz: rate,
                k_drive: drive_gains(model),
                effects_toml: truth,
                seed: 0,
                source: "test: model-based servo".into(),
                excitation: "robot".into(),
            },
            samples,
        }
    }

    #[test]
    fn the_feed_forward_search_finds_the_minimum_of_a_unimodal_error() {
        let (s, e) = fit_feedforward(|x| Ok::<_, ()>((x - 0.93).powi(2) + 0.1)).unwrap();
        assert!((s - 0.93).abs() < 0.01, "{s}");
        assert!((e - 0.1).abs() < 1e-4);
        // At the bracket's edge the search stays inside it.
        let (s, _) = fit_feedforward(Ok::<_, ()>).unwrap();
        assert!((FF_SCALE[0]..FF_SCALE[0] + 0.02).contains(&s), "{s}");
    }

    #[test]
    fn the_twin_servo_tracks_far_closer_than_the_pd() {
        let rec = servo_robot_recording("");
        let base = RobotModel::builtin(ModelName::Ur7e);
        let sig = Signals::from(&rec, &base);
        let sp = Splits::new(sig.n, 120);
        let moving: [bool; DOF] = std::array::from_fn(|j| sig.moves(j, &sp, true));
        let pl = position_loop(&sig, &sp, &moving);
        assert!(pl.servo && pl.tighter_by > 10.0, "{pl:?}");
    }

    #[test]
    fn a_servo_behind_a_command_delay_is_a_servo_with_that_delay_and_a_pd_behind_one_is_not() {
        let base = RobotModel::builtin(ModelName::Ur7e);
        let delay =
            "[[effect]]\nkind = \"delay\"\nseconds = [0.008, 0.008, 0.008, 0.008, 0.008, 0.008]\n";
        let loop_of = |rec: &PairedRecording| {
            let sig = Signals::from(rec, &base);
            let sp = Splits::new(sig.n, 120);
            let moving: [bool; DOF] = std::array::from_fn(|j| sig.moves(j, &sp, true));
            position_loop(&sig, &sp, &moving)
        };
        let pl = loop_of(&servo_robot_recording(delay));
        // Behind the delay the servo trails its command further than the PD does...
        assert!(pl.tighter_by < TIGHTER_FACTOR, "{pl:?}");
        // ...but follows the delayed command closely.
        assert!(pl.servo, "{pl:?}");
        let d = pl.command_delay.expect("a command delay");
        assert!((d - 0.008).abs() < 0.001, "command delay {d}, true 0.008");
        // Without a delay the servo has none.
        assert_eq!(loop_of(&servo_robot_recording("")).command_delay, None);
        // The simulator's PD behind the same delay is no servo.
        let mut pd = servo_robot_recording("");
        let cfg = crate::config::Config::profile("quick").unwrap();
        let h = std::f64::consts::FRAC_PI_2;
        let replay = replay_config(&cfg, ModelName::Ur7e, [0.0, -1.2, 1.2, -h, -h, 0.0]);
        let mut twin = Twin::new(&replay, Effects::parse(delay, "<test>").unwrap(), 0).unwrap();
        for s in &mut pd.samples {
            let st = twin
                .exchange(&JointCommand {
                    q: s.cmd_q,
                    qd: s.cmd_qd,
                })
                .unwrap();
            s.hw_q = st.q;
            s.hw_qd = st.qd;
        }
        let pl = loop_of(&pd);
        assert!(!pl.servo, "{pl:?}");
    }

    #[test]
    fn a_servo_loop_is_identified_and_its_motion_and_joint_effects_re_simulated() {
        let rec = servo_robot_recording(
            "[[effect]]\nkind = \"coulomb\"\njoints = [1]\ntorque = [4.0]\n\n\
             [[effect]]\nkind = \"torque_constant\"\njoints = [1]\nscale = [0.9]\n",
        );
        let cfg = crate::config::Config::profile("quick").unwrap();
        let d = super::super::diagnose(&rec, &cfg).unwrap();
        let pl = &d.position_loop;
        assert!(pl.servo && pl.tighter_by > TIGHTER_FACTOR, "{pl:?}");
        let ff = pl.feedforward_scale.unwrap();
        assert!((ff - 1.0).abs() < 0.05, "feed-forward scale {ff}, true 1");
        assert!(d
            .effects
            .iter()
            .any(|e| e.kind == "feedforward" && e.joints.len() == DOF));
        let coulomb = d
            .effects
            .iter()
            .find(|e| e.kind == "coulomb" && e.joints.contains(&1))
            .unwrap_or_else(|| panic!("no Coulomb on the shoulder: {:?}", d.effects));
        let i = coulomb.joints.iter().position(|&j| j == 1).unwrap();
        let torque = coulomb.params["torque"][i].as_f64().unwrap();
        assert!((torque - 4.0).abs() < 0.4, "Coulomb {torque} N·m, true 4.0");
        // The re-simulated servo reproduces the current far better than the calibrated
        // simulator torque, and the motion far better than the nominal simulator.
        let s = &d.shrink;
        assert!(
            s.resim_current_mae_after < 0.3 * s.current_mae_before,
            "re-sim {} vs calibrated {}",
            s.resim_current_mae_after,
            s.current_mae_before
        );
        assert!(
            s.q_mae_after < 0.2 * s.q_mae_before,
            "re-sim motion {} vs nominal {}",
            s.q_mae_after,
            s.q_mae_before
        );
    }
}
