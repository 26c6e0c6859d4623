//! Twin acceptance: with no effects it is the nominal simulator; each single-effect file changes
//! the signals in its known way.

use calm::actuator::{drive_gains, EffectKind, Effects};
use calm::collect::{collect, free_space};
use calm::config::Config;
use calm::hardware::{Hardware, JointCommand};
use calm::record::paired::{PairedRecording, PairedWriter};
use calm::robot::{ModelName, Payload, RobotModel};
use calm::sim::{EpisodeParams, SimWorld};
use calm::twin::Twin;

const DT: f64 = 1.0 / 120.0;

fn effects(name: &str) -> Effects {
    Effects::load(std::path::Path::new(&format!(
        "{}/configs/effects/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    )))
    .unwrap()
}

#[derive(Default)]
struct Trace {
    cmd_q: Vec<[f64; 6]>,
    cmd_qd: Vec<[f64; 6]>,
    sim_q: Vec<[f64; 6]>,
    sim_i: Vec<[f64; 6]>,
    tw_q: Vec<[f64; 6]>,
    tw_i: Vec<[f64; 6]>,
}

/// Drive sim and twin with a sine of `amp` rad at `freq` Hz on `joint` for `seconds`.
fn run(fx: Effects, joint: usize, amp: f64, freq: f64, seconds: f64) -> Trace {
    let cfg = free_space(&Config::profile("quick").unwrap());
    let model = RobotModel::builtin(ModelName::Ur7e);
    let k = drive_gains(ModelName::Ur7e);
    let mut sim = SimWorld::new(&cfg, &model, EpisodeParams::nominal(&cfg, 0)).unwrap();
    let mut tw = Twin::new(&cfg, fx, 3).unwrap();
    let q0 = cfg.sim.home_q;
    let w = 2.0 * std::f64::consts::PI * freq;
    let mut tr = Trace::default();
    for n in 1..=(seconds / DT) as usize {
        let t = n as f64 * DT;
        let mut q = q0;
        let mut qd = [0.0; 6];
        q[joint] += amp * (w * t).sin();
        qd[joint] = amp * w * (w * t).cos();
        sim.set_joint_targets(&q, &qd);
        sim.step();
        let st = tw.exchange(&JointCommand { q, qd }).unwrap();
        tr.cmd_q.push(q);
        tr.cmd_qd.push(qd);
        tr.sim_q.push(*sim.q());
        tr.sim_i.push(std::array::from_fn(|j| sim.tau()[j] / k[j]));
        tr.tw_q.push(st.q);
        tr.tw_i.push(st.current);
    }
    tr
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n as f64
}

/// Samples after the first second (start-up transient), where the commanded speed on `j` is
/// above (`dir` = 1) or below (`dir` = −1) `frac` of its peak.
fn moving(tr: &Trace, j: usize, dir: f64, frac: f64) -> Vec<usize> {
    let peak = tr.cmd_qd.iter().map(|v| v[j].abs()).fold(0.0, f64::max);
    (120..tr.cmd_qd.len())
        .filter(|&k| dir * tr.cmd_qd[k][j] > frac * peak)
        .collect()
}

#[test]
fn with_no_effects_twin_current_is_exactly_tau_sim_over_k_drive() {
    let cfg = Config::profile("quick").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("none.mcap");
    let info = super::common::twin_info(5, "random");
    let mut w = PairedWriter::create(&path, &info).unwrap();
    let mut tw = Twin::new(&free_space(&cfg), effects("none"), 5).unwrap();
    let s = collect(
        &cfg,
        &mut tw,
        20.0,
        5,
        &calm::collect::Excitation::Random,
        &mut w,
        |_| {},
    )
    .unwrap();
    w.finish().unwrap();
    assert_eq!(s.samples, 2400);
    let rec = PairedRecording::load(&path).unwrap();
    assert_eq!(rec.samples.len(), 2400);
    let k = rec.info.k_drive;
    let mut moved = 0.0f64;
    for p in &rec.samples {
        for j in 0..6 {
            assert!(
                (p.hw_current[j] - p.sim_tau[j] / k[j]).abs() < 1e-12,
                "joint {j} at t={}",
                p.t
            );
            assert_eq!(p.hw_q[j], p.sim_q[j]);
        }
        moved = moved.max((p.cmd_q[0] - rec.samples[0].cmd_q[0]).abs());
    }
    assert!(moved > 0.1, "the random trajectory must move the arm");
}

#[test]
fn coulomb_gives_a_current_jump_of_two_tau_c_over_k_at_reversals() {
    let fx = effects("coulomb");
    let tc = fx.per_joint(EffectKind::Coulomb, "torque", 0.0);
    let k = drive_gains(ModelName::Ur7e);
    for j in [0, 1, 3] {
        let tr = run(fx.clone(), j, 0.5, 0.25, 9.0);
        let d = |idx: Vec<usize>| mean(idx.into_iter().map(|i| tr.tw_i[i][j] - tr.sim_i[i][j]));
        let jump = d(moving(&tr, j, 1.0, 0.3)) - d(moving(&tr, j, -1.0, 0.3));
        let want = 2.0 * tc[j] / k[j];
        assert!(
            (jump - want).abs() < 0.1 * want,
            "joint {j}: jump {jump:.4} A, expected {want:.4} A"
        );
    }
}

#[test]
fn viscous_gives_a_current_offset_proportional_to_velocity() {
    let fx = effects("viscous");
    let b = fx.per_joint(EffectKind::Viscous, "coeff", 0.0);
    let k = drive_gains(ModelName::Ur7e);
    for j in [0, 2] {
        let tr = run(fx.clone(), j, 0.5, 0.25, 9.0);
        let idx: Vec<usize> = (120..tr.cmd_qd.len()).collect();
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for &i in &idx {
            let x = tr.cmd_qd[i][j];
            let y = tr.tw_i[i][j] - tr.sim_i[i][j];
            sxy += x * y;
            sxx += x * x;
        }
        let slope = sxy / sxx;
        let want = b[j] / k[j];
        assert!(
            (slope - want).abs() < 0.1 * want,
            "joint {j}: slope {slope:.4} A·s/rad, expected {want:.4}"
        );
    }
}

#[test]
fn backlash_leaves_a_dead_band_of_its_width_in_link_motion() {
    let fx = effects("backlash");
    let width = fx.per_joint(EffectKind::Backlash, "width", 0.0);
    for j in [0, 1] {
        let tr = run(fx.clone(), j, 0.4, 0.25, 9.0);
        // Link lag behind the command, beyond the nominal tracking error, by direction.
        let lag = |idx: Vec<usize>| {
            mean(
                idx.into_iter()
                    .map(|i| (tr.cmd_q[i][j] - tr.tw_q[i][j]) - (tr.cmd_q[i][j] - tr.sim_q[i][j])),
            )
        };
        let band = lag(moving(&tr, j, 1.0, 0.3)) - lag(moving(&tr, j, -1.0, 0.3));
        assert!(
            (band - width[j]).abs() < 0.15 * width[j],
            "joint {j}: dead band {band:.5} rad, expected {:.5}",
            width[j]
        );
    }
}

fn best_lag(a: &[f64], b: &[f64], max: usize) -> usize {
    (0..=max)
        .max_by(|&x, &y| {
            let c = |l: usize| (l..a.len()).map(|i| a[i - l] * b[i]).sum::<f64>();
            c(x).total_cmp(&c(y))
        })
        .unwrap()
}

#[test]
fn delay_moves_the_cross_correlation_peak_by_the_configured_time() {
    let fx = effects("delay");
    let secs = fx.per_joint(EffectKind::Delay, "seconds", 0.0)[1];
    let tr = run(fx, 1, 0.5, 0.5, 8.0);
    let center = |v: Vec<f64>| {
        let m = mean(v.iter().copied());
        v.into_iter().map(|x| x - m).collect::<Vec<_>>()
    };
    let a = center(tr.sim_i.iter().map(|v| v[1]).skip(120).collect());
    let b = center(tr.tw_i.iter().map(|v| v[1]).skip(120).collect());
    let lag = best_lag(&a, &b, 12);
    let want = (secs / DT).round() as usize;
    assert_eq!(
        lag, want,
        "current peak at {lag} samples, expected {want} ({secs} s)"
    );
    let qa = center(tr.sim_q.iter().map(|v| v[1]).skip(120).collect());
    let qb = center(tr.tw_q.iter().map(|v| v[1]).skip(120).collect());
    assert_eq!(best_lag(&qa, &qb, 12), want, "motion lag");
}

#[test]
fn current_lag_is_a_first_order_lowpass_with_the_configured_time_constant() {
    let fx = effects("current_lag");
    let tau = fx.per_joint(EffectKind::CurrentLag, "time_constant", 0.0)[1];
    let tr = run(fx, 1, 0.5, 0.5, 6.0);
    // y[k] - y[k-1] = α (x[k] - y[k-1]), least squares for α.
    let (mut num, mut den) = (0.0, 0.0);
    for i in 121..tr.tw_i.len() {
        let x = tr.sim_i[i][1] - tr.tw_i[i - 1][1];
        num += x * (tr.tw_i[i][1] - tr.tw_i[i - 1][1]);
        den += x * x;
    }
    let alpha = num / den;
    let fitted = -DT / (1.0 - alpha).ln();
    assert!(
        (fitted - tau).abs() < 0.05 * tau,
        "fitted {fitted:.5} s, configured {tau} s"
    );
}

#[test]
fn torque_constant_scales_the_current_by_its_inverse() {
    let fx = effects("torque_constant");
    let scale = fx.per_joint(EffectKind::TorqueConstant, "scale", 1.0);
    let tr = run(fx, 1, 0.5, 0.5, 4.0);
    for j in [1, 2, 3] {
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for i in 0..tr.tw_i.len() {
            sxy += tr.sim_i[i][j] * tr.tw_i[i][j];
            sxx += tr.sim_i[i][j] * tr.sim_i[i][j];
        }
        let ratio = sxy / sxx;
        assert!(
            (ratio - 1.0 / scale[j]).abs() < 1e-9,
            "joint {j}: ratio {ratio}, expected {}",
            1.0 / scale[j]
        );
    }
}

#[test]
fn payload_changes_gravity_current_as_rnea_predicts() {
    let fx = effects("payload");
    let p = fx.get(EffectKind::Payload).next().unwrap().clone();
    let payload = Payload {
        mass: p.param("mass")[0],
        com: nalgebra::Vector3::new(p.param("com")[0], p.param("com")[1], p.param("com")[2]),
    };
    let tr = run(fx, 0, 0.0, 0.1, 3.0); // static hold at the home pose
    let model = RobotModel::builtin(ModelName::Ur7e);
    let k = drive_gains(ModelName::Ur7e);
    let last = tr.tw_q.len() - 1;
    let q = tr.tw_q[last];
    let extra: Vec<f64> = model
        .gravity_torque(&q, Some(&payload))
        .iter()
        .zip(model.gravity_torque(&q, None))
        .map(|(a, b)| a - b)
        .collect();
    for j in 1..4 {
        let got = (tr.tw_i[last][j] - tr.sim_i[last][j]) * k[j];
        assert!(
            (got - extra[j]).abs() < 0.03 * extra[j].abs() + 0.02,
            "joint {j}: {got:.4} N·m vs RNEA {:.4}",
            extra[j]
        );
    }
    assert!(extra[1].abs() > 1.0, "the pose must load the shoulder");
}

#[test]
fn current_noise_has_the_configured_std_and_quantum() {
    let fx = effects("current_noise");
    let std = fx.per_joint(EffectKind::CurrentNoise, "std", 0.0);
    let quantum = fx.per_joint(EffectKind::CurrentNoise, "quantum", 0.0);
    let tr = run(fx, 0, 0.3, 0.25, 20.0);
    for j in [0, 2, 5] {
        let d: Vec<f64> = (0..tr.tw_i.len())
            .map(|i| tr.tw_i[i][j] - tr.sim_i[i][j])
            .collect();
        let m = mean(d.iter().copied());
        let s = mean(d.iter().map(|x| (x - m).powi(2))).sqrt();
        assert!(
            (s - std[j]).abs() < 0.05 * std[j],
            "joint {j}: std {s:.4} vs {}",
            std[j]
        );
        assert!(
            tr.tw_i
                .iter()
                .all(|v| ((v[j] / quantum[j]) - (v[j] / quantum[j]).round()).abs() < 1e-6),
            "joint {j}: not quantised"
        );
    }
}

/// The same episode stepped on the nominal simulator and on a twin plant.
fn task_pair(
    fx: &Effects,
    steps: usize,
) -> (Vec<calm::sim::PhysicsSample>, Vec<calm::sim::PhysicsSample>) {
    use calm::sim::{Env, Plant};
    let cfg = Config::profile("quick").unwrap();
    let params = EpisodeParams::draw(&cfg, 11);
    let mut sim = Env::with_plant(&Plant::nominal(&cfg), params.clone()).unwrap();
    let mut tw = Env::with_plant(&calm::twin::plant(&cfg, fx), params).unwrap();
    assert!(!sim.is_actuated() && tw.is_actuated());
    let (mut a, mut b) = (vec![], vec![]);
    for k in 0..steps {
        let act: [f64; 6] = std::array::from_fn(|j| 0.5 * ((k as f64) * 0.2 + j as f64).sin());
        sim.step(&act).unwrap();
        tw.step(&act).unwrap();
        a.extend_from_slice(sim.physics_samples());
        b.extend_from_slice(tw.physics_samples());
    }
    (a, b)
}

#[test]
fn a_twin_plant_with_no_effects_runs_the_task_scene_exactly_as_the_simulator() {
    let (sim, tw) = task_pair(&effects("none"), 40);
    let k = drive_gains(ModelName::Ur7e);
    for (p, q) in sim.iter().zip(&tw) {
        for j in 0..6 {
            assert!(
                (p.q[j] - q.q[j]).abs() < 1e-12,
                "q{j}: {} vs {}",
                p.q[j],
                q.q[j]
            );
            assert!((p.current[j] - p.tau[j] / k[j]).abs() < 1e-12);
            assert!((p.current[j] - q.current[j]).abs() < 1e-9);
            assert_eq!(p.target_q[j], q.target_q[j]);
        }
    }
}

#[test]
fn a_twin_plant_measures_the_current_through_its_effects() {
    // Torque constant: the measured current is τ / (k·scale) while the motion is unchanged.
    let fx = effects("torque_constant");
    let scale = fx.per_joint(EffectKind::TorqueConstant, "scale", 1.0);
    let (_, tw) = task_pair(&fx, 40);
    let k = drive_gains(ModelName::Ur7e);
    for q in &tw {
        for j in 0..6 {
            assert!((q.current[j] - q.tau[j] / (k[j] * scale[j])).abs() < 1e-9);
        }
    }
    // Delay: the twin's joints follow the same commands later than the simulator's.
    let (sim, tw) = task_pair(&effects("delay"), 40);
    let moved = |s: &[calm::sim::PhysicsSample]| {
        s.iter()
            .position(|p| (p.q[0] - s[0].q[0]).abs() > 1e-3)
            .unwrap()
    };
    assert!(
        moved(&tw) > moved(&sim),
        "{} vs {}",
        moved(&tw),
        moved(&sim)
    );
}

/// How far the shoulder's measured current drifts between 0.25 s and 3 s after the arm stops
/// (the simulated arm is exactly still then), on the `ur7e-default` twin solved with
/// `twin_pgs_iterations` PGS passes: a 2 s quintic move between two poses of a recorded
/// random-waypoint stop (seed 12, where one pass let the shoulder creep by 1.1 A), then a hold.
fn post_stop_drift(twin_pgs_iterations: usize) -> f64 {
    let mut cfg = free_space(&Config::profile("quick").unwrap());
    cfg.sim.twin_pgs_iterations = twin_pgs_iterations;
    let a = [0.8995, -2.8096, 0.7479, 0.7881, -1.6692, 1.9049];
    let b = [0.8049, -3.0131, 0.57, 0.9468, -1.735, 2.3022];
    let params = EpisodeParams::nominal(&cfg, 4);
    let mut tw = Twin::in_scene(&cfg, effects("ur7e-default"), params, &a).unwrap();
    let (settle, mv, hold) = (120, 240, 480);
    let mut current = vec![];
    for n in 0..settle + mv + hold {
        let s = ((n as f64 - settle as f64) / mv as f64).clamp(0.0, 1.0);
        let ds = if (settle..settle + mv).contains(&n) {
            30.0 * s * s * (1.0 - s) * (1.0 - s) / (mv as f64 * DT)
        } else {
            0.0
        };
        let p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        let q: [f64; 6] = std::array::from_fn(|j| a[j] + p * (b[j] - a[j]));
        let qd: [f64; 6] = std::array::from_fn(|j| ds * (b[j] - a[j]));
        current.push(tw.exchange(&JointCommand { q, qd }).unwrap().current[1]);
    }
    let stop = settle + mv;
    (current[stop + 360] - current[stop + 30]).abs()
}

#[test]
fn the_twins_dry_friction_holds_a_stopped_joint() {
    // Four PGS passes (the profiles' default) hold the shoulder: what is left is the current
    // noise (0.015 A std). One pass lets it creep across its friction band.
    let held = post_stop_drift(Config::profile("quick").unwrap().sim.twin_pgs_iterations);
    assert!(held < 0.08, "the held shoulder's current drifted {held} A");
    let one_pass = post_stop_drift(1);
    eprintln!("post-stop shoulder drift: four passes {held:.4} A, one pass {one_pass:.4} A");
    assert!(
        one_pass > 3.0 * held.max(0.05),
        "one PGS pass: drift {one_pass} A, four: {held} A"
    );
}
