//! The error type at the command-line edge: every module's error, with its context, in one enum.
//! It lives with the CLI, above every module it wraps; no library module returns it.

#[derive(Debug, thiserror::Error)]
pub enum CalmError {
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error(transparent)]
    Effects(#[from] crate::actuator::EffectsError),
    #[error(transparent)]
    Collect(#[from] crate::collect::CollectError),
    #[error(transparent)]
    Gap(#[from] crate::gap::GapError),
    #[error(transparent)]
    Mapper(#[from] crate::mapper::ModelFolderError),
    #[error(transparent)]
    MapperTrain(#[from] crate::mapper::TrainError),
    #[error(transparent)]
    MapperFit(#[from] crate::mapper::FitError),
    #[error(transparent)]
    Task(#[from] crate::task::TaskError),
    #[error(transparent)]
    Ppo(#[from] crate::ppo::PpoError),
    #[error(transparent)]
    Router(#[from] crate::router::RouterError),
    #[error(transparent)]
    Demos(#[from] crate::demos::CollectDemosError),
    #[error(transparent)]
    DemoSet(#[from] crate::demos::DemoError),
    #[error(transparent)]
    Student(#[from] crate::student::StudentError),
    #[error(transparent)]
    StudentEval(#[from] crate::student::StudentEvalError),
    #[error(transparent)]
    Dagger(#[from] crate::dagger::DaggerError),
    #[error(transparent)]
    Deploy(#[from] crate::deploy::DeployError),
    #[error(transparent)]
    Serve(#[from] crate::serve::ServeError),
    #[error(transparent)]
    Demo(#[from] crate::demo::DemoError),
    #[error(transparent)]
    Pipeline(#[from] crate::pipeline::PipelineError),
    #[error(transparent)]
    Plot(#[from] crate::report::PlotError),
    #[error("JSON output: {0}")]
    Json(#[from] serde_json::Error),
    #[error("invalid argument {arg}: {message}")]
    Arg { arg: String, message: String },
    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    #[error("configuration as TOML: {0}")]
    Toml(#[from] toml::ser::Error),
}

pub type Result<T> = std::result::Result<T, CalmError>;

impl CalmError {
    pub fn arg(arg: &str, message: impl Into<String>) -> Self {
        CalmError::Arg {
            arg: arg.to_string(),
            message: message.into(),
        }
    }
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        CalmError::Io {
            context: context.into(),
            source,
        }
    }
}
