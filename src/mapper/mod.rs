//! The current mapper (CONTRACT §4): predicts the physical motor current from simulated command,
//! joint-state and effort histories. Built so far: the dataset (windows, chronological split,
//! training-only normalisation), the linear baseline, the model folder, evaluation and streaming
//! inference. The MLP, GRU and causal Transformer on burn are the next step (issue 5).

mod dataset;
pub mod eval;
mod folder;
mod linear;
mod streaming;

pub use dataset::{MapperData, Normalization, X_DIM};
pub use folder::{load_model, save_linear, MapperModel, ModelFolderError};
pub use linear::LinearMapper;
pub use streaming::{StreamingLinear, StreamingMapper};
