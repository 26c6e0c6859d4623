//! Gap diagnosis: clean data yields no effect, single effects are found on the right joints with
//! their parameters, short recordings are refused, and the CLI writes the contract's JSON and a
//! readable report.

use super::common::calm;
use std::path::{Path, PathBuf};
use std::process::Command;

use calm::actuator::Effects;
use calm::config::Config;
use calm::gap::{bench::pairs_of_truth, diagnose, GapError};
use calm::record::paired::PairedRecording;

fn record(dir: &Path, name: &str, effects_toml: &str, seconds: f64, seed: u64) -> PathBuf {
    super::common::twin_recording(dir, name, effects_toml, seconds, seed)
}

#[test]
fn slow_clean_and_noise_only_recordings_yield_no_effect() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::profile("quick").unwrap();
    for (name, fx) in [("none", ""), ("noise", "[[effect]]\nkind = \"current_noise\"\nstd = [0.03, 0.03, 0.03, 0.02, 0.02, 0.02]\nquantum = [0.001, 0.001, 0.001, 0.001, 0.001, 0.001]\n")] {
        let rec = PairedRecording::load(&record(dir.path(), name, fx, 90.0, 11)).unwrap();
        let d = diagnose(&rec, &cfg).unwrap();
        assert!(d.effects.is_empty(), "{name}: spurious effects {:?}", d.effects.iter().map(|e| (&e.kind, &e.joints)).collect::<Vec<_>>());
        if name == "noise" {
            // Reported as a floor, close to the configured std.
            assert!((d.noise_floor[1] - 0.03).abs() < 0.005, "noise floor {:?}", d.noise_floor);
            assert!(d.effects_toml.contains("current_noise"));
        }
    }
}

#[test]
fn slow_coulomb_on_two_joints_is_found_there_with_its_torque() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::profile("quick").unwrap();
    let rec = PairedRecording::load(&record(
        dir.path(),
        "coulomb",
        "[[effect]]\nkind = \"coulomb\"\njoints = [0, 2]\ntorque = [4.0, 2.5]\n",
        120.0,
        12,
    ))
    .unwrap();
    let d = diagnose(&rec, &cfg).unwrap();
    let c = d
        .effects
        .iter()
        .find(|e| e.kind == "coulomb")
        .expect("coulomb identified");
    assert_eq!(
        c.joints,
        vec![0, 2],
        "{:?}",
        d.effects
            .iter()
            .map(|e| (&e.kind, &e.joints))
            .collect::<Vec<_>>()
    );
    let t: Vec<f64> = c.params["torque"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (t[0] - 4.0).abs() < 0.4 && (t[1] - 2.5).abs() < 0.25,
        "torques {t:?}"
    );
    assert!(c.heldout_mae_after < 0.5 * c.heldout_mae_before);
    assert!(d.shrink.shrink > 0.7, "shrink {}", d.shrink.shrink);
    assert!(
        d.shrink.resim_shrink > 0.5,
        "re-simulation shrink {}",
        d.shrink.resim_shrink
    );
    // Where: the base joint carries a large share of the gap, and reversals are a cell.
    assert!(d.where_.per_joint[0].share > 0.2);
    assert!(
        d.where_.per_joint[0].regimes["reversal"]["samples"]
            .as_u64()
            .unwrap()
            > 0
    );
}

#[test]
fn slow_a_command_delay_is_found_with_its_length() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::profile("quick").unwrap();
    let rec = PairedRecording::load(&record(
        dir.path(),
        "delay",
        "[[effect]]\nkind = \"delay\"\nseconds = [0.025, 0.025, 0.025, 0.025, 0.025, 0.025]\n",
        90.0,
        13,
    ))
    .unwrap();
    let d = diagnose(&rec, &cfg).unwrap();
    let e = d
        .effects
        .iter()
        .find(|e| e.kind == "delay")
        .expect("delay identified");
    assert!(e.joints.len() >= 5, "{:?}", e.joints);
    for s in e.params["seconds"].as_array().unwrap() {
        assert!((s.as_f64().unwrap() - 0.025).abs() <= 0.002, "{s}");
    }
    assert!(
        d.where_
            .lag_s
            .iter()
            .filter(|l| (**l - 0.025).abs() < 0.005)
            .count()
            >= 4,
        "lags {:?}",
        d.where_.lag_s
    );
}

