//! `calm dagger`: DAgger rounds for the student.

use std::path::PathBuf;

use clap::Args;

use super::common::{BatchArgs, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use super::route::teachers;
use crate::dagger::{dagger, DaggerJob};

#[derive(Debug, Args)]
pub struct DaggerArgs {
    /// The student to start from (from train-student).
    #[arg(long, default_value = "runs/student")]
    pub student: PathBuf,
    /// The demonstrations it was cloned from.
    #[arg(long, default_value = "runs/demos")]
    pub demos: PathBuf,
    /// Rounds (default: as many as --beta values).
    #[arg(long)]
    pub rounds: Option<usize>,
    /// β per round, comma-separated. Default: the profile's dagger.betas.
    #[arg(long)]
    pub beta: Option<String>,
    /// Output folder: round-K (data) and student-K (students); the last is the result.
    #[arg(long, default_value = "runs/dagger")]
    pub out: PathBuf,
    /// Mixed-control episodes per round. Default: the profile's.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Training epochs per round. Default: the profile's dagger.epochs_per_round.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Closed-loop validation episodes per round's student (0: the last round is the result).
    /// Default: the profile's dagger.select_episodes.
    #[arg(long)]
    pub select_episodes: Option<usize>,
    /// Run the rounds and the selection on the simulator plus these actuator effects (e.g. the
    /// `effects.toml` of `calm gap diagnose`), the student observing that plant's measured
    /// current: fine-tuning toward the hardware the effects describe.
    #[arg(long)]
    pub effects: Option<PathBuf>,
    /// An earlier DAgger output folder whose round-K data is aggregated too (fine-tuning a
    /// student of that run into a new --out).
    #[arg(long)]
    pub prior_rounds: Option<PathBuf>,
    /// Teacher folders (reposition grasp lift) that label the rounds [default: the shipped ones].
    #[arg(long, num_args = 3)]
    pub teachers: Option<Vec<String>>,
    #[command(flatten)]
    pub batch: BatchArgs,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

/// The complete round folders of an earlier DAgger output folder (none when not given).
pub fn prior_rounds(dir: Option<&std::path::Path>) -> Result<Vec<PathBuf>> {
    Ok(dir
        .map(crate::dagger::round_folders)
        .transpose()?
        .unwrap_or_default())
}

pub fn run(a: DaggerArgs) -> Result<()> {
    let cfg = a.profile.load()?;
    let betas: Vec<f64> = match &a.beta {
        Some(t) => t
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| CalmError::arg("--beta", format!("'{v}' is not a number")))
            })
            .collect::<Result<_>>()?,
        None => cfg.dagger.betas.clone(),
    };
    if let Some(r) = a.rounds {
        if r != betas.len() {
            return Err(CalmError::arg(
                "--rounds",
                format!("{r} rounds need {r} --beta values, got {}", betas.len()),
            ));
        }
    }
    let ([mut r, mut g, mut l], _) = teachers(a.teachers.as_deref(), &cfg)?;
    let effects = match &a.effects {
        Some(p) => Some((p.clone(), crate::actuator::Effects::load(p)?)),
        None => None,
    };
    eprintln!(
        "dagger: student {} | demos {} | β {:?} | {} episodes per round | on {} | out {}",
        a.student.display(),
        a.demos.display(),
        betas,
        a.episodes.unwrap_or(cfg.dagger.episodes_per_round),
        effects.as_ref().map_or_else(
            || "the nominal simulator".to_string(),
            |(p, _)| format!("the simulator plus the effects of {}", p.display())
        ),
        a.out.display()
    );
    let job = DaggerJob {
        cfg: &cfg,
        demos: a.demos.clone(),
        student: a.student.clone(),
        out: a.out.clone(),
        betas,
        episodes_per_round: a.episodes.unwrap_or(cfg.dagger.episodes_per_round),
        epochs_per_round: a.epochs.unwrap_or(cfg.dagger.epochs_per_round).max(1),
        select_episodes: a.select_episodes.unwrap_or(cfg.dagger.select_episodes),
        seed: a.batch.seed,
        num_envs: a.batch.envs,
        threads: a.batch.threads,
        twin: effects
            .as_ref()
            .map(|(p, fx)| (fx, p.display().to_string())),
        prior_rounds: prior_rounds(a.prior_rounds.as_deref())?,
    };
    let s = dagger(&job, [r.as_mut(), g.as_mut(), l.as_mut()], |m| {
        eprintln!("{m}")
    })?;
    emit(a.json, &s, |s| {
        format!(
            "dagger: {} rounds → {} (last round: {})",
            s.rounds.len(),
            s.student,
            s.last_student
        )
    })
}
