//! Task stages: observation layouts filled from the simulator, stage logic (success, unsafe
//! terminations, timeouts), the scripted per-stage controllers chained through handoff buffers,
//! handoff files, and the train-teacher / eval-teacher commands (tiny configs).

use std::process::Command;

use calm::config::Config;
use calm::ppo::VecEnv;
use calm::task::{
    evaluate, Episode, Handoff, Outcome, ScriptedTeacher, Stage, StageEnv, TaskState,
    HANDOFF_FORMAT, TARGET_SCALE,
};

fn cfg() -> Config {
    Config::profile("quick").unwrap()
}

fn scripted_states(
    stage: Stage,
    episodes: usize,
    resets: Vec<calm::sim::SimSnapshot>,
) -> (calm::task::EvalReport, Vec<calm::sim::SimSnapshot>) {
    scripted_on(&cfg(), stage, episodes, 3, resets)
}

/// The stage's scripted controller over `episodes` episodes of `c` (seed `seed`), keeping the
/// successful terminal states.
fn scripted_on(
    c: &Config,
    stage: Stage,
    episodes: usize,
    seed: u64,
    resets: Vec<calm::sim::SimSnapshot>,
) -> (calm::task::EvalReport, Vec<calm::sim::SimSnapshot>) {
    let mut p = ScriptedTeacher::new(stage, c);
    run_policy(c, stage, episodes, seed, resets, &mut p)
}

/// `policy` over `episodes` episodes of `c` (seed `seed`), keeping the successful terminal states.
fn run_policy(
    c: &Config,
    stage: Stage,
    episodes: usize,
    seed: u64,
    resets: Vec<calm::sim::SimSnapshot>,
    p: &mut dyn calm::task::TeacherPolicy,
) -> (calm::task::EvalReport, Vec<calm::sim::SimSnapshot>) {
    let job = calm::task::EvalJob {
        cfg: c,
        stage,
        episodes,
        num_envs: 8,
        seed,
        threads: 0,
        resets,
        keep_terminal: true,
    };
    evaluate(job, p, |_| {}).unwrap()
}

#[test]
fn teacher_observations_have_the_contract_layout() {
    let c = cfg();
    let (_, rep) = scripted_states(Stage::Reposition, 4, vec![]);
    let (_, grasp) = scripted_states(Stage::Grasp, 4, rep.clone());
    for (stage, resets) in [
        (Stage::Reposition, vec![]),
        (Stage::Grasp, rep),
        (Stage::Lift, grasp),
    ] {
        let env = StageEnv::new(&c, stage, 2, 1, 1, resets).unwrap();
        let o = env.observations();
        let d = stage.teacher_obs_dim();
        assert_eq!(o.len(), 2 * d, "{stage:?}");
        assert_eq!(d, [53, 54, 57][stage.index()]);
        let s: &TaskState = &env.states()[0];
        for i in 0..6 {
            assert!((o[i] - s.q[i] as f32).abs() < 1e-6, "q at 0..6");
            assert_eq!(o[12 + i], 0.0, "previous action is zero at the start");
        }
        assert!(
            (o[39] - (s.clearance / c.task.lift_height) as f32).abs() < 1e-6,
            "clearance at 39"
        );
        assert!(
            (o[40] - (s.eps_xy[0] / TARGET_SCALE) as f32).abs() < 1e-6,
            "target error at 40..42"
        );
        let hot = &o[48..51];
        assert_eq!(hot, &stage.one_hot(), "stage one-hot at 48..51");
        if stage == Stage::Reposition {
            assert!(
                (o[51] - (4.0 * s.yaw_err).sin() as f32).abs() < 1e-5
                    && (o[52] - (4.0 * s.yaw_err).cos() as f32).abs() < 1e-5
            );
        }
        // Wrist 3 starts beside the box's far (+x) face in every stage of this layout.
        assert!(o[27] > 0.0, "p^B_w.x = {}", o[27]);
    }
}

#[test]
fn slow_scripted_controllers_chain_reposition_grasp_lift_through_handoff_states() {
    let (r, rep) = scripted_states(Stage::Reposition, 16, vec![]);
    assert!(r.successes >= 14, "reposition {r:?}");
    assert_eq!(rep.len(), r.successes, "one stored state per success");
    let (g, grasp) = scripted_states(Stage::Grasp, 16, rep);
    assert!(g.successes >= 14, "grasp {g:?}");
    let (l, _) = scripted_states(Stage::Lift, 12, grasp);
    assert!(l.successes >= 9, "lift {l:?}");
    assert_eq!(l.robot_table_contact_episodes, 0);
}

#[test]
fn restored_handoff_state_keeps_the_grasp() {
    let (_, rep) = scripted_states(Stage::Reposition, 4, vec![]);
    let (_, grasp) = scripted_states(Stage::Grasp, 4, rep);
    let snap = grasp[0].clone();
    let c = calm::task::task_config(&cfg());
    let mut env = calm::sim::Env::new(&c, 0).unwrap();
    env.restore(&snap).unwrap();
    // Holding still for a second: the squeeze re-forms and the box stays where it was stored.
    for _ in 0..30 {
        env.step(&[0.0; 6]).unwrap();
    }
    let d = (env.world().box_pose().translation.vector - snap.box_pose().translation.vector).norm();
    assert!(d < 0.01, "box moved {d} m after restoring the grasp");
    let k = env.world().contacts();
    assert!(k.wrist3.in_contact() && k.upper_arm.in_contact(), "{k:?}");
}

