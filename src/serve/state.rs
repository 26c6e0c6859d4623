//! The served twin's controller state: the twin in its episode scene, the input registers,
//! calm's servo program (watchdog, protective stop on an impossible target step) and the
//! output variables RTDE reads.

use std::sync::Mutex;

use nalgebra::Isometry3;

use crate::actuator::Effects;
use crate::config::Config;
use crate::hardware::{Hardware, JointCommand};
use crate::robot::{Joints, RobotModel, DOF};
use crate::rtde::server::Log;
use crate::rtde::{Controller, Kind, ServoProgram, Value};
use crate::sim::SimError;
use crate::task::{reposition_start, task_config, TaskGeometry, TaskState};
use crate::twin::Twin;

/// UR `robot_mode` / `safety_mode` / `runtime_state` values the twin uses.
pub mod modes {
    pub const ROBOT_POWER_OFF: i32 = 3;
    pub const ROBOT_IDLE: i32 = 5;
    pub const ROBOT_RUNNING: i32 = 7;
    pub const SAFETY_NORMAL: i32 = 1;
    pub const SAFETY_PROTECTIVE_STOP: i32 = 3;
    pub const RUNTIME_STOPPED: u32 = 1;
    pub const RUNTIME_PLAYING: u32 = 2;
}
use modes::*;

/// Controller seconds since the twin was served.
pub type ControllerTime = f64;

const CYCLE: f64 = 0.002;
/// Cycles over which a servo target's speed is judged (10 ms).
const SPEED_WINDOW: usize = 5;

struct Program {
    p: ServoProgram,
    last_watchdog: i32,
    stale: u32,
    /// Controller time of the last watchdog change.
    changed_at: f64,
    /// Wall-clock time of the cycle that saw the last watchdog change.
    changed_wall: std::time::Instant,
}

/// A program stop: when (controller time), why, and when the watchdog last changed.
#[derive(Debug, Clone, PartialEq)]
pub struct Halt {
    pub time: f64,
    pub reason: String,
    pub watchdog_changed_at: f64,
}

struct Inner {
    cfg: Config,
    effects: Effects,
    model: RobotModel,
    geom: TaskGeometry,
    twin: Twin,
    episode: u64,
    /// Controller time at which the episode's scene was built (the twin's clock starts at 0).
    episode_t0: f64,
    box_size: [f64; 3],
    program: Option<Program>,
    target: Joints,
    phys_target: Joints,
    time: f64,
    robot_mode: i32,
    safety_mode: i32,
    /// Largest joint target change per 2 ms cycle before a protective stop (rad).
    max_step: Joints,
    /// The targets of the last [`SPEED_WINDOW`] cycles, oldest first (the speed check's base).
    recent: std::collections::VecDeque<Joints>,
    q: Joints,
    qd: Joints,
    current: Joints,
    halts: Vec<Halt>,
}

/// The input registers clients write.
struct Registers {
    doubles: [f64; 48],
    ints: [i32; 48],
}

/// What RTDE reads, published after every controller cycle, so a client's package never waits
/// on a physics step (the physics holds only the twin's own lock).
#[derive(Clone, Copy)]
struct Snapshot {
    time: f64,
    q: Joints,
    qd: Joints,
    current: Joints,
    target: Joints,
    target_qd: Joints,
    robot_mode: i32,
    safety_mode: i32,
    running: bool,
    tcp: [f64; 6],
    target_tcp: [f64; 6],
    elbow: [f64; 3],
}

/// The served twin: the 500 Hz loop, RTDE clients, the dashboard and the pose stream share it
/// through three locks (the twin, the registers, the published outputs).
pub struct TwinController {
    inner: Mutex<Inner>,
    regs: Mutex<Registers>,
    snap: Mutex<Snapshot>,
    log: Log,
}

