//! Training of the learned mappers: AdamW on the multistep current-alignment loss (Huber +
//! λ_Δ·first differences + λ_Δ²·second differences, on normalised currents), shuffled windows
//! from the training 80 %, the held-out loss after every epoch, early stopping with the best
//! weights kept, the learning rate halved after two epochs without improvement, a checkpoint
//! (weights, optimiser, curve, counters) after every epoch, and `resume` after a kill.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::AdamWConfig;
use burn::tensor::Tensor;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::batch::{targets_tensor, targets_tensor_dense, windows_tensor, windows_tensor_mirrored};
use super::dataset::{MapperData, Normalization};
use super::folder::{MapperModel, ModelSpec};
use super::nets::{Arch, Net};
use crate::config::MapperSection;
use crate::config::{LrSchedule, Mirror};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("mapper training: {0}")]
    Data(String),
    #[error("mapper checkpoint '{path}': {message}")]
    Checkpoint { path: String, message: String },
    #[error("mapper training diverged at epoch {epoch}: the loss is not finite")]
    Diverged { epoch: usize },
}

/// The settings a checkpoint must agree with to be resumed.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Fingerprint {
    pub arch: Arch,
    pub lr: f64,
    pub seed: u64,
    pub samples: usize,
    pub settings: serde_json::Value,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpochRecord {
    pub epoch: usize,
    pub train_loss: f64,
    pub heldout_loss: f64,
    pub lr: f64,
    pub seconds: f64,
    pub samples_per_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    fingerprint: Fingerprint,
    epochs_done: usize,
    best_loss: f64,
    best_epoch: usize,
    bad_epochs: usize,
    lr: f64,
    elapsed_s: f64,
    /// The longest epoch so far, training + held-out evaluation + checkpoint (older
    /// checkpoints: 0, the mean alone then guards the budget).
    #[serde(default)]
    longest_epoch_s: f64,
    /// Weight-averaging updates so far (the shadow itself is `ema.bpk`; 0 without averaging).
    #[serde(default)]
    ema_steps: u64,
    curve: Vec<EpochRecord>,
}

/// What a finished (or budget-stopped) run reports.
#[derive(Debug, Clone, Serialize)]
pub struct TrainOutcome {
    pub epochs: usize,
    pub best_epoch: usize,
    pub best_heldout_loss: f64,
    /// "early_stopping", "max_epochs" or "time_budget" (resume continues the last).
    pub stopped: String,
    pub train_seconds: f64,
    pub samples_per_s: f64,
    pub resumed: bool,
    pub curve: Vec<EpochRecord>,
}

pub struct TrainJob<'a> {
    pub data: &'a MapperData,
    pub arch: Arch,
    pub lr: f64,
    /// Dense supervision: the loss covers the forecasts from each of the window's last
    /// `dense` tokens (1: the final token only, the one deployed; the MLP has only that).
    pub dense: usize,
    /// The learning-rate schedule (the profile's, or the model's own: `Arch::from_config`).
    pub schedule: LrSchedule,
    pub cfg: &'a MapperSection,
    pub seed: u64,
    /// Checkpoint folder (created).
    pub checkpoint: PathBuf,
    pub resume: bool,
}

/// Progress callback: (epoch, batches done, batches in the epoch, running loss).
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize, usize, f64);

