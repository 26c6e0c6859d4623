//! The student in closed loop: routed-style episodes (the reposition start distribution, the
//! lift criterion, the router's privileged bookkeeping only to score stages and unsafe ends)
//! in which the student acts on o^D histories, with the current channel it was trained with.

use std::path::PathBuf;

use burn::tensor::Tensor;
use serde::Serialize;

use super::model::StudentNet;
use super::train::{StudentError, StudentSpec};
use crate::actuator::Effects;
use crate::config::Config;
use crate::demos::{CurrentMode, ObservedBatch, ObservedError, ObserverSettings};
use crate::robot::Joints;
use crate::router::{report, RouteReport, RoutedFinished, RouterError};
use crate::task::{ObsHistory, HISTORY_K, OBS_D};

#[derive(Debug, thiserror::Error)]
pub enum StudentEvalError {
    #[error(transparent)]
    Router(#[from] RouterError),
    #[error(transparent)]
    Student(#[from] StudentError),
    #[error("student observations: {0}")]
    Observed(#[from] ObservedError),
    #[error("the student's action for environment {env} is not finite")]
    BadAction { env: usize },
}

/// What to evaluate the student on.
pub struct StudentEvalJob<'a> {
    pub cfg: &'a Config,
    pub episodes: usize,
    pub num_envs: usize,
    pub seed: u64,
    pub threads: usize,
    /// Overrides the mapper folder the student names (mapped current).
    pub mapper: Option<PathBuf>,
    /// `Some`: run on the hardware twin with these effects; the student then receives the
    /// twin's measured current (never the mapper), normalised with its own statistics.
    pub twin: Option<&'a Effects>,
}

/// `calm eval --policy STUDENT --json`: the routed report, plus how often the stage head
/// agreed with the router's stage.
#[derive(Debug, Clone, Serialize)]
pub struct StudentReport {
    #[serde(flatten)]
    pub report: RouteReport,
    /// The current channel the student was trained with.
    pub current: CurrentMode,
    /// The current channel it received here (`measured` on the twin).
    pub current_given: CurrentMode,
    /// "sim" or "twin".
    pub hardware: String,
    pub stage_head_accuracy: Option<f64>,
}

/// The student's actions and stage logits (`[n·3]`) for a batch of o^D histories, normalised
/// with the student's statistics.
pub fn act_on(
    net: &StudentNet,
    spec: &StudentSpec,
    hist: &[ObsHistory],
) -> (Vec<Joints>, Vec<f32>) {
    let n = hist.len();
    let mut x = Vec::with_capacity(n * HISTORY_K * OBS_D);
    for h in hist {
        let f = h.flatten().unwrap_or_else(|| vec![0.0; HISTORY_K * OBS_D]);
        x.extend(f.iter().enumerate().map(|(k, v)| {
            let c = k % OBS_D;
            ((*v as f64 - spec.obs_mean[c]) / spec.obs_std[c]) as f32
        }));
    }
    let (a, logits) = net.forward(Tensor::from_data(
        burn::tensor::TensorData::new(x, [n, HISTORY_K, OBS_D]),
        &crate::nn::cpu(),
    ));
    let a = crate::nn::to_vec(a);
    let actions = (0..n)
        .map(|i| std::array::from_fn(|k| a[i * 6 + k] as f64))
        .collect();
    (actions, crate::nn::to_vec(logits))
}

/// Run the first `episodes` episodes started with the student acting.
pub fn evaluate_student(
    job: StudentEvalJob,
    net: &StudentNet,
    spec: &StudentSpec,
    name: &str,
    mut on_episode: impl FnMut(usize),
) -> Result<StudentReport, StudentEvalError> {
    let t0 = std::time::Instant::now();
    let n = job.num_envs.min(job.episodes).max(1);
    let mapper_dir = job
        .mapper
        .clone()
        .or_else(|| spec.mapper.as_ref().map(PathBuf::from));
    let given = if job.twin.is_some() {
        CurrentMode::Measured
    } else {
        spec.current
    };
    let settings = ObserverSettings {
        current: given,
        mapper: mapper_dir.as_deref(),
        latency: job.cfg.demos.pose_latency_steps,
        twin: job.twin,
    };
    let mut ob = ObservedBatch::new(job.cfg, n, job.seed, job.threads, 0, settings)?;
    let mut hist = vec![ObsHistory::new(); n];
    let mut done: Vec<Option<RoutedFinished>> = vec![None; job.episodes];
    let (mut count, mut agree, mut judged) = (0, 0usize, 0usize);
    while count < job.episodes {
        for (h, o) in hist.iter_mut().zip(ob.observe()) {
            h.push(o);
        }
        let (actions, logits) = act_on(net, spec, &hist);
        let stages = ob.batch().stages();
        for i in 0..n {
            if actions[i].iter().any(|v| !v.is_finite()) {
                return Err(StudentEvalError::BadAction { env: i });
            }
            if spec.stage_head {
                let row = &logits[i * 3..i * 3 + 3];
                let arg = (0..3)
                    .max_by(|p, q| row[*p].total_cmp(&row[*q]))
                    .unwrap_or(0);
                agree += (arg == stages[i].index()) as usize;
                judged += 1;
            }
        }
        for f in ob.step(&actions)? {
            hist[f.env].reset();
            let k = f.index as usize;
            if k < job.episodes && done[k].is_none() {
                done[k] = Some(f);
                count += 1;
                on_episode(count);
            }
        }
    }
    let all: Vec<RoutedFinished> = done.into_iter().flatten().collect();
    let names = [name.to_string(), name.to_string(), name.to_string()];
    Ok(StudentReport {
        report: report(&all, names, job.cfg, job.seed, t0.elapsed().as_secs_f64()),
        current: spec.current,
        current_given: given,
        hardware: if job.twin.is_some() { "twin" } else { "sim" }.into(),
        stage_head_accuracy: spec.stage_head.then(|| agree as f64 / judged.max(1) as f64),
    })
}
