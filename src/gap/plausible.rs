//! Physically plausible ranges of the identified effects, per effect kind and robot size.
//!
//! A fit outside its range is reported with what it would mean, not accepted silently: a value
//! the hardware cannot have says the regressor absorbed something else (an unmodelled
//! controller, a confounded effect, too little excitation). The ranges are deliberately wide —
//! they catch what cannot be, not what is unusual — and scale with the arm through its rated
//! joint torques τ_max and speeds (`RobotModel` limits) and rated payload. Where they come from
//! (docs/ROBOT.md and the literature on UR arms):
//!
//! | kind | plausible | why |
//! |---|---|---|
//! | `coulomb`, `stribeck` torques | ≤ 15 % of τ_max | strain-wave (harmonic) drives lose a few to ~10 % of rated torque to friction |
//! | `viscous` | ≤ 10 % of τ_max at full speed | |
//! | `load_friction` | ≤ 0.3 | load-dependent efficiency loss of a strain-wave gear |
//! | `stribeck` velocity | 0.001–0.5 rad/s | |
//! | `stribeck` static / Coulomb torque | 1–3 ([`STRIBECK_RATIO`]) | breakaway friction is typically 1.1–2× the sliding level; friction that vanishes at speed is not a gear's |
//! | `backlash` | ≤ 5 mrad | strain-wave gears have almost none (< 1 arcmin ≈ 0.3 mrad) |
//! | `delay` | ≤ 30 ms | the controller cycle is 2 ms (500 Hz), plus the interface |
//! | `current_lag` | ≤ 50 ms | a servo drive's current loop closes at kHz rates, but what RTDE reports is filtered: on the real UR3e recording `actual_current` trails the controller's own `target_current` by 3 samples (24 ms at 125 Hz; `tools/ur_current_lag.py`) |
//! | `torque_constant` | k_drive · scale in 0.6–1.6 × k_drive | UR publishes none; 8–11 N·m/A on a real UR10e's big joints |
//! | `ripple` | ≤ 5 % of τ_max | |
//! | `armature` (reflected rotor inertia) | ≤ τ_max / 60 kg·m² (τ_max in N·m): 0.9 on a 56 N·m UR3e joint, 2.5 at 150 N·m, 5.5 at 330 N·m | a rotor of 10⁻⁵–10⁻⁴ kg·m² behind a ~100:1 gear reflects 0.1–1 kg·m² |
//! | `link_mass` scale | 0.7–1.3 | published link masses are within tens of percent |
//! | `payload` mass | ≤ 1.2 × the rated payload (3 / 7.5 / 12.5 kg) | |
//! | `controller_gains` kp_scale | 0.2–5 | beyond 5× the loop is a model-based servo (`feedforward`, `kinematic.rs`) |
//! | `feedforward` scale | 0.5–1.5 | a servo feeds forward about its whole model torque; further off, the joint effects carry a model error |

use crate::robot::{ModelName, RobotModel, DOF};

/// The plausible ratio of a Stribeck curve's static (breakaway) torque to its Coulomb
/// (sliding) torque: the hump sits on a sliding level that does not vanish.
pub const STRIBECK_RATIO: [f64; 2] = [1.0, 3.0];

/// A link's mass scale against the published link masses (any arm).
pub const LINK_MASS_SCALE: [f64; 2] = [0.7, 1.3];

/// The rated payload of each arm (kg).
pub fn rated_payload(model: ModelName) -> f64 {
    match model {
        ModelName::Ur3e => 3.0,
        ModelName::Ur7e => 7.5,
        ModelName::Ur10e => 12.5,
    }
}

