//! `calm collect-demos`: routed demonstrations for the student.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::common::{progress, BatchArgs, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use super::route::teachers;
use crate::demos::{collect_demos, CurrentMode, DemoJob, DemoSettings};

/// The shipped mapper of the mapped current: the quick Transformer on the default twin.
pub const DEFAULT_MAPPER: &str = "models/mapper-ur7e-default-quick/transformer";

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum CurrentArg {
    /// The current mapper's prediction (the method).
    Mapped,
    /// τ^sim / k_drive (ablation).
    Nominal,
    /// Raw τ^sim (ablation).
    Effort,
}

impl From<CurrentArg> for CurrentMode {
    fn from(c: CurrentArg) -> Self {
        match c {
            CurrentArg::Mapped => CurrentMode::Mapped,
            CurrentArg::Nominal => CurrentMode::Nominal,
            CurrentArg::Effort => CurrentMode::Effort,
        }
    }
}

#[derive(Debug, Args)]
pub struct CollectDemosArgs {
    /// Successful episodes to keep. Default: the profile's demos.episodes.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Output folder (an existing set made with the same settings is continued). Default:
    /// runs/demos.
    #[arg(long, default_value = "runs/demos")]
    pub out: PathBuf,
    /// The current channel of o^D.
    #[arg(long, value_enum, default_value = "mapped")]
    pub current: CurrentArg,
    /// Mapper folder for the mapped current. Default: the shipped quick Transformer.
    #[arg(long)]
    pub mapper: Option<PathBuf>,
    /// The reposition, grasp and lift teacher folders (`scripted` for a scripted controller).
    /// Default: the shipped models/teacher-{reposition,grasp,lift}.
    #[arg(long, num_args = 3, value_names = ["R", "G", "L"])]
    pub teachers: Option<Vec<String>>,
    #[command(flatten)]
    pub batch: BatchArgs,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

pub fn collect(a: CollectDemosArgs) -> Result<()> {
    let cfg = a.profile.load()?;
    let episodes = a.episodes.unwrap_or(cfg.demos.episodes);
    if episodes == 0 || a.batch.envs == 0 {
        return Err(CalmError::arg("--episodes/--envs", "must be ≥ 1"));
    }
    let ([mut r, mut g, mut l], specs) = teachers(a.teachers.as_deref(), &cfg)?;
    let current: CurrentMode = a.current.into();
    let mapper = (current == CurrentMode::Mapped).then(|| {
        a.mapper
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_MAPPER))
    });
    eprintln!(
        "collect-demos: {episodes} successful episodes into {} | teachers {} {} {} | current {}{} | profile {} | seed {}",
        a.out.display(),
        specs[0],
        specs[1],
        specs[2],
        current.name(),
        mapper
            .as_ref()
            .map(|m| format!(" ({})", m.display()))
            .unwrap_or_default(),
        cfg.profile,
        a.batch.seed
    );
    let job = DemoJob {
        cfg: &cfg,
        out: a.out.clone(),
        episodes,
        settings: DemoSettings {
            current,
            mapper: mapper.as_ref().map(|m| m.display().to_string()),
            teachers: [specs[0].clone(), specs[1].clone(), specs[2].clone()],
            profile: cfg.profile.clone(),
            seed: a.batch.seed,
            pose_latency_steps: cfg.demos.pose_latency_steps,
            action_noise: [cfg.demos.action_noise, cfg.demos.action_noise_steps],
        },
        mapper,
        num_envs: a.batch.envs,
        threads: a.batch.threads,
        chunk_episodes: cfg.demos.chunk_episodes,
    };
    let bar = progress(episodes as u64, "collect-demos");
    let summary = collect_demos(&job, [r.as_mut(), g.as_mut(), l.as_mut()], |k, n| {
        bar.set_length(n as u64);
        bar.set_position(k as u64)
    })?;
    bar.finish_and_clear();
    emit(a.json, &summary, |s| {
        format!(
            "{} episodes ({} steps; R/G/L {}/{}/{}) in {} — {} routed episodes judged, {:.1} % kept{}",
            s.episodes,
            s.steps,
            s.stage_steps[0],
            s.stage_steps[1],
            s.stage_steps[2],
            s.out,
            s.routed_episodes,
            100.0 * s.success_rate,
            if s.resumed { " (continued)" } else { "" }
        )
    })
}
