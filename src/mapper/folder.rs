//! The model folder (CONTRACT §6): `model.json` (kind, window sizes, linear weights or the
//! network architecture), `weights.bpk` (burnpack, learned models), `normalization.json`,
//! `metrics.json` (held-out evaluation). Loading checks kind, shapes, weights and normalisation
//! and names what is wrong; a folder never holds a half-written file.

use std::path::Path;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::dataset::{Normalization, X_DIM};
use super::linear::LinearMapper;
use super::nets::{Arch, Net};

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

impl ModelFolderError {
    pub(crate) fn bad(dir: &Path, message: impl Into<String>) -> Self {
        ModelFolderError::Bad {
            dir: dir.display().to_string(),
            message: message.into(),
        }
    }
}

/// What `model.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ModelSpec {
    Linear {
        history: usize,
        horizon: usize,
        weights: LinearMapper,
    },
    Learned {
        history: usize,
        horizon: usize,
        arch: Arch,
    },
}

impl ModelSpec {
    pub fn windows(&self) -> (usize, usize) {
        match self {
            ModelSpec::Linear {
                history, horizon, ..
            }
            | ModelSpec::Learned {
                history, horizon, ..
            } => (*history, *horizon),
        }
    }
    pub fn name(&self) -> &'static str {
        match self {
            ModelSpec::Linear { .. } => "linear",
            ModelSpec::Learned { arch, .. } => arch.name(),
        }
    }
}

/// A loaded, frozen mapper.
#[derive(Debug)]
pub struct MapperModel {
    pub spec: ModelSpec,
    pub norm: Normalization,
    /// The network (learned models), on the plain (no autodiff) CPU device.
    pub net: Option<Net>,
}

impl MapperModel {
    pub fn linear(
        history: usize,
        horizon: usize,
        weights: LinearMapper,
        norm: Normalization,
    ) -> Self {
        MapperModel {
            spec: ModelSpec::Linear {
                history,
                horizon,
                weights,
            },
            norm,
            net: None,
        }
    }
    pub fn name(&self) -> &'static str {
        self.spec.name()
    }
    pub fn windows(&self) -> (usize, usize) {
        self.spec.windows()
    }

    /// F-step forecasts (A) for the windows ending at each `t` (inputs `x[t−H+1 ..= t]`).
    pub fn forecast_batch(&self, x: &[[f64; X_DIM]], ts: &[usize]) -> Vec<Vec<[f64; 6]>> {
        match (&self.spec, &self.net) {
            (
                ModelSpec::Linear {
                    horizon, weights, ..
                },
                _,
            ) => ts
                .iter()
                .map(|&t| vec![weights.predict(&x[t]); *horizon])
                .collect(),
            (
                ModelSpec::Learned {
                    history, horizon, ..
                },
                Some(net),
            ) => {
                let dev = crate::nn::cpu();
                let mut out = Vec::with_capacity(ts.len());
                for chunk in ts.chunks(256) {
                    let xb = super::batch::windows_tensor(x, chunk, *history, &self.norm, &dev);
                    let y = crate::nn::to_vec(net.forward(xb));
                    for b in 0..chunk.len() {
                        out.push(
                            (0..*horizon)
                                .map(|k| {
                                    std::array::from_fn(|j| {
                                        y[(b * horizon + k) * 6 + j] as f64 * self.norm.y_std[j]
                                            + self.norm.y_mean[j]
                                    })
                                })
                                .collect(),
                        );
                    }
                }
                out
            }
            (ModelSpec::Learned { .. }, None) => {
                unreachable!("learned model loaded without its network")
            }
        }
    }

    /// The F-step forecast for one window.
    pub fn forecast(&self, x: &[[f64; X_DIM]], t: usize) -> Vec<[f64; 6]> {
        self.forecast_batch(x, &[t]).pop().unwrap_or_default()
    }
}

fn io_err(dir: &Path, file: &str, source: std::io::Error) -> ModelFolderError {
    ModelFolderError::Io {
        dir: dir.display().to_string(),
        file: file.into(),
        source,
    }
}

pub(crate) fn write_json(
    dir: &Path,
    file: &str,
    v: &impl Serialize,
) -> Result<(), ModelFolderError> {
    let text =
        serde_json::to_string_pretty(v).map_err(|e| ModelFolderError::bad(dir, e.to_string()))?;
    crate::report::write_atomic(&dir.join(file), &text).map_err(|source| io_err(dir, file, source))
}

/// Write a complete model folder (weights first, `model.json` last, each atomically).
pub fn save_model(
    dir: &Path,
    model: &MapperModel,
    metrics: &serde_json::Value,
) -> Result<(), ModelFolderError> {
    std::fs::create_dir_all(dir).map_err(|source| io_err(dir, ".", source))?;
    if let Some(net) = &model.net {
        crate::nn::write_module_atomic(net.clone(), &dir.join("weights.bpk"))
            .map_err(|m| ModelFolderError::bad(dir, m))?;
    }
    write_json(dir, "normalization.json", &model.norm)?;
    write_json(dir, "metrics.json", metrics)?;
    write_json(dir, "model.json", &model.spec)
}

pub fn load_model(dir: &Path) -> Result<MapperModel, ModelFolderError> {
    let read = |file: &str| {
        std::fs::read_to_string(dir.join(file)).map_err(|source| io_err(dir, file, source))
    };
    let spec: ModelSpec = serde_json::from_str(&read("model.json")?)
        .map_err(|e| ModelFolderError::bad(dir, format!("model.json: {e}")))?;
    let norm: Normalization = serde_json::from_str(&read("normalization.json")?)
        .map_err(|e| ModelFolderError::bad(dir, format!("normalization.json: {e}")))?;
    norm.validate()
        .map_err(|m| ModelFolderError::bad(dir, format!("normalization.json: {m}")))?;
    let (h, f) = spec.windows();
    if h == 0 || f == 0 || h > 100_000 || f > 100_000 {
        return Err(ModelFolderError::bad(
            dir,
            format!("model.json: window sizes must be positive (history {h}, horizon {f})"),
        ));
    }
    if norm.anchor_lag >= h {
        return Err(ModelFolderError::bad(
            dir,
            format!(
                "normalization.json: anchor_lag {} does not fit a history of {h}",
                norm.anchor_lag
            ),
        ));
    }
    let net = match &spec {
        ModelSpec::Linear { weights, .. } => {
            if weights
                .slope
                .iter()
                .chain(&weights.offset)
                .any(|v| !v.is_finite())
            {
                return Err(ModelFolderError::bad(
                    dir,
                    "model.json: linear weights hold a non-finite value",
                ));
            }
            None
        }
        ModelSpec::Learned { arch, .. } => {
            arch.validate()
                .map_err(|m| ModelFolderError::bad(dir, format!("model.json: {m}")))?;
            let dev: Device = crate::nn::cpu();
            let net = crate::nn::read_module(arch.init(h, f, &dev), &dir.join("weights.bpk"))
                .map_err(|m| {
                    ModelFolderError::bad(
                        dir,
                        format!("weights.bpk does not match model.json: {m}"),
                    )
                })?;
            if !crate::nn::module_finite(&net) {
                return Err(ModelFolderError::bad(
                    dir,
                    "weights.bpk holds a non-finite weight",
                ));
            }
            Some(net)
        }
    };
    Ok(MapperModel { spec, norm, net })
}
