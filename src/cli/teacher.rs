//! `calm train-teacher` and `calm eval-teacher`.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use crate::task::teacher::stage_label as stage_name;
use crate::task::{evaluate, EvalJob, Handoff, ScriptedTeacher, Stage, TeacherPolicy};

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum StageArg {
    Reposition,
    Grasp,
    Lift,
}

impl From<StageArg> for Stage {
    fn from(s: StageArg) -> Stage {
        match s {
            StageArg::Reposition => Stage::Reposition,
            StageArg::Grasp => Stage::Grasp,
            StageArg::Lift => Stage::Lift,
        }
    }
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    #[arg(long, value_enum)]
    pub stage: StageArg,
    /// A teacher folder (from train-teacher), or `scripted` for the stage's scripted controller.
    /// Default: models/teacher-<stage>.
    #[arg(long)]
    pub policy: Option<String>,
    #[arg(long, default_value_t = 1000)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start states for grasp/lift (a handoff buffer of the previous stage). Default: the
    /// buffer stored in the teacher folder (resets.json), for `scripted` required.
    #[arg(long)]
    pub resets: Option<PathBuf>,
    /// Store the successful terminal states here (the next stage's handoff buffer).
    #[arg(long)]
    pub save_handoff: Option<PathBuf>,
    /// Parallel environments.
    #[arg(long, default_value_t = 32)]
    pub envs: usize,
    /// Simulation threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

/// The reset buffer for `stage`: `--resets`, else the teacher folder's resets.json.
pub fn load_resets(
    stage: Stage,
    explicit: Option<&Path>,
    folder: Option<&Path>,
) -> Result<Vec<crate::sim::SimSnapshot>> {
    if stage == Stage::Reposition {
        if explicit.is_some() {
            return Err(CalmError::arg(
                "--resets",
                "the reposition stage starts from drawn scenes; --resets is for grasp and lift",
            ));
        }
        return Ok(vec![]);
    }
    let path = match (explicit, folder) {
        (Some(p), _) => p.to_path_buf(),
        (None, Some(f)) if f.join("resets.json").exists() => f.join("resets.json"),
        _ => return Err(CalmError::arg("--resets", format!("the {} stage starts from the previous stage's successful terminal states: give a handoff buffer (eval-teacher --save-handoff FILE)", stage_name(stage)))),
    };
    Ok(Handoff::load(&path, stage)?.states)
}

pub fn eval(a: EvalArgs) -> Result<()> {
    let cfg = a.profile.load()?;
    let stage: Stage = a.stage.into();
    if a.episodes == 0 || a.envs == 0 {
        return Err(CalmError::arg("--episodes/--envs", "must be ≥ 1"));
    }
    let spec = a
        .policy
        .clone()
        .unwrap_or_else(|| format!("models/teacher-{}", stage_name(stage)));
    let (mut policy, folder): (Box<dyn TeacherPolicy>, Option<PathBuf>) = if spec == "scripted" {
        (
            Box::new(ScriptedTeacher {
                stage,
                cfg: cfg.clone(),
            }),
            None,
        )
    } else {
        let dir = PathBuf::from(&spec);
        (
            Box::new(crate::task::teacher::load_teacher(&dir, stage)?),
            Some(dir),
        )
    };
    let resets = load_resets(stage, a.resets.as_deref(), folder.as_deref())?;
    let bar = progress(a.episodes as u64, &format!("eval {}", stage_name(stage)));
    let job = EvalJob {
        cfg: &cfg,
        stage,
        episodes: a.episodes,
        num_envs: a.envs,
        seed: a.seed,
        threads: a.threads,
        resets,
        keep_terminal: a.save_handoff.is_some(),
    };
    let (report, terminal) = evaluate(job, policy.as_mut(), |k| bar.set_position(k as u64))?;
    bar.finish_and_clear();
    if let Some(p) = &a.save_handoff {
        let n = terminal.len();
        Handoff {
            format: crate::task::HANDOFF_FORMAT.into(),
            stage,
            policy: report.policy.clone(),
            states: terminal,
        }
        .save(p)?;
        eprintln!("stored {n} successful terminal states in {}", p.display());
    }
    emit(a.json, &report, |r| {
        format!(
            "{} {}: {}/{} successes ({:.1} %), failures {:?}",
            stage_name(stage),
            r.policy,
            r.successes,
            r.episodes,
            100.0 * r.success_rate,
            r.failures
        )
    })
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    #[arg(long, value_enum)]
    pub stage: StageArg,
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Output teacher folder (checkpoint/ holds the resumable state). Default: runs/teacher-<stage>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Start states for grasp/lift: the previous stage's handoff buffer
    /// (`eval-teacher --stage reposition --save-handoff FILE`).
    #[arg(long)]
    pub resets: Option<PathBuf>,
    /// Continue from OUT/checkpoint after a kill or a spent time budget.
    #[arg(long)]
    pub resume: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Override the profile's PPO iteration count.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Override the profile's number of parallel environments.
    #[arg(long)]
    pub envs: Option<usize>,
    /// Override the episodes of the final evaluation.
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Stop after this many minutes (checkpointed; --resume continues).
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Simulation threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[arg(long)]
    pub json: bool,
}

pub fn train(a: TrainArgs) -> Result<()> {
    let mut cfg = a.profile.load()?;
    let stage: Stage = a.stage.into();
    if let Some(n) = a.iterations {
        cfg.teacher.iterations = n;
    }
    if let Some(n) = a.envs {
        if n == 0 {
            return Err(CalmError::arg("--envs", "must be ≥ 1"));
        }
        cfg.ppo.num_envs = n;
    }
    if let Some(n) = a.eval_episodes {
        if n == 0 {
            return Err(CalmError::arg("--eval-episodes", "must be ≥ 1"));
        }
        cfg.teacher.eval_episodes = n;
    }
    if let Some(m) = a.max_minutes {
        if !(m > 0.0 && m.is_finite()) {
            return Err(CalmError::arg("--max-minutes", "must be a positive number"));
        }
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/teacher-{}", stage_name(stage))));
    // A resumed grasp/lift run reuses the resets it was started with.
    let folder = (a.resume && a.resets.is_none()).then_some(out.as_path());
    let resets = load_resets(stage, a.resets.as_deref(), folder)?;
    let job = crate::task::teacher::TeacherJob {
        cfg: cfg.clone(),
        stage,
        out: out.clone(),
        seed: a.seed,
        resets,
        resume: a.resume,
        threads: a.threads,
        max_minutes: a.max_minutes,
    };
    let bar = progress(
        cfg.teacher.iterations as u64,
        &format!("train {}", stage_name(stage)),
    );
    let outcome = crate::task::teacher::train_teacher(
        &job,
        |st| {
            bar.set_position(st.iteration as u64);
            if st.success_rate.is_finite() {
                bar.set_message(format!(
                    "train {} success {:.2} return {:.1}",
                    stage_name(stage),
                    st.success_rate,
                    st.mean_return
                ));
            }
        },
        |m| {
            if bar.is_hidden() {
                eprintln!("{m}")
            } else {
                bar.println(m)
            }
        },
    )?;
    bar.finish_and_clear();
    emit(a.json, &outcome, |o| match &o.eval {
        Some(e) => format!(
            "{}: {} iterations, evaluation {}/{} ({:.1} %) → {}",
            stage_name(stage),
            o.iterations,
            e.successes,
            e.episodes,
            100.0 * e.success_rate,
            out.display()
        ),
        None => format!(
            "{}: stopped at iteration {} of {} (resume with --resume) → {}",
            stage_name(stage),
            o.iterations,
            cfg.teacher.iterations,
            out.display()
        ),
    })
}
