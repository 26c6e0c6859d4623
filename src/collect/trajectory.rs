//! Random excitation trajectories: Cartesian waypoints in a safe workspace, IK to the solution
//! nearest the previous configuration, and a quintic (minimum-jerk) time law per segment whose
//! duration respects the joint velocity and acceleration limits at a random speed fraction.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::CollectSection;
use crate::robot::{Joints, RobotModel, Shape, DOF};

/// One joint-space segment from `q0` to `q1` in `duration` s, then a pause of `dwell` s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub q0: Joints,
    pub q1: Joints,
    pub duration: f64,
    pub dwell: f64,
}

impl Segment {
    /// Commanded (q, q̇) at time t into the segment (dwell included).
    pub fn sample(&self, t: f64) -> (Joints, Joints) {
        if t >= self.duration {
            return (self.q1, [0.0; DOF]);
        }
        let s = (t / self.duration).clamp(0.0, 1.0);
        let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let dp = (30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4)) / self.duration;
        (
            std::array::from_fn(|j| self.q0[j] + p * (self.q1[j] - self.q0[j])),
            std::array::from_fn(|j| dp * (self.q1[j] - self.q0[j])),
        )
    }
    pub fn total(&self) -> f64 {
        self.duration + self.dwell
    }
}

/// Peak speed and acceleration of the quintic law: 15/8·Δ/T and 10/√3·Δ/T².
pub fn min_duration(dq: &Joints, vmax: &Joints, amax: f64) -> f64 {
    let mut t: f64 = 0.3;
    for j in 0..DOF {
        let d = dq[j].abs();
        t = t
            .max(15.0 / 8.0 * d / vmax[j])
            .max((10.0 / 3f64.sqrt() * d / amax).sqrt());
    }
    t
}

/// Lowest point of every moving collision shape above the base plane (m).
pub fn lowest_point(model: &RobotModel, mount: &Isometry3<f64>, q: &Joints) -> f64 {
    let bodies = model.body_poses(q);
    let mut low = f64::INFINITY;
    for (b, c) in &model.colliders {
        if *b == 0 {
            continue;
        }
        let pose = mount * bodies[*b] * c.origin;
        let z = match c.shape {
            Shape::Cylinder { radius, length } => {
                let az = (pose.rotation * Vector3::z()).z.abs();
                pose.translation.z - az * length / 2.0 - radius * (1.0 - az * az).max(0.0).sqrt()
            }
            Shape::Capsule { radius, length } => {
                let az = (pose.rotation * Vector3::z()).z.abs();
                pose.translation.z - az * length / 2.0 - radius
            }
            Shape::Sphere { radius } => pose.translation.z - radius,
            Shape::Box { size } => {
                let mut m = f64::INFINITY;
                for sx in [-0.5, 0.5] {
                    for sy in [-0.5, 0.5] {
                        for sz in [-0.5, 0.5] {
                            m = m.min(
                                pose.transform_point(&nalgebra::Point3::new(
                                    sx * size[0],
                                    sy * size[1],
                                    sz * size[2],
                                ))
                                .z,
                            );
                        }
                    }
                }
                m
            }
        };
        low = low.min(z);
    }
    low
}

pub struct WaypointGenerator<'a> {
    model: &'a RobotModel,
    cfg: &'a CollectSection,
    mount: Isometry3<f64>,
    rng: ChaCha8Rng,
    pub current: Joints,
    pub rejected: u64,
}

impl<'a> WaypointGenerator<'a> {
    pub fn new(
        model: &'a RobotModel,
        cfg: &'a CollectSection,
        mount: Isometry3<f64>,
        start: Joints,
        seed: u64,
    ) -> Self {
        WaypointGenerator {
            model,
            cfg,
            mount,
            rng: ChaCha8Rng::seed_from_u64(seed),
            current: start,
            rejected: 0,
        }
    }

    fn random_pose(&mut self) -> Isometry3<f64> {
        let c = self.cfg;
        let p: [f64; 3] = std::array::from_fn(|i| {
            self.rng
                .random_range(c.workspace_min[i]..c.workspace_max[i])
        });
        // Tool z down, tilted about a random horizontal axis, random roll about the tool axis.
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let roll = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            self.rng
                .random_range(-std::f64::consts::PI..std::f64::consts::PI),
        );
        let phi = self.rng.random_range(0.0..std::f64::consts::TAU);
        let tilt = self.rng.random_range(0.0..=c.tilt_max);
        let axis = nalgebra::Unit::new_normalize(Vector3::new(phi.cos(), phi.sin(), 0.0));
        let rot = UnitQuaternion::from_axis_angle(&axis, tilt) * down * roll;
        Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot)
    }

    fn clear_of_table(&self, seg: &Segment) -> bool {
        (0..=8).all(|k| {
            let (q, _) = seg.sample(seg.duration * k as f64 / 8.0);
            lowest_point(self.model, &self.mount, &q) >= self.cfg.table_clearance
        })
    }

    /// The next segment; `None` if no valid waypoint was found in 200 draws.
    pub fn next_segment(&mut self) -> Option<Segment> {
        for _ in 0..200 {
            let pose = self.random_pose();
            let Ok(sols) = self.model.inverse_kinematics(&pose, &self.current) else {
                self.rejected += 1;
                continue;
            };
            let q1 = sols[0];
            let dq: Joints = std::array::from_fn(|j| q1[j] - self.current[j]);
            let frac = self
                .rng
                .random_range(self.cfg.speed_fraction[0]..=self.cfg.speed_fraction[1]);
            let vmax: Joints = std::array::from_fn(|j| self.model.joints[j].limits.velocity * frac);
            let duration = min_duration(&dq, &vmax, self.cfg.accel_max);
            let long = self.cfg.long_dwell_probability > 0.0
                && self.rng.random_bool(self.cfg.long_dwell_probability);
            let range = if long {
                self.cfg.long_dwell
            } else {
                self.cfg.dwell
            };
            let dwell = if range[1] > range[0] {
                self.rng.random_range(range[0]..range[1])
            } else {
                range[0]
            };
            let seg = Segment {
                q0: self.current,
                q1,
                duration,
                dwell,
            };
            if !self.clear_of_table(&seg) {
                self.rejected += 1;
                continue;
            }
            self.current = q1;
            return Some(seg);
        }
        None
    }
}
