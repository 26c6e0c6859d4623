//! The sim-to-real gap in *task success*. A student is evaluated three ways on the same episode
//! seeds: on its training simulator (the nominal one, with its own current channel — the mapper
//! for a mapped-current student), on the simulator plus the actuator effects the gap diagnosis
//! identified, and on the recording's hardware when that is a twin whose effects the recording
//! carries (both with the plant's measured current, as a robot gives it). The gap is
//! nominal − hardware; the identified effects explain (nominal − identified) of it. Closing the
//! loop: DAgger rounds from the student on the simulator plus the identified effects, then the
//! fine-tuned student measured on the hardware again.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::PipelineError;
use crate::actuator::Effects;
use crate::config::Config;
use crate::dagger::{dagger, DaggerJob};
use crate::router::wilson95;
use crate::student::{evaluate_student, load_student, StudentEvalJob, StudentNet, StudentSpec};
use crate::task::TeacherPolicy;

/// A success count with its Wilson 95 % interval.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Success {
    pub successes: usize,
    pub episodes: usize,
    pub success_rate: f64,
    pub ci95: [f64; 2],
}

impl Success {
    fn new(successes: usize, episodes: usize) -> Self {
        Success {
            successes,
            episodes,
            success_rate: successes as f64 / episodes.max(1) as f64,
            ci95: wilson95(successes, episodes),
        }
    }
}

/// Whether two success rates differ at the 5 % level (two-proportion z-test).
fn differ(a: &Success, b: &Success) -> bool {
    let (p1, p2) = (a.success_rate, b.success_rate);
    let pool = (a.successes + b.successes) as f64 / (a.episodes + b.episodes).max(1) as f64;
    let se =
        (pool * (1.0 - pool) * (1.0 / a.episodes.max(1) as f64 + 1.0 / b.episodes.max(1) as f64))
            .sqrt();
    se > 0.0 && ((p1 - p2) / se).abs() > 1.96
}

pub struct TaskGapJob<'a> {
    pub cfg: &'a Config,
    pub student: &'a Path,
    /// The effects the diagnosis identified.
    pub identified: &'a Effects,
    /// The recording's hardware when it is a twin whose effects the recording carries.
    pub hardware: Option<&'a Effects>,
    pub episodes: usize,
    pub seed: u64,
    pub num_envs: usize,
    pub threads: usize,
}

/// `calm gap diagnose --policy STUDENT`: where the task-success gap lies.
#[derive(Debug, Clone, Serialize)]
pub struct TaskGap {
    pub student: String,
    /// The episode seeds (the same sequence on every plant).
    pub seed: u64,
    /// On the nominal simulator with the student's training current channel.
    pub nominal: Success,
    /// On the simulator plus the identified effects, with its measured current.
    pub identified_effects: Success,
    /// On the recording's twin, with its measured current (`None`: a real robot or withheld
    /// effects — not simulable here).
    pub hardware: Option<Success>,
    /// nominal − hardware success (fraction) and whether it is significant at 5 %.
    pub gap: Option<f64>,
    pub gap_significant: Option<bool>,
    /// (nominal − identified) / (nominal − hardware), when the gap is significant.
    pub explained: Option<f64>,
    pub note: String,
}

fn eval_on(
    job: &TaskGapJob,
    (net, spec): (&StudentNet, &StudentSpec),
    twin: Option<&Effects>,
    mut progress: impl FnMut(&str),
    what: &str,
) -> Result<Success, PipelineError> {
    progress(&format!("task gap: {} episodes on {what}", job.episodes));
    let r = evaluate_student(
        StudentEvalJob {
            cfg: job.cfg,
            episodes: job.episodes,
            num_envs: job.num_envs,
            seed: job.seed,
            threads: job.threads,
            mapper: None,
            twin,
        },
        net,
        spec,
        &job.student.display().to_string(),
        |_| {},
    )?;
    Ok(Success::new(r.report.successes, r.report.episodes))
}

