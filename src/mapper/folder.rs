//! The model folder (docs/CONTRACT.md §6): `model.json` (kind, window sizes, linear weights or the
//! network architecture), `weights.bpk` (burnpack, learned models), `normalization.json`,
//! `metrics.json` (held-out evaluation). Loading checks kind, shapes, weights and normalisation
//! and names what is wrong; a folder never holds a half-written file.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::dataset::{Normalization, X_DIM};
use super::kind::{InvalidModel, Kind};
use super::linear::LinearMapper;
use super::nets::{Arch, Net, WindowShape};
use crate::nn::WeightsError;

#[derive(Debug, thiserror::Error)]
pub enum ModelFolderError {
    #[error("model folder '{dir}': {file}: {source}")]
    Invalid {
        dir: PathBuf,
        file: &'static str,
        #[source]
        source: InvalidModel,
    },
    #[error("model folder '{dir}': {file} is not valid JSON of its kind: {source}")]
    Json {
        dir: PathBuf,
        file: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("model folder '{dir}': weights.bpk does not match model.json: {source}")]
    Weights {
        dir: PathBuf,
        #[source]
        source: WeightsError,
    },
    #[error("model folder '{dir}': cannot read '{file}': {source}")]
    Io {
        dir: PathBuf,
        file: String,
        #[source]
        source: std::io::Error,
    },
}