/// A snapshot of a moving state keeps the arm's joint velocities and the box's velocity, and a
/// stored state written before they were kept (no `qd`, `box_linvel`, `box_angvel`) loads at
/// rest.
#[test]
fn a_snapshot_keeps_the_arm_and_box_velocities_and_older_files_load_at_rest() {
    let c = calm::task::task_config(&cfg());
    let mut env = calm::sim::Env::new(&c, 3).unwrap();
    for _ in 0..5 {
        env.step(&[0.6, -0.4, 0.5, 0.3, -0.2, 0.4]).unwrap();
    }
    let snap = env.snapshot();
    assert!(snap.qd.iter().any(|v| v.abs() > 0.05), "{:?}", snap.qd);
    let mut other = calm::sim::Env::new(&c, 4).unwrap();
    other.restore(&snap).unwrap();
    for (a, b) in other.world().qd().iter().zip(&snap.qd) {
        assert!((a - b).abs() < 1e-4, "restored q̇ {a} against stored {b}");
    }
    let (lin, ang) = other.world().box_velocity();
    let stored = nalgebra::Vector3::from(snap.box_linvel);
    let stored_ang = nalgebra::Vector3::from(snap.box_angvel);
    assert!((lin - stored).norm() < 1e-5 && (ang - stored_ang).norm() < 1e-5);
    let mut json = serde_json::to_value(&snap).unwrap();
    for k in ["qd", "box_linvel", "box_angvel", "lead_in"] {
        json.as_object_mut().unwrap().remove(k);
    }
    let old: calm::sim::SimSnapshot = serde_json::from_value(json).unwrap();
    assert_eq!((old.qd, old.box_linvel), ([0.0; 6], [0.0; 3]));
    other.restore(&old).unwrap();
    assert!(other.world().qd().iter().all(|v| v.abs() < 1e-9));
}

/// With `task.warm_lift_starts`, handoff states carry their episode since the drawn scene and a
/// restore replays it: the world arrives exactly at the stored state (same process, same
/// simulator) and then moves differently from a cold restore of the same state; a buffer
/// whose history no longer leads there is refused, and the history survives the JSON file.
#[test]
fn warm_handoff_states_replay_their_episode_exactly_and_differ_from_a_cold_restore() {
    let mut c = cfg();
    c.task.warm_lift_starts = Some(true);
    let (_, rep) = scripted_on(&c, Stage::Reposition, 3, 3, vec![]);
    assert!(!rep.is_empty() && rep.iter().all(|s| s.replays_from_draw()));
    let (_, grasp) = scripted_on(&c, Stage::Grasp, 3, 3, rep.clone());
    assert!(!grasp.is_empty());
    let tc = calm::task::task_config(&c);
    for s in &grasp {
        // The lift start's history covers both the reposition and the grasp.
        let l = s.lead_in.as_ref().expect("a lead-in");
        assert!(s.replays_from_draw(), "from the drawn scene");
        assert!(rep
            .iter()
            .any(|r| r.lead_in.as_ref().unwrap().actions.len() < l.actions.len()));
        let text = serde_json::to_string(s).unwrap();
        let back: calm::sim::SimSnapshot = serde_json::from_str(&text).unwrap();
        let mut warm = calm::sim::Env::new(&tc, 1).unwrap();
        warm.restore(&back).unwrap();
        assert_eq!(warm.world().q(), &s.q, "arrives at the stored joints");
        let p = warm.world().box_pose().translation.vector;
        assert_eq!([p.x, p.y, p.z], s.box_position, "and box");
        let mut cold = calm::sim::Env::new(&tc, 1).unwrap();
        cold.restore(&s.cold()).unwrap();
        for _ in 0..5 {
            warm.step(&[0.0; 6]).unwrap();
            cold.step(&[0.0; 6]).unwrap();
        }
        assert_ne!(
            (warm.world().q(), warm.world().box_pose()),
            (cold.world().q(), cold.world().box_pose()),
            "a cold restore continues differently"
        );
    }
    let mut bad = grasp[0].clone();
    for a in &mut bad.lead_in.as_mut().unwrap().actions {
        *a = [1.0; 6];
    }
    let e = calm::sim::Env::new(&tc, 1)
        .unwrap()
        .restore(&bad)
        .unwrap_err();
    assert!(
        matches!(e, calm::sim::SimError::LeadInDiverged { .. }),
        "{e}"
    );
    // Which starts replay: the lift's, and the grasp's only while collecting a lift buffer;
    // without the key none.
    use calm::task::stage_starts;
    assert!(stage_starts(&c, Stage::Lift, false, grasp.clone())[0]
        .lead_in
        .is_some());
    assert!(stage_starts(&c, Stage::Grasp, false, rep.clone())[0]
        .lead_in
        .is_none());
    assert!(stage_starts(&c, Stage::Grasp, true, rep.clone())[0]
        .lead_in
        .is_some());
    let plain = cfg();
    assert!(stage_starts(&plain, Stage::Lift, false, grasp)[0]
        .lead_in
        .is_none());
    let (_, rep_plain) = scripted_on(&plain, Stage::Reposition, 2, 3, vec![]);
    assert!(
        rep_plain.iter().all(|s| s.lead_in.is_none()),
        "kept small without the key"
    );
}

