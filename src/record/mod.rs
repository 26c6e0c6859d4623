//! MCAP logs (docs/CONTRACT.md §6): JSON messages with JSON schemas, Foxglove's where one fits, written
//! atomically (to `<path>.tmp`, renamed on finish), and read back.

pub mod foxglove;
pub mod paired;
mod reader;
mod writer;

pub use reader::{read_messages, RecordedMessage};
pub use writer::{ChannelId, McapLog};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("MCAP file '{path}': {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("MCAP file '{path}': {source}")]
    Mcap {
        path: String,
        #[source]
        source: mcap::McapError,
    },
    #[error("MCAP file '{path}': {message}")]
    Content { path: String, message: String },
    #[error("MCAP file '{path}', topic '{topic}': {message}")]
    BadField {
        path: String,
        topic: String,
        message: String,
    },
    #[error("MCAP file '{path}': a message does not encode as JSON: {source}")]
    Encode {
        path: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("MCAP file '{path}', topic '{topic}': message is not valid JSON: {source}")]
    BadMessage {
        path: String,
        topic: String,
        #[source]
        source: serde_json::Error,
    },
}

/// Seconds → MCAP nanoseconds.
pub fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

/// Foxglove's `{sec, nsec}` time.
pub fn stamp(t: f64) -> serde_json::Value {
    let ns = nanos(t);
    serde_json::json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}
