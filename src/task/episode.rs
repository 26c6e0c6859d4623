//! One stage episode's bookkeeping: the latch, confirmation, hold and loss counters, the stage
//! reward (the principal terms of the paper's Table II), terminations for unsafe states, success,
//! unintended-contact counts and the teacher observation (docs/CONTRACT.md §3).

use serde::Serialize;

use super::obs::{Stage, PRIVILEGED_BASE};
use super::state::{TaskGeometry, TaskState, FORCE_SCALE, SIZE_SCALE, TARGET_SCALE};
use crate::config::TaskSection;
use crate::robot::Joints;

/// Nominal squeeze posture of the layout (rad): shoulder pan and lift stay near it.
pub const SQUEEZE_Q: Joints = super::squeeze_lift::GRASP_Q;
/// Reposition succeeds only with the arm ready to squeeze ([`Episode::arm_ready`]): every joint
/// but wrist 1 (and a turning pan) within `READY_TOL` (rad) of the squeeze posture, and the
/// wrist-3 region within `READY_FACE` (m, along the box's x) of the box's far face, where the
/// sweep leaves it (≈ 0.05). An arm that starts in the squeeze posture and sweeps (the
/// profiles) always ends so; from home, a box placed inside its region counted as repositioned
/// with the arm still up or wrist 1 fully open, and the grasp stage (120 steps) timed out
/// before wrist 3 reached the box (69 of 300 scripted grasps from such handoffs,
/// `configs/wide-home.toml`, seed 5).
pub const READY_TOL: f64 = 0.2;
pub const READY_FACE: f64 = 0.08;
/// Every joint but wrist 1 (and the pan, where grasp regions turn with it) within [`READY_TOL`]
/// of the squeeze posture: the posture half of [`Episode::arm_ready`], and the end of the
/// scripted reposition's approach.
pub fn in_squeeze_posture(t: &TaskSection, q: &Joints) -> bool {
    (0..6)
        .filter(|&j| j != 3 && !(j == 0 && t.region_pan.is_some()))
        .all(|j| (q[j] - SQUEEZE_Q[j]).abs() <= READY_TOL)
}
/// Lift: confirmation steps before lifting counts as confirmed.
pub const CONFIRM_STEPS: usize = 5;
/// Counter normalisation for losses.
const LOSS_MAX: usize = 10;

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Success,
    Timeout,
    ExcessiveForce,
    BoxLeftRegion,
    BoxTipped,
    BoxDropped,
    GraspLost,
    RobotTableContact,
}

impl Outcome {
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Timeout => "timeout",
            Outcome::ExcessiveForce => "excessive_force",
            Outcome::BoxLeftRegion => "box_left_region",
            Outcome::BoxTipped => "box_tipped",
            Outcome::BoxDropped => "box_dropped",
            Outcome::GraspLost => "grasp_lost",
            Outcome::RobotTableContact => "robot_table_contact",
        }
    }
}

/// The reward terms of one step, kept separately so that they can be logged and tested.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RewardTerms {
    pub progress: f64,
    pub approach: f64,
    pub contact: f64,
    pub hold: f64,
    pub penalty: f64,
    pub terminal: f64,
}

impl RewardTerms {
    pub fn total(&self) -> f64 {
        self.progress + self.approach + self.contact + self.hold + self.penalty + self.terminal
    }
}

impl Stage {
    /// An upper bound of the positive per-step reward a policy could collect without finishing
    /// (reposition: aligned contact; grasp: contact and grasp quality before the latch; lift:
    /// contact and height below h*); the success bonus pays it for every step left.
    pub fn max_step_reward(self) -> f64 {
        match self {
            Stage::Reposition => 0.3,
            Stage::Grasp => 2.2,
            Stage::Lift => 2.4,
        }
    }
}

/// Per-episode stage state.
#[derive(Debug, Clone)]
pub struct Episode {
    pub stage: Stage,
    pub steps: usize,
    pub prev_action: Joints,
    /// Reposition: settled steps in the region. Grasp: latch progress / hold after the latch.
    /// Lift: steps at or above h*.
    pub hold: usize,
    pub latch: usize,
    pub latched: bool,
    pub confirm: usize,
    pub confirmed: bool,
    pub loss: usize,
    pub lifted: bool,
    pub unintended_steps: usize,
    pub table_steps: usize,
    prev: Option<TaskState>,
}

