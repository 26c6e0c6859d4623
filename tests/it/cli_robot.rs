//! The `calm robot` and `calm config` commands as a user runs them: JSON shapes and clear errors.

use std::process::Command;

fn calm(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_calm"))
        .args(args)
        .output()
        .expect("run calm");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s.trim()).unwrap_or_else(|e| panic!("not one JSON object ({e}): {s}"))
}

#[test]
fn fk_json_has_every_link_and_the_flange() {
    let (rc, out, err) = calm(&[
        "robot",
        "fk",
        "--model",
        "ur7e",
        "--q",
        "0,-1.5708,1.5708,-1.5708,-1.5708,0",
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["model"], "ur7e");
    assert_eq!(v["q"].as_array().unwrap().len(), 6);
    for link in [
        "base_link",
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
        "flange",
        "tool0",
    ] {
        assert_eq!(
            v["links"][link]["position"].as_array().unwrap().len(),
            3,
            "{link}"
        );
        assert_eq!(
            v["links"][link]["quaternion"].as_array().unwrap().len(),
            4,
            "{link}"
        );
    }
    assert_eq!(v["flange"], v["links"]["tool0"]);
}

#[test]
fn ik_json_round_trips_through_fk() {
    let (rc, out, err) = calm(&[
        "robot",
        "ik",
        "--model",
        "ur10e",
        "--position",
        "0.5,0.2,0.4",
        "--quaternion",
        "0,1,0,0",
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    let sols = v["solutions"].as_array().unwrap();
    assert!(sols.len() >= 2);
    let q: Vec<String> = sols[0]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap().to_string())
        .collect();
    let (_, fk, _) = calm(&[
        "robot",
        "fk",
        "--model",
        "ur10e",
        "--q",
        &q.join(","),
        "--json",
    ]);
    let p = json(&fk)["flange"]["position"].clone();
    for (i, want) in [0.5, 0.2, 0.4].iter().enumerate() {
        assert!((p[i].as_f64().unwrap() - want).abs() < 1e-6);
    }
}

#[test]
fn ik_of_an_unreachable_pose_fails_clearly() {
    let (rc, _, err) = calm(&[
        "robot",
        "ik",
        "--position",
        "3,0,0",
        "--quaternion",
        "1,0,0,0",
    ]);
    assert_ne!(rc, 0);
    assert!(err.contains("unreachable"), "{err}");
}

#[test]
fn dynamics_json_gives_six_torques_and_payload_changes_them() {
    let q = "0,-1.0,0.5,-1.0,0.3,0";
    let (rc, out, _) = calm(&["robot", "dynamics", "--model", "ur7e", "--q", q, "--json"]);
    assert_eq!(rc, 0);
    let t0 = json(&out)["tau"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect::<Vec<_>>();
    assert_eq!(t0.len(), 6);
    let (rc, out, _) = calm(&[
        "robot",
        "dynamics",
        "--model",
        "ur7e",
        "--q",
        q,
        "--payload-mass",
        "3",
        "--payload-com",
        "0,0,0.05",
        "--json",
    ]);
    assert_eq!(rc, 0);
    let t1 = json(&out)["tau"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect::<Vec<_>>();
    assert!(
        (t1[1] - t0[1]).abs() > 1.0,
        "payload must load the shoulder: {t0:?} vs {t1:?}"
    );
}

#[test]
fn bad_input_exits_nonzero_with_a_message_naming_the_problem() {
    let cases: [(&[&str], &str); 6] = [
        (&["robot", "fk", "--q", "0,0,0"], "expected 6"),
        (&["robot", "fk", "--q", "0,0,NaN,0,0,0"], "not finite"),
        (&["robot", "fk", "--q", "0,0,x,0,0,0"], "not a number"),
        (&["robot", "info", "--model", "ur42"], "unknown robot model"),
        (
            &["robot", "dynamics", "--q", "0,0,0,0,0,0", "--qd", "1,2"],
            "--qd",
        ),
        (&["config", "--profile", "fast"], "unknown profile"),
    ];
    for (args, want) in cases {
        let (rc, _, err) = calm(args);
        assert_eq!(rc, 2, "{args:?}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn malformed_urdf_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.urdf");
    std::fs::write(&bad, "<robot name=\"x\"><link name=\"a\"></robot>").unwrap();
    let (rc, _, err) = calm(&["robot", "info", "--urdf", bad.to_str().unwrap()]);
    assert_eq!(rc, 2);
    assert!(
        err.contains("malformed URDF") && err.contains("bad.urdf"),
        "{err}"
    );

    // Well-formed XML but the wrong structure: no flange frame.
    let no_tool = dir.path().join("notool.urdf");
    std::fs::write(&no_tool, "<robot name=\"x\"><link name=\"a\"/><link name=\"b\"/><joint name=\"j\" type=\"revolute\"><parent link=\"a\"/><child link=\"b\"/><limit effort=\"1\" velocity=\"1\" lower=\"-1\" upper=\"1\"/></joint></robot>").unwrap();
    let (rc, _, err) = calm(&[
        "robot",
        "fk",
        "--urdf",
        no_tool.to_str().unwrap(),
        "--q",
        "0,0,0,0,0,0",
    ]);
    assert_eq!(rc, 2);
    assert!(err.contains("tool0"), "{err}");

    let (rc, _, err) = calm(&["robot", "info", "--urdf", "/nonexistent/x.urdf"]);
    assert_eq!(rc, 2);
    assert!(err.contains("cannot read URDF"), "{err}");
}

#[test]
fn shipped_urdf_files_load_from_disk_like_the_builtins() {
    for m in ["ur3e", "ur7e", "ur10e"] {
        let path = format!("{}/assets/{m}.urdf", env!("CARGO_MANIFEST_DIR"));
        let (rc, a, err) = calm(&[
            "robot",
            "fk",
            "--urdf",
            &path,
            "--q",
            "0.1,0.2,0.3,0.4,0.5,0.6",
            "--json",
        ]);
        assert_eq!(rc, 0, "{err}");
        let (_, b, _) = calm(&[
            "robot",
            "fk",
            "--model",
            m,
            "--q",
            "0.1,0.2,0.3,0.4,0.5,0.6",
            "--json",
        ]);
        assert_eq!(json(&a)["flange"], json(&b)["flange"]);
    }
}
