//! Behaviour cloning of the routed teachers into the student: the loss
//! `w_z·‖â − a*‖²/6 + λ_z·CE(ℓ, z)` with `w_z` compensating stage frequencies, AdamW, held-out
//! episodes for validation, the best epoch kept, a checkpoint after every epoch
//! ([`crate::nn::Checkpoint`]) and an exact resume.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::tensor::activation::log_softmax;
use burn::tensor::Tensor;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::model::{StudentArch, StudentNet};
use crate::config::StudentSection;
use crate::demos::{CurrentMode, DemoSet};
use crate::nn::{tensor2, tensor3, Checkpoint, CheckpointError, WeightsError};
use crate::task::{HISTORY_K, OBS_D};

#[derive(Debug, thiserror::Error)]
pub enum StudentError {
    #[error("student training: {0}")]
    Data(String),
    #[error("student checkpoint: {0}")]
    Checkpoint(#[from] CheckpointError),
    #[error("student weights: {0}")]
    Weights(#[from] WeightsError),
    #[error("student checkpoint '{path}': {message}")]
    Optimizer { path: PathBuf, message: String },
    #[error("student checkpoint '{path}' was made with other settings or data; train into a new --out or drop --resume")]
    OtherRun { path: PathBuf },
    #[error("student training diverged at epoch {epoch}")]
    Diverged { epoch: usize },
    #[error("student folder '{path}': {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("student folder: {0}")]
    Json(#[from] serde_json::Error),
}

/// Training windows: every (episode, step) with its normalised K-step history.
pub struct Windows {
    /// Per episode, the normalised o^D rows, flat.
    obs: Vec<Vec<f32>>,
    /// (episode, step) of each sample, with its action target and stage.
    samples: Vec<(usize, usize)>,
    actions: Vec<Vec<[f32; 6]>>,
    stages: Vec<Vec<u8>>,
}

impl Windows {
    /// Normalise with the set's statistics; `episodes` selects, `stride` thins the steps.
    pub fn new(set: &DemoSet, episodes: &[usize], stride: usize) -> Self {
        let (mean, std) = (&set.manifest.obs_mean, &set.manifest.obs_std);
        let mut w = Windows {
            obs: vec![],
            samples: vec![],
            actions: vec![],
            stages: vec![],
        };
        for (slot, &e) in episodes.iter().enumerate() {
            let ep = &set.episodes[e];
            let flat: Vec<f32> = ep
                .obs
                .iter()
                .flat_map(|o| (0..OBS_D).map(|k| ((o[k] as f64 - mean[k]) / std[k]) as f32))
                .collect();
            w.obs.push(flat);
            w.actions.push(ep.actions.clone());
            w.stages.push(ep.stages.clone());
            for t in (0..ep.obs.len()).step_by(stride.max(1)) {
                w.samples.push((slot, t));
            }
        }
        w
    }
    pub fn len(&self) -> usize {
        self.samples.len()
    }
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
    /// Samples per stage.
    pub fn stage_counts(&self) -> [usize; 3] {
        let mut c = [0; 3];
        for &(e, t) in &self.samples {
            c[self.stages[e][t] as usize] += 1;
        }
        c
    }
    /// `[B, K, 34]` histories (episode start padded with its first row), `[B, 6]` targets,
    /// stages.
    fn batch(&self, idx: &[usize], dev: &burn::tensor::Device) -> (Tensor<3>, Tensor<2>, Vec<u8>) {
        let mut x = Vec::with_capacity(idx.len() * HISTORY_K * OBS_D);
        let mut y = Vec::with_capacity(idx.len() * 6);
        let mut z = Vec::with_capacity(idx.len());
        for &i in idx {
            let (e, t) = self.samples[i];
            for j in 0..HISTORY_K {
                let row = (t + j + 1).saturating_sub(HISTORY_K);
                x.extend_from_slice(&self.obs[e][row * OBS_D..(row + 1) * OBS_D]);
            }
            y.extend_from_slice(&self.actions[e][t]);
            z.push(self.stages[e][t]);
        }
        let n = idx.len();
        (
            tensor3(x, [n, HISTORY_K, OBS_D], dev),
            tensor2(y, [n, 6], dev),
            z,
        )
    }
}

/// The loss of a batch: stage-weighted action MSE plus `stage_weight` × cross-entropy.
pub(super) fn loss(
    net: &StudentNet,
    x: Tensor<3>,
    y: Tensor<2>,
    z: &[u8],
    w_stage: &[f32; 3],
    stage_weight: f64,
    dev: &burn::tensor::Device,
) -> Tensor<1> {
    let n = z.len();
    let (a, logits) = net.forward(x);
    let w = tensor2(
        z.iter().map(|s| w_stage[*s as usize]).collect(),
        [n, 1],
        dev,
    );
    let mse = ((a - y).powi_scalar(2).sum_dim(1).div_scalar(6.0) * w).mean();
    if stage_weight <= 0.0 {
        // The stage head takes part with zero weight (no orphan graph in the backward).
        return mse + logits.sum().mul_scalar(0.0);
    }
    let mut onehot = vec![0.0f32; n * 3];
    for (i, s) in z.iter().enumerate() {
        onehot[i * 3 + *s as usize] = 1.0;
    }
    let ce = -(log_softmax(logits, 1) * tensor2(onehot, [n, 3], dev))
        .sum_dim(1)
        .mean();
    mse + ce.mul_scalar(stage_weight as f32)
}

/// One epoch's record.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpochRecord {
    pub epoch: usize,
    pub train_loss: f64,
    pub heldout_loss: f64,
    pub heldout_action_mse: f64,
    pub heldout_stage_accuracy: f64,
    pub seconds: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    fingerprint: serde_json::Value,
    epochs_done: usize,
    best_loss: f64,
    best_epoch: usize,
    curve: Vec<EpochRecord>,
}

/// What a run reports.
#[derive(Debug, Clone, Serialize)]
pub struct StudentOutcome {
    pub epochs: usize,
    pub best_epoch: usize,
    pub best_heldout_loss: f64,
    pub train_samples: usize,
    pub heldout_samples: usize,
    pub stage_weights: [f32; 3],
    /// λ_z, the stage cross-entropy's weight in the loss (0 without a stage head).
    pub stage_loss_weight: f64,
    pub resumed: bool,
    pub curve: Vec<EpochRecord>,
}

/// What to train.
pub struct StudentJob<'a> {
    pub set: &'a DemoSet,
    pub arch: StudentArch,
    pub cfg: &'a StudentSection,
    /// No stage head (the action-only ablation).
    pub stage_head: bool,
    pub seed: u64,
    pub checkpoint: PathBuf,
    pub resume: bool,
    /// Start from these weights (a warm start: DAgger's retraining) instead of the seed's.
    pub init_weights: Option<PathBuf>,
}

/// Train-and-held-out episode indices: the last `val_fraction` of the set (at least one).
pub fn split(n: usize, val_fraction: f64) -> (Vec<usize>, Vec<usize>) {
    let held = ((n as f64 * val_fraction).round() as usize).clamp(1, n.saturating_sub(1).max(1));
    let cut = n.saturating_sub(held);
    ((0..cut).collect(), (cut..n).collect())
}

fn evaluate(
    net: &StudentNet,
    w: &Windows,
    stage_weight: f64,
    w_stage: &[f32; 3],
) -> (f64, f64, f64) {
    let dev = crate::nn::cpu();
    let idx: Vec<usize> = (0..w.len()).collect();
    let (mut l, mut mse, mut hits, mut n) = (0.0, 0.0, 0usize, 0usize);
    for chunk in idx.chunks(512) {
        let (x, y, z) = w.batch(chunk, &dev);
        let (a, logits) = net.forward(x.clone());
        let e = crate::nn::to_vec((a - y.clone()).powi_scalar(2).sum_dim(1).div_scalar(6.0));
        mse += e.iter().map(|v| *v as f64).sum::<f64>();
        let lg = crate::nn::to_vec(logits);
        for (i, s) in z.iter().enumerate() {
            let row = &lg[i * 3..i * 3 + 3];
            let arg = (0..3)
                .max_by(|a, b| row[*a].total_cmp(&row[*b]))
                .unwrap_or(0);
            hits += (arg == *s as usize) as usize;
        }
        let lv = crate::nn::to_vec(loss(net, x, y, &z, w_stage, stage_weight, &dev))[0] as f64;
        l += lv * chunk.len() as f64;
        n += chunk.len();
    }
    let m = n.max(1) as f64;
    (l / m, mse / m, hits as f64 / m)
}

/// Train; returns the best network (plain device) and the outcome.
pub fn train_student(
    job: StudentJob,
    mut progress: impl FnMut(usize, usize, usize, f64),
) -> Result<(StudentNet, StudentOutcome), StudentError> {
    let cfg = job.cfg;
    let n = job.set.episodes.len();
    if n < 2 {
        return Err(StudentError::Data(format!(
            "{n} demonstration episodes: need at least 2 (one held out)"
        )));
    }
    job.arch.validate()?;
    let (tr, va) = split(n, cfg.val_fraction);
    let train = Windows::new(job.set, &tr, cfg.train_stride);
    let held = Windows::new(job.set, &va, cfg.train_stride);
    if train.len() < cfg.batch {
        return Err(StudentError::Data(format!(
            "{} training samples, fewer than one batch of {}",
            train.len(),
            cfg.batch
        )));
    }
    let counts = train.stage_counts();
    let total: usize = counts.iter().sum();
    let w_stage: [f32; 3] =
        std::array::from_fn(|k| (total as f32 / (3.0 * counts[k].max(1) as f32)).min(10.0));
    let stage_weight = if job.stage_head {
        cfg.stage_loss_weight
    } else {
        0.0
    };
    let fingerprint = serde_json::json!({"arch": job.arch, "cfg": {"lr": cfg.lr, "batch": cfg.batch,
        "weight_decay": cfg.weight_decay, "val_fraction": cfg.val_fraction, "train_stride": cfg.train_stride,
        "stage_loss_weight": stage_weight}, "seed": job.seed, "episodes": n, "steps": job.set.manifest.steps,
        "init": job.init_weights.as_ref().map(|p| p.display().to_string())});
    let ck = Checkpoint::new(&job.checkpoint);
    let dev = crate::nn::cpu_autodiff();
    dev.seed(job.seed);
    let mut net = job.arch.init(&dev);
    let _ = net.forward(Tensor::zeros([1, HISTORY_K, OBS_D], &dev));
    if let Some(w) = &job.init_weights {
        net = crate::nn::read_module(net, w)?;
    }
    let new_optim = || -> ModuleOptimizer {
        AdamWConfig::new()
            .with_epsilon(1e-8)
            .with_weight_decay(cfg.weight_decay as f32)
            .init()
    };
    let mut optim = new_optim();
    let mut state = State {
        fingerprint: fingerprint.clone(),
        epochs_done: 0,
        best_loss: f64::INFINITY,
        best_epoch: 0,
        curve: vec![],
    };
    let resumed = job.resume && ck.resume_point().is_some();
    if resumed {
        let (dir, s): (_, State) = ck.read_state()?;
        if s.fingerprint != fingerprint {
            return Err(StudentError::OtherRun {
                path: dir.join(crate::nn::STATE_FILE),
            });
        }
        net = crate::nn::read_module(net, &dir.join("net.bpk"))?;
        let op = dir.join("optim.bpk");
        optim = optim.load(&op).map_err(|e| StudentError::Optimizer {
            path: op,
            message: format!("{e:?}"),
        })?;
        state = s;
    } else {
        ck.clear();
    }
    let parts = crate::nn::parallel_parts(cfg.batch);
    while state.epochs_done < cfg.epochs {
        let epoch = state.epochs_done + 1;
        let t0 = std::time::Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(job.seed ^ (epoch as u64).wrapping_mul(0x9E37));
        let mut idx: Vec<usize> = (0..train.len()).collect();
        idx.shuffle(&mut rng);
        let batches = idx.len() / cfg.batch;
        let mut sum = 0.0;
        for (bi, chunk) in idx.chunks_exact(cfg.batch).enumerate() {
            let bp = chunk.len() / parts;
            let (grads, lv) = crate::nn::mean_grads(&net, &dev, parts, |m, p| {
                let (x, y, z) = train.batch(&chunk[p * bp..(p + 1) * bp], &dev);
                loss(m, x, y, &z, &w_stage, stage_weight, &dev)
            });
            if !lv.is_finite() {
                return Err(StudentError::Diverged { epoch });
            }
            sum += lv;
            net = optim.step(cfg.lr, net, grads);
            progress(epoch, bi + 1, batches, sum / (bi + 1) as f64);
        }
        let valid = net.valid();
        let (hl, hmse, hacc) = evaluate(&valid, &held, stage_weight, &w_stage);
        if !hl.is_finite() {
            return Err(StudentError::Diverged { epoch });
        }
        let improved = hl < state.best_loss;
        if improved {
            state.best_loss = hl;
            state.best_epoch = epoch;
        }
        state.curve.push(EpochRecord {
            epoch,
            train_loss: sum / batches.max(1) as f64,
            heldout_loss: hl,
            heldout_action_mse: hmse,
            heldout_stage_accuracy: hacc,
            seconds: t0.elapsed().as_secs_f64(),
        });
        state.epochs_done = epoch;
        let (n2, o2, st) = (&net, &optim, &state);
        ck.save(|w| -> Result<(), StudentError> {
            crate::nn::write_module_atomic(n2.clone(), &w.path("net.bpk"))?;
            let op = w.path("optim.bpk");
            o2.save(&op).map_err(|e| StudentError::Optimizer {
                path: op.clone(),
                message: format!("{e:?}"),
            })?;
            if improved {
                crate::nn::write_module_atomic(valid.clone(), &w.path("best.bpk"))?;
            } else {
                w.carry("best.bpk")?;
            }
            w.state(st)?;
            Ok(())
        })?;
    }
    let dir = ck.resume_point().unwrap_or_else(|| ck.dir().to_path_buf());
    let best = crate::nn::read_module(job.arch.init(&crate::nn::cpu()), &dir.join("best.bpk"))?;
    Ok((
        best,
        StudentOutcome {
            epochs: state.epochs_done,
            best_epoch: state.best_epoch,
            best_heldout_loss: state.best_loss,
            train_samples: train.len(),
            heldout_samples: held.len(),
            stage_weights: w_stage,
            stage_loss_weight: stage_weight,
            resumed,
            curve: state.curve,
        },
    ))
}

/// `student.json`: what a deployed student needs besides its weights.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StudentSpec {
    pub format: String,
    pub arch: StudentArch,
    pub stage_head: bool,
    pub history: usize,
    pub obs_dim: usize,
    pub current: CurrentMode,
    pub mapper: Option<String>,
    /// The o^D normalisation (from the demonstrations).
    pub obs_mean: Vec<f64>,
    pub obs_std: Vec<f64>,
    pub demos: String,
}

