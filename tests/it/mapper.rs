//! Current mapper (linear baseline so far): chronological windows, training-only normalisation,
//! the baseline recovers the drive gain, model folders are validated, streaming is decimated.

use super::common::calm;

use calm::actuator::drive_gains;
use calm::config::Config;
use calm::mapper::{load_model, LinearMapper, MapperData, StreamingLinear, StreamingMapper, X_DIM};
use calm::record::paired::PairedRecording;
use calm::robot::ModelName;

/// The mapper data of a `recording` (see there).
fn twin_data(dir: &std::path::Path, fx: &str, seconds: f64) -> MapperData {
    MapperData::from_recording(&PairedRecording::load(&recording(dir, fx, seconds)).unwrap())
}

fn recording(dir: &std::path::Path, fx: &str, seconds: f64) -> std::path::PathBuf {
    super::common::twin_recording(dir, "p", fx, seconds, 2)
}

#[test]
fn windows_never_cross_the_chronological_split() {
    let dir = tempfile::tempdir().unwrap();
    let d = twin_data(dir.path(), "", 20.0);
    let train_end = d.parts[0].train_end;
    assert_eq!(train_end, (d.len() as f64 * 0.8) as usize);
    let (h, f) = (120, 60);
    let tr = d.train_windows(h, f, 1);
    let he = d.held_windows(h, f, 1);
    assert!(!tr.is_empty() && !he.is_empty());
    assert!(tr.iter().all(|&t| t + 1 >= h && t + f <= train_end));
    assert!(he
        .iter()
        .all(|&t| t + 1 - h >= train_end && t + f <= d.len()));
    // Every admissible window is there: the first and last of each part.
    assert_eq!((tr[0], *tr.last().unwrap()), (h - 1, train_end - f));
    assert_eq!(
        (he[0], *he.last().unwrap()),
        (train_end + h - 1, d.len() - f)
    );
}

#[test]
fn normalization_comes_from_the_training_part_only() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = twin_data(dir.path(), "", 20.0);
    let n0 = d.normalization(Some(0.001), Some(120));
    let end = d.parts[0].train_end;
    for k in end..d.len() {
        d.x[k] = [1e6; X_DIM];
        d.y[k] = [1e6; 6];
    }
    assert_eq!(n0, d.normalization(Some(0.001), Some(120)));
    n0.validate().unwrap();
}

#[test]
fn linear_baseline_recovers_the_drive_gain_on_an_effect_free_twin() {
    let dir = tempfile::tempdir().unwrap();
    let d = twin_data(dir.path(), "", 30.0);
    let m = LinearMapper::fit(&d);
    let k = drive_gains(ModelName::Ur7e);
    for j in 0..3 {
        assert!(
            (m.slope[j] - 1.0 / k[j]).abs() < 1e-6,
            "joint {j}: slope {} vs 1/k {}",
            m.slope[j],
            1.0 / k[j]
        );
    }
}

#[test]
fn streaming_returns_every_fourth_update_without_history_mixups() {
    let m = LinearMapper {
        slope: [2.0; 6],
        offset: [0.5; 6],
    };
    let mut s = StreamingLinear::new(m, 4);
    let mut outs = Vec::new();
    for i in 0..12 {
        let mut x = [0.0; X_DIM];
        x[24] = i as f64;
        if let Some(c) = s.push(&x) {
            outs.push(c[0]);
        }
    }
    assert_eq!(
        outs,
        vec![2.0 * 3.0 + 0.5, 2.0 * 7.0 + 0.5, 2.0 * 11.0 + 0.5]
    );
    s.reset();
    assert!(s.push(&[0.0; X_DIM]).is_none());
}

