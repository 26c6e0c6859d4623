//! The box pose source of a deployment: the camera-estimated box pose in the task frame
//! (docs/CONTRACT.md §1) from whatever tracker the cell runs. [`UdpPoseSource`] reads the
//! documented stream — UDP datagrams of one JSON object, [`PoseMessage`].

use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// One datagram: `{"t": s, "position": [x, y, z], "quaternion": [w, x, y, z], "marker": id}` —
/// the box centre (m) and orientation in the task frame; `t` the tracker's clock of the image;
/// `marker` optional.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseMessage {
    pub t: f64,
    pub position: [f64; 3],
    pub quaternion: [f64; 4],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marker: Option<u32>,
}

impl PoseMessage {
    /// The pose, if every number is finite and the quaternion has unit norm (±1e-3).
    pub fn pose(&self) -> Option<Isometry3<f64>> {
        let all = self
            .position
            .iter()
            .chain(&self.quaternion)
            .chain([&self.t]);
        if all.into_iter().any(|v| !v.is_finite()) {
            return None;
        }
        let [w, x, y, z] = self.quaternion;
        let n = (w * w + x * x + y * y + z * z).sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return None;
        }
        let p = self.position;
        Some(Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        ))
    }
}

/// The newest box pose and how long ago it arrived.
pub trait BoxPoseSource {
    /// The newest valid pose received, with its age (s) on this machine's clock; `None` if none
    /// has arrived yet.
    fn latest(&mut self) -> Option<(f64, Isometry3<f64>)>;
    /// Datagrams that were not a valid [`PoseMessage`] so far.
    fn rejected(&self) -> usize;
}

/// The UDP/JSON stream on a local port.
pub struct UdpPoseSource {
    sock: UdpSocket,
    newest: Option<(Instant, Isometry3<f64>, f64)>,
    rejected: usize,
}

impl UdpPoseSource {
    pub fn bind(addr: SocketAddr) -> std::io::Result<Self> {
        let sock = UdpSocket::bind(addr)?;
        sock.set_nonblocking(true)?;
        Ok(UdpPoseSource {
            sock,
            newest: None,
            rejected: 0,
        })
    }
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }
}

impl BoxPoseSource for UdpPoseSource {
    fn latest(&mut self) -> Option<(f64, Isometry3<f64>)> {
        let mut buf = [0u8; 2048];
        while let Ok((n, _)) = self.sock.recv_from(&mut buf) {
            match serde_json::from_slice::<PoseMessage>(&buf[..n])
                .ok()
                .and_then(|m| m.pose().map(|p| (m.t, p)))
            {
                // A datagram older (by the tracker's clock) than the newest is dropped.
                Some((t, p)) if self.newest.is_none_or(|(_, _, tn)| t >= tn) => {
                    self.newest = Some((Instant::now(), p, t))
                }
                Some(_) => {}
                None => self.rejected += 1,
            }
        }
        self.newest
            .map(|(at, p, _)| (at.elapsed().as_secs_f64(), p))
    }
    fn rejected(&self) -> usize {
        self.rejected
    }
}
