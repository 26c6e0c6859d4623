#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("unknown profile '{0}' (built in: quick, paper)")]
    UnknownProfile(String),
    #[error("cannot read config '{file}': {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("config '{file}' is not valid TOML: {source}")]
    Parse {
        file: String,
        #[source]
        source: toml::de::Error,
    },
    #[error("config '{file}', key '{key}': {message}")]
    Field {
        file: String,
        key: String,
        message: String,
    },
    #[error("config '{file}', key '{key}': {message}")]
    Invalid {
        file: String,
        key: String,
        message: String,
    },
}
