//! The stage-aware GRU student: the network (`model`) and its behaviour cloning from routed
//! demonstrations (`train`). its closed-loop
//! evaluation (`eval`), and the burn-free forward of a deployed student (`frozen`).

mod bench;
mod eval;
mod frozen;
mod model;
mod train;

pub use bench::{bench_student, StudentBench};
pub use eval::{act_on, evaluate_student, StudentEvalError, StudentEvalJob, StudentReport};
pub use frozen::{FrozenStudent, StudentStep};
pub use model::{StudentArch, StudentNet};
pub use train::{
    load_student, save_student, split, train_student, EpochRecord, StudentError, StudentJob,
    StudentOutcome, StudentSpec, Windows, STUDENT_FORMAT,
};
