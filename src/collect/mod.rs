//! Paired current recordings: `collect-current` drives the nominal simulator and a hardware
//! (the twin, later a robot) with the identical commanded stream in lockstep at 120 Hz;
//! `import-rtde-csv` turns a real UR `record.py` log into the same format.

pub mod excitation;
pub mod import;
pub mod trajectory;

use serde::Serialize;

use crate::config::Config;
use crate::hardware::{Hardware, HardwareError, JointCommand};
use crate::record::paired::{PairedSample, PairedWriter};
use crate::record::RecordError;
use crate::robot::{Joints, RobotModel};
use crate::sim::{EpisodeParams, SimError, SimWorld};
use excitation::{Fourier, Sweeps};
use trajectory::WaypointGenerator;

#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Hardware(#[from] HardwareError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("no reachable waypoint clear of the table in 200 draws: check [collect] workspace")]
    NoWaypoint,
    #[error(transparent)]
    Import(#[from] import::ImportError),
    #[error("task excitation has no (non-empty) command stream to play")]
    NoStream,
}

/// The collection scene: the arm in free space (the table and box moved out of reach, so the
/// current shows the arm alone, as in the paper's excitation runs); trajectories still keep
/// `collect.table_clearance` above where the table top would be.
pub fn free_space(cfg: &Config) -> Config {
    let mut c = cfg.clone();
    c.scene.table_center_xy = [100.0, 100.0];
    c.scene.box_xy = [100.0, 100.0];
    c.scene.task_origin_xy = [100.0, 100.0];
    c.randomization.enabled = false;
    c.sim.sleeping = true;
    c
}

/// The free-space scene of `model` starting at `home`, with that arm's own torque limits
/// (a UR3e's wrists have 12 N·m, not the UR7e's 28): how recorded commands are replayed.
pub fn replay_config(
    cfg: &Config,
    model: crate::robot::ModelName,
    home: crate::robot::Joints,
) -> Config {
    let mut c = free_space(cfg);
    c.robot.model = model;
    let rm = RobotModel::builtin(model);
    for j in 0..6 {
        c.sim.torque_limit[j] = c.sim.torque_limit[j].min(rm.joints[j].limits.effort);
    }
    c.sim.home_q = home;
    c
}

/// One paired sample: the command, the nominal simulator's state after it, the hardware's.
pub(crate) fn paired_sample(
    t: f64,
    q: Joints,
    qd: Joints,
    sim: &SimWorld,
    hw_q: Joints,
    hw_qd: Joints,
    hw_current: Joints,
) -> PairedSample {
    PairedSample {
        t,
        cmd_q: q,
        cmd_qd: qd,
        sim_q: *sim.q(),
        sim_qd: *sim.qd(),
        sim_tau: *sim.tau(),
        hw_q,
        hw_qd,
        hw_current,
    }
}

/// One commanded joint stream at the physics rate: (q, q̇) per sample.
pub type CommandStream = Vec<(Joints, Joints)>;

/// Where the commanded stream of a paired recording comes from.
#[derive(Debug, Clone)]
pub enum Excitation {
    /// Random flange waypoints joined by quintic segments ([`trajectory`]).
    Random,
    /// Recorded command streams (the routed teachers' episodes, `router::command_streams`):
    /// each is reached from where the previous one ended by a slow quintic move and a 0.5 s
    /// pause, then played sample by sample; they are cycled when the recording is longer.
    Streams(Vec<CommandStream>),
    /// A Fourier series per joint about the home pose ([`excitation::Fourier`]).
    Fourier,
    /// Slow constant-velocity sweeps, joint by joint ([`excitation::Sweeps`]).
    FrictionSweeps,
}

impl Excitation {
    pub fn name(&self) -> &'static str {
        match self {
            Excitation::Random => "random",
            Excitation::Streams(_) => "task",
            Excitation::Fourier => "fourier",
            Excitation::FrictionSweeps => "friction-sweeps",
        }
    }
}

/// The commanded samples, chunk by chunk.
enum Source<'a> {
    Random(Box<WaypointGenerator<'a>>),
    Streams {
        streams: &'a [CommandStream],
        next: usize,
        current: Joints,
        vmax: Joints,
        accel_max: f64,
    },
    Fourier {
        series: Box<Fourier>,
        t: f64,
    },
    Sweeps(Sweeps),
}