#[test]
fn too_short_recordings_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let rec = PairedRecording::load(&record(dir.path(), "short", "", 10.0, 1)).unwrap();
    match diagnose(&rec, &Config::profile("quick").unwrap()) {
        Err(GapError::TooShort { seconds, .. }) => assert!((seconds - 10.0).abs() < 0.1),
        other => panic!(
            "expected TooShort, got {:?}",
            other.map(|d| d.effects.len())
        ),
    }
}

#[test]
fn noise_is_not_scored_as_an_effect() {
    let fx = Effects::parse("[[effect]]\nkind = \"current_noise\"\nstd = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]\nquantum = [0, 0, 0, 0, 0, 0]\n[[effect]]\nkind = \"payload\"\nmass = 1.0\ncom = [0, 0, 0]\n", "x").unwrap();
    let p = pairs_of_truth(&fx);
    assert_eq!(p.len(), 1);
    assert!(p.iter().all(|(k, _)| k == "payload"));
}

#[test]
fn slow_cli_prints_the_contract_json_and_writes_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let data = record(
        dir.path(),
        "visc",
        "[[effect]]\nkind = \"viscous\"\njoints = [1]\ncoeff = [3.0]\n",
        60.0,
        14,
    );
    let report = dir.path().join("report");
    let v = diagnose_json(&data, &report);
    for k in [
        "where",
        "effects",
        "shrink",
        "effects_toml",
        "position_loop",
        "implausible",
        "excitation",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    // A twin runs the simulator's own loop: no kinematic replay, nothing implausible.
    assert_eq!(v["position_loop"]["servo"], false);
    assert!(
        v["implausible"].as_array().unwrap().is_empty(),
        "{}",
        v["implausible"]
    );
    assert_eq!(v["where"]["per_joint"].as_array().unwrap().len(), 6);
    assert_eq!(v["where"]["lag_s"].as_array().unwrap().len(), 6);
    for k in [
        "current_mae_before",
        "current_mae_after",
        "resim_current_mae_after",
        "q_mae_before",
        "q_mae_after",
    ] {
        assert!(v["shrink"][k].is_number(), "shrink.{k}");
    }
    let e = &v["effects"][0];
    for k in [
        "kind",
        "joints",
        "params",
        "uncertainty",
        "heldout_mae_before",
        "heldout_mae_after",
    ] {
        assert!(e.get(k).is_some(), "effects[0].{k}");
    }
    assert!(v["effects"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e["kind"] == "viscous" && e["joints"] == serde_json::json!([1])));
    for f in ["summary.md", "where.png", "shrink.png", "traces.png"] {
        let p = report.join(f);
        assert!(
            p.exists() && std::fs::metadata(&p).unwrap().len() > 100,
            "{f}"
        );
    }
    // The identified effects as an effects file the twin loads.
    let toml = std::fs::read_to_string(report.join("effects.toml")).unwrap();
    let fx = calm::actuator::Effects::parse(&toml, "effects.toml").unwrap();
    assert!(!fx.effects.is_empty() && toml.contains("viscous"), "{toml}");
    let md = std::fs::read_to_string(report.join("summary.md")).unwrap();
    assert!(md.contains("## Where the gap lies") && md.contains("viscous"));
    // Plausibility is stated either way: in range, or a table of what is not.
    let plausible = v["implausible"].as_array().unwrap().is_empty();
    assert!(md.contains("## Plausibility"));
    assert_eq!(md.contains("Every identified value is inside"), plausible);
    Effects::load(&report.join("effects.toml"))
        .expect("the identified effects file is a valid effects file");
}

