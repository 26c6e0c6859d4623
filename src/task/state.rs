//! The privileged task state read off the simulator: the task frame T, the box in T, the two
//! designated grasp regions in the box frame B, contact forces in B, clearance, target and yaw
//! errors (docs/CONTRACT.md §1–3). Everything a teacher observation, reward or termination needs.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::config::Config;
use crate::robot::{Joints, RobotModel};
use crate::sim::SimWorld;

/// Normalisation of the privileged channels (one definition, used by every observation).
pub const FORCE_SCALE: f64 = 50.0;
pub const TARGET_SCALE: f64 = 0.1;
pub const SIZE_SCALE: f64 = 0.3;

/// Where the task frame and the designated regions are.
#[derive(Debug, Clone)]
pub struct TaskGeometry {
    /// Task frame T in the world: on the table top at `scene.task_origin_xy`, z up (table
    /// normal), x away from the robot base.
    pub task: Isometry3<f64>,
    /// Centre of the wrist-3 region in the wrist-3 body frame.
    pub wrist3_local: Point3<f64>,
    /// Centre of the upper-arm region (its elbow housing) in the upper-arm body frame.
    pub upper_local: Point3<f64>,
    pub torque_limit: Joints,
    pub lift_height: f64,
    /// The footprint whose grasp region is centred on T's origin (`task.region_reference`).
    pub region_reference: Option<[f64; 2]>,
    /// The pan range of grasp regions that turn about the robot base (`task.region_pan`).
    pub region_pan: Option<[f64; 2]>,
    /// The robot base (world origin) in T, x and y (m).
    pub base_xy: [f64; 2],
}

impl TaskGeometry {
    pub fn new(cfg: &Config, model: &RobotModel) -> Self {
        let s = &cfg.scene;
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), s.table_tilt);
        let table_top = Isometry3::from_parts(
            Translation3::new(s.table_center_xy[0], s.table_center_xy[1], 0.0),
            tilt,
        );
        let off = Vector3::new(
            s.task_origin_xy[0] - s.table_center_xy[0],
            s.task_origin_xy[1] - s.table_center_xy[1],
            0.0,
        );
        let task = table_top * Isometry3::translation(off.x, off.y, 0.0);
        let centre = |body: usize, pick: &dyn Fn(&str) -> bool| -> Point3<f64> {
            let cs: Vec<_> = model.colliders.iter().filter(|(b, _)| *b == body).collect();
            let c = cs
                .iter()
                .find(|(_, c)| pick(&c.name))
                .or(cs.last())
                .map(|(_, c)| c.origin.translation.vector)
                .unwrap_or_default();
            Point3::from(c)
        };
        TaskGeometry {
            task,
            wrist3_local: centre(6, &|_| true),
            upper_local: centre(2, &|n| n.contains("elbow")),
            torque_limit: cfg.sim.torque_limit,
            lift_height: cfg.task.lift_height,
            region_reference: cfg.task.region_reference,
            region_pan: cfg.task.region_pan,
            base_xy: {
                let b = task.inverse() * Point3::origin();
                [b.x, b.y]
            },
        }
    }

    /// The pan (rad, relative to the squeeze pose's) of the grasp region an arm at shoulder pan
    /// `q0` squeezes in: `q0 − SQUEEZE_Q[0]` clamped to `region_pan`; 0 without `region_pan`.
    pub fn arm_region_pan(&self, q0: f64) -> f64 {
        self.region_pan.map_or(0.0, |[lo, hi]| {
            (q0 - super::episode::SQUEEZE_Q[0]).clamp(lo, hi)
        })
    }

    /// The pan (rad) of the grasp region nearest a box centred at `xy` in T: the bearing about
    /// the robot base that carries the region's `centre` onto the box's, clamped to
    /// `region_pan`; 0 without `region_pan`.
    pub fn box_region_pan(&self, centre: &[f64; 2], xy: [f64; 2]) -> f64 {
        self.region_pan.map_or(0.0, |[lo, hi]| {
            let b = self.base_xy;
            let bearing = |v: [f64; 2]| (v[1] - b[1]).atan2(v[0] - b[0]);
            let d = bearing(xy) - bearing(*centre);
            let d = d - std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
            d.clamp(lo, hi)
        })
    }

    /// The planar target error and the yaw error (mod 180°) of a box centred at `xy` in T with
    /// yaw `yaw`, against the grasp region centred at `centre` in T turned about the robot base
    /// by `pan` (rad), measured in the turned region's axes.
    pub fn region_errors(
        &self,
        centre: &[f64; 2],
        xy: [f64; 2],
        yaw: f64,
        pan: f64,
    ) -> ([f64; 2], f64) {
        let b = self.base_xy;
        let rc = [centre[0] - b[0], centre[1] - b[1]];
        let rb = [xy[0] - b[0], xy[1] - b[1]];
        let (s, c) = pan.sin_cos();
        // The box centre turned back by the pan about the base, relative to the unturned centre.
        let back = [c * rb[0] + s * rb[1], -s * rb[0] + c * rb[1]];
        ([back[0] - rc[0], back[1] - rc[1]], wrap_half(yaw - pan))
    }
}

