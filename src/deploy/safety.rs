//! The safety layer between the policy and a robot, independent of the policy: every joint
//! target is checked before it is sent — finite, inside the joint limits less a margin, at most
//! one cycle's worth of the speed limit away from the last target sent, and with the flange and
//! the elbow inside the workspace box. A target that fails is never sent: the layer holds the
//! last safe target and reports a [`Stop`]. Measured current above its limit, a stale robot
//! state or box pose, and any mode change also stop.

use crate::config::SafetySection;
use crate::robot::{Joints, RobotModel, DOF};

/// Why an episode was stopped (every stop has one).
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    /// The policy gave a non-finite action.
    BadAction { joint: usize },
    /// The commanded target would leave the workspace box.
    Workspace {
        what: &'static str,
        position: [f64; 3],
    },
    /// A measured current above its limit.
    Current { joint: usize, amps: f64 },
    /// The box pose is older than allowed, or none arrived.
    StalePose { age: Option<f64> },
    /// The robot reported a safety or robot mode other than normal/running.
    RobotMode { robot_mode: i32, safety_mode: i32 },
    /// The control program is no longer running on the controller.
    ProgramStopped,
    /// The robot's connection failed or its state is too old.
    Connection(String),
    /// The arm starts outside the joint limits less the margin.
    JointLimit { joint: usize, q: f64 },
}

impl Stop {
    /// A short key for counting (`{"stops": {reason: n}}`).
    pub fn key(&self) -> &'static str {
        match self {
            Stop::BadAction { .. } => "bad_action",
            Stop::Workspace { .. } => "workspace",
            Stop::Current { .. } => "current_limit",
            Stop::StalePose { .. } => "stale_pose",
            Stop::RobotMode { .. } => "robot_mode",
            Stop::ProgramStopped => "program_stopped",
            Stop::Connection(_) => "connection",
            Stop::JointLimit { .. } => "joint_limit",
        }
    }
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::BadAction { joint } => write!(f, "the policy's action {joint} is not finite"),
            Stop::Workspace { what, position } => write!(
                f,
                "the {what} would leave the workspace at [{:.3}, {:.3}, {:.3}] m",
                position[0], position[1], position[2]
            ),
            Stop::Current { joint, amps } => {
                write!(f, "joint {joint} current {amps:.2} A exceeds its limit")
            }
            Stop::StalePose { age: Some(a) } => write!(f, "the box pose is {a:.3} s old"),
            Stop::StalePose { age: None } => write!(f, "no box pose has arrived"),
            Stop::RobotMode {
                robot_mode,
                safety_mode,
            } => write!(
                f,
                "robot mode {robot_mode}, safety mode {safety_mode} (expected 7 running, 1 normal)"
            ),
            Stop::ProgramStopped => write!(f, "the control program stopped on the controller"),
            Stop::Connection(e) => write!(f, "connection: {e}"),
            Stop::JointLimit { joint, q } => {
                write!(
                    f,
                    "joint {joint} at {q:.3} rad is outside its limits less the margin"
                )
            }
        }
    }
}

/// The limits resolved for one robot and control period.
#[derive(Debug, Clone)]
pub struct SafetyLayer {
    model: RobotModel,
    lower: Joints,
    upper: Joints,
    max_step: f64,
    max_current: Joints,
    ws_min: [f64; 3],
    ws_max: [f64; 3],
    last: Joints,
}

impl SafetyLayer {
    /// Limits of `section` for `model`, commands every `period` s, starting from `q0` (the arm
    /// where it is, which must be inside the limits and the workspace).
    pub fn new(
        section: &SafetySection,
        model: &RobotModel,
        period: f64,
        q0: &Joints,
    ) -> Result<Self, Stop> {
        let lower: Joints =
            std::array::from_fn(|j| model.joints[j].limits.lower + section.position_margin);
        let upper: Joints =
            std::array::from_fn(|j| model.joints[j].limits.upper - section.position_margin);
        if let Some(j) = (0..DOF).find(|&j| !(q0[j] >= lower[j] && q0[j] <= upper[j])) {
            return Err(Stop::JointLimit { joint: j, q: q0[j] });
        }
        let me = SafetyLayer {
            model: model.clone(),
            lower,
            upper,
            max_step: section.max_joint_speed * period,
            max_current: section.max_current,
            ws_min: section.workspace_min,
            ws_max: section.workspace_max,
            last: *q0,
        };
        for (what, p) in me.checkpoints(q0) {
            if !me.inside(&p) {
                return Err(Stop::Workspace { what, position: p });
            }
        }
        Ok(me)
    }

    /// The last target sent (or the start).
    pub fn last(&self) -> &Joints {
        &self.last
    }
    pub fn max_step(&self) -> f64 {
        self.max_step
    }

    /// Positions of the flange and the elbow at `q` (base frame).
    fn checkpoints(&self, q: &Joints) -> [(&'static str, [f64; 3]); 2] {
        let f = self.model.flange_pose(q).translation.vector;
        let e = self.model.body_poses(q)[3].translation.vector;
        [("flange", [f.x, f.y, f.z]), ("elbow", [e.x, e.y, e.z])]
    }

    fn inside(&self, p: &[f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.ws_min[i] && p[i] <= self.ws_max[i])
    }

    /// The target to send for the policy's `want`: clamped into the position limits and to one
    /// step from the last target. `Err` (and nothing sent: the last target holds) when `want`
    /// is not finite or the clamped target leaves the workspace.
    pub fn check(&mut self, want: &Joints) -> Result<Joints, Stop> {
        if let Some(j) = want.iter().position(|v| !v.is_finite()) {
            return Err(Stop::BadAction { joint: j });
        }
        // Into the limits first, then at most one step from the last target (inside the
        // limits, so the result is too: the limits are an interval).
        let t: Joints = std::array::from_fn(|j| {
            let inside = want[j].clamp(self.lower[j], self.upper[j]);
            self.last[j] + (inside - self.last[j]).clamp(-self.max_step, self.max_step)
        });
        for (what, p) in self.checkpoints(&t) {
            if !self.inside(&p) {
                return Err(Stop::Workspace { what, position: p });
            }
        }
        self.last = t;
        Ok(t)
    }

    /// Whether the measured current is within its limits.
    pub fn check_current(&self, current: &Joints) -> Result<(), Stop> {
        for j in 0..DOF {
            if !current[j].is_finite() || current[j].abs() > self.max_current[j] {
                return Err(Stop::Current {
                    joint: j,
                    amps: current[j],
                });
            }
        }
        Ok(())
    }

    /// Whether a target satisfies every limit the layer enforces (for tests: any target the
    /// layer emits does).
    pub fn admissible(&self, prev: &Joints, t: &Joints) -> bool {
        (0..DOF).all(|j| {
            t[j].is_finite()
                && t[j] >= self.lower[j] - 1e-12
                && t[j] <= self.upper[j] + 1e-12
                && (t[j] - prev[j]).abs() <= self.max_step + 1e-12
        }) && self.checkpoints(t).iter().all(|(_, p)| self.inside(p))
    }
}
