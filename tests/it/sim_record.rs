//! `calm sim rollout --record`: the MCAP file has every documented topic, is read back by our
//! reader and by the `mcap` Python package, and a failed run leaves no partial file.

use std::process::Command;

use calm::record::read_messages;
use calm::sim::SIM_TOPICS;

use super::common::calm;

#[test]
fn rollout_recording_has_documented_topics_and_is_read_by_python_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("roll.mcap");
    let o = calm(&[
        "sim",
        "rollout",
        "--policy",
        "sine",
        "--episodes",
        "2",
        "--steps",
        "20",
        "--seed",
        "4",
        "--record",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["episodes"], 2);
    assert_eq!(summary["policy_steps"], 40);

    // Our reader: 4 physics samples per policy step on the 120 Hz topics.
    let msgs = read_messages(&out, None).unwrap();
    for (topic, schema) in SIM_TOPICS {
        let n = msgs.iter().filter(|m| m.topic == topic).count();
        assert!(n > 0, "no messages on {topic}");
        assert!(msgs
            .iter()
            .filter(|m| m.topic == topic)
            .all(|m| m.schema == schema));
    }
    let js: Vec<_> = msgs
        .iter()
        .filter(|m| m.topic == "/sim/joint_state")
        .collect();
    assert_eq!(js.len(), 2 * 20 * 4);
    assert_eq!(js[0].data["q"].as_array().unwrap().len(), 6);
    assert!(
        js.windows(2).all(|w| w[1].log_time > w[0].log_time),
        "log times must increase"
    );
    let scene = msgs.iter().find(|m| m.topic == "/sim/scene").unwrap();
    let ents = scene.data["entities"].as_array().unwrap();
    assert!(ents
        .iter()
        .any(|e| e["id"] == "robot" && !e["cylinders"].as_array().unwrap().is_empty()));
    assert!(ents
        .iter()
        .any(|e| e["id"] == "box" && e["cubes"].as_array().unwrap().len() == 1));

    // The mcap Python package (CI installs it).
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_mcap.py");
    let mut args = vec![script.to_string(), out.display().to_string()];
    args.extend(SIM_TOPICS.iter().map(|(t, s)| format!("{t}={s}")));
    let py = Command::new("python3")
        .args(&args)
        .output()
        .expect("python3 runs");
    assert!(
        py.status.success(),
        "python mcap check failed: {}\n{}",
        String::from_utf8_lossy(&py.stdout),
        String::from_utf8_lossy(&py.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(v["messages"]["/sim/joint_state"], 160);
}

#[test]
fn failed_recording_leaves_no_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mcap");
    // A config error happens before anything is written.
    let o = calm(&[
        "sim",
        "rollout",
        "--profile",
        "nope",
        "--record",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
    assert!(!dir.path().join("x.mcap.tmp").exists());
}

#[test]
fn bench_sim_prints_one_json_object() {
    let o = calm(&[
        "bench",
        "sim",
        "--envs",
        "2",
        "--seconds",
        "0.2",
        "--threads",
        "1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "physics_steps_per_s",
        "policy_steps_per_s",
        "envs",
        "threads",
        "solver_iterations",
        "pd_updates",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    assert_eq!(v["envs"], 2);
    assert_eq!(v["threads"], 1);
    let pol = v["policy_steps_per_s"].as_f64().unwrap();
    let phys = v["physics_steps_per_s"].as_f64().unwrap();
    assert!((phys / pol - 4.0).abs() < 1e-9);
}

/// The deploy log's 3D scene places the arm by forward kinematics from the measured joints:
/// at the same joints it is where the simulator's bodies are.
#[test]
fn forward_kinematics_places_the_colliders_where_the_simulator_has_them() {
    let cfg = calm::config::Config::profile("quick").unwrap();
    let model = calm::robot::RobotModel::builtin(cfg.robot.model);
    let env = calm::sim::Env::new(&cfg, 3).unwrap();
    let q = *env.world().q();
    let fk = model.collider_poses(&calm::sim::mount_pose(&cfg), &q);
    let sim = env.world().arm_shapes();
    assert_eq!(fk.len(), sim.len());
    for ((n1, s1, p1), (n2, s2, p2)) in fk.iter().zip(&sim) {
        assert_eq!(n1, n2);
        assert_eq!(s1, s2);
        let d = (p1.translation.vector - p2.translation.vector).norm();
        let a = p1.rotation.angle_to(&p2.rotation);
        assert!(d < 1e-4 && a < 1e-4, "{n1}: {d} m, {a} rad");
    }
}
