//! `calm twin serve` and `calm deploy`.

use std::io::{BufRead, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;

use clap::{Args, Subcommand};

use super::common::{progress, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use crate::deploy::{deploy, needs_confirmation, parse_host, DeployJob, Peer};
use crate::hardware::UdpPoseSource;
use crate::serve::{PoseStreamConfig, ServeConfig, ServedTwin};
use crate::student::load_student;

#[derive(Debug, Subcommand)]
pub enum TwinCmd {
    /// Serve the twin as a UR e-series controller until interrupted (Ctrl-C).
    Serve(ServeArgs),
}

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to bind; loopback unless told otherwise.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: String,
    /// Effects file of the twin [default: configs/effects/ur7e-default.toml].
    #[arg(long)]
    pub effects: Option<PathBuf>,
    #[arg(long, default_value_t = crate::rtde::RTDE_PORT)]
    pub rtde_port: u16,
    #[arg(long, default_value_t = crate::rtde::SCRIPT_PORT)]
    pub script_port: u16,
    #[arg(long, default_value_t = crate::rtde::DASHBOARD_PORT)]
    pub dashboard_port: u16,
    /// Send the box pose stream to this UDP port on the bind address (0: no stream).
    #[arg(long, default_value_t = DEFAULT_POSE_PORT)]
    pub box_pose_port: u16,
    /// Pose stream noise (m, rad), latency (s), dropout probability and rate (Hz).
    #[arg(long, default_value_t = 0.003)]
    pub pose_noise_pos: f64,
    #[arg(long, default_value_t = 0.01)]
    pub pose_noise_rot: f64,
    #[arg(long, default_value_t = 0.066)]
    pub pose_latency: f64,
    #[arg(long, default_value_t = 0.02)]
    pub pose_dropout: f64,
    #[arg(long, default_value_t = 30.0)]
    pub pose_hz: f64,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop after this many seconds (default: run until interrupted).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Do not ask for real-time (SCHED_FIFO) priority for the 500 Hz loop.
    #[arg(long)]
    pub no_realtime: bool,
    #[command(flatten)]
    pub profile: ProfileArgs,
}

/// The UDP port the box pose stream uses by default.
pub const DEFAULT_POSE_PORT: u16 = 30100;

fn ip(s: &str, arg: &str) -> Result<IpAddr> {
    parse_host(s).map_err(|m| CalmError::arg(arg, m))
}

pub fn twin(cmd: TwinCmd) -> Result<()> {
    let TwinCmd::Serve(a) = cmd;
    let bind = ip(&a.bind, "--bind")?;
    if !bind.is_loopback() {
        eprintln!("twin serve: binding {bind}, reachable from other machines");
    }
    for (name, v) in [
        ("--pose-noise-pos", a.pose_noise_pos),
        ("--pose-noise-rot", a.pose_noise_rot),
        ("--pose-latency", a.pose_latency),
    ] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(CalmError::arg(name, "must be ≥ 0"));
        }
    }
    let rate_ok = a.pose_hz > 0.0 && a.pose_hz <= 1000.0;
    if !(0.0..=1.0).contains(&a.pose_dropout) || !rate_ok {
        return Err(CalmError::arg(
            "--pose-dropout/--pose-hz",
            "dropout in [0, 1], rate in (0, 1000] Hz",
        ));
    }
    let cfg = a.profile.load()?;
    let (path, effects) = super::eval::twin_effects(a.effects.as_deref())?;
    let sc = ServeConfig {
        bind,
        rtde_port: a.rtde_port,
        script_port: a.script_port,
        dashboard_port: a.dashboard_port,
        pose: PoseStreamConfig {
            target: (a.box_pose_port != 0).then(|| SocketAddr::new(bind, a.box_pose_port)),
            hz: a.pose_hz,
            latency: a.pose_latency,
            noise_pos: a.pose_noise_pos,
            noise_rot: a.pose_noise_rot,
            dropout: a.pose_dropout,
            seed: a.seed,
        },
        seed: a.seed,
        realtime: !a.no_realtime,
    };
    let mut served = ServedTwin::start(&cfg, effects, sc, Arc::new(|s| eprintln!("{s}")))?;
    eprintln!(
        "twin serve: effects {} | RTDE {} | script {} | dashboard {} | box pose → udp {}:{}",
        path.display(),
        served.rtde_addr(),
        served.script_addr(),
        served.dashboard_addr(),
        bind,
        a.box_pose_port
    );
    let t0 = std::time::Instant::now();
    loop {
        std::thread::sleep(std::time::Duration::from_millis(100));
        if a.seconds.is_some_and(|s| t0.elapsed().as_secs_f64() >= s) {
            served.stop();
            return Ok(());
        }
    }
}

