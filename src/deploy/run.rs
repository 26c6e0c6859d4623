//! One deployed episode: the 30 Hz policy loop on top of the 500 Hz driver. At each policy tick
//! (by the controller's clock) the o^D row is built from the robot's measured state and current,
//! the newest box pose and the measured box size, and the frozen student gives the action; the
//! joint target then moves `s·a` over the policy period, interpolated every control cycle as
//! in the simulator, each cycle's target through the safety layer. Success is judged from the
//! box pose stream: the box's lowest corner ≥ `task.lift_height` for `task.lift_hold_steps`.

use nalgebra::{Isometry3, Point3};
use serde::Serialize;

use super::log::DeployLog;
use super::safety::{SafetyLayer, Stop};
use crate::config::Config;
use crate::hardware::{BoxPoseSource, Hardware, JointCommand};
use crate::robot::{Joints, RobotModel};
use crate::rtde::UrDriver;
use crate::student::{FrozenStudent, StudentSpec};
use crate::task::{DeployableObs, ObsHistory, SIZE_SCALE};

/// What one episode needs besides the robot.
pub struct EpisodeJob<'a> {
    pub cfg: &'a Config,
    pub model: &'a RobotModel,
    pub spec: &'a StudentSpec,
    /// Measured box size (m).
    pub box_size: [f64; 3],
    /// Stream observations and proposed actions without moving the arm.
    pub dry_run: bool,
    /// Episode time limit (s); the config's `safety.episode_seconds` by default.
    pub seconds: f64,
}

/// How an episode ended.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeOutcome {
    pub success: bool,
    /// The safety stop that ended it, if any (`null` for success or the time limit).
    pub stop: Option<String>,
    pub stop_key: Option<String>,
    pub seconds: f64,
    pub policy_steps: usize,
    /// Highest lowest-corner height of the box seen (m).
    pub max_box_bottom: f64,
    /// Wall-clock policy periods (ms).
    #[serde(skip)]
    pub periods_ms: Vec<f64>,
}

/// The box's lowest corner height (task frame z, m).
pub fn box_bottom(pose: &Isometry3<f64>, size: &[f64; 3]) -> f64 {
    let mut lo = f64::INFINITY;
    for k in 0..8 {
        let c = Point3::new(
            if k & 1 == 0 { -0.5 } else { 0.5 } * size[0],
            if k & 2 == 0 { -0.5 } else { 0.5 } * size[1],
            if k & 4 == 0 { -0.5 } else { 0.5 } * size[2],
        );
        lo = lo.min((pose * c).z);
    }
    lo
}

fn status_stop(d: &UrDriver, started: bool) -> Option<Stop> {
    let s = d.status();
    if s.safety_mode != 1 || s.robot_mode != 7 {
        return Some(Stop::RobotMode {
            robot_mode: s.robot_mode,
            safety_mode: s.safety_mode,
        });
    }
    if started && s.runtime_state != 2 {
        return Some(Stop::ProgramStopped);
    }
    None
}

