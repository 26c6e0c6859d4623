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
    /// Plot success over the box's start position (one panel per box) into this PNG.
    #[arg(long)]
    pub map: Option<PathBuf>,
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

/// With `task.warm_lift_starts`, a note on stderr when lift starts lack the episode history to
/// replay.
fn warn_cold_lift(cfg: &crate::config::Config, stage: Stage, states: &[crate::sim::SimSnapshot]) {
    if stage != Stage::Lift || !crate::task::replays_starts(cfg, stage, false) {
        return;
    }
    let cold = states.iter().filter(|s| !s.replays_from_draw()).count();
    if cold > 0 {
        eprintln!(
            "note: task.warm_lift_starts is set, but {cold} of {} lift starts do not carry their episode since the drawn scene (a buffer made by an older version, or from grasp starts without it); those start from a partly or fully cold world",
            states.len()
        );
    }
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
        (Box::new(ScriptedTeacher::new(stage, &cfg)), None)
    } else {
        let dir = PathBuf::from(&spec);
        (
            Box::new(crate::task::teacher::load_teacher(&dir, stage)?),
            Some(dir),
        )
    };
    let resets = load_resets(stage, a.resets.as_deref(), folder.as_deref())?;
    warn_cold_lift(&cfg, stage, &resets);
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
    if let Some(p) = &a.map {
        report.plot_success_map(p)?;
        eprintln!("success map: {}", p.display());
    }
    emit(a.json, &report, |r| {
        format!(
            "{} {}: {}/{} successes ({:.1} %), failures {:?}; {}",
            stage_name(stage),
            r.policy,
            r.successes,
            r.episodes,
            100.0 * r.success_rate,
            r.failures,
            super::route::per_box_line(&r.per_box)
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
    /// (`eval-teacher --stage reposition --save-handoff FILE`, or for a warm lift
    /// `route --save-handoff FILE`). Default: made now from the previous stage's teacher
    /// (--prev-teacher); with `task.warm_lift_starts` the lift's are the router's hand-overs
    /// (the reposition teacher beside that grasp folder, then it).
    #[arg(long)]
    pub resets: Option<PathBuf>,
    /// Without --resets, grasp and lift start from the successful terminal states of this
    /// previous-stage teacher over --handoff-episodes episodes. Default: the more recently
    /// trained of runs/teacher-<previous stage> and the shipped models/teacher-<previous stage>.
    #[arg(long)]
    pub prev_teacher: Option<PathBuf>,
    /// Episodes of the previous-stage teacher that make the default handoff buffer.
    #[arg(long, default_value_t = 1000)]
    pub handoff_episodes: usize,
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

/// The previous-stage teacher a grasp/lift run takes its start states from: `explicit`, else
/// the more recently written of `ROOT/runs/teacher-<prev>` and `ROOT/models/teacher-<prev>`
/// (those with a policy and its state).
pub fn previous_teacher(root: &Path, prev: Stage, explicit: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    let name = format!("teacher-{}", stage_name(prev));
    let written = |d: &Path| {
        std::fs::metadata(d.join("policy.bpk"))
            .and_then(|m| m.modified())
            .ok()
            .filter(|_| d.join(crate::nn::STATE_FILE).exists())
    };
    [root.join("runs").join(&name), root.join("models").join(&name)]
        .into_iter()
        .filter_map(|d| written(&d).map(|t| (t, d)))
        .max_by_key(|(t, _)| *t)
        .map(|(_, d)| d)
        .ok_or_else(|| {
            CalmError::arg(
                "--resets",
                format!("no {name} in runs/ or models/ to make the start states from: give --resets FILE or --prev-teacher DIR"),
            )
        })
}

/// Start states made now from the previous stage's teacher (seed 1, as the shipped teachers'
/// handoffs), with a line saying which teacher.
fn handoff_for(
    cfg: &crate::config::Config,
    stage: Stage,
    prev: Stage,
    a: &TrainArgs,
) -> Result<(Vec<crate::sim::SimSnapshot>, Option<String>)> {
    if a.handoff_episodes == 0 {
        return Err(CalmError::arg("--handoff-episodes", "must be ≥ 1"));
    }
    let dir = previous_teacher(Path::new(""), prev, a.prev_teacher.as_deref())?;
    if crate::task::replays_starts(cfg, stage, false) {
        let (states, from) = routed_lift_starts(cfg, &dir, a)?;
        return Ok((states, Some(from)));
    }
    let prev_resets = load_resets(prev, None, Some(&dir))?;
    let bar = progress(
        a.handoff_episodes as u64,
        &format!("handoff {}", stage_name(prev)),
    );
    let job = crate::task::teacher::HandoffJob {
        cfg,
        stage,
        teacher: &dir,
        prev_resets,
        episodes: a.handoff_episodes,
        seed: 1,
        threads: a.threads,
    };
    let (h, report) =
        crate::task::teacher::handoff_from_teacher(job, |k| bar.set_position(k as u64))?;
    bar.finish_and_clear();
    eprintln!(
        "{} starts from {} successful terminal states of {} ({}/{} episodes, seed 1)",
        stage_name(stage),
        h.states.len(),
        dir.display(),
        report.successes,
        report.episodes
    );
    Ok((h.states, Some(dir.display().to_string())))
}

/// The lift's starts as the router hands them over, for `task.warm_lift_starts`: routed
/// episodes of the reposition teacher beside the grasp folder `grasp_dir` (else the default
/// one) and that grasp teacher, over --handoff-episodes episodes, seed 1, keeping every
/// hand-over to the lift with its history (the scripted lift acts after it).
fn routed_lift_starts(
    cfg: &crate::config::Config,
    grasp_dir: &Path,
    a: &TrainArgs,
) -> Result<(Vec<crate::sim::SimSnapshot>, String)> {
    let beside = grasp_dir.with_file_name("teacher-reposition");
    let rdir = if beside.join("policy.bpk").exists() {
        beside
    } else {
        previous_teacher(Path::new(""), Stage::Reposition, None)?
    };
    let mut r = crate::task::teacher::load_teacher(&rdir, Stage::Reposition)?;
    let mut g = crate::task::teacher::load_teacher(grasp_dir, Stage::Grasp)?;
    let mut l = crate::task::ScriptedTeacher::new(Stage::Lift, cfg);
    let bar = progress(a.handoff_episodes as u64, "routed hand-overs");
    let job = crate::router::RouteJob {
        cfg,
        episodes: a.handoff_episodes,
        num_envs: 32,
        seed: 1,
        threads: a.threads,
        twin: None,
    };
    let (rep, states) =
        crate::router::route_keeping(job, [&mut r, &mut g, &mut l], Some(Stage::Lift), |k| {
            bar.set_position(k as u64)
        })?;
    bar.finish_and_clear();
    if states.is_empty() {
        return Err(CalmError::arg(
            "--prev-teacher",
            format!(
                "routed with {} and {}, no episode reached the lift: no start states",
                rdir.display(),
                grasp_dir.display()
            ),
        ));
    }
    let from = format!("routed: {} | {}", rdir.display(), grasp_dir.display());
    eprintln!(
        "lift starts from {} hand-overs of {} routed episodes ({from}, seed 1, replayed warm)",
        states.len(),
        rep.episodes
    );
    Ok((states, from))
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
    let stored = out.join("resets.json");
    let (resets, resets_from) = match stage.previous() {
        Some(prev) if a.resets.is_none() && !(a.resume && stored.exists()) => {
            handoff_for(&cfg, stage, prev, &a)?
        }
        _ => {
            // Resuming on the stored resets: the earlier run's metrics.json says where they
            // came from.
            let folder = (a.resume && a.resets.is_none()).then_some(out.as_path());
            let from = a.resets.as_ref().map(|p| p.display().to_string());
            (load_resets(stage, a.resets.as_deref(), folder)?, from)
        }
    };
    warn_cold_lift(&cfg, stage, &resets);
    let job = crate::task::teacher::TeacherJob {
        cfg: cfg.clone(),
        stage,
        out: out.clone(),
        seed: a.seed,
        resets,
        resume: a.resume,
        threads: a.threads,
        max_minutes: a.max_minutes,
        resets_from,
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
            "{}: {} iterations, evaluation {}/{} ({:.1} %){} → {}",
            stage_name(stage),
            o.iterations,
            e.successes,
            e.episodes,
            100.0 * e.success_rate,
            o.curve_end
                .as_ref()
                .map(|c| format!(
                    ", kept iteration {}; the final {} {:.1} %",
                    c.kept_iteration,
                    c.final_iteration,
                    100.0 * c.final_success
                ))
                .unwrap_or_default(),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn teacher(dir: &Path, with_state: bool) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("policy.bpk"), b"weights").unwrap();
        if with_state {
            std::fs::write(dir.join(crate::nn::STATE_FILE), b"{}").unwrap();
        }
    }

    #[test]
    fn previous_teacher_is_the_more_recent_complete_folder_or_a_clear_error() {
        let root = std::env::temp_dir().join(format!("calm-prev-teacher-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let e = previous_teacher(&root, Stage::Reposition, None)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("teacher-reposition") && e.contains("--resets"),
            "{e}"
        );
        let shipped = root.join("models/teacher-reposition");
        let trained = root.join("runs/teacher-reposition");
        teacher(&shipped, true);
        assert_eq!(
            previous_teacher(&root, Stage::Reposition, None).unwrap(),
            shipped
        );
        // A newer folder without its state is not a teacher yet.
        std::thread::sleep(std::time::Duration::from_millis(20));
        teacher(&trained, false);
        assert_eq!(
            previous_teacher(&root, Stage::Reposition, None).unwrap(),
            shipped
        );
        teacher(&trained, true);
        assert_eq!(
            previous_teacher(&root, Stage::Reposition, None).unwrap(),
            trained
        );
        // The grasp teacher is looked up for lift, and an explicit folder wins.
        assert!(previous_teacher(&root, Stage::Grasp, None).is_err());
        let own = root.join("mine");
        assert_eq!(
            previous_teacher(&root, Stage::Grasp, Some(&own)).unwrap(),
            own
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}
