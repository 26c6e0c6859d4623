//! Training of the learned mappers: AdamW on the multistep current-alignment loss (Huber +
//! λ_Δ·first differences + λ_Δ²·second differences, on normalised currents), shuffled windows
//! from the training 80 %, the held-out loss after every epoch, early stopping with the best
//! weights kept, the learning rate halved after two epochs without improvement (or the budget
//! schedule), weight averaging, a checkpoint (weights, optimiser, averaged weights, curve,
//! counters; [`crate::nn::Checkpoint`]) after every epoch, and `resume` after a kill.
//!
//! [`train`] runs the steps in order: [`check_job`], [`Session::start`] (fresh or resumed),
//! then per epoch [`Session::train_epoch`] and [`Session::end_epoch`], and [`Session::finish`].

use std::path::PathBuf;
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::tensor::Tensor;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::batch::{targets_tensor, targets_tensor_dense, windows_tensor, windows_tensor_mirrored};
use super::dataset::{Dilation, Encoding, MapperData, Normalization};
use super::folder::MapperModel;
use super::nets::{Arch, Net, Recipe, WindowShape};
use crate::config::MapperSection;
use crate::config::{LrSchedule, Mirror};
use crate::nn::{Checkpoint, CheckpointError, CheckpointWriter, Ema, WeightsError};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(
        "mapper training: {samples} samples give {windows} training windows of \
         {history}+{horizon}: too few (need ≥ one batch of {batch} and a held-out part)"
    )]
    TooFewWindows {
        samples: usize,
        windows: usize,
        history: usize,
        horizon: usize,
        batch: usize,
    },
    #[error(
        "mapper training: dense supervision over {positions} positions: needs 1..={history} \
         (the window's consecutive newest rows), and 1 for the MLP or a patched Transformer"
    )]
    DensePositions { positions: usize, history: usize },
    #[error(
        "mapper checkpoint '{path}': made with other settings, architecture, seed or data; \
         train into a new --out or drop --resume"
    )]
    OtherRun { path: PathBuf },
    #[error("mapper checkpoint: {0}")]
    Checkpoint(#[from] CheckpointError),
    #[error("mapper checkpoint weights: {0}")]
    Weights(#[from] WeightsError),
    #[error("mapper checkpoint '{path}': optimiser state: {message}")]
    Optimizer { path: PathBuf, message: String },
    #[error("mapper training diverged at epoch {epoch}: the loss is not finite")]
    Diverged { epoch: usize },
    #[error("mapper training: {0}")]
    Model(#[from] super::kind::InvalidModel),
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

/// Why a run stopped (a resumed run continues the last).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// `patience` epochs without a better held-out loss.
    EarlyStopping,
    /// The epoch budget (`max_epochs`, the model's own where set) trained.
    MaxEpochs,
    /// The next epoch would end past the `max_minutes` safety cap (a result that depends on
    /// the machine's speed and load).
    TimeBudget,
}

impl StopReason {
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::EarlyStopping => "early_stopping",
            StopReason::MaxEpochs => "max_epochs",
            StopReason::TimeBudget => "time_budget",
        }
    }
}

/// What a finished (or budget-stopped) run reports.
#[derive(Debug, Clone, Serialize)]
pub struct TrainOutcome {
    pub epochs: usize,
    pub best_epoch: usize,
    pub best_heldout_loss: f64,
    pub stopped: StopReason,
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
    /// The learning-rate schedule (the profile's, or the model's own: `Recipe::for_kind`).
    pub schedule: LrSchedule,
    /// The epoch budget (the profile's, or the model's own: `Recipe::for_kind`).
    pub max_epochs: usize,
    pub cfg: &'a MapperSection,
    pub seed: u64,
    /// Checkpoint folder (created).
    pub checkpoint: PathBuf,
    pub resume: bool,
}

/// Progress callback: (epoch, batches done, batches in the epoch, running loss).
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize, usize, f64);

