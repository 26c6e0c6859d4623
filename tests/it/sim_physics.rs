//! Simulator acceptance: static hold vs RNEA gravity, sine tracking, contact forces on a resting
//! box, friction on a tilted table, determinism across thread counts.

use calm::config::Config;
use calm::robot::{ModelName, RobotModel};
use calm::sim::{BatchEnv, EpisodeParams, SimWorld};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The quick profile with the table and box moved out of the arm's reach.
fn free_space_config() -> Config {
    let mut c = Config::profile("quick").unwrap();
    c.scene.table_center_xy = [4.0, 4.0];
    c.scene.box_xy = [4.0, 4.0];
    c.scene.task_origin_xy = [4.0, 4.0];
    c.randomization.enabled = false;
    c.sim.sleeping = false;
    c
}

fn world(cfg: &Config) -> SimWorld {
    let model = RobotModel::builtin(ModelName::Ur7e);
    SimWorld::new(cfg, &model, EpisodeParams::nominal(cfg, 0)).unwrap()
}

#[test]
fn static_hold_effort_equals_rnea_gravity_torque() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let model = RobotModel::builtin(ModelName::Ur7e);
    for pose in 0..5 {
        let mut cfg = free_space_config();
        cfg.sim.home_q = std::array::from_fn(|i| {
            if i == 0 {
                0.0
            } else {
                rng.random_range(-2.5..2.5)
            }
        });
        let mut w = world(&cfg);
        let q0 = cfg.sim.home_q;
        w.set_joint_targets(&q0, &[0.0; 6]);
        for _ in 0..360 {
            w.step();
        }
        let g = model.gravity_torque(w.q(), None);
        let tau = w.tau();
        for j in 0..6 {
            let tol = 0.02 * g[j].abs() + 0.02;
            assert!(
                (tau[j] - g[j]).abs() <= tol,
                "pose {pose} joint {j}: tau_sim {:.4} vs rnea {:.4} (q={:?})",
                tau[j],
                g[j],
                w.q()
            );
        }
        assert!(
            w.qd().iter().all(|v| v.abs() < 1e-3),
            "arm still moving: {:?}",
            w.qd()
        );
    }
}

#[test]
fn sine_tracking_on_each_joint_stays_within_20_mrad_rms() {
    let cfg = free_space_config();
    let mut w = world(&cfg);
    let q0 = cfg.sim.home_q;
    let (amp, f) = (0.3, 0.5);
    let omega = 2.0 * std::f64::consts::PI * f;
    let mut sq = [0.0; 6];
    let n = 120 * 8;
    for k in 0..n {
        let t = (k + 1) as f64 / 120.0;
        let q: [f64; 6] = std::array::from_fn(|i| q0[i] + amp * (omega * t).sin());
        let qd: [f64; 6] = std::array::from_fn(|_| amp * omega * (omega * t).cos());
        w.set_joint_targets(&q, &qd);
        w.step();
        for i in 0..6 {
            sq[i] += (w.q()[i] - q[i]).powi(2);
        }
    }
    for (i, s) in sq.iter().enumerate() {
        let rms = (s / n as f64).sqrt();
        assert!(rms < 0.02, "joint {i}: {rms:.4} rad RMS");
    }
}

fn box_config(tilt: f64) -> Config {
    let mut c = Config::profile("quick").unwrap();
    c.randomization.enabled = false;
    c.sim.sleeping = false;
    c.scene.table_tilt = tilt;
    // The box well away from the arm, on the table.
    c.scene.box_xy = [0.9, -0.35];
    c.scene.table_center_xy = [0.9, -0.35];
    c.scene.box_table_friction = 0.4;
    c
}

#[test]
fn resting_box_normal_force_equals_its_weight() {
    let cfg = box_config(0.0);
    let mut w = world(&cfg);
    for _ in 0..120 {
        w.step();
    }
    let mut sum = 0.0;
    for _ in 0..60 {
        w.step();
        let f = w.contacts().table;
        assert!(f.in_contact());
        sum += f.normal.z;
    }
    let mean = sum / 60.0;
    let weight = cfg.scene.box_mass * 9.81;
    assert!(
        (mean - weight).abs() <= 0.01 * weight,
        "normal {mean:.4} N vs m·g {weight:.4} N"
    );
    assert!(!w.contacts().wrist3.in_contact() && !w.contacts().upper_arm.in_contact());
}

fn slide_after(tilt: f64) -> (f64, f64) {
    let cfg = box_config(tilt);
    let mut w = world(&cfg);
    for _ in 0..30 {
        w.step();
    }
    let p0 = w.box_pose().translation.vector;
    for _ in 0..240 {
        w.step();
    }
    let f = w.contacts().table.total().norm();
    ((w.box_pose().translation.vector - p0).norm(), f)
}

#[test]
fn tilted_table_box_sticks_below_and_slides_above_the_friction_angle() {
    // μ = 0.4: friction angle atan(0.4) = 21.8°.
    let (stick, f) = slide_after(0.30); // 17.2°
    assert!(
        stick < 0.003,
        "box moved {stick} m below the friction angle"
    );
    let weight = 0.5 * 9.81;
    assert!(
        (f - weight).abs() < 0.02 * weight,
        "contact force {f} N must carry the weight {weight} N"
    );
    let (slide, _) = slide_after(0.50); // 28.6°
    assert!(
        slide > 0.10,
        "box moved only {slide} m above the friction angle"
    );
}

#[test]
fn same_seed_gives_bit_identical_trajectories_on_1_and_2_threads() {
    let cfg = Config::profile("quick").unwrap();
    let seeds: Vec<u64> = (0..4).collect();
    let run = |threads: usize| {
        let mut b = BatchEnv::new(&cfg, &seeds, threads).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut trace = Vec::new();
        for _ in 0..40 {
            let actions: Vec<[f64; 6]> = (0..seeds.len())
                .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
                .collect();
            for o in b.step(&actions).unwrap() {
                trace.extend(
                    o.q.iter()
                        .chain(o.qd.iter())
                        .chain(o.tau.iter())
                        .map(|v| v.to_bits()),
                );
                trace.extend(o.box_pose.translation.vector.iter().map(|v| v.to_bits()));
            }
        }
        trace
    };
    let a = run(1);
    let b = run(2);
    assert_eq!(a.len(), b.len());
    assert!(a == b, "trajectories differ between 1 and 2 threads");
    assert_eq!(a, run(1), "rerun with the same seed differs");
}

#[test]
fn different_seeds_randomize_the_episode() {
    let cfg = Config::profile("quick").unwrap();
    let a = EpisodeParams::draw(&cfg, 1);
    let b = EpisodeParams::draw(&cfg, 2);
    assert_ne!(a, b);
    assert_eq!(a, EpisodeParams::draw(&cfg, 1));
    for i in 0..3 {
        let r = cfg.randomization.box_size[i];
        assert!(a.box_size[i] >= r[0] && a.box_size[i] <= r[1]);
    }
}
