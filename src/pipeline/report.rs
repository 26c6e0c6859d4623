//! The pipeline's report (`report.md`, `report.json`, figures) from the steps' JSON summaries:
//! the current-alignment table and Fig. 5, the routed stage progression (Fig. 6a), the student
//! ablations (Fig. 6b), the twin deployment and the gap diagnosis with the task-level gap.

use std::path::{Path, PathBuf};

use serde_json::Value;

use super::run::StepRecord;
use super::PipelineError;
use crate::report::{grouped_bars, write_atomic};

fn find<'a>(outputs: &'a [(String, Value)], name: &str) -> Option<&'a Value> {
    outputs.iter().find(|(n, _)| n == name).map(|(_, v)| v)
}

fn pct(v: &Value) -> String {
    v.as_f64()
        .map(|x| format!("{:.1} %", 100.0 * x))
        .unwrap_or_else(|| "–".into())
}

fn ci(v: &Value) -> String {
    match (v[0].as_f64(), v[1].as_f64()) {
        (Some(a), Some(b)) => format!("{:.1}–{:.1} %", 100.0 * a, 100.0 * b),
        _ => "–".into(),
    }
}

fn plot_err(e: crate::report::PlotError) -> PipelineError {
    PipelineError::Invalid(e.to_string())
}