/// The plausible closed range of parameter `param` of effect `kind` on joint `joint`
/// (`None` for parameters without a physical bound here, such as a payload's CoM).
pub fn range(
    kind: &str,
    param: &str,
    joint: usize,
    model: &RobotModel,
    name: ModelName,
) -> Option<[f64; 2]> {
    let j = joint.min(DOF - 1);
    let tau_max = model.joints[j].limits.effort;
    let v_max = model.joints[j].limits.velocity;
    Some(match (kind, param) {
        ("coulomb", "torque") => [0.0, 0.15 * tau_max],
        ("stribeck", "static_torque") | ("stribeck", "coulomb_torque") => [0.0, 0.15 * tau_max],
        ("stribeck", "velocity") => [0.001, 0.5],
        ("viscous", "coeff") => [0.0, 0.1 * tau_max / v_max.max(1e-3)],
        ("load_friction", "coeff") => [0.0, 0.3],
        ("backlash", "width") => [0.0, 0.005],
        ("delay", "seconds") => [0.0, 0.030],
        ("current_lag", "time_constant") => [0.0, 0.050],
        ("torque_constant", "scale") => [0.6, 1.6],
        ("ripple", "amplitude") => [0.0, 0.05 * tau_max],
        ("armature", "inertia") => [0.0, tau_max / 60.0],
        ("link_mass", "scale") => LINK_MASS_SCALE,
        ("payload", "mass") => [0.0, 1.2 * rated_payload(name)],
        ("controller_gains", "kp_scale") => super::kinematic::KP_SCALE,
        ("controller_gains", "kd_scale") => [0.2, 5.0],
        ("feedforward", "scale") => super::kinematic::FF_SCALE,
        ("current_noise", "std") => [0.0, 0.1],
        _ => return None,
    })
}

/// What a value outside its range would mean, for the report.
pub fn meaning(kind: &str) -> &'static str {
    match kind {
        "coulomb" | "stribeck" | "viscous" | "load_friction" => {
            "more friction than a strain-wave drive has: the term likely absorbs an unmodelled \
             load or controller effect"
        }
        "current_lag" | "delay" => {
            "slower than a UR drive and controller: the lag likely stands in for a motion the \
             re-simulation does not reproduce (a different position loop, filtering of the \
             recorded signals)"
        }
        "armature" => {
            "more reflected rotor inertia than the arm's motors have: the term likely absorbs \
             link inertia errors or the acceleration of a different position loop"
        }
        "torque_constant" => {
            "a drive gain far from the range of UR arms: check the units and the model"
        }
        "link_mass" | "payload" => {
            "a mass change the arm cannot have: likely confounded with armature or torque-constant \
             terms on the same joints"
        }
        "backlash" => "far more play than a strain-wave gear has",
        "controller_gains" => "a position loop outside what the twin can run",
        "feedforward" => "a servo whose model is far off the twin's bodies and joint effects",
        _ => "outside the physically plausible range",
    }
}

/// The out-of-range values of one identified effect: `(joint, param, value, range)`.
pub fn violations(
    kind: &str,
    joints: &[usize],
    params: &serde_json::Map<String, serde_json::Value>,
    model: &RobotModel,
    name: ModelName,
) -> Vec<(usize, String, f64, [f64; 2])> {
    let mut out = Vec::new();
    for (p, vals) in params {
        let Some(vals) = vals.as_array() else {
            continue;
        };
        for (i, v) in vals.iter().enumerate() {
            let (Some(v), Some(&j)) = (v.as_f64(), joints.get(i)) else {
                continue;
            };
            if let Some(r) = range(kind, p, j, model, name) {
                if !(r[0]..=r[1]).contains(&v) {
                    out.push((j, p.clone(), v, r));
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_scale_with_the_arm_and_flag_what_cannot_be() {
        let small = RobotModel::builtin(ModelName::Ur3e);
        let big = RobotModel::builtin(ModelName::Ur10e);
        let a3 = range("armature", "inertia", 1, &small, ModelName::Ur3e).unwrap();
        let a10 = range("armature", "inertia", 1, &big, ModelName::Ur10e).unwrap();
        assert!(a10[1] > 5.0 * a3[1] && a3[1] > 0.5 && a3[1] < 1.5);
        let mut p = serde_json::Map::new();
        p.insert("time_constant".into(), serde_json::json!([0.08, 0.002]));
        let v = violations("current_lag", &[1, 2], &p, &small, ModelName::Ur3e);
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].0, 1);
        // A payload's centre of mass has no bound here; its mass does.
        assert!(range("payload", "com", 5, &small, ModelName::Ur3e).is_none());
        assert!(range("payload", "mass", 5, &small, ModelName::Ur3e).unwrap()[1] < 4.0);
    }
}
