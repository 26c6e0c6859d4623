//! Gap diagnosis (c): a policy's success on the nominal simulator, on the simulator plus the
//! identified effects, and on the hardware side when that is the twin.
//!
//! Policy folders hold a `policy.toml`. The only kind so far is the scripted squeeze-and-lift
//! (`kind = "scripted-squeeze-lift"`, with `box_mass` and `friction`); the trained teachers and
//! the student will be further kinds.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::GapError;
use crate::actuator::Effects;
use crate::config::Config;
use crate::hardware::{Hardware, JointCommand};
use crate::task::squeeze_lift::{squeeze_lift_config, target_at, LiftOutcome, LiftTracker};
use crate::twin::Twin;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PolicySpec {
    ScriptedSqueezeLift { box_mass: f64, friction: f64 },
}

impl PolicySpec {
    pub fn load(dir: &Path) -> Result<Self, GapError> {
        let f = dir.join("policy.toml");
        let text = std::fs::read_to_string(&f).map_err(|e| GapError::io(&f, e))?;
        let spec: PolicySpec = toml::from_str(&text).map_err(|source| GapError::PolicyToml {
            path: dir.to_path_buf(),
            source,
        })?;
        let PolicySpec::ScriptedSqueezeLift { box_mass, friction } = &spec;
        if !(*box_mass > 0.0) || !(*friction >= 0.0) {
            return Err(GapError::Policy {
                path: dir.to_path_buf(),
                message: "policy.toml: box_mass must be > 0 and friction ≥ 0".into(),
            });
        }
        Ok(spec)
    }
}

/// Run the policy on a twin with `effects` (none: the nominal simulator) at the control rate.
pub fn run_policy(
    spec: &PolicySpec,
    cfg: &Config,
    effects: Effects,
    seconds: f64,
) -> Result<LiftOutcome, GapError> {
    let PolicySpec::ScriptedSqueezeLift { box_mass, friction } = spec;
    let c = squeeze_lift_config(cfg, *box_mass, *friction);
    let mut twin = Twin::new(&c, effects, 0)?;
    let dt = c.sim.dt();
    let mut tr = LiftTracker::new();
    let n = (seconds / dt).round() as usize;
    let mut prev = target_at(0.0);
    for k in 1..=n {
        let q = target_at(k as f64 * dt);
        let qd: [f64; 6] = std::array::from_fn(|i| (q[i] - prev[i]) / dt);
        prev = q;
        twin.exchange(&JointCommand { q, qd })?;
        tr.step(twin.world(), dt);
    }
    Ok(tr.outcome())
}

/// A policy's success on the nominal simulator, on the simulator plus the identified effects,
/// and on the recording's hardware when that is a twin whose effects the recording carries
/// (`calm gap diagnose --policy DIR`).
#[derive(Debug, Clone, Serialize)]
pub struct PolicyReport {
    pub folder: String,
    pub nominal: LiftOutcome,
    pub identified_effects: LiftOutcome,
    pub hardware: Option<LiftOutcome>,
    pub hardware_note: &'static str,
}

/// Run the policy of `dir` the three ways of [`PolicyReport`] (12 s each).
pub fn policy_report(
    dir: &Path,
    cfg: &Config,
    identified_effects_toml: &str,
    info: &crate::record::paired::PairedInfo,
) -> Result<PolicyReport, GapError> {
    let spec = PolicySpec::load(dir)?;
    let identified = Effects::parse(identified_effects_toml, "<identified>")?;
    let nominal = run_policy(&spec, cfg, Effects::none(), 12.0)?;
    let identified_effects = run_policy(&spec, cfg, identified, 12.0)?;
    let hardware = if info.hardware == "twin" && !info.effects_toml.trim().is_empty() {
        let fx = Effects::parse(&info.effects_toml, "<recording's twin>")?;
        Some(run_policy(&spec, cfg, fx, 12.0)?)
    } else {
        None
    };
    let hardware_note = if hardware.is_none() {
        "the hardware side is a real robot or a twin whose effects the recording withholds: not \
         simulable here"
    } else {
        "the recording's twin"
    };
    Ok(PolicyReport {
        folder: dir.display().to_string(),
        nominal,
        identified_effects,
        hardware,
        hardware_note,
    })
}
