//! Trace one scripted stage episode step by step (diagnostics):
//! `cargo run --release --example trace_stage -- reposition|grasp|lift SEED EVERY [HANDOFF.json]`
//! (`CALM_CONFIG=FILE` for a TOML config instead of the quick profile).

use calm::config::Config;
use calm::ppo::VecEnv;
use calm::task::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let stage = match args.get(1).map(|s| s.as_str()) {
        Some("grasp") => Stage::Grasp,
        Some("lift") => Stage::Lift,
        _ => Stage::Reposition,
    };
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let every: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5);
    // CALM_CONFIG=FILE: a TOML config instead of the quick profile.
    let cfg = match std::env::var("CALM_CONFIG") {
        Ok(p) => Config::load(std::path::Path::new(&p)).unwrap(),
        Err(_) => Config::profile("quick").unwrap(),
    };
    let resets = if stage == Stage::Reposition {
        vec![]
    } else {
        Handoff::load(std::path::Path::new(&args[4]), stage)
            .unwrap()
            .states
    };
    let script = Script::new(&cfg);
    let mut env = StageEnv::new(&cfg, stage, 1, seed, 1, resets).unwrap();
    let od = env.obs_dim();
    let mut obs = env.observations();
    let s = env.states()[0];
    println!(
        "size {:?} start eps {:?} yaw {:.3}",
        s.box_size, s.eps_xy, s.yaw_err
    );
    for k in 0..400 {
        let a = script.action(stage, &obs[..od]);
        let r = env.step_checked(&a).unwrap();
        let s = env.states()[0];
        let e = &env.episodes()[0];
        if k < 3 {
            println!("unintended bodies {:b}", env.unintended_bodies(0));
        }
        if k % every == 0 || r.done[0] {
            println!("{k:3} r {:6.2} eps [{:6.3} {:6.3}] yaw {:6.3} v {:.3} h {:.3} tilt {:.2} fw {:6.1} fu {:6.1} fo {:5.1} pw [{:.3} {:.3} {:.3}] q3 {:.3} q1 {:.3} a3 {:.2} hold {} latch {} conf {} loss {}", r.reward[0], s.eps_xy[0], s.eps_xy[1], s.yaw_err, s.box_speed(), s.clearance, s.tilt, s.f_wrist3.norm(), s.f_upper.norm(), s.f_other.norm(), s.p_wrist3.x, s.p_wrist3.y, s.p_wrist3.z, s.q[3], s.q[1], a[3], e.hold, e.latch, e.confirmed, e.loss);
        }
        if r.done[0] {
            println!("done: {:?}", env.take_finished()[0].outcome);
            break;
        }
        obs = r.obs;
    }
}