impl Episode {
    pub fn new(stage: Stage) -> Self {
        Episode {
            stage,
            steps: 0,
            prev_action: [0.0; 6],
            hold: 0,
            latch: 0,
            latched: false,
            confirm: 0,
            confirmed: false,
            loss: 0,
            lifted: false,
            unintended_steps: 0,
            table_steps: 0,
            prev: None,
        }
    }

    /// Record the state at the episode start (before any action).
    pub fn start(&mut self, s: &TaskState) {
        self.prev = Some(*s);
    }

    /// Account one step: `a` the action in [-1, 1] (as the policy sent it), `s` the state after it.
    /// Returns the reward terms and, when the episode ends, its outcome.
    pub fn step(
        &mut self,
        t: &TaskSection,
        a: &Joints,
        s: &TaskState,
    ) -> (RewardTerms, Option<Outcome>) {
        let prev = self.prev.unwrap_or(*s);
        self.steps += 1;
        self.unintended_steps += s.unintended_contact as usize;
        self.table_steps += s.robot_table as usize;
        let a2: f64 = a.iter().map(|v| v * v).sum();
        let da2: f64 = a
            .iter()
            .zip(&self.prev_action)
            .map(|(x, y)| (x - y).powi(2))
            .sum();
        let mut r = RewardTerms::default();
        let mut out = None;
        // Unsafe states end every stage.
        if s.total_force() > t.max_force {
            out = Some(Outcome::ExcessiveForce);
        } else if s.region_distance > 0.25 || s.box_in_task.translation.z < -0.05 {
            out = Some(Outcome::BoxLeftRegion);
        } else if s.robot_table {
            out = Some(Outcome::RobotTableContact);
        }
        r.penalty -= 2.0 * s.unintended_contact as u8 as f64;
        match self.stage {
            Stage::Reposition => self.reposition(t, s, &prev, a2, da2, &mut r, &mut out),
            Stage::Grasp => self.grasp(t, s, &prev, a2, da2, &mut r, &mut out),
            Stage::Lift => self.lift(t, s, &prev, a2, &mut r, &mut out),
        }
        if out.is_none() && self.steps >= t.max_steps[self.stage.index()] {
            out = Some(Outcome::Timeout);
        }
        match out {
            // Success pays at least what staying to the time limit could still have earned, so
            // that ending the episode successfully is never worth less than lingering in it.
            Some(Outcome::Success) => {
                r.terminal += 10.0
                    + self.stage.max_step_reward()
                        * (t.max_steps[self.stage.index()].saturating_sub(self.steps)) as f64
            }
            Some(Outcome::Timeout) | None => {}
            Some(_) => r.terminal -= 10.0,
        }
        self.prev_action = *a;
        self.prev = Some(*s);
        (r, out)
    }

    /// The arm is ready to squeeze: every joint but wrist 1 (and the pan, where grasp regions
    /// turn with it) within [`READY_TOL`] of the squeeze posture, and the wrist-3 region at most
    /// [`READY_FACE`] beyond the box's far face.
    pub fn arm_ready(t: &TaskSection, s: &TaskState) -> bool {
        in_squeeze_posture(t, &s.q) && s.p_wrist3.x - s.box_size[0] / 2.0 <= READY_FACE
    }

    fn in_region(t: &TaskSection, s: &TaskState) -> bool {
        s.eps_xy[0].abs() <= t.region_tol_xy[0]
            && s.eps_xy[1].abs() <= t.region_tol_xy[1]
            && s.yaw_err.abs() <= t.yaw_tol
    }

