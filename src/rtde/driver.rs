//! The UR driver behind the `Hardware` trait: RTDE outputs at 500 Hz, the joint target written
//! to six input double registers with a watchdog counter in an input int register, and calm's
//! `servoj` program (`script.rs`) sent to the script port, which follows the registers and
//! stops the arm when the watchdog stalls. The newest output package wins.

use std::io::Write;
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use super::client::RtdeClient;
use super::recipe::Recipe;
use super::script::{servo_program, ServoProgram};
use super::types::Value;
use super::RtdeError;
use crate::hardware::{CheckedCommand, Hardware, HardwareError, HardwareState};
use crate::robot::Joints;

/// The output recipe the driver asks for.
pub const OUTPUTS: [&str; 9] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "actual_current",
    "target_q",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "actual_TCP_pose",
];

/// How to reach and drive the controller.
#[derive(Debug, Clone)]
pub struct DriverConfig {
    pub rtde: SocketAddr,
    pub script: SocketAddr,
    /// Output frequency (Hz; 500 on e-series).
    pub frequency: f64,
    /// Longest wait for an output package before the read is a failure.
    pub read_timeout: Duration,
    pub connect_timeout: Duration,
    pub program: ServoProgram,
    /// Send the control program (false: watch only — `deploy --dry-run`).
    pub send_program: bool,
}

/// The robot's state besides what `Hardware` returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrStatus {
    pub timestamp: f64,
    pub target_q: Joints,
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub runtime_state: u32,
    pub tcp_pose: [f64; 6],
    /// Output packages dropped for a newer one since the previous read.
    pub skipped: usize,
}

pub struct UrDriver {
    client: RtdeClient,
    inputs: Recipe,
    watchdog: i32,
    cfg: DriverConfig,
    state: HardwareState,
    status: UrStatus,
}

fn vec6(v: &Value, what: &str) -> Result<Joints, RtdeError> {
    v.as_vec6()
        .ok_or_else(|| RtdeError::Protocol(format!("{what} is not a VECTOR6D")))
}

impl UrDriver {
    /// Connect, negotiate, set up the recipes, start the stream, read the first state and (if
    /// configured) send the control program with the target at the current position.
    pub fn connect(cfg: DriverConfig) -> Result<Self, RtdeError> {
        let mut client = RtdeClient::connect(cfg.rtde, cfg.connect_timeout)?;
        client.negotiate()?;
        client.controller_version()?;
        client.setup_outputs(&OUTPUTS, cfg.frequency)?;
        let p = &cfg.program;
        let names: Vec<String> = (0..6)
            .map(|k| format!("input_double_register_{}", p.target_register + k))
            .chain([format!("input_int_register_{}", p.watchdog_register)])
            .collect();
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let inputs = client.setup_inputs(&refs)?;
        client.start()?;
        let mut d = UrDriver {
            client,
            inputs,
            watchdog: 0,
            state: HardwareState {
                time: 0.0,
                q: [0.0; 6],
                qd: [0.0; 6],
                current: [0.0; 6],
            },
            status: UrStatus {
                timestamp: 0.0,
                target_q: [0.0; 6],
                robot_mode: 0,
                safety_mode: 0,
                runtime_state: 0,
                tcp_pose: [0.0; 6],
                skipped: 0,
            },
            cfg,
        };
        d.read()?;
        // The target starts where the controller holds the arm (its target, not the measured
        // position, which sags under gravity), before any program follows it.
        let q = d.status.target_q;
        d.write(&q)?;
        // The program reads the registers as soon as it starts; RTDE inputs and the script
        // travel on different connections, so let the target settle in the registers first
        // (20 ms of writes), or the program could start from a stale target.
        for _ in 0..10 {
            d.write(&q)?;
            d.read()?;
        }
        if d.cfg.send_program {
            d.send_program()?;
        }
        Ok(d)
    }

    fn send_program(&mut self) -> Result<(), RtdeError> {
        let text = servo_program(&self.cfg.program);
        let mut s = TcpStream::connect_timeout(&self.cfg.script, self.cfg.connect_timeout)?;
        s.write_all(text.as_bytes())?;
        s.flush()?;
        Ok(())
    }

    /// Write the joint target and advance the watchdog.
    fn write(&mut self, q: &Joints) -> Result<(), RtdeError> {
        self.watchdog = self.watchdog.wrapping_add(1);
        let mut v: Vec<Value> = q.iter().map(|x| Value::Double(*x)).collect();
        v.push(Value::Int32(self.watchdog));
        self.client.send_inputs(&self.inputs, &v)
    }

    /// The newest output package.
    fn read(&mut self) -> Result<(), RtdeError> {
        let f = self.client.recv_newest(self.cfg.read_timeout)?;
        let v = &f.values;
        let time = v[0]
            .as_f64()
            .ok_or_else(|| RtdeError::Protocol("timestamp".into()))?;
        self.state = HardwareState {
            time,
            q: vec6(&v[1], "actual_q")?,
            qd: vec6(&v[2], "actual_qd")?,
            current: vec6(&v[3], "actual_current")?,
        };
        self.status = UrStatus {
            timestamp: time,
            target_q: vec6(&v[4], "target_q")?,
            robot_mode: v[5].as_i32().unwrap_or(-1),
            safety_mode: v[6].as_i32().unwrap_or(-1),
            runtime_state: v[7].as_f64().unwrap_or(-1.0) as u32,
            tcp_pose: vec6(&v[8], "actual_TCP_pose")?,
            skipped: f.skipped,
        };
        let finite = self
            .state
            .q
            .iter()
            .chain(&self.state.qd)
            .chain(&self.state.current)
            .all(|x| x.is_finite());
        if !finite || !time.is_finite() {
            return Err(RtdeError::Protocol(
                "the controller sent a non-finite joint state".into(),
            ));
        }
        Ok(())
    }

    /// The state of the last package read.
    pub fn state(&self) -> &HardwareState {
        &self.state
    }
    pub fn status(&self) -> &UrStatus {
        &self.status
    }

    /// Keep the watchdog alive without moving (the target stays the last one written).
    pub fn watch(&mut self) -> Result<HardwareState, RtdeError> {
        let q = self.status.target_q;
        self.write(&q)?;
        self.read()?;
        Ok(self.state)
    }

    /// Stop writing (the program's watchdog then stops the arm) and close.
    pub fn close(self) {
        self.client.close();
    }
}

impl Hardware for UrDriver {
    fn name(&self) -> &str {
        "ur-rtde"
    }
    fn period(&self) -> f64 {
        1.0 / self.cfg.frequency
    }
    fn apply(&mut self, cmd: &CheckedCommand) -> Result<HardwareState, HardwareError> {
        let io = |e: RtdeError| HardwareError::Failure(e.to_string());
        self.write(&cmd.q).map_err(io)?;
        self.read().map_err(io)?;
        Ok(self.state)
    }
}
