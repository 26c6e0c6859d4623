//! UR's published Denavit–Hartenberg model (docs/ROBOT.md): the reference the URDF chain is tested
//! against, and the parametrisation the analytic inverse kinematics works in.

use nalgebra::{Isometry3, Matrix4, Rotation3};

use super::model::{Joints, ModelName, RobotModel};

/// UR DH lengths in metres; α = (π/2, 0, 0, π/2, −π/2, 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhParams {
    pub d1: f64,
    pub a2: f64,
    pub a3: f64,
    pub d4: f64,
    pub d5: f64,
    pub d6: f64,
}

pub const ALPHA: [f64; 6] = [
    std::f64::consts::FRAC_PI_2,
    0.0,
    0.0,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    0.0,
];

impl DhParams {
    /// The table of docs/ROBOT.md.
    pub fn of(model: ModelName) -> Self {
        match model {
            ModelName::Ur3e => DhParams {
                d1: 0.15185,
                a2: -0.24355,
                a3: -0.2132,
                d4: 0.13105,
                d5: 0.08535,
                d6: 0.0921,
            },
            ModelName::Ur7e => DhParams {
                d1: 0.1625,
                a2: -0.425,
                a3: -0.3922,
                d4: 0.1333,
                d5: 0.0997,
                d6: 0.0996,
            },
            ModelName::Ur10e => DhParams {
                d1: 0.1807,
                a2: -0.6127,
                a3: -0.57155,
                d4: 0.17415,
                d5: 0.11985,
                d6: 0.11655,
            },
        }
    }

    /// Read the DH lengths off a URDF chain in UR's ROS layout, if it has that layout.
    pub fn from_model(m: &RobotModel) -> Option<Self> {
        let t = |i: usize| m.joints[i].origin.translation.vector;
        let p = DhParams {
            d1: t(0).z,
            a2: t(2).x,
            a3: t(3).x,
            d4: t(3).z,
            d5: -t(4).y,
            d6: t(5).y,
        };
        // Accept only if the chain reproduces the DH model at a few configurations.
        let probes: [Joints; 3] = [
            [0.0; 6],
            [0.3, -1.1, 0.7, -0.4, 1.2, 0.5],
            [-2.0, 0.4, -2.5, 1.9, -0.7, 3.0],
        ];
        let ok = probes.iter().all(|q| {
            let a = p.fk(q);
            let b = m.flange_pose(q);
            (a.translation.vector - b.translation.vector).norm() < 1e-9
                && a.rotation.angle_to(&b.rotation) < 1e-9
        });
        ok.then_some(p)
    }

    pub fn a(&self) -> [f64; 6] {
        [0.0, self.a2, self.a3, 0.0, 0.0, 0.0]
    }
    pub fn d(&self) -> [f64; 6] {
        [self.d1, 0.0, 0.0, self.d4, self.d5, self.d6]
    }

    /// Transform of DH frame i relative to frame i−1.
    pub fn link_transform(&self, i: usize, theta: f64) -> Matrix4<f64> {
        let (st, ct) = theta.sin_cos();
        let (sa, ca) = ALPHA[i].sin_cos();
        let a = self.a()[i];
        let d = self.d()[i];
        Matrix4::new(
            ct,
            -st * ca,
            st * sa,
            a * ct, //
            st,
            ct * ca,
            -ct * sa,
            a * st, //
            0.0,
            sa,
            ca,
            d, //
            0.0,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Homogeneous flange transform T_06.
    pub fn fk_matrix(&self, q: &Joints) -> Matrix4<f64> {
        (0..6).fold(Matrix4::identity(), |t, i| t * self.link_transform(i, q[i]))
    }

    /// Flange pose in the base frame.
    pub fn fk(&self, q: &Joints) -> Isometry3<f64> {
        matrix_to_iso(&self.fk_matrix(q))
    }
}

pub fn matrix_to_iso(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r = Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    Isometry3::from_parts(
        nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}
