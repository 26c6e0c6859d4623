//! Conversions between the project's nalgebra f64 types and rapier's glam f32 types.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};

pub fn vec_to_rapier(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

pub fn vec_from_rapier(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

pub fn quat_to_rapier(q: &UnitQuaternion<f64>) -> Rotation {
    let c = q.coords;
    Rotation::from_xyzw(c.x as f32, c.y as f32, c.z as f32, c.w as f32).normalize()
}

pub fn quat_from_rapier(q: &Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        q.w as f64, q.x as f64, q.y as f64, q.z as f64,
    ))
}

pub fn iso_to_rapier(p: &Isometry3<f64>) -> Pose {
    Pose::from_parts(
        vec_to_rapier(&p.translation.vector),
        quat_to_rapier(&p.rotation),
    )
}

pub fn iso_from_rapier(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(vec_from_rapier(p.translation)),
        quat_from_rapier(&p.rotation),
    )
}
