//! Arguments and helpers shared by command groups.

use std::path::PathBuf;

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::config::Config;

/// `--profile quick|paper` or `--config FILE`.
#[derive(Debug, Args, Clone)]
pub struct ProfileArgs {
    /// Built-in profile: quick (2-core CPU) or paper.
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// A TOML config file instead of a built-in profile.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl ProfileArgs {
    pub fn load(&self) -> Result<Config, crate::config::ConfigError> {
        Config::resolve(self.config.as_deref(), Some(&self.profile))
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {per_sec} eta {eta}")
            .unwrap()
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// `--seed`, `--envs`, `--threads` of the commands that run routed episodes.
#[derive(Debug, Args, Clone)]
pub struct BatchArgs {
    /// Seed of the episode sequence (the k-th episode started is the same for any --envs).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parallel environments (the result does not depend on it).
    #[arg(long, default_value_t = 32)]
    pub envs: usize,
    /// Simulation threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}
