//! `calm train-mapper` and `calm eval-mapper`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde_json::{json, Map, Value};

use super::common::{progress, ProfileArgs};
use crate::mapper::nets::Arch;
use crate::mapper::{
    self, eval, load_model, save_model, LinearMapper, MapperData, MapperModel, TrainJob,
};
use crate::record::paired::PairedRecording;
use crate::{CalmError, Result};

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
    let started = std::time::Instant::now();
    let (model, training) = if a.model == MapperKind::Linear {
        (
            MapperModel::linear(
                mc.history,
                mc.horizon,
                LinearMapper::fit(&data),
                data.normalization(None, None),
            ),
            Value::Null,
        )
    } else {
        let kind = match a.model {
            MapperKind::Mlp => "mlp",
            MapperKind::Gru => "gru",
            _ => "transformer",
        };
        let r = Arch::from_config(kind, mc).expect("a learned mapper kind");
        let job = TrainJob {
            data: &data,
            arch: r.arch,
            lr: r.lr,
            dense: r.dense,
            schedule: r.schedule,
            cfg: mc,
            seed: a.seed,
            checkpoint: a.out.join("checkpoint"),
            resume: a.resume,
        };
        let bar = progress(0, &format!("{:?} epoch 1", a.model).to_lowercase());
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
        let (model, outcome) = mapper::train::train(job, &mut on_batch)?;
        bar.finish_and_clear();
        plot_curve(&a.out, &outcome)?;
        (model, serde_json::to_value(&outcome)?)
    };
    let mut metrics = eval::evaluate(&model, &data, 1);
    metrics["data"] = json!(a.data.display().to_string());
    metrics["profile"] = json!(cfg.profile);
    if let Some(c) = &a.profile.config {
        metrics["config"] = json!(c.display().to_string());
    }
    metrics["seed"] = json!(a.seed);
    metrics["training"] = training;
    metrics["wall_seconds"] = json!(started.elapsed().as_secs_f64());
    save_model(&a.out, &model, &metrics)?;
    if a.json {
        println!(
            "{}",
            json!({"model": model.name(), "out": a.out.display().to_string(), "heldout": metrics})
        );
    } else {
        eprintln!(
            "{} mapper → {} (held-out MAE {:.4} A)",
            model.name(),
            a.out.display(),
            metrics["mae"].as_f64().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

/// learning_curve.png: training and held-out loss per epoch.
fn plot_curve(out: &std::path::Path, o: &mapper::TrainOutcome) -> Result<()> {
    if o.curve.len() < 2 {
        return Ok(());
    }
    let t: Vec<f64> = o.curve.iter().map(|c| c.epoch as f64).collect();
    let panels = vec![
        (
            "loss (normalised units)".to_string(),
            vec![
                (
                    "train".to_string(),
                    o.curve.iter().map(|c| c.train_loss).collect(),
                ),
                (
                    "held-out".to_string(),
                    o.curve.iter().map(|c| c.heldout_loss).collect(),
                ),
            ],
        ),
        (
            "learning rate".to_string(),
            vec![("lr".to_string(), o.curve.iter().map(|c| c.lr).collect())],
        ),
    ];
    crate::report::line_panels_x(
        &out.join("learning_curve.png"),
        "Mapper training",
        "epoch",
        &t,
        &panels,
        "loss / lr",
    )?;
    Ok(())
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
    let mut out = Map::new();
    let mut metrics = Vec::new();
    let mut samples = 0;
    for (name, m) in &models {
        let v = eval::evaluate(m, &data, a.stride);
        samples = v["windows"].as_u64().unwrap_or(0);
        metrics.push((name.clone(), v.clone()));
        out.insert(name.clone(), v);
    }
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
    let v = json!({"samples": samples, "models": Value::Object(out)});
    if a.json {
        println!("{v}");
    } else {
        eprintln!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    }
    Ok(())
}
