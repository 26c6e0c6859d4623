//! The simulator's side of a deployed episode: the actions the student sent to the twin (read
//! from the deploy log) replayed open loop in the nominal simulator, in the same scene (the
//! episode seed's box and start pose), with the current mapper streaming at 120 Hz as in
//! demonstration collection. What it gives beside the twin's measured current is the method's
//! current alignment (the paper's Fig. 5) on the very motion that was deployed.

use std::path::Path;

use crate::config::Config;
use crate::demos::{CurrentMode, Observer};
use crate::deploy::box_bottom;
use crate::robot::Joints;
use crate::router::task_plant;
use crate::sim::Env;
use crate::task::{reposition_start, TaskGeometry, TaskState};

use super::DemoError;

/// Per policy step of the replay (index k: after k actions), beside the log's step k.
#[derive(Debug, Clone, Default)]
pub struct Replayed {
    /// The current mapper's prediction (A).
    pub mapped: Vec<Joints>,
    /// The nominal current τ^sim / k_drive (A).
    pub nominal: Vec<Joints>,
    /// The simulator's joint positions (rad).
    pub q: Vec<Joints>,
    /// The simulated box's lowest corner above the table (m).
    pub box_bottom: Vec<f64>,
}

/// Replay `actions` (one per policy step) from episode `seed`'s start on the nominal simulator.
pub fn replay(
    cfg: &Config,
    seed: u64,
    actions: &[Joints],
    mapper: &Path,
) -> Result<Replayed, DemoError> {
    let plant = task_plant(cfg, None);
    let (p, q0) = reposition_start(&plant.cfg, seed);
    let mut env = Env::with_plant(&plant, p.clone())?;
    env.reset_with(p, &q0)?;
    let geom = TaskGeometry::new(&plant.cfg, &plant.model);
    let model = crate::mapper::load_model(mapper)?;
    let mut obs = Observer::new(
        &plant.cfg,
        CurrentMode::Mapped,
        Some(crate::mapper::streaming(model, plant.cfg.sim.decimation())),
        0,
    );
    let k_drive = crate::actuator::drive_gains(plant.cfg.robot.model);
    let mut s = TaskState::read(env.world(), &geom);
    obs.start(seed, &env, &s);
    let mut out = Replayed::default();
    let push = |out: &mut Replayed, s: &TaskState, obs: &Observer| {
        out.mapped.push(obs.current());
        out.nominal
            .push(std::array::from_fn(|j| s.tau[j] / k_drive[j]));
        out.q.push(s.q);
        out.box_bottom.push(box_bottom(&s.box_in_task, &s.box_size));
    };
    push(&mut out, &s, &obs);
    for a in actions.iter().take(actions.len().saturating_sub(1)) {
        env.step(a)?;
        s = TaskState::read(env.world(), &geom);
        obs.after_step(&env, a, &s);
        push(&mut out, &s, &obs);
    }
    Ok(out)
}
