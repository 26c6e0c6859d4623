//! The method end to end: the task-level sim-to-real gap of a student (`task_gap`: its success
//! on the nominal simulator, on the simulator plus the gap diagnosis' identified effects and on
//! the recording's twin, and the DAgger fine-tuning on the identified effects that closes it).

mod task_gap;

pub use task_gap::{
    close_task_gap, task_gap, write_task_gap, CloseGapJob, ClosedGap, Success, TaskGap, TaskGapJob,
};

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Student(#[from] crate::student::StudentError),
    #[error(transparent)]
    StudentEval(#[from] crate::student::StudentEvalError),
    #[error(transparent)]
    Dagger(#[from] crate::dagger::DaggerError),
    #[error(transparent)]
    Effects(#[from] crate::actuator::EffectsError),
    #[error("pipeline: '{path}': {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("pipeline: {0}")]
    Invalid(String),
}
