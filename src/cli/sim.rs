//! `calm sim rollout`: run scripted policies in the simulator and record episodes to MCAP.

use std::path::PathBuf;

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::{emit, pretty};
use crate::sim::{rollout as run_rollout, Env, RolloutJob, ScriptedKind, SimRecorder};
use crate::task::squeeze_lift::{run_squeeze_lift_for, squeeze_lift_config_for, Layout, PaperBox};
use clap::{Args, Subcommand};

#[derive(Debug, Subcommand)]
pub enum SimCmd {
    /// Roll out a scripted policy for N episodes; optionally record them to MCAP (Foxglove).
    Rollout(RolloutArgs),
    /// Scripted whole-arm squeeze and lift of a paper box: does the layout admit the CALM lift
    /// (box bottom ≥ 0.20 m for 5 s)?
    SqueezeLift(SqueezeArgs),
}

/// The paper's two boxes.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum BoxArg {
    /// 31 × 26 × 18.5 cm, standing 0.26 m tall, squeezed across 0.185 m.
    Large,
    /// 26 × 18.5 × 15.5 cm, standing on end 0.26 m tall, squeezed across its 0.185 m side (0.155 m wide).
    Small,
}

impl From<BoxArg> for PaperBox {
    fn from(b: BoxArg) -> Self {
        match b {
            BoxArg::Large => PaperBox::Large,
            BoxArg::Small => PaperBox::Small,
        }
    }
}

#[derive(Debug, Args)]
pub struct SqueezeArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Which paper box.
    #[arg(long = "box", value_enum, default_value = "large")]
    pub paper_box: BoxArg,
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
    let mut rec = a.record.as_deref().map(SimRecorder::create).transpose()?;
    let bar = progress(a.episodes * a.steps, "rollout");
    let job = RolloutJob {
        policy: a.policy,
        episodes: a.episodes,
        steps: a.steps,
        seed: a.seed,
    };
    let summary = run_rollout(&cfg, job, rec.as_mut(), || bar.inc(1))?;
    bar.finish_and_clear();
    let path = rec.map(|r| r.finish()).transpose()?;
    #[derive(serde::Serialize)]
    struct Out {
        #[serde(flatten)]
        summary: crate::sim::RolloutSummary,
        record: Option<String>,
    }
    let out = Out {
        summary,
        record: path.as_ref().map(|p| p.display().to_string()),
    };
    emit(a.json, &out, pretty)
}

fn squeeze_lift(a: SqueezeArgs) -> Result<()> {
    if !(a.box_mass > 0.0) || !(a.friction >= 0.0) || !(a.seconds > 0.0) {
        return Err(CalmError::arg(
            "--box-mass/--friction/--seconds",
            "must be positive numbers",
        ));
    }
    let base = a.profile.load()?;
    let layout = Layout::of(a.paper_box.into());
    let cfg = squeeze_lift_config_for(&base, &layout, a.box_mass, a.friction);
    let mut env = Env::new(&cfg, 0)?;
    let mut rec = a.record.as_deref().map(SimRecorder::create).transpose()?;
    if let Some(r) = rec.as_mut() {
        r.begin_episode(&env, 0)?;
    }
    let out = run_squeeze_lift_for(&mut env, &layout, a.seconds, |e, act| {
        if let Some(r) = rec.as_mut() {
            r.record_step(e, act)?;
        }
        Ok(())
    })?;
    if let Some(r) = rec {
        r.finish()?;
    }
    emit(a.json, &out, pretty)
}
