//! Deploy: the safety layer never emits a target outside its limits (random, adversarial and
//! NaN policy outputs); robot addresses are decided before any socket opens; the served twin
//! answers the driver with its own state, stops the arm within the watchdog when the connection
//! dies, is read by SDU's ur_rtde client, and `deploy` completes an episode on it with a
//! readable MCAP log. Every socket here is on 127.0.0.0/8.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::time::{Duration, Instant};

use calm::actuator::Effects;
use calm::config::Config;
use calm::deploy::{needs_confirmation, parse_host, SafetyLayer, Stop};
use calm::hardware::{Hardware, JointCommand, UdpPoseSource};
use calm::robot::RobotModel;
use calm::rtde::{DriverConfig, ServoProgram, UrDriver};
use calm::serve::{PoseStreamConfig, ServeConfig, ServedTwin};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

#[test]
fn no_policy_output_makes_the_safety_layer_emit_a_target_outside_its_limits() {
    let cfg = Config::profile("quick").unwrap();
    let model = RobotModel::builtin(cfg.robot.model);
    let q0 = cfg.sim.home_q;
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let (mut emitted, mut refused) = (0usize, 0usize);
    for run in 0..200 {
        let mut s = SafetyLayer::new(&cfg.safety, &model, 0.002, &q0).unwrap();
        for _ in 0..500 {
            let prev = *s.last();
            let want: [f64; 6] = std::array::from_fn(|j| match run % 4 {
                // Random targets anywhere, far outside the limits included.
                0 => rng.random_range(-20.0..20.0),
                // Adversarial: a huge step in one direction.
                1 => prev[j] + if j % 2 == 0 { 1e6 } else { -1e6 },
                // Small random walks (the normal case).
                2 => prev[j] + rng.random_range(-0.01..0.01),
                // NaN and infinities mixed in.
                _ => [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.3][rng.random_range(0..4)],
            });
            match s.check(&want) {
                Ok(t) => {
                    assert!(s.admissible(&prev, &t), "run {run}: {t:?} from {prev:?}");
                    emitted += 1;
                }
                Err(stop) => {
                    assert_eq!(*s.last(), prev, "a refused target changes nothing");
                    if want.iter().any(|v| !v.is_finite()) {
                        assert!(matches!(stop, Stop::BadAction { .. }), "{stop}");
                    }
                    refused += 1;
                }
            }
        }
    }
    assert!(
        emitted > 10_000 && refused > 1_000,
        "{emitted} emitted, {refused} refused"
    );
    // A start outside the limits is refused before anything moves.
    let mut bad = q0;
    bad[2] = 100.0;
    assert!(matches!(
        SafetyLayer::new(&cfg.safety, &model, 0.002, &bad),
        Err(Stop::JointLimit { joint: 2, .. })
    ));
    // Measured current over its limit stops.
    let s = SafetyLayer::new(&cfg.safety, &model, 0.002, &q0).unwrap();
    let mut i = [0.0; 6];
    i[1] = cfg.safety.max_current[1] + 0.1;
    assert!(matches!(
        s.check_current(&i),
        Err(Stop::Current { joint: 1, .. })
    ));
}

