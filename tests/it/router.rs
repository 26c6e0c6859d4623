//! The router: routed episodes with the shipped teachers run from the reposition start to the
//! lift criterion in one history, and `calm route --json` reports the issue's fields.

use calm::config::Config;
use calm::router::{route, RouteJob};
use calm::task::teacher::load_teacher;
use calm::task::{ScriptedTeacher, Stage, TeacherPolicy};

use super::common::calm;

fn shipped(stage: Stage) -> Box<dyn TeacherPolicy> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!(
        "models/teacher-{}",
        calm::task::teacher::stage_label(stage)
    ));
    Box::new(load_teacher(&dir, stage).unwrap())
}

#[test]
fn routed_shipped_teachers_lift_the_box_and_the_result_does_not_depend_on_the_batch() {
    let cfg = Config::profile("quick").unwrap();
    let run = |envs: usize| {
        let [mut r, mut g, mut l] = Stage::ALL.map(shipped);
        let job = RouteJob {
            cfg: &cfg,
            episodes: 12,
            num_envs: envs,
            seed: 3,
            threads: 1,
            twin: None,
        };
        route(job, [r.as_mut(), g.as_mut(), l.as_mut()], |_| {}).unwrap()
    };
    let a = run(12);
    assert_eq!(a.episodes, 12);
    // The stage-wise teachers succeed 99 / 100 / 96 %: routed, most of 12 episodes lift.
    assert!(a.successes >= 9, "{a:?}");
    assert!(a.reached.reposition >= a.reached.grasp && a.reached.grasp >= a.reached.lift);
    assert_eq!(a.success_rate, a.reached.lift);
    // Every successful episode switched R → G → L at least.
    assert!(a.switches_per_episode >= 2.0 * a.success_rate, "{a:?}");
    let b = run(5);
    assert_eq!(
        a.successes, b.successes,
        "routing depends on the number of envs"
    );
    assert_eq!(a.mean_episode_steps, b.mean_episode_steps);
}

#[test]
fn scripted_controllers_route_too_and_a_nan_action_is_an_error() {
    let cfg = Config::profile("quick").unwrap();
    struct Nan;
    impl TeacherPolicy for Nan {
        fn act(&mut self, obs: &[f32], od: usize) -> Vec<f32> {
            vec![f32::NAN; obs.len() / od * 6]
        }
        fn name(&self) -> String {
            "nan".into()
        }
    }
    let mut r = Nan;
    let mut g = ScriptedTeacher::new(Stage::Grasp, &cfg);
    let mut l = ScriptedTeacher::new(Stage::Lift, &cfg);
    let job = RouteJob {
        cfg: &cfg,
        episodes: 2,
        num_envs: 2,
        seed: 0,
        threads: 1,
        twin: None,
    };
    let e = route(job, [&mut r, &mut g, &mut l], |_| {}).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}

