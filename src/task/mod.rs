//! Task stages (docs/CONTRACT.md §1–3): the privileged task state, the three stage episodes with their
//! rewards, terminations and success, the teacher observations o^R/o^G/o^L and the deployable
//! o^D; the stage environments for PPO, scripted per-stage controllers, teacher evaluation and
//! the handoff buffers between stages; teacher training (behaviour-cloning warm start + PPO);
//! and the scripted squeeze-and-lift that proves the grasp layout.

mod env;
mod episode;
mod eval;
mod obs;
mod push_out;
mod scripted;
pub mod squeeze_lift;
mod state;
pub mod teacher;

pub use env::{
    handoff_states, replays_starts, reposition_start, stage_starts, task_config, Finished,
    StageEnv, TaskError,
};
pub use episode::{Episode, Outcome, RewardTerms, CONFIRM_STEPS, READY_FACE, READY_TOL, SQUEEZE_Q};
pub use eval::{
    box_counts, evaluate, plot_success_map, BoxCounts, EpisodeStart, EvalJob, EvalReport, Handoff,
    NetworkTeacher, ScriptedTeacher, TeacherPolicy, HANDOFF_FORMAT,
};
pub use obs::{
    DeployableObs, ObsHistory, Stage, CORE_DIM, HISTORY_K, OBS_D, OBS_G, OBS_L, OBS_R,
    PRIVILEGED_BASE,
};
pub use push_out::{BoxReading, PushOut};
pub use scripted::{scripted_action, Script};
pub use state::{wrap_half, TaskGeometry, TaskState, FORCE_SCALE, SIZE_SCALE, TARGET_SCALE};