/// With `task.handoff_settle_steps`, a grasp episode that starts from a stored state begins
/// after holding it that many policy steps: the world has stepped, the episode has not.
#[test]
fn handoff_starts_hold_the_stored_state_for_the_settle_steps_first() {
    let (_, rep) = scripted_states(Stage::Reposition, 2, vec![]);
    let mut c = cfg();
    let cold = StageEnv::new(&c, Stage::Grasp, 1, 0, 1, rep.clone()).unwrap();
    c.task.handoff_settle_steps = Some(3);
    let warm = StageEnv::new(&c, Stage::Grasp, 1, 0, 1, rep).unwrap();
    assert_eq!(warm.episodes()[0].steps, 0);
    let dt = 1.0 / c.sim.policy_hz;
    let (tc, tw) = (cold.world(0).time(), warm.world(0).time());
    assert!(
        (tw - tc - 3.0 * dt).abs() < 1e-6,
        "cold {tc} s, warm {tw} s"
    );
    let text = toml::to_string(&c)
        .unwrap()
        .replace("handoff_settle_steps = 3", "handoff_settle_steps = 31");
    let e = Config::from_toml(&text, "settle.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("task.handoff_settle_steps"), "{e}");
}

#[test]
fn stage_episode_ends_unsafe_states_and_timeouts() {
    let c = cfg();
    let env = StageEnv::new(&c, Stage::Reposition, 1, 0, 1, vec![]).unwrap();
    let s0 = env.states()[0];
    let mut e = Episode::new(Stage::Reposition);
    e.start(&s0);
    let mut s = s0;
    s.f_other = nalgebra::Vector3::new(c.task.max_force + 1.0, 0.0, 0.0);
    let (r, out) = e.step(&c.task, &[0.0; 6], &s);
    assert_eq!(out, Some(Outcome::ExcessiveForce));
    assert!(r.terminal < 0.0);
    // Progress toward the target is rewarded; moving away is not.
    let mut e = Episode::new(Stage::Reposition);
    e.start(&s0);
    let mut closer = s0;
    closer.eps_xy[0] -= 0.02;
    let (r_in, _) = e.step(&c.task, &[0.0; 6], &closer);
    let mut e = Episode::new(Stage::Reposition);
    e.start(&s0);
    let mut away = s0;
    away.eps_xy[0] += 0.02;
    let (r_out, _) = e.step(&c.task, &[0.0; 6], &away);
    assert!(
        r_in.progress > 0.0 && r_out.progress < 0.0,
        "{r_in:?} {r_out:?}"
    );
    // Nothing happens: the episode times out at its length.
    let mut e = Episode::new(Stage::Reposition);
    e.start(&s0);
    let n = c.task.max_steps[0];
    for k in 0..n {
        let (_, out) = e.step(&c.task, &[0.0; 6], &s0);
        assert_eq!(out.is_some(), k + 1 == n, "step {k}: {out:?}");
        if let Some(o) = out {
            assert_eq!(o, Outcome::Timeout);
        }
    }
}

/// The reposition's shoulder-deviation penalty counts the pan only where the grasp regions do
/// not turn with it: with `task.region_pan` the arm has to pan toward the box, and the penalty
/// used to push it back.
#[test]
fn reposition_penalises_the_pan_only_where_regions_do_not_turn_with_it() {
    let c = cfg();
    let env = StageEnv::new(&c, Stage::Reposition, 1, 0, 1, vec![]).unwrap();
    let s0 = env.states()[0];
    let mut panned = s0;
    panned.q[0] += 0.4;
    let penalty = |t: &calm::config::TaskSection, s: &TaskState| {
        let mut e = Episode::new(Stage::Reposition);
        e.start(&s0);
        e.step(t, &[0.0; 6], s).0.penalty
    };
    let fixed = c.task.clone();
    assert!(fixed.region_pan.is_none());
    let d_fixed = penalty(&fixed, &s0) - penalty(&fixed, &panned);
    assert!((d_fixed - 0.5 * 0.4).abs() < 1e-9, "{d_fixed}");
    let mut turning = c.task.clone();
    turning.region_pan = Some([-0.6, 0.6]);
    let d_turning = penalty(&turning, &s0) - penalty(&turning, &panned);
    assert!(d_turning.abs() < 1e-9, "{d_turning}");
}

#[test]
fn stage_env_rejects_non_finite_actions_and_needs_resets_for_grasp() {
    let c = cfg();
    assert!(StageEnv::new(&c, Stage::Grasp, 1, 0, 1, vec![]).is_err());
    let mut env = StageEnv::new(&c, Stage::Reposition, 1, 0, 1, vec![]).unwrap();
    let e = env
        .step_checked(&[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0])
        .err()
        .expect("NaN action must be refused")
        .to_string();
    assert!(e.contains("not finite"), "{e}");
    assert_eq!(env.reset().unwrap().len(), 53);
}

#[test]
fn handoff_file_round_trip_and_wrong_stage_or_corruption_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (_, rep) = scripted_states(Stage::Reposition, 3, vec![]);
    let path = dir.path().join("rep.json");
    Handoff {
        format: HANDOFF_FORMAT.into(),
        stage: Stage::Reposition,
        policy: "scripted".into(),
        states: rep.clone(),
    }
    .save(&path)
    .unwrap();
    let back = Handoff::load(&path, Stage::Grasp).unwrap();
    assert_eq!(back.states, rep);
    let e = Handoff::load(&path, Stage::Lift).err().unwrap().to_string();
    assert!(e.contains("rep.json") && e.contains("Grasp"), "{e}");
    std::fs::write(
        &path,
        "{\"format\": \"calm-handoff-1\", \"stage\": \"reposition\"",
    )
    .unwrap();
    let e = Handoff::load(&path, Stage::Grasp)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not a handoff buffer"), "{e}");
    let mut bad = rep[0].clone();
    bad.box_quaternion = [0.0; 4];
    Handoff {
        format: HANDOFF_FORMAT.into(),
        stage: Stage::Reposition,
        policy: "x".into(),
        states: vec![bad],
    }
    .save(&path)
    .unwrap();
    let e = Handoff::load(&path, Stage::Grasp)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("state 0") && e.contains("quaternion"), "{e}");
}

fn calm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_calm"))
}

