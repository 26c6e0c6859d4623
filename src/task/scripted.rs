//! Scripted privileged controllers, one per stage: state-feedback laws on the teacher observation
//! itself (so a network can imitate them exactly). They prove each stage feasible in this
//! simulator and are the behaviour-cloning source that warm-starts the PPO actors; the teachers
//! the pipeline uses are the trained networks.
//!
//! Reposition first brings the arm from wherever it starts (home) to the squeeze posture with
//! wrist 1 open (every joint but wrist 1 within `READY_TOL` of it), then closes wrist 1 so
//! that wrist 3 sweeps the box's far face toward the robot until the
//! box is inside the grasp region (or rests against the upper arm's elbow housing; a box still
//! turned is pressed on against it until square, [`ALIGN_FRACTION`]), then backs
//! off a centimetre (the shoulder held [`SWEEP_RAISE`] higher while the box is still beyond
//! the region); grasp keeps closing until wrist 3 presses
//! with the grasp force; lift swings the shoulder once the grasp is confirmed and stops above h*.

use super::episode::{in_squeeze_posture, READY_FACE, SQUEEZE_Q};
use super::obs::at::{EPS, F_U, F_W, H, P_W, Q, SIZE, XI};
use super::obs::Stage;
use super::push_out::PushOut;
use super::state::{FORCE_SCALE, SIZE_SCALE, TARGET_SCALE};
use crate::config::{Config, TaskSection};

/// The scripted controller of every stage, with what it needs besides the observation: the
/// task section, the action scale and, for reposition, the outward push of boxes placed
/// nearer than their region ([`PushOut`], which needs the kinematic model and the regions).
#[derive(Debug, Clone)]
pub struct Script {
    task: TaskSection,
    scale: f64,
    push_out: PushOut,
}

impl Script {
    pub fn new(cfg: &Config) -> Self {
        Script {
            task: cfg.task.clone(),
            scale: cfg.sim.action_scale,
            push_out: PushOut::new(cfg),
        }
    }

    /// The scripted action of `stage` for one raw teacher observation.
    pub fn action(&self, stage: Stage, o: &[f32]) -> [f32; 6] {
        if stage == Stage::Reposition {
            if let Some(a) = self.push_out.action(&self.task, o) {
                return a;
            }
        }
        scripted_action(stage, &self.task, self.scale, o)
    }

    /// [`Script::action`] for a batch of observations of width `od`, flattened.
    pub fn actions(&self, stage: Stage, obs: &[f32], od: usize) -> Vec<f32> {
        obs.chunks(od).flat_map(|o| self.action(stage, o)).collect()
    }
}

/// The action that moves a joint from `q` toward `target` (rad): the joint target integrates
/// 0.3 of the error per step, at most `limit` in action units (`scale` = sim.action_scale).
pub(super) fn joint_step(q: f64, target: f64, scale: f64, limit: f64) -> f32 {
    ((0.3 * (target - q) / scale).clamp(-limit, limit)) as f32
}

/// The approach phase of reposition lasts while the arm is not yet in the squeeze posture
/// (`episode::in_squeeze_posture`: every joint but wrist 1 within `READY_TOL`, the tolerance
/// the reposition's success test asks); wrist 1 meanwhile heads for the squeeze posture opened
/// by [`APPROACH_OPEN`], so that wrist 3 comes down behind the box's far face.
pub const APPROACH_OPEN: f64 = 1.2;
/// The approach opens wrist 1 by a further [`OPEN_PER_M`] rad per metre that the box lies more
/// than [`OPEN_FROM`] beyond its region (planar target error along the region's x), up to
/// [`APPROACH_OPEN_MAX`] in all: at 1.2 rad wrist 3 comes down about 13 cm beyond the region's
/// far face, and onto the top edge of a box farther out. Arm from home, box 3–12 cm beyond
/// (`configs/wide-home.toml` with `start_dx = [0.03, 0.12]`, `start_dyaw = [-0.1, 0.1]`, 200
/// episodes, seed 5, with [`SWEEP_RAISE`]): 165/200 succeeded without it (33 excessive force on
/// the top edge), 195 at 3 rad/m, 198 at 6 and 10.
pub const OPEN_PER_M: f64 = 10.0;
pub const OPEN_FROM: f64 = 0.05;
pub const APPROACH_OPEN_MAX: f64 = 2.0;
/// With grasp regions that turn with the pan (`task.region_pan`), reposition pans toward the
/// region the box is in (grasp and lift keep their pan): the lateral target error over this
/// radius (m, about the grasp region's distance from the base) is the pan error; the approach from home holds the other joints
/// (the arm up, clear of the box) until the lateral error is under [`PAN_TOL`] (m).
pub const PAN_RADIUS: f64 = 0.6;
pub const PAN_TOL: f64 = 0.03;
/// Reposition holds the shoulder lift this far above the squeeze posture (rad) while the box is
/// more than [`RAISE_FROM`] + [`RAISE_RAMP`] beyond its region (m, planar target error along
/// the region's x), and lowers it linearly to the posture over the ramp. In the squeeze
/// posture wrist 1's housing sits below the box top just beyond the region's far face, so
/// coming down onto a box that is still beyond the region grazed its far top edge: with the
/// arm from home (`configs/arc-home.toml`, 200 episodes, seed 5) 39 episodes had wrist-1
/// contact without the raise, 13 with 0.05 rad, 3 with 0.08 and 0 with 0.12.
pub const SWEEP_RAISE: f64 = 0.12;
pub const RAISE_FROM: f64 = 0.015;
pub const RAISE_RAMP: f64 = 0.04;

