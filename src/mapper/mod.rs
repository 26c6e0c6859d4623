//! The current mapper (docs/CONTRACT.md §4): predicts the physical motor current from simulated command,
//! joint-state and effort histories. The dataset (windows, chronological split, training-only
//! normalisation), the linear baseline, the learned MLP / GRU / causal Transformer on burn and
//! their training, the model folder, evaluation and streaming inference.

mod batch;
pub mod bench;
mod dataset;
pub mod eval;
mod fit;
mod folder;
mod frozen;
mod kind;
mod linear;
pub mod nets;
mod streaming;
mod test_set;
pub mod train;

pub use dataset::{
    DataError, Dilation, Encoding, MapperData, Normalization, Part, TRAIN_FRACTION, X_DIM,
};
pub use eval::{Metrics, Motion, MotionMae};
pub use fit::{fit, FitError, FitJob, FolderMetrics, Provenance};
pub use folder::{load_model, save_model, MapperModel, ModelFolderError, ModelSpec};
pub use frozen::FrozenNet;
pub use kind::{InvalidModel, Kind, LearnedKind, UnknownKind};
pub use linear::LinearMapper;
pub use nets::{Recipe, WindowShape};
pub use streaming::{streaming, StreamingLinear, StreamingMapper, StreamingNet};
pub use test_set::{test_set_clash, TEST_SEEDS};
pub use train::{StopReason, TrainError, TrainJob, TrainOutcome};
