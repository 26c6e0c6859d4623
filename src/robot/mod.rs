//! The robot: URDF models of the UR arms, forward/inverse kinematics, Jacobian and rigid-body
//! dynamics on nalgebra. No physics engine in here; `sim` builds its world from this model.

pub mod dh;
mod dynamics;
mod error;
pub mod ik;
pub mod kinematics;
pub mod model;
pub mod urdf;

pub use dh::DhParams;
pub use error::{Result, RobotError};
pub use kinematics::quat_wxyz;
pub use model::{
    check_finite, joints_from_slice, Collider, Inertial, Joint, JointLimits, Joints, LinkFrame,
    ModelName, Payload, RobotModel, Shape, DOF,
};
pub use urdf::{load_urdf_file, parse_urdf, FLANGE_LINK};

/// The UR joints in order, as UR names them.
pub const JOINT_NAMES: [&str; DOF] = ["base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3"];

/// A joint's label for plots and reports: "shoulder (1)".
pub fn joint_label(j: usize) -> String {
    format!("{} ({j})", JOINT_NAMES.get(j).copied().unwrap_or("joint"))
}