/// Write the report into `OUT/report/`; returns the Markdown's path.
pub fn write_pipeline_report(
    out: &Path,
    outputs: &[(String, Value)],
    records: &[StepRecord],
) -> Result<PathBuf, PipelineError> {
    let dir = out.join("report");
    std::fs::create_dir_all(&dir).map_err(|source| PipelineError::Io {
        path: dir.clone(),
        source,
    })?;
    let mut md = String::from("# calm pipeline report\n\n");
    md += &format!("Output folder `{}`. Steps (ran: the wall time of the run that completed the step):\n\n| step | status | wall (s) | ran (s) | expected (s) | command |\n|---|---|---|---|---|---|\n", out.display());
    for r in records {
        md += &format!(
            "| {} | {} | {:.0} | {} | {:.0} | `{}` |\n",
            r.name,
            r.status,
            r.seconds,
            r.ran_s.map_or("–".into(), |s| format!("{s:.0}")),
            r.estimate_s,
            r.command
        );
    }
    // Current alignment (Fig. 5).
    if let Some(m) = find(outputs, "eval-mapper") {
        let recs = m["recordings"].as_array().map_or(&[][..], |v| v.as_slice());
        md += &format!(
            "\n## Current alignment (held-out 20 % of {}, pooled)\n\n| model | MAE (A) | RMSE (A) | × linear | in holds (A, windows) | epochs (best) | ended by |\n|---|---|---|---|---|---|---|\n",
            match recs.len() {
                0 | 1 => "the paired recording".to_string(),
                n => format!("each of the {n} paired recordings"),
            }
        );
        let lin = m["models"]["linear"]["mae"].as_f64().unwrap_or(f64::NAN);
        let mut clock_stopped = vec![];
        for k in ["linear", "mlp", "gru", "transformer"] {
            let v = &m["models"][k];
            let Some(mae) = v["mae"].as_f64() else {
                continue;
            };
            let hold = v["by_motion"]
                .as_array()
                .and_then(|b| b.iter().find(|x| x["motion"] == "hold"))
                .map(|h| {
                    format!(
                        "{:.4} ({})",
                        h["mae"].as_f64().unwrap_or(f64::NAN),
                        h["windows"]
                    )
                })
                .unwrap_or_else(|| "–".into());
            // `train-mapper --json` nests the training record in its held-out evaluation.
            let t = find(outputs, &format!("train-mapper-{k}")).map(|o| &o["heldout"]["training"]);
            let (epochs, ended) = match t {
                Some(t) if t.is_object() => {
                    let ended = t["stopped"].as_str().unwrap_or("–").to_string();
                    if ended == "time_budget" {
                        clock_stopped.push(k);
                    }
                    (format!("{} ({})", t["epochs"], t["best_epoch"]), ended)
                }
                _ => ("–".into(), "–".into()),
            };
            md += &format!(
                "| {k} | {mae:.4} | {:.4} | {:.3} | {hold} | {epochs} | {ended} |\n",
                v["rmse"].as_f64().unwrap_or(f64::NAN),
                mae / lin
            );
        }
        if !clock_stopped.is_empty() {
            md += &format!(
                "\n**{}: stopped by the wall-clock safety cap (`mapper.max_minutes`), not by its epoch budget or early stopping; this result depends on the machine's speed and load and will not reproduce elsewhere.**\n",
                clock_stopped.join(", ")
            );
        }
        if recs.len() > 1 {
            md += "\nPer recording (MAE in A, × linear):\n\n| recording | linear | MLP | GRU | Transformer |\n|---|---|---|---|---|\n";
            for r in recs {
                let name = r["data"].as_str().unwrap_or("–");
                let name = Path::new(name)
                    .file_name()
                    .map_or(name.into(), |f| f.to_string_lossy());
                let lin = r["models"]["linear"]["mae"].as_f64().unwrap_or(f64::NAN);
                let cell = |k: &str| match r["models"][k]["mae"].as_f64() {
                    Some(v) => format!("{v:.4} ({:.3})", v / lin),
                    None => "–".into(),
                };
                md += &format!(
                    "| {name} | {lin:.4} | {} | {} | {} |\n",
                    cell("mlp"),
                    cell("gru"),
                    cell("transformer")
                );
            }
        }
        md += "\n![fig5a](mapper/fig5a.png)\n\n![fig5b](mapper/fig5b.png)\n";
    }
    // Routed teachers (Fig. 6a).
    if let Some(r) = find(outputs, "route") {
        md += &format!(
            "\n## The routed teachers (Fig. 6a)\n\n{} episodes: success {} ({}); reached reposition {}, grasp {}, lift {}; conditional R→G {}, G→L {}.\n\n![fig6a](fig6a.png)\n",
            r["episodes"],
            pct(&r["success_rate"]),
            ci(&r["success_ci95"]),
            pct(&r["reached"]["reposition"]),
            pct(&r["reached"]["grasp"]),
            pct(&r["reached"]["lift"]),
            pct(&r["conditional"]["r_to_g"]),
            pct(&r["conditional"]["g_to_l"])
        );
        let stages = ["reposition", "grasp", "lift"];
        let vals: Vec<f64> = stages
            .iter()
            .map(|s| r["reached"][s].as_f64().unwrap_or(0.0))
            .collect();
        grouped_bars(
            &dir.join("fig6a.png"),
            "Routed teachers: stage reached",
            "fraction of episodes",
            &stages.map(String::from),
            &[("routed teachers".into(), vals)],
        )
        .map_err(plot_err)?;
    }
    // The student ablations (Fig. 6b).
    let rows = [
        ("routed teachers", "route"),
        ("action-only BC", "eval-bc-action-only"),
        ("stage-aware BC", "eval-bc-stage-aware"),
        ("stage-aware BC + DAgger", "eval-sim"),
    ];
    let present: Vec<(&str, &Value)> = rows
        .iter()
        .filter_map(|(label, step)| find(outputs, step).map(|v| (*label, v)))
        .collect();
    if !present.is_empty() {
        md += "\n## The student ablations (Fig. 6b, simulator)\n\n| policy | episodes | success | 95 % |\n|---|---|---|---|\n";
        for (label, v) in &present {
            md += &format!(
                "| {label} | {} | {} | {} |\n",
                v["episodes"],
                pct(&v["success_rate"]),
                ci(&v["success_ci95"])
            );
        }
        md += "\n![fig6b](fig6b.png)\n";
        let cats: Vec<String> = present.iter().map(|(l, _)| l.to_string()).collect();
        let vals: Vec<f64> = present
            .iter()
            .map(|(_, v)| v["success_rate"].as_f64().unwrap_or(0.0))
            .collect();
        grouped_bars(
            &dir.join("fig6b.png"),
            "Success in simulation",
            "success rate",
            &cats,
            &[("success".into(), vals)],
        )
        .map_err(plot_err)?;
    }
    // The twin.
    if let Some(t) = find(outputs, "eval-twin") {
        md += &format!(
            "\n## On the hardware twin\n\nMeasured current, {} episodes: success {} ({}).\n",
            t["episodes"],
            pct(&t["success_rate"]),
            ci(&t["success_ci95"])
        );
    }
    if let Some(d) = find(outputs, "deploy-twin") {
        md += &format!(
            "Over RTDE on the served twin (`calm demo`): {}/{} lifted; stops {}; current MAE mapped {:.3} A vs nominal {:.3} A; report `{}`.\n",
            d["successes"], d["episodes"], d["stops"], d["current_mae_mapped"].as_f64().unwrap_or(f64::NAN),
            d["current_mae_nominal"].as_f64().unwrap_or(f64::NAN), d["report"].as_str().unwrap_or("")
        );
    }
    // The gap diagnosis.
    if let Some(g) = find(outputs, "gap-diagnose") {
        md += &format!(
            "\n## Sim-to-real gap diagnosis\n\nHeld-out current MAE {:.4} → {:.4} A with the identified effects ({} found; `gap/summary.md`).\n",
            g["shrink"]["current_mae_before"].as_f64().unwrap_or(f64::NAN),
            g["shrink"]["current_mae_after"].as_f64().unwrap_or(f64::NAN),
            g["effects"].as_array().map_or(0, |a| a.len())
        );
        if let Some(n) = g["task_gap"]["note"].as_str() {
            md += &format!("\nTask level: {n} (`gap/task_gap.md`).\n");
        }
        if let Some(n) = g["closed"]["after"]["note"].as_str() {
            md += &format!("After fine-tuning on the identified effects: {n}.\n");
        }
    }
    let json: serde_json::Map<String, Value> = outputs.iter().cloned().collect();
    let jp = dir.join("report.json");
    write_atomic(
        &jp,
        &serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
    .map_err(|source| PipelineError::Io { path: jp, source })?;
    let p = dir.join("report.md");
    write_atomic(&p, &md).map_err(|source| PipelineError::Io {
        path: p.clone(),
        source,
    })?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn mapper_outputs(transformer_stopped: &str) -> Vec<(String, Value)> {
        let m = |mae: f64, hold: f64| {
            json!({"mae": mae, "rmse": 2.0 * mae,
                   "by_motion": [{"motion": "moving", "mae": mae, "windows": 900},
                                 {"motion": "hold", "mae": hold, "windows": 40}]})
        };
        vec![
            (
                "eval-mapper".into(),
                json!({"models": {"linear": m(0.28, 0.25), "transformer": m(0.03, 0.27)},
                       "recordings": [
                           {"data": "runs/x/paired.mcap",
                            "models": {"linear": {"mae": 0.25}, "transformer": {"mae": 0.025}}},
                           {"data": "runs/x/mapper-data/task-21.mcap",
                            "models": {"linear": {"mae": 0.31}, "transformer": {"mae": 0.062}}}]}),
            ),
            (
                "train-mapper-transformer".into(),
                json!({"heldout": {"training": {"epochs": 27, "best_epoch": 25, "stopped": transformer_stopped}}}),
            ),
        ]
    }

    /// The alignment table names how each learned mapper's training ended and its error in
    /// holds, and a run the wall clock stopped is called out as not reproducible.
    #[test]
    fn the_report_says_how_each_mapper_run_ended_and_flags_a_clock_stop() {
        let dir = tempfile::tempdir().unwrap();
        let md = write_pipeline_report(dir.path(), &mapper_outputs("max_epochs"), &[]).unwrap();
        let text = std::fs::read_to_string(md).unwrap();
        assert!(text.contains("| transformer | 0.0300 |"), "{text}");
        assert!(
            text.contains("| 0.2700 (40) | 27 (25) | max_epochs |"),
            "{text}"
        );
        assert!(!text.contains("wall-clock safety cap"), "{text}");
        // Several recordings: the heading says so and each recording has its row.
        assert!(
            text.contains("held-out 20 % of each of the 2 paired recordings"),
            "{text}"
        );
        assert!(
            text.contains("| task-21.mcap | 0.3100 | – | – | 0.0620 (0.200) |"),
            "{text}"
        );
        let md = write_pipeline_report(dir.path(), &mapper_outputs("time_budget"), &[]).unwrap();
        let text = std::fs::read_to_string(md).unwrap();
        assert!(
            text.contains("transformer: stopped by the wall-clock safety cap"),
            "{text}"
        );
    }
}
