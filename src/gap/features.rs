//! Grey-box regressors of the effects, per joint, computed from the recorded signals.

use nalgebra::Vector3;

use super::linalg::{lag, shift};
use super::signals::Signals;
use crate::robot::{RobotModel, DOF};

/// Velocity scale of the smoothed sign used for friction regressors (rad/s).
pub const SIGN_V: f64 = 0.001;
/// Below this speed a joint counts as resting (rad/s).
pub const REST_V: f64 = 0.005;

/// One additive term of a joint's current model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Term {
    Coulomb,
    Viscous,
    /// Extra static friction exp(−(v/vs)²)·sgn(v) on top of Coulomb.
    Stribeck(f64),
    Load,
    /// sin and cos of cycles·q.
    Ripple(f64),
    Armature,
    /// Torque at this joint from body i+1 (the link joint i drives).
    LinkMass(usize),
    /// Gravity of a point mass at the flange origin (its mass). Per joint the centre-of-mass
    /// offset is not resolved; the payload group fit (`groups.rs`) adds it from the first-moment
    /// columns shared by the gravity joints.
    Payload,
}

impl Term {
    pub fn columns(&self) -> usize {
        match self {
            Term::Ripple(_) | Term::Coulomb => 2,
            Term::Payload => 1,
            _ => 1,
        }
    }
}

/// Structure of one joint's model: delay (samples) of the τ^sim regressors, current lag (s),
/// and the added terms. The base is a·τ^sim + c.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointModel {
    pub delay: f64,
    pub lag: f64,
    pub terms: Vec<Term>,
}

/// Regressors that need the robot model, precomputed once.
pub struct ModelFeatures {
    /// link[i][j]: torque at joint j from body i+1 alone (gravity and motion), per sample.
    pub link: Vec<[Vec<f64>; DOF]>,
    /// payload[j]: 4 regressors per joint: the torque of a carried 1 kg point mass at the flange
    /// (gravity and motion), then the static first-moment columns (m·c in the flange frame).
    pub payload: [[Vec<f64>; 4]; DOF],
}

impl ModelFeatures {
    pub fn new(sig: &Signals, model: &RobotModel) -> Self {
        let n = sig.n;
        let mut link: Vec<[Vec<f64>; DOF]> = (0..DOF)
            .map(|_| std::array::from_fn(|_| vec![0.0; n]))
            .collect();
        let singles: Vec<RobotModel> = (0..DOF)
            .map(|b| {
                let mut m = model.clone();
                for (k, inr) in m.inertials.iter_mut().enumerate() {
                    if k != b {
                        inr.mass = 0.0;
                        inr.inertia = nalgebra::Matrix3::zeros();
                    }
                }
                m
            })
            .collect();
        let mut payload: [[Vec<f64>; 4]; DOF] =
            std::array::from_fn(|_| std::array::from_fn(|_| vec![0.0; n]));
        // A massless arm carrying 1 kg at the flange origin: the payload's torque, gravity and
        // motion (a payload is carried through every acceleration, not only held up).
        let mut bare = model.clone();
        for inr in bare.inertials.iter_mut() {
            inr.mass = 0.0;
            inr.inertia = nalgebra::Matrix3::zeros();
        }
        let unit = crate::robot::Payload {
            mass: 1.0,
            com: Vector3::zeros(),
        };
        let w = -model.gravity; // force that holds a unit mass up
        for k in 0..n {
            let q = sig.hw_q_rows[k];
            let qd: [f64; DOF] = std::array::from_fn(|j| sig.v[j][k]);
            let qdd: [f64; DOF] = std::array::from_fn(|j| sig.acc[j][k]);
            for (b, m) in singles.iter().enumerate() {
                let t = m.inverse_dynamics(&q, &qd, &qdd, None);
                for j in 0..DOF {
                    link[b][j][k] = t[j];
                }
            }
            let axes = model.joint_axes(&q);
            let rt = model.flange_pose(&q).rotation.inverse();
            let carried = bare.inverse_dynamics(&q, &qd, &qdd, Some(&unit));
            for j in 0..DOF {
                let (_, zj) = axes[j];
                // Static: τ_j = m·(z_j × (o − p_j))·w + (m c)·Rᵀ(w × z_j), o the flange origin
                // and p_j the joint's; column 0 is the carried unit mass (the static part plus
                // its motion).
                payload[j][0][k] = carried[j];
                let f: Vector3<f64> = rt * w.cross(&zj);
                payload[j][1][k] = f.x;
                payload[j][2][k] = f.y;
                payload[j][3][k] = f.z;
            }
        }
        ModelFeatures { link, payload }
    }
}

/// The design matrix of `m` for joint `j`: [τ_d, 1, terms...], each column passed through the
/// current lag.
pub fn design(sig: &Signals, mf: &ModelFeatures, j: usize, m: &JointModel) -> Vec<Vec<f64>> {
    let n = sig.n;
    let tau_d = if m.delay > 0.0 {
        shift(&sig.tau[j], m.delay)
    } else {
        sig.tau[j].clone()
    };
    let v = &sig.v[j];
    let sgn: Vec<f64> = v.iter().map(|x| (x / SIGN_V).tanh()).collect();
    // While the joint rests, dry friction holds whatever it last opposed: the sign of the last
    // motion (a latched sign) is the memory a static regressor can have of it.
    let mut latched = vec![0.0; n];
    let mut last = 0.0;
    for k in 0..n {
        if v[k].abs() > REST_V {
            last = v[k].signum();
        } else {
            latched[k] = last;
        }
    }
    let mut cols = vec![tau_d.clone(), vec![1.0; n]];
    for t in &m.terms {
        match *t {
            Term::Coulomb => {
                cols.push(
                    (0..n)
                        .map(|k| if v[k].abs() > REST_V { sgn[k] } else { 0.0 })
                        .collect(),
                );
                cols.push(latched.clone());
            }
            Term::Viscous => cols.push(v.clone()),
            Term::Stribeck(vs) => cols.push(
                (0..n)
                    .map(|k| (-(v[k] / vs).powi(2)).exp() * sgn[k])
                    .collect(),
            ),
            Term::Load => cols.push((0..n).map(|k| tau_d[k].abs() * sgn[k]).collect()),
            Term::Ripple(c) => {
                cols.push(sig.q[j].iter().map(|q| (c * q).sin()).collect());
                cols.push(sig.q[j].iter().map(|q| (c * q).cos()).collect());
            }
            Term::Armature => cols.push(sig.acc[j].clone()),
            Term::LinkMass(i) => cols.push(mf.link[i][j].clone()),
            Term::Payload => cols.push(mf.payload[j][0].clone()),
        }
    }
    if m.lag > 0.0 {
        for c in cols.iter_mut() {
            *c = lag(c, m.lag, sig.dt);
        }
    }
    cols
}