#[test]
fn route_cli_prints_the_issue_fields() {
    let o = calm(&[
        "route",
        "--episodes",
        "4",
        "--envs",
        "4",
        "--threads",
        "1",
        "--seed",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"], 4);
    for k in ["reposition", "grasp", "lift"] {
        assert!(v["reached"][k].is_number(), "reached.{k}");
    }
    for k in ["r_to_g", "g_to_l"] {
        assert!(v["conditional"][k].is_number(), "conditional.{k}");
    }
    for k in [
        "timeout_before_reposition",
        "timeout_after_reposition",
        "timeout_after_grasp",
    ] {
        assert!(v["failures"][k].is_number(), "failures.{k}");
    }
    assert!(v["failures"]["unsafe"].is_object());
    assert!(v["success_rate"].is_number() && v["switches_per_episode"].is_number());
    assert!(v["unintended_contact_episodes"].is_number());
    // Per box: its successes and its failures make its episodes, and the families' failures
    // add up to the whole run's.
    let fails = |f: &serde_json::Value| {
        [
            "timeout_before_reposition",
            "timeout_after_reposition",
            "timeout_after_grasp",
        ]
        .iter()
        .map(|k| f[k].as_u64().unwrap())
        .sum::<u64>()
            + f["unsafe"]
                .as_object()
                .unwrap()
                .values()
                .map(|n| n.as_u64().unwrap())
                .sum::<u64>()
    };
    let stages = v["per_box_stages"].as_object().unwrap();
    assert!(!stages.is_empty());
    let mut total = 0;
    for (name, b) in stages {
        let c = &v["per_box"][name];
        let n = fails(&b["failures"]);
        assert_eq!(
            n + c["successes"].as_u64().unwrap(),
            c["episodes"].as_u64().unwrap(),
            "{name}"
        );
        let lift = b["reached"]["lift"].as_f64().unwrap();
        assert!(
            (lift - c["success_rate"].as_f64().unwrap()).abs() < 1e-12,
            "{name}"
        );
        total += n;
    }
    assert_eq!(total, fails(&v["failures"]));
    // A teacher folder for the wrong stage is refused, naming it.
    let o = calm(&[
        "route",
        "--teachers",
        "models/teacher-grasp",
        "models/teacher-grasp",
        "models/teacher-lift",
        "--episodes",
        "1",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("teacher-grasp"), "{err}");
}

/// Task excitation's command streams: one per routed episode in start order, each the
/// episode's PD targets at the physics rate (4 per policy step), starting where the arm
/// started and independent of the batch size.
#[test]
fn command_streams_are_the_routed_episodes_physics_rate_targets() {
    use calm::router::command_streams;
    let cfg = Config::profile("quick").unwrap();
    let run = |envs: usize| {
        let [mut r, mut g, mut l] = Stage::ALL.map(shipped);
        let job = RouteJob {
            cfg: &cfg,
            episodes: 3,
            num_envs: envs,
            seed: 5,
            threads: 1,
            twin: None,
        };
        command_streams(job, [r.as_mut(), g.as_mut(), l.as_mut()], |_| {}).unwrap()
    };
    let a = run(3);
    assert_eq!(a.len(), 3);
    let dec = cfg.sim.decimation();
    for (k, s) in a.iter().enumerate() {
        assert!(
            s.len() >= dec && s.len() % dec == 0,
            "stream {k}: {}",
            s.len()
        );
        assert!(s
            .iter()
            .all(|(q, qd)| q.iter().chain(qd).all(|v| v.is_finite())));
        // Consecutive targets move by at most the action clip over one physics step.
        let max_step = cfg.sim.action_scale * cfg.sim.action_clip / dec as f64 + 1e-9;
        for w in s.windows(2) {
            for j in 0..6 {
                assert!(
                    (w[1].0[j] - w[0].0[j]).abs() <= max_step,
                    "stream {k} joint {j}"
                );
            }
        }
        // The first target is one interpolated step from the episode's start pose.
        let seed = 5u64.wrapping_mul(1_000_003).wrapping_add(k as u64);
        let (_, q0) = calm::task::reposition_start(&calm::task::task_config(&cfg), seed);
        for j in 0..6 {
            assert!(
                (s[0].0[j] - q0[j]).abs() <= max_step + 1e-6,
                "stream {k} joint {j}"
            );
        }
    }
    assert_eq!(a, run(2), "streams depend on the batch size");
}

/// `route_keeping` keeps the state of every hand-over to the lift, each with the episode's
/// routed history since its drawn scene: restored, it arrives exactly where the router handed
/// over, and the lift stage starts from there.
#[test]
fn the_routers_lift_handovers_replay_exactly_into_a_lift_stage() {
    let mut cfg = Config::profile("quick").unwrap();
    cfg.task.warm_lift_starts = Some(true);
    let [mut r, mut g, mut l] = Stage::ALL.map(shipped);
    let job = RouteJob {
        cfg: &cfg,
        episodes: 4,
        num_envs: 4,
        seed: 5,
        threads: 1,
        twin: None,
    };
    let (rep, handed) = calm::router::route_keeping(
        job,
        [r.as_mut(), g.as_mut(), l.as_mut()],
        Some(Stage::Lift),
        |_| {},
    )
    .unwrap();
    let reached = (rep.reached.grasp * rep.episodes as f64).round() as usize;
    assert!(reached >= 1 && handed.len() >= reached, "{rep:?}");
    let tc = calm::task::task_config(&cfg);
    for s in &handed {
        assert!(s.replays_from_draw());
        let mut env = calm::sim::Env::new(&tc, 0).unwrap();
        env.restore(s).unwrap();
        assert_eq!(env.world().q(), &s.q);
    }
    let env = calm::task::StageEnv::new(&cfg, Stage::Lift, 2, 0, 1, handed).unwrap();
    let k = env.world(0).contacts();
    assert!(k.wrist3.in_contact() && k.upper_arm.in_contact(), "{k:?}");
}
