//! The model folder (CONTRACT §6): `model.json` (kind, window sizes, weights), `normalization.json`,
//! `metrics.json` (held-out evaluation). Loading checks kind, shapes and normalisation and names
//! what is wrong.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::dataset::Normalization;
use super::linear::LinearMapper;

#[derive(Debug, thiserror::Error)]
pub enum ModelFolderError {
    #[error("model folder '{dir}': {message}")]
    Bad { dir: String, message: String },
    #[error("model folder '{dir}': cannot read '{file}': {source}")]
    Io {
        dir: String,
        file: String,
        #[source]
        source: std::io::Error,
    },
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum MapperModel {
    Linear { history: usize, horizon: usize, weights: LinearMapper },
}

impl MapperModel {
    pub fn name(&self) -> &'static str {
        match self {
            MapperModel::Linear { .. } => "linear",
        }
    }
    pub fn windows(&self) -> (usize, usize) {
        match self {
            MapperModel::Linear { history, horizon, .. } => (*history, *horizon),
        }
    }
    /// The F-step forecast for the window ending at `t` (inputs `x[..=t]`).
    pub fn forecast(&self, x: &[[f64; super::X_DIM]], t: usize) -> Vec<[f64; 6]> {
        match self {
            MapperModel::Linear { horizon, weights, .. } => vec![weights.predict(&x[t]); *horizon],
        }
    }
}

fn write_json(dir: &Path, file: &str, v: &impl Serialize) -> Result<(), ModelFolderError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| ModelFolderError::Bad { dir: dir.display().to_string(), message: e.to_string() })?;
    crate::report::write_atomic(&dir.join(file), &text).map_err(|source| ModelFolderError::Io { dir: dir.display().to_string(), file: file.into(), source })
}

pub fn save_linear(dir: &Path, model: &MapperModel, norm: &Normalization, metrics: &serde_json::Value) -> Result<(), ModelFolderError> {
    std::fs::create_dir_all(dir).map_err(|source| ModelFolderError::Io { dir: dir.display().to_string(), file: ".".into(), source })?;
    write_json(dir, "model.json", model)?;
    write_json(dir, "normalization.json", norm)?;
    write_json(dir, "metrics.json", metrics)
}

pub fn load_model(dir: &Path) -> Result<(MapperModel, Normalization), ModelFolderError> {
    let d = dir.display().to_string();
    let read = |file: &str| std::fs::read_to_string(dir.join(file)).map_err(|source| ModelFolderError::Io { dir: d.clone(), file: file.into(), source });
    let model: MapperModel = serde_json::from_str(&read("model.json")?).map_err(|e| ModelFolderError::Bad { dir: d.clone(), message: format!("model.json: {e}") })?;
    let norm: Normalization = serde_json::from_str(&read("normalization.json")?).map_err(|e| ModelFolderError::Bad { dir: d.clone(), message: format!("normalization.json: {e}") })?;
    norm.validate().map_err(|m| ModelFolderError::Bad { dir: d.clone(), message: m })?;
    let (h, f) = model.windows();
    if h == 0 || f == 0 {
        return Err(ModelFolderError::Bad { dir: d, message: format!("window sizes must be positive (history {h}, horizon {f})") });
    }
    match &model {
        MapperModel::Linear { weights, .. } => {
            if weights.slope.iter().chain(&weights.offset).any(|v| !v.is_finite()) {
                return Err(ModelFolderError::Bad { dir: d, message: "linear weights hold a non-finite value".into() });
            }
        }
    }
    Ok((model, norm))
}
