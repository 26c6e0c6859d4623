//! Universal Robots' Real-Time Data Exchange (RTDE, TCP port 30004), protocol versions 2 and 1:
//! field types and the controller's variable tables (`types`), packets and stream framing
//! (`packet`), recipes (`recipe`), a client (`client`) and the controller side (`server`), and
//! the UR driver behind the `Hardware` trait (`driver`). docs/CONTRACT.md §9 describes the wire
//! format as implemented.

mod client;
mod driver;
mod packet;
mod realtime;
mod recipe;
mod script;
pub mod server;
mod types;

pub use client::{RtdeClient, StateFrame};
pub use driver::{DriverConfig, UrDriver, UrStatus, OUTPUTS};
pub use packet::{code, Direction, Framer, Packet, HEADER, MAX_PACKET};
pub use realtime::{
    realtime, RealtimeGuard, CLIENT_PRIORITY, CONTROLLER_PRIORITY, SERVER_PRIORITY,
};
pub use recipe::{answer, Recipe, Side};
pub use script::{parse_servo_program, servo_program, ServoProgram};
pub use server::{Controller, RtdeServer, ServerConfig};
pub use types::{input_kind, output_kind, Kind, Reader, Value};

use std::time::Duration;

/// RTDE's port on a UR controller.
pub const RTDE_PORT: u16 = 30004;
/// The secondary client interface, which accepts URScript programs as text.
pub const SCRIPT_PORT: u16 = 30002;
/// The dashboard server (text commands).
pub const DASHBOARD_PORT: u16 = 29999;

#[derive(Debug, thiserror::Error)]
pub enum RtdeError {
    #[error("rtde: {0}")]
    Io(#[from] std::io::Error),
    #[error("rtde: packet truncated (needs {need} more bytes, {have} left)")]
    Truncated { need: usize, have: usize },
    #[error("rtde: packet of {size} bytes exceeds the limit of {max}")]
    Oversized { size: usize, max: usize },
    #[error("rtde: unknown packet type {0}")]
    UnknownType(u8),
    #[error("rtde: {0}")]
    Protocol(String),
    #[error("rtde: variable '{name}': the controller answered {answer}")]
    Variable { name: String, answer: String },
    #[error("rtde: no reply within {0:?}")]
    Timeout(Duration),
    #[error("rtde: the peer closed the connection")]
    Closed,
    #[error("rtde: the controller refused {0}")]
    Refused(String),
}
