//! Per-episode physical parameters, drawn from the episode seed (domain randomization).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::Config;

/// Everything that varies between episodes. With randomization disabled these are the
/// nominal values of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeParams {
    pub seed: u64,
    pub box_size: [f64; 3],
    pub box_mass: f64,
    pub box_table_friction: f64,
    pub box_link_friction: f64,
    /// Box start: centre xy in the world, yaw (rad).
    pub box_xy: [f64; 2],
    pub box_yaw: f64,
    pub kp: [f64; 6],
    pub kd: [f64; 6],
    /// Actions are applied this many policy steps late.
    pub action_delay: usize,
}

/// Uniform draw from `[lo, hi]` (exactly `lo` when the range is empty).
pub fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

impl EpisodeParams {
    pub fn nominal(cfg: &Config, seed: u64) -> Self {
        let s = &cfg.scene;
        EpisodeParams {
            seed,
            box_size: s.box_size,
            box_mass: s.box_mass,
            box_table_friction: s.box_table_friction,
            box_link_friction: s.box_link_friction,
            box_xy: s.box_xy,
            box_yaw: s.box_yaw,
            kp: cfg.sim.kp,
            kd: cfg.sim.kd,
            action_delay: 0,
        }
    }

    /// Draw the episode's parameters from its seed; the same seed gives the same episode.
    pub fn draw(cfg: &Config, seed: u64) -> Self {
        let mut p = Self::nominal(cfg, seed);
        let r = &cfg.randomization;
        if !r.enabled {
            return p;
        }
        // A stream separate from the per-step noise stream of the same seed.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
        p.box_size = std::array::from_fn(|i| uniform(&mut rng, r.box_size[i]));
        p.box_mass = uniform(&mut rng, r.box_mass);
        p.box_table_friction = uniform(&mut rng, r.box_table_friction);
        p.box_link_friction = uniform(&mut rng, r.box_link_friction);
        p.box_xy = [
            cfg.scene.box_xy[0] + uniform(&mut rng, r.box_dx),
            cfg.scene.box_xy[1] + uniform(&mut rng, r.box_dy),
        ];
        p.box_yaw = cfg.scene.box_yaw + uniform(&mut rng, r.box_dyaw);
        let g = uniform(&mut rng, r.gain_scale);
        p.kp = cfg.sim.kp.map(|k| k * g);
        p.kd = cfg.sim.kd.map(|k| k * g);
        p.action_delay = if r.action_delay_max > 0 {
            rng.random_range(0..=r.action_delay_max)
        } else {
            0
        };
        p
    }
}
