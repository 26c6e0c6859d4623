//! Writes simulator episodes to MCAP: joint states and commands at 120 Hz, actions, box pose,
//! contacts and a Foxglove 3D scene at 30 Hz. Topics are documented in the README.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde_json::json;

use super::env::Env;
use crate::record::foxglove::{self, Entity};
use crate::record::{ChannelId, McapLog, RecordError};
use crate::robot::Shape;

/// Every topic a simulator recording has, with its schema name.
pub const SIM_TOPICS: [(&str, &str); 8] = [
    ("/sim/episode", "calm.Episode"),
    ("/cmd/joint_target", "calm.JointCommand"),
    ("/sim/joint_state", "calm.JointState"),
    ("/sim/action", "calm.Action"),
    ("/sim/box_pose", "foxglove.PoseInFrame"),
    ("/sim/box_velocity", "calm.BoxVelocity"),
    ("/sim/contacts", "calm.BoxContacts"),
    ("/sim/scene", "foxglove.SceneUpdate"),
];

fn vec_schema(n: usize) -> serde_json::Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n})
}

fn schema_for(name: &str) -> serde_json::Value {
    let j6 = vec_schema(6);
    let v3 = vec_schema(3);
    let force = json!({"type": "object", "properties": {"normal": v3, "friction": v3, "points": {"type": "integer"}}});
    match name {
        "foxglove.PoseInFrame" => foxglove::pose_in_frame_schema(),
        "foxglove.SceneUpdate" => foxglove::scene_update_schema(),
        "calm.Episode" => {
            json!({"type": "object", "title": name, "properties": {"t": {"type": "number"}, "episode": {"type": "integer"}, "params": {"type": "object"}}})
        }
        "calm.JointCommand" => {
            json!({"type": "object", "title": name, "properties": {"t": {"type": "number"}, "episode": {"type": "integer"}, "q": j6, "qd": j6}})
        }
        "calm.JointState" => {
            json!({"type": "object", "title": name, "properties": {"t": {"type": "number"}, "episode": {"type": "integer"}, "q": j6, "qd": j6, "tau": j6}})
        }
        "calm.Action" => {
            json!({"type": "object", "title": name, "properties": {"t": {"type": "number"}, "episode": {"type": "integer"}, "action": j6, "executed": j6}})
        }
        "calm.BoxVelocity" => {
            json!({"type": "object", "title": name, "properties": {"t": {"type": "number"}, "episode": {"type": "integer"}, "linear": v3, "angular": v3}})
        }
        "calm.BoxContacts" => {
            json!({"type": "object", "title": name, "properties": {"t": {"type": "number"}, "episode": {"type": "integer"},
            "frame": {"type": "string"}, "wrist3": force, "upper_arm": force, "other_links": force, "table": force, "robot_table": {"type": "boolean"}}})
        }
        _ => json!({"type": "object"}),
    }
}

const ARM: foxglove::Rgba = [0.55, 0.65, 0.75, 1.0];
const REGION: foxglove::Rgba = [0.95, 0.55, 0.15, 1.0];
const TABLE: foxglove::Rgba = [0.45, 0.35, 0.25, 1.0];
const BOX: foxglove::Rgba = [0.8, 0.65, 0.4, 1.0];

/// An MCAP recording of simulator episodes. Episodes follow each other on one time line.
pub struct SimRecorder {
    log: McapLog,
    ch: [ChannelId; 8],
    offset: f64,
    episode: u64,
}

