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
