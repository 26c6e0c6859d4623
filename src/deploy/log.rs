//! The deployment's MCAP log (opens in Foxglove): robot state, o^D, the action and target, the
//! stage head's belief, the box pose (a `foxglove.PoseInFrame` in the task frame) and every
//! safety event with its reason. Written whole at the end of the run (atomic), also when an
//! episode ended on a lost connection.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde_json::json;

use crate::hardware::HardwareState;
use crate::record::foxglove::{pose_in_frame, pose_in_frame_schema};
use crate::record::{McapLog, RecordError};
use crate::rtde::UrStatus;

pub struct DeployLog {
    mcap: McapLog,
    episode: usize,
}

fn object_schema() -> serde_json::Value {
    json!({"type": "object"})
}

pub const TOPICS: [&str; 5] = [
    "/robot/state",
    "/deploy/observation",
    "/deploy/action",
    "/deploy/events",
    "/box/pose",
];

impl DeployLog {
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        Ok(DeployLog {
            mcap: McapLog::create(path)?,
            episode: 0,
        })
    }

    pub fn set_episode(&mut self, k: usize) {
        self.episode = k;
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
            json!({"t": t, "episode": e, "o": obs, "box_pose_age": pose_age}),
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
    }

    pub fn finish(self) -> Result<PathBuf, RecordError> {
        self.mcap.finish()
    }
}
