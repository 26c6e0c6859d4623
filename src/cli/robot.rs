//! `calm robot info|fk|ik|dynamics`.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde_json::{json, Map, Value};

use super::args::parse_vec;
use super::error::{CalmError, Result};
use crate::robot::{quat_wxyz, DhParams, ModelName, Payload, RobotModel, DOF};

#[derive(Debug, Subcommand)]
pub enum RobotCmd {
    /// Joints, limits, masses and link frames of a model.
    Info {
        #[command(flatten)]
        model: ModelArgs,
        #[arg(long)]
        json: bool,
    },
    /// Forward kinematics: every link frame and the flange (tool0) in the base frame.
    Fk {
        #[command(flatten)]
        model: ModelArgs,
        /// Joint positions (rad), six comma-separated values.
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics of a flange pose: all solutions within limits, closest to the seed first.
    Ik {
        #[command(flatten)]
        model: ModelArgs,
        /// Flange position x,y,z (m) in the base frame.
        #[arg(long, allow_hyphen_values = true)]
        position: String,
        /// Flange orientation quaternion w,x,y,z (normalised on input).
        #[arg(long, allow_hyphen_values = true)]
        quaternion: String,
        /// Seed joint positions (rad); default all zeros.
        #[arg(long, allow_hyphen_values = true)]
        seed: Option<String>,
        #[arg(long)]
        json: bool,
    },
    /// Inverse dynamics τ(q, q̇, q̈) with gravity and an optional flange payload (N·m).
    Dynamics {
        #[command(flatten)]
        model: ModelArgs,
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        #[arg(long, allow_hyphen_values = true)]
        qd: Option<String>,
        #[arg(long, allow_hyphen_values = true)]
        qdd: Option<String>,
        /// Payload mass at the flange (kg).
        #[arg(long)]
        payload_mass: Option<f64>,
        /// Payload centre of mass x,y,z in the flange frame (m).
        #[arg(long, allow_hyphen_values = true)]
        payload_com: Option<String>,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Args)]
pub struct ModelArgs {
    /// Built-in model: ur3e, ur7e (= ur5e) or ur10e.
    #[arg(long, default_value = "ur7e")]
    pub model: String,
    /// Load this URDF instead of a built-in model.
    #[arg(long)]
    pub urdf: Option<PathBuf>,
}

impl ModelArgs {
    pub fn load(&self) -> Result<(String, RobotModel)> {
        match &self.urdf {
            Some(p) => {
                let m = crate::robot::load_urdf_file(p)?;
                Ok((m.name.clone(), m))
            }
            None => {
                let name: ModelName = self.model.parse()?;
                Ok((self.model.clone(), RobotModel::builtin(name)))
            }
        }
    }
}

fn joints(arg: &str, text: &str) -> Result<[f64; DOF]> {
    let v = parse_vec(arg, text, DOF)?;
    Ok(std::array::from_fn(|i| v[i]))
}

fn pose_json(p: &Isometry3<f64>) -> Value {
    let t = p.translation.vector;
    json!({"position": [t.x, t.y, t.z], "quaternion": quat_wxyz(&p.rotation)})
}

fn print(json_out: bool, value: &Value, human: impl FnOnce() -> String) -> Result<()> {
    super::output::emit(json_out, value, |_| human())
}

pub fn run(cmd: RobotCmd) -> Result<()> {
    match cmd {
        RobotCmd::Info { model, json: j } => {
            let (name, m) = model.load()?;
            let dh = DhParams::from_model(&m);
            let joints: Vec<Value> = m
                .joints
                .iter()
                .zip(m.inertials.iter())
                .map(|(jt, inr)| {
                    json!({"name": jt.name, "lower": jt.limits.lower, "upper": jt.limits.upper,
                           "velocity": jt.limits.velocity, "effort": jt.limits.effort,
                           "child_mass": inr.mass, "child_com": [inr.com.x, inr.com.y, inr.com.z]})
                })
                .collect();
            let total: f64 = m.inertials.iter().map(|i| i.mass).sum();
            let v = json!({
                "model": name, "urdf_name": m.name, "dof": DOF, "joints": joints,
                "moving_mass": total,
                "rated_payload": name.parse::<ModelName>().ok().map(|n| n.rated_payload()),
                "dh": dh.map(|d| json!({"d1": d.d1, "a2": d.a2, "a3": d.a3, "d4": d.d4, "d5": d.d5, "d6": d.d6})),
                "links": m.links.iter().map(|l| l.name.clone()).collect::<Vec<_>>(),
                "colliders": m.colliders.len(),
            });
            print(j, &v, || {
                let mut s = format!(
                    "{name} ({}), {DOF} joints, moving mass {total:.3} kg, {} collision shapes\n",
                    m.name,
                    m.colliders.len()
                );
                for jt in &m.joints {
                    s += &format!(
                        "  {:<20} [{:+.3}, {:+.3}] rad  {:.3} rad/s  {:.0} N·m\n",
                        jt.name,
                        jt.limits.lower,
                        jt.limits.upper,
                        jt.limits.velocity,
                        jt.limits.effort
                    );
                }
                s
            })?;
        }
        RobotCmd::Fk { model, q, json: j } => {
            let (name, m) = model.load()?;
            let q = joints("--q", &q)?;
            let mut links = Map::new();
            for (n, p) in m.link_poses(&q) {
                links.insert(n, pose_json(&p));
            }
            let flange = m.flange_pose(&q);
            let v = json!({"model": name, "q": q, "links": links, "flange": pose_json(&flange)});
            print(j, &v, || {
                let t = flange.translation.vector;
                let qw = quat_wxyz(&flange.rotation);
                format!("flange position [{:.6}, {:.6}, {:.6}] m, quaternion [{:.6}, {:.6}, {:.6}, {:.6}]", t.x, t.y, t.z, qw[0], qw[1], qw[2], qw[3])
            })?;
        }
        RobotCmd::Ik {
            model,
            position,
            quaternion,
            seed,
            json: j,
        } => {
            let (_, m) = model.load()?;
            let p = parse_vec("--position", &position, 3)?;
            let qv = parse_vec("--quaternion", &quaternion, 4)?;
            let norm = qv.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm < 1e-9 {
                return Err(CalmError::arg("--quaternion", "has zero length"));
            }
            let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                qv[0], qv[1], qv[2], qv[3],
            ));
            let seed = match seed {
                Some(s) => joints("--seed", &s)?,
                None => [0.0; DOF],
            };
            let target = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot);
            let sols = m.inverse_kinematics(&target, &seed)?;
            let v = json!({"solutions": sols});
            print(j, &v, || {
                sols.iter()
                    .map(|s| format!("{:?}", s.map(|x| (x * 1e6).round() / 1e6)))
                    .collect::<Vec<_>>()
                    .join("\n")
            })?;
        }
        RobotCmd::Dynamics {
            model,
            q,
            qd,
            qdd,
            payload_mass,
            payload_com,
            json: j,
        } => {
            let (_, m) = model.load()?;
            let q = joints("--q", &q)?;
            let qd = qd
                .map(|s| joints("--qd", &s))
                .transpose()?
                .unwrap_or([0.0; DOF]);
            let qdd = qdd
                .map(|s| joints("--qdd", &s))
                .transpose()?
                .unwrap_or([0.0; DOF]);
            let payload = match (payload_mass, payload_com) {
                (None, None) => None,
                (None, Some(_)) => {
                    return Err(CalmError::arg("--payload-com", "needs --payload-mass"))
                }
                (Some(mass), com) => {
                    if !mass.is_finite() || mass < 0.0 {
                        return Err(CalmError::arg(
                            "--payload-mass",
                            format!("must be a non-negative number, got {mass}"),
                        ));
                    }
                    let c = com
                        .map(|s| parse_vec("--payload-com", &s, 3))
                        .transpose()?
                        .unwrap_or(vec![0.0; 3]);
                    Some(Payload {
                        mass,
                        com: Vector3::new(c[0], c[1], c[2]),
                    })
                }
            };
            let tau = m.inverse_dynamics(&q, &qd, &qdd, payload.as_ref());
            let v = json!({"tau": tau});
            print(j, &v, || {
                format!("tau [N·m] = {:?}", tau.map(|x| (x * 1e4).round() / 1e4))
            })?;
        }
    }
    Ok(())
}