/// Evaluate the student the three ways and say where the gap lies.
pub fn task_gap(
    job: &TaskGapJob,
    mut progress: impl FnMut(&str),
) -> Result<TaskGap, PipelineError> {
    if job.episodes == 0 {
        return Err(PipelineError::Invalid(
            "the task gap needs ≥ 1 episode".into(),
        ));
    }
    let (net, spec) = load_student(job.student)?;
    let student = (&net, &spec);
    let nominal = eval_on(job, student, None, &mut progress, "the nominal simulator")?;
    let identified_effects = eval_on(
        job,
        student,
        Some(job.identified),
        &mut progress,
        "the simulator plus the identified effects",
    )?;
    let hardware = match job.hardware {
        Some(fx) => Some(eval_on(
            job,
            student,
            Some(fx),
            &mut progress,
            "the recording's twin",
        )?),
        None => None,
    };
    let gap = hardware.map(|h| nominal.success_rate - h.success_rate);
    let significant = hardware.map(|h| differ(&nominal, &h));
    let explained = match (gap, significant) {
        (Some(g), Some(true)) => Some((nominal.success_rate - identified_effects.success_rate) / g),
        _ => None,
    };
    let note = match (hardware, significant) {
        (None, _) => "the hardware side is a real robot or a twin whose effects the recording \
                      withholds: its task success is not simulable here; the identified-effects \
                      column is the prediction"
            .to_string(),
        (Some(h), Some(false)) => format!(
            "no significant task-level gap: {:.1} % on the nominal simulator vs {:.1} % on the \
             hardware twin ({} episodes each, same seeds); there is nothing for the identified \
             effects to explain",
            100.0 * nominal.success_rate,
            100.0 * h.success_rate,
            job.episodes
        ),
        (Some(h), _) => format!(
            "gap {:.1} points ({:.1} % sim vs {:.1} % hardware); the identified effects predict \
             {:.1} %, explaining {:.0} % of it",
            100.0 * (nominal.success_rate - h.success_rate),
            100.0 * nominal.success_rate,
            100.0 * h.success_rate,
            100.0 * identified_effects.success_rate,
            100.0 * explained.unwrap_or(0.0)
        ),
    };
    Ok(TaskGap {
        student: job.student.display().to_string(),
        seed: job.seed,
        nominal,
        identified_effects,
        hardware,
        gap,
        gap_significant: significant,
        explained,
        note,
    })
}

pub struct CloseGapJob<'a> {
    pub gap: &'a TaskGapJob<'a>,
    /// The demonstrations the student was cloned from (aggregated with the new rounds).
    pub demos: PathBuf,
    pub out: PathBuf,
    pub betas: Vec<f64>,
    pub episodes_per_round: usize,
    pub epochs_per_round: usize,
    pub select_episodes: usize,
    /// Name of the identified effects (recorded with the rounds).
    pub identified_name: String,
    /// Round folders of the student's own DAgger run, aggregated too.
    pub prior_rounds: Vec<PathBuf>,
}

/// The fine-tuned student beside the original, on the hardware and on the identified effects.
#[derive(Debug, Clone, Serialize)]
pub struct ClosedGap {
    pub student: String,
    pub before: TaskGap,
    pub after: TaskGap,
    /// (hardware after − hardware before) / (nominal before − hardware before): how far the
    /// twin success moved toward the sim success (`None` without a significant gap).
    pub closed_fraction: Option<f64>,
    /// No fine-tuning round beat the starting student on the selection episodes: it is kept.
    pub kept_start: bool,
}

