//! `calm pipeline`.

use std::path::PathBuf;

use clap::Args;

use super::error::{CalmError, Result};
use super::output::emit;
use crate::pipeline::{run_pipeline, PipelineJob, Plan, Progress, TeacherSource};

/// The pipeline's DAgger schedule: the first six rounds of the shipped student's 15-round
/// schedule (`models/student-quick` is its round 5, the best of rounds 1–9). Six rounds keep
/// the quick pipeline inside one sitting on 2 cores; `--beta` gives the whole schedule.
pub const PIPELINE_BETAS: &str = "0.5,0.3,0.1,0.1,0.05,0";

#[derive(Debug, Args)]
pub struct PipelineArgs {
    /// Built-in profile of every step: quick (2-core CPU) or paper.
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// Output folder [default: runs/pipeline-PROFILE].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Train the three teachers (about 2 min each in the quick profile here) instead of reusing
    /// the shipped models/teacher-*.
    #[arg(long)]
    pub train_teachers: bool,
    /// Effects file of the hardware twin [default: configs/effects/ur7e-default.toml].
    #[arg(long)]
    pub effects: Option<PathBuf>,
    /// β per DAgger round (the number of rounds is the number of values).
    #[arg(long, default_value = PIPELINE_BETAS)]
    pub beta: String,
    /// Mixed-control episodes and training epochs per DAgger round.
    #[arg(long, default_value_t = 200)]
    pub dagger_episodes: usize,
    #[arg(long, default_value_t = 6)]
    pub dagger_epochs: usize,
    /// Seed of the training steps (the evaluations use their documented seeds).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

fn hms(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

pub fn run(a: PipelineArgs) -> Result<()> {
    if !["quick", "paper"].contains(&a.profile.as_str()) {
        return Err(CalmError::arg("--profile", "quick or paper"));
    }
    // Checked before the first step runs.
    crate::config::Config::profile(&a.profile)?;
    let effects = a
        .effects
        .clone()
        .unwrap_or_else(|| PathBuf::from(super::eval::DEFAULT_TWIN_EFFECTS));
    crate::actuator::Effects::load(&effects)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/pipeline-{}", a.profile)));
    let exe = std::env::current_exe().map_err(|e| CalmError::io("the running calm binary", e))?;
    let job = PipelineJob {
        plan: Plan {
            out: &out,
            profile: &a.profile,
            teachers: if a.train_teachers {
                TeacherSource::Train
            } else {
                TeacherSource::Reuse
            },
            effects: &effects,
            seed: a.seed,
            betas: &a.beta,
            dagger_episodes: a.dagger_episodes,
            dagger_epochs: a.dagger_epochs,
        },
        exe,
    };
    eprintln!(
        "pipeline: profile {} | out {} | teachers {} | twin {}",
        a.profile,
        out.display(),
        if a.train_teachers {
            "trained"
        } else {
            "shipped (reused)"
        },
        effects.display()
    );
    let s = run_pipeline(&job, |p| match p {
        Progress::Start {
            index,
            total,
            name,
            estimate_s,
            remaining_s,
        } => eprintln!(
            "[{}/{total}] {name}: running (expected {}, all remaining {})",
            index + 1,
            hms(estimate_s),
            hms(remaining_s)
        ),
        Progress::Finished {
            index,
            total,
            record,
            elapsed_s,
            remaining_s,
        } => eprintln!(
            "[{}/{total}] {}: {} in {} | elapsed {} | remaining ≈ {}",
            index + 1,
            record.name,
            record.status,
            hms(record.seconds),
            hms(elapsed_s),
            hms(remaining_s)
        ),
    })?;
    emit(a.json, &s, |s| {
        format!(
            "pipeline: {} steps in {} → {}",
            s.steps.len(),
            hms(s.wall_s),
            s.report
        )
    })
}
