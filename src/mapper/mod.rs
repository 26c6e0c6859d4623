//! The current mapper (CONTRACT §4): predicts the physical motor current from simulated command,
//! joint-state and effort histories. The dataset (windows, chronological split, training-only
//! normalisation), the linear baseline, the learned MLP / GRU / causal Transformer on burn and
//! their training, the model folder, evaluation and streaming inference.

mod batch;
pub mod bench;
mod dataset;
pub mod eval;
mod folder;
mod frozen;
mod linear;
pub mod nets;
mod streaming;
pub mod train;

pub use dataset::{MapperData, Normalization, X_DIM};
pub use folder::{load_model, save_model, MapperModel, ModelFolderError, ModelSpec};
pub use frozen::FrozenNet;
pub use linear::LinearMapper;
pub use streaming::{streaming, StreamingLinear, StreamingMapper, StreamingNet};
pub use train::{TrainError, TrainJob, TrainOutcome};
