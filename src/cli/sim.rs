//! `calm sim rollout`: run scripted policies in the simulator and record episodes to MCAP.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use serde_json::json;

use super::common::{progress, ProfileArgs};
use crate::sim::{Env, Scripted, ScriptedKind, SimRecorder};
use crate::{CalmError, Result};

#[derive(Debug, Subcommand)]
pub enum SimCmd {
    /// Roll out a scripted policy for N episodes; optionally record them to MCAP (Foxglove).
    Rollout(RolloutArgs),
    /// Scripted whole-arm squeeze and lift of the large paper box: does the layout admit the
    /// CALM lift (box bottom ≥ 0.20 m for 5 s)?
    SqueezeLift(SqueezeArgs),
}

#[derive(Debug, Args)]
pub struct SqueezeArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Box mass (kg).
    #[arg(long, default_value_t = 0.5)]
    pub box_mass: f64,
    /// Box–link friction coefficient.
    #[arg(long, default_value_t = 0.5)]
    pub friction: f64,
    /// Simulated seconds.
    #[arg(long, default_value_t = 12.0)]
    pub seconds: f64,
    /// Record the episode to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct RolloutArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Scripted policy.
    #[arg(long, value_enum, default_value = "hold")]
    pub policy: ScriptedKind,
    /// Number of episodes.
    #[arg(long, default_value_t = 1)]
    pub episodes: u64,
    /// Policy steps per episode (30 Hz).
    #[arg(long, default_value_t = 150)]
    pub steps: u64,
    /// Seed of the first episode; episode k uses seed + k.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the episodes to this MCAP file (atomically).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: SimCmd) -> Result<()> {
    match cmd {
        SimCmd::Rollout(a) => rollout(a),
        SimCmd::SqueezeLift(a) => squeeze_lift(a),
    }
}

fn rollout(a: RolloutArgs) -> Result<()> {
    if a.episodes == 0 || a.steps == 0 {
        return Err(CalmError::arg("--episodes/--steps", "must be at least 1"));
    }
    let cfg = a.profile.load()?;
    let start = std::time::Instant::now();
    let mut env = Env::new(&cfg, a.seed)?;
    let mut rec = a.record.as_deref().map(SimRecorder::create).transpose()?;
    let bar = progress(a.episodes * a.steps, "rollout");
    let (mut unintended, mut robot_table, mut disp_sum) = (0u64, 0u64, 0.0);
    for ep in 0..a.episodes {
        let seed = a.seed + ep;
        env.reset(seed)?;
        let p0 = env.state().box_pose.translation.vector;
        if let Some(r) = rec.as_mut() {
            r.begin_episode(&env, ep)?;
        }
        let mut pol = Scripted::new(a.policy, seed, cfg.sim.action_scale, cfg.sim.policy_hz);
        for k in 0..a.steps {
            let act = pol.act(k);
            let out = env.step(&act)?;
            unintended += out.contacts.unintended_box_contact() as u64;
            robot_table += out.contacts.robot_table as u64;
            if let Some(r) = rec.as_mut() {
                r.record_step(&env, &act)?;
            }
            bar.inc(1);
        }
        disp_sum += (env.state().box_pose.translation.vector - p0).norm();
        if let Some(r) = rec.as_mut() {
            r.end_episode(&env);
        }
    }
    bar.finish_and_clear();
    let path = rec.map(|r| r.finish()).transpose()?;
    let summary = json!({
        "policy": format!("{:?}", a.policy).to_lowercase(), "episodes": a.episodes, "policy_steps": a.episodes * a.steps,
        "seed": a.seed, "record": path.as_ref().map(|p| p.display().to_string()),
        "box_displacement_mean_m": disp_sum / a.episodes as f64,
        "unintended_contact_steps": unintended, "robot_table_contact_steps": robot_table,
        "wall_s": start.elapsed().as_secs_f64(),
    });
    if a.json {
        println!("{summary}");
    } else {
        eprintln!(
            "{}",
            serde_json::to_string_pretty(&summary).unwrap_or_default()
        );
    }
    Ok(())
}

fn squeeze_lift(a: SqueezeArgs) -> Result<()> {
    if !(a.box_mass > 0.0) || !(a.friction >= 0.0) || !(a.seconds > 0.0) {
        return Err(CalmError::arg(
            "--box-mass/--friction/--seconds",
            "must be positive numbers",
        ));
    }
    let base = a.profile.load()?;
    let cfg = crate::sim::feasibility::squeeze_lift_config(&base, a.box_mass, a.friction);
    let mut env = Env::new(&cfg, 0)?;
    let mut rec = a.record.as_deref().map(SimRecorder::create).transpose()?;
    if let Some(r) = rec.as_mut() {
        r.begin_episode(&env, 0)?;
    }
    let out = crate::sim::feasibility::run_squeeze_lift(&mut env, a.seconds, |e, act| {
        if let Some(r) = rec.as_mut() {
            r.record_step(e, act)?;
        }
        Ok(())
    })?;
    if let Some(r) = rec {
        r.finish()?;
    }
    let v = serde_json::to_value(&out)?;
    if a.json {
        println!("{v}");
    } else {
        eprintln!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    }
    Ok(())
}