/// A tiny teacher config: small nets, few envs, short warm start.
fn tiny_config(dir: &std::path::Path) -> std::path::PathBuf {
    let mut c = cfg();
    c.ppo.num_envs = 8;
    c.ppo.steps_per_env = 8;
    c.ppo.minibatches = 2;
    c.ppo.hidden = vec![32, 32];
    c.ppo.save_every = 1;
    c.teacher.bc_rounds = 2;
    c.teacher.bc_steps = 20;
    c.teacher.bc_epochs = 3;
    c.teacher.bc_batch = 64;
    c.teacher.critic_warmup = 1;
    c.teacher.select_every = 2;
    c.teacher.select_episodes = 4;
    c.teacher.eval_episodes = 6;
    let p = dir.join("tiny.toml");
    std::fs::write(&p, toml::to_string(&c).unwrap()).unwrap();
    p
}

#[test]
fn eval_teacher_json_has_the_issue_fields_and_grasp_needs_resets() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("map.png");
    let out = calm()
        .args([
            "eval-teacher",
            "--stage",
            "reposition",
            "--policy",
            "scripted",
            "--episodes",
            "6",
            "--envs",
            "3",
            "--json",
            "--map",
        ])
        .arg(&map)
        .output()
        .unwrap();
    let png = std::fs::read(&map).expect("the success map is written");
    assert_eq!(&png[..4], b"\x89PNG");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["stage"], "reposition");
    assert_eq!(v["episodes"], 6);
    let s = v["successes"].as_u64().unwrap();
    let fails: u64 = v["failures"]
        .as_object()
        .unwrap()
        .values()
        .map(|x| x.as_u64().unwrap())
        .sum();
    assert_eq!(s + fails, 6);
    assert!((v["success_rate"].as_f64().unwrap() - s as f64 / 6.0).abs() < 1e-12);
    // The per-box counts add up to the totals.
    let per_box = v["per_box"].as_object().unwrap();
    let eps: u64 = per_box
        .values()
        .map(|b| b["episodes"].as_u64().unwrap())
        .sum();
    let ok: u64 = per_box
        .values()
        .map(|b| b["successes"].as_u64().unwrap())
        .sum();
    assert_eq!((eps, ok), (6, s), "{v}");
    let out = calm()
        .args([
            "eval-teacher",
            "--stage",
            "grasp",
            "--policy",
            "scripted",
            "--episodes",
            "2",
            "--json",
        ])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "missing resets must be a usage error"
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resets"));
}

