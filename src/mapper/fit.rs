//! `train-mapper` as one job: fit the linear baseline or train a learned kind with the
//! profile's recipe, evaluate it on the held-out 20 %, and write the model folder with its
//! `metrics.json` and learning curve.

use std::path::PathBuf;

use serde::Serialize;

use super::dataset::MapperData;
use super::eval::{evaluate, plot_learning_curve, Metrics};
use super::folder::{save_model, MapperModel, ModelFolderError};
use super::kind::Kind;
use super::linear::LinearMapper;
use super::nets::Recipe;
use super::train::{train, Progress, TrainError, TrainJob, TrainOutcome};
use crate::config::MapperSection;

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    Folder(#[from] ModelFolderError),
    #[error("learning curve: {0}")]
    Plot(#[from] crate::report::PlotError),
}

/// What to fit, on what, into which folder.
pub struct FitJob<'a> {
    pub data: &'a MapperData,
    pub kind: Kind,
    pub cfg: &'a MapperSection,
    pub seed: u64,
    /// The model folder (its `checkpoint/` subfolder holds the per-epoch checkpoint).
    pub out: PathBuf,
    pub resume: bool,
    /// Where the data and the configuration came from, for `metrics.json`.
    pub provenance: Provenance,
}

/// The origin of a model, recorded beside its metrics.
#[derive(Debug, Clone, Serialize)]
pub struct Provenance {
    /// The paired recordings.
    pub data: Vec<String>,
    /// The profile name (`quick`, `paper`, or the config file's own).
    pub profile: String,
    /// The config file, when one was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config: Option<String>,
    pub seed: u64,
}

/// A model folder's `metrics.json`: the held-out metrics, where the model came from, and its
/// training run (none for the linear baseline).
#[derive(Debug, Clone, Serialize)]
pub struct FolderMetrics {
    #[serde(flatten)]
    pub heldout: Metrics,
    #[serde(flatten)]
    pub provenance: Provenance,
    pub training: Option<TrainOutcome>,
    pub wall_seconds: f64,
}

/// Fit, evaluate and save; returns the model and its metrics.
pub fn fit(job: FitJob, progress: Progress) -> Result<(MapperModel, FolderMetrics), FitError> {
    let started = std::time::Instant::now();
    let cfg = job.cfg;
    let (model, training) = match job.kind.learned() {
        None => (
            MapperModel::Linear {
                history: cfg.history,
                horizon: cfg.horizon,
                weights: LinearMapper::fit(job.data),
                norm: job.data.normalization(None, None),
            },
            None,
        ),
        Some(kind) => {
            let r = Recipe::for_kind(kind, cfg);
            let tj = TrainJob {
                data: job.data,
                arch: r.arch,
                lr: r.lr,
                dense: r.dense,
                schedule: r.schedule,
                max_epochs: r.max_epochs,
                cfg,
                seed: job.seed,
                checkpoint: job.out.join("checkpoint"),
                resume: job.resume,
            };
            let (model, outcome) = train(tj, progress)?;
            std::fs::create_dir_all(&job.out).map_err(|source| ModelFolderError::Io {
                dir: job.out.clone(),
                file: ".".into(),
                source,
            })?;
            plot_learning_curve(&job.out.join("learning_curve.png"), &outcome)?;
            (model, Some(outcome))
        }
    };
    // Every held-out window up to ~36,000 (10 minutes of data hold ~14,000), then a stride.
    let (span, f) = (model.span(), model.windows().1);
    let stride = job
        .data
        .held_windows(span, f, 1)
        .len()
        .div_ceil(36_000)
        .max(1);
    let metrics = FolderMetrics {
        heldout: evaluate(&model, job.data, stride),
        provenance: job.provenance,
        training,
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    save_model(&job.out, &model, &metrics)?;
    Ok((model, metrics))
}
