//! The scripted reposition's outward push (issue 17): a box placed nearer the robot than its
//! grasp region cannot be squeezed where it stands (the upper arm's elbow housing, which
//! presses the near face in the squeeze, would land on its top) and the sweep only pulls boxes
//! in. The arm folds its elbow the other way (the push posture [`PUSH_Q`]: upper arm up,
//! forearm down, wrist 3's flange facing away from the robot), comes down in front of the
//! box's near face, and pushes the box outward with the wrist-3 region until it lies
//! [`EXIT`] beyond its region; then it backs up, unfolds to the home pose and the ordinary
//! approach and sweep take over.
//!
//! Like the rest of the scripted controller this is a state-feedback law on the teacher
//! observation alone (joint positions, the wrist-3 region in the box frame, the planar target
//! error and ξ^R), so a network can imitate it; the kinematic model turns the box-frame
//! targets of the wrist-3 region into joint targets by inverse kinematics.

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use super::episode::in_squeeze_posture;
use super::obs::at::{P_U, P_W, Q, SIZE};
use super::scripted::joint_step;
use super::state::{TaskGeometry, SIZE_SCALE};
use crate::config::{Config, TaskSection};
use crate::robot::{Joints, RobotModel};

/// A box whose centre lies more than this (m) nearer the robot than its own grasp region (the
/// region at the box's bearing, along that region's x) is pushed out. Boxes from 2 cm inside
/// their region (`configs/wide-home.toml`) are left to the sweep, as before.
pub const NEAR: f64 = -0.03;
/// The push goes on until the box centre is this far (m) beyond its region: where the ordinary
/// approach and sweep work best (3–6 cm beyond: 200/200 from home).
pub const EXIT: f64 = 0.045;
/// Height (m) of the wrist-3 region's centre above the table while pushing: low enough that
/// the push cannot tip a 0.185 m deep box (it tips above d / 2μ ≈ 0.15 m at μ = 0.6), high
/// enough that a network imitating the law clears the table (wrist 3's housing is 3.8 cm in
/// radius). 200 episodes of seed 5, boxes 4–12 cm nearer, ±0.785 rad: 196 successes at 0.10,
/// 199 at 0.12, 197 at 0.13; the whole band 167 / 171 / 171. A teacher cloned from the law at
/// 0.10 ended 610 of 1,000 episodes in robot–table contact.
pub const PUSH_HEIGHT: f64 = 0.12;
/// Height (m) above the box top at which the wrist-3 region lines up before coming down.
pub const HOVER: f64 = 0.10;
/// How far (m) in front of the near face the wrist-3 region lines up.
pub const STANDOFF: f64 = 0.07;
/// The push's target lies this far (m) inside the near face: the arm follows it at a speed set
/// by the joint-target rate.
pub const PUSH_DEPTH: f64 = 0.02;
/// Figures below: `cargo run --release --example rep_sweep -- C 200 5` with the named start
/// band in `C`, the constant temporarily changed (this 2-core AMD EPYC, 2026-12-23).
///
/// The pushing point moves this far (m) sideways per radian of box yaw error, so that the push
/// turns the box square (a push off the centre line turns the box away from the pusher's side),
/// at most to [`EDGE_MARGIN`] from the face's edge. Boxes 4–12 cm nearer than their region,
/// turned ±0.785 rad (`configs/wide-home.toml` with those `start_dx`, `start_dyaw`), 200
/// episodes, seed 5: 70 successes at −0.15 m/rad, 105 at 0, 133 at 0.15, 136 at 0.3, 137 at
/// 0.6 (before the flange stopped turning with the face and the box's yaw was read off the
/// two regions); margins of 0.02 and 0 m scored no better than 0.04 on the whole band.
pub const STEER: f64 = 0.3;
pub const EDGE_MARGIN: f64 = 0.04;
/// A box turned more than this (rad, against its own region) and less than [`SQUARE_LIMIT`]
/// (m) beyond its region is pushed too, until its yaw error is under [`SQUARED`] (the sweep and
/// its press handle ±0.3 rad): coming down onto a box turned past ≈ 0.45 rad the forearm or
/// wrist 1 meets its corner. A box farther out has no room to be pushed: the arm reaches behind
/// a far face only to ≈ 0.18 m beyond the region. Band −12…+18 cm, ±0.785 rad, 200 episodes,
/// seed 5: 149 successes without it, 163 with it at 0.3 rad (161–164 for limits 0.12–0.19
/// and 0.15 or 0.25 for the squared yaw), 164 at 0.35 and 0.4; at 0.3 it cost
/// `configs/wide-home.toml` (±0.3 rad) 4 of its 190, at 0.35 one (seed 11: 181 → 181).
///
/// [`SQUARE_LIMIT`] was 0.16 until 2026-12-24: a box that squared slowly (in the failures seen,
/// mostly boxes turned clockwise, negative yaw error) was pushed out to ≈ 0.19 m beyond its region,
/// where the sweep can no longer pull it in, and timed out. On `configs/table-home.toml` (the band
/// from 21 cm nearer to 12 cm beyond, ±0.45 rad of arc, ±0.785 rad of yaw), 200 episodes, seeds 5 /
/// 11: 184 / 176 at 0.16, 182 / 176 at 0.20, **188 / 182** at 0.12, 186 / 183 at 0.10, 183 / 183 at
/// 0.08; on seed 23 (not used to choose) 181 at 0.16, 189 at 0.12. `configs/wide-home.toml` at seed
/// 5: 189 at both.
pub const TURNED: f64 = 0.35;
pub const SQUARED: f64 = 0.25;
pub const SQUARE_LIMIT: f64 = 0.12;
/// The elbow joint below this (rad) means the arm is in the push posture's family (the squeeze
/// and home have it at 0.509 and 0).
pub const FOLDED: f64 = -0.4;
/// Joint-target rate while moving between the push posture and home (action units).
pub const RATE: f64 = 0.6;
/// The push posture: its inverse-kinematics branch (only the shoulder pan follows the box).
pub const PUSH_Q: Joints = [0.0, 4.498, -2.507, 4.292, -1.570, -1.571];
/// The default home pose when the config has no `[task.start_home]`.
const HOME_Q: Joints = [0.0, 3.0 * FRAC_PI_2, 0.0, 3.0 * FRAC_PI_2, FRAC_PI_2, 0.0];