impl TwinController {
    pub fn new(cfg: &Config, effects: Effects, seed: u64, log: Log) -> Result<Self, SimError> {
        let cfg = task_config(cfg);
        let model = RobotModel::builtin(cfg.robot.model);
        let geom = TaskGeometry::new(&cfg, &model);
        let (p, q0) = reposition_start(&cfg, seed);
        let box_size = p.box_size;
        let twin = Twin::in_scene(&cfg, effects.clone(), p, &q0)?;
        // A UR stops when a servo target asks for more than its joint speed limits allow; judged
        // over a few cycles, so a client whose writes bunch up (network jitter) is not stopped.
        let max_step = std::array::from_fn(|j| {
            1.5 * model.joints[j].limits.velocity * CYCLE * SPEED_WINDOW as f64
        });
        Ok(TwinController {
            inner: Mutex::new(Inner {
                cfg,
                effects,
                geom,
                twin,
                episode: seed,
                episode_t0: 0.0,
                box_size,
                program: None,
                target: q0,
                phys_target: q0,
                time: 0.0,
                robot_mode: ROBOT_RUNNING,
                safety_mode: SAFETY_NORMAL,
                max_step,
                recent: std::collections::VecDeque::new(),
                q: q0,
                qd: [0.0; DOF],
                current: [0.0; DOF],
                model,
                halts: vec![],
            }),
            regs: Mutex::new(Registers {
                doubles: [0.0; 48],
                ints: [0; 48],
            }),
            snap: Mutex::new(Snapshot {
                time: 0.0,
                q: q0,
                qd: [0.0; DOF],
                current: [0.0; DOF],
                target: q0,
                target_qd: [0.0; DOF],
                robot_mode: ROBOT_RUNNING,
                safety_mode: SAFETY_NORMAL,
                running: false,
                tcp: [0.0; 6],
                target_tcp: [0.0; 6],
                elbow: [0.0; 3],
            }),
            log,
        })
    }

    /// Publish the outputs of `g`.
    fn publish(&self, g: &Inner) {
        let e = g.model.body_poses(&g.q)[3].translation.vector;
        let s = Snapshot {
            time: g.time,
            q: g.q,
            qd: g.qd,
            current: g.current,
            target: g.target,
            target_qd: std::array::from_fn(|j| (g.target[j] - g.phys_target[j]) / CYCLE),
            robot_mode: g.robot_mode,
            safety_mode: g.safety_mode,
            running: g.program.is_some(),
            tcp: rotvec(&g.model.flange_pose(&g.q)),
            target_tcp: rotvec(&g.model.flange_pose(&g.target)),
            elbow: [e.x, e.y, e.z],
        };
        *self.snap.lock().unwrap_or_else(|e| e.into_inner()) = s;
    }

    fn registers(&self) -> std::sync::MutexGuard<'_, Registers> {
        self.regs.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Start episode `seed` (box and arm from the reposition start distribution); returns the
    /// box size (m), as a person who measured it would give it.
    pub fn new_episode(&self, seed: u64) -> Result<[f64; 3], SimError> {
        let mut g = self.lock();
        let (p, q0) = reposition_start(&g.cfg, seed);
        let size = p.box_size;
        g.twin = Twin::in_scene(&g.cfg, g.effects.clone(), p, &q0)?;
        g.episode = seed;
        g.episode_t0 = g.time;
        g.recent.clear();
        g.box_size = size;
        g.target = q0;
        g.phys_target = q0;
        g.q = q0;
        g.qd = [0.0; DOF];
        g.program = None;
        g.safety_mode = SAFETY_NORMAL;
        self.publish(&g);
        (self.log)(format!("twin: episode {seed} (box {size:?} m)"));
        Ok(size)
    }

    /// calm's program arrived on the script port.
    pub fn run_program(&self, p: ServoProgram) {
        let mut g = self.lock();
        if g.robot_mode != ROBOT_RUNNING || g.safety_mode != SAFETY_NORMAL {
            (self.log)(format!(
                "script: not started (robot mode {}, safety mode {})",
                g.robot_mode, g.safety_mode
            ));
            return;
        }
        let w = self.registers().ints[p.watchdog_register];
        let changed_at = g.time;
        g.program = Some(Program {
            p,
            last_watchdog: w,
            stale: 0,
            changed_at,
            changed_wall: std::time::Instant::now(),
        });
    }

    /// Stop the program (dashboard `stop`, watchdog, protective stop): the arm holds where it is.
    fn halt(g: &mut Inner, log: &Log, why: &str) {
        if let Some(p) = g.program.take() {
            log(format!("twin: program stopped: {why}"));
            g.halts.push(Halt {
                time: g.time,
                reason: why.to_string(),
                watchdog_changed_at: p.changed_at,
            });
        }
        g.target = g.q;
    }

