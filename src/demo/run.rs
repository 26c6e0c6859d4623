//! The demo run: serve the twin on loopback (free ports, its box pose stream to a local UDP
//! port), deploy the student on it for a few episodes, replay each episode in the nominal
//! simulator with the current mapper, and write the report.

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::Serialize;

use super::report::{write_report, DemoEpisode, ReportMeta};
use super::DemoError;
use crate::actuator::Effects;
use crate::config::Config;
use crate::deploy::{deploy, read_log, DeployJob, EpisodeOutcome, LoopTiming, Peer};
use crate::hardware::UdpPoseSource;
use crate::serve::{PoseStreamConfig, ServeConfig, ServedTwin};
use crate::student::load_student;

/// What the demo runs.
pub struct DemoJob<'a> {
    pub cfg: &'a Config,
    /// The twin's effects (the "robot" of the demo) and where they came from.
    pub effects: Effects,
    pub effects_name: String,
    /// The student folder.
    pub policy: PathBuf,
    /// The mapper of the simulator replay's mapped current [default: the one the student
    /// was trained with].
    pub mapper: Option<PathBuf>,
    pub episodes: usize,
    /// Seed of the first episode (episode k is seed + k).
    pub seed: u64,
    /// Episode time limit (s).
    pub seconds: f64,
    /// Output folder (`demo.mcap`, `report.md`, figures, `twin.log`, `summary.json`).
    pub out: PathBuf,
    /// The command line that reproduces the run (written into the report).
    pub command: String,
}

/// `calm demo --json`.
#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    pub episodes: usize,
    pub successes: usize,
    pub stops: BTreeMap<String, usize>,
    #[serde(rename = "loop")]
    pub loop_: LoopTiming,
    /// Mean |measured − mapped| and |measured − nominal| current over every step and joint (A).
    pub current_mae_mapped: f64,
    pub current_mae_nominal: f64,
    pub report: String,
    pub mcap: String,
    pub figures: Vec<String>,
    pub wall_seconds: f64,
    pub per_episode: Vec<DemoEpisode>,
}

pub fn run_demo(
    job: &DemoJob,
    progress: impl FnMut(usize, &EpisodeOutcome),
) -> Result<DemoSummary, DemoError> {
    if job.episodes == 0 {
        return Err(DemoError::Invalid("at least one episode".into()));
    }
    let wall = Instant::now();
    std::fs::create_dir_all(&job.out).map_err(|e| DemoError::io(&job.out, e))?;
    let (net, spec) = load_student(&job.policy)?;
    let mut policy = net.to_frozen(&spec);
    let mapper = job
        .mapper
        .clone()
        .or_else(|| spec.mapper.as_ref().map(PathBuf::from))
        .ok_or_else(|| {
            DemoError::Invalid(format!(
                "the student {} names no current mapper (current '{}'): give one for the \
                 simulator replay",
                job.policy.display(),
                spec.current.name()
            ))
        })?;
    // Fail before the twin starts when the mapper does not load.
    crate::mapper::load_model(&mapper)?;
    // Everything on loopback, on ports the system picks: a demo never collides with a running
    // `calm twin serve` and never reaches another machine.
    let lo = IpAddr::V4(Ipv4Addr::LOCALHOST);
    let pose_addr = SocketAddr::new(lo, 0);
    let mut pose = UdpPoseSource::bind(pose_addr)
        .map_err(|e| DemoError::Invalid(format!("box pose stream on {pose_addr}: {e}")))?;
    let pose_target = pose
        .local_addr()
        .map_err(|e| DemoError::Invalid(format!("box pose stream: {e}")))?;
    let lines = Arc::new(Mutex::new(Vec::<String>::new()));
    let sink = lines.clone();
    let mut served = ServedTwin::start(
        job.cfg,
        job.effects.clone(),
        ServeConfig {
            bind: lo,
            rtde_port: 0,
            script_port: 0,
            dashboard_port: 0,
            pose: PoseStreamConfig {
                target: Some(pose_target),
                seed: job.seed,
                ..PoseStreamConfig::default()
            },
            seed: job.seed,
            realtime: true,
        },
        Arc::new(move |s| sink.lock().unwrap_or_else(|e| e.into_inner()).push(s)),
    )?;
    let deploy_log = job.out.join("deploy.mcap");
    let dj = DeployJob {
        cfg: job.cfg,
        spec: &spec,
        peer: Peer {
            rtde: served.rtde_addr(),
            script: served.script_addr(),
            dashboard: served.dashboard_addr(),
        },
        episodes: job.episodes,
        box_size: None,
        dry_run: false,
        seconds: job.seconds,
        seed: job.seed,
        log: deploy_log.clone(),
        realtime: true,
    };
    let deployed = deploy(&dj, &mut policy, &mut pose, progress);
    served.stop();
    let twin_log = job.out.join("twin.log");
    let text = lines.lock().unwrap_or_else(|e| e.into_inner()).join("\n") + "\n";
    crate::report::write_atomic(&twin_log, &text).map_err(|e| DemoError::io(&twin_log, e))?;
    let deployed = deployed?;
    // The simulator's side of every episode.
    let logged = read_log(&deploy_log)?;
    let mut replays = Vec::with_capacity(logged.len());
    for e in &logged {
        let actions: Vec<_> = e.steps.iter().map(|s| s.action).collect();
        replays.push(super::replay(
            job.cfg,
            job.seed + e.index as u64,
            &actions,
            &mapper,
        )?);
    }
    let meta = ReportMeta {
        command: job.command.clone(),
        policy: job.policy.display().to_string(),
        mapper: mapper.display().to_string(),
        effects: job.effects_name.clone(),
        seed: job.seed,
        lift_height: job.cfg.task.lift_height,
        hold_seconds: job.cfg.task.lift_hold_steps as f64 / job.cfg.sim.policy_hz,
        policy_hz: job.cfg.sim.policy_hz,
    };
    let rep = write_report(&job.out, &deploy_log, &deployed, &logged, &replays, &meta)?;
    // The demo MCAP carries every deploy topic; the separate deploy log is not kept.
    std::fs::remove_file(&deploy_log).map_err(|e| DemoError::io(&deploy_log, e))?;
    let (mut num_m, mut num_n, mut den) = (0.0, 0.0, 0.0);
    for e in &rep.episodes {
        num_m += e.current_mae_mapped * e.compared_steps as f64;
        num_n += e.current_mae_nominal * e.compared_steps as f64;
        den += e.compared_steps as f64;
    }
    let summary = DemoSummary {
        episodes: deployed.episodes,
        successes: deployed.successes,
        stops: deployed.stops.clone(),
        loop_: deployed.loop_.clone(),
        current_mae_mapped: num_m / den.max(1.0),
        current_mae_nominal: num_n / den.max(1.0),
        report: rep.report.display().to_string(),
        mcap: rep.mcap.display().to_string(),
        figures: rep
            .figures
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
        wall_seconds: wall.elapsed().as_secs_f64(),
        per_episode: rep.episodes,
    };
    let path = job.out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary)
        .map_err(|e| DemoError::Invalid(format!("summary as JSON: {e}")))?;
    crate::report::write_atomic(&path, &text).map_err(|e| DemoError::io(&path, e))?;
    Ok(summary)
}
