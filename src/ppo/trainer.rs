//! The PPO trainer: collection with the frozen policy, GAE, and epochs of clipped-surrogate
//! minibatch updates with value clipping, an entropy bonus, gradient-norm clipping and a
//! learning rate adapted to a KL target; checkpoints hold everything a resumed run needs.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::buffer::{gae, Rollout};
use super::normalizer::RunningNorm;
use super::policy::{ActorCritic, PolicyArch};
use super::VecEnv;
use crate::config::PpoSection;
use crate::nn::{tensor1, tensor2, to_vec, Ema};

const LN_2PI: f32 = 1.837_877_1;

#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    #[error("PPO checkpoint '{path}': {message}")]
    Checkpoint { path: String, message: String },
    #[error("PPO checkpoint: {0}")]
    Store(#[from] crate::nn::CheckpointError),
    #[error("PPO policy weights: {0}")]
    Weights(#[from] crate::nn::WeightsError),
    #[error("PPO checkpoint '{path}': {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("PPO checkpoint '{path}': not a trainer state: {source}")]
    Json {
        path: std::path::PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("PPO: {0}")]
    Invalid(String),
    #[error("PPO environment, iteration {iteration}: {source}")]
    Env {
        iteration: usize,
        source: super::EnvError,
    },
}

fn ck(path: &Path, m: impl Into<String>) -> PpoError {
    PpoError::Checkpoint {
        path: path.display().to_string(),
        message: m.into(),
    }
}

/// Per-iteration metrics (one JSONL line each).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IterationStats {
    pub iteration: usize,
    /// Mean return and length of the episodes that ended in this iteration (NaN if none did).
    pub mean_return: f64,
    pub mean_length: f64,
    pub episodes: usize,
    pub success_rate: f64,
    pub kl: f64,
    pub entropy: f64,
    pub lr: f64,
    pub value_loss: f64,
    pub surrogate: f64,
    pub collect_steps_per_s: f64,
    pub update_samples_per_s: f64,
    pub steps_per_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    arch: PolicyArch,
    settings: PpoSection,
    iteration: usize,
    lr: f64,
    norm: RunningNorm,
    /// Running statistics of the GAE returns (absent in older checkpoints: none yet).
    #[serde(default)]
    returns: Option<RunningNorm>,
    rng_seed: [u8; 32],
    rng_word_pos: String,
    /// Updates of the weight average when `settings.ema_decay` is on: `policy.bpk` then holds
    /// the average and `raw.bpk` the trained weights (absent in older checkpoints: none).
    #[serde(default)]
    ema_steps: Option<u64>,
}

/// The trained (not averaged) weights beside an averaged `policy.bpk`.
const RAW_FILE: &str = "raw.bpk";

pub struct Ppo {
    pub arch: PolicyArch,
    pub settings: PpoSection,
    model: ActorCritic,
    optim: ModuleOptimizer,
    pub norm: RunningNorm,
    /// The critic's return scale when `settings.value_normalization` is on: the critic outputs
    /// standardised values, `value = mean + std · critic`.
    returns: RunningNorm,
    pub lr: f64,
    pub iteration: usize,
    rng: ChaCha8Rng,
    dev: Device,
    obs: Vec<f32>,
    ep_return: Vec<f64>,
    ep_len: Vec<usize>,
    /// Critic warm-up: while set, updates fit the value function only (the actor stays as it is,
    /// e.g. after a behaviour-cloning warm start).
    pub actor_frozen: bool,
    /// Keep the observation normaliser fixed (fine-tuning a cloned actor: moving statistics
    /// would shift the inputs it was fitted on).
    pub norm_frozen: bool,
    /// Weight of the anchor term: the mean squared distance between the actor's mean and the
    /// anchor's actions on the rollout's observations (see [`Ppo::iterate_anchored`]).
    pub anchor_coef: f64,
    /// The weight average (`settings.ema_decay` > 0), started at the first PPO update.
    ema: Option<Ema>,
}

/// A reference controller the actor is kept near: raw observation rows `[n, obs_dim]` to
/// actions `[n, act_dim]`.
pub type Anchor<'a> = &'a dyn Fn(&[f32]) -> Vec<f32>;

