//! `calm route`: the routed teachers over full episodes (the paper's Fig. 6a).

use std::path::PathBuf;

use clap::Args;

use super::common::{progress, BatchArgs, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use crate::router::{route_keeping, RouteJob};
use crate::task::teacher::{load_teacher, stage_label};
use crate::task::{ScriptedTeacher, Stage, TeacherPolicy};

#[derive(Debug, Args)]
pub struct RouteArgs {
    /// The reposition, grasp and lift teacher folders (`scripted` for a stage's scripted
    /// controller). Default: the shipped models/teacher-{reposition,grasp,lift}.
    #[arg(long, num_args = 3, value_names = ["R", "G", "L"])]
    pub teachers: Option<Vec<String>>,
    #[arg(long, default_value_t = 1000)]
    pub episodes: usize,
    #[command(flatten)]
    pub batch: BatchArgs,
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Plot routed success over the box's start position (one panel per box) into this PNG.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Store the states at which the router handed the lift to its teacher, each with its
    /// episode since the drawn scene (a lift handoff buffer of the router's own hand-overs, for
    /// `train-teacher --stage lift --resets FILE` with `task.warm_lift_starts`).
    #[arg(long)]
    pub save_handoff: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// One line per box family: successes and unintended-contact episodes.
pub fn per_box_line(
    per_box: &std::collections::BTreeMap<String, crate::task::BoxCounts>,
) -> String {
    per_box
        .iter()
        .map(|(name, c)| {
            format!(
                "{name} {}/{} ({:.1} %, unintended contact in {})",
                c.successes,
                c.episodes,
                100.0 * c.success_rate,
                c.unintended_contact_episodes
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// A teacher for `stage`: a folder, or `scripted` for the stage's scripted controller.
pub fn teacher(
    spec: &str,
    stage: Stage,
    cfg: &crate::config::Config,
) -> Result<Box<dyn TeacherPolicy>> {
    Ok(if spec == "scripted" {
        Box::new(ScriptedTeacher::new(stage, cfg))
    } else {
        Box::new(load_teacher(&PathBuf::from(spec), stage)?)
    })
}

/// The reposition, grasp and lift teachers.
pub type Teachers = [Box<dyn TeacherPolicy>; 3];

/// The three teachers: the given folders (or `scripted`), else the shipped
/// models/teacher-{reposition,grasp,lift}; returns them with their names.
pub fn teachers(
    given: Option<&[String]>,
    cfg: &crate::config::Config,
) -> Result<(Teachers, [String; 3])> {
    let specs: [String; 3] = match given {
        Some(g) => [g[0].clone(), g[1].clone(), g[2].clone()],
        None => Stage::ALL.map(|s| format!("models/teacher-{}", stage_label(s))),
    };
    let [r, g, l] = [0, 1, 2].map(|k| teacher(&specs[k], Stage::ALL[k], cfg));
    Ok(([r?, g?, l?], specs))
}

pub fn run(a: RouteArgs) -> Result<()> {
    if a.episodes == 0 || a.batch.envs == 0 {
        return Err(CalmError::arg("--episodes/--envs", "must be ≥ 1"));
    }
    let cfg = a.profile.load()?;
    let ([mut r, mut g, mut l], specs) = teachers(a.teachers.as_deref(), &cfg)?;
    eprintln!(
        "routing {} episodes with teachers {} | {} | {}",
        a.episodes, specs[0], specs[1], specs[2]
    );
    let bar = progress(a.episodes as u64, "route");
    let job = RouteJob {
        cfg: &cfg,
        episodes: a.episodes,
        num_envs: a.batch.envs,
        seed: a.batch.seed,
        threads: a.batch.threads,
        twin: None,
    };
    let keep = a.save_handoff.as_ref().map(|_| Stage::Lift);
    let (report, handed) = route_keeping(job, [r.as_mut(), g.as_mut(), l.as_mut()], keep, |k| {
        bar.set_position(k as u64)
    })?;
    bar.finish_and_clear();
    if let Some(p) = &a.save_handoff {
        if handed.is_empty() {
            return Err(CalmError::arg(
                "--save-handoff",
                "the router handed no episode to the lift teacher: no states to store",
            ));
        }
        let n = handed.len();
        crate::task::Handoff {
            format: crate::task::HANDOFF_FORMAT.into(),
            stage: Stage::Grasp,
            policy: format!("routed: {} | {}", specs[0], specs[1]),
            states: crate::task::handoff_states(&cfg, Stage::Grasp, handed),
        }
        .save(p)?;
        eprintln!(
            "stored {n} hand-overs to the lift teacher in {}",
            p.display()
        );
    }
    if let Some(p) = &a.map {
        report.plot_success_map(p, "routed teachers")?;
        eprintln!("success map: {}", p.display());
    }
    emit(a.json, &report, |r| {
        format!(
            "routed: {}/{} successes ({:.1} %, 95 % {:.1}–{:.1}); reached R {:.1} % G {:.1} % \
             L {:.1} %; {:.2} switches per episode; failures {:?}; {}; {}",
            r.successes,
            r.episodes,
            100.0 * r.success_rate,
            100.0 * r.success_ci95[0],
            100.0 * r.success_ci95[1],
            100.0 * r.reached.reposition,
            100.0 * r.reached.grasp,
            100.0 * r.reached.lift,
            r.switches_per_episode,
            r.failures,
            per_box_line(&r.per_box),
            r.per_box_stages
                .iter()
                .map(|(name, b)| format!(
                    "{name} reached R {:.1} % G {:.1} % L {:.1} %",
                    100.0 * b.reached.reposition,
                    100.0 * b.reached.grasp,
                    100.0 * b.reached.lift
                ))
                .collect::<Vec<_>>()
                .join("; ")
        )
    })
}
