//! The deployment's MCAP log (opens in Foxglove): robot state, o^D, the action and target, the
//! stage head's belief, the box pose (a `foxglove.PoseInFrame` in the task frame), a 3D scene of
//! the measured arm, the table and the tracked box (`foxglove.SceneUpdate`, world frame) and every
//! safety event with its reason. Written whole at the end of the run (atomic), also when an
//! episode ended on a lost connection.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde_json::json;

use crate::config::Config;
use crate::hardware::HardwareState;
use crate::record::foxglove::{pose_in_frame, pose_in_frame_schema, scene_update_schema};
use crate::record::{McapLog, RecordError};
use crate::robot::RobotModel;
use crate::rtde::UrStatus;
use crate::sim::{mount_pose, scene_update, table_pose, SceneView};
use crate::task::TaskGeometry;

/// The fixed parts of the 3D scene: the arm's model and mount, the table, the task frame.
pub struct DeployScene {
    model: RobotModel,
    mount: Isometry3<f64>,
    table: (Isometry3<f64>, [f64; 3]),
    task: Isometry3<f64>,
    task_origin_xy: [f64; 2],
}

impl DeployScene {
    /// The cell as the config describes it (the robot's mount, the table, the task frame).
    pub fn new(cfg: &Config) -> Self {
        let model = RobotModel::builtin(cfg.robot.model);
        let task = TaskGeometry::new(cfg, &model).task;
        DeployScene {
            mount: mount_pose(cfg),
            table: (table_pose(cfg), cfg.scene.table_size),
            task,
            task_origin_xy: cfg.scene.task_origin_xy,
            model,
        }
    }
}

pub struct DeployLog {
    mcap: McapLog,
    episode: usize,
    scene: DeployScene,
    box_size: [f64; 3],
}

fn object_schema() -> serde_json::Value {
    json!({"type": "object"})
}

pub const TOPICS: [&str; 6] = [
    "/robot/state",
    "/deploy/observation",
    "/deploy/action",
    "/deploy/events",
    "/box/pose",
    "/deploy/scene",
];

impl DeployLog {
    pub fn create(path: &Path, scene: DeployScene) -> Result<Self, RecordError> {
        Ok(DeployLog {
            mcap: McapLog::create(path)?,
            episode: 0,
            scene,
            box_size: [0.0; 3],
        })
    }

    /// Start episode `k` with its measured box (logged as an `episode` event).
    pub fn start_episode(&mut self, k: usize, t: f64, box_size: [f64; 3]) {
        self.episode = k;
        self.box_size = box_size;
        let v = json!({"t": t, "episode": k, "event": "episode", "reason": "episode start",
                       "box_size": box_size});
        self.put("/deploy/events", "calm.Event", &object_schema(), t, v);
    }

    fn put(
        &mut self,
        topic: &str,
        schema: &str,
        s: &serde_json::Value,
        t: f64,
        v: serde_json::Value,
    ) {
        // A log write that fails must not stop the arm's loop; it is reported at finish.
        if let Ok(ch) = self.mcap.channel(topic, schema, s) {
            let _ = self.mcap.write(ch, t, &v);
        }
    }

    /// A safety or episode event.
    pub fn event(&mut self, t: f64, key: &str, reason: &str) {
        let v = json!({"t": t, "episode": self.episode, "event": key, "reason": reason});
        self.put("/deploy/events", "calm.Event", &object_schema(), t, v);
    }

    #[allow(clippy::too_many_arguments)]
    pub fn policy_step(
        &mut self,
        t: f64,
        st: &HardwareState,
        status: &UrStatus,
        obs: &[f32],
        action: &[f64; 6],
        stage_logits: &[f32; 3],
        box_pose: &Isometry3<f64>,
        pose_age: f64,
        box_bottom: f64,
    ) {
        let e = self.episode;
        let s = object_schema();
        self.put(
            "/robot/state",
            "calm.RobotState",
            &s,
            t,
            json!({"t": t, "episode": e, "q": st.q, "qd": st.qd, "current": st.current,
                   "target_q": status.target_q, "robot_mode": status.robot_mode,
                   "safety_mode": status.safety_mode, "runtime_state": status.runtime_state,
                   "tcp_pose": status.tcp_pose}),
        );
        self.put(
            "/deploy/observation",
            "calm.Observation",
            &s,
            t,
            json!({"t": t, "episode": e, "o": obs, "box_pose_age": pose_age,
                   "box_bottom": box_bottom}),
        );
        let stage = (0..3)
            .max_by(|a, b| stage_logits[*a].total_cmp(&stage_logits[*b]))
            .unwrap_or(0);
        let stage = ["reposition", "grasp", "lift"][stage];
        self.put(
            "/deploy/action",
            "calm.Action",
            &s,
            t,
            json!({"t": t, "episode": e, "action": action, "stage_logits": stage_logits,
                   "stage": stage}),
        );
        self.put(
            "/box/pose",
            "foxglove.PoseInFrame",
            &pose_in_frame_schema(),
            t,
            pose_in_frame(t, "task", box_pose),
        );
        let arm = self.scene.model.collider_poses(&self.scene.mount, &st.q);
        let scene = scene_update(
            t,
            &SceneView {
                arm: &arm,
                table: self.scene.table,
                box_pose: self.scene.task * box_pose,
                box_size: self.box_size,
                task_origin_xy: self.scene.task_origin_xy,
            },
        );
        self.put(
            "/deploy/scene",
            "foxglove.SceneUpdate",
            &scene_update_schema(),
            t,
            scene,
        );
    }

