//! The one interface a controller talks to: a robot that takes joint commands at its control
//! rate and returns encoder q, q̇ and motor current. The twin is one implementation; the UR RTDE
//! driver will be another. `collect-current` and `deploy` only see this trait.
//!
//! No implementation can receive an unchecked command: [`Hardware::apply`] takes a
//! [`CheckedCommand`], which only [`CheckedCommand::new`] makes (every value finite), and the
//! provided [`Hardware::exchange`] is the one entry callers use. [`JointLimiter`] wraps any
//! hardware and clamps commands into the joint limits before they reach it (the shape of
//! openrr's `arci` joint-position limiter). The box pose of a deployment comes from a
//! [`BoxPoseSource`] (the UDP/JSON tracker stream, [`UdpPoseSource`]).

mod limiter;
mod pose;

pub use limiter::JointLimiter;
pub use pose::{BoxPoseSource, PoseMessage, UdpPoseSource};

use crate::robot::Joints;

/// A joint position/velocity command (rad, rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointCommand {
    pub q: Joints,
    pub qd: Joints,
}

/// A command whose every value is finite; made only by [`CheckedCommand::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckedCommand(JointCommand);

impl CheckedCommand {
    /// Reject NaN or infinite commands before they reach a robot.
    pub fn new(cmd: JointCommand) -> Result<Self, HardwareError> {
        for (what, v) in [("q", &cmd.q), ("qd", &cmd.qd)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(HardwareError::BadCommand {
                    what,
                    index: i,
                    value: v[i],
                });
            }
        }
        Ok(CheckedCommand(cmd))
    }
}

impl std::ops::Deref for CheckedCommand {
    type Target = JointCommand;
    fn deref(&self) -> &JointCommand {
        &self.0
    }
}

/// What the robot reports after one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HardwareState {
    /// Seconds since the robot was started.
    pub time: f64,
    pub q: Joints,
    pub qd: Joints,
    /// Motor current (A).
    pub current: Joints,
}

#[derive(Debug, thiserror::Error)]
pub enum HardwareError {
    #[error("command {what} {index} is not finite ({value})")]
    BadCommand {
        what: &'static str,
        index: usize,
        value: f64,
    },
    #[error("hardware: {0}")]
    Failure(String),
}

pub trait Hardware {
    /// A short name for logs and recordings ("twin", "ur-rtde").
    fn name(&self) -> &str;
    /// Control period (s).
    fn period(&self) -> f64;
    /// Send one checked command and return the state at the end of the control period.
    fn apply(&mut self, cmd: &CheckedCommand) -> Result<HardwareState, HardwareError>;
    /// Check `cmd`, send it, and return the state at the end of the control period.
    fn exchange(&mut self, cmd: &JointCommand) -> Result<HardwareState, HardwareError> {
        let checked = CheckedCommand::new(*cmd)?;
        self.apply(&checked)
    }
}