#[test]
fn train_and_eval_cli_and_corrupt_folders() {
    let dir = tempfile::tempdir().unwrap();
    let data = recording(
        dir.path(),
        "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n",
        40.0,
    );
    let out = dir.path().join("linear");
    let o = calm(&[
        "train-mapper",
        "--data",
        data.to_str().unwrap(),
        "--model",
        "linear",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["model.json", "normalization.json", "metrics.json"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // A window layout from the command line is checked as a config file's is, and lands in
    // the folder's normalization.
    let dil = dir.path().join("dilated");
    let train_with = |extra: &[&str]| {
        let mut args = vec!["train-mapper", "--data", data.to_str().unwrap(), "--model"];
        args.extend(["mlp", "--max-epochs", "1", "--out", dil.to_str().unwrap()]);
        args.extend(extra);
        calm(&args)
    };
    let o = train_with(&["--history-step", "8"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("history_recent"), "{e}");
    assert!(!dil.exists(), "a refused run wrote its folder");
    let o = train_with(&["--history-step", "2", "--history-recent", "60"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let norm: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dil.join("normalization.json")).unwrap())
            .unwrap();
    assert_eq!(
        norm["dilation"],
        serde_json::json!({"recent": 60, "step": 2})
    );
    let plot = dir.path().join("plots");
    let o = calm(&[
        "eval-mapper",
        "--data",
        data.to_str().unwrap(),
        "--models",
        out.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = &v["models"]["linear"];
    for k in ["mae", "rmse", "horizon_mae"] {
        assert!(m[k].as_f64().unwrap() > 0.0, "{k}");
    }
    assert_eq!(m["mae_per_joint"].as_array().unwrap().len(), 6);
    assert!(v["samples"].as_u64().unwrap() > 0);
    assert!(plot.join("fig5a.png").exists() && plot.join("fig5b.png").exists());
    // The speed bands split each joint's windows: their samples add up to the windows and
    // their sample-weighted MAEs to the joint's MAE.
    let bands = m["by_speed"].as_array().unwrap();
    assert_eq!(bands.len(), 5);
    let windows = m["windows"].as_u64().unwrap();
    for j in 0..6 {
        let n = |b: &serde_json::Value| b["samples_per_joint"][j].as_u64().unwrap();
        assert_eq!(bands.iter().map(n).sum::<u64>(), windows, "joint {j}");
        let sum: f64 = bands
            .iter()
            .map(|b| n(b) as f64 * b["mae_per_joint"][j].as_f64().unwrap())
            .sum();
        let mae = m["mae_per_joint"][j].as_f64().unwrap();
        assert!(
            (sum / windows as f64 - mae).abs() < 1e-9 * mae.max(1.0),
            "joint {j}"
        );
    }
    assert!(bands[4]["to"].is_null() && bands[0]["from"] == 0.0);

    // Corrupt folders: missing normalization, wrong shapes, non-finite weights.
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(out.join("model.json"), bad.join("model.json")).unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("normalization.json"), "{e}");
    std::fs::write(
        bad.join("normalization.json"),
        r#"{"x_mean":[0.0],"x_std":[1.0],"y_mean":[0,0,0,0,0,0],"y_std":[1,1,1,1,1,1]}"#,
    )
    .unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("x_mean") && e.contains("expected 30"), "{e}");
    std::fs::write(bad.join("model.json"), r#"{"kind":"linear","history":120,"horizon":60,"weights":{"slope":[1,1,1],"offset":[0,0,0,0,0,0]}}"#).unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("model.json"), "{e}");
    let o = calm(&[
        "eval-mapper",
        "--data",
        data.to_str().unwrap(),
        "--models",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

// ---- learned mappers (burn) ----

use calm::mapper::nets::Arch;
use calm::mapper::{save_model, StreamingNet, TrainJob};

/// In-process training draws from burn's one process-wide RNG (`Device::seed`), which tests
/// running in parallel would interleave: the tests that train here run one at a time
/// (regression: the killed-run resume test failed one run in two beside the others).
fn serial() -> std::sync::MutexGuard<'static, ()> {
    super::common::burn_serial()
}

fn tiny_cfg() -> calm::config::MapperSection {
    let mut c = Config::profile("quick").unwrap().mapper;
    c.history = 24;
    c.horizon = 8;
    // A contiguous window whatever the profile's layout (its recent rows may exceed 24).
    c.history_step = 1;
    c.history_recent = None;
    // The profile's GRU dense supervision cannot reach past the window's 24 rows.
    c.gru.dense_positions = c.gru.dense_positions.min(c.history);
    c.batch = 32;
    c.max_epochs = 2;
    c.train_stride = 8;
    c.eval_stride = 8;
    c.patience = 10;
    c
}

/// Streams the first `pushes` samples of `data` through `model` (a forecast every 4th push) and
/// checks each forecast made once `span` samples have arrived against the batch forecast of the
/// window ending there; returns how many it checked.
fn streams_as_batch(
    model: &calm::mapper::MapperModel,
    data: &MapperData,
    history: usize,
    pushes: usize,
    span: usize,
) -> usize {
    let mut s = StreamingNet::new(
        model.net().cloned().unwrap(),
        model.norm().clone(),
        history,
        4,
    );
    let mut checked = 0;
    for t in 0..pushes {
        if let Some(c) = s.push(&data.x[t]) {
            if t + 1 >= span {
                let want = model.forecast(&data.x, t)[0];
                for j in 0..6 {
                    assert!(
                        (c[j] - want[j]).abs() < 1e-5,
                        "t {t} joint {j}: stream {} vs batch {}",
                        c[j],
                        want[j]
                    );
                }
                checked += 1;
            }
        }
    }
    checked
}

fn tiny_transformer() -> Arch {
    tiny_transformer_with(0.1, 1)
}

/// The tiny Transformer with its dropout and rows per token.
fn tiny_transformer_with(dropout: f64, patch: usize) -> Arch {
    Arch::Transformer {
        d_model: 16,
        layers: 2,
        heads: 2,
        d_ff: 32,
        dropout,
        pos_init_std: 1.0,
        patch,
    }
}

/// The largest change of `model`'s first forecast at `t` when every channel of the row `lag`
/// samples back moves by 0.5.
fn change_from_row(
    model: &calm::mapper::MapperModel,
    x: &[[f64; X_DIM]],
    t: usize,
    lag: usize,
) -> f64 {
    let base = model.forecast(x, t)[0];
    let mut x = x.to_vec();
    for v in x[t - lag].iter_mut() {
        *v += 0.5;
    }
    let f = model.forecast(&x, t)[0];
    (0..6).map(|j| (f[j] - base[j]).abs()).fold(0.0, f64::max)
}

fn train_tiny(
    data: &MapperData,
    cfg: &calm::config::MapperSection,
    ck: &std::path::Path,
    seed: u64,
    resume: bool,
) -> Result<(calm::mapper::MapperModel, calm::mapper::TrainOutcome), calm::mapper::TrainError> {
    let arch = tiny_transformer_with(cfg.transformer.dropout, 1);
    let job = TrainJob {
        data,
        arch,
        lr: 1e-3,
        dense: 1,
        schedule: cfg.lr_schedule,
        max_epochs: cfg.max_epochs,
        cfg,
        seed,
        checkpoint: ck.to_path_buf(),
        resume,
    };
    calm::mapper::train::train(job, &mut |_, _, _, _| {})
}

/// A resumed run's epochs equal the uninterrupted run's: learning rate and held-out loss.
fn assert_same_trajectory(
    resumed: &[calm::mapper::train::EpochRecord],
    full: &[calm::mapper::train::EpochRecord],
) {
    assert_eq!(resumed.len(), full.len());
    for (a, b) in resumed.iter().zip(full) {
        assert_eq!(a.lr, b.lr, "epoch {}: the learning rate departs", a.epoch);
        assert!(
            (a.heldout_loss - b.heldout_loss).abs() <= 1e-6 * b.heldout_loss.abs().max(1e-3),
            "epoch {}: resumed run departs from the uninterrupted one: {} vs {}",
            a.epoch,
            a.heldout_loss,
            b.heldout_loss
        );
    }
}

/// 30 s of Coulomb-friction twin data and a 4-epoch tiny config without dropout, for the
/// killed-run tests.
fn killed_run_case() -> (tempfile::TempDir, MapperData, calm::config::MapperSection) {
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(
        dir.path(),
        "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n",
        30.0,
    );
    let mut cfg = tiny_cfg();
    cfg.transformer.dropout = 0.0;
    cfg.max_epochs = 4;
    (dir, data, cfg)
}

/// A fresh tiny-Transformer run (seed 5) into `part`, killed by a panic in epoch 3, after two
/// epochs' checkpoints.
fn kill_in_epoch_3(data: &MapperData, cfg: &calm::config::MapperSection, part: &std::path::Path) {
    let killed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let arch = Arch::Transformer {
            d_model: 16,
            layers: 2,
            heads: 2,
            d_ff: 32,
            dropout: 0.0,
            pos_init_std: 1.0,
            patch: 1,
        };
        let job = TrainJob {
            data,
            arch,
            lr: 1e-3,
            dense: 1,
            schedule: cfg.lr_schedule,
            max_epochs: cfg.max_epochs,
            cfg,
            seed: 5,
            checkpoint: part.to_path_buf(),
            resume: false,
        };
        calm::mapper::train::train(job, &mut |epoch, _, _, _| {
            assert!(epoch < 3, "killed in epoch 3")
        })
    }));
    assert!(killed.is_err());
}

/// A budget-schedule run killed mid-epoch (a panic in the progress callback after two epochs'
/// checkpoints) resumes onto the uninterrupted run's trajectory, learning rates included.
#[test]
fn slow_a_killed_budget_schedule_run_resumes_onto_the_same_trajectory() {
    let _serial = serial();
    let (dir, data, mut cfg) = killed_run_case();
    cfg.lr_schedule = calm::config::LrSchedule::Budget;
    let (_, full) = train_tiny(&data, &cfg, &dir.path().join("full"), 5, false).unwrap();
    let lrs: Vec<f64> = full.curve.iter().map(|c| c.lr).collect();
    assert!(
        lrs.windows(2).all(|w| w[1] < w[0]),
        "the budget schedule decays every epoch: {lrs:?}"
    );
    let part = dir.path().join("part");
    kill_in_epoch_3(&data, &cfg, &part);
    let (_, resumed) = train_tiny(&data, &cfg, &part, 5, true).unwrap();
    assert!(resumed.resumed);
    assert_eq!(resumed.curve.len(), 4);
    assert_same_trajectory(&resumed.curve, &full.curve);
}

/// A weight-averaged run killed mid-epoch resumes onto the uninterrupted run's trajectory: the
/// average (`ema.bpk`) and its update count come back with the raw weights, and the held-out
/// loss it reports is the average's (regression guard: a resume restarting the average from
/// the raw weights departs at the first resumed epoch).
#[test]
fn slow_a_killed_weight_averaged_run_resumes_onto_the_same_trajectory() {
    let _serial = serial();
    let (dir, data, mut cfg) = killed_run_case();
    cfg.lr_schedule = calm::config::LrSchedule::Plateau;
    cfg.ema_decay = 0.9;
    let (_, full) = train_tiny(&data, &cfg, &dir.path().join("full"), 5, false).unwrap();
    let mut raw = cfg.clone();
    raw.ema_decay = 0.0;
    let (_, plain) = train_tiny(&data, &raw, &dir.path().join("raw"), 5, false).unwrap();
    assert_ne!(
        full.curve[0].heldout_loss, plain.curve[0].heldout_loss,
        "averaging changes the model judged"
    );
    assert_eq!(
        full.curve[0].train_loss, plain.curve[0].train_loss,
        "but not the raw weights' training"
    );
    let part = dir.path().join("part");
    kill_in_epoch_3(&data, &cfg, &part);
    assert!(part.join("ema.bpk").is_file());
    let (_, resumed) = train_tiny(&data, &cfg, &part, 5, true).unwrap();
    assert!(resumed.resumed);
    assert_same_trajectory(&resumed.curve, &full.curve);
    // A checkpoint made without averaging is not resumed with it.
    let err = train_tiny(&data, &cfg, &dir.path().join("raw"), 5, true).unwrap_err();
    assert!(err.to_string().contains("other settings"), "{err}");
}

/// The budget schedule decays linearly to zero over the epoch budget, never below half the
/// last step, and depends on nothing else (no clock).
#[test]
fn budget_schedule_decays_linearly_over_the_epoch_budget() {
    use calm::mapper::train::budget_lr;
    assert_eq!(
        budget_lr(2e-3, 1, 30),
        2e-3,
        "epoch 1 runs at the full rate"
    );
    assert!((budget_lr(1.0, 16, 30) - 0.5).abs() < 1e-12);
    assert!((budget_lr(1.0, 30, 30) - 1.0 / 30.0).abs() < 1e-12);
    assert!(
        (budget_lr(1.0, 45, 30) - 0.5 / 30.0).abs() < 1e-12,
        "past the budget (a resumed run with a larger one): the floor"
    );
    assert!((budget_lr(1.0, 6, 10) - 0.5).abs() < 1e-12);
    for e in 1..40 {
        assert!(budget_lr(1.0, e + 1, 30) <= budget_lr(1.0, e, 30));
    }
}

/// A model's own epoch budget overrides `[mapper] max_epochs`, and the quick profile's
/// budgets are epochs, not wall-clock minutes: the time cap sits far above them.
#[test]
fn per_model_epoch_budgets_override_the_profile_and_bind_before_the_time_cap() {
    use calm::mapper::{LearnedKind, Recipe};
    let quick = Config::profile("quick").unwrap();
    let m = &quick.mapper;
    let e = |k| Recipe::for_kind(k, m).max_epochs;
    assert_eq!(
        (
            e(LearnedKind::Mlp),
            e(LearnedKind::Gru),
            e(LearnedKind::Transformer)
        ),
        (m.max_epochs, 45, 100)
    );
    assert!(m.max_minutes >= 60.0, "the wall clock is a safety cap only");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/quick.toml"))
        .unwrap()
        .replace("max_epochs = 100", "max_epochs = 0");
    let err = Config::from_toml(&text, "quick0.toml").unwrap_err();
    assert!(
        err.to_string().contains("mapper.transformer.max_epochs"),
        "{err}"
    );
}

/// Dense supervision (the loss on the last k tokens' forecasts) trains, keeps positions relative
/// to the first supervised token, refuses the MLP, and a checkpoint of one k does not resume
/// under another.
#[test]
fn dense_supervision_trains_and_refuses_a_resume_with_other_positions() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(
        dir.path(),
        "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n",
        30.0,
    );
    let mut cfg = tiny_cfg();
    cfg.max_epochs = 1;
    let ck = dir.path().join("ck");
    let job = |dense: usize, arch: Arch, resume: bool| TrainJob {
        data: &data,
        arch,
        lr: 1e-3,
        dense,
        schedule: cfg.lr_schedule,
        max_epochs: cfg.max_epochs,
        cfg: &cfg,
        seed: 2,
        checkpoint: ck.clone(),
        resume,
    };
    let (model, out) =
        calm::mapper::train::train(job(4, tiny_transformer(), false), &mut |_, _, _, _| {})
            .unwrap();
    assert!(out.best_heldout_loss.is_finite() && out.curve[0].train_loss.is_finite());
    assert_eq!(
        model.norm().anchor_lag,
        3,
        "positions relative to the first of the 4 supervised tokens"
    );
    let e = calm::mapper::train::train(job(2, tiny_transformer(), true), &mut |_, _, _, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("other settings"), "{e}");
    let e = calm::mapper::train::train(
        job(4, Arch::Mlp { hidden: vec![8] }, false),
        &mut |_, _, _, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("MLP"), "{e}");
    let (gru, _) = calm::mapper::train::train(
        job(3, gru(vec![6], vec![7], true), false),
        &mut |_, _, _, _| {},
    )
    .unwrap();
    assert_eq!(gru.norm().anchor_lag, 2);
}

#[test]
fn slow_training_resumes_after_an_interruption_and_continues_the_same_run() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(
        dir.path(),
        "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n",
        40.0,
    );
    let mut cfg = tiny_cfg();
    // Dropout draws from burn's shared RNG, whose order across the data-parallel threads is not
    // fixed: bit-exact continuation is checked without it.
    cfg.transformer.dropout = 0.0;
    // Stopping at max_epochs stands in for the interruption here, and the budget schedule plans
    // its decay over max_epochs (a killed budget run:
    // a_killed_budget_schedule_run_resumes_onto_the_same_trajectory).
    cfg.lr_schedule = calm::config::LrSchedule::Plateau;
    // One uninterrupted run of 3 epochs, and a run stopped after 2 then resumed to 3.
    cfg.max_epochs = 3;
    let (_, full) = train_tiny(&data, &cfg, &dir.path().join("full"), 3, false).unwrap();
    let part = dir.path().join("part");
    cfg.max_epochs = 2;
    let (_, two) = train_tiny(&data, &cfg, &part, 3, false).unwrap();
    assert_eq!((two.epochs, two.resumed), (2, false));
    cfg.max_epochs = 3; // stopping criteria may change on resume
    let (_, three) = train_tiny(&data, &cfg, &part, 3, true).unwrap();
    assert!(three.resumed);
    assert_eq!(three.epochs, 3);
    assert_eq!(three.curve.len(), 3);
    assert_same_trajectory(&three.curve, &full.curve);
    assert!(full
        .curve
        .iter()
        .all(|c| c.heldout_loss.is_finite() && c.train_loss.is_finite()));
    // Another seed (or architecture, or data) refuses to resume into the same checkpoint.
    let e = train_tiny(&data, &cfg, &part, 4, true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("other settings"), "{e}");
}

/// A dilated window (`history_step` > 1) reads samples older than H: its folder records the
/// layout, its windows start once the whole span has arrived, streaming gives the batch
/// forecast, and a sample between two taps changes nothing while the oldest tap does.
#[test]
fn a_dilated_window_reaches_past_h_samples_and_streams_as_it_trains() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(
        dir.path(),
        "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n",
        30.0,
    );
    let mut cfg = tiny_cfg();
    cfg.max_epochs = 1;
    cfg.history_step = 3;
    cfg.history_recent = Some(8);
    // 8 consecutive rows, then 16 three samples apart: lags 0..=7, 10, 13, …, 55.
    let span = 8 + 16 * 3;
    let (model, _) = train_tiny(&data, &cfg, &dir.path().join("ck"), 2, false).unwrap();
    let out = dir.path().join("dil");
    save_model(&out, &model, &serde_json::json!({})).unwrap();
    let loaded = load_model(&out).unwrap();
    assert_eq!(loaded.span(), span);
    assert_eq!(loaded.norm().dilation, model.norm().dilation);
    let held = data.held_windows(loaded.span(), cfg.horizon, 1);
    assert_eq!(held[0], data.parts[0].train_end + span - 1);

    assert!(streams_as_batch(&loaded, &data, cfg.history, 300, span) > 50);

    let moved = |lag: usize| change_from_row(&loaded, &data.x, 400, lag);
    assert_eq!(moved(9), 0.0, "lag 9 lies between the taps 7 and 10");
    assert!(
        moved(span - 1) > 1e-6,
        "the oldest tap, 55 samples back, is read"
    );
    assert_eq!(moved(span), 0.0, "nothing before the span is read");
}

/// A window in which joint 2's q^sim rises 10 mrad, holds, comes back 1 mrad and holds.
fn rise_hold_return() -> Vec<[f64; X_DIM]> {
    (0..40)
        .map(|k| {
            let mut r = [0.0; X_DIM];
            r[12 + 2] = 0.3
                + match k {
                    0..10 => 0.001 * k as f64,
                    10..20 => 0.01,
                    20 => 0.0095,
                    _ => 0.009,
                };
            r[26] = 1.5; // τ^sim, untouched by the hysteresis channels
            r
        })
        .collect()
}

/// An encoding with zero means and unit deviations (absolute positions, plain velocities) of
/// `width` values a row, checked, and `rows` encoded by it.
fn unit_encoding(
    hysteresis_widths: Vec<f64>,
    load_channel_velocity: Option<f64>,
    width: usize,
    rows: &[[f64; X_DIM]],
) -> (calm::mapper::Normalization, Vec<f32>) {
    let n = calm::mapper::Normalization {
        hysteresis_widths,
        load_channel_velocity,
        x_mean: vec![0.0; width],
        x_std: vec![1.0; width],
        ..calm::mapper::Normalization::identity(calm::mapper::Dilation::CONTIGUOUS, vec![], None)
    };
    n.validate().unwrap();
    assert_eq!(n.row_width(), width);
    let mut out = Vec::new();
    n.encode_window(rows, &mut out);
    assert_eq!(out.len(), rows.len() * width);
    (n, out)
}

#[test]
fn hysteresis_channels_hold_the_direction_of_the_last_motion() {
    let rows = rise_hold_return();
    let (w, width) = (0.004, X_DIM + 6);
    let (n, out) = unit_encoding(vec![w], None, width, &rows);
    let ch = |out: &[f32], r: usize, j: usize| out[r * width + X_DIM + j] as f64;
    // A half-width of 2 mrad: 0 at the oldest row, 0.5 after 1 mrad, 1 from 2 mrad on and
    // through the hold; 1 mrad back is halfway across the band, and that stays.
    let want = |r: usize| match r {
        0 => 0.0,
        1 => 0.5,
        2..20 => 1.0,
        20 => 0.75,
        _ => 0.5,
    };
    for r in 0..rows.len() {
        assert!(
            (ch(&out, r, 2) - want(r)).abs() < 1e-5,
            "row {r}: {}",
            ch(&out, r, 2)
        );
        for j in [0, 1, 3, 4, 5] {
            assert_eq!(ch(&out, r, j), 0.0, "joint {j} never moved");
        }
        // The 30 channels of x_m are as they were.
        assert_eq!(out[r * width + 14], rows[r][14] as f32);
        assert_eq!(out[r * width + 26], 1.5);
    }
    // The mirror negates a joint's hysteresis channels with the rest of its channels.
    let mut m = Vec::new();
    n.encode_window_signed(&rows, &[1.0, 1.0, -1.0, 1.0, 1.0, 1.0], &mut m);
    for r in 0..rows.len() {
        assert!((ch(&m, r, 2) + want(r)).abs() < 1e-5);
    }
    // Bad encodings are named.
    for (bad, what) in [
        (vec![0.0], "> 0"),
        (vec![f64::NAN], "> 0"),
        (vec![0.001; 9], "at most"),
    ] {
        let k = bad.len();
        let b = calm::mapper::Normalization {
            hysteresis_widths: bad,
            x_mean: vec![0.0; X_DIM + 6 * k],
            x_std: vec![1.0; X_DIM + 6 * k],
            ..n.clone()
        };
        let e = b.validate().unwrap_err().to_string();
        assert!(e.contains(what), "{e}");
    }
    let short = calm::mapper::Normalization {
        x_mean: vec![0.0; X_DIM],
        ..n.clone()
    };
    assert!(short.validate().unwrap_err().to_string().contains("x_mean"));
}

/// Saves `model` to `folder`, loads it back with the same normalisation, and checks that it
/// streams as its batch forecast over the first 200 samples; the folder, its
/// `normalization.json` and the loaded model.
fn round_trip_streams(
    model: &calm::mapper::MapperModel,
    folder: &std::path::Path,
    data: &MapperData,
    history: usize,
) -> (std::path::PathBuf, String, calm::mapper::MapperModel) {
    save_model(folder, model, &serde_json::json!({})).unwrap();
    let text = std::fs::read_to_string(folder.join("normalization.json")).unwrap();
    let loaded = load_model(folder).unwrap();
    assert_eq!(loaded.norm(), model.norm());
    assert!(streams_as_batch(&loaded, data, history, 200, history) > 30);
    (folder.to_path_buf(), text, loaded)
}

/// Load channels are tanh(q̇^sim / v)·|τ^sim| per joint and row, after the hysteresis
/// channels; the mirror negates them with the rest of the joint's channels.
#[test]
fn load_channels_carry_the_sign_of_motion_times_the_torque() {
    let v = 0.002;
    let rows: Vec<[f64; X_DIM]> = (0..8)
        .map(|k| {
            let mut r = [0.0; X_DIM];
            r[18 + 2] = 0.001 * (k as f64 - 4.0); // q̇^sim of the elbow, through zero
            r[24 + 2] = -12.0 + k as f64; // τ^sim of the elbow, negative
            r[18 + 1] = 0.3; // the shoulder moves at a constant speed under +40 N·m
            r[24 + 1] = 40.0;
            r
        })
        .collect();
    let width = X_DIM + 6 + 6;
    let (n, out) = unit_encoding(vec![0.004], Some(v), width, &rows);
    let ch = |out: &[f32], r: usize, j: usize| out[r * width + X_DIM + 6 + j] as f64;
    for (r, row) in rows.iter().enumerate() {
        let want = (row[20] / v).tanh() * row[26].abs();
        assert!(
            (ch(&out, r, 2) - want).abs() < 1e-4,
            "row {r}: {}",
            ch(&out, r, 2)
        );
        assert!((ch(&out, r, 1) - (0.3f64 / v).tanh() * 40.0).abs() < 1e-4);
        for j in [0, 3, 4, 5] {
            assert_eq!(ch(&out, r, j), 0.0, "joint {j} is still and unloaded");
        }
    }
    // Still: no channel, whatever the torque; the sign follows the motion, not the torque.
    assert_eq!(ch(&out, 4, 2), 0.0);
    assert!(ch(&out, 7, 2) > 0.0 && ch(&out, 0, 2) < 0.0);
    let mut m = Vec::new();
    n.encode_window_signed(&rows, &[1.0, 1.0, -1.0, 1.0, 1.0, 1.0], &mut m);
    for r in 0..rows.len() {
        assert!((ch(&m, r, 2) + ch(&out, r, 2)).abs() < 1e-5);
        assert_eq!(ch(&m, r, 1), ch(&out, r, 1));
    }
    for bad in [0.0, -0.01, f64::NAN] {
        let b = calm::mapper::Normalization {
            load_channel_velocity: Some(bad),
            ..n.clone()
        };
        let e = b.validate().unwrap_err().to_string();
        assert!(e.contains("load_channel_velocity"), "{e}");
    }
    // Statistics sized for no load channels are refused.
    let short = calm::mapper::Normalization {
        x_mean: vec![0.0; X_DIM + 6],
        x_std: vec![1.0; X_DIM + 6],
        ..n.clone()
    };
    assert!(short.validate().unwrap_err().to_string().contains("x_mean"));
}

#[test]
fn a_model_with_load_channels_trains_round_trips_and_streams_as_it_trains() {
    let _serial = serial();
    let (dir, data, mut cfg) = killed_run_case();
    cfg.max_epochs = 1;
    cfg.load_channel_velocity = 0.01;
    cfg.transformer.load_channel_velocity = None;
    let (model, out) = train_tiny(&data, &cfg, &dir.path().join("ck"), 4, false).unwrap();
    assert!(out.best_heldout_loss.is_finite());
    let norm = model.norm();
    assert_eq!(norm.load_channel_velocity, Some(0.01));
    assert_eq!(
        norm.row_width(),
        X_DIM + 6 * cfg.hysteresis_widths.len() + 6
    );
    let c0 = norm.row_width() - 6;
    // The statistics come from the training windows: the channels vary there.
    assert!(
        norm.x_std[c0..].iter().all(|s| *s > 1e-3),
        "{:?}",
        &norm.x_std[c0..]
    );
    let (folder, text, _) =
        round_trip_streams(&model, &dir.path().join("load"), &data, cfg.history);
    assert!(text.contains("\"load_channel_velocity\": 0.01"), "{text}");
    // A folder without the key is one without the channels: its statistics no longer fit.
    std::fs::write(
        folder.join("normalization.json"),
        text.replace("\"load_channel_velocity\": 0.01,", ""),
    )
    .unwrap();
    let e = load_model(&folder).unwrap_err().to_string();
    assert!(e.contains("normalization.json"), "{e}");
}

#[test]
fn a_model_with_hysteresis_channels_trains_round_trips_and_streams_as_it_trains() {
    let _serial = serial();
    let (dir, data, mut cfg) = killed_run_case();
    cfg.max_epochs = 1;
    cfg.hysteresis_widths = vec![0.002, 0.01];
    cfg.load_channel_velocity = 0.0;
    let (model, out) = train_tiny(&data, &cfg, &dir.path().join("ck"), 4, false).unwrap();
    assert!(out.best_heldout_loss.is_finite());
    let norm = model.norm();
    assert_eq!(norm.row_width(), X_DIM + 12);
    // The statistics come from the training windows: the channels vary there.
    assert!(
        norm.x_std[X_DIM..].iter().all(|s| *s > 0.05),
        "{:?}",
        &norm.x_std[X_DIM..]
    );
    let (folder, text, loaded) =
        round_trip_streams(&model, &dir.path().join("hyst"), &data, cfg.history);
    assert!(text.contains("hysteresis_widths"), "{text}");
    // The window's q^sim rows reach the forecast through the hysteresis channels too: moving
    // only q^sim of the oldest row changes it.
    let t = 300;
    let base = loaded.forecast(&data.x, t)[0];
    let mut x = data.x.clone();
    x[t + 1 - cfg.history][12..18]
        .iter_mut()
        .for_each(|v| *v += 0.02);
    let f = loaded.forecast(&x, t)[0];
    assert!((0..6).any(|j| (f[j] - base[j]).abs() > 1e-6));

    // A folder whose statistics do not match its widths is refused, naming the file.
    std::fs::write(
        folder.join("normalization.json"),
        text.replace("\"hysteresis_widths\": [", "\"hysteresis_widths\": [0.05, "),
    )
    .unwrap();
    let e = load_model(&folder).unwrap_err().to_string();
    assert!(e.contains("normalization.json"), "{e}");
}

#[test]
fn a_patched_transformer_trains_round_trips_and_streams_as_it_trains() {
    let _serial = serial();
    let (dir, data, mut cfg) = killed_run_case();
    cfg.max_epochs = 1;
    let job = |patch: usize, dense: usize| TrainJob {
        data: &data,
        arch: tiny_transformer_with(0.0, patch),
        lr: 1e-3,
        dense,
        schedule: cfg.lr_schedule,
        max_epochs: cfg.max_epochs,
        cfg: &cfg,
        seed: 3,
        checkpoint: dir.path().join("ck"),
        resume: false,
    };
    // 24 rows in tokens of 4.
    let (model, out) = calm::mapper::train::train(job(4, 1), &mut |_, _, _, _| {}).unwrap();
    assert!(out.best_heldout_loss.is_finite());
    let folder = dir.path().join("p4");
    save_model(&folder, &model, &serde_json::json!({})).unwrap();
    let spec = std::fs::read_to_string(folder.join("model.json")).unwrap();
    assert!(spec.contains("\"patch\": 4"), "{spec}");
    let loaded = load_model(&folder).unwrap();
    assert_eq!(loaded.span(), cfg.history);
    assert!(streams_as_batch(&loaded, &data, cfg.history, 200, cfg.history) > 30);

    // Every row of the window is read, the oldest of the oldest token included, and nothing
    // before it.
    let moved = |lag: usize| change_from_row(&loaded, &data.x, 300, lag);
    for lag in [1, 2, 3, cfg.history - 1] {
        assert!(moved(lag) > 1e-6, "row {lag} samples back is not read");
    }
    assert_eq!(moved(cfg.history), 0.0, "nothing before the window is read");

    // Refused with an error, not a panic: tokens that do not tile the window (a job or a
    // folder's model.json), and dense supervision over patched tokens.
    let e = calm::mapper::train::check_job(&job(5, 1)).unwrap_err();
    assert!(matches!(e, calm::mapper::TrainError::Model(_)), "{e}");
    let e = calm::mapper::train::check_job(&job(4, 2)).unwrap_err();
    assert!(
        matches!(e, calm::mapper::TrainError::DensePositions { .. }),
        "{e}"
    );
    std::fs::write(
        folder.join("model.json"),
        spec.replace("\"patch\": 4", "\"patch\": 5"),
    )
    .unwrap();
    let e = load_model(&folder).unwrap_err().to_string();
    assert!(e.contains("model.json") && e.contains("patch"), "{e}");
}

#[test]
fn learned_folder_round_trips_streaming_matches_batch_and_corruption_is_named() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(
        dir.path(),
        "[[effect]]\nkind = \"viscous\"\ncoeff = [4, 4, 3, 1, 1, 1]\n",
        30.0,
    );
    let mut cfg = tiny_cfg();
    cfg.max_epochs = 1;
    let (model, _) = train_tiny(&data, &cfg, &dir.path().join("ck"), 1, false).unwrap();
    let out = dir.path().join("tf");
    save_model(&out, &model, &serde_json::json!({})).unwrap();
    let loaded = load_model(&out).unwrap();
    let ts: Vec<usize> = data.held_windows(cfg.history, cfg.horizon, 17);
    let a = model.forecast_batch(&data.x, &ts);
    let b = loaded.forecast_batch(&data.x, &ts);
    let worst = a
        .iter()
        .flatten()
        .flatten()
        .zip(b.iter().flatten().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-9,
        "a saved and reloaded mapper must forecast identically (max diff {worst})"
    );
    assert!(a.iter().flatten().flatten().all(|v| v.is_finite()));

    // Streaming from the episode start: every 4th push equals the batch forecast's first step
    // of the window ending there (once a full history has arrived).
    assert!(streams_as_batch(&loaded, &data, cfg.history, 200, cfg.history) > 30);

    // Corruption: garbage weights, an architecture that does not match the weights, a
    // normalization with a bad velocity scale.
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    for f in ["model.json", "normalization.json"] {
        std::fs::copy(out.join(f), bad.join(f)).unwrap();
    }
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("weights.bpk"), "{e}");
    std::fs::write(bad.join("weights.bpk"), b"not a burnpack file").unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("weights.bpk"), "{e}");
    std::fs::copy(out.join("weights.bpk"), bad.join("weights.bpk")).unwrap();
    let spec = std::fs::read_to_string(out.join("model.json"))
        .unwrap()
        .replace("\"d_model\": 16", "\"d_model\": 32");
    std::fs::write(bad.join("model.json"), spec).unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("does not match"), "{e}");
    std::fs::copy(out.join("model.json"), bad.join("model.json")).unwrap();
    let norm = std::fs::read_to_string(out.join("normalization.json"))
        .unwrap()
        .replace("\"velocity_scale\": 0.0005", "\"velocity_scale\": -1.0");
    std::fs::write(bad.join("normalization.json"), norm).unwrap();
    let e = load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("velocity_scale"), "{e}");
}