/// Files of a mapper checkpoint.
const NET: &str = "net.bpk";
const OPTIM: &str = "optim.bpk";
const BEST: &str = "best.bpk";
const EMA: &str = "ema.bpk";

/// Per-joint loss weights σ_j^p scaled to mean 1 (`[mapper] joint_weight_power` p, σ_j the
/// joint's current standard deviation in `norm`); `None` at p = 0, where the joints weigh alike.
pub fn joint_weights(norm: &Normalization, power: f64) -> Option<[f32; 6]> {
    if power == 0.0 {
        return None;
    }
    let raw: [f64; 6] = std::array::from_fn(|j| norm.y_std[j].powf(power));
    let mean = raw.iter().sum::<f64>() / 6.0;
    Some(std::array::from_fn(|j| (raw[j] / mean) as f32))
}

/// The loss on normalised forecasts `[B, F, 6]`, each joint's terms scaled by `weights`
/// (`joint_weights`; `None`: alike).
pub fn alignment_loss(
    pred: Tensor<3>,
    target: Tensor<3>,
    cfg: &MapperSection,
    weights: Option<&[f32; 6]>,
) -> Tensor<1> {
    let d = cfg.huber_delta as f32;
    let w = weights.map(|w| crate::nn::tensor3(w.to_vec(), [1, 1, 6], &pred.device()));
    let huber = |e: Tensor<3>| {
        let a = e.abs();
        let q = a.clone().clamp_max(d);
        let h = (q.clone() * q.clone()).mul_scalar(0.5) + (a - q).mul_scalar(d);
        match &w {
            Some(w) => (h * w.clone()).mean(),
            None => h.mean(),
        }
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
fn heldout_loss(
    net: &Net,
    data: &MapperData,
    norm: &Normalization,
    weights: Option<&[f32; 6]>,
    cfg: &MapperSection,
) -> f64 {
    let dev = crate::nn::cpu();
    let span = norm.span(cfg.history);
    let all = data.held_windows(span, cfg.horizon, 1).len();
    let wins = data.held_windows(span, cfg.horizon, cfg.eval_stride_for(all));
    let (mut sum, mut n) = (0.0, 0usize);
    for chunk in wins.chunks(256) {
        let pred = net.forward(windows_tensor(&data.x, chunk, cfg.history, norm, &dev));
        let l = scalar(alignment_loss(
            pred,
            targets_tensor(&data.y, chunk, cfg.horizon, norm, None, &dev),
            cfg,
            weights,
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
    window: WindowShape,
    horizon: usize,
    seed: u64,
    dev: &burn::tensor::Device,
) -> Net {
    dev.seed(seed);
    let net = arch.init(window, horizon, dev);
    let _ = net.forward(Tensor::zeros([1, window.rows, window.width], dev));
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

/// The budget schedule's lr for `epoch` (1-based): linear decay to zero over the run's
/// `epochs` (its epoch budget), never below half the last step. It depends on epochs only, so a
/// run follows the same trajectory on a busy machine as on a quiet one.
pub fn budget_lr(lr: f64, epoch: usize, epochs: usize) -> f64 {
    let total = epochs.max(1);
    lr * (1.0 - (epoch.saturating_sub(1) as f64 / total as f64))
        .max(0.0)
        .max(0.5 / total as f64)
}

/// The window's rows as `[mapper]` lays them out (`history_recent`, `history_step`).
pub fn dilation(cfg: &MapperSection) -> Dilation {
    match cfg.history_step {
        0 | 1 => Dilation::CONTIGUOUS,
        step => Dilation {
            recent: cfg.history_recent.unwrap_or(cfg.history),
            step,
        },
    }
}

/// The load channels' velocity for a model of `arch`, as its [`Recipe`] resolves it (`None` =
/// none).
pub fn load_channels(cfg: &MapperSection, arch: &Arch) -> Option<f64> {
    Recipe::for_kind(arch.kind(), cfg).load_channels
}

/// Reject a job the data cannot train: too few windows, or dense supervision out of range.
pub fn check_job(job: &TrainJob) -> Result<Vec<usize>, TrainError> {
    let (cfg, data) = (job.cfg, job.data);
    let (h, f) = (cfg.history, cfg.horizon);
    let d = dilation(cfg);
    let span = d.span(h);
    let train_wins = data.train_windows(span, f, 1);
    if train_wins.len() < cfg.batch || data.held_windows(span, f, 1).is_empty() {
        return Err(TrainError::TooFewWindows {
            samples: data.len(),
            windows: train_wins.len(),
            history: h,
            horizon: f,
            batch: cfg.batch,
        });
    }
    job.arch.validate(h)?;
    let k = job.dense;
    let consecutive = d.consecutive(h);
    // The MLP and a patched Transformer forecast from the window's final token only.
    let one_token = matches!(
        job.arch,
        Arch::Mlp { .. } | Arch::Transformer { patch: 2.., .. }
    );
    if k == 0 || k > consecutive || (k > 1 && one_token) {
        return Err(TrainError::DensePositions {
            positions: k,
            history: consecutive,
        });
    }
    Ok(train_wins)
}

/// What a checkpoint must agree with: everything that shapes the trajectory (stopping criteria
/// may change on resume).
fn fingerprint(job: &TrainJob) -> Fingerprint {
    let cfg = job.cfg;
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
        if job.dense > 1 {
            m.insert("dense_positions".into(), job.dense.into());
        }
        // The schedule this model trains under; the default leaves the fingerprints of
        // checkpoints that predate the setting.
        m.remove("lr_schedule");
        if job.schedule != LrSchedule::Plateau {
            m.insert(
                "lr_schedule".into(),
                serde_json::to_value(job.schedule).unwrap_or_default(),
            );
            // The budget schedule's decay is laid out over the epoch budget.
            m.insert("budget_epochs".into(), job.max_epochs.into());
        }
        // Window caps: unset leaves older fingerprints as they were.
        for k in ["epoch_windows", "eval_windows"] {
            if m.get(k).is_some_and(|v| v.is_null()) {
                m.remove(k);
            }
        }
        // Likewise a contiguous window.
        if cfg.history_step <= 1 {
            m.remove("history_step");
            m.remove("history_recent");
        }
        // Likewise no hysteresis channels.
        if cfg.hysteresis_widths.is_empty() {
            m.remove("hysteresis_widths");
        }
        // The load channels this model reads; none leaves older fingerprints as they were.
        m.remove("load_channel_velocity");
        if let Some(v) = load_channels(cfg, &job.arch) {
            m.insert("load_channel_velocity".into(), v.into());
        }
        // Likewise weight averaging: off leaves older fingerprints as they were.
        if cfg.ema_decay == 0.0 {
            m.remove("ema_decay");
        }
        // Likewise joints weighed alike.
        if cfg.joint_weight_power == 0.0 {
            m.remove("joint_weight_power");
        }
    }
    Fingerprint {
        arch: job.arch.clone(),
        lr: job.lr,
        seed: job.seed,
        samples: job.data.len(),
        settings,
    }
}

type Optim = ModuleOptimizer;

fn optimizer(cfg: &MapperSection) -> Optim {
    AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(cfg.weight_decay as f32)
        .with_grad_clipping(Some(GradientClippingConfig::Norm(cfg.grad_clip as f32)))
        .init()
}

/// One training run in progress: the network, its optimiser and weight average, the counters,
/// and the checkpoint they are saved to.
pub struct Session<'a> {
    job: &'a TrainJob<'a>,
    norm: Normalization,
    /// The loss's per-joint weights, from `norm` (`joint_weights`).
    weights: Option<[f32; 6]>,
    net: Net,
    optim: Optim,
    ema: Option<Ema>,
    state: State,
    ck: Checkpoint,
    resumed: bool,
    started: Instant,
    elapsed0: f64,
    dev: burn::tensor::Device,
}

impl<'a> Session<'a> {
    /// A fresh run (initial weights from the seed, the skip from the linear baseline), or the
    /// checkpoint's run when `job.resume` finds one made with the same fingerprint.
    pub fn start(job: &'a TrainJob<'a>) -> Result<Self, TrainError> {
        let cfg = job.cfg;
        let (h, f, k) = (cfg.history, cfg.horizon, job.dense);
        let data = job.data;
        // Positions relative to the first supervised token, so none of them sees its own future.
        let norm = data.normalization_for(&Encoding {
            velocity_scale: Some(cfg.velocity_scale),
            history: h,
            relative_positions: cfg.relative_positions,
            anchor_lag: if cfg.relative_positions { k - 1 } else { 0 },
            dilation: dilation(cfg),
            hysteresis_widths: cfg.hysteresis_widths.clone(),
            load_channel_velocity: load_channels(cfg, &job.arch),
        });
        let fingerprint = fingerprint(job);
        let ck = Checkpoint::new(&job.checkpoint);
        let dev = crate::nn::cpu_autodiff();
        let (gain, bias) = skip_from_linear(&super::linear::LinearMapper::fit(data), &norm);
        let window = WindowShape {
            rows: h,
            width: norm.row_width(),
        };
        let mut net = init_net(&job.arch, window, f, job.seed, &dev).with_skip(gain, bias);
        let mut optim = optimizer(cfg);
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
        let resume_from = ck.resume_point().filter(|_| job.resume);
        let resumed = resume_from.is_some();
        let mut ema_start = None;
        if resume_from.is_some() {
            let (dir, s): (_, State) = ck.read_state()?;
            if s.fingerprint != fingerprint {
                return Err(TrainError::OtherRun {
                    path: dir.join(crate::nn::STATE_FILE),
                });
            }
            net = crate::nn::read_module(net, &dir.join(NET))?;
            let op = dir.join(OPTIM);
            optim = optim.load(&op).map_err(|e| TrainError::Optimizer {
                path: op,
                message: format!("{e:?}"),
            })?;
            if cfg.ema_decay > 0.0 {
                ema_start = Some(crate::nn::read_module(net.valid(), &dir.join(EMA))?);
            }
            state = s;
        } else {
            // A fresh run must not mix with an old checkpoint's best weights.
            ck.clear();
        }
        // The weight average follows the raw weights from here (a resumed run from its saved
        // shadow).
        let ema = (cfg.ema_decay > 0.0).then(|| {
            let start = ema_start.unwrap_or_else(|| net.valid());
            Ema::new(&start, cfg.ema_decay, state.ema_steps)
        });
        let elapsed0 = state.elapsed_s;
        Ok(Session {
            job,
            weights: joint_weights(&norm, cfg.joint_weight_power),
            norm,
            net,
            optim,
            ema,
            state,
            ck,
            resumed,
            started: Instant::now(),
            elapsed0,
            dev,
        })
    }

    /// Why the run stops before the next epoch, if it does. The budget is a limit, not a start
    /// line: no epoch starts that would end past it (judged by the longest epoch so far,
    /// training + held-out evaluation: by the mean, one slower epoch ran a seed-2 Transformer
    /// to 1,201 s of 1,200); a fresh run trains at least one epoch.
    fn stop_before_next(&self) -> Option<StopReason> {
        let cfg = self.job.cfg;
        if self.state.epochs_done >= self.job.max_epochs {
            return Some(StopReason::MaxEpochs);
        }
        if self.state.bad_epochs >= cfg.patience {
            return Some(StopReason::EarlyStopping);
        }
        let elapsed = self.elapsed0 + self.started.elapsed().as_secs_f64();
        if self.state.epochs_done > 0
            && elapsed + self.mean_epoch_s().max(self.state.longest_epoch_s)
                > cfg.max_minutes * 60.0
        {
            return Some(StopReason::TimeBudget);
        }
        None
    }

    fn mean_epoch_s(&self) -> f64 {
        if self.state.epochs_done > 0 {
            self.state.elapsed_s / self.state.epochs_done as f64
        } else {
            0.0
        }
    }

    /// One epoch of AdamW steps over shuffled (and mirrored) training windows; returns the mean
    /// training loss and the windows trained on.
    pub fn train_epoch(
        &mut self,
        epoch: usize,
        train_wins: &[usize],
        progress: Progress,
    ) -> Result<(f64, usize), TrainError> {
        let (job, cfg) = (self.job, self.job.cfg);
        let (h, f, k) = (cfg.history, cfg.horizon, job.dense);
        if job.schedule == LrSchedule::Budget {
            self.state.lr = budget_lr(job.lr, epoch, job.max_epochs);
        }
        let mut rng =
            ChaCha8Rng::seed_from_u64(job.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ epoch as u64);
        let stride = cfg.train_stride_for(train_wins.len());
        let offset = rng.random_range(0..stride);
        let mut wins: Vec<usize> = train_wins
            .iter()
            .copied()
            .skip(offset)
            .step_by(stride)
            .collect();
        wins.shuffle(&mut rng);
        let n_batches = wins.len() / cfg.batch;
        // Dropout masks from a per-epoch seed: a resumed run draws what the uninterrupted one
        // would.
        self.dev.seed(job.seed.wrapping_add(epoch as u64 * 7919));
        // Mirror augmentation (drawn per epoch): each window negated with probability ½, or
        // each joint of each window.
        let mirror: Vec<u8> = (0..wins.len())
            .map(|_| match cfg.mirror_augmentation {
                Mirror::Off => 0,
                Mirror::Window => u8::from(rng.random_bool(0.5)) * 0b11_1111,
                Mirror::Joint => rng.random_range(0..64u8),
            })
            .collect();
        let parts = crate::nn::parallel_parts(cfg.batch);
        let (data, norm, dev) = (job.data, &self.norm, &self.dev);
        let weights = self.weights.as_ref();
        let mut sum = 0.0;
        for (bi, chunk) in wins.chunks_exact(cfg.batch).enumerate() {
            let bp = chunk.len() / parts;
            let flips = &mirror[bi * cfg.batch..(bi + 1) * cfg.batch];
            let (grads, lv) = crate::nn::mean_grads(&self.net, dev, parts, |m, i| {
                let part = &chunk[i * bp..(i + 1) * bp];
                let fl = Some(&flips[i * bp..(i + 1) * bp]);
                let pred =
                    m.forward_tail(windows_tensor_mirrored(&data.x, part, h, norm, fl, dev), k);
                alignment_loss(
                    pred,
                    targets_tensor_dense(&data.y, part, f, k, norm, fl, dev),
                    cfg,
                    weights,
                )
            });
            if !lv.is_finite() {
                return Err(TrainError::Diverged { epoch });
            }
            sum += lv;
            self.net = self.optim.step(self.state.lr, self.net.clone(), grads);
            if let Some(e) = self.ema.as_mut() {
                e.update(&self.net);
            }
            progress(epoch, bi + 1, n_batches, sum / (bi + 1) as f64);
        }
        Ok((sum / n_batches.max(1) as f64, n_batches * cfg.batch))
    }

    /// After an epoch: judge the (averaged) weights on the held-out windows, keep the best,
    /// adapt the learning rate, record the epoch and save the checkpoint.
    pub fn end_epoch(
        &mut self,
        epoch: usize,
        train_loss: f64,
        train_s: f64,
        samples: usize,
        epoch_start: Instant,
    ) -> Result<(), TrainError> {
        let (job, cfg) = (self.job, self.job.cfg);
        // The model judged, kept as the best and shipped: the weight average where there is one.
        let judged = match &self.ema {
            Some(e) => e.apply(self.net.valid()),
            None => self.net.valid(),
        };
        let held = heldout_loss(&judged, job.data, &self.norm, self.weights.as_ref(), cfg);
        if !held.is_finite() {
            return Err(TrainError::Diverged { epoch });
        }
        let improved = held < self.state.best_loss;
        if improved {
            self.state.best_loss = held;
            self.state.best_epoch = epoch;
            self.state.bad_epochs = 0;
        } else {
            self.state.bad_epochs += 1;
            if self.state.bad_epochs.is_multiple_of(2) && job.schedule == LrSchedule::Plateau {
                self.state.lr *= 0.5;
            }
        }
        self.state.curve.push(EpochRecord {
            epoch,
            train_loss,
            heldout_loss: held,
            lr: self.state.lr,
            seconds: train_s,
            samples_per_s: samples as f64 / train_s.max(1e-9),
        });
        self.state.epochs_done = epoch;
        self.state.elapsed_s = self.elapsed0 + self.started.elapsed().as_secs_f64();
        // (The checkpoint write below, a fraction of a second, is not in it.)
        self.state.longest_epoch_s = self
            .state
            .longest_epoch_s
            .max(epoch_start.elapsed().as_secs_f64());
        if let Some(e) = &self.ema {
            self.state.ema_steps = e.steps();
        }
        let (net, optim, state, ema) = (&self.net, &self.optim, &self.state, self.ema.is_some());
        self.ck
            .save(|w: &CheckpointWriter| -> Result<(), TrainError> {
                crate::nn::write_module_atomic(net.clone(), &w.path(NET))?;
                let op = w.path(OPTIM);
                optim.save(&op).map_err(|e| TrainError::Optimizer {
                    path: op.clone(),
                    message: format!("{e:?}"),
                })?;
                if improved {
                    crate::nn::write_module_atomic(judged.clone(), &w.path(BEST))?;
                } else {
                    w.carry(BEST)?;
                }
                if ema {
                    crate::nn::write_module_atomic(judged.clone(), &w.path(EMA))?;
                }
                w.state(state)?;
                Ok(())
            })
    }

    /// The best weights as the trained model, and the run's outcome.
    pub fn finish(self, stopped: StopReason) -> Result<(MapperModel, TrainOutcome), TrainError> {
        let cfg = self.job.cfg;
        let (h, f) = (cfg.history, cfg.horizon);
        let plain = crate::nn::cpu();
        let dir = self
            .ck
            .resume_point()
            .unwrap_or_else(|| self.ck.dir().to_path_buf());
        let window = WindowShape {
            rows: h,
            width: self.norm.row_width(),
        };
        let best = crate::nn::read_module(self.job.arch.init(window, f, &plain), &dir.join(BEST))?;
        let state = self.state;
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
            resumed: self.resumed,
            curve: state.curve,
        };
        let model = MapperModel::Learned {
            history: h,
            horizon: f,
            arch: self.job.arch.clone(),
            norm: self.norm,
            net: best,
        };
        Ok((model, outcome))
    }
}

/// Train a learned mapper: the steps of the module documentation, in order.
pub fn train(job: TrainJob, progress: Progress) -> Result<(MapperModel, TrainOutcome), TrainError> {
    let train_wins = check_job(&job)?;
    let mut s = Session::start(&job)?;
    let stopped = loop {
        if let Some(why) = s.stop_before_next() {
            break why;
        }
        let epoch_start = Instant::now();
        let epoch = s.state.epochs_done + 1;
        let t0 = Instant::now();
        let (loss, samples) = s.train_epoch(epoch, &train_wins, progress)?;
        let secs = t0.elapsed().as_secs_f64();
        s.end_epoch(epoch, loss, secs, samples, epoch_start)?;
    };
    // A run that reached max_epochs with its patience spent stopped early.
    let stopped = if s.state.epochs_done >= job.max_epochs && s.state.bad_epochs >= job.cfg.patience
    {
        StopReason::EarlyStopping
    } else {
        stopped
    };
    s.finish(stopped)
}
