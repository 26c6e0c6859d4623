//! `calm demo`: the served twin, the shipped student deployed over RTDE, the simulator replay
//! and the report, end to end on loopback.

use std::process::Command;

/// One short demo episode leaves a readable MCAP with the 3D scene and the comparison topics,
/// the figures and a report whose numbers are the summary's.
#[test]
fn slow_demo_writes_the_mcap_and_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = super::common::calm(&[
        "demo",
        "--episodes",
        "1",
        "--seconds",
        "6",
        "--seed",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"], 1);
    let ep = &v["per_episode"][0];
    assert_eq!(ep["seed"], 5);
    let steps = ep["policy_steps"].as_u64().unwrap();
    assert!(steps > 30, "{v}");
    assert_eq!(ep["compared_steps"].as_u64().unwrap(), steps, "{v}");
    // The replay runs the same scene: the arm starts where the twin's did and, in free motion
    // before contact, follows it closely; the currents are of the same size.
    assert!(ep["replay_q_rms_mrad"].as_f64().unwrap() < 100.0, "{v}");
    let mae = v["current_mae_mapped"].as_f64().unwrap();
    assert!(mae > 0.0 && mae < 2.0, "{v}");
    for f in [
        "report.md",
        "box_height.png",
        "currents.png",
        "stage.png",
        "summary.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(
        !out.join("deploy.mcap").exists(),
        "the deploy log is folded into demo.mcap"
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains(&format!("{}/1 episodes", v["successes"])),
        "{report}"
    );
    assert!(report.contains("![currents.png](currents.png)"));
    let mcap = out.join("demo.mcap");
    let msgs = calm::record::read_messages(&mcap, None).unwrap();
    let count = |t: &str| msgs.iter().filter(|m| m.topic == t).count() as u64;
    for t in [
        "/demo/current",
        "/demo/stage",
        "/demo/box_height",
        "/robot/state",
    ] {
        assert_eq!(count(t), steps, "{t}");
    }
    let scene = msgs.iter().find(|m| m.topic == "/deploy/scene").unwrap();
    let ents = scene.data["entities"].as_array().unwrap();
    for id in ["robot", "table", "box"] {
        assert!(ents.iter().any(|e| e["id"] == id), "{id} missing");
    }
    let c = msgs.iter().find(|m| m.topic == "/demo/current").unwrap();
    for k in ["measured", "mapped", "nominal"] {
        let a = c.data[k].as_array().unwrap();
        assert_eq!(a.len(), 6);
        assert!(a.iter().all(|x| x.as_f64().unwrap().is_finite()));
    }
    // The episode start event carries the twin's box.
    let start = msgs
        .iter()
        .find(|m| m.topic == "/deploy/events" && m.data["event"] == "episode")
        .unwrap();
    assert_eq!(start.data["box_size"], ep["box_size"]);
    // The mcap Python package reads it with Foxglove's schemas.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_mcap.py");
    let py = Command::new("python3")
        .args([
            script,
            mcap.to_str().unwrap(),
            "/deploy/scene=foxglove.SceneUpdate",
            "/box/pose=foxglove.PoseInFrame",
            "/demo/current=calm.CurrentComparison",
        ])
        .output()
        .expect("python3 runs");
    assert!(
        py.status.success(),
        "{}{}",
        String::from_utf8_lossy(&py.stdout),
        String::from_utf8_lossy(&py.stderr)
    );
}

/// A missing student folder is a clear error before anything is served.
#[test]
fn demo_refuses_a_missing_policy() {
    let dir = tempfile::tempdir().unwrap();
    let o = super::common::calm(&[
        "demo",
        "--policy",
        dir.path().join("nope").to_str().unwrap(),
        "--out",
        dir.path().join("out").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("nope"), "{err}");
}
