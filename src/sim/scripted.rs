//! Simple open-loop policies for rollouts, recordings and benchmarks.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::robot::Joints;

/// `hold`: zero increments; `random`: uniform increments in [−0.5, 0.5]; `sine`: increments that
/// make every joint follow a 0.25 Hz sine of 0.3 rad amplitude around the start pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScriptedKind {
    Hold,
    Random,
    Sine,
}

pub struct Scripted {
    kind: ScriptedKind,
    rng: ChaCha8Rng,
    action_scale: f64,
    policy_hz: f64,
}

impl Scripted {
    pub fn new(kind: ScriptedKind, seed: u64, action_scale: f64, policy_hz: f64) -> Self {
        Scripted {
            kind,
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x2545_F491_4F6C_DD1D)),
            action_scale,
            policy_hz,
        }
    }

    /// The action for policy step `step` (0-based) of an episode.
    pub fn act(&mut self, step: u64) -> Joints {
        match self.kind {
            ScriptedKind::Hold => [0.0; 6],
            ScriptedKind::Random => std::array::from_fn(|_| self.rng.random_range(-0.5..0.5)),
            ScriptedKind::Sine => {
                let (amp, f) = (0.3, 0.25);
                let w = 2.0 * std::f64::consts::PI * f;
                let t0 = step as f64 / self.policy_hz;
                let t1 = (step + 1) as f64 / self.policy_hz;
                let dq = amp * ((w * t1).sin() - (w * t0).sin());
                let a = dq / self.action_scale;
                std::array::from_fn(|i| if i % 2 == 0 { a } else { -a })
            }
        }
    }
}
