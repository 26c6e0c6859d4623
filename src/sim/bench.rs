//! Simulator throughput: policy and physics steps per second of a batch with the box resting.

use std::time::Instant;

use serde::Serialize;

use super::env::BatchEnv;
use super::SimError;
use crate::config::Config;

#[derive(Debug, Clone, Serialize)]
pub struct SimBench {
    pub physics_steps_per_s: f64,
    pub policy_steps_per_s: f64,
    pub envs: usize,
    pub threads: usize,
    pub solver_iterations: usize,
    pub pd_updates: usize,
    pub seconds: f64,
    pub policy_steps: u64,
}

/// Step `envs` envs holding their pose (box resting) for about `seconds` of wall time.
pub fn bench_sim(
    cfg: &Config,
    envs: usize,
    seconds: f64,
    threads: usize,
    seed: u64,
) -> Result<SimBench, SimError> {
    let seeds: Vec<u64> = (0..envs as u64).map(|i| seed + i).collect();
    let mut batch = BatchEnv::new(cfg, &seeds, threads)?;
    let actions = vec![[0.0; 6]; envs];
    // Warm-up: let the box settle so the measurement is of the resting scene.
    for _ in 0..30 {
        batch.step(&actions)?;
    }
    let start = Instant::now();
    let mut rounds = 0u64;
    while start.elapsed().as_secs_f64() < seconds || rounds == 0 {
        batch.step(&actions)?;
        rounds += 1;
    }
    let el = start.elapsed().as_secs_f64();
    let policy = rounds * envs as u64;
    Ok(SimBench {
        physics_steps_per_s: (policy * cfg.sim.decimation() as u64) as f64 / el,
        policy_steps_per_s: policy as f64 / el,
        envs,
        threads: batch.threads(),
        solver_iterations: cfg.sim.solver_iterations,
        pd_updates: cfg.sim.pd_updates,
        seconds: el,
        policy_steps: policy,
    })
}
