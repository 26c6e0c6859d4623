//! Scripted rollouts: N episodes of a scripted policy, each from its own seed, optionally
//! recorded to MCAP, with the box displacement and contact counts they produce.

use serde::Serialize;

use super::env::Env;
use super::recorder::SimRecorder;
use super::scripted::{Scripted, ScriptedKind};
use super::SimError;
use crate::config::Config;

/// What to roll out.
#[derive(Debug, Clone, Copy)]
pub struct RolloutJob {
    pub policy: ScriptedKind,
    pub episodes: u64,
    /// Policy steps (30 Hz) per episode.
    pub steps: u64,
    /// Seed of the first episode; episode k uses seed + k.
    pub seed: u64,
}

/// `calm sim rollout --json`.
#[derive(Debug, Clone, Serialize)]
pub struct RolloutSummary {
    pub policy: String,
    pub episodes: u64,
    pub policy_steps: u64,
    pub seed: u64,
    pub box_displacement_mean_m: f64,
    pub unintended_contact_steps: u64,
    pub robot_table_contact_steps: u64,
    pub wall_s: f64,
}

/// Run the job, recording every step into `rec` when given; `on_step` is called after each
/// policy step (progress).
pub fn rollout(
    cfg: &Config,
    job: RolloutJob,
    mut rec: Option<&mut SimRecorder>,
    mut on_step: impl FnMut(),
) -> Result<RolloutSummary, SimError> {
    let start = std::time::Instant::now();
    let mut env = Env::new(cfg, job.seed)?;
    let (mut unintended, mut robot_table, mut disp_sum) = (0u64, 0u64, 0.0);
    for ep in 0..job.episodes {
        let seed = job.seed + ep;
        env.reset(seed)?;
        let p0 = env.state().box_pose.translation.vector;
        if let Some(r) = rec.as_deref_mut() {
            r.begin_episode(&env, ep)?;
        }
        let mut pol = Scripted::new(job.policy, seed, cfg.sim.action_scale, cfg.sim.policy_hz);
        for k in 0..job.steps {
            let act = pol.act(k);
            let out = env.step(&act)?;
            unintended += out.contacts.unintended_box_contact() as u64;
            robot_table += out.contacts.robot_table as u64;
            if let Some(r) = rec.as_deref_mut() {
                r.record_step(&env, &act)?;
            }
            on_step();
        }
        disp_sum += (env.state().box_pose.translation.vector - p0).norm();
        if let Some(r) = rec.as_deref_mut() {
            r.end_episode(&env);
        }
    }
    Ok(RolloutSummary {
        policy: format!("{:?}", job.policy).to_lowercase(),
        episodes: job.episodes,
        policy_steps: job.episodes * job.steps,
        seed: job.seed,
        box_displacement_mean_m: disp_sum / job.episodes.max(1) as f64,
        unintended_contact_steps: unintended,
        robot_table_contact_steps: robot_table,
        wall_s: start.elapsed().as_secs_f64(),
    })
}
