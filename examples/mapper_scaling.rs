//! Held-out (test-set) MAE against minutes of training data, one line per mapper model: the
//! mean over the free-space random-waypoint recordings and the task-excitation recording.
//!
//! `cargo run --release --example mapper_scaling -- OUT.png MINUTES=EVAL.json ...` where each
//! EVAL.json is `calm eval-mapper --whole --data runs/mapper-test/*.mcap --models … --json` of
//! models trained on MINUTES of data (docs/MAPPER.md).

use std::collections::BTreeMap;

/// (minutes, MAE) points of one model.
type Points = Vec<(f64, f64)>;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((out, points)) = args.split_first() else {
        return Err("usage: mapper_scaling OUT.png MINUTES=EVAL.json ...".into());
    };
    // model → (free-space points, task points)
    let mut lines: BTreeMap<String, (Points, Points)> = BTreeMap::new();
    for p in points {
        let (m, file) = p.split_once('=').ok_or("expected MINUTES=EVAL.json")?;
        let minutes: f64 = m.parse()?;
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(file)?)?;
        let recs = v["recordings"]
            .as_array()
            .ok_or("no recordings in the eval JSON")?;
        let models = recs
            .first()
            .and_then(|r| r["models"].as_object())
            .ok_or("no models")?;
        for name in models.keys() {
            let mae = |task: bool| -> Vec<f64> {
                recs.iter()
                    .filter(|r| r["data"].as_str().unwrap_or("").contains("task") == task)
                    .filter_map(|r| r["models"][name]["mae"].as_f64())
                    .collect()
            };
            let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len().max(1) as f64;
            let e = lines.entry(name.clone()).or_default();
            e.0.push((minutes, mean(mae(false))));
            e.1.push((minutes, mean(mae(true))));
        }
    }
    let series = |task: bool| -> Vec<(String, Points)> {
        lines
            .iter()
            .filter(|(n, _)| n.as_str() != "linear")
            .map(|(n, (f, t))| {
                let mut pts = if task { t.clone() } else { f.clone() };
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                (n.clone(), pts)
            })
            .collect()
    };
    calm::report::xy_panels(
        std::path::Path::new(out),
        "Mapper test-set MAE vs training data (ur7e-default twin)",
        "training data (minutes)",
        &[
            ("free-space recordings (mean)".into(), series(false)),
            ("task-excitation recording".into(), series(true)),
        ],
        "MAE (A)",
    )?;
    println!("{out}");
    Ok(())
}
