//! A scripted squeeze-and-lift in the simulator: proof that the grasp layout admits the CALM lift
//! (box bottom ≥ 0.20 m for 5 s) with the project's own collision shapes, and the reference the
//! teachers will be measured against. Open loop, driven through the 30 Hz incremental-action
//! interface like a policy.
//!
//! The layout (from the planar layout search in docs/SIM.md, checked here in 3D): robot base on the
//! table top; the large paper box (0.31 × 0.26 × 0.185 m) standing 0.26 m tall, its 0.185 m side
//! along x, offset sideways (y = −0.23 m) so the forearm runs beside it; the squeeze is between
//! the elbow end of the upper-arm link and the wrist-3 flange at
//! q = [0, 2.985, 0.509, 2.616, π/2, 0]; the lift is a shoulder-lift swing.

use serde::Serialize;

use crate::config::Config;
use crate::robot::Joints;
use crate::sim::{Env, SimError, SimWorld};

/// Squeeze pose (rad).
pub const GRASP_Q: Joints = [0.0, 2.985, 0.509, 2.616, std::f64::consts::FRAC_PI_2, 0.0];
/// Wrist 1 starts this far open (rad) and closes to this far past the squeeze pose (at 0.06 the
/// heavier boxes settled against the forearm during the lift at 4 substeps).
pub const OPEN: f64 = 0.5;
pub const PAST_CONTACT: f64 = 0.10;
/// Shoulder-lift swing of the lift (rad).
pub const LIFT: f64 = 0.85;

/// The two boxes of the paper's hardware trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperBox {
    /// 31 × 26 × 18.5 cm.
    Large,
    /// 26 × 18.5 × 15.5 cm.
    Small,
}

/// Where a box stands for the squeeze.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    pub paper_box: PaperBox,
    /// Box edges (m): x (the squeeze axis, away from the robot), y, z (height).
    pub size: [f64; 3],
    /// Box centre on the table (m, world).
    pub xy: [f64; 2],
}

impl Layout {
    pub fn of(b: PaperBox) -> Self {
        match b {
            // Standing 0.26 m tall, the 0.185 m side along x.
            PaperBox::Large => Layout {
                paper_box: b,
                size: [0.185, 0.31, 0.26],
                xy: [0.58, -0.23],
            },
            // Standing on end, 0.26 m tall like the large box, its 0.185 m side along x like the
            // large box's (wrist 3 meets it at the same place), its 0.155 m side along y with the
            // edge nearest the robot's base where the large box's is (y = −0.075 m): the flange
            // (y = −0.133 m) then presses 5.8 cm inside that edge, as on the large box.
            PaperBox::Small => Layout {
                paper_box: b,
                size: [0.185, 0.155, 0.26],
                xy: [0.58, -0.1525],
            },
        }
    }

    /// The joint-target schedule at time t (s): settle 1 s, close wrist 1 over 1.5 s, wait
    /// 0.5 s, lift over 3 s, hold.
    pub fn target_at(&self, t: f64) -> Joints {
        let mut q = GRASP_Q;
        q[3] += OPEN;
        if t > 1.0 {
            let f = ((t - 1.0) / 1.5).min(1.0);
            q[3] = GRASP_Q[3] + OPEN - f * (OPEN + PAST_CONTACT);
        }
        if t > 3.0 {
            let f = ((t - 3.0) / 3.0).min(1.0);
            q[1] = GRASP_Q[1] + f * LIFT;
        }
        q
    }
}

/// The scene of the scripted lift of the large box: `cfg` with the box and the arm placed as above.
pub fn squeeze_lift_config(cfg: &Config, box_mass: f64, friction: f64) -> Config {
    squeeze_lift_config_for(cfg, &Layout::of(PaperBox::Large), box_mass, friction)
}

/// The scene of the scripted lift of `layout`'s box.
pub fn squeeze_lift_config_for(
    cfg: &Config,
    layout: &Layout,
    box_mass: f64,
    friction: f64,
) -> Config {
    let mut c = cfg.clone();
    c.randomization.enabled = false;
    c.sim.sleeping = false;
    let mut pre = GRASP_Q;
    pre[3] += OPEN;
    c.sim.home_q = pre;
    c.scene.box_size = layout.size;
    c.scene.box_xy = layout.xy;
    c.scene.box_yaw = 0.0;
    c.scene.box_mass = box_mass;
    c.scene.box_link_friction = friction;
    c
}

