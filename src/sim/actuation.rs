//! What stands between a commanded joint target and the engine's PD, and between the engine's
//! torque and a measured motor current. The nominal simulator has nothing there (the PD tracks
//! the command, the current is τ^sim / k_drive); the hardware twin plugs its actuator effects in
//! through [`Actuation`], so the same policy-rate environment runs on either.

use std::sync::Arc;

use super::params::EpisodeParams;
use super::world::SimWorld;
use crate::config::Config;
use crate::robot::{Joints, RobotModel};

/// Actuator effects around the engine, run once per physics step.
pub trait Actuation: Send + Sync {
    /// A new episode starts with the arm at rest at `q0`: reset the effect states and adjust
    /// the episode's drive parameters (e.g. the twin's own PD gains). `params.seed` seeds any
    /// noise, so an episode is the same in whichever environment it runs.
    fn start(&mut self, params: &mut EpisodeParams, q0: &Joints);
    /// Before one physics step: turn the commanded target (q, q̇) into the engine's PD target
    /// and set the step's joint friction and disturbance torques on `world`.
    fn drive(&mut self, world: &mut SimWorld, q: &Joints, qd: &Joints);
    /// After the step: the motor current the hardware measures (A).
    fn measure(&mut self, world: &SimWorld) -> Joints;
}

/// Makes one [`Actuation`] per environment.
pub type ActuationFactory = Arc<dyn Fn() -> Box<dyn Actuation> + Send + Sync>;

/// What a batch of environments simulates: the robot model and configuration its worlds are
/// built from, and the actuation of each environment (none for the nominal simulator).
#[derive(Clone)]
pub struct Plant {
    pub cfg: Config,
    pub model: RobotModel,
    pub actuation: Option<ActuationFactory>,
    /// A short name for reports ("sim", "twin").
    pub name: String,
}

impl Plant {
    /// The nominal simulator of `cfg`'s robot.
    pub fn nominal(cfg: &Config) -> Self {
        Plant {
            cfg: cfg.clone(),
            model: RobotModel::builtin(cfg.robot.model),
            actuation: None,
            name: "sim".into(),
        }
    }
}

impl std::fmt::Debug for Plant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Plant")
            .field("name", &self.name)
            .field("actuated", &self.actuation.is_some())
            .finish()
    }
}
