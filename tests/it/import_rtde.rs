//! `calm import-rtde-csv`: the real UR3e log imports and is read back (our reader and the `mcap`
//! Python package); malformed CSVs are clear errors.

use std::process::Command;

use calm::record::paired::PairedRecording;

use super::common::calm;

const UR3E: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/real/ur3e/wave_currentData_100v_40a.csv"
);

#[test]
fn real_ur3e_recording_imports_and_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ur3e.mcap");
    let o = calm(&[
        "import-rtde-csv",
        UR3E,
        "--model",
        "ur3e",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["command_source"], "target_q/target_qd");
    let n = v["samples"].as_u64().unwrap();
    // ~56 s at 120 Hz.
    assert!((6500..6800).contains(&n), "{n} samples");

    let rec = PairedRecording::load(&out).unwrap();
    assert_eq!(rec.info.hardware, "robot");
    assert_eq!(rec.samples.len() as u64, n);
    // The nominal sim follows the replayed commands; the real shoulder swings towards −π.
    let min_q1 = rec
        .samples
        .iter()
        .map(|s| s.hw_q[1])
        .fold(f64::INFINITY, f64::min);
    assert!(min_q1 < -2.5, "shoulder reached only {min_q1}");
    let track = rec
        .samples
        .iter()
        .map(|s| (s.sim_q[1] - s.hw_q[1]).abs())
        .fold(0.0, f64::max);
    assert!(
        track < 0.05,
        "sim deviates {track} rad from the real shoulder"
    );
    // Real shoulder current reaches amperes.
    assert!(rec.samples.iter().any(|s| s.hw_current[1].abs() > 1.0));

    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_mcap.py");
    let py = Command::new("python3")
        .args([
            script,
            out.to_str().unwrap(),
            "/paired/info=calm.PairedInfo",
            "/cmd/joint_target=calm.JointCommand",
            "/sim/joint_state=calm.JointState",
            "/robot/joint_state=calm.HardwareState",
        ])
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}{}",
        String::from_utf8_lossy(&py.stdout),
        String::from_utf8_lossy(&py.stderr)
    );
}

fn csv(header: &str, rows: &[String]) -> String {
    let mut s = header.to_string();
    s.push('\n');
    for r in rows {
        s += r;
        s.push('\n');
    }
    s
}

fn header() -> String {
    let mut h = vec!["timestamp".to_string()];
    for p in [
        "target_q",
        "target_qd",
        "actual_q",
        "actual_qd",
        "actual_current",
    ] {
        h.extend((0..6).map(|i| format!("{p}_{i}")));
    }
    h.join(" ")
}

fn row(t: f64, v: &str) -> String {
    let mut r = vec![format!("{t}")];
    r.extend((0..30).map(|_| v.to_string()));
    r.join(" ")
}

#[test]
fn malformed_csvs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(String, &str)> = vec![
        (
            csv("timestamp actual_q_0", &[row(0.0, "0")]),
            "missing column",
        ),
        (
            csv(
                &header(),
                &[row(0.0, "0"), row(0.008, "0"), row(0.004, "0")],
            ),
            "does not increase",
        ),
        (csv(&header(), &[row(0.0, "0"), row(0.008, "nan")]), "nan"),
        (
            csv(&header(), &[row(0.0, "0"), row(0.008, "abc")]),
            "not a number",
        ),
    ];
    for (i, (text, want)) in cases.iter().enumerate() {
        let f = dir.path().join(format!("c{i}.csv"));
        std::fs::write(&f, text).unwrap();
        let out = dir.path().join(format!("c{i}.mcap"));
        let o = calm(&[
            "import-rtde-csv",
            f.to_str().unwrap(),
            "--model",
            "ur3e",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "case {i}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.to_lowercase().contains(want), "case {i}: {err}");
        assert!(!out.exists(), "case {i}: no output on error");
    }
    // A log without target columns falls back to actual_q/actual_qd.
    let mut h = vec!["timestamp".to_string()];
    for p in ["actual_q", "actual_qd", "actual_current"] {
        h.extend((0..6).map(|i| format!("{p}_{i}")));
    }
    let rows: Vec<String> = (0..50)
        .map(|k| {
            let mut r = vec![format!("{}", k as f64 * 0.008)];
            r.extend((0..18).map(|_| "0".to_string()));
            r.join(" ")
        })
        .collect();
    let f = dir.path().join("actual.csv");
    std::fs::write(&f, csv(&h.join(" "), &rows)).unwrap();
    let out = dir.path().join("actual.mcap");
    let o = calm(&[
        "import-rtde-csv",
        f.to_str().unwrap(),
        "--model",
        "ur3e",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["command_source"], "actual_q/actual_qd");
}