fn ck_err(path: &Path, message: impl Into<String>) -> TrainError {
    TrainError::Checkpoint {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// The loss on normalised forecasts `[B, F, 6]`.
pub fn alignment_loss(pred: Tensor<3>, target: Tensor<3>, cfg: &MapperSection) -> Tensor<1> {
    let d = cfg.huber_delta as f32;
    let huber = |e: Tensor<3>| {
        let a = e.abs();
        let q = a.clone().clamp_max(d);
        ((q.clone() * q.clone()).mul_scalar(0.5) + (a - q).mul_scalar(d)).mean()
    };
    let f = pred.dims()[1];
    let e = pred - target;
    let mut loss = huber(e.clone());
    if cfg.first_step_weight > 0.0 {
        loss = loss + huber(e.clone().narrow(1, 0, 1)).mul_scalar(cfg.first_step_weight as f32);
    }
    if f >= 2 && cfg.lambda_d1 > 0.0 {
        let d1 = e.clone().narrow(1, 1, f - 1) - e.clone().narrow(1, 0, f - 1);
        loss = loss + huber(d1.clone()).mul_scalar(cfg.lambda_d1 as f32);
        if f >= 3 && cfg.lambda_d2 > 0.0 {
            let d2 = d1.clone().narrow(1, 1, f - 2) - d1.narrow(1, 0, f - 2);
            loss = loss + huber(d2).mul_scalar(cfg.lambda_d2 as f32);
        }
    }
    loss
}

fn scalar(t: Tensor<1>) -> f64 {
    crate::nn::to_vec(t).first().copied().unwrap_or(f32::NAN) as f64
}

/// Held-out loss of a frozen network (every `stride`-th held-out window).
fn heldout_loss(net: &Net, data: &MapperData, norm: &Normalization, cfg: &MapperSection) -> f64 {
    let dev = crate::nn::cpu();
    let wins = data.held_windows(cfg.history, cfg.horizon, cfg.eval_stride);
    let (mut sum, mut n) = (0.0, 0usize);
    for chunk in wins.chunks(256) {
        let pred = net.forward(windows_tensor(&data.x, chunk, cfg.history, norm, &dev));
        let l = scalar(alignment_loss(
            pred,
            targets_tensor(&data.y, chunk, cfg.horizon, norm, None, &dev),
            cfg,
        ));
        sum += l * chunk.len() as f64;
        n += chunk.len();
    }
    sum / n.max(1) as f64
}

/// Initialise a network deterministically from `seed` (burn initialises lazily: one forward
/// right after building fixes every parameter).
pub fn init_net(
    arch: &Arch,
    history: usize,
    horizon: usize,
    seed: u64,
    dev: &burn::tensor::Device,
) -> Net {
    dev.seed(seed);
    let net = arch.init(history, horizon, dev);
    let _ = net.forward(Tensor::zeros([1, history, super::X_DIM], dev));
    net
}

/// The linear baseline I = a·τ + c in normalised units: y_n = a·σ_τ/σ_y·τ_n + (a·μ_τ + c − μ_y)/σ_y.
fn skip_from_linear(
    lin: &super::linear::LinearMapper,
    norm: &Normalization,
) -> ([f32; 6], [f32; 6]) {
    // τ channels (24..30) are never velocity-encoded.
    let gain = std::array::from_fn(|j| (lin.slope[j] * norm.x_std[24 + j] / norm.y_std[j]) as f32);
    let bias = std::array::from_fn(|j| {
        ((lin.slope[j] * norm.x_mean[24 + j] + lin.offset[j] - norm.y_mean[j]) / norm.y_std[j])
            as f32
    });
    (gain, bias)
}

/// The budget schedule's lr for `epoch` (1-based): linear decay to zero over the epochs the run
/// holds — `max_epochs`, or fewer where the time budget at the mean epoch so far ends sooner
/// (the first epoch, with no mean yet, runs at the full rate).
pub fn budget_lr(
    lr: f64,
    epoch: usize,
    max_epochs: usize,
    budget_s: f64,
    mean_epoch_s: f64,
) -> f64 {
    let by_time = if mean_epoch_s > 0.0 {
        (budget_s / mean_epoch_s).floor().max(1.0) as usize
    } else {
        max_epochs
    };
    let total = max_epochs.min(by_time).max(1);
    lr * (1.0 - (epoch.saturating_sub(1) as f64 / total as f64))
        .max(0.0)
        .max(0.5 / total as f64)
}

pub fn train(job: TrainJob, progress: Progress) -> Result<(MapperModel, TrainOutcome), TrainError> {
    let cfg = job.cfg;
    let (h, f) = (cfg.history, cfg.horizon);
    let data = job.data;
    let train_wins = data.train_windows(h, f, 1);
    if train_wins.len() < cfg.batch || data.held_windows(h, f, 1).is_empty() {
        return Err(TrainError::Data(format!("{} samples give {} training windows of {h}+{f}: too few (need ≥ one batch of {} and a held-out part)", data.len(), train_wins.len(), cfg.batch)));
    }
    let k = job.dense;
    if k == 0 || k > h || (k > 1 && matches!(job.arch, Arch::Mlp { .. })) {
        return Err(TrainError::Data(format!(
            "dense supervision over {k} positions: needs 1..={h}, and 1 for the MLP"
        )));
    }
    // Positions relative to the first supervised token, so none of them sees its own future.
    let norm = data.normalization_anchored(
        Some(cfg.velocity_scale),
        cfg.relative_positions.then_some(h),
        if cfg.relative_positions { k - 1 } else { 0 },
    );
    // Stopping criteria may change on resume; everything that shapes the trajectory may not.
    let mut settings = serde_json::to_value(cfg).unwrap_or_default();
    if let Some(m) = settings.as_object_mut() {
        for k in [
            "max_epochs",
            "max_minutes",
            "patience",
            "mlp",
            "gru",
            "transformer",
        ] {
            m.remove(k);
        }
        if k > 1 {
            m.insert("dense_positions".into(), k.into());
        }
        // The schedule this model trains under; the default leaves the fingerprints of
        // checkpoints that predate the setting.
        m.remove("lr_schedule");
        if job.schedule != LrSchedule::Plateau {
            m.insert(
                "lr_schedule".into(),
                serde_json::to_value(job.schedule).unwrap_or_default(),
            );
        }
        // Likewise weight averaging: off leaves older fingerprints as they were.
        if cfg.ema_decay == 0.0 {
            m.remove("ema_decay");
        }
    }
    let fingerprint = Fingerprint {
        arch: job.arch.clone(),
        lr: job.lr,
        seed: job.seed,
        samples: data.len(),
        settings,
    };
    let ck = &job.checkpoint;
    std::fs::create_dir_all(ck).map_err(|e| ck_err(ck, e.to_string()))?;
    let (state_p, net_p, opt_p, best_p, ema_p) = (
        ck.join("state.json"),
        ck.join("net.bpk"),
        ck.join("optim.bpk"),
        ck.join("best.bpk"),
        ck.join("ema.bpk"),
    );

    let dev = crate::nn::cpu_autodiff();
    let (gain, bias) = skip_from_linear(&super::linear::LinearMapper::fit(data), &norm);
    let mut net = init_net(&job.arch, h, f, job.seed, &dev).with_skip(gain, bias);
    let mut optim = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(cfg.weight_decay as f32)
        .with_grad_clipping(Some(GradientClippingConfig::Norm(cfg.grad_clip as f32)))
        .init();
    let mut state = State {
        fingerprint: fingerprint.clone(),
        epochs_done: 0,
        best_loss: f64::INFINITY,
        best_epoch: 0,
        bad_epochs: 0,
        lr: job.lr,
        elapsed_s: 0.0,
        longest_epoch_s: 0.0,
        ema_steps: 0,
        curve: vec![],
    };
    let resumed = job.resume && state_p.exists();
    if resumed {
        let text =
            std::fs::read_to_string(&state_p).map_err(|e| ck_err(&state_p, e.to_string()))?;
        let s: State = serde_json::from_str(&text).map_err(|e| ck_err(&state_p, e.to_string()))?;
        if s.fingerprint != fingerprint {
            return Err(ck_err(&state_p, "made with other settings, architecture, seed or data; train into a new --out or drop --resume"));
        }
        net = crate::nn::read_module(net, &net_p).map_err(|m| ck_err(&net_p, m))?;
        optim = optim
            .load(&opt_p)
            .map_err(|e| ck_err(&opt_p, format!("{e:?}")))?;
        state = s;
    } else if state_p.exists() {
        // A fresh run must not mix with an old checkpoint's best weights.
        let _ = std::fs::remove_file(&state_p);
        let _ = std::fs::remove_file(&best_p);
    }
    // The weight average follows the raw weights from here (a resumed run from its saved shadow).
    let mut ema = if cfg.ema_decay > 0.0 {
        let start = if resumed {
            crate::nn::read_module(net.valid(), &ema_p).map_err(|m| ck_err(&ema_p, m))?
        } else {
            net.valid()
        };
        Some(crate::nn::Ema::new(&start, cfg.ema_decay, state.ema_steps))
    } else {
        None
    };

    let parts = crate::nn::parallel_parts(cfg.batch);
    let started = Instant::now();
    let elapsed0 = state.elapsed_s;
    let stride = cfg.train_stride.max(1);
    let mut stopped = "max_epochs".to_string();
    while state.epochs_done < cfg.max_epochs {
        if state.bad_epochs >= cfg.patience {
            stopped = "early_stopping".into();
            break;
        }
        // The budget is a limit, not a start line: no epoch starts that would end past it
        // (judged by the longest epoch so far, training + held-out evaluation:
        // by the mean, one slower epoch ran a seed-2 Transformer to 1,201 s of 1,200); a fresh
        // run trains at least one epoch.
        let epoch_start = Instant::now();
        let elapsed = elapsed0 + started.elapsed().as_secs_f64();
        let mean_epoch = if state.epochs_done > 0 {
            state.elapsed_s / state.epochs_done as f64
        } else {
            0.0
        };
        if state.epochs_done > 0
            && elapsed + mean_epoch.max(state.longest_epoch_s) > cfg.max_minutes * 60.0
        {
            stopped = "time_budget".into();
            break;
        }
        let epoch = state.epochs_done + 1;
        if job.schedule == LrSchedule::Budget {
            state.lr = budget_lr(
                job.lr,
                epoch,
                cfg.max_epochs,
                cfg.max_minutes * 60.0,
                mean_epoch,
            );
        }
        let mut rng =
            ChaCha8Rng::seed_from_u64(job.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ epoch as u64);
        let offset = rng.random_range(0..stride);
        let mut wins: Vec<usize> = train_wins
            .iter()
            .copied()
            .skip(offset)
            .step_by(stride)
            .collect();
        wins.shuffle(&mut rng);
        let n_batches = wins.len() / cfg.batch;
        // Dropout masks from a per-epoch seed: a resumed run draws what the uninterrupted one would.
        dev.seed(job.seed.wrapping_add(epoch as u64 * 7919));
        let t0 = Instant::now();
        let mut sum = 0.0;
        // Mirror augmentation (drawn per epoch): each window negated with probability ½, or
        // each joint of each window.
        let mirror: Vec<u8> = (0..wins.len())
            .map(|_| match cfg.mirror_augmentation {
                Mirror::Off => 0,
                Mirror::Window => u8::from(rng.random_bool(0.5)) * 0b11_1111,
                Mirror::Joint => rng.random_range(0..64u8),
            })
            .collect();
        for (bi, chunk) in wins.chunks_exact(cfg.batch).enumerate() {
            let bp = chunk.len() / parts;
            let flips = &mirror[bi * cfg.batch..(bi + 1) * cfg.batch];
            let (grads, lv) = crate::nn::mean_grads(&net, &dev, parts, |m, i| {
                let part = &chunk[i * bp..(i + 1) * bp];
                let fl = Some(&flips[i * bp..(i + 1) * bp]);
                let pred = m.forward_tail(
                    windows_tensor_mirrored(&data.x, part, h, &norm, fl, &dev),
                    k,
                );
                alignment_loss(
                    pred,
                    targets_tensor_dense(&data.y, part, f, k, &norm, fl, &dev),
                    cfg,
                )
            });
            if !lv.is_finite() {
                return Err(TrainError::Diverged { epoch });
            }
            sum += lv;
            net = optim.step(state.lr, net, grads);
            if let Some(e) = ema.as_mut() {
                e.update(&net);
            }
            progress(epoch, bi + 1, n_batches, sum / (bi + 1) as f64);
        }
        let secs = t0.elapsed().as_secs_f64();
        // The model judged, kept as the best and shipped: the weight average where there is one.
        let judged = match &ema {
            Some(e) => e.apply(net.valid()),
            None => net.valid(),
        };
        let held = heldout_loss(&judged, data, &norm, cfg);
        if !held.is_finite() {
            return Err(TrainError::Diverged { epoch });
        }
        if held < state.best_loss {
            state.best_loss = held;
            state.best_epoch = epoch;
            state.bad_epochs = 0;
            crate::nn::write_module_atomic(judged.clone(), &best_p)
                .map_err(|m| ck_err(&best_p, m))?;
        } else {
            state.bad_epochs += 1;
            if state.bad_epochs % 2 == 0 && job.schedule == LrSchedule::Plateau {
                state.lr *= 0.5;
            }
        }
        state.curve.push(EpochRecord {
            epoch,
            train_loss: sum / n_batches.max(1) as f64,
            heldout_loss: held,
            lr: state.lr,
            seconds: secs,
            samples_per_s: (n_batches * cfg.batch) as f64 / secs.max(1e-9),
        });
        state.epochs_done = epoch;
        state.elapsed_s = elapsed0 + started.elapsed().as_secs_f64();
        // (The checkpoint writes below, a fraction of a second, are not in it.)
        state.longest_epoch_s = state
            .longest_epoch_s
            .max(epoch_start.elapsed().as_secs_f64());
        crate::nn::write_module_atomic(net.clone(), &net_p).map_err(|m| ck_err(&net_p, m))?;
        if let Some(e) = &ema {
            crate::nn::write_module_atomic(judged, &ema_p).map_err(|m| ck_err(&ema_p, m))?;
            state.ema_steps = e.steps();
        }
        let tmp = opt_p.with_extension("tmp");
        optim
            .save(&tmp)
            .map_err(|e| ck_err(&opt_p, format!("{e:?}")))?;
        std::fs::rename(&tmp, &opt_p).map_err(|e| ck_err(&opt_p, e.to_string()))?;
        let text =
            serde_json::to_string_pretty(&state).map_err(|e| ck_err(&state_p, e.to_string()))?;
        crate::report::write_atomic(&state_p, &text)
            .map_err(|e| ck_err(&state_p, e.to_string()))?;
    }
    if state.epochs_done >= cfg.max_epochs && state.bad_epochs >= cfg.patience {
        stopped = "early_stopping".into();
    }
    let plain = crate::nn::cpu();
    let best = crate::nn::read_module(job.arch.init(h, f, &plain), &best_p)
        .map_err(|m| ck_err(&best_p, m))?;
    let total: f64 = state.curve.iter().map(|c| c.seconds).sum();
    let samples: f64 = state
        .curve
        .iter()
        .map(|c| c.samples_per_s * c.seconds)
        .sum();
    let outcome = TrainOutcome {
        epochs: state.epochs_done,
        best_epoch: state.best_epoch,
        best_heldout_loss: state.best_loss,
        stopped,
        train_seconds: state.elapsed_s,
        samples_per_s: samples / total.max(1e-9),
        resumed,
        curve: state.curve,
    };
    Ok((
        MapperModel {
            spec: ModelSpec::Learned {
                history: h,
                horizon: f,
                arch: job.arch,
            },
            norm,
            net: Some(best),
        },
        outcome,
    ))
}
