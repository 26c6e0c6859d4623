//! Command-line interface: one file per command group. `main.rs` only parses and dispatches here.

mod args;
mod bench;
mod collect;
mod common;
mod dagger;
mod demo;
mod demos;
mod deploy;
mod error;
mod eval;
mod gap;
mod mapper;
mod output;
mod pipeline;
mod robot;
mod route;
mod sim;
mod student;
mod teacher;

use clap::{Parser, Subcommand};

pub use args::parse_vec;
pub use error::{CalmError, Result};

#[derive(Debug, Parser)]
#[command(name = "calm", version, about = "CALM: lift boxes too wide for the gripper by squeezing them between the arm's own links", long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The main job on the built-in twin in a few minutes: serve the twin on loopback, deploy the
    /// shipped student on it over RTDE, write runs/demo/ (MCAP for Foxglove, report.md, figures).
    Demo(demo::DemoArgs),
    /// The whole method chained (collect-current → mappers → teachers → route → demos → student →
    /// DAgger → evaluations → deployment on the twin → gap diagnosis), skipping finished steps
    /// and resuming killed ones; a results report at the end.
    Pipeline(pipeline::PipelineArgs),
    /// Robot models: info, forward/inverse kinematics, inverse dynamics.
    #[command(subcommand)]
    Robot(robot::RobotCmd),
    /// The simulator: scripted rollouts recorded to MCAP, the squeeze-lift feasibility check.
    #[command(subcommand)]
    Sim(sim::SimCmd),
    /// Record paired current data: the nominal simulator and a hardware (the twin) driven by the
    /// identical command stream at 120 Hz.
    CollectCurrent(collect::CollectArgs),
    /// Import a UR record.py CSV as a paired recording (real robot vs nominal simulator).
    ImportRtdeCsv(collect::ImportArgs),
    /// Fit a current mapper on a paired recording and save its model folder.
    TrainMapper(mapper::TrainArgs),
    /// Evaluate mapper model folders on a recording's held-out 20 % (A).
    EvalMapper(mapper::EvalArgs),
    /// Sim-to-real gap diagnosis of paired recordings.
    #[command(subcommand)]
    Gap(gap::GapCmd),
    /// Train a privileged PPO teacher for one stage (behaviour-cloning warm start, then PPO).
    TrainTeacher(teacher::TrainArgs),
    /// Evaluate a teacher (or the scripted controller) over N episodes from its stage's reset states.
    EvalTeacher(teacher::EvalArgs),
    /// Route the three teachers through full episodes (reposition start to lift criterion) and
    /// report the stage progression, switches and failures.
    Route(route::RouteArgs),
    /// Collect routed demonstrations for the student: o^D (with the mapped, nominal or effort
    /// current), the teacher's action and the stage, successful episodes only.
    CollectDemos(demos::CollectDemosArgs),
    /// Train the stage-aware GRU student on a demonstration set (behaviour cloning).
    TrainStudent(student::TrainStudentArgs),
    /// Evaluate a student (or the routed teachers) over full episodes: success, stage
    /// progression, failures.
    Eval(eval::EvalArgs),
    /// DAgger: mixed-control rounds labelled by the teachers, aggregated, the student retrained.
    Dagger(dagger::DaggerArgs),
    /// The hardware twin served as a UR controller (RTDE, script port, dashboard, box pose).
    #[command(subcommand)]
    Twin(deploy::TwinCmd),
    /// Run the student on a UR robot (or a served twin) through RTDE, with the safety layer.
    Deploy(deploy::DeployArgs),
    /// Benchmarks (`--json` prints one object).
    #[command(subcommand)]
    Bench(bench::BenchCmd),
    /// Show or check a run configuration (built-in profile or TOML file).
    Config(ConfigArgs),
}

#[derive(Debug, clap::Args)]
pub struct ConfigArgs {
    /// Built-in profile: quick or paper.
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// A TOML file to validate instead of a built-in profile.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Print the resolved configuration as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Pipeline(a) => pipeline::run(a),
        Command::Robot(cmd) => robot::run(cmd),
        Command::Sim(cmd) => sim::run(cmd),
        Command::Bench(cmd) => bench::run(cmd),
        Command::Gap(cmd) => gap::run(cmd),
        Command::TrainMapper(a) => mapper::train(a),
        Command::EvalTeacher(a) => teacher::eval(a),
        Command::TrainTeacher(a) => teacher::train(a),
        Command::Route(a) => route::run(a),
        Command::CollectDemos(a) => demos::collect(a),
        Command::TrainStudent(a) => student::train(a),
        Command::Eval(a) => eval::run(a),
        Command::Dagger(a) => dagger::run(a),
        Command::Twin(cmd) => deploy::twin(cmd),
        Command::Deploy(a) => deploy::run(a),
        Command::EvalMapper(a) => mapper::evaluate(a),
        Command::CollectCurrent(a) => collect::run_collect(a),
        Command::ImportRtdeCsv(a) => collect::run_import(a),
        Command::Config(a) => {
            let cfg = crate::config::Config::resolve(a.config.as_deref(), Some(&a.profile))?;
            let text = toml::to_string(&cfg)?;
            output::emit(a.json, &cfg, |_| text)
        }
    }
}
