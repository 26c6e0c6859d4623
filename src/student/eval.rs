//! The student in closed loop: routed-style episodes (the reposition start distribution, the
//! lift criterion, the router's privileged bookkeeping only to score stages and unsafe ends)
//! in which the student acts on o^D histories, with the current channel it was trained with.

use std::path::PathBuf;

use burn::tensor::Tensor;
use rayon::prelude::*;
use serde::Serialize;

use super::model::StudentNet;
use super::train::{StudentError, StudentSpec};
use crate::config::Config;
use crate::demos::{CurrentMode, Observer};
use crate::robot::Joints;
use crate::router::{report, RouteReport, RoutedBatch, RoutedFinished, RouterError};
use crate::task::{ObsHistory, HISTORY_K, OBS_D};

#[derive(Debug, thiserror::Error)]
pub enum StudentEvalError {
    #[error(transparent)]
    Router(#[from] RouterError),
    #[error(transparent)]
    Student(#[from] StudentError),
    #[error(transparent)]
    Mapper(#[from] crate::mapper::ModelFolderError),
    #[error("the student was trained with the mapped current but names no mapper folder")]
    NoMapper,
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
}

/// `calm eval --policy STUDENT --json`: the routed report, plus how often the stage head
/// agreed with the router's stage.
#[derive(Debug, Clone, Serialize)]
pub struct StudentReport {
    #[serde(flatten)]
    pub report: RouteReport,
    pub current: CurrentMode,
    pub stage_head_accuracy: Option<f64>,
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
    let mut batch = RoutedBatch::new(job.cfg, n, job.seed, job.threads)?;
    let mapper_dir = job
        .mapper
        .clone()
        .or_else(|| spec.mapper.as_ref().map(PathBuf::from));
    let latency = job.cfg.demos.pose_latency_steps;
    let mut obs = Vec::with_capacity(n);
    for i in 0..n {
        let m = match spec.current {
            CurrentMode::Mapped => {
                let d = mapper_dir.as_ref().ok_or(StudentEvalError::NoMapper)?;
                Some(crate::mapper::streaming(crate::mapper::load_model(d)?, 4))
            }
            _ => None,
        };
        let mut o = Observer::new(batch.config(), spec.current, m, latency);
        o.start(batch.episode_of(i).0, &batch.envs()[i], &batch.states()[i]);
        obs.push(o);
    }
    let mut hist = vec![ObsHistory::new(); n];
    let dev = crate::nn::cpu();
    let mut done: Vec<Option<RoutedFinished>> = vec![None; job.episodes];
    let (mut count, mut agree, mut judged) = (0, 0usize, 0usize);
    while count < job.episodes {
        let mut x = Vec::with_capacity(n * HISTORY_K * OBS_D);
        let states = batch.states();
        obs.par_iter_mut()
            .zip(hist.par_iter_mut())
            .enumerate()
            .for_each(|(i, (o, h))| h.push(o.observe(&states[i])));
        for h in &hist {
            let h = h.flatten().unwrap_or_default();
            x.extend(h.iter().enumerate().map(|(k, v)| {
                let c = k % OBS_D;
                ((*v as f64 - spec.obs_mean[c]) / spec.obs_std[c]) as f32
            }));
        }
        let (a, logits) = net.forward(Tensor::from_data(
            burn::tensor::TensorData::new(x, [n, HISTORY_K, OBS_D]),
            &dev,
        ));
        let (a, lg) = (crate::nn::to_vec(a), crate::nn::to_vec(logits));
        let stages = batch.stages();
        let mut actions: Vec<Joints> = Vec::with_capacity(n);
        for i in 0..n {
            let act: Joints = std::array::from_fn(|k| a[i * 6 + k] as f64);
            if act.iter().any(|v| !v.is_finite()) {
                return Err(StudentEvalError::BadAction { env: i });
            }
            actions.push(act);
            if spec.stage_head {
                let row = &lg[i * 3..i * 3 + 3];
                let arg = (0..3)
                    .max_by(|p, q| row[*p].total_cmp(&row[*q]))
                    .unwrap_or(0);
                agree += (arg == stages[i].index()) as usize;
                judged += 1;
            }
        }
        batch.step(&actions)?;
        let mut restarted = vec![false; n];
        for f in batch.take_finished() {
            let i = f.env;
            let k = f.index as usize;
            if k < job.episodes && done[k].is_none() {
                done[k] = Some(f);
                count += 1;
                on_episode(count);
            }
            obs[i].start(batch.episode_of(i).0, &batch.envs()[i], &batch.states()[i]);
            hist[i].reset();
            restarted[i] = true;
        }
        let (envs, states) = (batch.envs(), batch.states());
        obs.par_iter_mut().enumerate().for_each(|(i, o)| {
            if !restarted[i] {
                o.after_step(&envs[i], &actions[i], &states[i]);
            }
        });
    }
    let all: Vec<RoutedFinished> = done.into_iter().flatten().collect();
    let names = [name.to_string(), name.to_string(), name.to_string()];
    Ok(StudentReport {
        report: report(&all, names, job.seed, t0.elapsed().as_secs_f64()),
        current: spec.current,
        stage_head_accuracy: spec.stage_head.then(|| agree as f64 / judged.max(1) as f64),
    })
}