    /// One 2 ms controller cycle.
    pub fn tick(&self) {
        let (doubles, ints) = {
            let r = self.registers();
            (r.doubles, r.ints)
        };
        let mut guard = self.lock();
        let g = &mut *guard;
        g.time += CYCLE;
        if let Some(pr) = g.program.as_mut() {
            let w = ints[pr.p.watchdog_register];
            if w != pr.last_watchdog {
                pr.last_watchdog = w;
                pr.stale = 0;
                pr.changed_at = g.time;
                pr.changed_wall = std::time::Instant::now();
            } else {
                pr.stale += 1;
            }
            // A real controller's clock is the wall clock; this one catches up in bursts after
            // the machine held it back, and cycles run back to back give the client no time to
            // answer. The watchdog trips when both the controller cycles and the wall-clock
            // time since the last change reach its period.
            let period = std::time::Duration::from_secs_f64(pr.p.watchdog_cycles as f64 * CYCLE);
            let stale = pr.stale >= pr.p.watchdog_cycles && pr.changed_wall.elapsed() >= period;
            let base = pr.p.target_register;
            let want: Joints = std::array::from_fn(|j| doubles[base + j]);
            if stale {
                Self::halt(g, &self.log, "watchdog: the client stopped updating");
            } else if want.iter().any(|v| !v.is_finite()) {
                g.safety_mode = SAFETY_PROTECTIVE_STOP;
                Self::halt(g, &self.log, "protective stop: non-finite target");
            } else if let Some(j) = (0..DOF).find(|&j| {
                let base = g.recent.front().unwrap_or(&g.target)[j];
                (want[j] - base).abs() > g.max_step[j]
            }) {
                g.safety_mode = SAFETY_PROTECTIVE_STOP;
                let msg = format!(
                    "protective stop: joint {j} target moved {:.4} rad in {} ms, more than {:.4}",
                    (want[j] - g.recent.front().unwrap_or(&g.target)[j]).abs(),
                    2 * SPEED_WINDOW,
                    g.max_step[j]
                );
                Self::halt(g, &self.log, &msg);
            } else {
                let lim = &g.model.joints;
                g.target = std::array::from_fn(|j| {
                    want[j].clamp(lim[j].limits.lower, lim[j].limits.upper)
                });
            }
        }
        g.recent.push_back(g.target);
        while g.recent.len() > SPEED_WINDOW {
            g.recent.pop_front();
        }
        // Physics at its own rate: every step whose end the controller clock has passed.
        let dt = g.twin.period();
        while g.episode_t0 + g.twin.world().time() + dt <= g.time + 1e-9 {
            let qd: Joints = std::array::from_fn(|j| (g.target[j] - g.phys_target[j]) / dt);
            g.phys_target = g.target;
            match g.twin.exchange(&JointCommand { q: g.target, qd }) {
                Ok(s) => {
                    g.q = s.q;
                    g.qd = s.qd;
                    g.current = s.current;
                }
                Err(e) => {
                    g.safety_mode = SAFETY_PROTECTIVE_STOP;
                    let msg = format!("protective stop: {e}");
                    Self::halt(g, &self.log, &msg);
                    break;
                }
            }
        }
        self.publish(g);
    }

    /// Dashboard: power and brakes, stop, unlock the protective stop.
    pub fn dashboard(&self, cmd: &str) -> String {
        let mut guard = self.lock();
        let reply = Self::dashboard_on(&mut guard, &self.log, cmd);
        self.publish(&guard);
        reply
    }

    fn dashboard_on(g: &mut Inner, log: &Log, cmd: &str) -> String {
        let mode_name = |m: i32| match m {
            ROBOT_POWER_OFF => "POWER_OFF",
            ROBOT_IDLE => "IDLE",
            ROBOT_RUNNING => "RUNNING",
            _ => "UNKNOWN",
        };
        match cmd {
            "robotmode" => format!("Robotmode: {}", mode_name(g.robot_mode)),
            "safetystatus" | "safetymode" => match g.safety_mode {
                SAFETY_NORMAL => "Safetystatus: NORMAL".into(),
                SAFETY_PROTECTIVE_STOP => "Safetystatus: PROTECTIVE_STOP".into(),
                m => format!("Safetystatus: {m}"),
            },
            "programState" => {
                if g.program.is_some() {
                    "PLAYING calm_servo".into()
                } else {
                    "STOPPED calm_servo".into()
                }
            }
            "running" => format!("Program running: {}", g.program.is_some()),
            "power on" => {
                if g.robot_mode == ROBOT_POWER_OFF {
                    g.robot_mode = ROBOT_IDLE;
                }
                "Powering on".into()
            }
            "power off" => {
                Self::halt(g, log, "power off");
                g.robot_mode = ROBOT_POWER_OFF;
                "Powering off".into()
            }
            "brake release" => {
                if g.robot_mode == ROBOT_IDLE {
                    g.robot_mode = ROBOT_RUNNING;
                }
                "Brake releasing".into()
            }
            "stop" => {
                Self::halt(g, log, "dashboard stop");
                "Stopped".into()
            }
            "unlock protective stop" => {
                g.safety_mode = SAFETY_NORMAL;
                "Protective stop releasing".into()
            }
            "calm version" => format!("calm twin {}", env!("CARGO_PKG_VERSION")),
            _ => format!("Could not understand: '{cmd}'"),
        }
    }

