//! `calm gap diagnose` and `calm gap bench`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::common::ProfileArgs;
use super::error::{CalmError, Result};
use super::output::{emit, pretty};
use crate::gap::policy::{policy_report, PolicyReport};
use crate::gap::{bench::run_bench, diagnose, report::write_report};
use crate::pipeline::{
    close_task_gap, task_gap, write_task_gap, CloseGapJob, ClosedGap, TaskGap, TaskGapJob,
};
use crate::record::paired::{PairedInfo, PairedRecording};

/// A student's task-level gap (and, with --close-loop, its fine-tuning on the identified
/// effects), written into the report folder when there is one.
fn student_gap(
    a: &DiagnoseArgs,
    cfg: &crate::config::Config,
    dir: &std::path::Path,
    d: &crate::gap::Diagnosis,
    info: &PairedInfo,
) -> Result<(TaskGap, Option<ClosedGap>)> {
    use crate::actuator::Effects;
    let identified = Effects::parse(&d.effects_toml, "<identified>")?;
    let hardware = (info.hardware == "twin" && !info.effects_toml.trim().is_empty())
        .then(|| Effects::parse(&info.effects_toml, "<recording's twin>"))
        .transpose()?;
    let job = TaskGapJob {
        cfg,
        student: dir,
        identified: &identified,
        hardware: hardware.as_ref(),
        episodes: a.episodes,
        seed: a.seed,
        num_envs: a.batch_threads.envs,
        threads: a.batch_threads.threads,
    };
    let say = |m: &str| eprintln!("{m}");
    let before = task_gap(&job, say)?;
    let closed = if a.close_loop {
        let betas = a
            .close_beta
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| CalmError::arg("--close-beta", format!("'{v}' is not a number")))
            })
            .collect::<Result<Vec<f64>>>()?;
        let out = a.close_out.clone().unwrap_or_else(|| {
            a.report
                .as_ref()
                .map_or_else(|| PathBuf::from("runs/gap-close"), |r| r.join("close-loop"))
        });
        let ([mut r, mut g, mut l], _) = super::route::teachers(a.teachers.as_deref(), cfg)?;
        let cj = CloseGapJob {
            gap: &job,
            demos: a.demos.clone(),
            out,
            betas,
            episodes_per_round: a.close_episodes,
            epochs_per_round: cfg.dagger.epochs_per_round,
            select_episodes: cfg.dagger.select_episodes,
            identified_name: format!("identified from {}", a.data.display()),
            prior_rounds: super::dagger::prior_rounds(a.prior_rounds.as_deref())?,
        };
        Some(close_task_gap(
            &cj,
            before.clone(),
            [r.as_mut(), g.as_mut(), l.as_mut()],
            say,
        )?)
    } else {
        None
    };
    if let Some(rep) = &a.report {
        write_task_gap(rep, &before, closed.as_ref())?;
    }
    Ok((before, closed))
}

#[derive(Debug, Subcommand)]
pub enum GapCmd {
    /// Diagnose a paired recording: where the gap lies, which effect causes it, how far it shrinks.
    Diagnose(DiagnoseArgs),
    /// Score the diagnosis on scenarios: collect on the twin with each effects file (withheld),
    /// diagnose, compare with the truth.
    Bench(BenchArgs),
}

#[derive(Debug, Args)]
pub struct DiagnoseArgs {
    /// Paired MCAP (from collect-current or import-rtde-csv).
    #[arg(long)]
    pub data: PathBuf,
    /// Write summary.md, effects.toml and PNG figures here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// A policy folder — a student (student.json) or a scripted policy (policy.toml): its success
    /// on the nominal simulator, on the simulator plus the identified effects, and on the
    /// hardware side when that is the twin (the task-level gap).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Episodes per plant of a student's task-level gap (the same seeds on each).
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Seed of those episodes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Close the loop: DAgger rounds from the student on the simulator plus the identified
    /// effects, then the task gap of the fine-tuned student.
    #[arg(long)]
    pub close_loop: bool,
    /// The demonstrations the student was cloned from (for --close-loop).
    #[arg(long, default_value = "runs/demos")]
    pub demos: PathBuf,
    /// The DAgger output folder the student came from: its rounds are aggregated too (for
    /// --close-loop).
    #[arg(long)]
    pub prior_rounds: Option<PathBuf>,
    /// Teacher folders (reposition grasp lift) that label the fine-tuning rounds [default: the
    /// shipped ones] (for --close-loop).
    #[arg(long, num_args = 3, value_names = ["R", "G", "L"])]
    pub teachers: Option<Vec<String>>,
    /// β per fine-tuning round (for --close-loop).
    #[arg(long, default_value = "0.3,0.1,0")]
    pub close_beta: String,
    /// Mixed-control episodes per fine-tuning round (for --close-loop).
    #[arg(long, default_value_t = 200)]
    pub close_episodes: usize,
    /// Output folder of the fine-tuning rounds [default: REPORT/close-loop or runs/gap-close].
    #[arg(long)]
    pub close_out: Option<PathBuf>,
    #[command(flatten)]
    pub batch_threads: ThreadArgs,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args, Clone)]
