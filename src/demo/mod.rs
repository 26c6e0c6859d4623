//! `calm demo`: the main job on the built-in twin in a few minutes — the twin served as a UR
//! controller on loopback, the shipped student deployed on it over RTDE with the safety layer
//! (`run`), each deployed episode replayed in the nominal simulator with the current mapper
//! (`replay`), and a report: an MCAP for Foxglove and `report.md` with figures (`report`).

mod replay;
mod report;
mod run;

pub use replay::{replay, Replayed};
pub use report::{write_report, DemoEpisode, DemoReport};
pub use run::{run_demo, DemoJob, DemoSummary};

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(transparent)]
    Serve(#[from] crate::serve::ServeError),
    #[error(transparent)]
    Deploy(#[from] crate::deploy::DeployError),
    #[error(transparent)]
    Student(#[from] crate::student::StudentError),
    #[error(transparent)]
    Mapper(#[from] crate::mapper::ModelFolderError),
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error(transparent)]
    Plot(#[from] crate::report::PlotError),
    #[error("demo: '{path}': {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("demo: {0}")]
    Invalid(String),
}

impl DemoError {
    fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        DemoError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