    #[allow(clippy::too_many_arguments)]
    fn reposition(
        &mut self,
        t: &TaskSection,
        s: &TaskState,
        p: &TaskState,
        a2: f64,
        da2: f64,
        r: &mut RewardTerms,
        out: &mut Option<Outcome>,
    ) {
        // Target progress (planar distance outside the tolerance, and yaw).
        let d = |x: &TaskState| {
            (x.eps_xy[0].abs() - 0.5 * t.region_tol_xy[0]).max(0.0)
                + (x.eps_xy[1].abs() - 0.5 * t.region_tol_xy[1]).max(0.0)
        };
        r.progress += 20.0 * (d(p) - d(s)) + 2.0 * (p.yaw_err.abs() - s.yaw_err.abs());
        // Push-face approach: wrist 3 toward the far (+x) face, at mid height.
        let face = s.box_size[0] / 2.0 + 0.04;
        r.approach -= 0.5 * ((s.p_wrist3.x - face).max(0.0) + 0.5 * s.p_wrist3.z.abs().max(0.0));
        // Aligned contact: wrist 3 pushes along −x of the box, away from its edges.
        if s.wrist3_contact {
            let f = s.f_wrist3.norm().max(1e-9);
            let aligned = (-s.f_wrist3.x / f).max(0.0);
            let edge = s.p_wrist3.z.abs() > s.box_size[2] / 2.0 - 0.02;
            r.contact += 0.2 * aligned;
            if edge {
                r.penalty -= 0.2;
            }
            r.penalty -= 0.01 * (s.f_wrist3.norm() - 25.0).max(0.0);
        }
        // Settling in the region, the arm come down to it.
        let settled =
            Self::in_region(t, s) && s.box_speed() < t.settle_speed && Self::arm_ready(t, s);
        if settled {
            self.hold += 1;
            r.hold += 1.0;
        } else {
            self.hold = 0;
        }
        // Shoulder deviation: the lift always; the pan only where the grasp regions do not turn
        // with it (with `task.region_pan` the reposition has to pan toward the box).
        let pan_dev = if t.region_pan.is_none() {
            (s.q[0] - SQUEEZE_Q[0]).abs()
        } else {
            0.0
        };
        r.penalty -= 0.01 * a2 + 0.02 * da2 + 0.5 * (pan_dev + (s.q[1] - SQUEEZE_Q[1]).abs());
        if out.is_none() {
            if s.tilt > 0.35 {
                *out = Some(Outcome::BoxTipped);
            } else if self.hold >= t.settle_steps {
                *out = Some(Outcome::Success);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn grasp(
        &mut self,
        t: &TaskSection,
        s: &TaskState,
        p: &TaskState,
        a2: f64,
        da2: f64,
        r: &mut RewardTerms,
        out: &mut Option<Outcome>,
    ) {
        let gq = s.grasp_quality(t.grasp_force);
        // Contact at the designated links, centred and opposed.
        r.contact +=
            0.3 * (s.wrist3_contact as u8 as f64) + 0.3 * (s.upper_contact as u8 as f64) + 0.5 * gq;
        r.approach -= 0.5 * (s.p_wrist3.z.abs() / (s.box_size[2] / 2.0)).min(1.0)
            + 0.5 * ((s.p_wrist3.x - (s.box_size[0] / 2.0 + 0.04)).max(0.0));
        let firm = gq >= 0.7 && s.f_wrist3.norm() >= t.grasp_force;
        r.penalty -= 2.0 * s.box_speed() + (s.robot_table as u8 as f64);
        if !self.latched {
            self.latch = if firm { self.latch + 1 } else { 0 };
            if self.latch >= t.latch_steps {
                self.latched = true;
            }
            r.penalty -= 0.005 * a2;
        } else {
            // Stable hold after the latch; motion and force variation are penalised.
            r.penalty -=
                0.05 * a2 + 0.05 * da2 + 0.01 * (s.f_wrist3.norm() - p.f_wrist3.norm()).abs();
            if gq >= 0.5 {
                self.hold += 1;
                r.hold += 1.0;
            } else {
                self.loss += 1;
                r.penalty -= 1.0;
            }
        }
        if out.is_none() {
            if s.tilt > 0.35 {
                *out = Some(Outcome::BoxTipped);
            } else if self.loss > LOSS_MAX {
                *out = Some(Outcome::GraspLost);
            } else if self.latched && self.hold >= t.grasp_hold_steps {
                *out = Some(Outcome::Success);
            }
        }
    }

    fn lift(
        &mut self,
        t: &TaskSection,
        s: &TaskState,
        p: &TaskState,
        a2: f64,
        r: &mut RewardTerms,
        out: &mut Option<Outcome>,
    ) {
        let gq = s.grasp_quality(t.grasp_force);
        let h = s.clearance;
        let dh = h - p.clearance;
        r.contact += 0.3 * gq;
        if !self.confirmed {
            self.confirm = if gq >= 0.6 { self.confirm + 1 } else { 0 };
            self.confirmed = self.confirm >= CONFIRM_STEPS;
            // Premature lifting and large actions before the grasp is confirmed.
            r.penalty -= 50.0 * dh.max(0.0) + 0.1 * a2;
        } else {
            r.progress += 20.0 * dh;
            r.hold += (h / t.lift_height).clamp(0.0, 1.0);
            if gq < 0.3 {
                self.loss += 1;
                r.penalty -= 1.0;
            }
            if h < t.lift_height && dh < 0.0005 {
                r.penalty -= 0.05; // stalled lifting
            }
        }
        r.penalty -= 0.5 * (1.0 - gq);
        r.penalty -= 1.0 * s.v_task.xy().norm().min(1.0) * (h < t.lift_height) as u8 as f64;
        r.penalty -= 2.0 * (s.p_wrist3 - p.p_wrist3).norm().min(0.1) * 10.0; // wrist slip (per cm)
        if h >= t.lift_height {
            self.hold += 1;
            r.hold += 1.0 - 0.5 * s.box_speed().min(1.0);
        } else {
            self.hold = 0;
        }
        if h > 0.05 {
            self.lifted = true;
        }
        if out.is_none() {
            if self.lifted && h < 0.01 && !(s.wrist3_contact && s.upper_contact) {
                *out = Some(Outcome::BoxDropped);
            } else if self.loss > LOSS_MAX {
                *out = Some(Outcome::GraspLost);
            } else if self.hold >= t.lift_hold_steps {
                *out = Some(Outcome::Success);
            }
        }
    }

    /// The teacher observation of this stage (docs/CONTRACT.md §3), raw (the policy normalises it).
    pub fn observation(
        &self,
        t: &TaskSection,
        g: &TaskGeometry,
        s: &TaskState,
        out: &mut Vec<f32>,
    ) {
        let start = out.len();
        let mut put = |xs: &[f64]| out.extend(xs.iter().map(|v| *v as f32));
        put(&s.q);
        put(&s.qd);
        put(&self.prev_action);
        let tn: Vec<f64> = s
            .tau
            .iter()
            .zip(&g.torque_limit)
            .map(|(a, b)| a / b)
            .collect();
        put(&tn);
        put(&s.box_size.map(|v| v / SIZE_SCALE));
        put(s.p_wrist3.as_slice());
        put(s.p_upper.as_slice());
        put(s.v_task.as_slice());
        put(s.w_task.as_slice());
        put(&[s.clearance / g.lift_height]);
        put(&[s.eps_xy[0] / TARGET_SCALE, s.eps_xy[1] / TARGET_SCALE]);
        put((s.f_wrist3 / FORCE_SCALE).as_slice());
        put((s.f_upper / FORCE_SCALE).as_slice());
        put(&self.stage.one_hot().map(|v| v as f64));
        debug_assert_eq!(out.len() - start, PRIVILEGED_BASE);
        let mut put = |xs: &[f64]| out.extend(xs.iter().map(|v| *v as f32));
        match self.stage {
            Stage::Reposition => put(&[(4.0 * s.yaw_err).sin(), (4.0 * s.yaw_err).cos()]),
            Stage::Grasp => put(&[
                self.latched as u8 as f64,
                self.hold as f64 / t.grasp_hold_steps.max(1) as f64,
                self.loss as f64 / LOSS_MAX as f64,
            ]),
            Stage::Lift => put(&[
                s.grasp_quality(t.grasp_force),
                self.confirmed as u8 as f64,
                self.confirm as f64 / CONFIRM_STEPS as f64,
                self.loss as f64 / LOSS_MAX as f64,
                self.hold as f64 / t.lift_hold_steps as f64,
                (s.clearance >= t.lift_height) as u8 as f64,
            ]),
        }
        debug_assert_eq!(out.len() - start, self.stage.teacher_obs_dim());
    }
}
