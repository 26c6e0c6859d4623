//! Foundation acceptance: RNEA gravity vs potential-energy gradient, mass matrix SPD,
//! energy conservation of a frictionless forward simulation, payload gravity.

use calm::robot::{ModelName, Payload, RobotModel};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_q(rng: &mut ChaCha8Rng) -> [f64; 6] {
    std::array::from_fn(|_| rng.random_range(-3.0..3.0))
}

#[test]
fn static_rnea_equals_gradient_of_potential_energy() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let h = 1e-6;
    let payload = Payload {
        mass: 2.0,
        com: Vector3::new(0.01, -0.02, 0.05),
    };
    for name in ModelName::ALL {
        let m = RobotModel::builtin(name);
        for p in [None, Some(&payload)] {
            for _ in 0..20 {
                let q = random_q(&mut rng);
                let g = m.gravity_torque(&q, p);
                for i in 0..6 {
                    let mut qp = q;
                    qp[i] += h;
                    let mut qm = q;
                    qm[i] -= h;
                    let dv =
                        (m.energy(&qp, &[0.0; 6], p).1 - m.energy(&qm, &[0.0; 6], p).1) / (2.0 * h);
                    assert!(
                        (g[i] - dv).abs() < 1e-6,
                        "{name} joint {i}: rnea {} vs dV/dq {}",
                        g[i],
                        dv
                    );
                }
            }
        }
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for name in ModelName::ALL {
        let m = RobotModel::builtin(name);
        for _ in 0..50 {
            let q = random_q(&mut rng);
            let mm = m.mass_matrix(&q, None);
            assert!((mm - mm.transpose()).amax() < 1e-12);
            let eig = mm.symmetric_eigen().eigenvalues;
            assert!(eig.min() > 0.0, "{name}: eigenvalues {eig:?}");
        }
    }
}

#[test]
fn inverse_and_forward_dynamics_are_consistent() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let m = RobotModel::builtin(ModelName::Ur7e);
    for _ in 0..20 {
        let q = random_q(&mut rng);
        let qd = random_q(&mut rng);
        let qdd = random_q(&mut rng);
        let tau = m.inverse_dynamics(&q, &qd, &qdd, None);
        let back = m.forward_dynamics(&q, &qd, &tau, None).unwrap();
        for i in 0..6 {
            assert!((back[i] - qdd[i]).abs() < 1e-8);
        }
    }
}

fn rk4_step(m: &RobotModel, q: &[f64; 6], qd: &[f64; 6], dt: f64) -> ([f64; 6], [f64; 6]) {
    let f = |q: &[f64; 6], qd: &[f64; 6]| m.forward_dynamics(q, qd, &[0.0; 6], None).unwrap();
    let add = |a: &[f64; 6], b: &[f64; 6], s: f64| -> [f64; 6] {
        std::array::from_fn(|i| a[i] + s * b[i])
    };
    let k1v = f(q, qd);
    let k1q = *qd;
    let q2 = add(q, &k1q, dt / 2.0);
    let v2 = add(qd, &k1v, dt / 2.0);
    let k2v = f(&q2, &v2);
    let k2q = v2;
    let q3 = add(q, &k2q, dt / 2.0);
    let v3 = add(qd, &k2v, dt / 2.0);
    let k3v = f(&q3, &v3);
    let k3q = v3;
    let q4 = add(q, &k3q, dt);
    let v4 = add(qd, &k3v, dt);
    let k4v = f(&q4, &v4);
    let k4q = v4;
    let qn =
        std::array::from_fn(|i| q[i] + dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]));
    let vn =
        std::array::from_fn(|i| qd[i] + dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]));
    (qn, vn)
}

#[test]
fn frictionless_forward_simulation_conserves_energy() {
    let m = RobotModel::builtin(ModelName::Ur7e);
    let mut q = [0.2, -1.0, 0.8, -0.5, 1.0, 0.0];
    let mut qd = [0.5, 0.3, -0.4, 1.0, -0.8, 1.5];
    let (k0, p0) = m.energy(&q, &qd, None);
    let e0 = k0 + p0;
    let dt = 5e-4;
    let mut max_dev: f64 = 0.0;
    for _ in 0..4000 {
        (q, qd) = rk4_step(&m, &q, &qd, dt);
        let (k, p) = m.energy(&q, &qd, None);
        max_dev = max_dev.max((k + p - e0).abs());
    }
    // 2 s of free swinging under gravity: energy drift below 1e-5 J, i.e. ~1e-7 of the energy.
    assert!(max_dev < 1e-5, "energy drift {max_dev} J (E0 = {e0} J)");
}

#[test]
fn payload_adds_gravity_torque_of_a_point_mass() {
    let m = RobotModel::builtin(ModelName::Ur7e);
    let q = [0.0, -1.57, 0.0, -1.57, 0.0, 0.0];
    let p = Payload {
        mass: 5.0,
        com: Vector3::zeros(),
    };
    let g0 = m.gravity_torque(&q, None);
    let g1 = m.gravity_torque(&q, Some(&p));
    // Extra torque = Jᵀ·(m g) at the flange point.
    let jac = m.jacobian(&q);
    let force = -m.gravity * 5.0;
    for i in 0..6 {
        let expect = jac.fixed_view::<3, 1>(0, i).dot(&force);
        assert!((g1[i] - g0[i] - expect).abs() < 1e-9, "joint {i}");
    }
}