#[test]
fn slow_train_mapper_cli_trains_a_transformer_resumes_and_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let data = recording(
        dir.path(),
        "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n",
        40.0,
    );
    let mut cfg = Config::profile("quick").unwrap();
    cfg.mapper = tiny_cfg();
    cfg.mapper.transformer = calm::config::TransformerSection {
        d_model: 16,
        layers: 1,
        heads: 2,
        d_ff: 32,
        dropout: 0.0,
        pos_init_std: 1.0,
        lr: 1e-3,
        dense_positions: 1,
        patch: 1,
        lr_schedule: None,
        max_epochs: None,
        load_channel_velocity: None,
    };
    let cfg_path = dir.path().join("tiny.toml");
    std::fs::write(&cfg_path, toml::to_string(&cfg).unwrap()).unwrap();
    let out = dir.path().join("tf");
    let base = [
        "train-mapper",
        "--data",
        data.to_str().unwrap(),
        "--model",
        "transformer",
        "--config",
        cfg_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    let o = calm(&[&base[..], &["--max-epochs", "1"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["heldout"]["training"]["epochs"], 1);
    for f in [
        "model.json",
        "normalization.json",
        "metrics.json",
        "weights.bpk",
        "checkpoint/state.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let o = calm(&[&base[..], &["--max-epochs", "2", "--resume"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["heldout"]["training"]["epochs"], 2);
    assert_eq!(v["heldout"]["training"]["resumed"], true);
    assert!(out.join("learning_curve.png").exists());
    let o = calm(&[
        "eval-mapper",
        "--data",
        data.to_str().unwrap(),
        "--models",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["models"]["tf"]["mae"].as_f64().unwrap().is_finite());
    // Resuming with another seed is refused with exit code 2.
    let o = calm(&[&base[..], &["--resume", "--seed", "9"]].concat());
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("other settings"));
}

#[test]
fn shipped_mapper_models_load_and_forecast() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut loaded = 0;
    for set in [
        "mapper-ur7e-default-quick",
        "mapper-ur7e-default-quick-long",
        "mapper-ur3e-quick",
    ] {
        for kind in ["linear", "mlp", "gru", "transformer"] {
            let dir = root.join(set).join(kind);
            let m = load_model(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
            let (_, f) = m.windows();
            // The samples a window reaches back (a dilated one: more than its rows).
            let h = m.span();
            let x: Vec<[f64; X_DIM]> = (0..h + 3)
                .map(|k| std::array::from_fn(|c| ((k * 3 + c) as f64 * 0.01).sin()))
                .collect();
            let fc = m.forecast(&x, h + 2);
            assert_eq!(fc.len(), f);
            assert!(
                fc.iter().flatten().all(|v| v.is_finite()),
                "{}",
                dir.display()
            );
            let metrics: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap())
                    .unwrap();
            assert!(metrics["mae"].as_f64().unwrap() > 0.0);
            loaded += 1;
        }
    }
    assert_eq!(loaded, 12);
}

#[test]
fn relative_encoding_ignores_where_on_the_trajectory_the_motion_happened() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(dir.path(), "", 20.0);
    let h = 24;
    let rel = data.normalization(Some(0.0005), Some(h));
    let abs = data.normalization(Some(0.0005), None);
    assert!(rel.relative_positions && !abs.relative_positions);
    // The same window moved elsewhere in joint space (q^cmd and q^sim of a joint by one offset).
    let t = data.parts[0].train_end - 10;
    let window = &data.x[t + 1 - h..=t];
    let shift = [0.3, -0.2, 0.15, 0.5, -0.4, 1.0];
    let moved: Vec<[f64; X_DIM]> = window
        .iter()
        .map(|r| {
            let mut r = *r;
            for j in 0..6 {
                r[j] += shift[j];
                r[12 + j] += shift[j];
            }
            r
        })
        .collect();
    let enc = |n: &calm::mapper::Normalization, w: &[[f64; X_DIM]]| {
        let mut v = Vec::new();
        n.encode_window(w, &mut v);
        v
    };
    let (a, b) = (enc(&rel, window), enc(&rel, &moved));
    assert_eq!(a.len(), h * X_DIM);
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 1e-4,
        "relative encoding must not see the offset (max diff {worst})"
    );
    let worst_abs = enc(&abs, window)
        .iter()
        .zip(&enc(&abs, &moved))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst_abs > 0.1,
        "absolute encoding should see it ({worst_abs})"
    );
    // The latest q^sim is the reference: it encodes as exactly its z-scored zero.
    let last = &a[(h - 1) * X_DIM..];
    for j in 0..6 {
        assert!(
            (last[12 + j] as f64 - (0.0 - rel.x_mean[12 + j]) / rel.x_std[12 + j]).abs() < 1e-5
        );
    }
    // Mirroring encodes the negated window.
    let neg: Vec<[f64; X_DIM]> = window.iter().map(|r| r.map(|v| -v)).collect();
    let mut m = Vec::new();
    rel.encode_window_signed(window, &[-1.0; 6], &mut m);
    let worst = m
        .iter()
        .zip(&enc(&rel, &neg))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 1e-4,
        "mirrored window must equal the negated one (max diff {worst})"
    );
    // One joint mirrored: only its five channels change.
    let mut one = Vec::new();
    rel.encode_window_signed(window, &[1.0, 1.0, -1.0, 1.0, 1.0, 1.0], &mut one);
    for (i, (x, y)) in one.iter().zip(&a).enumerate() {
        if (i % X_DIM) % 6 != 2 {
            assert_eq!(
                x,
                y,
                "channel {} of a joint not mirrored changed",
                i % X_DIM
            );
        }
    }
    assert!(one.iter().zip(&a).any(|(x, y)| x != y));
}

