//! `calm bench mapper`: training throughput (forward + backward + AdamW step, samples/s) and
//! streaming latency for each learned mapper, on synthetic windows of the configured shape.

use std::time::Instant;

use burn::module::Module;
use burn::optim::AdamWConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::dataset::{Normalization, X_DIM};
use super::nets::{Arch, WindowShape};
use super::streaming::{StreamingMapper, StreamingNet};
use super::train::{alignment_loss, init_net};
use crate::config::MapperSection;

#[derive(Debug, Clone, Serialize)]
pub struct ModelBench {
    pub model: String,
    pub arch: Arch,
    pub params: usize,
    pub batch: usize,
    pub history: usize,
    pub horizon: usize,
    pub train_batches: usize,
    pub train_samples_per_s: f64,
    pub train_ms_per_batch: f64,
    /// Mean time of one 120 Hz push on one core (3 of 4 only store the sample; every 4th runs
    /// the network).
    pub stream_us_per_step: f64,
    /// Median time of a push that runs the network (the 30 Hz student step's mapper cost).
    pub stream_us_per_inference_p50: f64,
    /// The instruction set the frozen streaming forward ran on ("avx2" where the CPU has it,
    /// "plain", or what `CALM_FROZEN_ISA` picks, "avx512" included).
    pub stream_isa: String,
}

pub fn bench_model(
    name: &str,
    arch: &Arch,
    lr: f64,
    cfg: &MapperSection,
    batches: usize,
    seed: u64,
) -> ModelBench {
    let (h, f, b) = (cfg.history, cfg.horizon, cfg.batch);
    // The profile's encoding: the ring the streaming mapper keeps and the width of a row (same
    // cost per push as a trained model of the profile).
    let norm = Normalization::identity(
        super::train::dilation(cfg),
        cfg.hysteresis_widths.clone(),
        super::train::load_channels(cfg, arch),
    );
    let w = norm.row_width();
    let window = WindowShape { rows: h, width: w };
    let dev = crate::nn::cpu_autodiff();
    let mut net = init_net(arch, window, f, seed, &dev);
    let params = net.num_params();
    let mut optim = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(0.0)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut batch = || {
        let x: Vec<f32> = (0..b * h * w)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let y: Vec<f32> = (0..b * f * 6)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        (x, y)
    };
    // The profile's per-joint weighting costs its multiply (the weights themselves need data).
    let weights = (cfg.joint_weight_power > 0.0).then_some([1.0f32; 6]);
    let parts = crate::nn::parallel_parts(b);
    let mut step = |x: Vec<f32>, y: Vec<f32>| {
        let bp = b / parts;
        let (grads, _) = crate::nn::mean_grads(&net, &dev, parts, |m, i| {
            let xs = crate::nn::tensor3(
                x[i * bp * h * w..(i + 1) * bp * h * w].to_vec(),
                [bp, h, w],
                &dev,
            );
            let ys = crate::nn::tensor3(
                y[i * bp * f * 6..(i + 1) * bp * f * 6].to_vec(),
                [bp, f, 6],
                &dev,
            );
            alignment_loss(m.forward(xs), ys, cfg, weights.as_ref())
        });
        net = optim.step(lr, net.clone(), grads);
    };
    // Warm-up (allocator, lazy kernels), then timed batches with data generation excluded.
    let (x, y) = batch();
    step(x, y);
    let mut total = 0.0;
    for _ in 0..batches.max(1) {
        let (x, y) = batch();
        let t0 = Instant::now();
        step(x, y);
        total += t0.elapsed().as_secs_f64();
    }
    let n = batches.max(1) as f64;
    // Streaming runs on one core (a rayon pool of one thread), as it would beside the student.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("one-thread pool");
    let (per_step, p50) = pool.install(|| stream_timing(arch, window, f, seed, norm));
    ModelBench {
        model: name.into(),
        arch: arch.clone(),
        params,
        batch: b,
        history: h,
        horizon: f,
        train_batches: batches.max(1),
        train_samples_per_s: b as f64 * n / total,
        train_ms_per_batch: total / n * 1e3,
        stream_us_per_step: per_step,
        stream_us_per_inference_p50: p50,
        stream_isa: format!("{:?}", super::frozen::isa()).to_lowercase(),
    }
}

fn stream_timing(
    arch: &Arch,
    window: WindowShape,
    f: usize,
    seed: u64,
    norm: Normalization,
) -> (f64, f64) {
    let plain = init_net(arch, window, f, seed, &crate::nn::cpu());
    let mut s = StreamingNet::new(plain, norm, window.rows, 4);
    let mut sample = [0.0f64; X_DIM];
    let mut infer = Vec::new();
    let pushes = 400;
    let t_all = Instant::now();
    for k in 0..pushes {
        for (c, v) in sample.iter_mut().enumerate() {
            *v = ((k * 7 + c) as f64 * 0.01).sin();
        }
        let t0 = Instant::now();
        let out = s.push(&sample);
        if out.is_some() {
            infer.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    let per_step = t_all.elapsed().as_secs_f64() * 1e6 / pushes as f64;
    infer.sort_by(|a, b| a.total_cmp(b));
    (
        per_step,
        infer.get(infer.len() / 2).copied().unwrap_or(f64::NAN),
    )
}
