//! The lift teacher from each stored hand-over in turn (one episode each, deterministic): one
//! line per state with its outcome, the routed steps before it, the box family, the grasp
//! quality and forces at the hand-over, the box's tilt, region error, yaw error, mass and
//! link friction. Used to find which hand-overs the lift fails (README "Teachers").
//!
//! `cargo run --release --example lift_probe -- CONFIG HANDOFF.json LIFT_TEACHER [N]`

use calm::config::Config;
use calm::task::teacher::load_teacher;
use calm::task::{evaluate, task_config, EvalJob, Handoff, Stage, TaskGeometry, TaskState};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 4 {
        eprintln!("usage: lift_probe CONFIG HANDOFF.json LIFT_TEACHER [N]");
        std::process::exit(2);
    }
    let path = std::path::Path::new;
    let cfg = Config::load(path(&a[1])).expect("config");
    let h = Handoff::load(path(&a[2]), Stage::Lift).expect("handoff buffer");
    let mut teacher = load_teacher(path(&a[3]), Stage::Lift).expect("lift teacher");
    let n: usize = a.get(4).map_or(h.states.len(), |s| s.parse().expect("N"));
    let tc = task_config(&cfg);
    let model = calm::robot::RobotModel::builtin(tc.robot.model);
    let geom = TaskGeometry::new(&tc, &model);
    let mut env = calm::sim::Env::new(&tc, 0).expect("env");
    for (i, s) in h.states.iter().enumerate().take(n) {
        env.restore(s).expect("restore");
        let st = TaskState::read(env.world(), &geom);
        let job = EvalJob {
            cfg: &cfg,
            stage: Stage::Lift,
            episodes: 1,
            num_envs: 1,
            seed: 5,
            threads: 1,
            resets: vec![s.clone()],
            keep_terminal: false,
        };
        let (r, _) = evaluate(job, &mut teacher, |_| {}).expect("lift episode");
        let end = r.failures.keys().next().cloned();
        println!(
            "{i} {} steps {} fam {} q {:.3} f_w3 {:.1} f_ua {:.1} tilt {:.3} eps {:.3} {:.3} yaw {:.3} mass {:.2} mu {:.2}",
            end.unwrap_or_else(|| "success".into()),
            s.lead_in.as_ref().map_or(0, |l| l.actions.len()),
            tc.task.family_of(&s.params.box_size),
            st.grasp_quality(tc.task.grasp_force),
            st.f_wrist3.norm(),
            st.f_upper.norm(),
            st.tilt,
            st.eps_xy[0],
            st.eps_xy[1],
            st.yaw_err,
            s.params.box_mass,
            s.params.box_link_friction
        );
    }
}
