//! What several test modules share: the lock around burn's process-wide RNG, and recordings
//! simulated once per test binary.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

/// In-process training and seeded initialisation draw from burn's one process-wide RNG
/// (`Device::seed`), which tests running in parallel would interleave: every test that builds
/// or trains a burn model from a seed holds this lock (regression: the killed-run resume test
/// failed one run in two beside the others).
pub fn burn_serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A paired twin recording of `seconds` of random waypoints in free space (UR7e, quick
/// profile) with the effects in `effects_toml`, withheld from the recording (the diagnosis and
/// the mapper see only signals), collection seed `seed`. Simulated once per test binary for each
/// distinct (effects, length, seed) and copied to `dir/<name>.mcap` for the test that asks.
pub fn twin_recording(
    dir: &Path,
    name: &str,
    effects_toml: &str,
    seconds: f64,
    seed: u64,
) -> PathBuf {
    type Key = (String, u64, u64);
    static CACHE: OnceLock<Mutex<HashMap<Key, Arc<OnceLock<PathBuf>>>>> = OnceLock::new();
    static ROOT: OnceLock<tempfile::TempDir> = OnceLock::new();
    let root = ROOT.get_or_init(|| tempfile::tempdir().unwrap());
    let (slot, index) = {
        let mut m = CACHE
            .get_or_init(Default::default)
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        let index = m.len();
        let slot = m
            .entry((effects_toml.to_string(), seconds.to_bits(), seed))
            .or_insert_with(|| Arc::new(OnceLock::new()))
            .clone();
        (slot, index)
    };
    // Other recordings are simulated in parallel; each one once.
    let made = slot.get_or_init(|| {
        let path = root.path().join(format!("recording-{index}.mcap"));
        simulate(&path, effects_toml, seconds, seed);
        path
    });
    let out = dir.join(format!("{name}.mcap"));
    std::fs::copy(made, &out).unwrap();
    out
}

fn simulate(path: &Path, effects_toml: &str, seconds: f64, seed: u64) {
    use calm::actuator::Effects;
    use calm::collect::{collect, free_space};
    use calm::config::Config;
    use calm::record::paired::PairedWriter;
    use calm::twin::Twin;
    let cfg = Config::profile("quick").unwrap();
    let fx = Effects::parse(effects_toml, "test effects").unwrap();
    let info = twin_info(seed, "random");
    let mut w = PairedWriter::create(path, &info).unwrap();
    let mut twin = Twin::new(&free_space(&cfg), fx, seed).unwrap();
    collect(
        &cfg,
        &mut twin,
        seconds,
        seed,
        &calm::collect::Excitation::Random,
        &mut w,
        |_| {},
    )
    .unwrap();
    w.finish().unwrap();
}

/// The header of a UR7e twin recording made with `seed` and `excitation`.
pub fn twin_info(seed: u64, excitation: &str) -> calm::record::paired::PairedInfo {
    calm::record::paired::PairedInfo {
        model: "ur7e".into(),
        hardware: "twin".into(),
        rate_hz: 120.0,
        k_drive: calm::actuator::drive_gains(calm::robot::ModelName::Ur7e),
        effects_toml: String::new(),
        seed,
        source: "test".into(),
        excitation: excitation.into(),
    }
}

/// Run the `calm` binary with `args` and return what it printed and its status.
pub fn calm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_calm"))
        .args(args)
        .output()
        .expect("run calm")
}
