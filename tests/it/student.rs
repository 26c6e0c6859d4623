//! The student: behaviour cloning from a demonstration set resumes after a kill onto the same
//! trajectory, the folder loads (and a corrupt one is refused by name), and `calm eval` runs it
//! in closed loop with the routed report's fields.

use std::path::Path;

use calm::config::Config;
use calm::demos::{collect_demos, CurrentMode, DemoJob, DemoSet, DemoSettings};
use calm::student::{
    load_student, save_student, train_student, StudentArch, StudentJob, StudentSpec, STUDENT_FORMAT,
};
use calm::task::teacher::{load_teacher, stage_label};
use calm::task::{Stage, TeacherPolicy, HISTORY_K, OBS_D};

use super::common::{burn_serial, calm};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Three routed demonstrations with the nominal current (no mapper: fast).
fn demos(dir: &Path) -> DemoSet {
    let cfg = Config::profile("quick").unwrap();
    let [mut r, mut g, mut l] = Stage::ALL.map(|s| {
        let d = Path::new(ROOT).join(format!("models/teacher-{}", stage_label(s)));
        Box::new(load_teacher(&d, s).unwrap()) as Box<dyn TeacherPolicy>
    });
    let job = DemoJob {
        cfg: &cfg,
        out: dir.to_path_buf(),
        episodes: 3,
        settings: DemoSettings {
            current: CurrentMode::Nominal,
            mapper: None,
            teachers: Stage::ALL.map(|s| format!("models/teacher-{}", stage_label(s))),
            profile: cfg.profile.clone(),
            seed: 6,
            pose_latency_steps: 2,
        },
        mapper: None,
        num_envs: 3,
        threads: 1,
        chunk_episodes: 3,
    };
    collect_demos(&job, [r.as_mut(), g.as_mut(), l.as_mut()], |_, _| {}).unwrap();
    DemoSet::load(dir).unwrap()
}

fn tiny() -> (StudentArch, calm::config::StudentSection) {
    let mut s = Config::profile("quick").unwrap().student;
    s.batch = 64;
    s.epochs = 3;
    s.train_stride = 4;
    s.val_fraction = 0.34;
    let arch = StudentArch {
        encoder: 16,
        hidden: 16,
        layers: 1,
        action_head: vec![16],
        stage_head: vec![8],
    };
    (arch, s)
}

#[test]
fn slow_a_killed_student_training_resumes_onto_the_same_trajectory() {
    let _burn = burn_serial();
    let dir = tempfile::tempdir().unwrap();
    let set = demos(&dir.path().join("demos"));
    let (arch, cfg) = tiny();
    let job = |ck: &str, resume| StudentJob {
        set: &set,
        arch: arch.clone(),
        cfg: &cfg,
        stage_head: true,
        seed: 2,
        checkpoint: dir.path().join(ck),
        resume,
    };
    let (_, full) = train_student(job("full", false), |_, _, _, _| {}).unwrap();
    assert_eq!(full.epochs, 3);
    assert!(full.curve.iter().all(|c| c.heldout_loss.is_finite()));
    // Killed in epoch 3, after two epochs' checkpoints.
    let killed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        train_student(job("part", false), |epoch, _, _, _| {
            if epoch == 3 {
                panic!("killed");
            }
        })
    }));
    assert!(killed.is_err());
    let (net, part) = train_student(job("part", true), |_, _, _, _| {}).unwrap();
    assert!(part.resumed);
    assert_eq!(part.curve.len(), 3);
    for (a, b) in part.curve.iter().zip(&full.curve) {
        assert!(
            (a.heldout_loss - b.heldout_loss).abs() <= 1e-6 * b.heldout_loss.abs().max(1e-3),
            "epoch {}: {} vs {}",
            a.epoch,
            a.heldout_loss,
            b.heldout_loss
        );
    }
    // Another seed refuses to resume into the checkpoint.
    let mut other = job("part", true);
    other.seed = 3;
    let e = train_student(other, |_, _, _, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("other settings"), "{e}");

    // The folder round-trips; a wrong observation size is refused by name.
    let out = dir.path().join("student");
    let spec = StudentSpec {
        format: STUDENT_FORMAT.into(),
        arch: arch.clone(),
        stage_head: true,
        history: HISTORY_K,
        obs_dim: OBS_D,
        current: CurrentMode::Nominal,
        mapper: None,
        obs_mean: set.manifest.obs_mean.clone(),
        obs_std: set.manifest.obs_std.clone(),
        demos: "demos".into(),
    };
    save_student(&out, &net, &spec, &serde_json::json!({})).unwrap();
    let (_, back) = load_student(&out).unwrap();
    assert_eq!(back, spec);
    // Closed loop through the CLI, with the routed report's fields.
    let o = calm(&[
        "eval",
        "--policy",
        out.to_str().unwrap(),
        "--episodes",
        "2",
        "--envs",
        "2",
        "--threads",
        "1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"], 2);
    for k in [
        "success_rate",
        "stage_head_accuracy",
        "unintended_contact_episodes",
    ] {
        assert!(v[k].is_number(), "{k}");
    }
    assert!(v["reached"]["lift"].is_number() && v["conditional"]["r_to_g"].is_number());
    assert!(v["failures"]["unsafe"].is_object());
    // The twin closed loop is refused with the reason, not faked.
    let o = calm(&[
        "eval",
        "--policy",
        out.to_str().unwrap(),
        "--hardware",
        "twin",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not built yet"));
    let text = std::fs::read_to_string(out.join("student.json")).unwrap();
    std::fs::write(
        out.join("student.json"),
        text.replace("\"obs_dim\": 34", "\"obs_dim\": 35"),
    )
    .unwrap();
    let e = load_student(&out).unwrap_err().to_string();
    assert!(e.contains("student folder") && e.contains("35"), "{e}");
}
