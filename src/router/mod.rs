//! The privileged router: sequences the reposition, grasp and lift teachers into complete
//! episodes (one history from the reposition start to the lift criterion or a time limit), the
//! routed rollouts that demonstrations and DAgger will run on, and the routed evaluation.

mod batch;
mod eval;
mod rule;

pub use batch::{task_plant, RoutedBatch, RoutedFinished};
pub use eval::{
    act, command_streams, report, route, route_keeping, wilson95, Conditional, Failures, Reached,
    RouteJob, RouteReport,
};
pub use rule::{Decision, End, RouterState, Signals};

use crate::task::Stage;

#[derive(Debug, thiserror::Error)]
pub enum RouterError {
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Task(#[from] crate::task::TaskError),
    #[error("router: environment {env}, action {index} is not finite ({value})")]
    BadAction {
        env: usize,
        index: usize,
        value: f64,
    },
    #[error("router: the {stage:?} teacher {message}")]
    Teacher { stage: Stage, message: String },
}
