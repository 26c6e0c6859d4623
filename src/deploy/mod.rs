//! `calm deploy`: the student on a UR robot (or the twin served as one) through RTDE, with the
//! safety layer (`safety`), the box pose stream, the 30 Hz policy loop over the 500 Hz driver
//! (`run`) and a Foxglove-viewable MCAP log (`log`). Address handling decides before any
//! socket is opened (`target`).

mod log;
mod run;
mod safety;
mod target;

pub use log::{read_log, DeployLog, DeployScene, LoggedEpisode, LoggedEvent, LoggedStep, TOPICS};
pub use run::{box_bottom, run_episode, EpisodeJob, EpisodeOutcome};
pub use safety::{SafetyLayer, Stop};
pub use target::{dashboard_command, needs_confirmation, parse_host, Peer};

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;

use crate::config::Config;
use crate::hardware::BoxPoseSource;
use crate::robot::RobotModel;
use crate::rtde::{DriverConfig, RtdeError, ServoProgram, UrDriver};
use crate::student::{FrozenStudent, StudentSpec};

#[derive(Debug, thiserror::Error)]
pub enum DeployError {
    #[error(transparent)]
    Rtde(#[from] RtdeError),
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error("deploy: {0}")]
    Invalid(String),
    #[error("deploy: dashboard at {addr}: {source}")]
    Dashboard {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
}

/// Where the robot is and what to run.
pub struct DeployJob<'a> {
    pub cfg: &'a Config,
    pub spec: &'a StudentSpec,
    pub peer: Peer,
    pub episodes: usize,
    /// Measured box size (m); `None` asks a calm twin for each episode's box.
    pub box_size: Option<[f64; 3]>,
    pub dry_run: bool,
    pub seconds: f64,
    /// Seed of the first twin episode (the k-th is seed + k).
    pub seed: u64,
    pub log: PathBuf,
    /// Run the 500 Hz driver loop under `SCHED_FIFO` when the system allows it.
    pub realtime: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct LoopTiming {
    pub period_mean_ms: f64,
    pub period_p99_ms: f64,
}

/// `calm deploy --json`.
#[derive(Debug, Clone, Serialize)]
pub struct DeploySummary {
    pub episodes: usize,
    pub successes: usize,
    pub stops: BTreeMap<String, usize>,
    #[serde(rename = "loop")]
    pub loop_: LoopTiming,
    pub robot: String,
    pub dry_run: bool,
    /// Whether the driver loop ran under real-time (FIFO) priority.
    pub realtime: bool,
    pub log: String,
    pub per_episode: Vec<EpisodeOutcome>,
}

/// Run the episodes. `pose` is the box pose source (the UDP stream in the CLI).
pub fn deploy(
    job: &DeployJob,
    policy: &mut FrozenStudent,
    pose: &mut dyn BoxPoseSource,
    mut progress: impl FnMut(usize, &EpisodeOutcome),
) -> Result<DeploySummary, DeployError> {
    let model = RobotModel::builtin(job.cfg.robot.model);
    let twin = dashboard_command(job.peer.dashboard, "calm version")
        .map(|r| r.starts_with("calm twin"))
        .unwrap_or(false);
    if job.box_size.is_none() && !twin {
        return Err(DeployError::Invalid(
            "--box-size is required on a robot (only the calm twin reports its box)".into(),
        ));
    }
    let mut log = DeployLog::create(&job.log, DeployScene::new(job.cfg))?;
    // The policy loop runs in this thread on top of the 500 Hz driver; normal scheduling comes
    // back when the episodes are done.
    let rt = job
        .realtime
        .then(|| crate::rtde::realtime(crate::rtde::CLIENT_PRIORITY));
    if let Some(Err(e)) = &rt {
        log.event(
            0.0,
            "no_realtime",
            &format!("the driver loop runs at normal priority: {e}"),
        );
    }
    let realtime = matches!(rt, Some(Ok(_)));
    let mut outcomes = vec![];
    let mut stops: BTreeMap<String, usize> = BTreeMap::new();
    for k in 0..job.episodes {
        let size = match job.box_size {
            Some(s) => s,
            None => {
                let reply = dashboard_command(
                    job.peer.dashboard,
                    &format!("calm episode {}", job.seed + k as u64),
                )
                .map_err(|source| DeployError::Dashboard {
                    addr: job.peer.dashboard,
                    source,
                })?;
                parse_box(&reply).ok_or_else(|| {
                    DeployError::Invalid(format!("the twin answered '{reply}' to calm episode"))
                })?
            }
        };
        // Let the new scene's first pose arrive.
        std::thread::sleep(Duration::from_millis(150));
        let mut driver = UrDriver::connect(DriverConfig {
            rtde: job.peer.rtde,
            script: job.peer.script,
            frequency: 500.0,
            read_timeout: Duration::from_secs_f64(job.cfg.safety.read_timeout),
            connect_timeout: Duration::from_secs(3),
            program: ServoProgram::default(),
            send_program: !job.dry_run,
        })?;
        // The program starts within a few cycles of arriving.
        let t0 = std::time::Instant::now();
        while !job.dry_run
            && driver.status().runtime_state != 2
            && t0.elapsed() < Duration::from_millis(500)
        {
            driver.watch()?;
        }
        log.start_episode(k, driver.status().timestamp, size);
        let ej = EpisodeJob {
            cfg: job.cfg,
            model: &model,
            spec: job.spec,
            box_size: size,
            dry_run: job.dry_run,
            seconds: job.seconds,
        };
        let o = run_episode(&mut driver, pose, policy, &ej, &mut log);
        driver.close();
        if let Some(key) = &o.stop_key {
            *stops.entry(key.clone()).or_default() += 1;
        }
        progress(k + 1, &o);
        outcomes.push(o);
    }
    drop(rt);
    let path = log.finish()?;
    let mut periods: Vec<f64> = outcomes.iter().flat_map(|o| o.periods_ms.clone()).collect();
    periods.sort_by(f64::total_cmp);
    let mean = periods.iter().sum::<f64>() / periods.len().max(1) as f64;
    let p99 = crate::report::percentile(&periods, 0.99);
    Ok(DeploySummary {
        episodes: outcomes.len(),
        successes: outcomes.iter().filter(|o| o.success).count(),
        stops,
        loop_: LoopTiming {
            period_mean_ms: mean,
            period_p99_ms: p99,
        },
        robot: if twin { "calm twin" } else { "UR controller" }.into(),
        dry_run: job.dry_run,
        realtime,
        log: path.display().to_string(),
        per_episode: outcomes,
    })
}

/// The box size in a `calm episode S box X Y Z` reply.
fn parse_box(reply: &str) -> Option<[f64; 3]> {
    let rest = reply.split(" box ").nth(1)?;
    let v: Vec<f64> = rest
        .split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect();
    (v.len() == 3 && v.iter().all(|x| x.is_finite() && *x > 0.0)).then(|| [v[0], v[1], v[2]])
}
