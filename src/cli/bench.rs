//! `calm bench …`: throughput measurements, one JSON object with `--json`.

use clap::{Args, Subcommand};

use super::common::ProfileArgs;
use crate::{CalmError, Result};

#[derive(Debug, Subcommand)]
pub enum BenchCmd {
    /// Simulator throughput with the box resting: physics and policy steps per second.
    Sim(SimBenchArgs),
    /// Mapper training samples/s (forward + backward + AdamW, batch of the profile) and
    /// streaming latency, for the MLP, GRU and Transformer of a profile.
    Mapper(MapperBenchArgs),
    /// PPO iteration throughput for the profile's actor + critic: update samples/s,
    /// policy inference, simulator stepping, and whole iterations.
    Ppo(PpoBenchArgs),
}

#[derive(Debug, Args)]
pub struct PpoBenchArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Observation size (53 = o^R, 54 = o^G, 57 = o^L).
    #[arg(long, default_value_t = 53)]
    pub obs_dim: usize,
    /// Timed PPO iterations (after one warm-up).
    #[arg(long, default_value_t = 3)]
    pub iterations: usize,
    /// Seconds of simulator stepping to time.
    #[arg(long, default_value_t = 3.0)]
    pub sim_seconds: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct MapperBenchArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Timed training batches per model (after one warm-up batch).
    #[arg(long, default_value_t = 10)]
    pub batches: usize,
    /// Only these models (mlp, gru, transformer); all when omitted.
    #[arg(long, num_args = 1..)]
    pub models: Vec<String>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct SimBenchArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Number of parallel envs.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Wall-clock seconds to measure.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: BenchCmd) -> Result<()> {
    match cmd {
        BenchCmd::Sim(a) => {
            if a.envs == 0 || !(a.seconds > 0.0) || !a.seconds.is_finite() {
                return Err(CalmError::arg("--envs/--seconds", "must be positive"));
            }
            let cfg = a.profile.load()?;
            let r = crate::sim::bench::bench_sim(&cfg, a.envs, a.seconds, a.threads, a.seed)?;
            if a.json {
                println!("{}", serde_json::to_string(&r).unwrap_or_default());
            } else {
                println!(
                    "{} envs on {} threads: {:.0} policy steps/s, {:.0} physics steps/s (substeps {}, pd_substeps {})",
                    r.envs, r.threads, r.policy_steps_per_s, r.physics_steps_per_s, r.substeps, r.pd_substeps
                );
            }
            Ok(())
        }
        BenchCmd::Ppo(a) => {
            if a.obs_dim == 0 || !(a.sim_seconds > 0.0) {
                return Err(CalmError::arg(
                    "--obs-dim/--sim-seconds",
                    "must be positive",
                ));
            }
            let cfg = a.profile.load()?;
            let r =
                crate::ppo::bench::bench_ppo(&cfg, a.obs_dim, a.iterations, a.sim_seconds, a.seed)?;
            if a.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "update {:.0} samples/s (minibatch {}), policy {:.0} steps/s, sim {:.0} steps/s ({} envs), collection {:.0}, whole iterations {:.0} env steps/s",
                    r.update_samples_per_s, r.minibatch, r.policy_samples_per_s, r.sim_policy_steps_per_s, r.sim_envs, r.collection_steps_per_s, r.overall_steps_per_s
                );
            }
            Ok(())
        }
        BenchCmd::Mapper(a) => {
            let cfg = a.profile.load()?;
            let mut out = Vec::new();
            for (name, arch, lr) in crate::mapper::bench::archs(&cfg.mapper) {
                if !a.models.is_empty() && !a.models.iter().any(|m| m == name) {
                    continue;
                }
                let r = crate::mapper::bench::bench_model(
                    name,
                    &arch,
                    lr,
                    &cfg.mapper,
                    a.batches,
                    a.seed,
                );
                eprintln!(
                    "{name:12} {:>9} params  train {:8.1} samples/s ({:.0} ms/batch of {})  stream {:.0} µs/step, {:.0} µs/inference",
                    r.params, r.train_samples_per_s, r.train_ms_per_batch, r.batch, r.stream_us_per_step, r.stream_us_per_inference_p50
                );
                out.push(r);
            }
            if out.is_empty() {
                return Err(CalmError::arg("--models", "none of mlp, gru, transformer"));
            }
            let v = serde_json::json!({"profile": cfg.profile, "threads": rayon::current_num_threads(), "models": out});
            if a.json {
                println!("{v}");
            }
            Ok(())
        }
    }
}
