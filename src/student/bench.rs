//! `calm bench student`: behaviour-cloning throughput (forward + backward + AdamW, sequences/s
//! at the profile's batch and the K = 30 history) and the deploy step's latency (the frozen
//! forward of one history on the calling thread), on synthetic data of the student's shape.

use std::time::Instant;

use burn::module::Module;
use burn::optim::AdamWConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::model::StudentArch;
use super::train::{loss, StudentSpec, STUDENT_FORMAT};
use crate::demos::CurrentMode;
use crate::nn::{tensor2, tensor3};
use crate::task::{ObsHistory, HISTORY_K, OBS_D};

#[derive(Debug, Clone, Serialize)]
pub struct StudentBench {
    pub arch: StudentArch,
    pub params: usize,
    pub batch: usize,
    pub history: usize,
    /// Threads the batch was split over (the training's own split).
    pub train_threads: usize,
    pub train_batches: usize,
    pub train_sequences_per_s: f64,
    pub train_ms_per_batch: f64,
    pub deploy_steps: usize,
    /// One 30 Hz student step (normalisation + frozen forward) on one core.
    pub deploy_ms_mean: f64,
    pub deploy_ms_p50: f64,
    pub deploy_ms_p99: f64,
    /// The instruction set the frozen forward ran on.
    pub deploy_isa: String,
}

/// Time `batches` training batches of `batch` sequences (after one warm-up) and `steps` deploy
/// steps of `arch`.
pub fn bench_student(
    arch: &StudentArch,
    batch: usize,
    lr: f64,
    batches: usize,
    steps: usize,
    seed: u64,
) -> StudentBench {
    let dev = crate::nn::cpu_autodiff();
    dev.seed(seed);
    let mut net = arch.init(&dev);
    let params = net.num_params();
    let mut optim = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(1e-4)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let parts = crate::nn::parallel_parts(batch);
    let bp = batch / parts;
    let data: Vec<(Vec<f32>, Vec<f32>, Vec<u8>)> = (0..parts)
        .map(|_| {
            (
                (0..bp * HISTORY_K * OBS_D)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect(),
                (0..bp * 6).map(|_| rng.random_range(-0.5..0.5)).collect(),
                (0..bp).map(|_| rng.random_range(0..3u8)).collect(),
            )
        })
        .collect();
    let w = [1.0f32; 3];
    let mut time_batch = |net: crate::student::StudentNet| {
        let (grads, _) = crate::nn::mean_grads(&net, &dev, parts, |m, p| {
            let (x, y, z) = &data[p];
            let x = tensor3(x.clone(), [bp, HISTORY_K, OBS_D], &dev);
            let y = tensor2(y.clone(), [bp, 6], &dev);
            loss(m, x, y, z, &w, 0.5, &dev)
        });
        optim.step(lr, net, grads)
    };
    net = time_batch(net);
    let t0 = Instant::now();
    for _ in 0..batches {
        net = time_batch(net);
    }
    let train_s = t0.elapsed().as_secs_f64();
    let spec = StudentSpec {
        format: STUDENT_FORMAT.into(),
        arch: arch.clone(),
        stage_head: true,
        history: HISTORY_K,
        obs_dim: OBS_D,
        current: CurrentMode::Measured,
        mapper: None,
        obs_mean: vec![0.0; OBS_D],
        obs_std: vec![1.0; OBS_D],
        demos: "bench".into(),
    };
    let mut frozen = net.valid().to_frozen(&spec);
    let mut hist = ObsHistory::new();
    let mut times = Vec::with_capacity(steps);
    for k in 0..steps + 10 {
        let o: [f32; OBS_D] = std::array::from_fn(|c| ((k * 31 + c) as f32 * 0.1).sin());
        hist.push(o);
        let t = Instant::now();
        let s = frozen.step(&hist);
        let dt = t.elapsed().as_secs_f64() * 1e3;
        std::hint::black_box(s);
        if k >= 10 {
            times.push(dt);
        }
    }
    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
    times.sort_by(f64::total_cmp);
    StudentBench {
        arch: arch.clone(),
        params,
        batch,
        history: HISTORY_K,
        train_threads: parts,
        train_batches: batches,
        train_sequences_per_s: (batches * batch) as f64 / train_s,
        train_ms_per_batch: 1e3 * train_s / batches.max(1) as f64,
        deploy_steps: steps,
        deploy_ms_mean: mean,
        deploy_ms_p50: crate::report::percentile(&times, 0.5),
        deploy_ms_p99: crate::report::percentile(&times, 0.99),
        deploy_isa: format!("{:?}", crate::nn::host::isa()).to_lowercase(),
    }
}
