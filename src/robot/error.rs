//! Errors of the robot module: model files, URDF structure and numeric input.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("unknown robot model '{0}' (known: ur3e, ur5e, ur7e, ur10e)")]
    UnknownModel(String),
    #[error("cannot read URDF '{path}': {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("malformed URDF '{origin}': {source}")]
    Urdf {
        origin: String,
        #[source]
        source: urdf_rs::UrdfError,
    },
    #[error("URDF '{origin}': {message}")]
    Structure { origin: String, message: String },
    #[error("{what}: expected {expected} values, got {got}")]
    WrongCount {
        what: String,
        expected: usize,
        got: usize,
    },
    #[error("{what}: value {index} is not finite ({value})")]
    NotFinite {
        what: String,
        index: usize,
        value: f64,
    },
    #[error("{what}: {message}")]
    Invalid { what: String, message: String },
    #[error("pose unreachable: {0}")]
    Unreachable(String),
}

pub type Result<T> = std::result::Result<T, RobotError>;
