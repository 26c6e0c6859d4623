//! `calm bench …`: throughput measurements, one JSON object with `--json`.

use clap::{Args, Subcommand};

use super::common::ProfileArgs;
use crate::{CalmError, Result};

#[derive(Debug, Subcommand)]
pub enum BenchCmd {
    /// Simulator throughput with the box resting: physics and policy steps per second.
    Sim(SimBenchArgs),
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
    }
}
