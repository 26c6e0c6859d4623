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
            action_noise: [0.0, 0.0],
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
        init_weights: None,
    };
    let (_, full) = train_student(job("full", false), |_, _, _, _| {}).unwrap();
    assert_eq!(full.epochs, 3);
    assert!(full.curve.iter().all(|c| c.heldout_loss.is_finite()));
    // The run reports the stage loss weight it trained with (λ_z; 0 without a stage head).
    assert!(cfg.stage_loss_weight > 0.0);
    assert!((full.stage_loss_weight - cfg.stage_loss_weight).abs() < 1e-12);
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
    assert_eq!(v["hardware"], "sim");
    // On the twin the student gets the twin's measured current, whatever it was trained with.
    let o = calm(&[
        "eval",
        "--policy",
        out.to_str().unwrap(),
        "--hardware",
        "twin",
        "--episodes",
        "2",
        "--envs",
        "2",
        "--threads",
        "1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(t["hardware"], "twin");
    assert_eq!(t["current"], "nominal");
    assert_eq!(t["current_given"], "measured");
    assert_eq!(t["episodes"], 2);
    // --effects without a twin is a mistake, said before anything runs.
    let o = calm(&[
        "eval",
        "--policy",
        out.to_str().unwrap(),
        "--effects",
        "configs/effects/none.toml",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--effects"));
    let text = std::fs::read_to_string(out.join("student.json")).unwrap();
    std::fs::write(
        out.join("student.json"),
        text.replace("\"obs_dim\": 34", "\"obs_dim\": 35"),
    )
    .unwrap();
    let e = load_student(&out).unwrap_err().to_string();
    assert!(e.contains("student folder") && e.contains("35"), "{e}");
}

#[test]
fn slow_dagger_rounds_aggregate_teacher_labels_and_continue_where_they_stopped() {
    let _burn = burn_serial();
    let dir = tempfile::tempdir().unwrap();
    let demos_dir = dir.path().join("demos");
    let set = demos(&demos_dir);
    let (arch, mut scfg) = tiny();
    scfg.epochs = 1;
    let (net, _) = train_student(
        StudentJob {
            set: &set,
            arch: arch.clone(),
            cfg: &scfg,
            stage_head: true,
            seed: 1,
            checkpoint: dir.path().join("ck"),
            resume: false,
            init_weights: None,
        },
        |_, _, _, _| {},
    )
    .unwrap();
    let student = dir.path().join("student");
    let spec = StudentSpec {
        format: STUDENT_FORMAT.into(),
        arch,
        stage_head: true,
        history: HISTORY_K,
        obs_dim: OBS_D,
        current: CurrentMode::Nominal,
        mapper: None,
        obs_mean: set.manifest.obs_mean.clone(),
        obs_std: set.manifest.obs_std.clone(),
        demos: "demos".into(),
    };
    save_student(&student, &net, &spec, &serde_json::json!({})).unwrap();
    let mut cfg = Config::profile("quick").unwrap();
    cfg.student = scfg;
    let out = dir.path().join("dagger");
    let job = |betas: Vec<f64>| calm::dagger::DaggerJob {
        cfg: &cfg,
        demos: demos_dir.clone(),
        student: student.clone(),
        out: out.clone(),
        betas,
        episodes_per_round: 2,
        epochs_per_round: 1,
        select_episodes: 2,
        seed: 0,
        num_envs: 2,
        threads: 1,
        twin: None,
        prior_rounds: vec![],
    };
    let [mut r, mut g, mut l] = Stage::ALL.map(|s| {
        let d = Path::new(ROOT).join(format!("models/teacher-{}", stage_label(s)));
        Box::new(load_teacher(&d, s).unwrap()) as Box<dyn TeacherPolicy>
    });
    let one = calm::dagger::dagger(
        &job(vec![1.0]),
        [r.as_mut(), g.as_mut(), l.as_mut()],
        |_| {},
    )
    .unwrap();
    assert_eq!(one.rounds.len(), 1);
    // β = 1: the teachers act, so the round's labels are the executed actions (the o^D
    // previous-action channel repeats them) and the episodes mostly succeed.
    let round = DemoSet::load(&out.join("round-1")).unwrap();
    assert_eq!(round.episodes.len(), 2, "every mixed episode is kept");
    for e in &round.episodes {
        for t in 1..e.obs.len() {
            for k in 0..6 {
                assert!((e.obs[t][28 + k] - e.actions[t - 1][k]).abs() < 1e-6);
            }
        }
    }
    assert_eq!(
        one.rounds[0].aggregated_steps,
        set.manifest.steps + round.manifest.steps
    );
    load_student(&out.join("student-1")).unwrap();
    // A second run with two rounds keeps round 1 (data and student) and adds round 2.
    let before = std::fs::read(out.join("student-1/weights.bpk")).unwrap();
    let two = calm::dagger::dagger(
        &job(vec![1.0, 0.0]),
        [r.as_mut(), g.as_mut(), l.as_mut()],
        |_| {},
    )
    .unwrap();
    assert_eq!(two.rounds.len(), 2);
    assert!(two.rounds[0].training.is_none(), "round 1 was redone");
    assert_eq!(
        std::fs::read(out.join("student-1/weights.bpk")).unwrap(),
        before
    );
    assert_eq!(
        DemoSet::load(&out.join("round-2")).unwrap().episodes.len(),
        2
    );
    assert!(two.last_student.ends_with("student-2"));
    // The result is the round whose student did best on the selection episodes.
    let scores: Vec<f64> = two
        .rounds
        .iter()
        .map(|r| r.selection_success.unwrap())
        .collect();
    let best = if scores[0] >= scores[1] { 1 } else { 2 };
    // …unless the starting student beats every round there.
    let start = two.start_selection_success.unwrap();
    if start > scores[0].max(scores[1]) {
        assert_eq!(two.student, student.display().to_string());
    } else {
        assert!(
            two.student.ends_with(&format!("student-{best}")),
            "{scores:?} {}",
            two.student
        );
    }
    assert!(out.join("start-selection.json").is_file());
    // Resuming with another β for a finished round is refused, naming the round's file.
    let e = calm::dagger::dagger(
        &job(vec![0.5, 0.0]),
        [r.as_mut(), g.as_mut(), l.as_mut()],
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("round-1/round.json") && e.contains("β 1"), "{e}");
    // β outside [0, 1] is refused.
    let e = calm::dagger::dagger(
        &job(vec![1.5]),
        [r.as_mut(), g.as_mut(), l.as_mut()],
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("[0, 1]"), "{e}");
    // On the simulator plus actuator effects (closing a task-level gap): the rounds record
    // their plant, and a run on another plant does not resume them.
    let fx =
        calm::actuator::Effects::load(&Path::new(ROOT).join("configs/effects/ur7e-default.toml"))
            .unwrap();
    let on_twin = calm::dagger::DaggerJob {
        twin: Some((&fx, "ur7e-default".into())),
        ..job(vec![1.0])
    };
    let e = calm::dagger::dagger(&on_twin, [r.as_mut(), g.as_mut(), l.as_mut()], |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("twin:ur7e-default"), "{e}");
    let out2 = dir.path().join("dagger-twin");
    let on_twin = calm::dagger::DaggerJob {
        out: out2.clone(),
        ..on_twin
    };
    calm::dagger::dagger(&on_twin, [r.as_mut(), g.as_mut(), l.as_mut()], |_| {}).unwrap();
    let info = std::fs::read_to_string(out2.join("round-1/round.json")).unwrap();
    assert!(info.contains("twin:ur7e-default"), "{info}");
    let sel = std::fs::read_to_string(out2.join("student-1/selection.json")).unwrap();
    assert!(sel.contains("twin:ur7e-default"), "{sel}");
}