#[test]
fn first_step_weight_adds_a_huber_term_on_the_first_forecast_step_only() {
    let _serial = serial();
    let dev = calm::nn::cpu();
    let mut cfg = tiny_cfg();
    cfg.lambda_d1 = 0.0;
    cfg.lambda_d2 = 0.0;
    let (f, e0) = (8, 0.5f32);
    let pred = calm::nn::tensor3(vec![0.0; f * 6], [1, f, 6], &dev);
    let mut tv = vec![0.0; f * 6];
    tv[..6].fill(e0);
    let target = calm::nn::tensor3(tv, [1, f, 6], &dev);
    let loss = |w: f64| {
        let mut c = cfg.clone();
        c.first_step_weight = w;
        calm::nn::to_vec(calm::mapper::train::alignment_loss(
            pred.clone(),
            target.clone(),
            &c,
            None,
        ))[0] as f64
    };
    let h = 0.5 * (e0 as f64).powi(2);
    assert!((loss(0.0) - h / f as f64).abs() < 1e-7, "{}", loss(0.0));
    assert!(
        (loss(3.0) - (h / f as f64 + 3.0 * h)).abs() < 1e-6,
        "{}",
        loss(3.0)
    );
}

#[test]
fn joint_weights_scale_each_joints_loss_by_its_current_spread_to_the_power() {
    use calm::mapper::train::{alignment_loss, joint_weights};
    let _serial = serial();
    let dev = calm::nn::cpu();
    let mut norm =
        calm::mapper::Normalization::identity(calm::mapper::Dilation::CONTIGUOUS, vec![], None);
    norm.y_std = vec![0.5, 4.0, 2.0, 0.5, 0.25, 0.25];
    assert!(joint_weights(&norm, 0.0).is_none());
    // p = 1: the weights are the spreads over their mean (1.25).
    let w = joint_weights(&norm, 1.0).unwrap();
    for (j, s) in norm.y_std.iter().enumerate() {
        assert!((w[j] as f64 - s / 1.25).abs() < 1e-6, "{w:?}");
    }
    assert!((w.iter().sum::<f32>() - 6.0).abs() < 1e-5);
    // p = 0.5 sits between alike and p = 1, in the spreads' order.
    let half = joint_weights(&norm, 0.5).unwrap();
    assert!(half[1] > 1.0 && half[1] < w[1] && half[4] < 1.0 && half[4] > w[4]);
    // The loss: an error on joint 1 alone counts w[1] times what it counts unweighted.
    let mut cfg = tiny_cfg();
    cfg.lambda_d1 = 0.0;
    cfg.lambda_d2 = 0.0;
    cfg.first_step_weight = 0.0;
    let f = 4;
    let pred = calm::nn::tensor3(vec![0.0; f * 6], [1, f, 6], &dev);
    let mut tv = vec![0.0; f * 6];
    for k in 0..f {
        tv[k * 6 + 1] = 0.5;
    }
    let target = calm::nn::tensor3(tv, [1, f, 6], &dev);
    let l = |w: Option<&[f32; 6]>| {
        calm::nn::to_vec(alignment_loss(pred.clone(), target.clone(), &cfg, w))[0] as f64
    };
    let alike = l(None);
    assert!((alike - 0.5 * 0.25 / 6.0).abs() < 1e-7, "{alike}");
    assert!((l(Some(&w)) - alike * w[1] as f64).abs() < 1e-6);
    assert!((l(Some(&[1.0; 6])) - alike).abs() < 1e-7);
}