pub struct ThreadArgs {
    /// Parallel environments of the task-level evaluations (the result does not depend on it).
    #[arg(long, default_value_t = 32)]
    pub envs: usize,
    /// Simulation threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Folder of effects files, one scenario each.
    #[arg(long, default_value = "configs/gap-scenarios")]
    pub scenarios: PathBuf,
    /// Minutes of paired data per scenario.
    #[arg(long, default_value_t = 4.0)]
    pub minutes: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scratch folder for the recordings.
    #[arg(long, default_value = "runs/gap-bench")]
    pub work: PathBuf,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: GapCmd) -> Result<()> {
    match cmd {
        GapCmd::Diagnose(a) => {
            let cfg = a.profile.load()?;
            let rec = PairedRecording::load(&a.data)?;
            let d = diagnose(&rec, &cfg)?;
            if let Some(dir) = &a.report {
                write_report(&d, dir, &a.data.display().to_string())?;
            }
            let student = a
                .policy
                .as_deref()
                .filter(|dir| dir.join("student.json").is_file());
            let policy = match (&a.policy, student) {
                (Some(dir), None) => Some(policy_report(dir, &cfg, &d.effects_toml, &rec.info)?),
                _ => None,
            };
            let (task_gap, closed) = match student {
                Some(dir) => {
                    let (g, c) = student_gap(&a, &cfg, dir, &d, &rec.info)?;
                    (Some(g), c)
                }
                None => (None, None),
            };
            #[derive(serde::Serialize)]
            struct Out<'a> {
                #[serde(flatten)]
                diagnosis: &'a crate::gap::Diagnosis,
                #[serde(skip_serializing_if = "Option::is_none")]
                policy: Option<PolicyReport>,
                #[serde(skip_serializing_if = "Option::is_none")]
                task_gap: Option<TaskGap>,
                #[serde(skip_serializing_if = "Option::is_none")]
                closed: Option<ClosedGap>,
            }
            let out = Out {
                diagnosis: &d,
                policy,
                task_gap,
                closed,
            };
            emit(a.json, &out, |o| {
                let mut text = String::new();
                if let Some(p) = &o.policy {
                    text += &format!("policy: {}\n", pretty(p));
                }
                if let Some(g) = &o.task_gap {
                    text += &format!("task gap: {}\n", g.note);
                }
                if let Some(c) = &o.closed {
                    text += &format!(
                        "after fine-tuning on the identified effects: {}\n",
                        c.after.note
                    );
                }
                text += &format!(
                    "{} effects identified; held-out current MAE {:.4} → {:.4} A ({:.0} % \
                     shrink); re-simulated {:.4} A",
                    d.effects.len(),
                    d.shrink.current_mae_before,
                    d.shrink.current_mae_after,
                    100.0 * d.shrink.shrink,
                    d.shrink.resim_current_mae_after
                );
                for e in &d.effects {
                    text += &format!("\n  {:<16} joints {:?}", e.kind, e.joints);
                }
                text
            })
        }
        GapCmd::Bench(a) => {
            if !(a.minutes > 0.0) {
                return Err(CalmError::arg("--minutes", "must be positive"));
            }
            let cfg = a.profile.load()?;
            let n = std::fs::read_dir(&a.scenarios)
                .map(|d| d.count())
                .unwrap_or(0) as u64;
            let bar = super::common::progress(n, "gap bench");
            let r = run_bench(&cfg, &a.scenarios, a.minutes, a.seed, &a.work, |name| {
                bar.set_message(format!("gap bench ({name} done)"));
                bar.inc(1);
            })?;
            bar.finish_and_clear();
            emit(a.json, &r, pretty)
        }
    }
}
