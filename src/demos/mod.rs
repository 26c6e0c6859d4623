//! Routed demonstrations for the student (paper § "Stage Conditioned Rollout Collection"): the
//! deployable observation o^D as the robot would give it (`observe`), the on-disk set
//! (`store`), and the collection (`collect`).

mod collect;
mod observe;
mod observed;
mod store;

pub use collect::{collect_demos, record, CollectDemosError, DemoJob, DemoSummary};
pub use observe::{CurrentMode, Observer};
pub use observed::{ObservedBatch, ObservedError, ObserverSettings};
pub use store::{
    append_chunk, ChunkEntry, DemoEpisode, DemoError, DemoSet, DemoSettings, EpisodeEntry,
    EpisodeSteps, Manifest, FORMAT, RECORD,
};
