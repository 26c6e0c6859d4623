//! `calm train-mapper` and `calm eval-mapper`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde_json::json;

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::{emit, pretty};
use crate::config::LrSchedule;
use crate::mapper::{self, eval, load_model, FitJob, Kind, MapperData, Provenance, TRAIN_FRACTION};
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

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq)]
pub enum ScheduleArg {
    Plateau,
    Budget,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Paired MCAP recordings (one or more): each is split chronologically, its first 80 % for
    /// training and its last 20 % for validation (early stopping, the learning rate); windows
    /// never cross recordings. Recordings made with a mapper test-set seed are refused.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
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
    /// Override the profile's wall-clock safety cap (minutes). A run it stops depends on the
    /// machine's load; the epoch budget is what makes runs repeatable.
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Override the epoch budget (every model's, the profile's per-model budgets included).
    #[arg(long)]
    pub max_epochs: Option<usize>,
    /// Override the learning-rate schedule (every model's): `plateau` halves it after every
    /// second epoch without a better held-out loss; `budget` decays it linearly to zero over
    /// the epoch budget (for runs the budget ends, as on hours of data).
    #[arg(long, value_enum)]
    pub lr_schedule: Option<ScheduleArg>,
    /// Override `[mapper] history_step`: a window's older rows this many samples apart, so its
    /// H rows reach further back at the same cost (1 = contiguous; > 1 needs
    /// `--history-recent` or the profile's `history_recent`).
    #[arg(long)]
    pub history_step: Option<usize>,
    /// Override `[mapper] history_recent`: the consecutive newest rows of a dilated window
    /// (1..=H).
    #[arg(long)]
    pub history_recent: Option<usize>,
    /// Override `[mapper.transformer] patch`: the Transformer's window rows per token (must
    /// divide the history; 1 = a token per sample, the paper's layout).
    #[arg(long)]
    pub patch: Option<usize>,
    /// Override `[mapper] hysteresis_widths` (rad, up to 8): the play operators whose state
    /// each window row carries beside x_m, six channels per width.
    #[arg(long, num_args = 1.., allow_negative_numbers = true, conflicts_with = "no_hysteresis")]
    pub hysteresis_widths: Option<Vec<f64>>,
    /// Train without hysteresis channels (30 channels a row, the paper's input).
    #[arg(long)]
    pub no_hysteresis: bool,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Paired MCAP recordings; each is reported on its own and the mean over them.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Evaluate each recording whole (test recordings no model was trained or tuned on, e.g.
    /// the mapper test set, docs/MAPPER.md) instead of its held-out last 20 %.
    #[arg(long)]
    pub whole: bool,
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
        let m = &mut cfg.mapper;
        m.max_epochs = e.max(1);
        (m.mlp.max_epochs, m.gru.max_epochs, m.transformer.max_epochs) = (None, None, None);
    }
    if let Some(sch) = a.lr_schedule {
        let m = &mut cfg.mapper;
        m.lr_schedule = match sch {
            ScheduleArg::Plateau => LrSchedule::Plateau,
            ScheduleArg::Budget => LrSchedule::Budget,
        };
        (
            m.mlp.lr_schedule,
            m.gru.lr_schedule,
            m.transformer.lr_schedule,
        ) = (None, None, None);
    }
    if a.history_step.is_some() || a.history_recent.is_some() {
        let m = &mut cfg.mapper;
        let step = a.history_step.unwrap_or(m.history_step);
        let recent = a.history_recent.or(m.history_recent);
        m.set_history_layout(step, recent)
            .map_err(|e| CalmError::arg("--history-step/--history-recent", e))?;
    }
    if let Some(p) = a.patch {
        cfg.mapper
            .set_transformer_patch(p)
            .map_err(|e| CalmError::arg("--patch", e))?;
    }
    if let Some(w) = a
        .hysteresis_widths
        .or_else(|| a.no_hysteresis.then(Vec::new))
    {
        cfg.mapper
            .set_hysteresis_widths(w)
            .map_err(|e| CalmError::arg("--hysteresis-widths", e))?;
    }
    let mc = &cfg.mapper;
    let recs = a
        .data
        .iter()
        .map(|p| PairedRecording::load(p))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    for (p, r) in a.data.iter().zip(&recs) {
        if let Some(why) = mapper::test_set_clash(&r.info) {
            return Err(CalmError::arg("--data", format!("{}: {why}", p.display())));
        }
    }
    let data = MapperData::from_recordings(&recs.iter().collect::<Vec<_>>(), TRAIN_FRACTION)
        .map_err(|e| CalmError::arg("--data", e.to_string()))?;
    let span = mapper::train::dilation(mc).span(mc.history);
    if data.len() < 10 * (span + mc.horizon) {
        return Err(CalmError::arg(
            "--data",
            format!(
                "{} samples is too short for windows of {span}+{} samples",
                data.len(),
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
            data: a.data.iter().map(|p| p.display().to_string()).collect(),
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
    let recs = a
        .data
        .iter()
        .map(|p| PairedRecording::load(p))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let fraction = if a.whole { 0.0 } else { TRAIN_FRACTION };
    let data = MapperData::from_recordings(&recs.iter().collect::<Vec<_>>(), fraction)
        .map_err(|e| CalmError::arg("--data", e.to_string()))?;
    let mut models = Vec::new();
    for dir in &a.models {
        let m = load_model(dir)?;
        let name = dir
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| m.name().to_string());
        models.push((name, m));
    }
    // Folders with the same name (runs/a/transformer, runs/b/transformer) go by their path.
    let short: Vec<String> = models.iter().map(|(n, _)| n.clone()).collect();
    for (k, (name, _)) in models.iter_mut().enumerate() {
        if short.iter().filter(|n| **n == short[k]).count() > 1 {
            *name = a.models[k].display().to_string();
        }
    }
    let names: Vec<&str> = a.data.iter().map(|p| p.to_str().unwrap_or("?")).collect();
    let report = eval::evaluate_recordings(&models, &data, &names, a.stride);
    if let Some(dir) = &a.plot {
        std::fs::create_dir_all(dir).map_err(|e| CalmError::io(dir.display().to_string(), e))?;
        eval::plot(
            &models,
            &report.pooled,
            &data,
            &dir.join("fig5a.png"),
            &dir.join("fig5b.png"),
        )?;
    }
    let v = serde_json::to_value(&report)?;
    emit(a.json, &v, |v| {
        if a.data.len() == 1 {
            return pretty(v);
        }
        report.table()
    })
}
