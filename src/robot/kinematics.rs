//! Forward kinematics of every body and link frame, and the geometric Jacobian of the flange.

use nalgebra::{Isometry3, Matrix6, UnitQuaternion, Vector3};

use super::model::{Joints, RobotModel, DOF};

impl RobotModel {
    /// Poses of bodies 0 (base, identity) to 6 in the base frame.
    pub fn body_poses(&self, q: &Joints) -> [Isometry3<f64>; DOF + 1] {
        let mut out = [Isometry3::identity(); DOF + 1];
        for i in 0..DOF {
            let j = &self.joints[i];
            out[i + 1] = out[i] * j.origin * UnitQuaternion::from_axis_angle(&j.axis, q[i]);
        }
        out
    }

    /// Every collision shape with its pose, for an arm whose base is at `base` (visualisation).
    pub fn collider_poses(
        &self,
        base: &Isometry3<f64>,
        q: &Joints,
    ) -> Vec<(String, super::Shape, Isometry3<f64>)> {
        let poses = self.body_poses(q);
        self.colliders
            .iter()
            .map(|(b, c)| (c.name.clone(), c.shape, base * poses[*b] * c.origin))
            .collect()
    }

    /// Pose of every URDF link frame, in chain order.
    pub fn link_poses(&self, q: &Joints) -> Vec<(String, Isometry3<f64>)> {
        let bodies = self.body_poses(q);
        self.links
            .iter()
            .map(|l| (l.name.clone(), bodies[l.body] * l.offset))
            .collect()
    }

    /// Pose of the flange (`tool0`).
    pub fn flange_pose(&self, q: &Joints) -> Isometry3<f64> {
        self.body_poses(q)[DOF] * self.flange
    }

    /// World positions and unit axes of the six joints.
    pub fn joint_axes(&self, q: &Joints) -> [(Vector3<f64>, Vector3<f64>); DOF] {
        let bodies = self.body_poses(q);
        std::array::from_fn(|i| {
            (
                bodies[i + 1].translation.vector,
                bodies[i + 1].rotation * self.joints[i].axis.into_inner(),
            )
        })
    }

    /// Geometric Jacobian of the flange origin: rows 0..3 linear, 3..6 angular velocity, base frame.
    pub fn jacobian(&self, q: &Joints) -> Matrix6<f64> {
        let p = self.flange_pose(q).translation.vector;
        let mut jac = Matrix6::zeros();
        for (i, (pi, zi)) in self.joint_axes(q).iter().enumerate() {
            let lin = zi.cross(&(p - pi));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(zi);
        }
        jac
    }
}

/// Quaternion as `[w, x, y, z]` with w ≥ 0.
pub fn quat_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.coords; // x, y, z, w
    let s = if c.w < 0.0 { -1.0 } else { 1.0 };
    [s * c.w, s * c.x, s * c.y, s * c.z]
}