/// Run one episode; the driver must be connected (with the program sent unless dry-run).
pub fn run_episode(
    driver: &mut UrDriver,
    pose: &mut dyn BoxPoseSource,
    policy: &mut FrozenStudent,
    job: &EpisodeJob,
    log: &mut DeployLog,
) -> EpisodeOutcome {
    let cfg = job.cfg;
    let (s_act, clip) = (cfg.sim.action_scale, cfg.sim.action_clip);
    let t_policy = 1.0 / cfg.sim.policy_hz;
    // Targets continue from where the controller holds the arm (as the simulator's do).
    let q0 = driver.status().target_q;
    let mut out = EpisodeOutcome {
        success: false,
        stop: None,
        stop_key: None,
        seconds: 0.0,
        policy_steps: 0,
        max_box_bottom: f64::NEG_INFINITY,
        periods_ms: vec![],
    };
    let finish = |out: &mut EpisodeOutcome, stop: Stop, t: f64, log: &mut DeployLog| {
        log.event(t, stop.key(), &stop.to_string());
        out.stop_key = Some(stop.key().to_string());
        out.stop = Some(stop.to_string());
    };
    let mut safety = match SafetyLayer::new(&cfg.safety, job.model, driver.period(), &q0) {
        Ok(s) => s,
        Err(stop) => {
            finish(&mut out, stop, 0.0, log);
            return out;
        }
    };
    let mut hist = ObsHistory::new();
    let t_start = driver.status().timestamp;
    let mut next_tick = t_start;
    let (mut seg_from, mut seg_to, mut seg_t0) = (q0, q0, t_start);
    let mut qd_ff = [0.0; 6];
    let mut prev_action = [0.0; 6];
    let mut held = 0usize;
    let mut last_tick = std::time::Instant::now();
    loop {
        let t = driver.status().timestamp;
        if t - t_start > job.seconds {
            log.event(t, "timeout", "the episode time limit passed");
            break;
        }
        if t >= next_tick {
            let st = *driver.state();
            let now = std::time::Instant::now();
            if out.policy_steps > 0 {
                out.periods_ms
                    .push(now.duration_since(last_tick).as_secs_f64() * 1e3);
            }
            last_tick = now;
            let Some((age, bp)) = pose.latest().filter(|(a, _)| *a <= cfg.safety.pose_max_age)
            else {
                let age = pose.latest().map(|(a, _)| a);
                finish(&mut out, Stop::StalePose { age }, t, log);
                break;
            };
            let tr = bp.translation.vector;
            let o = DeployableObs {
                q: st.q,
                qd: st.qd,
                current: st.current,
                box_pos: [tr.x, tr.y, tr.z],
                box_rot: bp.rotation,
                box_size: job.box_size.map(|v| v / SIZE_SCALE),
                prev_action,
            }
            .to_array();
            hist.push(o);
            let step = policy.step(&hist);
            if let Some(j) = step.action.iter().position(|v| !v.is_finite()) {
                finish(&mut out, Stop::BadAction { joint: j }, t, log);
                break;
            }
            let a: Joints = step.action.map(|v| v.clamp(-clip, clip));
            seg_from = seg_to;
            seg_to = std::array::from_fn(|j| {
                let l = &job.model.joints[j].limits;
                (seg_from[j] + s_act * a[j]).clamp(l.lower, l.upper)
            });
            seg_t0 = t;
            qd_ff = std::array::from_fn(|j| (seg_to[j] - seg_from[j]) / t_policy);
            prev_action = a;
            let bottom = box_bottom(&bp, &job.box_size);
            out.max_box_bottom = out.max_box_bottom.max(bottom);
            held = if bottom >= cfg.task.lift_height {
                held + 1
            } else {
                0
            };
            log.policy_step(
                t,
                &st,
                driver.status(),
                &o,
                &a,
                &step.stage_logits,
                &bp,
                age,
                bottom,
            );
            out.policy_steps += 1;
            next_tick += t_policy;
            if next_tick < t {
                next_tick = t + t_policy;
            }
            if held >= cfg.task.lift_hold_steps {
                out.success = true;
                log.event(t, "success", "the box stayed above the lift height");
                break;
            }
        }
        let frac = ((t - seg_t0) / t_policy).clamp(0.0, 1.0);
        let want: Joints = std::array::from_fn(|j| seg_from[j] + frac * (seg_to[j] - seg_from[j]));
        let res = if job.dry_run {
            driver.watch().map_err(|e| Stop::Connection(e.to_string()))
        } else {
            match safety.check(&want) {
                Ok(target) => {
                    let ff = if frac < 1.0 { qd_ff } else { [0.0; 6] };
                    driver
                        .exchange(&JointCommand { q: target, qd: ff })
                        .map_err(|e| Stop::Connection(e.to_string()))
                }
                Err(stop) => Err(stop),
            }
        };
        if let Err(stop) = res {
            finish(&mut out, stop, t, log);
            break;
        }
        let st = *driver.state();
        if let Err(stop) = safety.check_current(&st.current) {
            finish(&mut out, stop, t, log);
            break;
        }
        if let Some(stop) = status_stop(driver, !job.dry_run) {
            finish(&mut out, stop, t, log);
            break;
        }
    }
    out.seconds = driver.status().timestamp - t_start;
    out
}
