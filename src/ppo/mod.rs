//! PPO on burn for the privileged teachers (issue 7): a Gaussian MLP actor and critic, running
//! observation normalisation, GAE with time-out bootstrapping, the clipped surrogate with value
//! clipping and an entropy bonus, a KL-adaptive learning rate, gradient-norm clipping, and
//! checkpoints that resume exactly. Environments implement [`VecEnv`] (the trainer's test task, a
//! point mass, lives with the tests).

pub mod bench;
mod buffer;
mod normalizer;
mod policy;
mod trainer;

pub use buffer::{gae, Rollout};
pub use normalizer::RunningNorm;
pub use policy::{ActorCritic, PolicyArch};
pub use trainer::{Anchor, IterationStats, Ppo, PpoError};

/// A batch of environments stepped together; actions are in [-1, 1] per dimension (the
/// environment scales them), observations are raw (the trainer normalises).
pub trait VecEnv {
    fn num_envs(&self) -> usize;
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Reset every environment; observations, row-major `[num_envs, obs_dim]`.
    fn reset(&mut self) -> Result<Vec<f32>, EnvError>;
    /// Step all environments; finished ones reset automatically.
    fn step(&mut self, actions: &[f32]) -> Result<StepResult, EnvError>;
}

/// An environment that could not reset or step (a simulator error, bad actions): the trainer
/// stops with it instead of panicking.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct EnvError(pub String);

pub struct StepResult {
    /// Observations after the step (after the automatic reset for finished environments).
    pub obs: Vec<f32>,
    pub reward: Vec<f32>,
    /// The episode ended (terminal state or time limit).
    pub done: Vec<bool>,
    /// Of the ended ones: ended by the time limit (the value of `final_obs` is bootstrapped).
    pub truncated: Vec<bool>,
    /// Observations at the end of the step before any reset (equal to `obs` where not done).
    pub final_obs: Vec<f32>,
    /// Per environment, `Some(success)` when its episode ended this step.
    pub success: Vec<Option<bool>>,
}