#[test]
fn robot_addresses_are_decided_before_any_socket_opens() {
    // These are decisions on text only: nothing here connects anywhere.
    let ip = parse_host("192.168.1.10").unwrap();
    assert!(needs_confirmation(ip));
    assert!(needs_confirmation(parse_host("10.0.0.2").unwrap()));
    assert!(!needs_confirmation(parse_host("127.0.0.1").unwrap()));
    assert!(!needs_confirmation(parse_host("localhost").unwrap()));
    assert!(!needs_confirmation(parse_host("::1").unwrap()));
    assert!(!needs_confirmation(parse_host("[::1]").unwrap()));
    let e = parse_host("ur7e.local").unwrap_err();
    assert!(e.contains("not an IP address"), "{e}");
    assert!(parse_host("").is_err());
    // The CLI refuses a bad address and a bad box size before connecting.
    let o = super::common::calm(&["deploy", "--robot", "robot.example"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an IP address"));
    let o = super::common::calm(&[
        "deploy",
        "--robot",
        "127.0.0.1",
        "--box-size",
        "0.3,nan,0.2",
    ]);
    assert!(!o.status.success());
}

fn loopback(last: u8) -> IpAddr {
    IpAddr::V4(Ipv4Addr::new(127, 0, 0, last))
}

fn serve(ip: IpAddr, rtde_port: u16, pose: Option<SocketAddr>) -> ServedTwin {
    let cfg = Config::profile("quick").unwrap();
    let fx = Effects::load(&std::path::Path::new(ROOT).join("configs/effects/ur7e-default.toml"))
        .unwrap();
    ServedTwin::start(
        &cfg,
        fx,
        ServeConfig {
            bind: ip,
            rtde_port,
            script_port: 0,
            dashboard_port: 0,
            pose: PoseStreamConfig {
                target: pose,
                ..PoseStreamConfig::default()
            },
            seed: 3,
            realtime: true,
        },
        Arc::new(|_| {}),
    )
    .unwrap()
}

/// `calm deploy` arguments against the served twin `tw` on `127.0.0.<last>`, the box pose on
/// `pose`, `seconds` per episode, the log at `log`, then `extra`; with `--json`.
fn deploy_args(
    tw: &ServedTwin,
    last: u8,
    pose: SocketAddr,
    seconds: &str,
    log: &std::path::Path,
    extra: &[&str],
) -> Vec<String> {
    let port = |a: SocketAddr| a.port().to_string();
    let mut a: Vec<String> = vec![
        "deploy".into(),
        "--robot".into(),
        format!("127.0.0.{last}"),
        "--rtde-port".into(),
        port(tw.rtde_addr()),
        "--script-port".into(),
        port(tw.script_addr()),
        "--dashboard-port".into(),
        port(tw.dashboard_addr()),
        "--box-pose-port".into(),
        pose.port().to_string(),
        "--seconds".into(),
        seconds.into(),
        "--log".into(),
        log.display().to_string(),
        "--json".into(),
    ];
    a.extend(extra.iter().map(|x| x.to_string()));
    a
}

fn calm_deploy(args: &[String]) -> std::process::Output {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    super::common::calm(&a)
}

fn driver(tw: &ServedTwin) -> UrDriver {
    UrDriver::connect(DriverConfig {
        rtde: tw.rtde_addr(),
        script: tw.script_addr(),
        frequency: 500.0,
        read_timeout: Duration::from_millis(200),
        connect_timeout: Duration::from_secs(2),
        program: ServoProgram::default(),
        send_program: true,
    })
    .unwrap()
}

#[test]
fn the_driver_reads_the_twin_and_a_dropped_connection_stops_the_arm_within_the_watchdog() {
    let tw = serve(loopback(1), 0, None);
    let mut d = driver(&tw);
    let t0 = Instant::now();
    while !tw.controller().program_running() {
        d.watch().unwrap();
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "the program never started"
        );
    }
    // The state over RTDE is the twin's.
    let s = d.watch().unwrap();
    let (q, _) = tw.controller().joint_state();
    for j in 0..6 {
        assert!(
            (s.q[j] - q[j]).abs() < 5e-3,
            "joint {j}: {} vs {}",
            s.q[j],
            q[j]
        );
    }
    assert_eq!(d.status().robot_mode, 7);
    assert_eq!(d.status().safety_mode, 1);
    // Move a little through the Hardware trait.
    let mut target = d.status().target_q;
    for _ in 0..100 {
        target[0] += 0.001;
        d.exchange(&JointCommand {
            q: target,
            qd: [0.0; 6],
        })
        .unwrap();
    }
    assert!((d.status().target_q[0] - target[0]).abs() < 2e-3);
    // The connection dies mid-motion: the watchdog (25 cycles of 2 ms) stops the arm.
    d.close();
    let t0 = Instant::now();
    while tw.controller().halts().is_empty() {
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "the arm was never stopped"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let h = &tw.controller().halts()[0];
    assert!(h.reason.contains("watchdog"), "{h:?}");
    // Never before the watchdog's 50 ms; later only by the cycles the twin ran back to back to
    // catch up with the wall clock (the watchdog also waits 50 ms of wall-clock time).
    let after = h.time - h.watchdog_changed_at;
    assert!(
        (0.050 - 1e-9..0.5).contains(&after),
        "stopped {after:.3} s (controller time) after the last update"
    );
}

/// SDU's ur_rtde (PyPI `ur-rtde`) reads the twin: `actual_q` and `actual_current` match the
/// twin's state, and it disconnects cleanly. The client's port is fixed at 30004, so the twin
/// binds 127.0.0.3. Python: `CALM_PYTHON` or `python3` (CI installs ur-rtde).
#[test]
fn sdu_ur_rtde_reads_the_twin() {
    let tw = serve(loopback(3), 30004, None);
    let py = std::env::var("CALM_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = r#"
import json, time, rtde_receive
r = rtde_receive.RTDEReceiveInterface("127.0.0.3", 500.0)
time.sleep(0.3)
out = {"q": r.getActualQ(), "i": r.getActualCurrent(), "t": r.getTimestamp(),
       "mode": r.getRobotMode(), "safety": r.getSafetyMode()}
r.disconnect()
print(json.dumps(out))
"#;
    // Let the arm settle under gravity first.
    std::thread::sleep(Duration::from_millis(1500));
    let (q_before, i_before) = tw.controller().joint_state();
    let o = std::process::Command::new(&py)
        .args(["-c", script])
        .output()
        .expect("python runs");
    assert!(
        o.status.success(),
        "ur_rtde client failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let (q, i) = tw.controller().joint_state();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for j in 0..6 {
        let qj = v["q"][j].as_f64().unwrap();
        let ij = v["i"][j].as_f64().unwrap();
        // The arm rests: ur_rtde's reading lies between the twin's states before and after.
        let (lo, hi) = (q_before[j].min(q[j]), q_before[j].max(q[j]));
        assert!(
            qj >= lo - 5e-4 && qj <= hi + 5e-4,
            "q{j}: {qj} vs [{lo}, {hi}]"
        );
        // Current the same way, with the twin's measurement noise as slack.
        let (lo, hi) = (i_before[j].min(i[j]), i_before[j].max(i[j]));
        assert!(
            ij >= lo - 0.1 && ij <= hi + 0.1,
            "i{j}: {ij} vs [{lo}, {hi}]"
        );
    }
    assert!(v["t"].as_f64().unwrap() > 0.0);
    assert_eq!(v["mode"], 7);
    assert_eq!(v["safety"], 1);
}

/// `calm twin serve` + `calm deploy --robot 127.0.0.x` complete an episode with the shipped
/// student, and the MCAP log reads back with its topics.
#[test]
fn slow_deploy_completes_an_episode_on_the_served_twin() {
    let pose = UdpPoseSource::bind(SocketAddr::new(loopback(4), 0)).unwrap();
    let pose_addr = pose.local_addr().unwrap();
    drop(pose);
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("deploy.mcap");
    // The served twin's watchdog stops the program when the client is silent for 50 ms of
    // wall-clock time, which is right for a starved client; on a loaded 2-core test machine
    // the parallel tests can starve this one (seen once in a full CI run, never alone). Such a
    // stop is run once more, on a fresh twin; anything else fails at once.
    let mut attempt = 0;
    let v: serde_json::Value = loop {
        let tw = serve(loopback(4), 0, Some(pose_addr));
        let o = calm_deploy(&deploy_args(&tw, 4, pose_addr, "12", &log, &[]));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        attempt += 1;
        if v["per_episode"][0]["stop_key"] != "program_stopped" || attempt == 2 {
            break v;
        }
        eprintln!("watchdog stop on a starved client, run once more: {v}");
    };
    assert_eq!(v["episodes"], 1);
    assert_eq!(v["robot"], "calm twin");
    let ep = &v["per_episode"][0];
    assert!(ep["policy_steps"].as_u64().unwrap() > 30, "{v}");
    // It ended by success, the time limit, or a safety decision on the policy's motion (the
    // current or workspace limit, which the real-time twin can meet on an unlucky interleaving);
    // never by the plumbing: a lost connection, a stale pose, a mode change or a stopped program.
    let key = ep["stop_key"].as_str().unwrap_or("none");
    assert!(["none", "current_limit", "workspace"].contains(&key), "{v}");
    assert!(v["loop"]["period_mean_ms"].as_f64().unwrap() > 30.0);
    let msgs = calm::record::read_messages(&log, None).unwrap();
    for t in calm::deploy::TOPICS {
        if t != "/deploy/events" || ep["success"] == true {
            assert!(msgs.iter().any(|m| m.topic == t), "{t} missing");
        }
    }
}

/// `--dry-run` connects, streams observations and the policy's proposed actions into the log,
/// and never sends the control program: the twin's arm stays where it was.
#[test]
fn slow_dry_run_streams_observations_and_actions_without_moving_the_arm() {
    let pose = UdpPoseSource::bind(SocketAddr::new(loopback(5), 0)).unwrap();
    let pose_addr = pose.local_addr().unwrap();
    drop(pose);
    let tw = serve(loopback(5), 0, Some(pose_addr));
    let (q_before, _) = tw.controller().joint_state();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("dry.mcap");
    let o = calm_deploy(&deploy_args(&tw, 5, pose_addr, "3", &log, &["--dry-run"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["dry_run"], true);
    let ep = &v["per_episode"][0];
    assert!(ep["stop"].is_null(), "{v}");
    assert!(ep["policy_steps"].as_u64().unwrap() > 60, "{v}");
    assert!(!tw.controller().program_running());
    // The arm settles under gravity on the twin's position loop (a few tens of mrad at the
    // shoulder) and no more: a deployed episode moves it by tenths of a radian.
    let (q_after, _) = tw.controller().joint_state();
    for j in 0..6 {
        assert!(
            (q_after[j] - q_before[j]).abs() < 0.05,
            "joint {j} moved: {q_before:?} → {q_after:?}"
        );
    }
    let eps = calm::deploy::read_log(&log).unwrap();
    assert_eq!(eps.len(), 1);
    let steps = &eps[0].steps;
    assert_eq!(steps.len() as u64, ep["policy_steps"].as_u64().unwrap());
    // The proposed actions are logged (the student does propose motion) but none was sent: the
    // controller's target (which follows the resting arm while no program runs) stayed with it.
    assert!(steps
        .iter()
        .any(|s| s.action.iter().any(|a| a.abs() > 1e-3)));
    for s in steps {
        for j in 0..6 {
            assert!(
                (s.target_q[j] - q_before[j]).abs() < 0.05,
                "{:?}",
                s.target_q
            );
        }
    }
}

/// A connection that dies mid-episode (the controller goes away) ends the episode with the
/// `connection` stop, and the MCAP log is complete and readable.
#[test]
fn slow_a_connection_killed_mid_episode_ends_it_with_a_readable_log() {
    let pose = UdpPoseSource::bind(SocketAddr::new(loopback(6), 0)).unwrap();
    let pose_addr = pose.local_addr().unwrap();
    drop(pose);
    let mut tw = serve(loopback(6), 0, Some(pose_addr));
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("killed.mcap");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_calm"))
        .args(deploy_args(&tw, 6, pose_addr, "30", &log, &[]))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Let the episode run, then take the controller away.
    let t0 = Instant::now();
    while !tw.controller().program_running() && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        tw.controller().program_running(),
        "the episode never started"
    );
    std::thread::sleep(Duration::from_secs(2));
    tw.stop();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["stops"]["connection"], 1, "{v}");
    assert!(
        v["per_episode"][0]["seconds"].as_f64().unwrap() < 25.0,
        "{v}"
    );
    let eps = calm::deploy::read_log(&log).unwrap();
    assert_eq!(eps.len(), 1);
    assert!(eps[0].steps.len() > 30);
    assert!(
        eps[0].events.iter().any(|e| e.key == "connection"),
        "{:?}",
        eps[0].events
    );
}

/// Without a box pose stream the episode stops at its first policy step with `stale_pose`,
/// before any target is sent.
#[test]
fn slow_a_missing_box_pose_stops_the_episode() {
    let pose = UdpPoseSource::bind(SocketAddr::new(loopback(7), 0)).unwrap();
    let pose_addr = pose.local_addr().unwrap();
    drop(pose);
    // The twin streams no pose at all.
    let tw = serve(loopback(7), 0, None);
    let (q_before, _) = tw.controller().joint_state();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("nopose.mcap");
    let o = calm_deploy(&deploy_args(&tw, 7, pose_addr, "5", &log, &[]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["stops"]["stale_pose"], 1, "{v}");
    assert_eq!(v["per_episode"][0]["policy_steps"], 0, "{v}");
    let (q_after, _) = tw.controller().joint_state();
    for j in 0..6 {
        assert!((q_after[j] - q_before[j]).abs() < 0.05);
    }
    let eps = calm::deploy::read_log(&log).unwrap();
    assert!(eps[0].events.iter().any(|e| e.key == "stale_pose"));
}
