//! Effects files (docs/CONTRACT.md §5): any number of `[[effect]]` tables, each applying to `joints`
//! (all six when omitted) with one value per listed joint. Parsed strictly; every error names the
//! file, the table and the field.

use std::path::Path;

use toml::Value;

use crate::robot::DOF;

/// The effect kinds of docs/CONTRACT.md §5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EffectKind {
    Coulomb,
    Viscous,
    Stribeck,
    LoadFriction,
    Backlash,
    Delay,
    CurrentLag,
    TorqueConstant,
    Ripple,
    Payload,
    CurrentNoise,
    LinkMass,
    Armature,
    ControllerGains,
    Feedforward,
}

impl EffectKind {
    pub const ALL: [EffectKind; 15] = [
        EffectKind::Coulomb,
        EffectKind::Viscous,
        EffectKind::Stribeck,
        EffectKind::LoadFriction,
        EffectKind::Backlash,
        EffectKind::Delay,
        EffectKind::CurrentLag,
        EffectKind::TorqueConstant,
        EffectKind::Ripple,
        EffectKind::Payload,
        EffectKind::CurrentNoise,
        EffectKind::LinkMass,
        EffectKind::Armature,
        EffectKind::ControllerGains,
        EffectKind::Feedforward,
    ];

    pub fn name(self) -> &'static str {
        match self {
            EffectKind::Coulomb => "coulomb",
            EffectKind::Viscous => "viscous",
            EffectKind::Stribeck => "stribeck",
            EffectKind::LoadFriction => "load_friction",
            EffectKind::Backlash => "backlash",
            EffectKind::Delay => "delay",
            EffectKind::CurrentLag => "current_lag",
            EffectKind::TorqueConstant => "torque_constant",
            EffectKind::Ripple => "ripple",
            EffectKind::Payload => "payload",
            EffectKind::CurrentNoise => "current_noise",
            EffectKind::LinkMass => "link_mass",
            EffectKind::Armature => "armature",
            EffectKind::ControllerGains => "controller_gains",
            EffectKind::Feedforward => "feedforward",
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }

    /// Parameter names, and whether each must be > 0 (else ≥ 0 suffices).
    pub fn params(self) -> &'static [(&'static str, Sign)] {
        use Sign::*;
        match self {
            EffectKind::Coulomb => &[("torque", NonNeg)],
            EffectKind::Viscous => &[("coeff", NonNeg)],
            EffectKind::Stribeck => &[
                ("static_torque", NonNeg),
                ("coulomb_torque", NonNeg),
                ("velocity", Pos),
            ],
            EffectKind::LoadFriction => &[("coeff", NonNeg)],
            EffectKind::Backlash => &[("width", NonNeg)],
            EffectKind::Delay => &[("seconds", NonNeg)],
            EffectKind::CurrentLag => &[("time_constant", NonNeg)],
            EffectKind::TorqueConstant => &[("scale", Pos)],
            EffectKind::Ripple => &[("amplitude", NonNeg), ("cycles_per_rev", NonNeg)],
            EffectKind::Payload => &[("mass", NonNeg), ("com", Any)],
            EffectKind::CurrentNoise => &[("std", NonNeg), ("quantum", NonNeg)],
            EffectKind::LinkMass => &[("scale", Pos)],
            EffectKind::Armature => &[("inertia", NonNeg)],
            EffectKind::ControllerGains => &[("kp_scale", Pos), ("kd_scale", Pos)],
            EffectKind::Feedforward => &[("scale", NonNeg)],
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sign {
    Pos,
    NonNeg,
    Any,
}

/// One `[[effect]]` table.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Effect {
    pub kind: EffectKind,
    /// 0-based joints the values apply to (empty for `payload`).
    pub joints: Vec<usize>,
    /// Parameter name → one value per joint (payload: `mass` [1], `com` [3]).
    pub params: Vec<(String, Vec<f64>)>,
}

impl Effect {
    pub fn param(&self, name: &str) -> &[f64] {
        self.params
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
            .unwrap_or(&[])
    }
}

/// A parsed effects file.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Effects {
    pub effects: Vec<Effect>,
    /// Where it came from (file path or "<none>").
    pub source: String,
}