/// `train-teacher --stage STAGE` for one iteration with no `--resets`: the start states made
/// from `prev` over `episodes` handoff episodes.
fn train_one_iteration_from(
    config: &std::path::Path,
    stage: &str,
    out: &std::path::Path,
    prev: &str,
    episodes: &str,
) -> std::process::Output {
    calm()
        .args(["train-teacher", "--stage", stage, "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(["--prev-teacher", prev, "--handoff-episodes", episodes])
        .args(["--iterations", "1", "--json"])
        .output()
        .unwrap()
}

#[test]
fn slow_train_grasp_without_resets_starts_from_the_reposition_teachers_terminal_states() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_config(dir.path());
    let out = dir.path().join("grasp");
    let o = train_one_iteration_from(&config, "grasp", &out, "models/teacher-reposition", "6");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("models/teacher-reposition"),
        "says which teacher: {err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["resets_from"], "models/teacher-reposition");
    // Resumed on its stored resets, the run still names where they came from.
    let o = calm()
        .args(["train-teacher", "--stage", "grasp", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(["--resume", "--iterations", "2", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["iterations"], 2);
    assert_eq!(r["resets_from"], "models/teacher-reposition");
    let h = Handoff::load(&out.join("resets.json"), Stage::Grasp).unwrap();
    assert!(
        !h.states.is_empty() && h.states.len() <= 6,
        "{}",
        h.states.len()
    );
    // Zero handoff episodes is a usage error, before anything runs.
    let o = calm()
        .args(["train-teacher", "--stage", "lift", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.path().join("lift"))
        .args(["--handoff-episodes", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--handoff-episodes"));
}

/// With `task.warm_lift_starts`, `train-teacher --stage lift` without `--resets` starts from the
/// router's own hand-overs (the reposition teacher beside the grasp folder, then it), each
/// carrying its routed episode, and says so.
#[test]
fn slow_train_warm_lift_without_resets_starts_from_the_routers_handovers() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_config(dir.path());
    let text = std::fs::read_to_string(&config).unwrap();
    let text = text.replace("[task]\n", "[task]\nwarm_lift_starts = true\n");
    assert!(text.contains("warm_lift_starts = true"));
    std::fs::write(&config, text).unwrap();
    let out = dir.path().join("lift");
    let o = train_one_iteration_from(&config, "lift", &out, "models/teacher-grasp", "4");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("hand-overs") && err.contains("models/teacher-reposition"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        v["resets_from"],
        "routed: models/teacher-reposition | models/teacher-grasp"
    );
    let h = Handoff::load(&out.join("resets.json"), Stage::Lift).unwrap();
    assert!(!h.states.is_empty() && h.states.iter().all(|s| s.replays_from_draw()));
}

#[test]
fn slow_train_teacher_checkpoints_and_resumes_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_config(dir.path());
    let out = dir.path().join("teacher");
    let run = |iters: &str, resume: bool| {
        let mut c = calm();
        c.args(["train-teacher", "--stage", "reposition", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&out)
            .args(["--iterations", iters, "--seed", "3", "--json"]);
        if resume {
            c.arg("--resume");
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let first = run("2", false);
    assert_eq!(first["iterations"], 2);
    assert!(first["bc"]["mse"].as_array().unwrap().len() == 2);
    let second = run("4", true);
    assert_eq!(second["iterations"], 4);
    // The resumed outcome counts both invocations' training time; reposition has no resets.
    let wall = |v: &serde_json::Value| v["train_wall_s"].as_f64().unwrap();
    assert!(
        wall(&second) > wall(&first),
        "{} vs {}",
        wall(&second),
        wall(&first)
    );
    assert!(second["resets_from"].is_null(), "{}", second["resets_from"]);
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let iters: Vec<u64> = lines
        .iter()
        .map(|l| l["iteration"].as_u64().unwrap())
        .collect();
    assert_eq!(iters, vec![1, 2, 3, 4], "the resumed run continues the log");
    for f in [
        "policy.bpk",
        "state.json",
        "metrics.json",
        "learning_curve.png",
        "bc.json",
        "config.toml",
        "checkpoint/state.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let e = second["eval"]["episodes"].as_u64().unwrap();
    assert_eq!(e, 6);
    // The curve's end: the kept iteration's evaluation and the final iteration's over the same
    // episodes.
    let end = &second["curve_end"];
    assert_eq!(end["final_iteration"], 4);
    assert_eq!(end["episodes"], 6);
    assert_eq!(end["kept_iteration"], second["selected_iteration"]);
    assert_eq!(end["kept_success"], second["eval"]["success_rate"]);
    let f = end["final_success"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&f), "{end}");
    if end["kept_iteration"] == 4 {
        assert_eq!(end["final_success"], end["kept_success"]);
    }
    // The shipped folder loads for evaluation.
    let o = calm()
        .args(["eval-teacher", "--stage", "reposition", "--policy"])
        .arg(&out)
        .args(["--episodes", "3", "--envs", "3", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn shipped_teachers_load_and_solve_their_stage() {
    // models/teacher-*/ as trained by tools/train_teachers.sh (README): each evaluated on a few
    // episodes from its own stage's reset states (grasp/lift: the resets.json stored with it).
    for (stage, episodes, need) in [("reposition", 8, 7), ("grasp", 8, 7), ("lift", 6, 3)] {
        let out = calm()
            .args([
                "eval-teacher",
                "--stage",
                stage,
                "--episodes",
                &episodes.to_string(),
                "--envs",
                "4",
                "--seed",
                "11",
                "--json",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{stage}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(v["successes"].as_u64().unwrap() >= need, "{stage}: {v}");
        assert_eq!(v["policy"], format!("models/teacher-{stage}"));
    }
}

#[test]
fn slow_killed_teacher_training_resumes_from_its_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_config(dir.path());
    let out = dir.path().join("teacher");
    let mut child = calm()
        .args(["train-teacher", "--stage", "reposition", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(["--iterations", "400", "--seed", "4", "--json"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once a checkpoint past iteration 2 is on disk (save_every = 1 in the tiny config).
    let state = out.join("checkpoint/state.json");
    let t0 = std::time::Instant::now();
    loop {
        let it = std::fs::read_to_string(&state)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["iteration"].as_u64());
        if it.is_some_and(|i| i >= 2) {
            break;
        }
        assert!(t0.elapsed().as_secs() < 300, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    let _ = child.wait();
    // A kill between the checkpoint's two renames leaves the previous one as checkpoint.old.
    let kept = if state.exists() {
        state.clone()
    } else {
        out.join("checkpoint.old/state.json")
    };
    let at: u64 =
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&kept).unwrap())
            .unwrap()["iteration"]
            .as_u64()
            .unwrap();
    assert!(at < 400, "the run finished before it was killed");
    let target = at + 2;
    let o = calm()
        .args(["train-teacher", "--stage", "reposition", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args([
            "--iterations",
            &target.to_string(),
            "--seed",
            "4",
            "--resume",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["iterations"].as_u64(), Some(target));
    let iters: Vec<u64> = std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["iteration"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(
        iters,
        (1..=target).collect::<Vec<_>>(),
        "one log line per iteration, none lost or doubled"
    );
}

#[test]
fn reposition_starts_draw_both_boxes_each_beyond_its_own_grasp_region() {
    let c = calm::task::task_config(&cfg());
    let t = &c.task;
    let env = StageEnv::new(&c, Stage::Reposition, 40, 5, 1, vec![]).unwrap();
    let mut seen = [0usize; 2];
    for s in env.states() {
        let f = t.family_of(&s.box_size);
        seen[f] += 1;
        let fam = &t.box_families()[f];
        for k in 0..3 {
            let [lo, hi] = fam.size[k];
            assert!((lo..=hi).contains(&s.box_size[k]), "{:?} {k}", s.box_size);
        }
        // ε is relative to the box's own region: the start offsets, up to settling on the table.
        assert!(
            s.eps_xy[0] > t.start_dx[0] - 0.005 && s.eps_xy[0] < t.start_dx[1] + 0.005,
            "{:?}",
            s.eps_xy
        );
        assert!(
            s.eps_xy[1] > t.start_dy[0] - 0.005 && s.eps_xy[1] < t.start_dy[1] + 0.005,
            "{:?}",
            s.eps_xy
        );
    }
    assert!(seen[0] >= 8 && seen[1] >= 8, "families drawn {seen:?}");
}

/// `[task.start_home]`: the arm starts at the home pose within its noise, and the scripted
/// reposition brings it from there (upper arm up, on the squeeze pose's branch) to the squeeze
/// posture and pushes the box into its region, both boxes.
#[test]
fn slow_reposition_from_home_approaches_then_pushes_the_box_into_its_region() {
    let text = include_str!("../../configs/quick.toml")
        .replace("max_steps = [150, 120, 330]", "max_steps = [400, 120, 330]");
    let with_home = |noise: &str| {
        format!("{text}\n[task.start_home]\nq = [0.0, 4.71238898, 0.0, 4.71238898, 1.5708, 0.0]\nnoise = {noise}\n")
    };
    let c = Config::from_toml(&with_home("0.05"), "home.toml").unwrap();
    let home = c.task.start_home.unwrap().q;
    assert_eq!(c.task.max_steps[0], 400);
    // A negative noise is rejected, naming the key.
    let bad = Config::from_toml(&with_home("-0.1"), "home.toml").unwrap_err();
    assert!(bad.to_string().contains("task.start_home.noise"), "{bad}");
    let tc = calm::task::task_config(&c);
    let env = StageEnv::new(&tc, Stage::Reposition, 8, 11, 1, vec![]).unwrap();
    for s in env.states() {
        for j in 0..6 {
            assert!(
                (s.q[j] - home[j]).abs() <= 0.05 + 0.02,
                "joint {j}: {} vs {}",
                s.q[j],
                home[j]
            );
        }
    }
    let (r, _) = scripted_on(&c, Stage::Reposition, 16, 5, vec![]);
    assert!(r.successes >= 14, "{r:?}");
    assert_eq!(r.robot_table_contact_episodes, 0, "{r:?}");
    // The approach takes time: more steps than the squeeze-pose start's sweep (≈ 50).
    assert!(r.mean_episode_steps > 100.0, "{r:?}");
}

/// Grasp regions that turn with the shoulder pan (`task.region_pan`): a box standing where its
/// region would be after turning the layout by φ about the robot base is in the region of an
/// arm panned by φ, and at the nearest region's distance 0; from an arm at pan 0 the same box is
/// off by the chord. Without `region_pan` the errors are the plain ones.
#[test]
fn grasp_regions_turn_with_the_pan_about_the_robot_base() {
    let mut c = calm::task::task_config(&cfg());
    let model = calm::robot::RobotModel::builtin(c.robot.model);
    let plain = calm::task::TaskGeometry::new(&c, &model);
    c.task.region_pan = Some([-0.5, 0.5]);
    let g = calm::task::TaskGeometry::new(&c, &model);
    let centre = [0.01, -0.02];
    let b = g.base_xy;
    for phi in [-0.4, -0.1, 0.0, 0.25, 0.45] {
        let (s, co) = f64::sin_cos(phi);
        let r = [centre[0] - b[0], centre[1] - b[1]];
        let xy = [b[0] + co * r[0] - s * r[1], b[1] + s * r[0] + co * r[1]];
        let yaw = phi + 0.05;
        assert!((g.box_region_pan(&centre, xy) - phi).abs() < 1e-9, "{phi}");
        let (eps, yaw_err) = g.region_errors(&centre, xy, yaw, g.arm_region_pan(phi));
        assert!(eps[0].abs() < 1e-9 && eps[1].abs() < 1e-9, "{phi}: {eps:?}");
        assert!((yaw_err - 0.05).abs() < 1e-9, "{phi}: {yaw_err}");
        // The arm at pan 0 sees the box off by the chord 2·r·sin(φ/2).
        let (eps0, _) = g.region_errors(&centre, xy, yaw, g.arm_region_pan(0.0));
        let chord = 2.0 * r[0].hypot(r[1]) * (phi / 2.0).sin().abs();
        assert!(
            (eps0[0].hypot(eps0[1]) - chord).abs() < 1e-9,
            "{phi}: {eps0:?} vs {chord}"
        );
        // Without region_pan every pan is 0.
        assert_eq!(plain.arm_region_pan(phi), 0.0);
        assert_eq!(plain.box_region_pan(&centre, xy), 0.0);
    }
    // Beyond the range the region stops turning.
    assert!((g.arm_region_pan(0.9) - 0.5).abs() < 1e-12);
}

/// From home, with the box anywhere along an arc of ±0.4 rad about the base, the scripted
/// reposition pans toward it, comes down and pushes it into the region its pan squeezes in,
/// and the scripted grasp takes it from there.
#[test]
fn slow_reposition_from_home_pans_to_a_box_anywhere_along_the_arc() {
    let text = include_str!("../../configs/quick.toml")
        .replace("max_steps = [150, 120, 330]", "max_steps = [400, 120, 330]")
        .replace(
            "start_pan = [-0.03, 0.03]\n",
            "start_pan = [-0.03, 0.03]\nregion_pan = [-0.5, 0.5]\nstart_bearing = [-0.4, 0.4]\n",
        );
    let text = format!(
        "{text}\n[task.start_home]\nq = [0.0, 4.71238898, 0.0, 4.71238898, 1.5708, 0.0]\nnoise = 0.05\n"
    );
    let c = Config::from_toml(&text, "pan.toml").unwrap();
    assert_eq!(c.task.region_pan, Some([-0.5, 0.5]));
    let tc = calm::task::task_config(&c);
    // The starts spread along the arc: the boxes' bearings about the base differ by > 0.3 rad.
    let env = StageEnv::new(&tc, Stage::Reposition, 12, 21, 1, vec![]).unwrap();
    let bearings: Vec<f64> = env
        .states()
        .iter()
        .map(|s| {
            let t = s.box_in_task.translation.vector;
            let b = env.geometry().base_xy;
            (t.y - b[1]).atan2(t.x - b[0])
        })
        .collect();
    let spread = bearings.iter().cloned().fold(f64::MIN, f64::max)
        - bearings.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.3, "{bearings:?}");
    let (r, rep) = scripted_on(&c, Stage::Reposition, 16, 7, vec![]);
    assert!(r.successes >= 14, "{r:?}");
    let (g, _) = scripted_on(&c, Stage::Grasp, 12, 7, rep);
    assert!(g.successes >= 10, "{g:?}");
}

/// A config file's text with the box's start band (along its region's x, m) and turn (rad).
fn with_start(text: &str, name: &str, dx: [f64; 2], dyaw: [f64; 2]) -> Config {
    let mut c = Config::from_toml(text, name).unwrap();
    c.task.start_dx = dx;
    c.task.start_dyaw = dyaw;
    c
}

/// `configs/wide-home.toml` with the box's start band (beyond its region, m) and turn (rad).
fn wide_home_start(dx: [f64; 2], dyaw: [f64; 2]) -> Config {
    let text = include_str!("../../configs/wide-home.toml");
    with_start(text, "wide-home.toml", dx, dyaw)
}

/// `configs/wide-home.toml`: from home, a box standing 12–18 cm beyond its grasp region (the
/// far end of that placement region, at the edge of the arm's reach behind its far face) is
/// pulled into the region: the approach opens wrist 1 farther for a farther box, so wrist 3
/// comes down behind the far face instead of onto its top edge, and the shoulder stays raised
/// until the box is in, so wrist 1's housing clears the far top edge.
#[test]
fn slow_reposition_from_home_pulls_a_far_box_without_touching_its_top() {
    let c = wide_home_start([0.12, 0.18], [-0.30, 0.30]);
    assert_eq!(c.task.start_dx, [0.12, 0.18]);
    // 200 episodes of seed 3 here: 168 succeed, 39 with unintended contact, none with
    // excessive force; without the wider opening and the raise 0, 175 and 59.
    let (r, _) = scripted_on(&c, Stage::Reposition, 16, 3, vec![]);
    assert!(r.successes >= 10, "{r:?}");
    assert!(r.unintended_contact_episodes <= 8, "{r:?}");
    assert_eq!(r.failures.get("excessive_force"), None, "{r:?}");
}

/// From home, a box placed inside its grasp region needs no sweep, but reposition still ends
/// only with the arm ready to squeeze (`Episode::arm_ready`: the squeeze posture, wrist 3 just
/// behind the far face), so the grasp starts where it was trained to and latches in time. Before
/// that test a reposition "succeeded" with the arm still up or wrist 1 fully open, and the
/// scripted grasp from such handoffs timed out (69 of 300 on `configs/wide-home.toml`, seed 5).
#[test]
fn slow_reposition_of_a_box_already_in_its_region_ends_with_the_arm_at_it() {
    let c = wide_home_start([-0.02, 0.02], [-0.10, 0.10]);
    let (r, rep) = scripted_on(&c, Stage::Reposition, 12, 4, vec![]);
    assert!(r.successes >= 10, "{r:?}");
    // Settling alone takes 10 steps; coming down from home takes well over 100.
    assert!(r.mean_episode_steps > 100.0, "{r:?}");
    let (g, _) = scripted_on(&c, Stage::Grasp, 12, 4, rep);
    assert!(g.successes >= 10, "{g:?}");
}

/// A box turned 0.35–0.5 rad needs more than the sweep: pressed on against the elbow housing
/// (a line contact across the arm's plane) until its yaw error is under
/// `ALIGN_FRACTION` × `task.yaw_tol`, it turns square to the arm. Without the press (the sweep
/// stopping once the centre is in the region) 14 of these 24 episodes succeeded, 12–17 over
/// seeds 4–7; with it 21 (16–22). The stage law alone: the outward push squares boxes turned
/// past 0.35 rad before the sweep (below), which at wide-home's 400 steps times out more often
/// (200 episodes, seed 5: 146 against the law's 170; at table-home's 700 steps 192 against 175).
#[test]
fn slow_reposition_presses_a_turned_box_square_against_the_elbow_housing() {
    let c = wide_home_start([0.03, 0.06], [0.35, 0.50]);
    let mut law = WithoutPushOut { cfg: c.clone() };
    let (r, _) = run_policy(&c, Stage::Reposition, 24, 5, vec![], &mut law);
    assert!(r.successes >= 18, "{r:?}");
}

/// `Episode::arm_ready`: the squeeze posture up to `READY_TOL` on every joint but wrist 1 (and
/// the pan where regions turn with it), with wrist 3 within `READY_FACE` of the far face.
#[test]
fn arm_ready_asks_the_squeeze_posture_and_wrist_3_at_the_far_face() {
    let c = cfg();
    let env = StageEnv::new(&c, Stage::Reposition, 1, 0, 1, vec![]).unwrap();
    let mut s = env.states()[0];
    let face = s.box_size[0] / 2.0;
    s.q = calm::task::SQUEEZE_Q;
    s.p_wrist3.x = face + 0.05;
    let t = &c.task;
    assert!(Episode::arm_ready(t, &s));
    // Wrist 1 is free: it closes during the grasp.
    let mut w1 = s;
    w1.q[3] += 1.0;
    assert!(Episode::arm_ready(t, &w1));
    // The shoulder raised beyond the tolerance, or wrist 3 far behind the face: not ready.
    let mut up = s;
    up.q[1] += calm::task::READY_TOL + 0.05;
    assert!(!Episode::arm_ready(t, &up));
    let mut far = s;
    far.p_wrist3.x = face + calm::task::READY_FACE + 0.02;
    assert!(!Episode::arm_ready(t, &far));
    // A pan away from the squeeze posture counts only where the regions do not turn with it.
    let mut panned = s;
    panned.q[0] += 0.4;
    assert!(!Episode::arm_ready(t, &panned));
    let mut turning = t.clone();
    turning.region_pan = Some([-0.5, 0.5]);
    assert!(Episode::arm_ready(&turning, &panned));
}

/// `configs/table-home.toml` (from home, the 33 cm deep placement at ±45°) with the box's start
/// band (along its region's x, m) and turn (rad).
fn table_home_start(dx: [f64; 2], dyaw: [f64; 2]) -> Config {
    let text = include_str!("../../configs/table-home.toml");
    with_start(text, "table-home.toml", dx, dyaw)
}

/// The scripted reposition without the outward push: the stage law alone
/// (`calm::task::scripted_action`), for comparison.
struct WithoutPushOut {
    cfg: Config,
}

impl calm::task::TeacherPolicy for WithoutPushOut {
    fn act(&mut self, obs: &[f32], od: usize) -> Vec<f32> {
        let (t, scale) = (&self.cfg.task, self.cfg.sim.action_scale);
        obs.chunks(od)
            .flat_map(|o| calm::task::scripted_action(Stage::Reposition, t, scale, o))
            .collect()
    }
    fn name(&self) -> String {
        "scripted without the push-out".into()
    }
}

/// The push-out reads the box off the teacher observation alone: its pose from the two regions
/// (known in the world by kinematics, in the box frame by the observation), also where the box
/// is turned more than 45° from the arm's region and ξ^R (sin/cos 4ε) reads its yaw wrong, and
/// its target and yaw errors against its own region (the one at its bearing).
#[test]
fn push_out_reads_the_box_pose_and_its_own_region_errors_off_the_observation() {
    let c = table_home_start([-0.21, 0.12], [-0.785, 0.785]);
    let env = StageEnv::new(&c, Stage::Reposition, 48, 9, 1, vec![]).unwrap();
    let push = calm::task::PushOut::new(&c);
    let (od, obs) = (env.obs_dim(), env.observations());
    let g = env.geometry();
    let mut past_45 = 0;
    for (i, s) in env.states().iter().enumerate() {
        let r = push.read(&obs[i * od..(i + 1) * od]);
        let truth = g.task * s.box_in_task;
        let dp = (r.pose.translation.vector - truth.translation.vector).norm();
        assert!(dp < 2e-3, "episode {i}: centre off by {dp} m");
        let yaw = |q: &nalgebra::UnitQuaternion<f64>| {
            let x = q * nalgebra::Vector3::x();
            x.y.atan2(x.x)
        };
        let dyaw = calm::task::wrap_half(yaw(&r.pose.rotation) - yaw(&truth.rotation));
        assert!(dyaw.abs() < 2e-3, "episode {i}: yaw off by {dyaw} rad");
        let t = s.box_in_task.translation.vector;
        let x = s.box_in_task.rotation * nalgebra::Vector3::x();
        let centre = calm::config::region_centre(g.region_reference, &s.box_size);
        let own = g.box_region_pan(&centre, [t.x, t.y]);
        let (eps, yaw_err) = g.region_errors(&centre, [t.x, t.y], x.y.atan2(x.x), own);
        assert!(
            (r.ex_own - eps[0]).abs() < 2e-3,
            "episode {i}: {} vs {}",
            r.ex_own,
            eps[0]
        );
        assert!((r.yaw_err - yaw_err).abs() < 2e-3, "episode {i}");
        assert!(
            (-0.21..=0.13).contains(&eps[0]),
            "episode {i}: start {}",
            eps[0]
        );
        past_45 += usize::from(s.yaw_err.abs() > std::f64::consts::FRAC_PI_4);
    }
    assert!(
        past_45 >= 3,
        "{past_45} starts turned past 45° from the arm's region"
    );
}

/// A box placed 4–14 cm nearer the robot than its grasp region: coming down into the squeeze
/// posture, the elbow housing would land on its top. The arm folds the other way, comes down in
/// front of its near face, pushes it out with wrist 3 until it lies beyond its region, unfolds,
/// and the ordinary approach and sweep bring it in. 200 episodes of seed 5 here (±0.3 rad,
/// `rep_sweep`): 198 succeed, none with unintended contact; the law without the push-out: 8.
#[test]
fn slow_reposition_pushes_a_box_nearer_than_its_region_out_then_sweeps_it_in() {
    let c = table_home_start([-0.14, -0.04], [-0.3, 0.3]);
    let (r, _) = scripted_on(&c, Stage::Reposition, 16, 5, vec![]);
    assert!(r.successes >= 14, "{r:?}");
    assert!(r.unintended_contact_episodes <= 3, "{r:?}");
    // Out and back in takes time: folding, the push, unfolding, the approach, the sweep.
    assert!(r.mean_episode_steps > 300.0, "{r:?}");
    let mut old = WithoutPushOut { cfg: c.clone() };
    let (o, _) = run_policy(&c, Stage::Reposition, 16, 5, vec![], &mut old);
    assert!(o.successes + 8 <= r.successes, "without {o:?}\nwith {r:?}");
}

/// A box turned 0.5–0.785 rad a few centimetres beyond its region: coming down onto it the
/// forearm or wrist 1 meets a corner. The push-out squares it first, pushing its near face off
/// the centre line on the side that turns it back. 200 episodes of seed 6 here: 189 succeed,
/// the law without the push-out 81.
#[test]
fn slow_reposition_squares_a_turned_box_by_pushing_its_near_face_off_centre() {
    let c = table_home_start([0.0, 0.08], [0.5, 0.785]);
    let (r, _) = scripted_on(&c, Stage::Reposition, 16, 6, vec![]);
    let mut old = WithoutPushOut { cfg: c.clone() };
    let (o, _) = run_policy(&c, Stage::Reposition, 16, 6, vec![], &mut old);
    assert!(r.successes >= 12, "{r:?}");
    assert!(o.successes + 4 <= r.successes, "without {o:?}\nwith {r:?}");
}
