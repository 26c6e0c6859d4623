//! Criterion benchmark of one policy step (4 physics steps) of a single env, box resting.

use calm::config::Config;
use calm::sim::Env;
use criterion::{criterion_group, criterion_main, Criterion};

fn env_step(c: &mut Criterion) {
    for profile in ["quick", "paper"] {
        let cfg = Config::profile(profile).unwrap();
        let mut env = Env::new(&cfg, 0).unwrap();
        for _ in 0..30 {
            env.step(&[0.0; 6]).unwrap();
        }
        c.bench_function(&format!("env_step_{profile}"), |b| {
            b.iter(|| env.step(&[0.0; 6]).unwrap())
        });
    }
}

criterion_group!(benches, env_step);
criterion_main!(benches);
