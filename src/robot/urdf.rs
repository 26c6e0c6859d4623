//! URDF → [`RobotModel`]: walks the chain from the root link to `tool0`, merges fixed joints into
//! their parent body and requires exactly six revolute joints on the way.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use super::model::{
    Collider, Inertial, Joint, JointLimits, LinkFrame, ModelName, RobotModel, Shape, DOF,
};
use super::{Result, RobotError};

/// The link whose frame is the flange.
pub const FLANGE_LINK: &str = "tool0";

impl RobotModel {
    /// Load one of the shipped models (their URDFs are compiled in and checked by the tests).
    pub fn builtin(name: ModelName) -> Self {
        parse_urdf(name.urdf(), name.as_str()).expect("shipped URDF is valid (checked by tests)")
    }
}

/// Read and parse a URDF file.
pub fn load_urdf_file(path: &Path) -> Result<RobotModel> {
    let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_urdf(&text, &path.display().to_string())
}

/// URDF pose (xyz, rpy as fixed-axis roll-pitch-yaw) → isometry.
pub fn pose_to_iso(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

fn structure(origin: &str, message: impl Into<String>) -> RobotError {
    RobotError::Structure {
        origin: origin.to_string(),
        message: message.into(),
    }
}

/// Parse URDF text; `origin` names the source in error messages. The steps: find the chain
/// from the root link to the flange ([`Chain::find`]), check its joints ([`Chain::check`]),
/// place every link on a body ([`Placement::walk`]), and merge each body's links into its mass
/// properties and colliders ([`BodyParts::collect`]).
pub fn parse_urdf(text: &str, origin: &str) -> Result<RobotModel> {
    let robot = urdf_rs::read_from_string(text).map_err(|source| RobotError::Urdf {
        origin: origin.to_string(),
        source,
    })?;
    let chain = Chain::find(&robot, origin)?;
    chain.check(&robot, origin)?;
    let placed = Placement::walk(&robot, &chain, origin)?;
    let parts = BodyParts::collect(&chain, &placed, origin)?;
    for (k, inr) in parts.inertials.iter().enumerate() {
        if !(inr.mass > 0.0) {
            return Err(structure(
                origin,
                format!("body after joint '{}' has no mass", placed.joints[k].name),
            ));
        }
    }
    let (fbody, flange) = placed.frames[FLANGE_LINK];
    if fbody != DOF {
        return Err(structure(
            origin,
            format!("'{FLANGE_LINK}' is not attached after the last joint"),
        ));
    }
    let joints: [Joint; DOF] = placed
        .joints
        .try_into()
        .map_err(|_| structure(origin, "joint count"))?;
    Ok(RobotModel {
        name: robot.name.clone(),
        joints,
        inertials: parts.inertials,
        colliders: parts.colliders,
        links: parts.link_frames,
        flange,
        gravity: Vector3::new(0.0, 0.0, -9.81),
    })
}

/// The links by name, and the joint path from the one root link to the flange.
struct Chain<'a> {
    links: HashMap<&'a str, &'a urdf_rs::Link>,
    root: &'a str,
    path: Vec<&'a urdf_rs::Joint>,
}