/// DAgger from the student on the simulator plus the identified effects, then the task gap of
/// the result (its "nominal" column stays the original training simulator).
pub fn close_task_gap(
    job: &CloseGapJob,
    before: TaskGap,
    teachers: [&mut dyn TeacherPolicy; 3],
    mut progress: impl FnMut(&str),
) -> Result<ClosedGap, PipelineError> {
    let g = job.gap;
    let s = dagger(
        &DaggerJob {
            cfg: g.cfg,
            demos: job.demos.clone(),
            student: g.student.to_path_buf(),
            out: job.out.clone(),
            betas: job.betas.clone(),
            episodes_per_round: job.episodes_per_round,
            epochs_per_round: job.epochs_per_round,
            select_episodes: job.select_episodes,
            seed: g.seed.wrapping_add(77_000),
            num_envs: g.num_envs,
            threads: g.threads,
            twin: Some((g.identified, job.identified_name.clone())),
            prior_rounds: job.prior_rounds.clone(),
        },
        teachers,
        &mut progress,
    )?;
    let tuned = PathBuf::from(&s.student);
    let after = task_gap(
        &TaskGapJob {
            student: &tuned,
            ..*g
        },
        &mut progress,
    )?;
    let closed_fraction = match (before.gap_significant, before.hardware, after.hardware) {
        (Some(true), Some(hb), Some(ha)) => Some(
            (ha.success_rate - hb.success_rate) / (before.nominal.success_rate - hb.success_rate),
        ),
        _ => None,
    };
    Ok(ClosedGap {
        kept_start: Path::new(&s.student) == g.student,
        student: s.student,
        before,
        after,
        closed_fraction,
    })
}

fn pct(s: &Success) -> String {
    format!(
        "{}/{} ({:.1} %, {:.1}–{:.1} %)",
        s.successes,
        s.episodes,
        100.0 * s.success_rate,
        100.0 * s.ci95[0],
        100.0 * s.ci95[1]
    )
}

impl TaskGap {
    /// The Markdown table of the report.
    pub fn markdown(&self) -> String {
        let mut md = format!(
            "| student | nominal sim | sim + identified effects | hardware (recording's twin) |\n\
             |---|---|---|---|\n| `{}` | {} | {} | {} |\n\n",
            self.student,
            pct(&self.nominal),
            pct(&self.identified_effects),
            self.hardware.as_ref().map_or("not simulable".into(), pct)
        );
        md += &self.note;
        md.push('\n');
        md
    }
}

/// Write `task_gap.json` and `task_gap.md` into `dir`.
pub fn write_task_gap(
    dir: &Path,
    gap: &TaskGap,
    closed: Option<&ClosedGap>,
) -> Result<(), PipelineError> {
    std::fs::create_dir_all(dir).map_err(|source| PipelineError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut md = String::from("# The sim-to-real gap in task success\n\n");
    md += "Success over the same episode seeds: on the nominal simulator the student gets its \
           training current channel; on the simulator plus the identified effects and on the \
           recording's twin it gets the plant's measured current, as a robot gives it.\n\n";
    md += &gap.markdown();
    if let Some(c) = closed {
        md += &format!(
            "\n## Closing the loop\n\nDAgger from the student on the simulator plus the \
             identified effects → `{}`{}:\n\n{}",
            c.student,
            if c.kept_start {
                " (no fine-tuning round beat the starting student on the selection episodes of \
                 the identified plant: it is kept)"
            } else {
                ""
            },
            c.after.markdown()
        );
        md += &match c.closed_fraction {
            Some(f) => format!(
                "\nThe fine-tuned student's hardware success moved {:.0} % of the way from the \
                 original's hardware success to its simulator success.\n",
                100.0 * f
            ),
            None => "\nThere was no significant gap to close; the fine-tuned student's numbers \
                     are shown for what fine-tuning on the identified effects costs or gains.\n"
                .to_string(),
        };
    }
    let json = serde_json::json!({"task_gap": gap, "closed": closed});
    for (name, text) in [
        ("task_gap.md", md),
        (
            "task_gap.json",
            serde_json::to_string_pretty(&json).unwrap_or_default(),
        ),
    ] {
        let p = dir.join(name);
        crate::report::write_atomic(&p, &text).map_err(|source| PipelineError::Io {
            path: p.clone(),
            source,
        })?;
    }
    Ok(())
}
