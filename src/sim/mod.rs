//! The simulator: the UR arm as a rapier multibody, a table and a cardboard box; 120 Hz physics
//! under a 30 Hz policy interface, domain randomization and a batch of parallel envs. It knows
//! nothing of stages or rewards (that is `task`).

mod actuation;
pub mod bench;
mod contact;
mod convert;
mod env;
mod params;
mod recorder;
mod rollout;
mod scripted;
mod world;

pub use actuation::{Actuation, ActuationFactory, Plant};
pub use contact::{BoxContacts, ContactForce, Region};
pub use convert::{iso_from_rapier, iso_to_rapier};
pub use env::{
    BatchEnv, Env, LeadIn, LeadInStart, PhysicsSample, SimSnapshot, StepOut, LEAD_IN_TOLERANCE,
    MAX_LEAD_IN_STEPS,
};
pub use params::{uniform, EpisodeParams};
pub use recorder::{scene_update, SceneView, SimRecorder, SIM_TOPICS};
pub use rollout::{rollout, RolloutJob, RolloutSummary};
pub use scripted::{Scripted, ScriptedKind};
pub use world::{mount_pose, table_pose, SimWorld};

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("cannot build the scene: {0}")]
    Build(String),
    #[error("stored state: {0}")]
    BadSnapshot(String),
    #[error("stored state: replaying its {steps}-step lead-in arrived {joint_rad:.2e} rad and {box_m:.2e} m from it (made by another simulator version or configuration? rebuild the buffer)")]
    LeadInDiverged {
        steps: usize,
        joint_rad: f64,
        box_m: f64,
    },
    #[error("cannot start the simulation threads: {0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
    #[error("action {index} is not finite ({value}); actions must be finite numbers")]
    BadAction { index: usize, value: f64 },
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error("batch of {envs} envs got {actions} actions")]
    BatchSize { envs: usize, actions: usize },
}
