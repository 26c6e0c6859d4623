//! Foundation acceptance: URDF chain vs UR DH model, Jacobian vs finite differences, IK round trip.

use calm::robot::{DhParams, ModelName, RobotError, RobotModel};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_q(rng: &mut ChaCha8Rng) -> [f64; 6] {
    std::array::from_fn(|i| {
        if i == 2 {
            rng.random_range(-3.1..3.1)
        } else {
            rng.random_range(-6.2..6.2)
        }
    })
}

#[test]
fn flange_fk_matches_ur_dh_model_for_all_models() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for name in ModelName::ALL {
        let m = RobotModel::builtin(name);
        let dh = DhParams::of(name);
        for _ in 0..100 {
            let q = random_q(&mut rng);
            let a = dh.fk(&q);
            let b = m.flange_pose(&q);
            let dp = (a.translation.vector - b.translation.vector).norm();
            let dr = a.rotation.angle_to(&b.rotation);
            assert!(dp < 1e-6 && dr < 1e-6, "{name}: q={q:?} dp={dp} dr={dr}");
        }
    }
}

#[test]
fn dh_lengths_are_read_back_from_the_urdf() {
    for name in ModelName::ALL {
        let m = RobotModel::builtin(name);
        let got = DhParams::from_model(&m).expect("UR layout recognised");
        let want = DhParams::of(name);
        assert!(
            (got.d1 - want.d1).abs() < 1e-12
                && (got.a3 - want.a3).abs() < 1e-12
                && (got.d6 - want.d6).abs() < 1e-12
        );
    }
}

#[test]
fn jacobian_equals_finite_differences_of_fk() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let h = 1e-6;
    for name in ModelName::ALL {
        let m = RobotModel::builtin(name);
        for _ in 0..20 {
            let q = random_q(&mut rng);
            let jac = m.jacobian(&q);
            let f0 = m.flange_pose(&q);
            for c in 0..6 {
                let mut qp = q;
                qp[c] += h;
                let mut qm = q;
                qm[c] -= h;
                let fp = m.flange_pose(&qp);
                let fm = m.flange_pose(&qm);
                let lin = (fp.translation.vector - fm.translation.vector) / (2.0 * h);
                let ang = (fp.rotation * fm.rotation.inverse()).scaled_axis() / (2.0 * h);
                for r in 0..3 {
                    assert!(
                        (jac[(r, c)] - lin[r]).abs() < 1e-6,
                        "{name} lin r{r} c{c}: {} vs {}",
                        jac[(r, c)],
                        lin[r]
                    );
                    assert!(
                        (jac[(r + 3, c)] - ang[r]).abs() < 1e-6,
                        "{name} ang r{r} c{c}"
                    );
                }
            }
            let _ = f0;
        }
    }
}

#[test]
fn ik_solutions_reproduce_random_reachable_poses() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for name in ModelName::ALL {
        let m = RobotModel::builtin(name);
        let mut total = 0;
        for _ in 0..100 {
            let q = random_q(&mut rng);
            let target = m.flange_pose(&q);
            let sols = m
                .inverse_kinematics(&target, &q)
                .expect("pose from FK is reachable");
            assert!(!sols.is_empty());
            for s in &sols {
                let f = m.flange_pose(s);
                assert!((f.translation.vector - target.translation.vector).norm() < 1e-6);
                assert!(f.rotation.angle_to(&target.rotation) < 1e-6);
                assert!(m.within_limits(s));
            }
            // The generating configuration is among the solutions and, seeded with it, comes first.
            let d0: f64 = sols[0]
                .iter()
                .zip(&q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                d0 < 1e-6,
                "{name}: closest solution {:?} is not the seed {:?}",
                sols[0],
                q
            );
            total += sols.len();
        }
        assert!(
            total >= 100 * 4,
            "{name}: expected several branches per pose, got {total} over 100"
        );
    }
}

#[test]
fn ik_reports_unreachable_poses() {
    let m = RobotModel::builtin(ModelName::Ur7e);
    let far = Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.3), UnitQuaternion::identity());
    match m.inverse_kinematics(&far, &[0.0; 6]) {
        Err(RobotError::Unreachable(msg)) => {
            assert!(msg.contains("workspace") || msg.contains("no IK"))
        }
        other => panic!("expected unreachable, got {other:?}"),
    }
}

#[test]
fn dls_ik_converges_from_a_nearby_seed() {
    let m = RobotModel::builtin(ModelName::Ur7e);
    let q = [0.3, -1.2, 1.1, -1.4, -1.5, 0.2];
    let target = m.flange_pose(&q);
    let seed = q.map(|v| v + 0.1);
    let s = m.dls_ik(&target, &seed, 500).expect("converges");
    assert!((m.flange_pose(&s).translation.vector - target.translation.vector).norm() < 1e-8);
}