#[test]
fn slow_time_budget_starts_no_epoch_that_would_end_past_it() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(
        dir.path(),
        "[[effect]]\nkind = \"viscous\"\ncoeff = [1, 1, 1, 1, 1, 1]\n",
        30.0,
    );
    let mut cfg = tiny_cfg();
    cfg.max_epochs = 5;
    // Far less than one epoch: a fresh run still trains one, then stops for the budget.
    cfg.max_minutes = 1e-6;
    let ck = dir.path().join("ck");
    let (_, out) = train_tiny(&data, &cfg, &ck, 3, false).unwrap();
    assert_eq!(
        (out.epochs, out.stopped.as_str()),
        (1, "time_budget"),
        "{out:?}"
    );
    // Resuming with the budget spent adds nothing and still returns the best weights.
    let (model, out) = train_tiny(&data, &cfg, &ck, 3, true).unwrap();
    assert_eq!(
        (out.epochs, out.stopped.as_str(), out.resumed),
        (1, "time_budget", true)
    );
    assert!(model
        .forecast_batch(&data.x, &data.held_windows(24, 8, 50))
        .iter()
        .flatten()
        .flatten()
        .all(|v| v.is_finite()));
    // A budget that fits the epochs lets them all run.
    cfg.max_minutes = 60.0;
    let (_, out) = train_tiny(&data, &cfg, &ck, 3, true).unwrap();
    assert_eq!(out.epochs, 5, "{out:?}");
}