impl SimRecorder {
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let mut log = McapLog::create(path)?;
        let mut ch = [0; 8];
        for (i, (topic, schema)) in SIM_TOPICS.iter().enumerate() {
            ch[i] = log.channel(topic, schema, &schema_for(schema))?;
        }
        Ok(SimRecorder {
            log,
            ch,
            offset: 0.0,
            episode: 0,
        })
    }

    /// Mark the start of an episode (call after `Env::reset`).
    pub fn begin_episode(&mut self, env: &Env, episode: u64) -> Result<(), RecordError> {
        self.episode = episode;
        let t = self.offset + env.world().time();
        self.log.write(
            self.ch[0],
            t,
            &json!({"t": t, "episode": episode, "params": env.world().params()}),
        )?;
        self.write_policy_rate(env, &[0.0; 6])
    }

    /// Record the policy step just taken: its physics samples and the 30 Hz topics.
    pub fn record_step(&mut self, env: &Env, action: &[f64; 6]) -> Result<(), RecordError> {
        let e = self.episode;
        for s in env.physics_samples() {
            let t = self.offset + s.time;
            self.log.write(
                self.ch[1],
                t,
                &json!({"t": t, "episode": e, "q": s.target_q, "qd": s.target_qd}),
            )?;
            self.log.write(
                self.ch[2],
                t,
                &json!({"t": t, "episode": e, "q": s.q, "qd": s.qd, "tau": s.tau}),
            )?;
        }
        self.write_policy_rate(env, action)
    }

    fn write_policy_rate(&mut self, env: &Env, action: &[f64; 6]) -> Result<(), RecordError> {
        let w = env.world();
        let t = self.offset + w.time();
        let e = self.episode;
        let st = env.state();
        self.log.write(
            self.ch[3],
            t,
            &json!({"t": t, "episode": e, "action": action, "executed": st.executed_action}),
        )?;
        self.log.write(
            self.ch[4],
            t,
            &foxglove::pose_in_frame(t, "world", &st.box_pose),
        )?;
        self.log.write(self.ch[5], t, &json!({"t": t, "episode": e, "linear": st.box_linvel.as_slice(), "angular": st.box_angvel.as_slice()}))?;
        let c = &st.contacts;
        let f = |x: &super::ContactForce| json!({"normal": x.normal.as_slice(), "friction": x.friction.as_slice(), "points": x.points});
        self.log.write(self.ch[6], t, &json!({"t": t, "episode": e, "frame": "box", "wrist3": f(&c.wrist3), "upper_arm": f(&c.upper_arm),
            "other_links": f(&c.other_links), "table": f(&c.table), "robot_table": c.robot_table}))?;
        self.log.write(self.ch[7], t, &scene(env, t))?;
        Ok(())
    }

    /// Close the episode on the shared time line (1 s gap before the next one).
    pub fn end_episode(&mut self, env: &Env) {
        self.offset += env.world().time() + 1.0;
    }

    pub fn finish(self) -> Result<std::path::PathBuf, RecordError> {
        self.log.finish()
    }
}

/// What a Foxglove 3D scene shows, in the world frame.
pub struct SceneView<'a> {
    /// Arm collision shapes with their world poses.
    pub arm: &'a [(String, Shape, Isometry3<f64>)],
    /// Table slab centre and full extent (m).
    pub table: (Isometry3<f64>, [f64; 3]),
    /// Box centre and edge lengths (m).
    pub box_pose: Isometry3<f64>,
    pub box_size: [f64; 3],
    /// Task frame origin (drawn as a small disc on the table top).
    pub task_origin_xy: [f64; 2],
}

/// A `foxglove.SceneUpdate` at `t`: the arm (designated grasp regions highlighted), table, box
/// and task origin.
pub fn scene_update(t: f64, v: &SceneView) -> serde_json::Value {
    let mut robot = Entity::default();
    for (name, shape, pose) in v.arm {
        let designated = name.starts_with("upper_arm") || name.starts_with("wrist_3");
        let c = if designated { REGION } else { ARM };
        match *shape {
            Shape::Cylinder { radius, length } => robot.cylinder(pose, radius, length, c),
            Shape::Capsule { radius, length } => robot.capsule(pose, radius, length, c),
            Shape::Sphere { radius } => robot.sphere(pose, radius, c),
            Shape::Box { size } => robot.cube(pose, size, c),
        }
    }
    let mut table = Entity::default();
    table.cube(&v.table.0, v.table.1, TABLE);
    let mut bx = Entity::default();
    bx.cube(&v.box_pose, v.box_size, BOX);
    let mut task = Entity::default();
    let origin = Isometry3::from_parts(
        Translation3::new(v.task_origin_xy[0], v.task_origin_xy[1], 0.001),
        UnitQuaternion::identity(),
    );
    task.cylinder(&origin, 0.02, 0.002, [0.2, 0.8, 0.3, 0.8]);
    foxglove::scene_update(vec![
        robot.into_json(t, "world", "robot"),
        table.into_json(t, "world", "table"),
        bx.into_json(t, "world", "box"),
        task.into_json(t, "world", "task_origin"),
    ])
}

/// The simulator's scene now.
fn scene(env: &Env, t: f64) -> serde_json::Value {
    let w = env.world();
    let arm = w.arm_shapes();
    let (tpose, he) = w.table();
    scene_update(
        t,
        &SceneView {
            arm: &arm,
            table: (tpose, [2.0 * he.x, 2.0 * he.y, 2.0 * he.z]),
            box_pose: w.box_pose(),
            box_size: w.params().box_size,
            task_origin_xy: env.config().scene.task_origin_xy,
        },
    )
}
