//! Inverse kinematics: the closed-form UR solution (up to 8 branches) with a damped-least-squares
//! fallback for chains that are not in UR's layout, joint limits respected, sorted by distance to
//! a seed.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Matrix4, Vector3, Vector6};

use super::dh::DhParams;
use super::model::{Joints, RobotModel, DOF};
use super::{Result, RobotError};

/// Position tolerance a returned solution must meet (m); orientation the same in rad.
pub const IK_TOL: f64 = 1e-9;

impl RobotModel {
    /// All IK solutions of the flange pose `target` within joint limits, closest to `seed` first
    /// (each joint taken at the 2π-equivalent nearest the seed). Errors when the pose is out of
    /// reach or every solution violates a limit.
    pub fn inverse_kinematics(
        &self,
        target: &Isometry3<f64>,
        seed: &Joints,
    ) -> Result<Vec<Joints>> {
        let raw = match DhParams::from_model(self) {
            Some(dh) => analytic_ur(&dh, target, seed),
            None => self.dls_ik(target, seed, 200).into_iter().collect(),
        };
        if raw.is_empty() {
            return Err(RobotError::Unreachable(format!(
                "flange position ({:.4}, {:.4}, {:.4}) m is outside the workspace of {}",
                target.translation.x, target.translation.y, target.translation.z, self.name
            )));
        }
        let mut sols: Vec<Joints> = Vec::new();
        let mut rejected_limits = 0;
        for s in raw {
            let Some(s) = self.nearest_within_limits(&s, seed) else {
                rejected_limits += 1;
                continue;
            };
            // Polish and verify against this model's own FK.
            let s = self.polish(target, s);
            let f = self.flange_pose(&s);
            let dp = (f.translation.vector - target.translation.vector).norm();
            let dr = f.rotation.angle_to(&target.rotation);
            if dp < 1e-7 && dr < 1e-7 && !sols.iter().any(|o| dist(o, &s) < 1e-6) {
                sols.push(s);
            }
        }
        if sols.is_empty() {
            return Err(RobotError::Unreachable(if rejected_limits > 0 {
                format!("all {rejected_limits} IK solutions violate the joint limits")
            } else {
                "no IK solution reproduces the pose".into()
            }));
        }
        sols.sort_by(|a, b| dist(a, seed).total_cmp(&dist(b, seed)));
        Ok(sols)
    }

    /// Each joint moved by multiples of 2π to the value nearest the seed that lies within limits.
    fn nearest_within_limits(&self, q: &Joints, seed: &Joints) -> Option<Joints> {
        let mut out = *q;
        for i in 0..DOF {
            let lim = self.joints[i].limits;
            let base = q[i] + TAU * ((seed[i] - q[i]) / TAU).round();
            let best = [
                base,
                base - TAU,
                base + TAU,
                base - 2.0 * TAU,
                base + 2.0 * TAU,
            ]
            .into_iter()
            .filter(|v| *v >= lim.lower - 1e-12 && *v <= lim.upper + 1e-12)
            .min_by(|a, b| (a - seed[i]).abs().total_cmp(&(b - seed[i]).abs()))?;
            out[i] = best.clamp(lim.lower, lim.upper);
        }
        Some(out)
    }

    /// A few Newton steps on the full pose error to clean up round-off.
    fn polish(&self, target: &Isometry3<f64>, mut q: Joints) -> Joints {
        for _ in 0..3 {
            let e = pose_error(&self.flange_pose(&q), target);
            if e.norm() < 1e-13 {
                break;
            }
            let jac = self.jacobian(&q);
            match jac.lu().solve(&e) {
                Some(dq) if dq.norm() < 1e-3 => (0..DOF).for_each(|i| q[i] += dq[i]),
                _ => break,
            }
        }
        q
    }

    /// Damped least squares from the seed; returns a solution if it converges.
    pub fn dls_ik(&self, target: &Isometry3<f64>, seed: &Joints, iters: usize) -> Option<Joints> {
        let mut q = *seed;
        let lambda2 = 1e-4;
        for _ in 0..iters {
            let e = pose_error(&self.flange_pose(&q), target);
            if e.fixed_rows::<3>(0).norm() < IK_TOL && e.fixed_rows::<3>(3).norm() < IK_TOL {
                return Some(q);
            }
            let j = self.jacobian(&q);
            let jjt = j * j.transpose() + nalgebra::Matrix6::identity() * lambda2;
            let dq = j.transpose() * jjt.lu().solve(&e)?;
            let scale = (0.5 / dq.amax()).min(1.0);
            for i in 0..DOF {
                let l = self.joints[i].limits;
                q[i] = (q[i] + scale * dq[i]).clamp(l.lower, l.upper);
            }
        }
        None
    }
}