#[derive(Debug, thiserror::Error)]
pub enum EffectsError {
    #[error("cannot read effects file '{file}': {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("effects file '{file}' is not valid TOML: {source}")]
    Parse {
        file: String,
        #[source]
        source: toml::de::Error,
    },
    #[error("effects file '{file}', {table}, field '{field}': {message}")]
    Field {
        file: String,
        table: String,
        field: String,
        message: String,
    },
}

impl Effects {
    pub fn none() -> Self {
        Effects {
            effects: vec![],
            source: "<none>".into(),
        }
    }

    pub fn load(path: &Path) -> Result<Self, EffectsError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| EffectsError::Io {
            file: file.clone(),
            source,
        })?;
        Self::parse(&text, &file)
    }

    pub fn parse(text: &str, file: &str) -> Result<Self, EffectsError> {
        let root: toml::Table =
            text.parse()
                .map_err(|source: toml::de::Error| EffectsError::Parse {
                    file: file.into(),
                    source,
                })?;
        let ferr = |table: &str, field: &str, message: String| EffectsError::Field {
            file: file.into(),
            table: table.into(),
            field: field.into(),
            message,
        };
        for key in root.keys() {
            if key != "effect" {
                return Err(ferr(
                    "top level",
                    key,
                    "unknown key (an effects file holds only [[effect]] tables)".into(),
                ));
            }
        }
        let list = match root.get("effect") {
            None => {
                return Ok(Effects {
                    effects: vec![],
                    source: file.into(),
                })
            }
            Some(Value::Array(a)) => a,
            Some(_) => {
                return Err(ferr(
                    "top level",
                    "effect",
                    "must be an array of tables ([[effect]])".into(),
                ))
            }
        };
        let mut effects: Vec<Effect> = Vec::new();
        for (idx, item) in list.iter().enumerate() {
            let table = format!("effect[{idx}]");
            let t = item
                .as_table()
                .ok_or_else(|| ferr(&table, "", "must be a table".into()))?;
            let kind_name = t
                .get("kind")
                .and_then(Value::as_str)
                .ok_or_else(|| ferr(&table, "kind", "missing or not a string".into()))?;
            let kind = EffectKind::from_name(kind_name).ok_or_else(|| {
                let known: Vec<&str> = EffectKind::ALL.iter().map(|k| k.name()).collect();
                ferr(
                    &table,
                    "kind",
                    format!("unknown kind '{kind_name}' (known: {})", known.join(", ")),
                )
            })?;
            let table = format!("effect[{idx}] ({kind_name})");
            let joints: Vec<usize> = if kind == EffectKind::Payload {
                vec![]
            } else {
                match t.get("joints") {
                    None => (0..DOF).collect(),
                    Some(v) => {
                        let arr = v.as_array().ok_or_else(|| {
                            ferr(&table, "joints", "must be an array of joint indices".into())
                        })?;
                        let mut js = Vec::new();
                        for x in arr {
                            let j = x
                                .as_integer()
                                .filter(|j| (0..DOF as i64).contains(j))
                                .ok_or_else(|| {
                                    ferr(&table, "joints", format!("{x} is not a joint index 0..5"))
                                })?;
                            if js.contains(&(j as usize)) {
                                return Err(ferr(
                                    &table,
                                    "joints",
                                    format!("joint {j} listed twice"),
                                ));
                            }
                            js.push(j as usize);
                        }
                        if js.is_empty() {
                            return Err(ferr(&table, "joints", "is empty".into()));
                        }
                        js
                    }
                }
            };
            let allowed: Vec<&str> = kind.params().iter().map(|(n, _)| *n).collect();
            for key in t.keys() {
                if key != "kind" && key != "joints" && !allowed.contains(&key.as_str()) {
                    return Err(ferr(
                        &table,
                        key,
                        format!(
                            "unknown field for {kind_name} (expected: {})",
                            allowed.join(", ")
                        ),
                    ));
                }
            }
            let mut params = Vec::new();
            for (name, sign) in kind.params() {
                let v = t
                    .get(*name)
                    .ok_or_else(|| ferr(&table, name, "missing".into()))?;
                let values: Vec<f64> = match v {
                    Value::Array(a) => a
                        .iter()
                        .map(num)
                        .collect::<Option<Vec<f64>>>()
                        .ok_or_else(|| ferr(&table, name, "must hold numbers".into()))?,
                    other => vec![num(other).ok_or_else(|| {
                        ferr(
                            &table,
                            name,
                            "must be a number or an array of numbers".into(),
                        )
                    })?],
                };
                let expected = match (kind, *name) {
                    (EffectKind::Payload, "mass") => 1,
                    (EffectKind::Payload, "com") => 3,
                    _ => joints.len(),
                };
                if values.len() != expected {
                    return Err(ferr(
                        &table,
                        name,
                        format!(
                            "expected {expected} values (one per listed joint), got {}",
                            values.len()
                        ),
                    ));
                }
                if let Some(i) = values.iter().position(|x| !x.is_finite()) {
                    return Err(ferr(&table, name, format!("value {i} is not finite")));
                }
                match sign {
                    Sign::Pos if values.iter().any(|x| *x <= 0.0) => {
                        return Err(ferr(&table, name, "must be > 0".into()))
                    }
                    Sign::NonNeg if values.iter().any(|x| *x < 0.0) => {
                        return Err(ferr(&table, name, "must not be negative".into()))
                    }
                    _ => {}
                }
                params.push((name.to_string(), values));
            }
            // One (kind, joint) once per file.
            for e in &effects {
                if e.kind == kind
                    && (kind == EffectKind::Payload || e.joints.iter().any(|j| joints.contains(j)))
                {
                    return Err(ferr(
                        &table,
                        "joints",
                        format!("{kind_name} is already given for one of these joints"),
                    ));
                }
            }
            effects.push(Effect {
                kind,
                joints,
                params,
            });
        }
        Ok(Effects {
            effects,
            source: file.into(),
        })
    }

    pub fn get(&self, kind: EffectKind) -> impl Iterator<Item = &Effect> {
        self.effects.iter().filter(move |e| e.kind == kind)
    }

    /// Per-joint values of `kind`'s parameter `name`, `default` where the effect is absent.
    pub fn per_joint(&self, kind: EffectKind, name: &str, default: f64) -> [f64; DOF] {
        let mut out = [default; DOF];
        for e in self.get(kind) {
            for (k, j) in e.joints.iter().enumerate() {
                out[*j] = e.param(name)[k];
            }
        }
        out
    }

    pub fn has(&self, kind: EffectKind) -> bool {
        self.get(kind).next().is_some()
    }

    /// The file as TOML (docs/CONTRACT.md §5 layout).
    pub fn to_toml(&self) -> String {
        let mut s = String::new();
        for e in &self.effects {
            s += &format!("[[effect]]\nkind = \"{}\"\n", e.kind.name());
            if e.kind != EffectKind::Payload {
                s += &format!("joints = {:?}\n", e.joints);
            }
            for (n, v) in &e.params {
                let scalar = e.kind == EffectKind::Payload && n == "mass";
                if scalar {
                    s += &format!("{n} = {}\n", fmt(v[0]));
                } else {
                    s += &format!(
                        "{n} = [{}]\n",
                        v.iter().map(|x| fmt(*x)).collect::<Vec<_>>().join(", ")
                    );
                }
            }
            s += "\n";
        }
        s
    }
}

fn fmt(x: f64) -> String {
    let s = format!("{x:.6e}");
    // Keep it readable: plain decimals when they are exact enough.
    let plain = format!("{}", (x * 1e9).round() / 1e9);
    if plain
        .parse::<f64>()
        .map(|p| (p - x).abs() <= 1e-12 * x.abs().max(1.0))
        .unwrap_or(false)
    {
        if plain.contains('.') || plain.contains('e') {
            plain
        } else {
            format!("{plain}.0")
        }
    } else {
        s
    }
}

fn num(v: &Value) -> Option<f64> {
    match v {
        Value::Float(f) => Some(*f),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}
