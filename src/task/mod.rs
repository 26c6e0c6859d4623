//! Task stages and observation layouts (CONTRACT §1–3). Built so far: the stage set and the
//! exact observation sizes, the deployable observation o^D and its K = 30 history. Rewards,
//! terminations and the stage environments for the teachers are the next step (issue 7).

mod obs;

pub use obs::{DeployableObs, ObsHistory, Stage, CORE_DIM, HISTORY_K, OBS_D, OBS_G, OBS_L, OBS_R, PRIVILEGED_BASE};
