//! `calm`: contact-aware whole-arm lifting with a plain UR arm (the CALM method).
//!
//! Modules follow the parts of the method; lower layers never import higher ones
//! (see `docs/ARCHITECTURE.md`).

pub mod actuator;
pub mod cli;
pub mod collect;
pub mod config;
pub mod dagger;
pub mod demo;
pub mod demos;
pub mod deploy;
pub mod gap;
pub mod hardware;
pub mod mapper;
pub mod nn;
pub mod pipeline;
pub mod ppo;
pub mod record;
pub mod report;
pub mod robot;
pub mod router;
pub mod rtde;
pub mod serve;
pub mod sim;
pub mod student;
pub mod task;
pub mod twin;
