//! `calm collect-current` and `calm import-rtde-csv`: paired current recordings.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde_json::json;

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::{emit, pretty};
use super::route::teachers;
use crate::actuator::{drive_gains, Effects};
use crate::collect::{collect, free_space, import::import_rtde, Excitation};
use crate::record::paired::{PairedInfo, PairedWriter};
use crate::robot::ModelName;
use crate::router::{command_streams, RouteJob};
use crate::twin::Twin;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum HardwareKind {
    /// The hardware twin: the simulator plus the effects of --effects.
    Twin,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq)]
pub enum ExcitationKind {
    /// Random flange waypoints, slow and fast segments, pauses and long holds ([collect]).
    #[value(alias = "random-waypoints")]
    Random,
    /// A Fourier series per joint about the home pose (10 s period, 5 harmonics, within the
    /// speed limits and above the table): the excitation of dynamic identification.
    Fourier,
    /// Slow constant-velocity sweeps, one joint at a time, 0.01–0.8 rad/s: friction curves.
    FrictionSweeps,
    /// The routed teachers' commanded joint streams (the task's own motions), replayed in free
    /// space through the nominal simulator and the hardware.
    Task,
}

#[derive(Debug, Args)]
pub struct CollectArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// The hardware to pair with the nominal simulator.
    #[arg(long, value_enum, default_value = "twin")]
    pub hardware: HardwareKind,
    /// Effects file of the twin (docs/CONTRACT.md §5); default: none (the twin equals the simulator).
    #[arg(long)]
    pub effects: Option<PathBuf>,
    /// Minutes of data to record (at 120 Hz).
    #[arg(long, default_value_t = 1.0)]
    pub minutes: f64,
    /// Seed of the trajectory (and of the routed episodes with --excitation task) and of the
    /// twin's noise. Seeds 9000–9999 are reserved for the mapper test set (docs/MAPPER.md).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// What commands the arm: random waypoints, the task's routed teachers, a Fourier series or
    /// friction sweeps.
    #[arg(long, value_enum, default_value = "random")]
    pub excitation: ExcitationKind,
    /// With --excitation task: the reposition, grasp and lift teacher folders (`scripted` for a
    /// stage's scripted controller). Default: the shipped models/teacher-*.
    #[arg(long, num_args = 3, value_names = ["R", "G", "L"])]
    pub teachers: Option<Vec<String>>,
    /// With --excitation task: routed episodes to record (default: one per 8 s of data; they
    /// are cycled if the recording outlasts them).
    #[arg(long)]
    pub task_episodes: Option<usize>,
    /// Output paired MCAP file (written atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// UR record.py CSV (space separated, with a header).
    pub file: PathBuf,
    /// The arm that recorded it: ur3e, ur7e or ur10e (ur5e is accepted as ur7e, the same arm
    /// with a 7.5 kg payload rating).
    #[arg(long)]
    pub model: String,
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Output paired MCAP file.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn run_collect(a: CollectArgs) -> Result<()> {
    if !(a.minutes > 0.0) || !a.minutes.is_finite() {
        return Err(CalmError::arg("--minutes", "must be a positive number"));
    }
    let cfg = a.profile.load()?;
    let effects = match &a.effects {
        Some(p) => Effects::load(p)?,
        None => Effects::none(),
    };
    let effects_toml = match &a.effects {
        Some(p) => {
            std::fs::read_to_string(p).map_err(|e| CalmError::io(p.display().to_string(), e))?
        }
        None => String::new(),
    };
    let HardwareKind::Twin = a.hardware;
    let seconds = a.minutes * 60.0;
    let excitation = match a.excitation {
        ExcitationKind::Random => Excitation::Random,
        ExcitationKind::Fourier => Excitation::Fourier,
        ExcitationKind::FrictionSweeps => Excitation::FrictionSweeps,
        ExcitationKind::Task => {
            let episodes = a
                .task_episodes
                .unwrap_or((seconds / 8.0).ceil() as usize)
                .max(1);
            let ([mut r, mut g, mut l], specs) = teachers(a.teachers.as_deref(), &cfg)?;
            eprintln!(
                "task excitation: routing {episodes} episodes (seed {}) with teachers {} | {} | {}",
                a.seed, specs[0], specs[1], specs[2]
            );
            let bar = progress(episodes as u64, "route (task excitation)");
            let job = RouteJob {
                cfg: &cfg,
                episodes,
                num_envs: 32.min(episodes),
                seed: a.seed,
                threads: 0,
                twin: None,
            };
            let streams = command_streams(job, [&mut *r, &mut *g, &mut *l], |n| {
                bar.set_position(n as u64)
            })?;
            bar.finish_and_clear();
            Excitation::Streams(streams)
        }
    };
    let mut twin = Twin::new(&free_space(&cfg), effects, a.seed)?;
    let info = PairedInfo {
        model: cfg.robot.model.as_str().into(),
        hardware: "twin".into(),
        rate_hz: cfg.sim.physics_hz,
        k_drive: drive_gains(cfg.robot.model),
        effects_toml,
        seed: a.seed,
        excitation: excitation.name().into(),
        source: a
            .effects
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<none>".into()),
    };
    let mut w = PairedWriter::create(&a.out, &info)?;
    let bar = progress(seconds.round() as u64, "collect-current (s of data)");
    let summary = collect(&cfg, &mut twin, seconds, a.seed, &excitation, &mut w, |n| {
        bar.inc(n / 120)
    })?;
    bar.finish_and_clear();
    let path = w.finish()?;
    let mut v = serde_json::to_value(&summary)?;
    v["out"] = json!(path.display().to_string());
    v["effects"] = json!(info.source);
    emit(a.json, &v, pretty)
}

pub fn run_import(a: ImportArgs) -> Result<()> {
    let model: ModelName = a.model.parse()?;
    let cfg = a.profile.load()?;
    let start = std::time::Instant::now();
    let (n, from_target) = import_rtde(&a.file, model, &cfg, &a.out)?;
    let v = json!({"samples": n, "seconds": n as f64 / cfg.sim.physics_hz, "model": model.as_str(),
                   "command_source": if from_target { "target_q/target_qd" } else { "actual_q/actual_qd" },
                   "out": a.out.display().to_string(), "wall_s": start.elapsed().as_secs_f64()});
    emit(a.json, &v, pretty)
}
