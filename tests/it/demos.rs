//! Routed demonstrations: only successful episodes are kept, in routed order, with the o^D
//! layout; a killed collection continues to the same set; other settings and corrupt sets are
//! clear errors naming the folder or file.

use std::path::{Path, PathBuf};

use calm::config::Config;
use calm::demos::{collect_demos, CurrentMode, DemoJob, DemoSet, DemoSettings};
use calm::task::teacher::{load_teacher, stage_label};
use calm::task::{Stage, TeacherPolicy};

use super::common::calm;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn teachers() -> [Box<dyn TeacherPolicy>; 3] {
    Stage::ALL.map(|s| {
        let dir = Path::new(ROOT).join(format!("models/teacher-{}", stage_label(s)));
        Box::new(load_teacher(&dir, s).unwrap()) as Box<dyn TeacherPolicy>
    })
}

fn job<'a>(cfg: &'a Config, out: &Path, episodes: usize, current: CurrentMode) -> DemoJob<'a> {
    let mapper = (current == CurrentMode::Mapped)
        .then(|| Path::new(ROOT).join("models/mapper-ur7e-default-quick/linear"));
    DemoJob {
        cfg,
        out: out.to_path_buf(),
        episodes,
        settings: DemoSettings {
            current,
            mapper: mapper.as_ref().map(|m| m.display().to_string()),
            teachers: Stage::ALL.map(|s| format!("models/teacher-{}", stage_label(s))),
            profile: cfg.profile.clone(),
            seed: 4,
            pose_latency_steps: 2,
            action_noise: [0.0, 0.0],
        },
        mapper,
        num_envs: 3,
        threads: 1,
        chunk_episodes: 1,
    }
}

fn run(job: &DemoJob, kill_at: Option<usize>) -> std::thread::Result<()> {
    let [mut r, mut g, mut l] = teachers();
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        collect_demos(job, [r.as_mut(), g.as_mut(), l.as_mut()], |k, _| {
            if Some(k) == kill_at {
                panic!("killed after {k} kept episodes");
            }
        })
        .unwrap();
    }))
}

#[test]
fn slow_a_killed_collection_continues_to_the_same_demonstrations() {
    let cfg = Config::profile("quick").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (full, part): (PathBuf, PathBuf) = (dir.path().join("full"), dir.path().join("part"));
    run(&job(&cfg, &full, 4, CurrentMode::Mapped), None).unwrap();
    assert!(run(&job(&cfg, &part, 4, CurrentMode::Mapped), Some(3)).is_err());
    let interrupted = DemoSet::load(&part).unwrap();
    assert!(!interrupted.manifest.complete && interrupted.episodes.len() < 4);
    run(&job(&cfg, &part, 4, CurrentMode::Mapped), None).unwrap();
    let (a, b) = (DemoSet::load(&full).unwrap(), DemoSet::load(&part).unwrap());
    assert!(b.manifest.complete);
    assert_eq!(
        a.episodes, b.episodes,
        "the continued set differs from the uninterrupted one"
    );
    assert_eq!(a.manifest.obs_mean, b.manifest.obs_mean);
    assert_eq!(a.manifest.next_index, b.manifest.next_index);

    // Kept episodes: successful routed ones in start order, R → G → L, the o^D layout.
    let idx: Vec<u64> = a.episodes.iter().map(|e| e.entry.index).collect();
    assert!(idx.windows(2).all(|w| w[0] < w[1]), "{idx:?}");
    for e in &a.episodes {
        assert_eq!(e.stages[0], 0);
        assert_eq!(*e.stages.last().unwrap(), 2);
        assert!(e.stages.contains(&1));
        // The lift holds h* for 150 steps before the episode ends.
        assert!(e.stages.iter().filter(|z| **z == 2).count() >= 150);
        for o in &e.obs {
            assert!(o[21] >= 0.0, "quaternion w ≥ 0");
            let n: f32 = o[21..25].iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-4);
            // Box dimensions / 0.3 m within the task's ranges.
            assert!(
                o[25] > 0.5 && o[25] < 0.7 && o[27] > 0.7 && o[27] < 0.95,
                "{:?}",
                &o[25..28]
            );
        }
        // The previous-action channel is the action recorded one step earlier.
        for t in 1..e.obs.len() {
            for k in 0..6 {
                assert!((e.obs[t][28 + k] - e.actions[t - 1][k]).abs() < 1e-6);
            }
        }
    }
    // The set is complete: asking again adds nothing.
    run(&job(&cfg, &full, 4, CurrentMode::Mapped), None).unwrap();
    assert_eq!(DemoSet::load(&full).unwrap().episodes, a.episodes);

    // Other settings into the same folder are refused, naming what differs.
    let [mut r, mut g, mut l] = teachers();
    let e = collect_demos(
        &job(&cfg, &full, 4, CurrentMode::Effort),
        [r.as_mut(), g.as_mut(), l.as_mut()],
        |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("current mapped vs effort"), "{e}");

    // A truncated chunk is an error naming the file.
    let chunk = full.join(&a.manifest.chunks[0].file);
    let bytes = std::fs::read(&chunk).unwrap();
    std::fs::write(&chunk, &bytes[..bytes.len() - 8]).unwrap();
    let e = DemoSet::load(&full).unwrap_err().to_string();
    assert!(e.contains("chunk-00000.bin"), "{e}");
    // A manifest of another observation size is refused.
    let m = std::fs::read_to_string(full.join("manifest.json")).unwrap();
    std::fs::write(
        full.join("manifest.json"),
        m.replace("\"obs_dim\": 34", "\"obs_dim\": 33"),
    )
    .unwrap();
    let e = DemoSet::load(&full).unwrap_err().to_string();
    assert!(e.contains("observations of 33"), "{e}");
}

