//! `calm bench ppo`: where the time of a PPO iteration goes, for the profile's actor + critic.
//! - update: samples/s of the PPO epochs (forward, backward, Adam) at the profile's minibatch;
//! - policy: samples/s of the frozen policy's inference + sampling during collection (on a
//!   synthetic environment that costs nothing, so this is the trainer's own share);
//! - sim: policy steps/s of the simulator's batch of environments (`calm bench sim`, measured by
//!   the CLI and combined here by [`PpoBench::with_sim`]);
//! - collection = policy and sim in series; overall = collection and update in series
//!   (1 / Σ 1/rate), i.e. env steps per second of wall time for whole iterations.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::{EnvError, PolicyArch, Ppo, PpoError, StepResult, VecEnv};
use crate::config::PpoSection;

/// Random observations, zero reward, 100-step episodes.
struct NoiseEnv {
    n: usize,
    od: usize,
    ad: usize,
    t: usize,
    rng: ChaCha8Rng,
}

impl NoiseEnv {
    fn obs(&mut self) -> Vec<f32> {
        (0..self.n * self.od)
            .map(|_| self.rng.random_range(-1.0..1.0))
            .collect()
    }
}

impl VecEnv for NoiseEnv {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn obs_dim(&self) -> usize {
        self.od
    }
    fn act_dim(&self) -> usize {
        self.ad
    }
    fn reset(&mut self) -> Result<Vec<f32>, EnvError> {
        Ok(self.obs())
    }
    fn step(&mut self, _a: &[f32]) -> Result<StepResult, EnvError> {
        self.t += 1;
        let end = self.t.is_multiple_of(100);
        let obs = self.obs();
        Ok(StepResult {
            final_obs: obs.clone(),
            obs,
            reward: vec![0.0; self.n],
            done: vec![end; self.n],
            truncated: vec![end; self.n],
            success: vec![end.then_some(false); self.n],
        })
    }
}

/// The trainer's own share of a PPO iteration: the update and the policy during collection.
#[derive(Debug, Clone, Serialize)]
pub struct PpoBench {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
    pub num_envs: usize,
    pub samples_per_iteration: usize,
    pub minibatch: usize,
    pub epochs: usize,
    pub iterations: usize,
    pub update_samples_per_s: f64,
    pub policy_samples_per_s: f64,
}

/// [`PpoBench`] with a simulator's measured rate beside it: collection = policy and simulator
/// in series, whole iterations = collection and update in series.
#[derive(Debug, Clone, Serialize)]
pub struct IterationBench {
    #[serde(flatten)]
    pub trainer: PpoBench,
    pub sim_policy_steps_per_s: f64,
    pub sim_envs: usize,
    pub collection_steps_per_s: f64,
    pub overall_steps_per_s: f64,
}

impl PpoBench {
    /// Combine with the simulator's policy steps/s measured on `sim_envs` environments.
    pub fn with_sim(self, sim_policy_steps_per_s: f64, sim_envs: usize) -> IterationBench {
        let collection = 1.0 / (1.0 / self.policy_samples_per_s + 1.0 / sim_policy_steps_per_s);
        // Each sample is visited `epochs` times by the update; `update_samples_per_s` counts
        // those visits.
        let update_per_env_step = self.update_samples_per_s / self.epochs as f64;
        IterationBench {
            trainer: self,
            sim_policy_steps_per_s,
            sim_envs,
            collection_steps_per_s: collection,
            overall_steps_per_s: 1.0 / (1.0 / collection + 1.0 / update_per_env_step),
        }
    }
}

/// Time `iterations` PPO iterations (after one warm-up) of the profile's actor + critic on an
/// environment that costs nothing.
pub fn bench_ppo(
    s: &PpoSection,
    obs_dim: usize,
    iterations: usize,
    seed: u64,
) -> Result<PpoBench, PpoError> {
    let arch = PolicyArch {
        obs_dim,
        act_dim: 6,
        hidden: s.hidden.clone(),
        activation: s.activation.clone(),
        init_log_std: s.init_log_std,
    };
    let mut env = NoiseEnv {
        n: s.num_envs,
        od: obs_dim,
        ad: 6,
        t: 0,
        rng: ChaCha8Rng::seed_from_u64(seed),
    };
    let mut ppo = Ppo::new(arch, s.clone(), seed);
    ppo.iterate(&mut env)?; // warm-up
    let (mut up, mut pol) = (0.0, 0.0);
    for _ in 0..iterations.max(1) {
        let st = ppo.iterate(&mut env)?;
        up += st.update_samples_per_s;
        pol += st.collect_steps_per_s;
    }
    let k = iterations.max(1) as f64;
    Ok(PpoBench {
        obs_dim,
        act_dim: 6,
        hidden: s.hidden.clone(),
        num_envs: s.num_envs,
        samples_per_iteration: s.num_envs * s.steps_per_env,
        minibatch: s.num_envs * s.steps_per_env / s.minibatches,
        epochs: s.epochs,
        iterations: iterations.max(1),
        update_samples_per_s: up / k,
        policy_samples_per_s: pol / k,
    })
}
