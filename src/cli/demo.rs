//! `calm demo`.

use std::path::PathBuf;

use clap::Args;

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use crate::demo::{run_demo, DemoJob};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Episodes to deploy (each up to the episode time limit, in real time).
    #[arg(long, default_value_t = 3)]
    pub episodes: usize,
    /// Seed of the first twin episode (its box and start pose; episode k is seed + k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: demo.mcap, report.md, box_height.png, currents.png, stage.png, summary.json.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// The student folder [default: models/student-quick, the shipped one].
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Effects file of the twin [default: configs/effects/ur7e-default.toml].
    #[arg(long)]
    pub effects: Option<PathBuf>,
    /// Mapper of the simulator replay's mapped current [default: the student's own].
    #[arg(long)]
    pub mapper: Option<PathBuf>,
    /// Episode time limit (s) [default: the config's safety.episode_seconds].
    #[arg(long)]
    pub seconds: Option<f64>,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: DemoArgs) -> Result<()> {
    if a.episodes == 0 {
        return Err(CalmError::arg("--episodes", "must be ≥ 1"));
    }
    let cfg = a.profile.load()?;
    let seconds = a.seconds.unwrap_or(cfg.safety.episode_seconds);
    if !(seconds > 0.0 && seconds.is_finite()) {
        return Err(CalmError::arg("--seconds", "must be positive"));
    }
    let (effects_path, effects) = super::eval::twin_effects(a.effects.as_deref())?;
    let policy = a
        .policy
        .clone()
        .unwrap_or_else(super::deploy::default_policy);
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    eprintln!(
        "demo: the twin ({}) served on 127.0.0.1, student {} deployed over RTDE for {} episodes \
         (seed {}), report in {}",
        effects_path.display(),
        policy.display(),
        a.episodes,
        a.seed,
        a.out.display()
    );
    let job = DemoJob {
        cfg: &cfg,
        effects,
        effects_name: effects_path.display().to_string(),
        policy,
        mapper: a.mapper.clone(),
        episodes: a.episodes,
        seed: a.seed,
        seconds,
        out: a.out.clone(),
        command,
    };
    let bar = progress(a.episodes as u64, "demo");
    let s = run_demo(&job, |k, o| {
        bar.set_position(k as u64);
        bar.println(super::deploy::episode_line(k, o));
    })?;
    bar.finish_and_clear();
    emit(a.json, &s, |s| {
        format!(
            "demo: {}/{} episodes lifted the box on the twin over RTDE | current MAE mapped {:.3} A, \
             nominal {:.3} A | {:.0} s | report {} | Foxglove: {}",
            s.successes,
            s.episodes,
            s.current_mae_mapped,
            s.current_mae_nominal,
            s.wall_seconds,
            s.report,
            s.mcap
        )
    })
}
