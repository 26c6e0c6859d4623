//! `calm train-student`: behaviour cloning of the routed teachers into the GRU student.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use crate::demos::DemoSet;
use crate::student::{
    save_student, train_student, StudentArch, StudentJob, StudentOutcome, StudentSpec,
    STUDENT_FORMAT,
};
use crate::task::{HISTORY_K, OBS_D};

#[derive(Debug, Args)]
pub struct TrainStudentArgs {
    /// The demonstration set (from collect-demos).
    #[arg(long, default_value = "runs/demos")]
    pub demos: PathBuf,
    /// Train without the stage head (the action-only ablation).
    #[arg(long)]
    pub no_stage_head: bool,
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Output student folder (checkpoint/ holds the resumable state).
    #[arg(long, default_value = "runs/student")]
    pub out: PathBuf,
    /// Continue from OUT/checkpoint after a kill.
    #[arg(long)]
    pub resume: bool,
    /// Override the profile's epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Metrics<'a> {
    demos: String,
    profile: &'a str,
    seed: u64,
    stage_head: bool,
    training: &'a StudentOutcome,
    wall_seconds: f64,
}

pub fn train(a: TrainStudentArgs) -> Result<()> {
    let mut cfg = a.profile.load()?;
    if let Some(e) = a.epochs {
        if e == 0 {
            return Err(CalmError::arg("--epochs", "must be ≥ 1"));
        }
        cfg.student.epochs = e;
    }
    let t0 = std::time::Instant::now();
    let set = DemoSet::load(&a.demos)?;
    let s = &cfg.student;
    let arch = StudentArch::from_section(s);
    eprintln!(
        "train-student: {} episodes ({} steps, current {}) from {} | profile {} | stage head {}",
        set.episodes.len(),
        set.manifest.steps,
        set.manifest.settings.current.name(),
        a.demos.display(),
        cfg.profile,
        !a.no_stage_head
    );
    let job = StudentJob {
        set: &set,
        arch: arch.clone(),
        cfg: s,
        stage_head: !a.no_stage_head,
        seed: a.seed,
        checkpoint: a.out.join("checkpoint"),
        resume: a.resume,
        init_weights: None,
    };
    let bar = progress(0, "train-student");
    let mut last = 0;
    let (net, outcome) = train_student(job, |epoch, done, total, loss| {
        if epoch != last {
            last = epoch;
            bar.set_length(total as u64);
        }
        bar.set_position(done as u64);
        bar.set_message(format!("epoch {epoch} loss {loss:.4}"));
    })?;
    bar.finish_and_clear();
    let spec = StudentSpec {
        format: STUDENT_FORMAT.into(),
        arch,
        stage_head: !a.no_stage_head,
        history: HISTORY_K,
        obs_dim: OBS_D,
        current: set.manifest.settings.current,
        mapper: set.manifest.settings.mapper.clone(),
        obs_mean: set.manifest.obs_mean.clone(),
        obs_std: set.manifest.obs_std.clone(),
        demos: a.demos.display().to_string(),
    };
    let metrics = Metrics {
        demos: a.demos.display().to_string(),
        profile: &cfg.profile,
        seed: a.seed,
        stage_head: !a.no_stage_head,
        training: &outcome,
        wall_seconds: t0.elapsed().as_secs_f64(),
    };
    save_student(&a.out, &net, &spec, &metrics)?;
    if outcome.curve.len() >= 2 {
        let t: Vec<f64> = outcome.curve.iter().map(|c| c.epoch as f64).collect();
        let col =
            |f: fn(&crate::student::EpochRecord) -> f64| outcome.curve.iter().map(f).collect();
        let panels = vec![
            (
                "loss".to_string(),
                vec![
                    ("train".to_string(), col(|c| c.train_loss)),
                    ("held-out".to_string(), col(|c| c.heldout_loss)),
                ],
            ),
            (
                "held-out action MSE and stage accuracy".to_string(),
                vec![
                    ("action MSE".to_string(), col(|c| c.heldout_action_mse)),
                    (
                        "stage accuracy".to_string(),
                        col(|c| c.heldout_stage_accuracy),
                    ),
                ],
            ),
        ];
        crate::report::line_panels_x(
            &a.out.join("learning_curve.png"),
            "Student behaviour cloning",
            "epoch",
            &t,
            &panels,
            "",
        )?;
    }
    let best = outcome
        .curve
        .iter()
        .find(|c| c.epoch == outcome.best_epoch)
        .cloned();
    emit(
        a.json,
        &serde_json::json!({"out": a.out.display().to_string(), "training": outcome}),
        |_| {
            format!(
            "student → {} (best epoch {}: held-out loss {:.4}, action MSE {:.4}, stage accuracy {:.3})",
            a.out.display(),
            outcome.best_epoch,
            outcome.best_heldout_loss,
            best.as_ref().map(|b| b.heldout_action_mse).unwrap_or(f64::NAN),
            best.as_ref().map(|b| b.heldout_stage_accuracy).unwrap_or(f64::NAN)
        )
        },
    )
}
