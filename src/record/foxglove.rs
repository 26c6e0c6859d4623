//! Foxglove message schemas (JSON Schema) and builders, so a recording opens in Foxglove's 3D
//! panel: `foxglove.SceneUpdate` for the link shapes, table and box, `foxglove.PoseInFrame` for
//! the box pose.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

use super::stamp;

fn time_schema() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}})
}
fn vec3_schema() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}
fn pose_schema() -> Value {
    json!({"type": "object", "properties": {
        "position": vec3_schema(),
        "orientation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}
    }})
}
fn color_schema() -> Value {
    json!({"type": "object", "properties": {"r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}})
}

pub fn pose_in_frame_schema() -> Value {
    json!({"title": "foxglove.PoseInFrame", "type": "object", "properties": {
        "timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema()}})
}

pub fn scene_update_schema() -> Value {
    let prim = |extra: Value| {
        let mut p = json!({"pose": pose_schema(), "size": vec3_schema(), "color": color_schema()});
        if let (Some(o), Some(e)) = (p.as_object_mut(), extra.as_object()) {
            o.extend(e.clone());
        }
        json!({"type": "object", "properties": p})
    };
    json!({"title": "foxglove.SceneUpdate", "type": "object", "properties": {
        "deletions": {"type": "array", "items": {"type": "object"}},
        "entities": {"type": "array", "items": {"type": "object", "properties": {
            "timestamp": time_schema(), "frame_id": {"type": "string"}, "id": {"type": "string"},
            "lifetime": time_schema(), "frame_locked": {"type": "boolean"},
            "metadata": {"type": "array", "items": {"type": "object"}},
            "arrows": {"type": "array", "items": {"type": "object"}},
            "cubes": {"type": "array", "items": prim(json!({}))},
            "spheres": {"type": "array", "items": prim(json!({}))},
            "cylinders": {"type": "array", "items": prim(json!({"bottom_scale": {"type": "number"}, "top_scale": {"type": "number"}}))},
            "lines": {"type": "array", "items": {"type": "object"}},
            "triangles": {"type": "array", "items": {"type": "object"}},
            "texts": {"type": "array", "items": {"type": "object"}},
            "models": {"type": "array", "items": {"type": "object"}}
        }}}
    }})
}

pub fn pose_json(p: &Isometry3<f64>) -> Value {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    json!({"position": {"x": t.x, "y": t.y, "z": t.z}, "orientation": {"x": q.x, "y": q.y, "z": q.z, "w": q.w}})
}

pub fn pose_in_frame(t: f64, frame: &str, p: &Isometry3<f64>) -> Value {
    json!({"timestamp": stamp(t), "frame_id": frame, "pose": pose_json(p)})
}

/// RGBA in 0..1.
pub type Rgba = [f64; 4];

fn color(c: Rgba) -> Value {
    json!({"r": c[0], "g": c[1], "b": c[2], "a": c[3]})
}

/// Accumulates the primitives of one scene entity.
#[derive(Default)]
pub struct Entity {
    cubes: Vec<Value>,
    spheres: Vec<Value>,
    cylinders: Vec<Value>,
}

impl Entity {
    pub fn cube(&mut self, pose: &Isometry3<f64>, size: [f64; 3], c: Rgba) {
        self.cubes.push(json!({"pose": pose_json(pose), "size": {"x": size[0], "y": size[1], "z": size[2]}, "color": color(c)}));
    }
    pub fn sphere(&mut self, pose: &Isometry3<f64>, radius: f64, c: Rgba) {
        let d = 2.0 * radius;
        self.spheres.push(
            json!({"pose": pose_json(pose), "size": {"x": d, "y": d, "z": d}, "color": color(c)}),
        );
    }
    /// A cylinder along the pose's z axis.
    pub fn cylinder(&mut self, pose: &Isometry3<f64>, radius: f64, length: f64, c: Rgba) {
        let d = 2.0 * radius;
        self.cylinders.push(json!({"pose": pose_json(pose), "size": {"x": d, "y": d, "z": length}, "bottom_scale": 1.0, "top_scale": 1.0, "color": color(c)}));
    }
    /// A capsule along the pose's z axis: a cylinder and two spheres.
    pub fn capsule(&mut self, pose: &Isometry3<f64>, radius: f64, length: f64, c: Rgba) {
        self.cylinder(pose, radius, length, c);
        for s in [-0.5, 0.5] {
            let end = pose
                * Isometry3::from_parts(
                    nalgebra::Translation3::from(Vector3::new(0.0, 0.0, s * length)),
                    UnitQuaternion::identity(),
                );
            self.sphere(&end, radius, c);
        }
    }

    pub fn into_json(self, t: f64, frame: &str, id: &str) -> Value {
        json!({"timestamp": stamp(t), "frame_id": frame, "id": id, "lifetime": {"sec": 0, "nsec": 0},
               "frame_locked": false, "metadata": [], "arrows": [], "cubes": self.cubes, "spheres": self.spheres,
               "cylinders": self.cylinders, "lines": [], "triangles": [], "texts": [], "models": []})
    }
}

pub fn scene_update(entities: Vec<Value>) -> Value {
    json!({"deletions": [], "entities": entities})
}
