//! The integration tests, one binary with a module per concern (one link of the large
//! dependency tree instead of one per file). Tests whose names start with `slow_` are the
//! convergence and end-to-end runs: CI runs everything; a developer can skip them with
//! `cargo test --test it -- --skip slow_`.

mod common;

mod cli_robot;
mod config;
mod demo;
mod demos;
mod deploy;
mod dynamics;
mod effects_file;
mod fused_ops;
mod gap;
mod import_rtde;
mod kinematics;
mod layers;
mod mapper;
mod pipeline;
mod point_mass;
mod ppo;
mod router;
mod rtde;
mod sim_physics;
mod sim_record;
mod squeeze_lift;
mod streaming;
mod student;
mod task;
mod task_obs;
mod twin;