/// What the push-out needs besides the observation: the kinematic model, the task frame and
/// the regions, the home pose.
#[derive(Debug, Clone)]
pub struct PushOut {
    model: RobotModel,
    geometry: TaskGeometry,
    mount: Isometry3<f64>,
    /// The wrist-3 region's centre in the flange frame.
    w3_in_flange: Vector3<f64>,
    home: Joints,
    scale: f64,
}

/// Where a box stands, read off a reposition observation.
#[derive(Debug, Clone, Copy)]
pub struct BoxReading {
    /// Box pose in the world (its yaw only: the box stands on the table).
    pub pose: Isometry3<f64>,
    pub size: [f64; 3],
    /// The wrist-3 region's centre in the box frame.
    pub w3: Vector3<f64>,
    /// Yaw error against the box's own region (rad, modulo 180°, in [−π/2, π/2]).
    pub yaw_err: f64,
    /// Planar target error along the box's own region's x (m; the region at the box's bearing).
    pub ex_own: f64,
}

impl PushOut {
    pub fn new(cfg: &Config) -> Self {
        let model = RobotModel::builtin(cfg.robot.model);
        let geometry = TaskGeometry::new(cfg, &model);
        let z = [0.0; 6];
        let w3 = model.body_poses(&z)[6] * geometry.wrist3_local;
        let w3_in_flange = (model.flange_pose(&z).inverse() * w3).coords;
        PushOut {
            model,
            geometry,
            mount: crate::sim::mount_pose(cfg),
            w3_in_flange,
            home: cfg.task.start_home.map_or(HOME_Q, |h| h.q),
            scale: cfg.sim.action_scale,
        }
    }

