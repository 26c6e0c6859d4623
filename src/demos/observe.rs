//! The deployable observation o^D in simulation (docs/CONTRACT.md §3): what a robot would give
//! the student, built from the simulator with sensor noise, a camera-like box pose (noise and
//! latency) and the current channel of the chosen mode, streamed at 120 Hz.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::config::{Config, RandomizationSection};
use crate::mapper::{StreamingMapper, X_DIM};
use crate::robot::{Joints, DOF};
use crate::sim::{Env, PhysicsSample};
use crate::task::{DeployableObs, TaskState, OBS_D, SIZE_SCALE};

/// The current channel of o^D (the paper's ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CurrentMode {
    /// The current mapper's prediction from the simulated histories (A).
    Mapped,
    /// The nominal current τ^sim / k_drive (A).
    Nominal,
    /// The raw simulated effort τ^sim (N·m).
    Effort,
    /// The current the hardware measures (A): on the twin its effect models' output, on a
    /// robot `actual_current`; on the nominal simulator the same as `nominal`.
    Measured,
}

impl CurrentMode {
    pub fn name(self) -> &'static str {
        match self {
            CurrentMode::Mapped => "mapped",
            CurrentMode::Nominal => "nominal",
            CurrentMode::Effort => "effort",
            CurrentMode::Measured => "measured",
        }
    }
}

/// One environment's o^D source: sensor noise, the delayed noisy box pose, the current stream.
pub struct Observer {
    mode: CurrentMode,
    mapper: Option<Box<dyn StreamingMapper + Send>>,
    k_drive: Joints,
    noise: RandomizationSection,
    latency: usize,
    rng: ChaCha8Rng,
    poses: VecDeque<Isometry3<f64>>,
    current: Joints,
    prev_action: Joints,
}

/// x_m of one physics sample: [q^cmd, q̇^cmd, q^sim, q̇^sim, τ^sim].
fn x_m(p: &PhysicsSample) -> [f64; X_DIM] {
    let mut x = [0.0; X_DIM];
    for (k, part) in [p.target_q, p.target_qd, p.q, p.qd, p.tau]
        .iter()
        .enumerate()
    {
        x[6 * k..6 * k + 6].copy_from_slice(part);
    }
    x
}

impl Observer {
    /// `mapper` is required for [`CurrentMode::Mapped`] and ignored otherwise; `latency` is the
    /// box pose's delay in policy steps.
    pub fn new(
        cfg: &Config,
        mode: CurrentMode,
        mapper: Option<Box<dyn StreamingMapper + Send>>,
        latency: usize,
    ) -> Self {
        let noise = cfg.randomization.clone();
        Observer {
            mode,
            mapper: if mode == CurrentMode::Mapped {
                mapper
            } else {
                None
            },
            k_drive: crate::actuator::drive_gains(cfg.robot.model),
            noise,
            latency,
            rng: ChaCha8Rng::seed_from_u64(0),
            poses: VecDeque::new(),
            current: [0.0; DOF],
            prev_action: [0.0; DOF],
        }
    }

    /// Start an episode (`seed` fixes its noise) in `env` at state `s`: the current stream is
    /// primed with the resting state, the pose buffer with the first pose.
    pub fn start(&mut self, seed: u64, env: &Env, s: &TaskState) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0B5E_7E00);
        self.poses.clear();
        self.poses.push_back(s.box_in_task);
        self.prev_action = [0.0; DOF];
        let w = env.world();
        let rest = PhysicsSample {
            time: 0.0,
            target_q: *w.q(),
            target_qd: [0.0; DOF],
            q: *w.q(),
            qd: *w.qd(),
            tau: *w.tau(),
            current: std::array::from_fn(|j| w.tau()[j] / self.k_drive[j]),
        };
        if let Some(m) = self.mapper.as_mut() {
            m.reset();
        }
        self.current = [0.0; DOF];
        for _ in 0..4 {
            self.feed(&rest);
        }
    }

    fn feed(&mut self, p: &PhysicsSample) {
        match self.mode {
            CurrentMode::Mapped => {
                if let Some(m) = self.mapper.as_mut() {
                    if let Some(c) = m.push(&x_m(p)) {
                        self.current = c;
                    }
                }
            }
            CurrentMode::Nominal => {
                self.current = std::array::from_fn(|j| p.tau[j] / self.k_drive[j]);
            }
            CurrentMode::Effort => self.current = p.tau,
            CurrentMode::Measured => self.current = p.current,
        }
    }

    /// After a policy step: stream its physics samples, remember the action sent and the pose.
    pub fn after_step(&mut self, env: &Env, action: &Joints, s: &TaskState) {
        for p in env.physics_samples() {
            self.feed(p);
        }
        self.prev_action = action.map(|a| a.clamp(-1.0, 1.0));
        self.poses.push_back(s.box_in_task);
        while self.poses.len() > self.latency + 1 {
            self.poses.pop_front();
        }
    }

    /// The current channel now, before noise (A for mapped, nominal and measured; N·m for
    /// effort).
    pub fn current(&self) -> Joints {
        self.current
    }

    fn gauss(&mut self, std: f64) -> f64 {
        if std > 0.0 && self.noise.enabled {
            Normal::new(0.0, std)
                .map(|n| n.sample(&mut self.rng))
                .unwrap_or(0.0)
        } else {
            0.0
        }
    }

    /// o^D now: noisy q, q̇; the current channel; the box pose `latency` steps old with noise;
    /// the normalised box dimensions; the previous action sent.
    pub fn observe(&mut self, s: &TaskState) -> [f32; OBS_D] {
        let (nq, nqd) = (self.noise.noise_q, self.noise.noise_qd);
        let q: [f64; 6] = std::array::from_fn(|j| s.q[j] + self.gauss(nq));
        let qd: [f64; 6] = std::array::from_fn(|j| s.qd[j] + self.gauss(nqd));
        let pose = *self.poses.front().unwrap_or(&s.box_in_task);
        let np = self.noise.noise_box_pos;
        let dp = Vector3::new(self.gauss(np), self.gauss(np), self.gauss(np));
        let nr = self.noise.noise_box_rot;
        let dr = UnitQuaternion::from_scaled_axis(Vector3::new(
            self.gauss(nr),
            self.gauss(nr),
            self.gauss(nr),
        ));
        let est = Isometry3::from_parts(
            Translation3::from(pose.translation.vector + dp),
            dr * pose.rotation,
        );
        let t = est.translation.vector;
        DeployableObs {
            q,
            qd,
            current: self.current,
            box_pos: [t.x, t.y, t.z],
            box_rot: est.rotation,
            box_size: s.box_size.map(|v| v / SIZE_SCALE),
            prev_action: self.prev_action,
        }
        .to_array()
    }
}