pub const STUDENT_FORMAT: &str = "calm-student-1";

/// Write the student folder: weights, spec, metrics.
pub fn save_student(
    dir: &Path,
    net: &StudentNet,
    spec: &StudentSpec,
    metrics: &impl Serialize,
) -> Result<(), StudentError> {
    let io = |path: PathBuf| move |source| StudentError::Io { path, source };
    std::fs::create_dir_all(dir).map_err(io(dir.to_path_buf()))?;
    crate::nn::write_module_atomic(net.clone(), &dir.join("weights.bpk"))?;
    for (file, text) in [
        ("metrics.json", serde_json::to_string_pretty(metrics)?),
        ("student.json", serde_json::to_string_pretty(spec)?),
    ] {
        let p = dir.join(file);
        crate::report::write_atomic(&p, &text).map_err(io(p.clone()))?;
    }
    Ok(())
}

/// Load a student folder, checking the spec against this build and the weights against the
/// spec; errors name the folder and what is wrong.
pub fn load_student(dir: &Path) -> Result<(StudentNet, StudentSpec), StudentError> {
    let p = dir.join("student.json");
    let text = std::fs::read_to_string(&p).map_err(|source| StudentError::Io {
        path: p.clone(),
        source,
    })?;
    let spec: StudentSpec = serde_json::from_str(&text)?;
    let bad = |m: String| StudentError::Data(format!("student folder '{}': {m}", dir.display()));
    if spec.format != STUDENT_FORMAT {
        return Err(bad(format!(
            "format '{}', expected '{STUDENT_FORMAT}'",
            spec.format
        )));
    }
    if spec.obs_dim != OBS_D || spec.history != HISTORY_K {
        return Err(bad(format!(
            "observations of {} × {}, this build uses {OBS_D} × {HISTORY_K}",
            spec.obs_dim, spec.history
        )));
    }
    if spec.obs_mean.len() != OBS_D
        || spec.obs_std.len() != OBS_D
        || spec
            .obs_mean
            .iter()
            .chain(&spec.obs_std)
            .any(|v| !v.is_finite())
        || spec.obs_std.iter().any(|v| !(*v > 0.0))
    {
        return Err(bad(
            "the normalisation is not 34 finite means and positive stds".into(),
        ));
    }
    spec.arch.validate()?;
    let net = crate::nn::read_module(spec.arch.init(&crate::nn::cpu()), &dir.join("weights.bpk"))?;
    if !crate::nn::module_finite(&net) {
        return Err(bad("weights.bpk holds a non-finite weight".into()));
    }
    Ok((net, spec))
}