#[derive(Debug, Clone, Serialize)]
pub struct LiftOutcome {
    pub success: bool,
    /// Highest clearance of the box's lowest corner above the table (m).
    pub max_clearance: f64,
    /// Longest continuous time with clearance ≥ 0.20 m (s).
    pub longest_hold_s: f64,
    /// Policy steps with a robot–box contact outside wrist 3 and the upper arm.
    pub unintended_contact_steps: u64,
    pub robot_table_contact_steps: u64,
    /// Bodies (0 = base … 6 = wrist 3) that made the unintended contacts.
    pub unintended_bodies: Vec<usize>,
    /// Mean squeeze (normal force from wrist 3) while lifted (N).
    pub squeeze_n: f64,
    pub policy_steps: u64,
}

/// The large box's joint-target schedule at time t (s) ([`Layout::target_at`]).
pub fn target_at(t: f64) -> Joints {
    Layout::of(PaperBox::Large).target_at(t)
}

/// Run the large box's script for `seconds` (≥ 12 for a 5 s hold), calling `on_step` after
/// every policy step.
pub fn run_squeeze_lift(
    env: &mut Env,
    seconds: f64,
    on_step: impl FnMut(&Env, &Joints) -> Result<(), SimError>,
) -> Result<LiftOutcome, SimError> {
    run_squeeze_lift_for(env, &Layout::of(PaperBox::Large), seconds, on_step)
}

/// Run `layout`'s script in an env made from [`squeeze_lift_config_for`].
pub fn run_squeeze_lift_for(
    env: &mut Env,
    layout: &Layout,
    seconds: f64,
    mut on_step: impl FnMut(&Env, &Joints) -> Result<(), SimError>,
) -> Result<LiftOutcome, SimError> {
    let cfg = env.config().clone();
    let s = cfg.sim.action_scale;
    let n = (seconds * cfg.sim.policy_hz).round() as u64;
    let mut tr = LiftTracker::new();
    for k in 0..n {
        let t_next = (k + 1) as f64 / cfg.sim.policy_hz;
        let want = layout.target_at(t_next);
        let cur = *env.world().target_q();
        let a: Joints = std::array::from_fn(|i| {
            ((want[i] - cur[i]) / s).clamp(-cfg.sim.action_clip, cfg.sim.action_clip)
        });
        env.step(&a)?;
        on_step(env, &a)?;
        tr.step(env.world(), 1.0 / cfg.sim.policy_hz);
    }
    Ok(tr.outcome())
}

/// Tracks the success criterion over a run: longest time with clearance ≥ 0.20 m and contact
/// counts, step by step.
#[derive(Debug, Default)]
pub struct LiftTracker {
    best: f64,
    hold: f64,
    max_c: f64,
    unintended: u64,
    table: u64,
    squeeze: f64,
    lifted: u64,
    bodies: u8,
    steps: u64,
}

impl LiftTracker {
    pub fn new() -> Self {
        LiftTracker {
            max_c: f64::NEG_INFINITY,
            ..Default::default()
        }
    }
    /// Account one step of length `dt` (s).
    pub fn step(&mut self, w: &SimWorld, dt: f64) {
        let c = w.box_clearance();
        let k = w.contacts();
        self.max_c = self.max_c.max(c);
        self.unintended += k.unintended_box_contact() as u64;
        self.bodies |= k.other_bodies;
        self.table += k.robot_table as u64;
        self.steps += 1;
        if c >= 0.20 {
            self.hold += dt;
            self.best = self.best.max(self.hold);
            self.squeeze += k.wrist3.normal.norm();
            self.lifted += 1;
        } else {
            self.hold = 0.0;
        }
    }
    pub fn outcome(&self) -> LiftOutcome {
        LiftOutcome {
            success: self.best >= 5.0,
            max_clearance: self.max_c,
            longest_hold_s: self.best,
            unintended_contact_steps: self.unintended,
            robot_table_contact_steps: self.table,
            unintended_bodies: (0..7).filter(|b| self.bodies & (1 << b) != 0).collect(),
            squeeze_n: if self.lifted > 0 {
                self.squeeze / self.lifted as f64
            } else {
                0.0
            },
            policy_steps: self.steps,
        }
    }
}