#[derive(Debug, Args)]
pub struct DeployArgs {
    /// The robot's IP address (names are not looked up); 127.0.0.1 for a served twin.
    #[arg(long)]
    pub robot: String,
    /// The student folder [default: models/student-quick, the shipped one].
    #[arg(long)]
    pub policy: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Measured box size x,y,z (m); a served twin reports its own when omitted.
    #[arg(long)]
    pub box_size: Option<String>,
    /// Connect and stream observations and proposed actions without moving the arm.
    #[arg(long)]
    pub dry_run: bool,
    /// Do not ask before moving a robot that is not on loopback.
    #[arg(long)]
    pub yes: bool,
    /// UDP port of the box pose stream.
    #[arg(long, default_value_t = DEFAULT_POSE_PORT)]
    pub box_pose_port: u16,
    /// RTDE, script and dashboard ports (UR's standard ones by default).
    #[arg(long, default_value_t = crate::rtde::RTDE_PORT)]
    pub rtde_port: u16,
    #[arg(long, default_value_t = crate::rtde::SCRIPT_PORT)]
    pub script_port: u16,
    #[arg(long, default_value_t = crate::rtde::DASHBOARD_PORT)]
    pub dashboard_port: u16,
    /// Episode time limit (s) [default: the config's safety.episode_seconds].
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Seed of the first twin episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// MCAP log of the run.
    #[arg(long, default_value = "runs/deploy/deploy.mcap")]
    pub log: PathBuf,
    /// Do not ask for real-time (SCHED_FIFO) priority for the 500 Hz driver loop.
    #[arg(long)]
    pub no_realtime: bool,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

/// One line per finished episode (deploy and demo).
pub fn episode_line(k: usize, o: &crate::deploy::EpisodeOutcome) -> String {
    format!(
        "episode {k}: {} after {:.1} s (box bottom up to {:.3} m){}",
        if o.success { "lifted" } else { "not lifted" },
        o.seconds,
        o.max_box_bottom,
        o.stop
            .as_ref()
            .map(|s| format!(" (stopped: {s})"))
            .unwrap_or_default()
    )
}

/// The shipped student.
pub fn default_policy() -> PathBuf {
    PathBuf::from("models/student-quick")
}

/// Ask on the terminal; `false` unless the answer is "yes".
fn confirm(ip: IpAddr) -> bool {
    eprint!(
        "deploy: this will move the robot at {ip}. Is the cell clear and the emergency stop in \
         reach? Type 'yes' to continue: "
    );
    let _ = std::io::stderr().flush();
    let mut line = String::new();
    std::io::stdin().lock().read_line(&mut line).is_ok() && line.trim() == "yes"
}

pub fn run(a: DeployArgs) -> Result<()> {
    // Every check that can refuse happens before any socket opens.
    let host = ip(&a.robot, "--robot")?;
    if a.episodes == 0 {
        return Err(CalmError::arg("--episodes", "must be ≥ 1"));
    }
    let box_size = match &a.box_size {
        Some(t) => {
            let v = super::args::parse_vec("--box-size", t, 3)?;
            if v.iter().any(|x| !(*x > 0.0 && *x < 2.0)) {
                return Err(CalmError::arg("--box-size", "three sizes in (0, 2) m"));
            }
            Some([v[0], v[1], v[2]])
        }
        None => None,
    };
    let cfg = a.profile.load()?;
    let seconds = a.seconds.unwrap_or(cfg.safety.episode_seconds);
    if !(seconds > 0.0 && seconds.is_finite()) {
        return Err(CalmError::arg("--seconds", "must be positive"));
    }
    let dir = a.policy.clone().unwrap_or_else(default_policy);
    let (net, spec) = load_student(&dir)?;
    if !a.dry_run && needs_confirmation(host) && !a.yes && !confirm(host) {
        return Err(CalmError::arg("--robot", "not confirmed; nothing was sent"));
    }
    let mut policy = net.to_frozen(&spec);
    let mut pose = UdpPoseSource::bind(SocketAddr::new(
        // A served twin on loopback sends the stream to its own address; a cell's tracker
        // may send from anywhere.
        if host.is_loopback() {
            host
        } else {
            IpAddr::V4(Ipv4Addr::UNSPECIFIED)
        },
        a.box_pose_port,
    ))
    .map_err(|e| {
        CalmError::io(
            format!("box pose stream on udp port {}", a.box_pose_port),
            e,
        )
    })?;
    let peer = Peer {
        rtde: SocketAddr::new(host, a.rtde_port),
        script: SocketAddr::new(host, a.script_port),
        dashboard: SocketAddr::new(host, a.dashboard_port),
    };
    eprintln!(
        "deploy: student {} (current {}) on {host}{} | {} episodes | log {}",
        dir.display(),
        spec.current.name(),
        if a.dry_run {
            " (dry run: the arm does not move)"
        } else {
            ""
        },
        a.episodes,
        a.log.display()
    );
    let job = DeployJob {
        cfg: &cfg,
        spec: &spec,
        peer,
        episodes: a.episodes,
        box_size,
        dry_run: a.dry_run,
        seconds,
        seed: a.seed,
        log: a.log.clone(),
        realtime: !a.no_realtime,
    };
    let bar = progress(a.episodes as u64, "deploy");
    let s = deploy(&job, &mut policy, &mut pose, |k, o| {
        bar.set_position(k as u64);
        bar.println(episode_line(k, o));
    })?;
    bar.finish_and_clear();
    emit(a.json, &s, |s| {
        format!(
            "deploy: {}/{} successes on {} | stops {:?} | policy loop {:.2} ms mean, {:.2} ms p99 | log {}",
            s.successes, s.episodes, s.robot, s.stops, s.loop_.period_mean_ms, s.loop_.period_p99_ms, s.log
        )
    })
}
