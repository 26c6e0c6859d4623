//! `calm pipeline`: the steps of `steps` run one after another as subprocesses of calm itself.
//! A step that finished leaves `logs/STEP.json` (its `--json` summary, written atomically after
//! it exited with success) and its artefact; such a step is skipped on the next run. A step that
//! was killed left no summary and runs again — and calm's commands resume their own work
//! (checkpoints, demonstration chunks, DAgger rounds), so a killed pipeline, restarted, finishes
//! with the same results.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use serde::Serialize;
use serde_json::Value;

use super::steps::{Plan, Step};
use super::PipelineError;

/// What happened to one step.
#[derive(Debug, Clone, Serialize)]
pub struct StepRecord {
    pub name: String,
    /// `done` (ran now), `skipped` (complete from an earlier run).
    pub status: String,
    pub seconds: f64,
    /// The wall time of the run that completed the step (`logs/STEP.seconds`; the same as
    /// `seconds` when it ran now, absent for steps completed before the times were kept).
    pub ran_s: Option<f64>,
    pub estimate_s: f64,
    pub command: String,
}

/// Progress of the pipeline, for the caller to print.
pub enum Progress<'a> {
    Start {
        index: usize,
        total: usize,
        name: &'a str,
        estimate_s: f64,
        remaining_s: f64,
    },
    Finished {
        index: usize,
        total: usize,
        record: &'a StepRecord,
        elapsed_s: f64,
        remaining_s: f64,
    },
}

pub struct PipelineJob<'a> {
    pub plan: Plan<'a>,
    /// The calm binary that runs the steps (the running one, normally).
    pub exe: PathBuf,
}

/// `calm pipeline --json`.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineSummary {
    pub out: String,
    pub steps: Vec<StepRecord>,
    pub wall_s: f64,
    pub report: String,
}

fn log_path(out: &Path, name: &str) -> PathBuf {
    out.join("logs").join(format!("{name}.json"))
}

/// The command a completed step ran, beside its summary.
fn command_path(out: &Path, name: &str) -> PathBuf {
    out.join("logs").join(format!("{name}.command"))
}

/// The wall time of the run that completed a step, beside its summary.
fn seconds_path(out: &Path, name: &str) -> PathBuf {
    out.join("logs").join(format!("{name}.seconds"))
}

/// The command line a step runs (as recorded and reported).
fn command_line(step: &Step) -> String {
    format!("calm {} --json", step.args.join(" "))
}

/// The summary of a step that completed, if it did and its artefact is there. A step that
/// completed with another command (the plan changed between runs: another version of calm, or
/// other options on the same OUT) is an error, not a skip: its outputs are not this plan's.
/// Summaries written before commands were recorded are taken as they are.
fn completed(out: &Path, step: &Step) -> Result<Option<Value>, PipelineError> {
    let Ok(text) = std::fs::read_to_string(log_path(out, &step.name)) else {
        return Ok(None);
    };
    let Ok(v) = serde_json::from_str::<Value>(&text) else {
        return Ok(None);
    };
    if !step.artefact.as_ref().is_none_or(|a| a.exists()) {
        return Ok(None);
    }
    if let Ok(was) = std::fs::read_to_string(command_path(out, &step.name)) {
        let now = command_line(step);
        if was.trim() != now {
            return Err(PipelineError::Invalid(format!(
                "step {} in {} was completed with another command:\n  then: {}\n  now:  {}\n\
                 its outputs belong to another plan; use a new --out (or remove {} to run it again)",
                step.name,
                out.display(),
                was.trim(),
                now,
                log_path(out, &step.name).display()
            )));
        }
    }
    Ok(Some(v))
}

fn io(path: &Path, source: std::io::Error) -> PipelineError {
    PipelineError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Run one step: `exe args --json`, stdout to its summary, stderr to `logs/STEP.err`.
fn run_step(job: &PipelineJob, step: &Step, lock: &Lock) -> Result<Value, PipelineError> {
    let t0 = Instant::now();
    let out = job.plan.out;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| io(&logs, e))?;
    let err_path = logs.join(format!("{}.err", step.name));
    let err = std::fs::File::create(&err_path).map_err(|e| io(&err_path, e))?;
    let child = Command::new(&job.exe)
        .args(&step.args)
        .arg("--json")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(err)
        .spawn()
        .map_err(|e| io(&job.exe, e))?;
    lock.step(child.id())?;
    let o = child.wait_with_output().map_err(|e| io(&job.exe, e))?;
    if !o.status.success() {
        let tail = std::fs::read_to_string(&err_path).unwrap_or_default();
        let tail: Vec<&str> = tail.lines().rev().take(5).collect();
        return Err(PipelineError::Invalid(format!(
            "step {} failed ({}): {} — its log: {}",
            step.name,
            o.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" | "),
            err_path.display()
        )));
    }
    let v: Value = serde_json::from_slice(&o.stdout).map_err(|e| {
        PipelineError::Invalid(format!("step {} printed no JSON summary: {e}", step.name))
    })?;
    if let Some(a) = &step.artefact {
        if !a.exists() {
            return Err(PipelineError::Invalid(format!(
                "step {} finished without its output {}",
                step.name,
                a.display()
            )));
        }
    }
    // The command first: the summary is what marks the step complete.
    let c = command_path(out, &step.name);
    crate::report::write_atomic(&c, &command_line(step)).map_err(|e| io(&c, e))?;
    let w = seconds_path(out, &step.name);
    crate::report::write_atomic(&w, &format!("{:.1}\n", t0.elapsed().as_secs_f64()))
        .map_err(|e| io(&w, e))?;
    let p = log_path(out, &step.name);
    let text = serde_json::to_string_pretty(&v).unwrap_or_default();
    crate::report::write_atomic(&p, &text).map_err(|e| io(&p, e))?;
    Ok(v)
}