impl Source<'_> {
    /// The next chunk of commands at `dt`.
    fn next_chunk(&mut self, dt: f64) -> Result<Vec<(Joints, Joints)>, CollectError> {
        match self {
            Source::Random(gen) => {
                let seg = gen.next_segment().ok_or(CollectError::NoWaypoint)?;
                let steps = (seg.total() / dt).ceil() as u64;
                Ok((1..=steps).map(|k| seg.sample(k as f64 * dt)).collect())
            }
            Source::Streams {
                streams,
                next,
                current,
                vmax,
                accel_max,
            } => {
                let stream = streams
                    .get(*next % streams.len().max(1))
                    .filter(|s| !s.is_empty())
                    .ok_or(CollectError::NoStream)?;
                *next += 1;
                let start = stream[0].0;
                let dq: Joints = std::array::from_fn(|j| start[j] - current[j]);
                let seg = trajectory::Segment {
                    q0: *current,
                    q1: start,
                    duration: trajectory::min_duration(&dq, vmax, *accel_max),
                    dwell: 0.5,
                };
                let steps = (seg.total() / dt).ceil() as u64;
                let mut out: Vec<(Joints, Joints)> =
                    (1..=steps).map(|k| seg.sample(k as f64 * dt)).collect();
                out.extend_from_slice(stream);
                *current = stream[stream.len() - 1].0;
                Ok(out)
            }
            // One second of the series per chunk.
            Source::Fourier { series, t } => {
                let n = (1.0 / dt).round() as usize;
                let out = (1..=n).map(|k| series.sample(*t + k as f64 * dt)).collect();
                *t += n as f64 * dt;
                Ok(out)
            }
            Source::Sweeps(s) => Ok(s.next_chunk(dt)),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct CollectSummary {
    pub samples: usize,
    pub data_seconds: f64,
    pub wall_s: f64,
    pub waypoints: u64,
    pub rejected_waypoints: u64,
    pub hardware: String,
    pub seed: u64,
    /// "random", "task", "fourier" or "friction-sweeps".
    pub excitation: &'static str,
    /// Command streams played (task excitation).
    pub streams: u64,
    pub current_abs_mean: [f64; 6],
    pub q_gap_mae: [f64; 6],
}

/// Drive `sim` (nominal) and `hw` with the same commands (from `excitation`) for `seconds`,
/// writing every sample.
#[allow(clippy::too_many_arguments)]
pub fn collect(
    cfg: &Config,
    hw: &mut dyn Hardware,
    seconds: f64,
    seed: u64,
    excitation: &Excitation,
    writer: &mut PairedWriter,
    mut progress: impl FnMut(u64),
) -> Result<CollectSummary, CollectError> {
    let start = std::time::Instant::now();
    let scfg = free_space(cfg);
    let model = RobotModel::builtin(cfg.robot.model);
    let mut sim = SimWorld::new(&scfg, &model, EpisodeParams::nominal(&scfg, seed))?;
    let mount = *sim.mount();
    let mut source = match excitation {
        Excitation::Random => Source::Random(Box::new(WaypointGenerator::new(
            &model,
            &cfg.collect,
            mount,
            cfg.sim.home_q,
            seed,
        ))),
        Excitation::Streams(streams) => Source::Streams {
            streams,
            next: 0,
            current: cfg.sim.home_q,
            // Moves between streams at a quarter of the velocity limits.
            vmax: std::array::from_fn(|j| 0.25 * model.joints[j].limits.velocity),
            accel_max: cfg.collect.accel_max,
        },
        Excitation::Fourier => Source::Fourier {
            series: Box::new(Fourier::new(
                &model,
                &cfg.collect,
                mount,
                cfg.sim.home_q,
                seed,
            )),
            t: 0.0,
        },
        Excitation::FrictionSweeps => Source::Sweeps(Sweeps::new(&model, cfg.sim.home_q)),
    };
    let dt = cfg.sim.dt();
    let n_total = (seconds / dt).round() as u64;
    let mut n = 0u64;
    let mut chunks = 0u64;
    let mut cur_abs = [0.0; 6];
    let mut q_gap = [0.0; 6];
    while n < n_total {
        let chunk = source.next_chunk(dt)?;
        chunks += 1;
        for (q, qd) in chunk {
            if n >= n_total {
                break;
            }
            sim.set_joint_targets(&q, &qd);
            sim.step();
            let st = hw.exchange(&JointCommand { q, qd })?;
            n += 1;
            let s = paired_sample(n as f64 * dt, q, qd, &sim, st.q, st.qd, st.current);
            for j in 0..6 {
                cur_abs[j] += st.current[j].abs();
                q_gap[j] += (st.q[j] - s.sim_q[j]).abs();
            }
            writer.write(&s)?;
            if n.is_multiple_of(120) {
                progress(120);
            }
        }
    }
    let nn = n.max(1) as f64;
    let (waypoints, rejected, streams) = match &source {
        Source::Random(gen) => (chunks, gen.rejected, 0),
        Source::Streams { .. } => (0, 0, chunks),
        Source::Fourier { .. } | Source::Sweeps(_) => (0, 0, 0),
    };
    Ok(CollectSummary {
        samples: n as usize,
        data_seconds: n as f64 * dt,
        wall_s: start.elapsed().as_secs_f64(),
        waypoints,
        rejected_waypoints: rejected,
        excitation: excitation.name(),
        streams,
        hardware: hw.name().to_string(),
        seed,
        current_abs_mean: cur_abs.map(|v| v / nn),
        q_gap_mae: q_gap.map(|v| v / nn),
    })
}