#[test]
fn injected_action_noise_is_executed_and_observed_but_not_recorded_as_the_label() {
    let cfg = Config::profile("quick").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let noisy = |out: &Path| {
        let mut j = job(&cfg, out, 2, CurrentMode::Effort);
        j.settings.action_noise = [0.05, 3.0];
        j
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    run(&noisy(&a), None).unwrap();
    let set = DemoSet::load(&a).unwrap();
    assert_eq!(set.manifest.settings.action_noise, [0.05, 3.0]);
    let (mut moved, mut n, mut sq) = (0usize, 0usize, 0.0f64);
    for e in &set.episodes {
        for t in 1..e.obs.len() {
            for k in 0..6 {
                let (executed, label) = (e.obs[t][28 + k], e.actions[t - 1][k]);
                assert!((-1.0..=1.0).contains(&executed));
                moved += ((executed - label).abs() > 1e-4) as usize;
                sq += ((executed - label) as f64).powi(2);
                n += 1;
            }
        }
    }
    // The executed action (the o^D previous-action channel) is the label plus the noise: it
    // differs almost everywhere, by about the noise's deviation (less where clipped).
    assert!(moved as f64 > 0.95 * n as f64, "{moved} of {n}");
    let rms = (sq / n as f64).sqrt();
    assert!(rms > 0.03 && rms < 0.07, "rms {rms}");
    // The noise comes from each episode's own seed: a second run repeats the set.
    run(&noisy(&b), None).unwrap();
    assert_eq!(DemoSet::load(&b).unwrap().episodes, set.episodes);
    // A set made without noise is not continued with it.
    let [mut r, mut g, mut l] = teachers();
    let clean = job(&cfg, &a, 3, CurrentMode::Effort);
    let e = collect_demos(&clean, [r.as_mut(), g.as_mut(), l.as_mut()], |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("action noise"), "{e}");
}

#[test]
fn collect_demos_cli_reports_the_set_and_the_effort_current_is_raw_torque() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demos");
    let o = calm(&[
        "collect-demos",
        "--episodes",
        "1",
        "--current",
        "effort",
        "--out",
        out.to_str().unwrap(),
        "--envs",
        "2",
        "--threads",
        "1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"], 1);
    assert!(v["steps"].as_u64().unwrap() > 150);
    let set = DemoSet::load(&out).unwrap();
    assert_eq!(set.manifest.settings.current, CurrentMode::Effort);
    assert_eq!(set.manifest.settings.mapper, None);
    // Holding the box up, the shoulder-lift effort is tens of N·m (a current would be a few A).
    let last = set.episodes[0].obs.last().unwrap();
    assert!(last[13].abs() > 15.0, "shoulder effort {}", last[13]);
}