/// The sweep goes on pressing the box against the elbow housing while its yaw error (read
/// from ξ^R = sin/cos 4ε, so modulo 90°) is above this fraction of `task.yaw_tol`, with the
/// upper arm's contact force under [`ALIGN_FORCE`] (N; wrist 3 backs off above 20 N anyway).
/// Before, a turned box was left once its centre was inside the region, often still 0.26–0.30
/// rad off, and timed out. `configs/wide-home.toml` turned ±0.785 rad, 200 episodes:
/// 117 → 133 successes (seed 5, where the fraction was chosen), 110 → 121 (seed 11); at ±0.3
/// rad 188 → 190 and 181 → 181. Pressed boxes settle about 0.11 rad off, so at 0.5 some kept
/// being pressed until they timed out (8 of 200 at ±0.3 rad); 0.7 and 0.8 scored the same.
pub const ALIGN_FRACTION: f64 = 0.7;
pub const ALIGN_FORCE: f64 = 25.0;

fn norm3(o: &[f32], at: usize) -> f64 {
    (o[at] as f64)
        .hypot(o[at + 1] as f64)
        .hypot(o[at + 2] as f64)
}

/// The scripted action of `stage` for one raw teacher observation; `scale` = sim.action_scale.
/// Without the outward push ([`Script`] adds it).
pub fn scripted_action(stage: Stage, t: &TaskSection, scale: f64, o: &[f32]) -> [f32; 6] {
    let q = |i: usize| o[Q + i] as f64;
    // Move joint i toward `target` (the joint target integrates the error); hold it at the
    // squeeze posture.
    let toward = |i: usize, target: f64| joint_step(q(i), target, scale, 0.3);
    let hold = |i: usize| toward(i, SQUEEZE_Q[i]);
    let mut a = [hold(0), hold(1), hold(2), 0.0, hold(4), hold(5)];
    let ey = o[EPS + 1] as f64 * TARGET_SCALE;
    if let Some([lo, hi]) = t.region_pan {
        // Reposition pans toward the box's region; grasp and lift keep the pan they start with.
        a[0] = if stage == Stage::Reposition {
            toward(
                0,
                (q(0) + ey / PAN_RADIUS).clamp(SQUEEZE_Q[0] + lo, SQUEEZE_Q[0] + hi),
            )
        } else {
            0.0
        };
    }
    let ex = o[EPS] as f64 * TARGET_SCALE;
    if stage == Stage::Reposition {
        // Keep the arm raised while the box is still beyond its region (wrist 1 clears the
        // far top edge), lowering into the squeeze posture as the sweep brings the box in.
        let beyond = ((ex - RAISE_FROM) / RAISE_RAMP).clamp(0.0, 1.0);
        a[1] = toward(1, SQUEEZE_Q[1] + SWEEP_RAISE * beyond);
    }
    let fw = norm3(o, F_W) * FORCE_SCALE;
    let fu = norm3(o, F_U) * FORCE_SCALE;
    match stage {
        Stage::Reposition if !in_squeeze_posture(t, &std::array::from_fn(q)) => {
            // A box farther beyond its region needs wrist 3 to come down farther out.
            let open = APPROACH_OPEN + OPEN_PER_M * (ex - OPEN_FROM).max(0.0);
            a[3] = toward(3, SQUEEZE_Q[3] + open.min(APPROACH_OPEN_MAX));
            if t.region_pan.is_some() && ey.abs() > PAN_TOL {
                // Turn toward the box first, the arm where it is.
                a[1..].fill(0.0);
            }
        }
        Stage::Reposition => {
            let sx = o[SIZE] as f64 * SIZE_SCALE;
            let pw = o[P_W] as f64;
            // Push until the box centre is well inside the region and, while it is still
            // turned, on against the elbow housing (a line contact across the arm's plane that
            // turns the near face square to it); then back wrist 3 off the face by about a
            // centimetre and keep still, so the box settles untouched.
            let eps4 = (o[XI] as f64).atan2(o[XI + 1] as f64) / 4.0;
            let sweep = ex > 0.6 * t.region_tol_xy[0] && fu < 1.0;
            let align = eps4.abs() > ALIGN_FRACTION * t.yaw_tol && fu < ALIGN_FORCE;
            a[3] = if sweep || align {
                if fw > 20.0 {
                    0.1
                } else if pw < sx / 2.0 + 0.05 || fw > 0.5 {
                    -0.3
                } else {
                    -0.6
                }
            } else if pw < sx / 2.0 + 0.05 {
                0.15
            } else if pw > sx / 2.0 + READY_FACE {
                // A box that needed no sweep (placed in its region): close wrist 1 to just
                // behind its far face, where the sweep would have left it (`READY_FACE`).
                -0.3
            } else {
                0.0
            };
        }
        Stage::Grasp => {
            let latched = o[XI] > 0.5;
            a[3] = if fw > 3.0 * t.grasp_force {
                0.1
            } else if fw < 1.3 * t.grasp_force && !latched {
                -0.15
            } else {
                0.0
            };
        }
        Stage::Lift => {
            let confirmed = o[XI + 1] > 0.5;
            let h = o[H] as f64 * t.lift_height;
            a[1] = if confirmed && h < t.lift_height + 0.03 {
                0.17
            } else {
                0.0
            };
            a[3] = if fw < 0.5 * t.grasp_force { -0.05 } else { 0.0 };
        }
    }
    a
}
