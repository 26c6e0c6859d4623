//! Reposition diagnostics (issue 17): the scripted reposition over episodes of one config, one
//! line per episode: box family, start target error and yaw error (against the region of the
//! arm's start pan), outcome, steps, the last target and yaw error, the bodies that touched the
//! box unintentionally (bit 0 = base … 6 = wrist 3) and the first step they did.
//! `cargo run --release --example rep_sweep -- CONFIG.toml EPISODES SEED [K EVERY]`
//! With `K EVERY` it also prints episode K's frames every EVERY steps as `FRAME {json}` lines
//! (box pose, every collision shape's pose, contact forces) for `tools/rep_frames.py`, which
//! draws them from above and from the side. With `REP_SWEEP_WITHOUT_PUSH` set in the
//! environment it runs the stage law without the outward push (`scripted_action`), for
//! comparison.

use calm::config::Config;
use calm::ppo::VecEnv;
use calm::robot::RobotModel;
use calm::task::*;
use nalgebra::{Isometry3, Vector3};
use serde_json::json;

fn frame(env: &StageEnv, model: &RobotModel, s: &TaskState, step: usize) -> serde_json::Value {
    let b = env.geometry().task * s.box_in_task;
    let (_, _, yaw) = b.rotation.euler_angles();
    let shapes: Vec<_> = model
        .collider_poses(&Isometry3::identity(), &s.q)
        .into_iter()
        .map(|(name, shape, p)| {
            let z = p.rotation * Vector3::z();
            json!({"name": name, "shape": shape, "p": p.translation.vector.as_slice(), "z": z.as_slice()})
        })
        .collect();
    json!({
        "step": step,
        "box": [b.translation.x, b.translation.y, b.translation.z, yaw],
        "size": s.box_size,
        "shapes": shapes,
        "unintended": env.unintended_bodies(0),
        "f_wrist3": s.f_wrist3.norm(), "f_upper": s.f_upper.norm(), "f_other": s.f_other.norm(),
    })
}

/// The target and yaw errors of a state's box against its own region (the region at its
/// bearing), as the push-out sees them.
fn own_errors(g: &TaskGeometry, s: &TaskState) -> ([f64; 2], f64) {
    let t = s.box_in_task.translation.vector;
    let x = s.box_in_task.rotation * Vector3::x();
    let c = calm::config::region_centre(g.region_reference, &s.box_size);
    let own = g.box_region_pan(&c, [t.x, t.y]);
    g.region_errors(&c, [t.x, t.y], x.y.atan2(x.x), own)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        eprintln!("usage: rep_sweep CONFIG.toml EPISODES SEED [K EVERY]");
        std::process::exit(2);
    }
    let cfg = Config::load(std::path::Path::new(&args[1])).unwrap_or_else(|e| panic!("{e}"));
    let n: usize = args[2].parse().expect("EPISODES");
    let seed: u64 = args[3].parse().expect("SEED");
    let frames: Option<(usize, usize)> = match (args.get(4), args.get(5)) {
        (Some(k), Some(e)) => Some((
            k.parse().expect("K"),
            e.parse::<usize>().expect("EVERY").max(1),
        )),
        _ => None,
    };
    let model = RobotModel::builtin(cfg.robot.model);
    let script = Script::new(&cfg);
    let without_push = std::env::var_os("REP_SWEEP_WITHOUT_PUSH").is_some();
    let mut env = StageEnv::new(&cfg, Stage::Reposition, 1, seed, 1, vec![]).unwrap();
    let od = env.obs_dim();
    for ep in 0..n {
        let s0 = env.states()[0];
        let mut obs = env.observations();
        let (mut last, mut bodies, mut first) = (s0, 0u8, None);
        loop {
            let a = if without_push {
                scripted_action(
                    Stage::Reposition,
                    &cfg.task,
                    cfg.sim.action_scale,
                    &obs[..od],
                )
            } else {
                script.action(Stage::Reposition, &obs[..od])
            };
            let r = env.step_checked(&a).unwrap();
            if r.done[0] {
                let f = &env.take_finished()[0];
                let own = own_errors(env.geometry(), &s0);
                println!(
                    "own [{:6.3} {:6.3}] yaw {:6.3} fam {} start eps [{:6.3} {:6.3}] yaw {:6.3} | {:?} steps {} end eps [{:6.3} {:6.3}] yaw {:6.3} bodies {:07b} first {:?} unintended {}",
                    own.0[0], own.0[1], own.1, f.family, s0.eps_xy[0], s0.eps_xy[1], s0.yaw_err, f.outcome, f.steps,
                    last.eps_xy[0], last.eps_xy[1], last.yaw_err, bodies, first, f.unintended_steps
                );
                break;
            }
            let s = env.states()[0];
            let step = env.episodes()[0].steps;
            let ub = env.unintended_bodies(0);
            if ub != 0 && first.is_none() {
                first = Some(step);
            }
            bodies |= ub;
            if let Some((k, every)) = frames {
                if k == ep && step.is_multiple_of(every) {
                    println!("FRAME {}", frame(&env, &model, &s, step));
                }
            }
            last = s;
            obs = r.obs;
        }
    }
}
