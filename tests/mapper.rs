//! Current mapper (linear baseline so far): chronological windows, training-only normalisation,
//! the baseline recovers the drive gain, model folders are validated, streaming is decimated.

use std::process::Command;

use calm::actuator::{drive_gains, Effects};
use calm::collect::{collect, free_space};
use calm::config::Config;
use calm::mapper::{load_model, LinearMapper, MapperData, StreamingLinear, StreamingMapper, X_DIM};
use calm::record::paired::{PairedInfo, PairedRecording, PairedWriter};
use calm::robot::ModelName;
use calm::twin::Twin;

fn recording(dir: &std::path::Path, fx: &str, seconds: f64) -> std::path::PathBuf {
    let cfg = Config::profile("quick").unwrap();
    let path = dir.join("p.mcap");
    let info = PairedInfo { model: "ur7e".into(), hardware: "twin".into(), rate_hz: 120.0, k_drive: drive_gains(ModelName::Ur7e), effects_toml: String::new(), seed: 2, source: "test".into() };
    let mut w = PairedWriter::create(&path, &info).unwrap();
    let mut tw = Twin::new(&free_space(&cfg), Effects::parse(fx, "t").unwrap(), 2).unwrap();
    collect(&cfg, &mut tw, seconds, 2, &mut w, |_| {}).unwrap();
    w.finish().unwrap();
    path
}

#[test]
fn windows_never_cross_the_chronological_split() {
    let dir = tempfile::tempdir().unwrap();
    let rec = PairedRecording::load(&recording(dir.path(), "", 20.0)).unwrap();
    let d = MapperData::from_recording(&rec);
    assert_eq!(d.train_end, (d.len() as f64 * 0.8) as usize);
    let (h, f) = (120, 60);
    let tr = d.train_windows(h, f, 1);
    let he = d.held_windows(h, f, 1);
    assert!(!tr.is_empty() && !he.is_empty());
    assert!(tr.iter().all(|&t| t + 1 >= h && t + f <= d.train_end));
    assert!(he.iter().all(|&t| t + 1 - h >= d.train_end && t + f <= d.len()));
}

#[test]
fn normalization_comes_from_the_training_part_only() {
    let dir = tempfile::tempdir().unwrap();
    let rec = PairedRecording::load(&recording(dir.path(), "", 20.0)).unwrap();
    let mut d = MapperData::from_recording(&rec);
    let n0 = d.normalization(Some(0.001));
    let end = d.train_end;
    for k in end..d.len() {
        d.x[k] = [1e6; X_DIM];
        d.y[k] = [1e6; 6];
    }
    assert_eq!(n0, d.normalization(Some(0.001)));
    n0.validate().unwrap();
}

#[test]
fn linear_baseline_recovers_the_drive_gain_on_an_effect_free_twin() {
    let dir = tempfile::tempdir().unwrap();
    let rec = PairedRecording::load(&recording(dir.path(), "", 30.0)).unwrap();
    let d = MapperData::from_recording(&rec);
    let m = LinearMapper::fit(&d);
    let k = drive_gains(ModelName::Ur7e);
    for j in 0..3 {
        assert!((m.slope[j] - 1.0 / k[j]).abs() < 1e-6, "joint {j}: slope {} vs 1/k {}", m.slope[j], 1.0 / k[j]);
    }
}

#[test]
fn streaming_returns_every_fourth_update_without_history_mixups() {
    let m = LinearMapper { slope: [2.0; 6], offset: [0.5; 6] };
    let mut s = StreamingLinear::new(m, 4);
    let mut outs = Vec::new();
    for i in 0..12 {
        let mut x = [0.0; X_DIM];
        x[24] = i as f64;
        if let Some(c) = s.push(&x) {
            outs.push(c[0]);
        }
    }
    assert_eq!(outs, vec![2.0 * 3.0 + 0.5, 2.0 * 7.0 + 0.5, 2.0 * 11.0 + 0.5]);
    s.reset();
    assert!(s.push(&[0.0; X_DIM]).is_none());
}

#[test]
fn train_and_eval_cli_and_corrupt_folders() {
    let dir = tempfile::tempdir().unwrap();
    let data = recording(dir.path(), "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n", 40.0);
    let out = dir.path().join("linear");
    let calm = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_calm")).args(args).output().unwrap();
    let o = calm(&["train-mapper", "--data", data.to_str().unwrap(), "--model", "linear", "--out", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["model.json", "normalization.json", "metrics.json"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let plot = dir.path().join("plots");
    let o = calm(&["eval-mapper", "--data", data.to_str().unwrap(), "--models", out.to_str().unwrap(), "--plot", plot.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = &v["models"]["linear"];
    for k in ["mae", "rmse", "horizon_mae"] {
        assert!(m[k].as_f64().unwrap() > 0.0, "{k}");
    }
    assert_eq!(m["mae_per_joint"].as_array().unwrap().len(), 6);
    assert!(v["samples"].as_u64().unwrap() > 0);
    assert!(plot.join("fig5a.png").exists() && plot.join("fig5b.png").exists());

    // Corrupt folders: missing normalization, wrong shapes, non-finite weights.
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(out.join("model.json"), bad.join("model.json")).unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("normalization.json"), "{e}");
    std::fs::write(bad.join("normalization.json"), r#"{"x_mean":[0.0],"x_std":[1.0],"y_mean":[0,0,0,0,0,0],"y_std":[1,1,1,1,1,1]}"#).unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("x_mean") && e.contains("expected 30"), "{e}");
    std::fs::write(bad.join("model.json"), r#"{"kind":"linear","history":120,"horizon":60,"weights":{"slope":[1,1,1],"offset":[0,0,0,0,0,0]}}"#).unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("model.json"), "{e}");
    let o = calm(&["eval-mapper", "--data", data.to_str().unwrap(), "--models", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
}
