//! The robot model: a serial chain of six revolute joints with inertias, limits and primitive
//! collision shapes, in the frame conventions of UR's ROS description (see `assets/`).

use nalgebra::{Isometry3, Matrix3, Unit, Vector3};

/// Number of actuated joints of every supported arm.
pub const DOF: usize = 6;
/// Joint-space vector of the arm.
pub type Joints = [f64; DOF];

/// The UR arms `calm` ships a description of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelName {
    Ur3e,
    /// The UR7e: UR5e kinematics and dynamics with a 7.5 kg payload rating (`ur5e` is an alias).
    Ur7e,
    Ur10e,
}

impl ModelName {
    pub const ALL: [ModelName; 3] = [ModelName::Ur3e, ModelName::Ur7e, ModelName::Ur10e];

    pub fn as_str(self) -> &'static str {
        match self {
            ModelName::Ur3e => "ur3e",
            ModelName::Ur7e => "ur7e",
            ModelName::Ur10e => "ur10e",
        }
    }

    /// Rated payload in kg (UR data sheets).
    pub fn rated_payload(self) -> f64 {
        match self {
            ModelName::Ur3e => 3.0,
            ModelName::Ur7e => 7.5,
            ModelName::Ur10e => 12.5,
        }
    }

    /// The URDF text shipped in `assets/`, compiled into the binary.
    pub fn urdf(self) -> &'static str {
        match self {
            ModelName::Ur3e => include_str!("../../assets/ur3e.urdf"),
            ModelName::Ur7e => include_str!("../../assets/ur7e.urdf"),
            ModelName::Ur10e => include_str!("../../assets/ur10e.urdf"),
        }
    }
}

impl std::str::FromStr for ModelName {
    type Err = super::RobotError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "ur3e" => Ok(ModelName::Ur3e),
            "ur5e" | "ur7e" => Ok(ModelName::Ur7e),
            "ur10e" => Ok(ModelName::Ur10e),
            other => Err(super::RobotError::UnknownModel(other.to_string())),
        }
    }
}

impl std::fmt::Display for ModelName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Position, velocity and effort limits of one joint (rad, rad/s, N·m).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct JointLimits {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

/// One revolute joint of the chain.
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    /// Pose of the joint frame in the parent body's frame at q = 0 (fixed joints merged in).
    pub origin: Isometry3<f64>,
    /// Rotation axis in the joint (= child body) frame.
    pub axis: Unit<Vector3<f64>>,
    pub limits: JointLimits,
    /// Viscous damping from the URDF `<dynamics>` tag (N·m·s/rad).
    pub damping: f64,
}

/// Mass properties of a body, in that body's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    pub mass: f64,
    pub com: Vector3<f64>,
    /// Inertia about the centre of mass, axes of the body frame (kg·m²).
    pub inertia: Matrix3<f64>,
}

impl Inertial {
    pub fn zero() -> Self {
        Inertial {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }
    }

    /// This inertial expressed in a parent frame in which its own frame has pose `pose`.
    pub fn transformed(&self, pose: &Isometry3<f64>) -> Self {
        let r = pose.rotation.to_rotation_matrix();
        Inertial {
            mass: self.mass,
            com: pose.transform_point(&self.com.into()).coords,
            inertia: r.matrix() * self.inertia * r.matrix().transpose(),
        }
    }

    /// The composite of two bodies rigidly joined (both in the same frame).
    pub fn combined(&self, other: &Inertial) -> Self {
        let m = self.mass + other.mass;
        if m <= 0.0 {
            return Inertial::zero();
        }
        let com = (self.com * self.mass + other.com * other.mass) / m;
        let shift = |i: &Inertial| {
            let d = i.com - com;
            i.inertia + i.mass * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
        };
        Inertial {
            mass: m,
            com,
            inertia: shift(self) + shift(other),
        }
    }
}

/// A primitive collision shape; cylinders and capsules run along their local z axis (URDF).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum Shape {
    Box {
        size: [f64; 3],
    },
    Cylinder {
        radius: f64,
        length: f64,
    },
    /// `length` is the distance between the two hemisphere centres.
    Capsule {
        radius: f64,
        length: f64,
    },
    Sphere {
        radius: f64,
    },
}

/// A collision shape attached to a body.
#[derive(Debug, Clone)]
pub struct Collider {
    pub name: String,
    /// Name of the URDF link the shape was declared on.
    pub link: String,
    pub shape: Shape,
    /// Pose of the shape in its body's frame.
    pub origin: Isometry3<f64>,
}

/// A named URDF link frame: rigidly attached to body `body` (0 = base, i = after joint i).
#[derive(Debug, Clone)]
pub struct LinkFrame {
    pub name: String,
    pub body: usize,
    pub offset: Isometry3<f64>,
}

/// Payload at the flange: mass (kg) and centre of mass in the flange (`tool0`) frame (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Payload {
    pub mass: f64,
    pub com: Vector3<f64>,
}

/// A loaded robot: six revolute joints, bodies 0 (base) to 6 (wrist 3).
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub name: String,
    pub joints: [Joint; DOF],
    /// Mass properties of bodies 1..=6 (index 0 = body 1), fixed children merged in.
    pub inertials: [Inertial; DOF],
    /// Collision shapes of bodies 0..=6.
    pub colliders: Vec<(usize, Collider)>,
    /// Every URDF link frame, in declaration order of the chain.
    pub links: Vec<LinkFrame>,
    /// Pose of the flange (`tool0`) in body 6.
    pub flange: Isometry3<f64>,
    /// Gravity in the base frame (m/s²).
    pub gravity: Vector3<f64>,
}

impl RobotModel {
    pub fn limits(&self) -> [JointLimits; DOF] {
        std::array::from_fn(|i| self.joints[i].limits)
    }

    /// Check a joint vector against the position limits.
    pub fn within_limits(&self, q: &Joints) -> bool {
        q.iter()
            .zip(self.joints.iter())
            .all(|(v, j)| *v >= j.limits.lower - 1e-12 && *v <= j.limits.upper + 1e-12)
    }

    /// Body 6 inertial with a payload at the flange merged in.
    pub(crate) fn inertials_with(&self, payload: Option<&Payload>) -> [Inertial; DOF] {
        let mut out = self.inertials;
        if let Some(p) = payload {
            let com = self.flange.transform_point(&p.com.into()).coords;
            let extra = Inertial {
                mass: p.mass,
                com,
                inertia: Matrix3::zeros(),
            };
            out[DOF - 1] = out[DOF - 1].combined(&extra);
        }
        out
    }
}

/// Validate a slice as a finite joint vector.
pub fn joints_from_slice(what: &str, v: &[f64]) -> super::Result<Joints> {
    if v.len() != DOF {
        return Err(super::RobotError::WrongCount {
            what: what.to_string(),
            expected: DOF,
            got: v.len(),
        });
    }
    check_finite(what, v)?;
    Ok(std::array::from_fn(|i| v[i]))
}

/// Reject NaN and infinities with the index of the offending value.
pub fn check_finite(what: &str, v: &[f64]) -> super::Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(super::RobotError::NotFinite {
            what: what.to_string(),
            index: i,
            value: v[i],
        }),
        None => Ok(()),
    }
}