    /// The box's pose and its errors against its own region, from the observation alone.
    pub fn read(&self, o: &[f32]) -> BoxReading {
        let q: Joints = std::array::from_fn(|i| o[Q + i] as f64);
        let size: [f64; 3] = std::array::from_fn(|i| o[SIZE + i] as f64 * SIZE_SCALE);
        let at = |k: usize| Vector3::new(o[k] as f64, o[k + 1] as f64, o[k + 2] as f64);
        let (w3, up) = (at(P_W), at(P_U));
        let g = &self.geometry;
        // Both regions are known in the world (kinematics) and in the box frame (observation):
        // the turn between the two gives the box's yaw without ξ^R's 90° ambiguity.
        let bodies = self.model.body_poses(&q);
        let w3_world = self.mount * (bodies[6] * g.wrist3_local);
        let up_world = self.mount * (bodies[2] * g.upper_local);
        let (dw, db) = (w3_world - up_world, w3 - up);
        let yaw_world = dw.y.atan2(dw.x) - db.y.atan2(db.x);
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_world);
        let centre = w3_world - rot * w3;
        let pose = Isometry3::from_parts(centre.coords.into(), rot);
        let in_t = g.task.inverse() * centre;
        let x_t = g.task.inverse().rotation * (rot * Vector3::x());
        let c = crate::config::region_centre(g.region_reference, &size);
        let xy = [in_t.x, in_t.y];
        let own = g.box_region_pan(&c, xy);
        let (eps, yaw_err) = g.region_errors(&c, xy, x_t.y.atan2(x_t.x), own);
        BoxReading {
            pose,
            size,
            w3,
            yaw_err,
            ex_own: eps[0],
        }
    }

    /// The push-out's action for a reposition observation, or `None` where the ordinary
    /// approach and sweep act: an arm that is not folded, in front of a box that is neither
    /// nearer than [`NEAR`] nor turned past [`TURNED`] (or an arm already in the squeeze
    /// posture, sweeping). A folded arm pushes while it is in front of the near face and the
    /// box is short of [`EXIT`] (or not yet [`SQUARED`]); then it backs off, rises and unfolds
    /// to home at its present pan.
    pub fn action(&self, t: &TaskSection, o: &[f32]) -> Option<[f32; 6]> {
        let q: Joints = std::array::from_fn(|i| o[Q + i] as f64);
        let folded = q[2] < FOLDED;
        if !folded && in_squeeze_posture(t, &q) {
            // Sweeping (and every step of the profiles' reposition): no kinematics needed.
            return None;
        }
        let b = self.read(o);
        let [sx, _, sz] = b.size;
        let half_len = self.w3_in_flange.z.abs();
        let face = -sx / 2.0 - half_len;
        let p = b.w3;
        let in_front = p.x < face + 0.03;
        let turned = b.yaw_err.abs() > TURNED && b.ex_own < SQUARE_LIMIT;
        if !folded {
            if b.ex_own < NEAR || turned {
                return Some(self.push(&q, &b, face));
            }
            return None;
        }
        let squaring = b.yaw_err.abs() > SQUARED && b.ex_own < SQUARE_LIMIT;
        if in_front && (b.ex_own < EXIT || squaring) {
            return Some(self.push(&q, &b, face));
        }
        // Retreat: back off and up clear of the box, then unfold to home at the present pan.
        if p.z < sz / 2.0 + 0.05 {
            let target = Vector3::new((p.x - 0.08).min(face - 0.08), p.y, sz / 2.0 + HOVER + 0.05);
            return Some(self.reach(&q, &b, target).unwrap_or([0.0; 6]));
        }
        let mut home = self.home;
        home[0] = q[0];
        Some(self.toward(&q, &home))
    }

    /// Line up in front of the near face, come down, push.
    fn push(&self, q: &Joints, b: &BoxReading, face: f64) -> [f32; 6] {
        let [_, sy, sz] = b.size;
        let p = b.w3;
        let side = (sy / 2.0 - EDGE_MARGIN).max(0.0);
        let ys = (STEER * b.yaw_err).clamp(-side, side);
        let zp = -sz / 2.0 + PUSH_HEIGHT;
        let low = p.z < zp + 0.03;
        let lined = (p.y - ys).abs() < 0.03;
        let target = if low && p.x < face + 0.015 {
            if lined {
                Vector3::new(p.x.max(face) + PUSH_DEPTH, ys, zp)
            } else {
                Vector3::new(p.x.min(face - 0.02), ys, zp)
            }
        } else if p.x < face - 0.03 && (p.y - ys).abs() < 0.05 && p.x > face - STANDOFF - 0.05 {
            Vector3::new(face - 0.05, ys, zp)
        } else {
            Vector3::new(face - STANDOFF, ys, sz / 2.0 + HOVER)
        };
        self.reach(q, b, target).unwrap_or([0.0; 6])
    }

    /// Joint targets that bring the wrist-3 region to `target` (box frame) with the flange
    /// facing along the x of the box's own region (not turned with the box: a flange turned
    /// with a box turned ±45° swung wrist 1's housing onto the box's near corner, and 74 of 200
    /// pushes of boxes 4–12 cm nearer had unintended contact; facing the region's x, 5), on the
    /// push posture's branch (upper arm up, elbow folded back, wrist 2 turned: [`PUSH_Q`]).
    fn reach(&self, q: &Joints, b: &BoxReading, target: Vector3<f64>) -> Option<[f32; 6]> {
        // The flange's z axis along the region's x; its x axis down.
        let face_out = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2);
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -b.yaw_err)
            * b.pose.rotation
            * face_out;
        let w3_world = b.pose * Point3::from(target);
        let flange_world = w3_world - rot * self.w3_in_flange;
        let flange = self.mount.inverse() * Isometry3::from_parts(flange_world.coords.into(), rot);
        let mut seed = PUSH_Q;
        seed[0] = q[0];
        let sols = self.model.inverse_kinematics(&flange, &seed).ok()?;
        let s = sols
            .into_iter()
            .find(|s| s[1] > 3.6 && s[2] < 0.0 && s[4] < 0.0)?;
        Some(self.toward(q, &s))
    }

    fn toward(&self, q: &Joints, target: &Joints) -> [f32; 6] {
        std::array::from_fn(|i| joint_step(q[i], target[i], self.scale, RATE))
    }
}