/// The rows `rows` of a row-major `[n, w]` buffer.
fn gather(src: &[f32], w: usize, rows: &[usize]) -> Vec<f32> {
    rows.iter()
        .flat_map(|&i| src[i * w..(i + 1) * w].iter().copied())
        .collect()
}

fn optimizer(s: &PpoSection) -> ModuleOptimizer {
    AdamConfig::new()
        .with_epsilon(1e-8)
        .with_grad_clipping(Some(GradientClippingConfig::Norm(s.max_grad_norm as f32)))
        .init()
}

impl Ppo {
    pub fn new(arch: PolicyArch, settings: PpoSection, seed: u64) -> Self {
        let dev = crate::nn::cpu_autodiff();
        dev.seed(seed);
        let model = ActorCritic::new(&arch, &dev);
        let _ = model.value(Tensor::zeros([1, arch.obs_dim], &dev)); // materialise lazily-initialised weights now
        let _ = model.mean(Tensor::zeros([1, arch.obs_dim], &dev));
        let norm = RunningNorm::new(arch.obs_dim, settings.obs_clip);
        Ppo {
            returns: RunningNorm::new(1, 1e9),
            optim: optimizer(&settings),
            lr: settings.lr,
            norm,
            model,
            arch,
            settings,
            iteration: 0,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed),
            dev,
            obs: vec![],
            ep_return: vec![],
            ep_len: vec![],
            actor_frozen: false,
            norm_frozen: false,
            anchor_coef: 0.0,
            ema: None,
        }
    }

    /// (mean, std) of the critic's output scale: identity without value normalisation.
    fn value_scale(&self) -> (f32, f32) {
        if self.settings.value_normalization {
            (
                self.returns.mean[0] as f32,
                (self.returns.var[0] + 1e-8).sqrt() as f32,
            )
        } else {
            (0.0, 1.0)
        }
    }

    /// State values in return units for normalised observations `[n, obs_dim]`.
    fn values(&self, policy: &ActorCritic, obs: Vec<f32>, n: usize) -> Vec<f32> {
        let (m, sd) = self.value_scale();
        let x = tensor2(obs, [n, self.arch.obs_dim], &crate::nn::cpu());
        to_vec(policy.value(x))
            .into_iter()
            .map(|v| m + sd * v)
            .collect()
    }

    /// The critic's state values (return units) for raw observations `[n, obs_dim]`.
    pub fn state_values(&self, raw_obs: &[f32]) -> Vec<f32> {
        let n = raw_obs.len() / self.arch.obs_dim;
        self.values(&self.model.valid(), self.norm.apply(raw_obs), n)
    }

    /// The trained weights (plain device), averaged or not: what the rollouts act with.
    pub fn trained_policy(&self) -> ActorCritic {
        self.model.valid()
    }

    /// The frozen policy (plain device) for evaluation and deployment: the weight average
    /// once it runs, else the trained weights.
    pub fn policy(&self) -> ActorCritic {
        match &self.ema {
            Some(e) => e.apply(self.model.valid()),
            None => self.model.valid(),
        }
    }

    /// Deterministic actions (the mean, clipped to [-1, 1]) for raw observations.
    pub fn act_mean(
        policy: &ActorCritic,
        norm: &RunningNorm,
        obs: &[f32],
        obs_dim: usize,
    ) -> Vec<f32> {
        let n = obs.len() / obs_dim;
        let x = tensor2(norm.apply(obs), [n, obs_dim], &crate::nn::cpu());
        to_vec(policy.mean(x))
            .into_iter()
            .map(|a| a.clamp(-1.0, 1.0))
            .collect()
    }

    /// One PPO iteration: collect `steps` per environment, then update.
    pub fn iterate(&mut self, env: &mut dyn VecEnv) -> Result<IterationStats, PpoError> {
        self.iterate_anchored(env, None)
    }

    /// One PPO iteration whose actor loss adds `anchor_coef` × the mean squared distance of the
    /// actor's mean from `anchor`'s actions on the collected observations: fine-tuning that
    /// improves a cloned controller where the advantages say so and otherwise stays near it
    /// (the demonstration-augmented policy gradient of DAPG, with the controller as the
    /// demonstrator on the policy's own states).
    pub fn iterate_anchored(
        &mut self,
        env: &mut dyn VecEnv,
        anchor: Option<Anchor>,
    ) -> Result<IterationStats, PpoError> {
        let iteration = self.iteration + 1;
        let env_err = |source| PpoError::Env { iteration, source };
        let (n, od, ad) = (env.num_envs(), self.arch.obs_dim, self.arch.act_dim);
        if self.obs.len() != n * od {
            self.obs = env.reset().map_err(env_err)?;
            self.ep_return = vec![0.0; n];
            self.ep_len = vec![0; n];
        }
        let s = self.settings.clone();
        let t_steps = s.steps_per_env;
        let plain = crate::nn::cpu();
        let frozen = self.model.valid();
        let log_std: Vec<f32> = to_vec(frozen.log_std());
        let std: Vec<f32> = log_std.iter().map(|l| l.exp()).collect();
        let mut ro = Rollout {
            n,
            t: t_steps,
            ..Default::default()
        };
        let (mut finished_ret, mut finished_len, mut succ, mut ended) = (0.0, 0.0, 0usize, 0usize);
        let t0 = Instant::now();
        for _ in 0..t_steps {
            if !self.norm_frozen {
                self.norm.update(&self.obs);
            }
            let o = self.norm.apply(&self.obs);
            let mean = to_vec(frozen.mean(tensor2(o.clone(), [n, od], &plain)));
            let value = self.values(&frozen, o.clone(), n);
            let mut act = vec![0.0f32; n * ad];
            let mut logp = vec![0.0f32; n];
            for e in 0..n {
                let mut lp = 0.0;
                for k in 0..ad {
                    let eps: f32 = self.rng.sample(StandardNormal);
                    act[e * ad + k] = mean[e * ad + k] + std[k] * eps;
                    lp += -0.5 * eps * eps - log_std[k] - 0.5 * LN_2PI;
                }
                logp[e] = lp;
            }
            let clipped: Vec<f32> = act.iter().map(|a| a.clamp(-1.0, 1.0)).collect();
            let out = env.step(&clipped).map_err(env_err)?;
            let mut rew = out.reward.clone();
            // Time-out bootstrapping: an episode cut by its time limit is not a terminal state.
            let cut: Vec<usize> = (0..n)
                .filter(|&e| out.done[e] && out.truncated[e])
                .collect();
            if !cut.is_empty() {
                let fo: Vec<f32> = cut
                    .iter()
                    .flat_map(|&e| out.final_obs[e * od..(e + 1) * od].to_vec())
                    .collect();
                let v = self.values(&frozen, self.norm.apply(&fo), cut.len());
                for (i, &e) in cut.iter().enumerate() {
                    rew[e] += s.gamma as f32 * v[i];
                }
            }
            for e in 0..n {
                self.ep_return[e] += out.reward[e] as f64;
                self.ep_len[e] += 1;
                if out.done[e] {
                    finished_ret += self.ep_return[e];
                    finished_len += self.ep_len[e] as f64;
                    ended += 1;
                    if out.success[e] == Some(true) {
                        succ += 1;
                    }
                    self.ep_return[e] = 0.0;
                    self.ep_len[e] = 0;
                }
            }
            if let Some(f) = anchor.filter(|_| self.anchor_coef > 0.0) {
                let a = f(&self.obs);
                if a.len() != n * ad || a.iter().any(|v| !v.is_finite()) {
                    return Err(PpoError::Invalid(format!(
                        "anchor gave {} actions (want {} finite values)",
                        a.len(),
                        n * ad
                    )));
                }
                ro.anchor.extend_from_slice(&a);
            }
            ro.obs.extend_from_slice(&o);
            ro.actions.extend_from_slice(&act);
            ro.logp.extend_from_slice(&logp);
            ro.mean.extend_from_slice(&mean);
            ro.values.extend_from_slice(&value);
            ro.rewards.extend_from_slice(&rew);
            ro.dones.extend_from_slice(&out.done);
            self.obs = out.obs;
        }
        let o = self.norm.apply(&self.obs);
        let last_v = self.values(&frozen, o, n);
        let collect_s = t0.elapsed().as_secs_f64();
        let (mut adv, ret) = gae(&ro, &last_v, s.gamma as f32, s.lambda as f32);
        let am = adv.iter().sum::<f32>() / adv.len() as f32;
        let asd = (adv.iter().map(|a| (a - am).powi(2)).sum::<f32>() / adv.len() as f32)
            .sqrt()
            .max(1e-8);
        adv.iter_mut().for_each(|a| *a = (*a - am) / asd);

        // With value normalisation the critic's targets (and the old values its clipping is
        // relative to) are standardised by the return statistics including this batch.
        let (ret, old_values) = if s.value_normalization {
            self.returns.update(&ret);
            let (m, sd) = self.value_scale();
            let z = |xs: &[f32]| xs.iter().map(|v| (v - m) / sd).collect::<Vec<f32>>();
            (z(&ret), z(&ro.values))
        } else {
            (ret, ro.values.clone())
        };
        let t1 = Instant::now();
        let (kl, ent, vl, sl, updates) = self.update(&ro, &adv, &ret, &old_values, &log_std);
        let update_s = t1.elapsed().as_secs_f64();
        self.iteration += 1;
        let samples = (n * t_steps) as f64;
        Ok(IterationStats {
            iteration: self.iteration,
            mean_return: if ended > 0 {
                finished_ret / ended as f64
            } else {
                f64::NAN
            },
            mean_length: if ended > 0 {
                finished_len / ended as f64
            } else {
                f64::NAN
            },
            episodes: ended,
            success_rate: if ended > 0 {
                succ as f64 / ended as f64
            } else {
                f64::NAN
            },
            kl,
            entropy: ent,
            lr: self.lr,
            value_loss: vl,
            surrogate: sl,
            collect_steps_per_s: samples / collect_s.max(1e-9),
            update_samples_per_s: samples * updates as f64 / update_s.max(1e-9),
            steps_per_s: samples / (collect_s + update_s).max(1e-9),
        })
    }

    /// Epochs of minibatch updates; returns mean (KL, entropy, value loss, surrogate) and the
    /// number of passes over the batch.
    fn update(
        &mut self,
        ro: &Rollout,
        adv: &[f32],
        ret: &[f32],
        old_values: &[f32],
        old_log_std: &[f32],
    ) -> (f64, f64, f64, f64, usize) {
        let s = self.settings.clone();
        let (od, ad) = (self.arch.obs_dim, self.arch.act_dim);
        let total = ro.n * ro.t;
        let mb = (total / s.minibatches.max(1)).max(1);
        let mut idx: Vec<usize> = (0..total).collect();
        let (mut kl_sum, mut ent_sum, mut vl_sum, mut sl_sum, mut count) =
            (0.0, 0.0, 0.0, 0.0, 0usize);
        let dev = self.dev.clone();
        let frozen = self.actor_frozen;
        let anchored = !ro.anchor.is_empty();
        let anchor_coef = self.anchor_coef as f32;
        let old_ls = tensor1(old_log_std.to_vec(), &dev).reshape([1, ad]);
        let mut passes = 0;
        'epochs: for _ in 0..s.epochs {
            passes += 1;
            idx.shuffle(&mut self.rng);
            for chunk in idx.chunks_exact(mb) {
                let parts = crate::nn::parallel_parts(chunk.len());
                let kl_cell = std::sync::Mutex::new((0.0f64, 0.0f64, 0.0f64, 0.0f64));
                let (grads, _) =
                    crate::nn::mean_grads(&self.model, &dev, parts, |m: &ActorCritic, p| {
                        let bp = chunk.len() / parts;
                        let rows = &chunk[p * bp..(p + 1) * bp];
                        let obs = tensor2(gather(&ro.obs, od, rows), [bp, od], &dev);
                        let act = tensor2(gather(&ro.actions, ad, rows), [bp, ad], &dev);
                        let old_mu = tensor2(gather(&ro.mean, ad, rows), [bp, ad], &dev);
                        let old_lp = tensor1(gather(&ro.logp, 1, rows), &dev);
                        let a = tensor1(gather(adv, 1, rows), &dev);
                        let r = tensor1(gather(ret, 1, rows), &dev);
                        let old_v = tensor1(gather(old_values, 1, rows), &dev);
                        let mu = m.mean(obs.clone());
                        let anchor_loss = anchored.then(|| {
                            let target = tensor2(gather(&ro.anchor, ad, rows), [bp, ad], &dev);
                            (mu.clone() - target).powi_scalar(2).mean()
                        });
                        let ls = m.log_std().reshape([1, ad]);
                        let inv_var = ls.clone().mul_scalar(-2.0).exp();
                        let z = (act - mu.clone()).powi_scalar(2) * inv_var.clone();
                        let logp = (z.sum_dim(1).reshape([bp]).mul_scalar(-0.5) - ls.clone().sum())
                            .sub_scalar(0.5 * ad as f32 * LN_2PI);
                        let ratio = (logp - old_lp).exp();
                        let s1 = ratio.clone() * a.clone();
                        let s2 = ratio.clamp(1.0 - s.clip as f32, 1.0 + s.clip as f32) * a;
                        let surrogate = s1.min_pair(s2).mean().neg();
                        let v = m.value(obs);
                        let v_clip = old_v.clone()
                            + (v.clone() - old_v).clamp(-s.clip as f32, s.clip as f32);
                        let vloss = (v - r.clone())
                            .powi_scalar(2)
                            .max_pair((v_clip - r).powi_scalar(2))
                            .mean();
                        let entropy = ls
                            .clone()
                            .sum()
                            .add_scalar(0.5 * ad as f32 * (1.0 + LN_2PI));
                        // Exact KL(old ‖ new) of the diagonal Gaussians.
                        let kl = (ls.clone() - old_ls.clone()
                            + ((old_ls.clone().mul_scalar(2.0).exp()
                                + (old_mu - mu).powi_scalar(2))
                                * inv_var)
                                .mul_scalar(0.5))
                        .sub_scalar(0.5)
                        .sum_dim(1)
                        .mean();
                        // Every parameter takes part in the backward pass (with a zero weight when
                        // frozen): burn's autodiff keeps unused leaves as orphan graphs and scans them
                        // on every backward, which made long runs quadratic.
                        let loss = if frozen {
                            vloss.clone().mul_scalar(s.value_coef as f32)
                                + (surrogate.clone() - entropy.clone()).mul_scalar(0.0)
                        } else {
                            surrogate.clone() + vloss.clone().mul_scalar(s.value_coef as f32)
                                - entropy.clone().mul_scalar(s.entropy_coef as f32)
                        };
                        let loss = match anchor_loss {
                            Some(l) if !frozen => loss + l.mul_scalar(anchor_coef),
                            Some(l) => loss + l.mul_scalar(0.0),
                            None => loss,
                        };
                        let sc = |t: Tensor<1>| {
                            to_vec(t.detach()).first().copied().unwrap_or(f32::NAN) as f64
                        };
                        let mut c = kl_cell.lock().unwrap_or_else(|e| e.into_inner());
                        c.0 += sc(kl) / parts as f64;
                        c.1 += sc(entropy) / parts as f64;
                        c.2 += sc(vloss) / parts as f64;
                        c.3 += sc(surrogate) / parts as f64;
                        loss
                    });
                let (kl, ent, vl, sl) = kl_cell.into_inner().unwrap_or_else(|e| e.into_inner());
                // KL-adaptive learning rate (the rsl_rl schedule), skipping an iteration's first
                // minibatch: its KL is zero by construction (the model is the behaviour policy)
                // and raised the rate every iteration.
                if s.kl_target > 0.0 && kl.is_finite() && !frozen && count > 0 {
                    if kl > 2.0 * s.kl_target {
                        self.lr = (self.lr / 1.5).max(s.lr_min);
                    } else if kl < 0.5 * s.kl_target {
                        self.lr = (self.lr * 1.5).min(s.lr_max);
                    }
                }
                kl_sum += kl;
                ent_sum += ent;
                vl_sum += vl;
                sl_sum += sl;
                count += 1;
                // KL early stop: the policy has moved far enough this iteration (the KL is
                // measured before this minibatch's step, against the behaviour policy); the
                // rate has been lowered above.
                if !frozen && s.kl_stop > 0.0 && s.kl_target > 0.0 && kl > s.kl_stop * s.kl_target {
                    break 'epochs;
                }
                self.model = self.optim.step(self.lr, self.model.clone(), grads);
                // An average once started keeps following (a resume with ema_decay 0 would
                // otherwise evaluate a stale one).
                if self.ema.is_some() || s.ema_decay > 0.0 {
                    self.ema
                        .get_or_insert_with(|| Ema::new(&self.model, s.ema_decay, 0))
                        .update(&self.model);
                }
            }
        }
        let c = count.max(1) as f64;
        (kl_sum / c, ent_sum / c, vl_sum / c, sl_sum / c, passes)
    }

    /// Behaviour cloning: fit the actor's mean to `targets` (actions in [-1, 1]) for raw
    /// observations `obs` by minibatch MSE, after merging `obs` into the running normaliser.
    /// The critic and the log-std are untouched; the PPO optimiser state is reset afterwards.
    /// Returns the mean squared error of the last epoch.
    pub fn behaviour_clone(
        &mut self,
        obs: &[f32],
        targets: &[f32],
        epochs: usize,
        batch: usize,
        lr: f64,
    ) -> Result<f64, PpoError> {
        let (od, ad) = (self.arch.obs_dim, self.arch.act_dim);
        let n = obs.len() / od;
        if n == 0 || obs.len() != n * od || targets.len() != n * ad {
            return Err(PpoError::Invalid(format!("behaviour cloning needs [n, {od}] observations and [n, {ad}] targets; got {} and {}", obs.len(), targets.len())));
        }
        if let Some(i) = obs.iter().chain(targets).position(|v| !v.is_finite()) {
            return Err(PpoError::Invalid(format!(
                "behaviour-cloning data value {i} is not finite"
            )));
        }
        self.norm.update(obs);
        let x = self.norm.apply(obs);
        let dev = self.dev.clone();
        let mut optim = optimizer(&self.settings);
        let mut idx: Vec<usize> = (0..n).collect();
        let b = batch.clamp(1, n);
        let mut last = f64::NAN;
        for _ in 0..epochs {
            idx.shuffle(&mut self.rng);
            let (mut sum, mut count) = (0.0, 0usize);
            for chunk in idx.chunks_exact(b) {
                let parts = crate::nn::parallel_parts(chunk.len());
                let cell = std::sync::Mutex::new(0.0f64);
                let (grads, _) =
                    crate::nn::mean_grads(&self.model, &dev, parts, |m: &ActorCritic, p| {
                        let bp = chunk.len() / parts;
                        let rows = &chunk[p * bp..(p + 1) * bp];
                        let x = tensor2(gather(&x, od, rows), [bp, od], &dev);
                        let t = gather(targets, ad, rows);
                        let mu = m.mean(x.clone());
                        // Critic and log-std take part with zero weight (see `update`: no orphan graphs).
                        #[allow(clippy::single_range_in_vec_init)]
                        // burn's slice: one range per axis
                        let first = x.slice([0..1]);
                        let anchor = (m.value(first).sum() + m.log_std().sum()).mul_scalar(0.0);
                        let loss = (mu - tensor2(t, [bp, ad], &dev)).powi_scalar(2).mean() + anchor;
                        *cell.lock().unwrap_or_else(|e| e.into_inner()) +=
                            to_vec(loss.clone().detach())[0] as f64 / parts as f64;
                        loss
                    });
                self.model = optim.step(lr, self.model.clone(), grads);
                sum += cell.into_inner().unwrap_or_else(|e| e.into_inner());
                count += 1;
            }
            last = sum / count.max(1) as f64;
        }
        self.optim = optimizer(&self.settings);
        Ok(last)
    }

    /// Set the log standard deviation of every action dimension (e.g. a narrow exploration
    /// noise around a behaviour-cloned mean).
    pub fn set_log_std(&mut self, log_std: f64) {
        self.model = self.model.clone().with_log_std(log_std as f32);
    }

    // ---- checkpoints ----

    /// Write the policy, optimiser and trainer state (`state.json`) into `dir` (created): a
    /// teacher folder, or the folder a [`crate::nn::Checkpoint`] save is filling. With the
    /// weight average running, `policy.bpk` is the average (what is evaluated and shipped) and
    /// `raw.bpk` the trained weights a resumed run continues from.
    pub fn save(&self, dir: &Path) -> Result<(), PpoError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| PpoError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let raw = dir.join(RAW_FILE);
        match &self.ema {
            Some(e) => {
                crate::nn::write_module_atomic(
                    e.apply(self.model.clone()),
                    &dir.join("policy.bpk"),
                )?;
                crate::nn::write_module_atomic(self.model.clone(), &raw)?;
            }
            None => {
                crate::nn::write_module_atomic(self.model.clone(), &dir.join("policy.bpk"))?;
                if raw.exists() {
                    std::fs::remove_file(&raw).map_err(io(&raw))?;
                }
            }
        }
        let op = dir.join("optim.bpk");
        let tmp = op.with_extension("tmp");
        self.optim
            .save(&tmp)
            .map_err(|e| ck(&op, format!("{e:?}")))?;
        std::fs::rename(&tmp, &op).map_err(io(&op))?;
        let st = State {
            arch: self.arch.clone(),
            settings: self.settings.clone(),
            iteration: self.iteration,
            lr: self.lr,
            norm: self.norm.clone(),
            returns: Some(self.returns.clone()),
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            ema_steps: self.ema.as_ref().map(Ema::steps),
        };
        let p = dir.join(crate::nn::STATE_FILE);
        let text = serde_json::to_string_pretty(&st).map_err(|source| PpoError::Json {
            path: p.clone(),
            source,
        })?;
        crate::report::write_atomic(&p, &text).map_err(io(&p))
    }

    fn read_state(dir: &Path) -> Result<State, PpoError> {
        let p = dir.join(crate::nn::STATE_FILE);
        let text = std::fs::read_to_string(&p).map_err(|source| PpoError::Io {
            path: p.clone(),
            source,
        })?;
        let st: State = serde_json::from_str(&text).map_err(|source| PpoError::Json {
            path: p.clone(),
            source,
        })?;
        for n in std::iter::once(&st.norm).chain(&st.returns) {
            n.validate().map_err(|e| match e {
                PpoError::Invalid(m) => ck(&p, m),
                other => other,
            })?;
        }
        Ok(st)
    }

    /// Load a policy folder for inference (weights, normaliser, architecture; no optimiser
    /// state needed): `policy.bpk` + `state.json`.
    pub fn load_policy(dir: &Path) -> Result<(ActorCritic, RunningNorm, PolicyArch), PpoError> {
        let p = dir.join(crate::nn::STATE_FILE);
        let st = Self::read_state(dir)?;
        if st.norm.dim() != st.arch.obs_dim {
            return Err(ck(
                &p,
                format!(
                    "normaliser has {} values, the policy takes {}",
                    st.norm.dim(),
                    st.arch.obs_dim
                ),
            ));
        }
        let fresh = Ppo::new(st.arch.clone(), st.settings.clone(), 0);
        let model = crate::nn::read_module(fresh.model, &dir.join("policy.bpk"))?;
        Ok((model.valid(), st.norm, st.arch))
    }

    /// Resume from a checkpoint folder; the architecture and settings must match.
    pub fn load(dir: &Path, arch: &PolicyArch, settings: &PpoSection) -> Result<Self, PpoError> {
        let p = dir.join(crate::nn::STATE_FILE);
        let st = Self::read_state(dir)?;
        if &st.arch != arch {
            return Err(ck(
                &p,
                "made for another policy architecture or observation/action size",
            ));
        }
        let mut me = Ppo::new(st.arch.clone(), settings.clone(), 0);
        let policy = crate::nn::read_module(me.model.clone(), &dir.join("policy.bpk"))?;
        match st.ema_steps {
            // The average is `policy.bpk`; training continues from the raw weights.
            Some(steps) => {
                me.model = crate::nn::read_module(me.model, &dir.join(RAW_FILE))?;
                let decay = if settings.ema_decay > 0.0 {
                    settings.ema_decay
                } else {
                    st.settings.ema_decay
                };
                me.ema = Some(Ema::new(&policy, decay, steps));
            }
            None => me.model = policy,
        }
        me.optim = optimizer(settings)
            .load(dir.join("optim.bpk"))
            .map_err(|e| ck(&dir.join("optim.bpk"), format!("{e:?}")))?;
        me.iteration = st.iteration;
        me.lr = st.lr;
        me.norm = st.norm;
        if let Some(r) = st.returns {
            me.returns = r;
        }
        me.rng = ChaCha8Rng::from_seed(st.rng_seed);
        me.rng.set_word_pos(
            st.rng_word_pos
                .parse()
                .map_err(|_| ck(&p, "rng_word_pos is not a number"))?,
        );
        Ok(me)
    }
}
