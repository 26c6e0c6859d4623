//! `calm bench …`: throughput measurements, one JSON object with `--json`.

use clap::{Args, Subcommand};

use super::common::ProfileArgs;
use super::error::{CalmError, Result};
use super::output::{emit, pretty};
use crate::mapper::{LearnedKind, Recipe};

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
    /// Student behaviour-cloning throughput (sequences/s, forward + backward + AdamW at the
    /// profile's batch, K = 30) and one deploy step's latency (frozen forward, one core).
    Student(StudentBenchArgs),
    /// The 500 Hz RTDE driver loop against the served twin on loopback: period, jitter and
    /// write-to-state round trip.
    Rtde(RtdeBenchArgs),
}

#[derive(Debug, Args)]
pub struct RtdeBenchArgs {
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Seconds of the loop to time.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Time the loops at normal priority (without SCHED_FIFO).
    #[arg(long)]
    pub no_realtime: bool,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct StudentBenchArgs {
    /// Built-in profile whose student is timed (paper: 256 × 2 GRU, batch 1,024).
    #[arg(long, default_value = "paper")]
    pub profile: String,
    /// A TOML config file instead of a built-in profile.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Timed training batches (after one warm-up).
    #[arg(long, default_value_t = 3)]
    pub batches: usize,
    /// Timed deploy steps.
    #[arg(long, default_value_t = 300)]
    pub steps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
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
            emit(a.json, &r, |r| {
                format!(
                    "{} envs on {} threads: {:.0} policy steps/s, {:.0} physics steps/s \
                     (pd_updates {}, solver_iterations {})",
                    r.envs,
                    r.threads,
                    r.policy_steps_per_s,
                    r.physics_steps_per_s,
                    r.pd_updates,
                    r.solver_iterations
                )
            })
        }
        BenchCmd::Ppo(a) => {
            if a.obs_dim == 0 || !(a.sim_seconds > 0.0) {
                return Err(CalmError::arg(
                    "--obs-dim/--sim-seconds",
                    "must be positive",
                ));
            }
            let cfg = a.profile.load()?;
            let trainer = crate::ppo::bench::bench_ppo(&cfg.ppo, a.obs_dim, a.iterations, a.seed)?;
            let sim_envs = 16;
            let sim = crate::sim::bench::bench_sim(&cfg, sim_envs, a.sim_seconds, 0, a.seed)?;
            let r = trainer.with_sim(sim.policy_steps_per_s, sim_envs);
            emit(a.json, &r, |r| {
                format!(
                    "update {:.0} samples/s (minibatch {}), policy {:.0} steps/s, sim {:.0} \
                     steps/s ({} envs), collection {:.0}, whole iterations {:.0} env steps/s",
                    r.trainer.update_samples_per_s,
                    r.trainer.minibatch,
                    r.trainer.policy_samples_per_s,
                    r.sim_policy_steps_per_s,
                    r.sim_envs,
                    r.collection_steps_per_s,
                    r.overall_steps_per_s
                )
            })
        }
        BenchCmd::Rtde(a) => {
            if !(a.seconds > 0.0 && a.seconds <= 600.0) {
                return Err(CalmError::arg("--seconds", "in (0, 600]"));
            }
            let cfg = a.profile.load()?;
            let r = crate::serve::bench::bench_rtde(&cfg, a.seconds, !a.no_realtime)?;
            emit(a.json, &r, |r| {
                format!(
                    "rtde 500 Hz loop on loopback: period {:.3} ms mean, p99 {:.3} ms, jitter p99 {:.3} ms; \
                     round trip p50 {:.3} ms, p99 {:.3} ms ({} cycles, {} packages skipped, {})",
                    r.period_mean_ms, r.period_p99_ms, r.jitter_p99_ms, r.round_trip_p50_ms,
                    r.round_trip_p99_ms, r.cycles, r.skipped,
                    if r.realtime { "real-time priority" } else { "normal priority" }
                )
            })
        }
        BenchCmd::Student(a) => {
            if a.batches == 0 || a.steps == 0 {
                return Err(CalmError::arg("--batches/--steps", "must be ≥ 1"));
            }
            let cfg = crate::config::Config::resolve(a.config.as_deref(), Some(&a.profile))?;
            let arch = crate::student::StudentArch::from_section(&cfg.student);
            let r = crate::student::bench_student(
                &arch,
                cfg.student.batch,
                cfg.student.lr,
                a.batches,
                a.steps,
                a.seed,
            );
            emit(a.json, &r, |r| {
                format!(
                    "student {}×{} (batch {}): train {:.0} sequences/s ({:.0} ms/batch, {} threads); \
                     deploy step {:.3} ms mean, {:.3} ms p99 ({})",
                    r.arch.hidden,
                    r.arch.layers,
                    r.batch,
                    r.train_sequences_per_s,
                    r.train_ms_per_batch,
                    r.train_threads,
                    r.deploy_ms_mean,
                    r.deploy_ms_p99,
                    r.deploy_isa
                )
            })
        }
        BenchCmd::Mapper(a) => {
            let cfg = a.profile.load()?;
            let mut out = Vec::new();
            for kind in LearnedKind::ALL {
                if !a.models.is_empty() && !a.models.iter().any(|m| m == kind.name()) {
                    continue;
                }
                let recipe = Recipe::for_kind(kind, &cfg.mapper);
                let r = crate::mapper::bench::bench_model(
                    kind.name(),
                    &recipe.arch,
                    recipe.lr,
                    &cfg.mapper,
                    a.batches,
                    a.seed,
                );
                eprintln!(
                    "{:12} {:>9} params  train {:8.1} samples/s ({:.0} ms/batch of {})  \
                     stream {:.0} µs/step, {:.0} µs/inference",
                    kind.name(),
                    r.params,
                    r.train_samples_per_s,
                    r.train_ms_per_batch,
                    r.batch,
                    r.stream_us_per_step,
                    r.stream_us_per_inference_p50
                );
                out.push(r);
            }
            if out.is_empty() {
                return Err(CalmError::arg("--models", "none of mlp, gru, transformer"));
            }
            let v = serde_json::json!({
                "profile": cfg.profile,
                "threads": rayon::current_num_threads(),
                "models": out
            });
            // The per-model lines above are the human form.
            if a.json {
                emit(true, &v, pretty)?;
            }
            Ok(())
        }
    }
}