/// The privileged state at one policy step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskState {
    pub q: Joints,
    pub qd: Joints,
    pub tau: Joints,
    pub box_size: [f64; 3],
    /// Box pose in the task frame.
    pub box_in_task: Isometry3<f64>,
    pub v_task: Vector3<f64>,
    pub w_task: Vector3<f64>,
    /// Region centres in the box frame.
    pub p_wrist3: Vector3<f64>,
    pub p_upper: Vector3<f64>,
    /// Contact forces on the box in the box frame (normal + friction).
    pub f_wrist3: Vector3<f64>,
    pub f_upper: Vector3<f64>,
    pub f_other: Vector3<f64>,
    pub wrist3_contact: bool,
    pub upper_contact: bool,
    pub unintended_contact: bool,
    pub robot_table: bool,
    /// Lowest box point above the table (m).
    pub clearance: f64,
    /// Box centre xy in T minus its grasp region's centre (the planar target error), in the
    /// axes of the region the arm squeezes in at its present shoulder pan (`task.region_pan`;
    /// without it the one region, T's axes).
    pub eps_xy: [f64; 2],
    /// Box yaw error modulo 180°, in [−π/2, π/2], against the same region (the observation
    /// carries it as sin/cos 4ε, the paper's encoding, which cannot tell ε from ε ± 90°).
    pub yaw_err: f64,
    /// Planar distance (m) of the box centre from the nearest grasp region (the one at the
    /// box's own bearing, within `task.region_pan`): how far the box is from being graspable
    /// by any pan.
    pub region_distance: f64,
    /// Angle between the box's z axis and the table normal (rad).
    pub tilt: f64,
}

/// Wrap an angle to [−π/2, π/2]: a box standing on the table is symmetric under a half turn
/// about the vertical, not under a quarter turn (its two footprint sides differ: 31 × 26 cm and
/// 18.5 × 15.5 cm for the paper's boxes), so a box turned by 60° is 60° from its grasp, not −30°.
pub fn wrap_half(a: f64) -> f64 {
    let h = std::f64::consts::PI;
    a - h * (a / h).round()
}

impl TaskState {
    pub fn read(w: &SimWorld, g: &TaskGeometry) -> Self {
        let bp = w.box_pose();
        let box_in_task = g.task.inverse() * bp;
        let (lv, av) = w.box_velocity();
        let rt = g.task.rotation.inverse();
        let poses = w.link_poses();
        let inv = bp.inverse();
        let p_wrist3 = (inv * (poses[6] * g.wrist3_local)).coords;
        let p_upper = (inv * (poses[2] * g.upper_local)).coords;
        let k = w.contacts();
        let z_box = box_in_task.rotation * Vector3::z();
        let x_box = box_in_task.rotation * Vector3::x();
        let t = box_in_task.translation.vector;
        let box_size = w.params().box_size;
        let c = crate::config::region_centre(g.region_reference, &box_size);
        let (xy, yaw) = ([t.x, t.y], x_box.y.atan2(x_box.x));
        let (eps_xy, yaw_err) = g.region_errors(&c, xy, yaw, g.arm_region_pan(w.q()[0]));
        let (near, _) = g.region_errors(&c, xy, yaw, g.box_region_pan(&c, xy));
        TaskState {
            q: *w.q(),
            qd: *w.qd(),
            tau: *w.tau(),
            box_size,
            box_in_task,
            v_task: rt * lv,
            w_task: rt * av,
            p_wrist3,
            p_upper,
            f_wrist3: k.wrist3.total(),
            f_upper: k.upper_arm.total(),
            f_other: k.other_links.total(),
            wrist3_contact: k.wrist3.in_contact(),
            upper_contact: k.upper_arm.in_contact(),
            unintended_contact: k.unintended_box_contact(),
            robot_table: k.robot_table,
            clearance: w.box_clearance(),
            eps_xy,
            yaw_err,
            region_distance: near[0].hypot(near[1]),
            tilt: z_box.z.clamp(-1.0, 1.0).acos(),
        }
    }

    /// Planar distance of the box centre from the target (m).
    pub fn target_distance(&self) -> f64 {
        self.eps_xy[0].hypot(self.eps_xy[1])
    }
    pub fn box_speed(&self) -> f64 {
        self.v_task.norm()
    }
    /// Opposition of the two grasp forces: 1 when exactly opposed, 0 when orthogonal or aligned.
    pub fn opposition(&self) -> f64 {
        let (a, b) = (self.f_wrist3.norm(), self.f_upper.norm());
        if a < 1e-6 || b < 1e-6 {
            return 0.0;
        }
        (-self.f_wrist3.dot(&self.f_upper) / (a * b)).max(0.0)
    }
    /// Grasp quality γ ∈ [0, 1]: the weaker of the two forces relative to `force`, times opposition.
    pub fn grasp_quality(&self, force: f64) -> f64 {
        let weak = self.f_wrist3.norm().min(self.f_upper.norm());
        (weak / force).clamp(0.0, 1.0) * self.opposition()
    }
    pub fn total_force(&self) -> f64 {
        self.f_wrist3.norm() + self.f_upper.norm() + self.f_other.norm()
    }
}

#[cfg(test)]
mod tests {
    use super::wrap_half;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// A box turned by more than 45° is that far from its grasp (a quarter turn would present
    /// its other side); a half turn is the same box.
    #[test]
    fn yaw_wraps_by_half_turns_not_quarter_turns() {
        assert!((wrap_half(1.05) - 1.05).abs() < 1e-12, "60° stays 60°");
        assert!((wrap_half(-1.05) + 1.05).abs() < 1e-12);
        assert!(
            (wrap_half(PI + 0.1) - 0.1).abs() < 1e-12,
            "a half turn is the same box"
        );
        assert!((wrap_half(-PI - 0.1) + 0.1).abs() < 1e-12);
        assert!((wrap_half(3.0 * PI + 0.2) - 0.2).abs() < 1e-9);
        for a in [-7.0, -3.0, -FRAC_PI_2, 0.0, 0.3, FRAC_PI_2, 2.0, 9.0] {
            let w = wrap_half(a);
            assert!(w.abs() <= FRAC_PI_2 + 1e-12, "{a} → {w}");
            assert!(((a - w) / PI - ((a - w) / PI).round()).abs() < 1e-9);
        }
    }
}