#[test]
fn slow_policy_success_is_reported_on_nominal_identified_and_twin_hardware() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("delay.mcap");
    let fx = dir.path().join("delay.toml");
    std::fs::write(
        &fx,
        "[[effect]]\nkind = \"delay\"\nseconds = [0.025, 0.025, 0.025, 0.025, 0.025, 0.025]\n",
    )
    .unwrap();
    let o = calm(&[
        "collect-current",
        "--effects",
        fx.to_str().unwrap(),
        "--minutes",
        "1",
        "--seed",
        "3",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let policy = concat!(env!("CARGO_MANIFEST_DIR"), "/models/scripted-squeeze-lift");
    let o = calm(&[
        "gap",
        "diagnose",
        "--data",
        data.to_str().unwrap(),
        "--policy",
        policy,
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &v["policy"];
    for side in ["nominal", "identified_effects", "hardware"] {
        assert!(p[side]["success"].is_boolean(), "{side}: {p}");
        assert!(p[side]["max_clearance"].as_f64().unwrap() > 0.0);
    }
    // The identified delay reproduces what the twin does to the policy.
    let sq = |s: &str| p[s]["squeeze_n"].as_f64().unwrap();
    assert_eq!(
        p["identified_effects"]["success"], p["hardware"]["success"],
        "{p}"
    );
    assert!(
        (sq("identified_effects") - sq("hardware")).abs() < 0.05 * sq("hardware"),
        "{p}"
    );
    let mc = |s: &str| p[s]["max_clearance"].as_f64().unwrap();
    assert!(
        (mc("identified_effects") - mc("hardware")).abs() < 0.01,
        "{p}"
    );

    // A student folder: the task-level gap, the same episode seeds on the three plants.
    let report = dir.path().join("report");
    let student = concat!(env!("CARGO_MANIFEST_DIR"), "/models/student-quick");
    let o = calm(&[
        "gap",
        "diagnose",
        "--data",
        data.to_str().unwrap(),
        "--policy",
        student,
        "--episodes",
        "4",
        "--envs",
        "4",
        "--report",
        report.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let g = &v["task_gap"];
    for side in ["nominal", "identified_effects", "hardware"] {
        assert_eq!(g[side]["episodes"], 4, "{side}: {g}");
        let r = g[side]["success_rate"].as_f64().unwrap();
        let ci = g[side]["ci95"].as_array().unwrap();
        assert!(
            ci[0].as_f64().unwrap() <= r && r <= ci[1].as_f64().unwrap(),
            "{g}"
        );
    }
    let rate = |s: &str| g[s]["success_rate"].as_f64().unwrap();
    assert!((g["gap"].as_f64().unwrap() - (rate("nominal") - rate("hardware"))).abs() < 1e-12);
    assert!(g["gap_significant"].is_boolean());
    assert!(g["note"].as_str().unwrap().len() > 20);
    let md = std::fs::read_to_string(report.join("task_gap.md")).unwrap();
    assert!(
        md.contains("| student | nominal sim |") && md.contains("student-quick"),
        "{md}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("task_gap.json")).unwrap())
            .unwrap();
    assert_eq!(j["task_gap"], *g);

    let bad = dir.path().join("nopolicy");
    std::fs::create_dir_all(&bad).unwrap();
    let o = calm(&[
        "gap",
        "diagnose",
        "--data",
        data.to_str().unwrap(),
        "--policy",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("policy.toml"));
}

/// Run the binary with `args`; its stdout (the run must succeed).
fn run_calm(args: &[&str]) -> Vec<u8> {
    let out = Command::new(env!("CARGO_BIN_EXE_calm"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// `calm gap diagnose --data DATA --report REPORT --json`, parsed.
fn diagnose_json(data: &Path, report: &Path) -> serde_json::Value {
    serde_json::from_slice(&run_calm(&[
        "gap",
        "diagnose",
        "--data",
        data.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
        "--json",
    ]))
    .unwrap()
}

/// `calm collect-current --excitation E` on a twin without effects, then the diagnosis' JSON.
fn excitation_diagnosis(dir: &Path, excitation: &str, minutes: &str) -> serde_json::Value {
    let data = dir.join(format!("{excitation}.mcap"));
    run_calm(&[
        "collect-current",
        "--excitation",
        excitation,
        "--minutes",
        minutes,
        "--seed",
        "5",
        "--out",
        data.to_str().unwrap(),
    ]);
    diagnose_json(&data, &dir.join(format!("report-{excitation}")))
}

fn excited(v: &serde_json::Value, joint: u64, kind: &str) -> (bool, f64) {
    let e = v["excitation"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["joint"] == joint && e["kind"] == kind)
        .unwrap_or_else(|| panic!("no excitation line for joint {joint} {kind}"));
    (
        e["excited"].as_bool().unwrap(),
        e["value"].as_f64().unwrap(),
    )
}

#[test]
fn slow_fourier_and_friction_sweeps_excite_what_the_report_says() {
    let dir = tempfile::tempdir().unwrap();
    let sweeps = excitation_diagnosis(dir.path(), "friction-sweeps", "3");
    let fourier = excitation_diagnosis(dir.path(), "fourier", "2");
    for j in 0..6 {
        // Sweeps: every joint spends seconds at low speed (a Stribeck curve's range) and
        // reverses; the Fourier series accelerates every joint harder.
        assert!(excited(&sweeps, j, "stribeck").0, "sweeps, joint {j}");
        assert!(excited(&sweeps, j, "coulomb").0, "sweeps, joint {j}");
        assert!(excited(&fourier, j, "viscous").0, "fourier, joint {j}");
        assert!(
            excited(&fourier, j, "armature").1 > excited(&sweeps, j, "armature").1,
            "joint {j}: fourier RMS acceleration not above the sweeps'"
        );
    }
    // A twin without effects: nothing is found from either.
    for v in [&sweeps, &fourier] {
        assert!(
            v["effects"].as_array().unwrap().is_empty(),
            "{}",
            v["effects"]
        );
    }
}

/// A payload is one mass on every gravity joint: the group test reports it (with its mass)
/// instead of the per-joint torque constants a single joint's fit reads it as, and torque
/// constants that no payload can make (opposite scales) stay torque constants.
#[test]
fn slow_a_payload_is_told_from_torque_constants_as_a_group() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::profile("quick").unwrap();
    let kinds = |d: &calm::gap::Diagnosis| {
        d.effects
            .iter()
            .map(|e| (e.kind.clone(), e.joints.clone()))
            .collect::<Vec<_>>()
    };
    let payload = "[[effect]]\nkind = \"payload\"\nmass = 1.5\ncom = [0.0, 0.0, 0.03]\n";
    let rec = PairedRecording::load(&record(dir.path(), "payload", payload, 120.0, 2)).unwrap();
    let d = diagnose(&rec, &cfg).unwrap();
    let p = d
        .effects
        .iter()
        .find(|e| e.kind == "payload")
        .unwrap_or_else(|| panic!("payload not found: {:?} {:?}", kinds(&d), d.notes));
    let m = p.params["mass"][0].as_f64().unwrap();
    assert!((m - 1.5).abs() < 0.15, "payload mass {m}");
    // Its centre of mass, 3 cm out along the flange axis, from the group fit.
    let cz = p.params["com"][2].as_f64().unwrap();
    assert!((cz - 0.03).abs() < 0.015, "payload centre of mass z {cz}");
    assert!(
        !d.effects.iter().any(|e| e.kind == "torque_constant"),
        "torque constants beside the payload: {:?}",
        kinds(&d)
    );
    let tc = "[[effect]]\nkind = \"torque_constant\"\njoints = [1, 3]\nscale = [0.8, 1.2]\n";
    let rec = PairedRecording::load(&record(dir.path(), "tc", tc, 120.0, 3)).unwrap();
    let d = diagnose(&rec, &cfg).unwrap();
    let t = d
        .effects
        .iter()
        .find(|e| e.kind == "torque_constant")
        .unwrap_or_else(|| panic!("torque constants not found: {:?}", kinds(&d)));
    assert_eq!(t.joints, vec![1, 3], "{:?}", kinds(&d));
    assert!(
        !d.effects.iter().any(|e| e.kind == "payload"),
        "{:?}",
        kinds(&d)
    );
}

#[test]
fn slow_viscous_beside_coulomb_is_separated_by_the_resimulation() {
    // At the near-constant cruise speeds of waypoint motion the regression against the nominal
    // torque gives Coulomb friction the viscous share; the refinement through the
    // re-simulation (`gap/refine.rs`) must find both with their values.
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::profile("quick").unwrap();
    let rec = PairedRecording::load(&record(
        dir.path(),
        "coulomb-viscous",
        "[[effect]]\nkind = \"coulomb\"\njoints = [0, 1]\ntorque = [3.0, 3.5]\n\
         [[effect]]\nkind = \"viscous\"\njoints = [0, 1]\ncoeff = [2.0, 2.0]\n",
        180.0,
        13,
    ))
    .unwrap();
    let d = diagnose(&rec, &cfg).unwrap();
    let values = |kind: &str, param: &str| -> Vec<(usize, f64)> {
        d.effects
            .iter()
            .filter(|e| e.kind == kind)
            .flat_map(|e| {
                e.joints
                    .iter()
                    .copied()
                    .zip(
                        e.params[param]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|x| x.as_f64().unwrap()),
                    )
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let found = d
        .effects
        .iter()
        .map(|e| (&e.kind, &e.joints))
        .collect::<Vec<_>>();
    let coulomb = values("coulomb", "torque");
    let viscous = values("viscous", "coeff");
    assert_eq!(
        coulomb.iter().map(|x| x.0).collect::<Vec<_>>(),
        vec![0, 1],
        "{found:?}"
    );
    assert_eq!(
        viscous.iter().map(|x| x.0).collect::<Vec<_>>(),
        vec![0, 1],
        "{found:?}"
    );
    for ((_, c), truth) in coulomb.iter().zip([3.0, 3.5]) {
        assert!((c - truth).abs() < 0.1 * truth, "coulomb {coulomb:?}");
    }
    for (_, b) in &viscous {
        assert!((b - 2.0).abs() < 0.3, "viscous {viscous:?}");
    }
    assert!(
        d.notes
            .iter()
            .any(|n| n.contains("refined through the re-simulation")),
        "{:?}",
        d.notes
    );
    assert!(
        d.shrink.resim_shrink > 0.9,
        "re-sim shrink {}",
        d.shrink.resim_shrink
    );
}

#[test]
fn slow_stribeck_and_load_friction_are_told_from_coulomb_through_the_resimulation() {
    // Dry friction of three shapes on three joints: the regression against the nominal torque
    // confounds them (a hump or a load dependence with a Coulomb level and viscous friction);
    // the re-simulation (`gap/refine.rs`, `dry_friction`) must give each joint its own.
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::profile("quick").unwrap();
    let rec = PairedRecording::load(&record(
        dir.path(),
        "dry-friction",
        "[[effect]]\nkind = \"coulomb\"\njoints = [0]\ntorque = [3.0]\n\
         [[effect]]\nkind = \"stribeck\"\njoints = [1]\nstatic_torque = [5.0]\n\
         coulomb_torque = [3.2]\nvelocity = [0.05]\n\
         [[effect]]\nkind = \"load_friction\"\njoints = [2]\ncoeff = [0.1]\n",
        180.0,
        14,
    ))
    .unwrap();
    let d = diagnose(&rec, &cfg).unwrap();
    let found: Vec<(String, Vec<usize>)> = d
        .effects
        .iter()
        .filter(|e| e.kind != "current_noise")
        .map(|e| (e.kind.clone(), e.joints.clone()))
        .collect();
    let want = [
        ("coulomb".to_string(), vec![0]),
        ("load_friction".to_string(), vec![2]),
        ("stribeck".to_string(), vec![1]),
    ];
    let mut sorted = found.clone();
    sorted.sort();
    assert_eq!(sorted, want.to_vec(), "{found:?}");
    let value = |kind: &str, param: &str| -> f64 {
        d.effects.iter().find(|e| e.kind == kind).unwrap().params[param][0]
            .as_f64()
            .unwrap()
    };
    assert!((value("stribeck", "static_torque") - 5.0).abs() < 0.25);
    assert!((value("stribeck", "coulomb_torque") - 3.2).abs() < 0.2);
    assert!((value("load_friction", "coeff") - 0.1).abs() < 0.01);
    assert!((value("coulomb", "torque") - 3.0).abs() < 0.15);
    assert!(
        d.notes
            .iter()
            .any(|n| n.contains("dry friction through the re-simulation")),
        "{:?}",
        d.notes
    );
}
