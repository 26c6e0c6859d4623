//! `calm train-mapper` and `calm eval-mapper`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde_json::{json, Map, Value};

use crate::mapper::{eval, load_model, save_linear, LinearMapper, MapperData, MapperModel};
use crate::record::paired::PairedRecording;
use crate::{CalmError, Result};

/// History H and horizon F of CONTRACT §4 (120 and 60 samples at 120 Hz).
const HISTORY: usize = 120;
const HORIZON: usize = 60;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MapperKind {
    /// Per-joint least-squares scaling of τ^sim (the baseline).
    Linear,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Paired MCAP recording.
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long, value_enum, default_value = "linear")]
    pub model: MapperKind,
    /// Output model folder.
    #[arg(long)]
    pub out: PathBuf,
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
    let rec = PairedRecording::load(&a.data)?;
    let data = MapperData::from_recording(&rec);
    if data.len() < 10 * (HISTORY + HORIZON) {
        return Err(CalmError::arg("--data", format!("{} samples is too short for windows of {HISTORY}+{HORIZON}", data.len())));
    }
    let MapperKind::Linear = a.model;
    let model = MapperModel::Linear { history: HISTORY, horizon: HORIZON, weights: LinearMapper::fit(&data) };
    let mut metrics = eval::evaluate(&model, &data, 1);
    metrics["data"] = json!(a.data.display().to_string());
    save_linear(&a.out, &model, &data.normalization(), &metrics)?;
    if a.json {
        println!("{}", json!({"model": model.name(), "out": a.out.display().to_string(), "heldout": metrics}));
    } else {
        eprintln!("{} mapper → {} (held-out MAE {:.4} A)", model.name(), a.out.display(), metrics["mae"].as_f64().unwrap_or(f64::NAN));
    }
    Ok(())
}

pub fn evaluate(a: EvalArgs) -> Result<()> {
    let rec = PairedRecording::load(&a.data)?;
    let data = MapperData::from_recording(&rec);
    let mut models = Vec::new();
    for dir in &a.models {
        let (m, _norm) = load_model(dir)?;
        let name = dir.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| m.name().to_string());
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
        eval::plot(&models, &metrics, &data, &dir.join("fig5a.png"), &dir.join("fig5b.png"))?;
    }
    let v = json!({"samples": samples, "models": Value::Object(out)});
    if a.json {
        println!("{v}");
    } else {
        eprintln!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    }
    Ok(())
}