/// `OUT/pipeline.lock` while a pipeline runs on OUT: a second one (or a restart while the first,
/// or its orphaned step, still runs) is refused instead of racing it.
struct Lock(PathBuf);

impl Lock {
    fn take(out: &Path) -> Result<Self, PipelineError> {
        let path = out.join("pipeline.lock");
        if let Ok(text) = std::fs::read_to_string(&path) {
            // The pipeline's pid, then its running step's.
            let alive = text
                .split_whitespace()
                .filter_map(|t| t.parse::<u32>().ok())
                .any(|pid| Path::new(&format!("/proc/{pid}")).exists());
            if alive {
                return Err(PipelineError::Invalid(format!(
                    "another pipeline (pid {}) runs on {}; stop it first or remove {}",
                    text.trim(),
                    out.display(),
                    path.display()
                )));
            }
        }
        crate::report::write_atomic(&path, &std::process::id().to_string())
            .map_err(|e| io(&path, e))?;
        Ok(Lock(path))
    }

    /// Record the running step's pid beside the pipeline's.
    fn step(&self, child: u32) -> Result<(), PipelineError> {
        let text = format!("{} {child}", std::process::id());
        crate::report::write_atomic(&self.0, &text).map_err(|e| io(&self.0, e))
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Run (or continue) the pipeline; returns every step's record and the report's path.
pub fn run_pipeline(
    job: &PipelineJob,
    mut progress: impl FnMut(Progress),
) -> Result<PipelineSummary, PipelineError> {
    let wall = Instant::now();
    let out = job.plan.out;
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let lock = Lock::take(out)?;
    let mut outputs: Vec<(String, Value)> = vec![];
    let mut records: Vec<StepRecord> = vec![];
    let mut index = 0;
    loop {
        // The plan is rebuilt after every step: later steps take arguments from earlier output.
        let steps = job.plan.steps(&outputs);
        let total = steps.len();
        let Some(step) = steps.into_iter().nth(index) else {
            break;
        };
        if step.args.is_empty() {
            return Err(PipelineError::Invalid(format!(
                "step {} has no arguments: an earlier step's summary lacks what it needs",
                step.name
            )));
        }
        let remaining = |outputs: &[(String, Value)], from: usize| -> f64 {
            job.plan
                .steps(outputs)
                .iter()
                .skip(from)
                .filter(|s| !matches!(completed(out, s), Ok(Some(_))))
                .map(|s| s.estimate_s)
                .sum()
        };
        let command = command_line(&step);
        let t0 = Instant::now();
        let (v, status) = match completed(out, &step)? {
            Some(v) => (v, "skipped"),
            None => {
                progress(Progress::Start {
                    index,
                    total,
                    name: &step.name,
                    estimate_s: step.estimate_s,
                    remaining_s: remaining(&outputs, index),
                });
                (run_step(job, &step, &lock)?, "done")
            }
        };
        let ran_s = std::fs::read_to_string(seconds_path(out, &step.name))
            .ok()
            .and_then(|t| t.trim().parse::<f64>().ok());
        let rec = StepRecord {
            name: step.name.clone(),
            status: status.into(),
            seconds: t0.elapsed().as_secs_f64(),
            ran_s,
            estimate_s: step.estimate_s,
            command,
        };
        outputs.push((step.name.clone(), v));
        progress(Progress::Finished {
            index,
            total,
            record: &rec,
            elapsed_s: wall.elapsed().as_secs_f64(),
            remaining_s: remaining(&outputs, index + 1),
        });
        records.push(rec);
        index += 1;
    }
    let report = super::report::write_pipeline_report(out, &outputs, &records)?;
    let summary = PipelineSummary {
        out: out.display().to_string(),
        steps: records,
        wall_s: wall.elapsed().as_secs_f64(),
        report: report.display().to_string(),
    };
    Ok(summary)
}
