//! The paired recording format: the identical commanded q, q̇ stream, what the nominal simulator
//! did with it (q, q̇, τ^sim) and what the hardware did (q, q̇, motor current), at 120 Hz.
//!
//! Topics: `/paired/info` (calm.PairedInfo, once), `/cmd/joint_target` (calm.JointCommand),
//! `/sim/joint_state` (calm.JointState), and `/twin/joint_state` or `/robot/joint_state`
//! (calm.HardwareState) for the hardware side.

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::json;

use super::{read_messages, ChannelId, McapLog, RecordError};

/// What a paired recording says about itself.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PairedInfo {
    pub model: String,
    /// "twin" or "robot".
    pub hardware: String,
    pub rate_hz: f64,
    /// Drive gains (N·m/A) the nominal prediction τ^sim / k_drive uses.
    pub k_drive: [f64; 6],
    /// Effects file text of the twin (empty for a real robot). A diagnosis must not read it.
    pub effects_toml: String,
    pub seed: u64,
    pub source: String,
    /// What commanded the arm: "random" (waypoints), "task" (routed teachers), "robot" (an
    /// imported real recording); empty in recordings that predate it.
    #[serde(default)]
    pub excitation: String,
}

/// One synchronized sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PairedSample {
    pub t: f64,
    pub cmd_q: [f64; 6],
    pub cmd_qd: [f64; 6],
    pub sim_q: [f64; 6],
    pub sim_qd: [f64; 6],
    pub sim_tau: [f64; 6],
    pub hw_q: [f64; 6],
    pub hw_qd: [f64; 6],
    pub hw_current: [f64; 6],
}

pub struct PairedWriter {
    log: McapLog,
    ch: [ChannelId; 3],
    side: String,
}

fn j6() -> serde_json::Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6})
}

impl PairedWriter {
    pub fn create(path: &Path, info: &PairedInfo) -> Result<Self, RecordError> {
        let mut log = McapLog::create(path)?;
        let info_ch = log.channel(
            "/paired/info",
            "calm.PairedInfo",
            &json!({"type": "object", "title": "calm.PairedInfo"}),
        )?;
        log.write(info_ch, 0.0, info)?;
        let side = if info.hardware == "twin" {
            "twin"
        } else {
            "robot"
        };
        let c = log.channel("/cmd/joint_target", "calm.JointCommand", &json!({"type": "object", "title": "calm.JointCommand", "properties": {"t": {"type": "number"}, "q": j6(), "qd": j6()}}))?;
        let s = log.channel("/sim/joint_state", "calm.JointState", &json!({"type": "object", "title": "calm.JointState", "properties": {"t": {"type": "number"}, "q": j6(), "qd": j6(), "tau": j6()}}))?;
        let h = log.channel(&format!("/{side}/joint_state"), "calm.HardwareState", &json!({"type": "object", "title": "calm.HardwareState", "properties": {"t": {"type": "number"}, "q": j6(), "qd": j6(), "current": j6()}}))?;
        Ok(PairedWriter {
            log,
            ch: [c, s, h],
            side: side.to_string(),
        })
    }

    pub fn side(&self) -> &str {
        &self.side
    }

    pub fn write(&mut self, s: &PairedSample) -> Result<(), RecordError> {
        self.log.write(
            self.ch[0],
            s.t,
            &json!({"t": s.t, "q": s.cmd_q, "qd": s.cmd_qd}),
        )?;
        self.log.write(
            self.ch[1],
            s.t,
            &json!({"t": s.t, "q": s.sim_q, "qd": s.sim_qd, "tau": s.sim_tau}),
        )?;
        self.log.write(
            self.ch[2],
            s.t,
            &json!({"t": s.t, "q": s.hw_q, "qd": s.hw_qd, "current": s.hw_current}),
        )
    }

    pub fn finish(self) -> Result<std::path::PathBuf, RecordError> {
        self.log.finish()
    }
}

/// A paired recording loaded into memory.
#[derive(Debug, Clone)]
pub struct PairedRecording {
    pub info: PairedInfo,
    pub samples: Vec<PairedSample>,
}

fn arr6(
    v: &serde_json::Value,
    path: &str,
    topic: &str,
    field: &str,
) -> Result<[f64; 6], RecordError> {
    let a = v[field]
        .as_array()
        .filter(|a| a.len() == 6)
        .ok_or_else(|| RecordError::BadField {
            path: path.into(),
            topic: topic.into(),
            message: format!("field '{field}' is not 6 numbers"),
        })?;
    let mut out = [0.0; 6];
    for (i, x) in a.iter().enumerate() {
        out[i] = x.as_f64().ok_or_else(|| RecordError::BadField {
            path: path.into(),
            topic: topic.into(),
            message: format!("{field}[{i}] is not a number"),
        })?;
    }
    Ok(out)
}

impl PairedRecording {
    pub fn load(path: &Path) -> Result<Self, RecordError> {
        let p = path.display().to_string();
        let msgs = read_messages(path, None)?;
        let info_msg = msgs
            .iter()
            .find(|m| m.topic == "/paired/info")
            .ok_or_else(|| RecordError::Content {
                path: p.clone(),
                message: "no /paired/info: not a paired recording".into(),
            })?;
        let info: PairedInfo =
            serde_json::from_value(info_msg.data.clone()).map_err(|e| RecordError::BadMessage {
                path: p.clone(),
                topic: "/paired/info".into(),
                source: e,
            })?;
        let hw_topic = if info.hardware == "twin" {
            "/twin/joint_state"
        } else {
            "/robot/joint_state"
        };
        let pick = |topic: &str| msgs.iter().filter(|m| m.topic == topic).collect::<Vec<_>>();
        let cmd = pick("/cmd/joint_target");
        let sim = pick("/sim/joint_state");
        let hw = pick(hw_topic);
        if cmd.len() != sim.len() || cmd.len() != hw.len() {
            return Err(RecordError::Content {
                path: p,
                message: format!(
                    "topic lengths differ: cmd {}, sim {}, hardware {}",
                    cmd.len(),
                    sim.len(),
                    hw.len()
                ),
            });
        }
        let mut samples = Vec::with_capacity(cmd.len());
        for k in 0..cmd.len() {
            let (c, s, h) = (&cmd[k].data, &sim[k].data, &hw[k].data);
            samples.push(PairedSample {
                t: c["t"].as_f64().unwrap_or(0.0),
                cmd_q: arr6(c, &p, "/cmd/joint_target", "q")?,
                cmd_qd: arr6(c, &p, "/cmd/joint_target", "qd")?,
                sim_q: arr6(s, &p, "/sim/joint_state", "q")?,
                sim_qd: arr6(s, &p, "/sim/joint_state", "qd")?,
                sim_tau: arr6(s, &p, "/sim/joint_state", "tau")?,
                hw_q: arr6(h, &p, hw_topic, "q")?,
                hw_qd: arr6(h, &p, hw_topic, "qd")?,
                hw_current: arr6(h, &p, hw_topic, "current")?,
            });
        }
        Ok(PairedRecording { info, samples })
    }

    pub fn duration(&self) -> f64 {
        self.samples.len() as f64 / self.info.rate_hz
    }
}
