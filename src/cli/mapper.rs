//! `calm train-mapper` and `calm eval-mapper`.

use std::path::PathBuf;

use std::collections::BTreeMap;

use clap::{Args, ValueEnum};
use serde_json::json;

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::{emit, pretty};
use crate::mapper::{self, eval, load_model, FitJob, Kind, MapperData, Provenance};
use crate::record::paired::PairedRecording;

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq)]
pub enum MapperKind {
    /// Per-joint least-squares scaling of τ^sim (the baseline).
    Linear,
    /// MLP on the flattened history.
    Mlp,
    /// Multi-layer GRU, forecast from its final state.
    Gru,
    /// The paper's causal Transformer, forecast from the final token.
    Transformer,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Paired MCAP recording.
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long, value_enum, default_value = "linear")]
    pub model: MapperKind,
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Output model folder (its checkpoint/ subfolder holds the per-epoch checkpoint).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from OUT/checkpoint after an interruption or a spent time budget.
    #[arg(long)]
    pub resume: bool,
    /// Seed of the initial weights and the window shuffling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Override the profile's wall-clock budget (minutes).
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Override the profile's epoch limit.
    #[arg(long)]
    pub max_epochs: Option<usize>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    #[arg(long)]
    pub data: PathBuf,
    /// One or more model folders.
    #[arg(long, num_args = 1.., required = true)]
    pub models: Vec<PathBuf>,
    /// Write fig5a.png (15 s of held-out predictions) and fig5b.png (MAE per joint) here.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Evaluate every n-th held-out window.
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    #[arg(long)]
    pub json: bool,
}

impl From<MapperKind> for Kind {
    fn from(k: MapperKind) -> Kind {
        match k {
            MapperKind::Linear => Kind::Linear,
            MapperKind::Mlp => Kind::Mlp,
            MapperKind::Gru => Kind::Gru,
            MapperKind::Transformer => Kind::Transformer,
        }
    }
}

pub fn train(a: TrainArgs) -> Result<()> {
    let mut cfg = a.profile.load()?;
    if let Some(m) = a.max_minutes {
        if !(m > 0.0 && m.is_finite()) {
            return Err(CalmError::arg("--max-minutes", "must be a positive number"));
        }
        cfg.mapper.max_minutes = m;
    }
    if let Some(e) = a.max_epochs {
        cfg.mapper.max_epochs = e.max(1);
    }
    let mc = &cfg.mapper;
    let rec = PairedRecording::load(&a.data)?;
    let data = MapperData::from_recording(&rec);
    if data.len() < 10 * (mc.history + mc.horizon) {
        return Err(CalmError::arg(
            "--data",
            format!(
                "{} samples is too short for windows of {}+{}",
                data.len(),
                mc.history,
                mc.horizon
            ),
        ));
    }
    let kind = Kind::from(a.model);
    let job = FitJob {
        data: &data,
        kind,
        cfg: mc,
        seed: a.seed,
        out: a.out.clone(),
        resume: a.resume,
        provenance: Provenance {
            data: a.data.display().to_string(),
            profile: cfg.profile.clone(),
            config: a.profile.config.as_ref().map(|c| c.display().to_string()),
            seed: a.seed,
        },
    };
    let bar = progress(0, &format!("{kind} epoch 1"));
    let mut last_epoch = 0;
    let mut on_batch = |epoch: usize, done: usize, total: usize, loss: f64| {
        if epoch != last_epoch {
            last_epoch = epoch;
            bar.set_length(total as u64);
            bar.set_position(0);
        }
        bar.set_position(done as u64);
        bar.set_message(format!("epoch {epoch} loss {loss:.4}"));
    };
    let (model, metrics) = mapper::fit(job, &mut on_batch)?;
    bar.finish_and_clear();
    let summary =
        json!({"model": model.name(), "out": a.out.display().to_string(), "heldout": metrics});
    emit(a.json, &summary, |_| {
        format!(
            "{} mapper → {} (held-out MAE {:.4} A)",
            model.name(),
            a.out.display(),
            metrics.heldout.mae
        )
    })
}

pub fn evaluate(a: EvalArgs) -> Result<()> {
    let rec = PairedRecording::load(&a.data)?;
    let data = MapperData::from_recording(&rec);
    let mut models = Vec::new();
    for dir in &a.models {
        let m = load_model(dir)?;
        let name = dir
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| m.name().to_string());
        models.push((name, m));
    }
    let metrics: Vec<(String, mapper::Metrics)> = models
        .iter()
        .map(|(name, m)| (name.clone(), eval::evaluate(m, &data, a.stride)))
        .collect();
    if let Some(dir) = &a.plot {
        std::fs::create_dir_all(dir).map_err(|e| CalmError::io(dir.display().to_string(), e))?;
        eval::plot(
            &models,
            &metrics,
            &data,
            &dir.join("fig5a.png"),
            &dir.join("fig5b.png"),
        )?;
    }
    let samples = metrics.last().map(|(_, m)| m.windows).unwrap_or(0);
    let by_name: BTreeMap<&str, &mapper::Metrics> =
        metrics.iter().map(|(n, m)| (n.as_str(), m)).collect();
    let v = json!({"samples": samples, "models": by_name});
    emit(a.json, &v, pretty)
}
