//! The stage-aware GRU student: the network (`model`) and its behaviour cloning from routed
//! demonstrations (`train`). DAgger and the deploy-time frozen forward build on these.

mod eval;
mod model;
mod train;

pub use eval::{act_on, evaluate_student, StudentEvalError, StudentEvalJob, StudentReport};
pub use model::{StudentArch, StudentNet};
pub use train::{
    load_student, save_student, split, train_student, EpochRecord, StudentError, StudentJob,
    StudentOutcome, StudentSpec, Windows, STUDENT_FORMAT,
};
