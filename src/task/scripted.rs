//! Scripted privileged controllers, one per stage: state-feedback laws on the teacher observation
//! itself (so a network can imitate them exactly). They prove each stage feasible in this
//! simulator and are the behaviour-cloning source that warm-starts the PPO actors; the teachers
//! the pipeline uses are the trained networks.
//!
//! Reposition first brings the arm from wherever it starts (home) to the squeeze posture with
//! wrist 1 open (every joint but wrist 1 within [`APPROACH_TOL`] of it), then closes wrist 1 so
//! that wrist 3 sweeps the box's far face toward the robot until the
//! box is inside the grasp region (or rests against the upper arm's elbow housing), then backs
//! off a centimetre; grasp keeps closing until wrist 3 presses
//! with the grasp force; lift swings the shoulder once the grasp is confirmed and stops above h*.

use super::episode::SQUEEZE_Q;
use super::obs::Stage;
use super::state::{FORCE_SCALE, SIZE_SCALE, TARGET_SCALE};
use crate::config::TaskSection;

/// Observation offsets (docs/CONTRACT.md §3).
const Q: usize = 0;
const SIZE: usize = 24;
const P_W: usize = 27;
const H: usize = 39;
const EPS: usize = 40;
const F_W: usize = 42;
const F_U: usize = 45;
const XI: usize = 51;

/// The approach phase of reposition lasts while a joint other than wrist 1 is farther than this
/// from the squeeze posture (rad); wrist 1 meanwhile heads for the squeeze posture opened by
/// [`APPROACH_OPEN`], so that wrist 3 comes down behind the box's far face.
pub const APPROACH_TOL: f64 = 0.2;
pub const APPROACH_OPEN: f64 = 1.2;
/// With grasp regions that turn with the pan (`task.region_pan`), reposition pans toward the
/// region the box is in (grasp and lift keep their pan): the lateral target error over this
/// radius (m, about the grasp region's distance from the base) is the pan error; the approach from home holds the other joints
/// (the arm up, clear of the box) until the lateral error is under [`PAN_TOL`] (m).
pub const PAN_RADIUS: f64 = 0.6;
pub const PAN_TOL: f64 = 0.03;

fn norm3(o: &[f32], at: usize) -> f64 {
    (o[at] as f64)
        .hypot(o[at + 1] as f64)
        .hypot(o[at + 2] as f64)
}

/// The scripted action of `stage` for one raw teacher observation; `scale` = sim.action_scale.
pub fn scripted_action(stage: Stage, t: &TaskSection, scale: f64, o: &[f32]) -> [f32; 6] {
    let q = |i: usize| o[Q + i] as f64;
    // Move joint i toward `target` (the joint target integrates the error); hold it at the
    // squeeze posture.
    let toward = |i: usize, target: f64| ((0.3 * (target - q(i)) / scale).clamp(-0.3, 0.3)) as f32;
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
    let fw = norm3(o, F_W) * FORCE_SCALE;
    let fu = norm3(o, F_U) * FORCE_SCALE;
    match stage {
        Stage::Reposition
            if (0..6)
                .filter(|&i| i != 3 && !(i == 0 && t.region_pan.is_some()))
                .any(|i| (SQUEEZE_Q[i] - q(i)).abs() > APPROACH_TOL) =>
        {
            a[3] = toward(3, SQUEEZE_Q[3] + APPROACH_OPEN);
            if t.region_pan.is_some() && ey.abs() > PAN_TOL {
                // Turn toward the box first, the arm where it is.
                a[1..].fill(0.0);
            }
        }
        Stage::Reposition => {
            let sx = o[SIZE] as f64 * SIZE_SCALE;
            let ex = o[EPS] as f64 * TARGET_SCALE;
            let pw = o[P_W] as f64;
            // Push until the box centre is well inside the region, then back wrist 3 off the
            // face by about a centimetre and keep still, so the box settles untouched.
            a[3] = if ex > 0.6 * t.region_tol_xy[0] && fu < 1.0 {
                if fw > 20.0 {
                    0.1
                } else if pw < sx / 2.0 + 0.05 || fw > 0.5 {
                    -0.3
                } else {
                    -0.6
                }
            } else if pw < sx / 2.0 + 0.05 {
                0.15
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
