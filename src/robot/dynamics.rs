//! Rigid-body dynamics of the chain: recursive Newton–Euler inverse dynamics, gravity torque,
//! the joint-space mass matrix and forward dynamics, with an optional flange payload.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use super::model::{Joints, Payload, RobotModel, DOF};

impl RobotModel {
    /// Joint torques τ(q, q̇, q̈) in N·m, gravity included (recursive Newton–Euler, base frame).
    pub fn inverse_dynamics(
        &self,
        q: &Joints,
        qd: &Joints,
        qdd: &Joints,
        payload: Option<&Payload>,
    ) -> Joints {
        self.rnea(q, qd, qdd, payload, true)
    }

    /// Static gravity torque at q.
    pub fn gravity_torque(&self, q: &Joints, payload: Option<&Payload>) -> Joints {
        self.rnea(q, &[0.0; DOF], &[0.0; DOF], payload, true)
    }

    /// Joint-space mass matrix M(q) (symmetric positive definite), one RNEA per column.
    pub fn mass_matrix(&self, q: &Joints, payload: Option<&Payload>) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        for c in 0..DOF {
            let mut e = [0.0; DOF];
            e[c] = 1.0;
            let col = self.rnea(q, &[0.0; DOF], &e, payload, false);
            for r in 0..DOF {
                m[(r, c)] = col[r];
            }
        }
        // Symmetrise away round-off.
        (m + m.transpose()) * 0.5
    }

    /// Coriolis, centrifugal and gravity torques h(q, q̇) so that τ = M q̈ + h.
    pub fn bias_torque(&self, q: &Joints, qd: &Joints, payload: Option<&Payload>) -> Joints {
        self.rnea(q, qd, &[0.0; DOF], payload, true)
    }

    /// Forward dynamics q̈ = M⁻¹(τ − h). Returns None if M is not positive definite.
    pub fn forward_dynamics(
        &self,
        q: &Joints,
        qd: &Joints,
        tau: &Joints,
        payload: Option<&Payload>,
    ) -> Option<Joints> {
        let m = self.mass_matrix(q, payload);
        let h = self.bias_torque(q, qd, payload);
        let rhs = Vector6::from_fn(|i, _| tau[i] - h[i]);
        let qdd = m.cholesky()?.solve(&rhs);
        Some(std::array::from_fn(|i| qdd[i]))
    }

    /// Kinetic energy ½ q̇ᵀ M q̇ and potential energy −Σ mᵢ g·cᵢ (J).
    pub fn energy(&self, q: &Joints, qd: &Joints, payload: Option<&Payload>) -> (f64, f64) {
        let m = self.mass_matrix(q, payload);
        let v = Vector6::from_column_slice(qd);
        let kin = 0.5 * (v.transpose() * m * v)[(0, 0)];
        let bodies = self.body_poses(q);
        let inr = self.inertials_with(payload);
        let pot: f64 = (0..DOF)
            .map(|i| {
                -inr[i].mass
                    * self
                        .gravity
                        .dot(&bodies[i + 1].transform_point(&inr[i].com.into()).coords)
            })
            .sum();
        (kin, pot)
    }

    fn rnea(
        &self,
        q: &Joints,
        qd: &Joints,
        qdd: &Joints,
        payload: Option<&Payload>,
        with_gravity: bool,
    ) -> Joints {
        let bodies = self.body_poses(q);
        let inr = self.inertials_with(payload);
        let mut w = Vector3::zeros();
        let mut dw = Vector3::zeros();
        // Linear acceleration of the current joint origin; gravity enters as a base acceleration.
        let mut a = if with_gravity {
            -self.gravity
        } else {
            Vector3::zeros()
        };
        let mut p_prev = Vector3::zeros();
        let mut f = [Vector3::zeros(); DOF];
        let mut n = [Vector3::zeros(); DOF];
        let mut r_c = [Vector3::zeros(); DOF];
        let mut p = [Vector3::zeros(); DOF];
        let mut z = [Vector3::zeros(); DOF];
        for i in 0..DOF {
            let pose = &bodies[i + 1];
            let pi = pose.translation.vector;
            let zi = pose.rotation * self.joints[i].axis.into_inner();
            let d = pi - p_prev;
            a += dw.cross(&d) + w.cross(&w.cross(&d));
            let w_new = w + zi * qd[i];
            dw = dw + zi * qdd[i] + w.cross(&(zi * qd[i]));
            w = w_new;
            let rot = pose.rotation.to_rotation_matrix();
            let rc = rot * inr[i].com;
            let ac = a + dw.cross(&rc) + w.cross(&w.cross(&rc));
            let iw: Matrix3<f64> = rot.matrix() * inr[i].inertia * rot.matrix().transpose();
            f[i] = inr[i].mass * ac;
            n[i] = iw * dw + w.cross(&(iw * w));
            r_c[i] = rc;
            p[i] = pi;
            z[i] = zi;
            p_prev = pi;
        }
        let mut tau = [0.0; DOF];
        let mut f_next = Vector3::zeros();
        let mut n_next = Vector3::zeros();
        for i in (0..DOF).rev() {
            let d_next = if i + 1 < DOF {
                p[i + 1] - p[i]
            } else {
                Vector3::zeros()
            };
            let fi = f[i] + f_next;
            let ni = n[i] + r_c[i].cross(&f[i]) + n_next + d_next.cross(&f_next);
            tau[i] = z[i].dot(&ni);
            f_next = fi;
            n_next = ni;
        }
        tau
    }
}
