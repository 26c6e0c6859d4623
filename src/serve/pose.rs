//! The box pose stream: UDP datagrams of one JSON object each, the box centre in the task frame
//! (docs/CONTRACT.md §1) as a camera tracker would send it. The twin sends it with configurable
//! noise, latency and dropouts; `deploy` reads the same format from any tracker.

use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::state::TwinController;
use crate::hardware::PoseMessage;

/// How the twin's tracker behaves.
#[derive(Debug, Clone)]
pub struct PoseStreamConfig {
    /// Where to send (None: no stream).
    pub target: Option<SocketAddr>,
    /// Frames per second.
    pub hz: f64,
    /// Image-to-datagram latency (s).
    pub latency: f64,
    /// Position noise std (m) and rotation noise std (rad).
    pub noise_pos: f64,
    pub noise_rot: f64,
    /// Probability that a frame is lost.
    pub dropout: f64,
    pub seed: u64,
}

impl Default for PoseStreamConfig {
    fn default() -> Self {
        PoseStreamConfig {
            target: None,
            hz: 30.0,
            latency: 0.066,
            noise_pos: 0.003,
            noise_rot: 0.01,
            dropout: 0.02,
            seed: 0,
        }
    }
}

pub fn stream(
    sock: &UdpSocket,
    target: SocketAddr,
    c: &TwinController,
    pc: &PoseStreamConfig,
    stop: &AtomicBool,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(pc.seed ^ 0x9053);
    let g = |rng: &mut ChaCha8Rng, s: f64| {
        if s > 0.0 {
            Normal::new(0.0, s).map(|n| n.sample(rng)).unwrap_or(0.0)
        } else {
            0.0
        }
    };
    let mut queue: VecDeque<PoseMessage> = VecDeque::new();
    let period = Duration::from_secs_f64(1.0 / pc.hz.max(1.0));
    while !stop.load(Ordering::Relaxed) {
        let (t, pose, _) = c.box_in_task();
        let p = pose.translation.vector
            + Vector3::new(
                g(&mut rng, pc.noise_pos),
                g(&mut rng, pc.noise_pos),
                g(&mut rng, pc.noise_pos),
            );
        let dr = UnitQuaternion::from_scaled_axis(Vector3::new(
            g(&mut rng, pc.noise_rot),
            g(&mut rng, pc.noise_rot),
            g(&mut rng, pc.noise_rot),
        ));
        let q = (dr * pose.rotation).into_inner();
        queue.push_back(PoseMessage {
            t,
            position: [p.x, p.y, p.z],
            quaternion: [q.w, q.i, q.j, q.k],
            marker: Some(0),
        });
        while let Some(m) = queue.front() {
            if m.t + pc.latency > t + 1e-9 {
                break;
            }
            let m = queue.pop_front().expect("front");
            if !rng.random_bool(pc.dropout.clamp(0.0, 1.0)) {
                if let Ok(text) = serde_json::to_vec(&m) {
                    let _ = sock.send_to(&text, target);
                }
            }
        }
        std::thread::sleep(period);
    }
}