impl ModelFolderError {
    fn invalid(dir: &Path, file: &'static str, message: impl Into<String>) -> Self {
        ModelFolderError::Invalid {
            dir: dir.to_path_buf(),
            file,
            source: InvalidModel(message.into()),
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

/// A loaded, frozen mapper: the linear baseline, or a learned network (on the plain, no
/// autodiff, CPU device) with its architecture.
// A handful of models per process: the learned variant's size is not worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum MapperModel {
    Linear {
        history: usize,
        horizon: usize,
        weights: LinearMapper,
        norm: Normalization,
    },
    Learned {
        history: usize,
        horizon: usize,
        arch: Arch,
        norm: Normalization,
        net: Net,
    },
}

impl MapperModel {
    pub fn kind(&self) -> Kind {
        match self {
            MapperModel::Linear { .. } => Kind::Linear,
            MapperModel::Learned { arch, .. } => arch.kind().into(),
        }
    }
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }
    /// (history H, horizon F) in 120 Hz samples.
    pub fn windows(&self) -> (usize, usize) {
        match self {
            MapperModel::Linear {
                history, horizon, ..
            }
            | MapperModel::Learned {
                history, horizon, ..
            } => (*history, *horizon),
        }
    }
    /// Samples a window covers: H for a contiguous window, more for a dilated one
    /// ([`super::dataset::Dilation::span`]).
    pub fn span(&self) -> usize {
        self.norm().span(self.windows().0)
    }
    pub fn norm(&self) -> &Normalization {
        match self {
            MapperModel::Linear { norm, .. } | MapperModel::Learned { norm, .. } => norm,
        }
    }
    /// The network of a learned model.
    pub fn net(&self) -> Option<&Net> {
        match self {
            MapperModel::Linear { .. } => None,
            MapperModel::Learned { net, .. } => Some(net),
        }
    }
    /// The linear baseline's weights.
    pub fn linear_weights(&self) -> Option<&LinearMapper> {
        match self {
            MapperModel::Linear { weights, .. } => Some(weights),
            MapperModel::Learned { .. } => None,
        }
    }
    /// What `model.json` says of this model.
    pub fn spec(&self) -> ModelSpec {
        match self {
            MapperModel::Linear {
                history,
                horizon,
                weights,
                ..
            } => ModelSpec::Linear {
                history: *history,
                horizon: *horizon,
                weights: weights.clone(),
            },
            MapperModel::Learned {
                history,
                horizon,
                arch,
                ..
            } => ModelSpec::Learned {
                history: *history,
                horizon: *horizon,
                arch: arch.clone(),
            },
        }
    }

    /// F-step forecasts (A) for the windows ending at each `t` (inputs: the window's H rows up
    /// to `x[t]`, `t + 1 ≥` [`Self::span`]).
    pub fn forecast_batch(&self, x: &[[f64; X_DIM]], ts: &[usize]) -> Vec<Vec<[f64; 6]>> {
        match self {
            MapperModel::Linear {
                horizon, weights, ..
            } => ts
                .iter()
                .map(|&t| vec![weights.predict(&x[t]); *horizon])
                .collect(),
            MapperModel::Learned {
                history,
                horizon,
                norm,
                net,
                ..
            } => {
                let dev = crate::nn::cpu();
                let mut out = Vec::with_capacity(ts.len());
                for chunk in ts.chunks(256) {
                    let xb = super::batch::windows_tensor(x, chunk, *history, norm, &dev);
                    let y = crate::nn::to_vec(net.forward(xb));
                    for b in 0..chunk.len() {
                        out.push(
                            (0..*horizon)
                                .map(|k| {
                                    std::array::from_fn(|j| {
                                        y[(b * horizon + k) * 6 + j] as f64 * norm.y_std[j]
                                            + norm.y_mean[j]
                                    })
                                })
                                .collect(),
                        );
                    }
                }
                out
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
        dir: dir.to_path_buf(),
        file: file.into(),
        source,
    }
}

pub(crate) fn write_json(
    dir: &Path,
    file: &str,
    v: &impl Serialize,
) -> Result<(), ModelFolderError> {
    let text = serde_json::to_string_pretty(v).map_err(|source| ModelFolderError::Json {
        dir: dir.to_path_buf(),
        file: file.into(),
        source,
    })?;
    crate::report::write_atomic(&dir.join(file), &text).map_err(|source| io_err(dir, file, source))
}

/// Write a complete model folder (weights first, `model.json` last, each atomically).
pub fn save_model(
    dir: &Path,
    model: &MapperModel,
    metrics: &impl Serialize,
) -> Result<(), ModelFolderError> {
    std::fs::create_dir_all(dir).map_err(|source| io_err(dir, ".", source))?;
    if let Some(net) = model.net() {
        crate::nn::write_module_atomic(net.clone(), &dir.join("weights.bpk")).map_err(
            |source| ModelFolderError::Weights {
                dir: dir.to_path_buf(),
                source,
            },
        )?;
    }
    write_json(dir, "normalization.json", model.norm())?;
    write_json(dir, "metrics.json", metrics)?;
    write_json(dir, "model.json", &model.spec())
}

pub fn load_model(dir: &Path) -> Result<MapperModel, ModelFolderError> {
    let read = |file: &str| {
        std::fs::read_to_string(dir.join(file)).map_err(|source| io_err(dir, file, source))
    };
    let json = |file: &str, source| ModelFolderError::Json {
        dir: dir.to_path_buf(),
        file: file.into(),
        source,
    };
    let spec: ModelSpec =
        serde_json::from_str(&read("model.json")?).map_err(|e| json("model.json", e))?;
    let norm: Normalization = serde_json::from_str(&read("normalization.json")?)
        .map_err(|e| json("normalization.json", e))?;
    norm.validate()
        .map_err(|source| ModelFolderError::Invalid {
            dir: dir.to_path_buf(),
            file: "normalization.json",
            source,
        })?;
    let (history, horizon) = match &spec {
        ModelSpec::Linear {
            history, horizon, ..
        }
        | ModelSpec::Learned {
            history, horizon, ..
        } => (*history, *horizon),
    };
    let (h, f) = (history, horizon);
    if h == 0 || f == 0 || h > 100_000 || f > 100_000 {
        return Err(ModelFolderError::invalid(
            dir,
            "model.json",
            format!("window sizes must be positive (history {h}, horizon {f})"),
        ));
    }
    norm.dilation
        .validate(h)
        .map_err(|source| ModelFolderError::Invalid {
            dir: dir.to_path_buf(),
            file: "normalization.json",
            source,
        })?;
    if norm.anchor_lag >= h {
        return Err(ModelFolderError::invalid(
            dir,
            "normalization.json",
            format!(
                "anchor_lag {} does not fit a history of {h}",
                norm.anchor_lag
            ),
        ));
    }
    match spec {
        ModelSpec::Linear { weights, .. } => {
            if weights
                .slope
                .iter()
                .chain(&weights.offset)
                .any(|v| !v.is_finite())
            {
                return Err(ModelFolderError::invalid(
                    dir,
                    "model.json",
                    "linear weights hold a non-finite value",
                ));
            }
            Ok(MapperModel::Linear {
                history,
                horizon,
                weights,
                norm,
            })
        }
        ModelSpec::Learned { arch, .. } => {
            arch.validate(h)
                .map_err(|source| ModelFolderError::Invalid {
                    dir: dir.to_path_buf(),
                    file: "model.json",
                    source,
                })?;
            let dev: Device = crate::nn::cpu();
            let window = WindowShape {
                rows: h,
                width: norm.row_width(),
            };
            let net = crate::nn::read_module(arch.init(window, f, &dev), &dir.join("weights.bpk"))
                .map_err(|source| ModelFolderError::Weights {
                    dir: dir.to_path_buf(),
                    source,
                })?;
            if !crate::nn::module_finite(&net) {
                return Err(ModelFolderError::invalid(
                    dir,
                    "weights.bpk",
                    "holds a non-finite weight",
                ));
            }
            Ok(MapperModel::Learned {
                history,
                horizon,
                arch,
                norm,
                net,
            })
        }
    }
}