#[test]
fn mirror_augmented_training_runs_and_forecasts_finite_currents() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = twin_data(
        dir.path(),
        "[[effect]]\nkind = \"coulomb\"\ntorque = [3, 3, 2, 1, 1, 1]\n",
        30.0,
    );
    let mut cfg = tiny_cfg();
    cfg.max_epochs = 1;
    cfg.mirror_augmentation = calm::config::Mirror::Joint;
    cfg.transformer.dropout = 0.0;
    let (model, out) = train_tiny(&data, &cfg, &dir.path().join("ck"), 5, false).unwrap();
    assert!(out.curve[0].train_loss.is_finite() && out.curve[0].heldout_loss.is_finite());
    let ts = data.held_windows(cfg.history, cfg.horizon, 31);
    assert!(model
        .forecast_batch(&data.x, &ts)
        .iter()
        .flatten()
        .flatten()
        .all(|v| v.is_finite()));
}

#[test]
fn several_recordings_keep_their_own_splits_and_pool_the_training_statistics() {
    use calm::mapper::DataError;
    let dir = tempfile::tempdir().unwrap();
    let load = |name: &str, seconds: f64, seed: u64| {
        PairedRecording::load(&super::common::twin_recording(
            dir.path(),
            name,
            "",
            seconds,
            seed,
        ))
        .unwrap()
    };
    let (a, mut b) = (load("a", 20.0, 2), load("b", 10.0, 3));
    let d = MapperData::from_recordings(&[&a, &b], 0.8).unwrap();
    assert_eq!(d.len(), a.samples.len() + b.samples.len());
    assert_eq!(d.parts.len(), 2);
    assert_eq!(d.parts[1].start, a.samples.len());
    let (h, f) = (120, 60);
    let inside = |t: usize, lo: usize, hi: usize| t + 1 >= lo + h && t + f <= hi;
    let tr = d.train_windows(h, f, 1);
    assert!(tr
        .iter()
        .all(|&t| d.parts.iter().any(|p| inside(t, p.start, p.train_end))));
    let he = d.held_windows(h, f, 1);
    assert!(he
        .iter()
        .all(|&t| d.parts.iter().any(|p| inside(t, p.train_end, p.end))));
    // Both recordings contribute windows, and the per-recording held-out windows partition them.
    assert!(tr.iter().any(|&t| t < d.parts[1].start) && tr.iter().any(|&t| t > d.parts[1].start));
    let per: Vec<usize> = (0..2).flat_map(|k| d.held_windows_of(k, h, f, 1)).collect();
    assert_eq!(per, he);
    // The normalisation pools the training parts, and only them.
    let n = d.normalization(None, None);
    let train: Vec<usize> = d.train_samples().collect();
    let mean = train.iter().map(|&k| d.y[k][1]).sum::<f64>() / train.len() as f64;
    assert!((n.y_mean[1] - mean).abs() < 1e-9 * mean.abs().max(1.0));
    assert_eq!(train.len(), d.train_len());
    // A test recording is held out whole.
    let t = MapperData::from_recordings(&[&b], 0.0).unwrap();
    assert!(t.train_windows(h, f, 1).is_empty());
    assert_eq!(t.held_windows(h, f, 1).len(), b.samples.len() + 2 - h - f);
    // Recordings at different rates do not join.
    b.info.rate_hz = 100.0;
    assert!(matches!(
        MapperData::from_recordings(&[&a, &b], 0.8),
        Err(DataError::Rate { index: 1, .. })
    ));
    assert!(matches!(
        MapperData::from_recordings(&[], 0.8),
        Err(DataError::Empty)
    ));
}

