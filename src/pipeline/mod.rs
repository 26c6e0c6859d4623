//! The method end to end: `calm pipeline` (`steps`: the chain of calm's own commands; `run`:
//! running it with skip and resume; `report`: the results report) and the task-level sim-to-real
//! gap of a student (`task_gap`: its success on the nominal simulator, on the simulator plus the
//! gap diagnosis' identified effects and on the recording's twin, and the DAgger fine-tuning on
//! the identified effects that closes it).

mod report;
mod run;
mod steps;
mod task_gap;

pub use run::{run_pipeline, PipelineJob, PipelineSummary, Progress, StepRecord};
pub use steps::{selected_student, Plan, Step, TeacherSource};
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