impl<'a> Chain<'a> {
    fn find(robot: &'a urdf_rs::Robot, origin: &str) -> Result<Self> {
        let links: HashMap<&str, &urdf_rs::Link> =
            robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        let mut parent_of: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
        for j in &robot.joints {
            for end in [&j.parent.link, &j.child.link] {
                if !links.contains_key(end.as_str()) {
                    return Err(structure(
                        origin,
                        format!("joint '{}' names unknown link '{}'", j.name, end),
                    ));
                }
            }
            if parent_of.insert(j.child.link.as_str(), j).is_some() {
                return Err(structure(
                    origin,
                    format!("link '{}' has two parent joints", j.child.link),
                ));
            }
        }
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !parent_of.contains_key(n))
            .collect();
        if roots.len() != 1 {
            return Err(structure(
                origin,
                format!("expected one root link, found {:?}", roots),
            ));
        }
        if !links.contains_key(FLANGE_LINK) {
            return Err(structure(
                origin,
                format!("no '{FLANGE_LINK}' link (the flange frame)"),
            ));
        }
        // Path root → tool0.
        let mut path: Vec<&urdf_rs::Joint> = Vec::new();
        let mut cur = FLANGE_LINK;
        while let Some(j) = parent_of.get(cur) {
            path.push(j);
            cur = j.parent.link.as_str();
            if path.len() > robot.joints.len() {
                return Err(structure(origin, "joint graph has a cycle"));
            }
        }
        path.reverse();
        Ok(Chain {
            links,
            root: roots[0],
            path,
        })
    }

    /// Exactly six revolute (or continuous) joints on the path; every other joint fixed.
    fn check(&self, robot: &urdf_rs::Robot, origin: &str) -> Result<()> {
        let movable: Vec<&&urdf_rs::Joint> = self
            .path
            .iter()
            .filter(|j| j.joint_type != urdf_rs::JointType::Fixed)
            .collect();
        if movable.len() != DOF {
            return Err(structure(
                origin,
                format!(
                    "expected {DOF} revolute joints from '{}' to '{FLANGE_LINK}', found {}",
                    self.root,
                    movable.len()
                ),
            ));
        }
        for j in &movable {
            if !matches!(
                j.joint_type,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous
            ) {
                return Err(structure(
                    origin,
                    format!(
                        "joint '{}' is {:?}; only revolute joints are supported",
                        j.name, j.joint_type
                    ),
                ));
            }
        }
        // Every other joint must be fixed (side branches are merged).
        for j in &robot.joints {
            if j.joint_type != urdf_rs::JointType::Fixed
                && !self.path.iter().any(|p| p.name == j.name)
            {
                return Err(structure(
                    origin,
                    format!(
                        "movable joint '{}' is not on the chain to '{FLANGE_LINK}'",
                        j.name
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Every link's (body, offset in that body), the revolute joints in chain order, and the link
/// order (chain first, then fixed side branches).
struct Placement {
    frames: HashMap<String, (usize, Isometry3<f64>)>,
    joints: Vec<Joint>,
    order: Vec<String>,
}

impl Placement {
    fn walk(robot: &urdf_rs::Robot, chain: &Chain, origin: &str) -> Result<Self> {
        let mut frames: HashMap<String, (usize, Isometry3<f64>)> = HashMap::new();
        frames.insert(chain.root.to_string(), (0, Isometry3::identity()));
        let mut joints: Vec<Joint> = Vec::with_capacity(DOF);
        let mut order: Vec<String> = vec![chain.root.to_string()];
        // The path first so body indices follow the chain, then fixed side branches.
        for j in &chain.path {
            let (pbody, poff) = frames[&j.parent.link];
            let origin_pose = poff * pose_to_iso(&j.origin);
            if j.joint_type == urdf_rs::JointType::Fixed {
                frames.insert(j.child.link.clone(), (pbody, origin_pose));
            } else {
                joints.push(revolute(j, origin_pose, origin)?);
                frames.insert(j.child.link.clone(), (joints.len(), Isometry3::identity()));
            }
            order.push(j.child.link.clone());
        }
        // Fixed side branches (e.g. base, sensor frames), in declaration order until all placed.
        loop {
            let mut progressed = false;
            for j in &robot.joints {
                if frames.contains_key(&j.child.link) {
                    continue;
                }
                if let Some(&(pbody, poff)) = frames.get(&j.parent.link) {
                    frames.insert(j.child.link.clone(), (pbody, poff * pose_to_iso(&j.origin)));
                    order.push(j.child.link.clone());
                    progressed = true;
                }
            }
            if !progressed {
                break;
            }
        }
        Ok(Placement {
            frames,
            joints,
            order,
        })
    }
}

/// One revolute joint of the chain, its axis and limits checked.
fn revolute(j: &urdf_rs::Joint, origin_pose: Isometry3<f64>, origin: &str) -> Result<Joint> {
    let [ax, ay, az] = j.axis.xyz.0;
    let axis = Vector3::new(ax, ay, az);
    if !(axis.norm() > 1e-9) || !axis.iter().all(|v| v.is_finite()) {
        return Err(structure(
            origin,
            format!("joint '{}' has a zero or invalid axis", j.name),
        ));
    }
    let lim = &j.limit;
    let (lower, upper) = if j.joint_type == urdf_rs::JointType::Continuous || !lim.lower.is_finite()
    {
        (-f64::INFINITY, f64::INFINITY)
    } else {
        (lim.lower, lim.upper)
    };
    if lower > upper {
        return Err(structure(
            origin,
            format!(
                "joint '{}': lower limit {lower} above upper limit {upper}",
                j.name
            ),
        ));
    }
    if !(lim.velocity > 0.0) || !(lim.effort > 0.0) {
        return Err(structure(
            origin,
            format!(
                "joint '{}': velocity and effort limits must be positive",
                j.name
            ),
        ));
    }
    Ok(Joint {
        name: j.name.clone(),
        origin: origin_pose,
        axis: Unit::new_normalize(axis),
        limits: JointLimits {
            lower,
            upper,
            velocity: lim.velocity,
            effort: lim.effort,
        },
        damping: j.dynamics.as_ref().map(|d| d.damping).unwrap_or(0.0),
    })
}

/// Mass properties of bodies 1..=6 (fixed children merged in), colliders and link frames.
struct BodyParts {
    inertials: [Inertial; DOF],
    colliders: Vec<(usize, Collider)>,
    link_frames: Vec<LinkFrame>,
}

impl BodyParts {
    fn collect(chain: &Chain, placed: &Placement, origin: &str) -> Result<Self> {
        let mut inertials = [Inertial::zero(); DOF];
        let mut colliders = Vec::new();
        let mut link_frames = Vec::new();
        for name in &placed.order {
            let (body, off) = placed.frames[name];
            let l = chain.links[name.as_str()];
            link_frames.push(LinkFrame {
                name: name.clone(),
                body,
                offset: off,
            });
            let inr = &l.inertial;
            if inr.mass.value < 0.0 || !inr.mass.value.is_finite() {
                return Err(structure(
                    origin,
                    format!(
                        "link '{name}': mass {} is not a non-negative number",
                        inr.mass.value
                    ),
                ));
            }
            if body > 0 && inr.mass.value > 0.0 {
                let i = &inr.inertia;
                let local = Inertial {
                    mass: inr.mass.value,
                    com: Vector3::zeros(),
                    inertia: Matrix3::new(
                        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
                    ),
                };
                let placed = local.transformed(&(off * pose_to_iso(&inr.origin)));
                inertials[body - 1] = inertials[body - 1].combined(&placed);
            }
            for (k, c) in l.collision.iter().enumerate() {
                colliders.push((
                    body,
                    Collider {
                        name: c.name.clone().unwrap_or_else(|| format!("{name}_{k}")),
                        link: name.clone(),
                        shape: shape(&c.geometry, name, origin)?,
                        origin: off * pose_to_iso(&c.origin),
                    },
                ));
            }
        }
        Ok(BodyParts {
            inertials,
            colliders,
            link_frames,
        })
    }
}

/// A URDF collision geometry as a primitive shape (meshes are refused).
fn shape(g: &urdf_rs::Geometry, link: &str, origin: &str) -> Result<Shape> {
    Ok(match g {
        urdf_rs::Geometry::Box { size } => Shape::Box { size: size.0 },
        urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
        urdf_rs::Geometry::Mesh { filename, .. } => {
            return Err(structure(
                origin,
                format!(
                    "link '{link}': mesh collision '{filename}' is not supported; use primitives"
                ),
            ))
        }
    })
}
