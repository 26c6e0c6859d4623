//! Run configuration: TOML files with a `quick` (2-core CPU) and a `paper` profile. Every file is
//! parsed strictly (unknown keys are errors) and validated; errors name the file, the key and the
//! problem. Later parts of the pipeline add their own sections here.

mod error;
mod sections;

pub use error::ConfigError;
pub use sections::*;

use std::path::Path;

/// Built-in profiles, compiled in so the binary runs from any directory.
pub const PROFILES: [(&str, &str); 2] = [
    ("quick", include_str!("../../configs/quick.toml")),
    ("paper", include_str!("../../configs/paper.toml")),
];

impl Config {
    /// Load a built-in profile by name.
    pub fn profile(name: &str) -> Result<Config, ConfigError> {
        let text = PROFILES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| ConfigError::UnknownProfile(name.to_string()))?;
        Config::from_toml(text, &format!("configs/{name}.toml"))
    }

    /// Load a config file from disk.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.display().to_string(),
            source,
        })?;
        Config::from_toml(&text, &path.display().to_string())
    }

    /// `--config FILE` wins over `--profile NAME`; the default profile is `quick`.
    pub fn resolve(config: Option<&Path>, profile: Option<&str>) -> Result<Config, ConfigError> {
        match config {
            Some(p) => Config::load(p),
            None => Config::profile(profile.unwrap_or("quick")),
        }
    }

    /// Parse and validate TOML text; `file` names the source in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Config, ConfigError> {
        let value: toml::Table =
            text.parse()
                .map_err(|source: toml::de::Error| ConfigError::Parse {
                    file: file.to_string(),
                    source,
                })?;
        let cfg: Config =
            serde_path_to_error::deserialize(toml::Value::Table(value)).map_err(|e| {
                ConfigError::Field {
                    file: file.to_string(),
                    key: e.path().to_string(),
                    message: e.inner().to_string(),
                }
            })?;
        cfg.validate()
            .map_err(|check::Invalid { key, message }| ConfigError::Invalid {
                file: file.to_string(),
                key,
                message,
            })?;
        Ok(cfg)
    }
}

/// Validation helpers: each returns the offending key and what is wrong with it.
pub(crate) mod check {
    /// A value the configuration may not hold: its key path and the reason.
    #[derive(Debug)]
    pub struct Invalid {
        pub key: String,
        pub message: String,
    }

    pub type V = Result<(), Invalid>;

    pub fn err(key: &str, msg: impl Into<String>) -> V {
        Err(Invalid {
            key: key.to_string(),
            message: msg.into(),
        })
    }
    pub fn finite(key: &str, v: &[f64]) -> V {
        match v.iter().position(|x| !x.is_finite()) {
            Some(i) => err(key, format!("value {i} is not a finite number")),
            None => Ok(()),
        }
    }
    pub fn positive(key: &str, v: &[f64]) -> V {
        finite(key, v)?;
        match v.iter().position(|x| *x <= 0.0) {
            Some(i) => err(key, format!("value {i} must be > 0, got {}", v[i])),
            None => Ok(()),
        }
    }
    pub fn non_negative(key: &str, v: &[f64]) -> V {
        finite(key, v)?;
        match v.iter().position(|x| *x < 0.0) {
            Some(i) => err(key, format!("value {i} must be ≥ 0, got {}", v[i])),
            None => Ok(()),
        }
    }
    /// A `[lo, hi]` range with lo ≤ hi.
    pub fn range(key: &str, r: &[f64; 2]) -> V {
        finite(key, r)?;
        if r[0] > r[1] {
            return err(
                key,
                format!(
                    "range [{}, {}] has lower bound above upper bound",
                    r[0], r[1]
                ),
            );
        }
        Ok(())
    }
}