/// Twist-like error (linear, angular axis-angle) taking `from` to `to`, in the base frame.
pub fn pose_error(from: &Isometry3<f64>, to: &Isometry3<f64>) -> Vector6<f64> {
    let dp = to.translation.vector - from.translation.vector;
    let dr = (to.rotation * from.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

fn dist(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// Closed-form IK of the UR DH chain (Hawkins 2013), every real branch.
fn analytic_ur(dh: &DhParams, target: &Isometry3<f64>, seed: &Joints) -> Vec<Joints> {
    let t: Matrix4<f64> = target.to_homogeneous();
    let (d1, a2, a3, d4, d6) = (dh.d1, dh.a2, dh.a3, dh.d4, dh.d6);
    let p06 = Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)]);
    let z6 = Vector3::new(t[(0, 2)], t[(1, 2)], t[(2, 2)]);
    let p05 = p06 - d6 * z6;
    let r = p05.x.hypot(p05.y);
    let _ = d1;
    if r < d4.abs() - 1e-12 {
        return vec![];
    }
    let phi1 = p05.y.atan2(p05.x);
    let phi2 = (d4 / r).clamp(-1.0, 1.0).acos();
    let mut out = Vec::new();
    for s1 in [1.0, -1.0] {
        let th1 = wrap(phi1 + s1 * phi2 + PI / 2.0);
        let (sn1, cs1) = th1.sin_cos();
        let c5 = (p06.x * sn1 - p06.y * cs1 - d4) / d6;
        if c5.abs() > 1.0 + 1e-9 {
            continue;
        }
        let th5_abs = c5.clamp(-1.0, 1.0).acos();
        for s5 in [1.0, -1.0] {
            let th5 = s5 * th5_abs;
            if s5 < 0.0 && th5_abs < 1e-12 {
                continue; // same branch twice at the wrist singularity
            }
            let sn5 = th5.sin();
            // T60 = inverse of T06: its x and y columns.
            let tinv = t.try_inverse().unwrap_or(Matrix4::identity());
            let th6 = if sn5.abs() < 1e-10 {
                seed[5] // wrist singularity: θ6 is free, keep the seed's
            } else {
                let x60 = Vector3::new(tinv[(0, 0)], tinv[(1, 0)], tinv[(2, 0)]);
                let y60 = Vector3::new(tinv[(0, 1)], tinv[(1, 1)], tinv[(2, 1)]);
                ((-x60.y * sn1 + y60.y * cs1) / sn5).atan2((x60.x * sn1 - y60.x * cs1) / sn5)
            };
            let t01 = dh.link_transform(0, th1);
            let t45 = dh.link_transform(4, th5);
            let t56 = dh.link_transform(5, th6);
            let t14 = t01.try_inverse().unwrap() * t * (t45 * t56).try_inverse().unwrap();
            let p13 = t14 * nalgebra::Vector4::new(0.0, -d4, 0.0, 1.0)
                - nalgebra::Vector4::new(0.0, 0.0, 0.0, 1.0);
            let p13n = Vector3::new(p13.x, p13.y, p13.z).norm();
            let c3 = (p13n * p13n - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
            if c3.abs() > 1.0 + 1e-9 {
                continue;
            }
            let th3_abs = c3.clamp(-1.0, 1.0).acos();
            for s3 in [1.0, -1.0] {
                if s3 < 0.0 && th3_abs < 1e-12 {
                    continue;
                }
                let th3 = s3 * th3_abs;
                let th2 = -p13.y.atan2(-p13.x) + (a3 * th3.sin() / p13n).asin();
                let t12 = dh.link_transform(1, th2);
                let t23 = dh.link_transform(2, th3);
                let t34 = (t12 * t23).try_inverse().unwrap() * t14;
                let th4 = t34[(1, 0)].atan2(t34[(0, 0)]);
                out.push([th1, wrap(th2), th3, wrap(th4), th5, wrap(th6)]);
            }
        }
    }
    out
}