    pub fn finish(self) -> Result<PathBuf, RecordError> {
        self.mcap.finish()
    }
}

/// One policy step read back from a deploy log.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedStep {
    /// Controller time (s).
    pub t: f64,
    pub q: [f64; 6],
    /// Measured motor current (A).
    pub current: [f64; 6],
    pub target_q: [f64; 6],
    /// The action sent (clipped policy output).
    pub action: [f64; 6],
    pub stage_logits: [f64; 3],
    /// The box's lowest corner above the table (m).
    pub box_bottom: f64,
}

/// A logged event (safety stop, success, timeout, episode start).
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedEvent {
    pub t: f64,
    pub key: String,
    pub reason: String,
}

/// One episode of a deploy log.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedEpisode {
    pub index: usize,
    pub box_size: [f64; 3],
    pub steps: Vec<LoggedStep>,
    pub events: Vec<LoggedEvent>,
}

#[derive(serde::Deserialize)]
struct StateMsg {
    t: f64,
    episode: usize,
    q: [f64; 6],
    current: [f64; 6],
    target_q: [f64; 6],
}

#[derive(serde::Deserialize)]
struct ObsMsg {
    episode: usize,
    #[serde(default)]
    box_bottom: Option<f64>,
}

#[derive(serde::Deserialize)]
struct ActionMsg {
    episode: usize,
    action: [f64; 6],
    stage_logits: [f64; 3],
}

#[derive(serde::Deserialize)]
struct EventMsg {
    t: f64,
    episode: usize,
    event: String,
    reason: String,
    #[serde(default)]
    box_size: Option<[f64; 3]>,
}

/// Read a deploy log back, episode by episode (the steps in the order they were written).
pub fn read_log(path: &Path) -> Result<Vec<LoggedEpisode>, RecordError> {
    let msgs = crate::record::read_messages(
        path,
        Some(&[
            "/robot/state",
            "/deploy/observation",
            "/deploy/action",
            "/deploy/events",
        ]),
    )?;
    let bad = |topic: &str, e: serde_json::Error| RecordError::BadMessage {
        path: path.display().to_string(),
        topic: topic.to_string(),
        source: e,
    };
    let mut eps: Vec<LoggedEpisode> = vec![];
    fn episode(eps: &mut Vec<LoggedEpisode>, k: usize) -> &mut LoggedEpisode {
        if let Some(i) = eps.iter().position(|e| e.index == k) {
            return &mut eps[i];
        }
        eps.push(LoggedEpisode {
            index: k,
            box_size: [0.0; 3],
            steps: vec![],
            events: vec![],
        });
        eps.last_mut().expect("just pushed")
    }
    for m in msgs {
        let topic = m.topic.as_str();
        match topic {
            "/robot/state" => {
                let s: StateMsg = serde_json::from_value(m.data).map_err(|e| bad(topic, e))?;
                episode(&mut eps, s.episode).steps.push(LoggedStep {
                    t: s.t,
                    q: s.q,
                    current: s.current,
                    target_q: s.target_q,
                    action: [0.0; 6],
                    stage_logits: [0.0; 3],
                    box_bottom: f64::NAN,
                });
            }
            "/deploy/observation" => {
                let o: ObsMsg = serde_json::from_value(m.data).map_err(|e| bad(topic, e))?;
                if let Some(s) = episode(&mut eps, o.episode).steps.last_mut() {
                    s.box_bottom = o.box_bottom.unwrap_or(f64::NAN);
                }
            }
            "/deploy/action" => {
                let a: ActionMsg = serde_json::from_value(m.data).map_err(|e| bad(topic, e))?;
                if let Some(s) = episode(&mut eps, a.episode).steps.last_mut() {
                    s.action = a.action;
                    s.stage_logits = a.stage_logits;
                }
            }
            _ => {
                let ev: EventMsg = serde_json::from_value(m.data).map_err(|e| bad(topic, e))?;
                let e = episode(&mut eps, ev.episode);
                if let Some(b) = ev.box_size {
                    e.box_size = b;
                }
                e.events.push(LoggedEvent {
                    t: ev.t,
                    key: ev.event,
                    reason: ev.reason,
                });
            }
        }
    }
    eps.sort_by_key(|e| e.index);
    Ok(eps)
}