    /// The box pose in the task frame now, and its size.
    pub fn box_in_task(&self) -> (ControllerTime, Isometry3<f64>, [f64; 3]) {
        let g = self.lock();
        let s = TaskState::read(g.twin.world(), &g.geom);
        (g.time, s.box_in_task, g.box_size)
    }

    /// Whether calm's program is running.
    pub fn program_running(&self) -> bool {
        self.lock().program.is_some()
    }

    /// The twin's joint state now (for tests that compare RTDE's answer).
    pub fn joint_state(&self) -> (Joints, Joints) {
        let g = self.lock();
        (g.q, g.current)
    }

    /// Every program stop so far.
    pub fn halts(&self) -> Vec<Halt> {
        self.lock().halts.clone()
    }

    pub fn episode(&self) -> u64 {
        self.lock().episode
    }
}

/// N of `<prefix>N` for a register 0–47.
fn register_index(name: &str, prefix: &str) -> Option<usize> {
    name.strip_prefix(prefix)
        .and_then(|i| i.parse::<usize>().ok())
        .filter(|i| *i < 48)
}

fn rotvec(iso: &Isometry3<f64>) -> [f64; 6] {
    let t = iso.translation.vector;
    let r = iso.rotation.scaled_axis();
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

impl Controller for TwinController {
    fn outputs(&self, names: &[String], kinds: &[Kind], out: &mut Vec<Value>) {
        let g = *self.snap.lock().unwrap_or_else(|e| e.into_inner());
        let (doubles, ints) = {
            let r = self.registers();
            (r.doubles, r.ints)
        };
        for (n, k) in names.iter().zip(kinds) {
            let v = match n.as_str() {
                "timestamp" => Value::Double(g.time),
                "actual_q" => Value::Vector6d(g.q),
                "actual_qd" => Value::Vector6d(g.qd),
                "actual_current" => Value::Vector6d(g.current),
                "target_q" => Value::Vector6d(g.target),
                "target_qd" => Value::Vector6d(g.target_qd),
                "actual_TCP_pose" => Value::Vector6d(g.tcp),
                "target_TCP_pose" => Value::Vector6d(g.target_tcp),
                "elbow_position" => Value::Vector3d(g.elbow),
                "robot_mode" => Value::Int32(g.robot_mode),
                "safety_mode" | "safety_status" => Value::Int32(g.safety_mode),
                "runtime_state" => Value::Uint32(if g.running {
                    RUNTIME_PLAYING
                } else {
                    RUNTIME_STOPPED
                }),
                "joint_mode" => Value::Vector6Int32([255; 6]),
                "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
                _ => {
                    let reg = |prefix| register_index(n, prefix);
                    if let Some(i) = reg("input_double_register_") {
                        Value::Double(doubles[i])
                    } else if let Some(i) = reg("input_int_register_") {
                        Value::Int32(ints[i])
                    } else {
                        // Not modelled by the twin (temperatures, voltages, I/O): zero.
                        Value::zero(*k)
                    }
                }
            };
            out.push(if v.kind() == *k { v } else { Value::zero(*k) });
        }
    }

    fn input(&self, name: &str, value: Value) {
        let mut g = self.registers();
        let reg = |prefix| register_index(name, prefix);
        match value {
            Value::Double(v) => {
                if let Some(i) = reg("input_double_register_") {
                    g.doubles[i] = v;
                }
            }
            Value::Int32(v) => {
                if let Some(i) = reg("input_int_register_") {
                    g.ints[i] = v;
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cycles run back to back (the twin catching up with the wall clock) do not trip the
    /// watchdog on their own; a client silent for the watchdog's wall-clock period does.
    #[test]
    fn the_watchdog_needs_its_cycles_and_its_wall_clock_period() {
        let cfg = Config::profile("quick").unwrap();
        let log: Log = std::sync::Arc::new(|_| {});
        let c = TwinController::new(&cfg, Effects::none(), 0, log).unwrap();
        let (q, _) = c.joint_state();
        let p = ServoProgram::default();
        for (j, v) in q.iter().enumerate() {
            c.input(
                &format!("input_double_register_{}", p.target_register + j),
                Value::Double(*v),
            );
        }
        c.run_program(p);
        assert!(c.program_running());
        let t0 = std::time::Instant::now();
        for _ in 0..3 * p.watchdog_cycles {
            c.tick();
        }
        // These cycles took far less than 50 ms of wall-clock time on any machine this runs
        // on; when they did not, the watchdog may rightly have tripped.
        if t0.elapsed() < std::time::Duration::from_millis(40) {
            assert!(c.program_running(), "{:?}", c.halts());
        }
        std::thread::sleep(std::time::Duration::from_millis(60));
        c.tick();
        assert!(!c.program_running());
        assert!(c.halts()[0].reason.contains("watchdog"), "{:?}", c.halts());
    }
}