/// The test set cannot be trained on, and `eval-mapper` reports each recording (held out
/// whole with `--whole`) and the mean over them.
#[test]
fn test_set_recordings_are_refused_for_training_and_reported_one_by_one() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let train = super::common::twin_recording(p, "train", "", 20.0, 2);
    let test_a = super::common::twin_recording(p, "test-a", "", 10.0, 9001);
    let test_b = super::common::twin_recording(p, "test-b", "", 10.0, 9002);
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let refused = p.join("refused");
    let out = calm(&[
        "train-mapper",
        "--data",
        &s(&train),
        &s(&test_a),
        "--model",
        "linear",
        "--out",
        &s(&refused),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("9001") && err.contains("test set"), "{err}");
    assert!(!refused.exists(), "a refused run wrote its folder");
    let lin = p.join("linear");
    let out = calm(&[
        "train-mapper",
        "--data",
        &s(&train),
        "--model",
        "linear",
        "--out",
        &s(&lin),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = calm(&[
        "eval-mapper",
        "--whole",
        "--data",
        &s(&test_a),
        &s(&test_b),
        "--models",
        &s(&lin),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let recs = v["recordings"].as_array().unwrap();
    assert_eq!(recs.len(), 2);
    let maes: Vec<f64> = recs
        .iter()
        .map(|r| r["models"]["linear"]["mae"].as_f64().unwrap())
        .collect();
    assert!(maes.iter().all(|m| *m > 0.0 && m.is_finite()));
    let mean = v["mean"]["linear"]["mae"].as_f64().unwrap();
    assert!((mean - (maes[0] + maes[1]) / 2.0).abs() < 1e-12);
    assert_eq!(v["mean"]["linear"]["ratio_to_linear"].as_f64(), Some(1.0));
    // Whole recordings: every window of 10 s (H = 120, F = 60 in the quick profile).
    let n = 1200 + 2 - 120 - 60;
    assert_eq!(recs[0]["windows"].as_u64(), Some(n as u64));
    assert_eq!(v["samples"].as_u64(), Some(2 * n as u64));
    // A window reaching 2.5 s back (300 samples) is plotted on a whole recording from where
    // its first window ends, not from 2 s in (40 s of training data: ten windows' worth).
    let train_long = super::common::twin_recording(p, "train-long", "", 40.0, 3);
    let long = p.join("long");
    let out = calm(&[
        "train-mapper",
        "--data",
        &s(&train_long),
        "--model",
        "mlp",
        "--max-epochs",
        "1",
        "--history-step",
        "4",
        "--history-recent",
        "60",
        "--out",
        &s(&long),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plots = p.join("plots");
    let out = calm(&[
        "eval-mapper",
        "--whole",
        "--data",
        &s(&test_a),
        "--models",
        &s(&long),
        &s(&lin),
        "--plot",
        &s(&plots),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(plots.join("fig5a.png").exists() && plots.join("fig5b.png").exists());
}

/// Task excitation plays each command stream sample by sample after a move to its start, and
/// cycles the streams when the recording outlasts them.
#[test]
fn task_excitation_plays_its_streams_verbatim_after_a_move_to_their_start() {
    use calm::collect::{collect, free_space, CollectError, Excitation};
    use calm::record::paired::PairedWriter;
    let cfg = Config::profile("quick").unwrap();
    let home = cfg.sim.home_q;
    let stream: Vec<([f64; 6], [f64; 6])> = (0..240)
        .map(|k| {
            let mut q = home;
            q[0] += 0.2 + 0.001 * k as f64;
            q[1] -= 0.0005 * k as f64;
            (q, [0.12, -0.06, 0.0, 0.0, 0.0, 0.0])
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("task.mcap");
    let info = super::common::twin_info(1, "task");
    let fx = calm::actuator::Effects::none();
    let mut twin = calm::twin::Twin::new(&free_space(&cfg), fx.clone(), 1).unwrap();
    let mut w = PairedWriter::create(&path, &info).unwrap();
    let ex = Excitation::Streams(vec![stream.clone()]);
    let sum = collect(&cfg, &mut twin, 8.0, 1, &ex, &mut w, |_| {}).unwrap();
    w.finish().unwrap();
    assert_eq!((sum.excitation, sum.waypoints), ("task", 0));
    assert!(sum.streams >= 2, "{sum:?}");
    let rec = PairedRecording::load(&path).unwrap();
    assert_eq!(rec.info.excitation, "task");
    let starts: Vec<usize> = (0..rec.samples.len())
        .filter(|&i| (rec.samples[i].cmd_q, rec.samples[i].cmd_qd) == stream[0])
        .collect();
    assert!(starts.len() >= 2, "the stream was not cycled: {starts:?}");
    for &i in &starts {
        for (k, (q, qd)) in stream.iter().enumerate().take(rec.samples.len() - i) {
            assert_eq!(
                (rec.samples[i + k].cmd_q, rec.samples[i + k].cmd_qd),
                (*q, *qd)
            );
        }
    }
    // The move to the start is continuous from home.
    let first = &rec.samples[0].cmd_q;
    assert!((0..6).all(|j| (first[j] - home[j]).abs() < 0.01));
    // No stream to play is an error, not an empty recording.
    let mut w = PairedWriter::create(&dir.path().join("empty.mcap"), &info).unwrap();
    let r = collect(
        &cfg,
        &mut twin,
        1.0,
        1,
        &Excitation::Streams(vec![]),
        &mut w,
        |_| {},
    );
    assert!(matches!(r, Err(CollectError::NoStream)));
}

#[test]
fn a_plain_gru_folder_still_loads_and_its_model_json_has_no_encoder_or_head() {
    // The shipped folders' GRUs predate the encoder and head: they load as plain GRUs.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models/mapper-ur7e-default-quick/gru");
    let model = load_model(&dir).unwrap();
    let calm::mapper::ModelSpec::Learned { arch, .. } = model.spec() else {
        panic!("a learned folder");
    };
    assert_eq!(
        arch,
        Arch::Gru {
            hidden: 96,
            layers: 2,
            encoder: vec![],
            head: vec![],
            skip_input: false,
        }
    );
    let json = serde_json::to_string(&arch).unwrap();
    assert!(
        !json.contains("encoder") && !json.contains("head") && !json.contains("skip"),
        "{json}"
    );
    let e = gru(vec![6], vec![0], false).validate(20).unwrap_err();
    assert!(e.to_string().contains("encoder and head"), "{e}");
    for skip in [false, true] {
        let arch = gru(vec![6], vec![7], skip);
        let back: Arch = serde_json::from_str(&serde_json::to_string(&arch).unwrap()).unwrap();
        assert_eq!(back, arch);
    }
}

/// A small GRU mapper of width 8 and one layer.
fn gru(encoder: Vec<usize>, head: Vec<usize>, skip_input: bool) -> Arch {
    Arch::Gru {
        hidden: 8,
        layers: 1,
        encoder,
        head,
        skip_input,
    }
}

/// A model section's `load_channel_velocity` overrides `[mapper]`'s; 0 means none.
#[test]
fn a_models_own_load_channels_override_the_shared_ones() {
    use calm::mapper::train::load_channels;
    let mut cfg = tiny_cfg();
    let mlp = Arch::Mlp { hidden: vec![8] };
    let g = gru(vec![], vec![], false);
    let t = tiny_transformer();
    cfg.load_channel_velocity = 0.0;
    assert_eq!([&mlp, &g, &t].map(|a| load_channels(&cfg, a)), [None; 3]);
    cfg.load_channel_velocity = 0.002;
    cfg.mlp.load_channel_velocity = Some(0.0);
    cfg.transformer.load_channel_velocity = Some(0.01);
    assert_eq!(
        [&mlp, &g, &t].map(|a| load_channels(&cfg, a)),
        [None, Some(0.002), Some(0.01)]
    );
}
