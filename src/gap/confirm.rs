//! Which identified effects the simulator confirms: every (effect, joint) the regression found is
//! taken out of the identified set in turn and the recording re-simulated without it. An effect
//! that the re-simulation does not need — taking it out leaves the current and the motion of
//! every joint as close to the hardware as with it — explained a regression residual, not the
//! arm (a missed backlash absorbed by friction or lag terms, motion differences absorbed by mass
//! terms), and is dropped with a note.
//!
//! The decision uses the training split only; the held-out 20 % stays for the shrink that is
//! reported afterwards.

use rayon::prelude::*;

use super::signals::Splits;
use super::IdentifiedEffect;
use crate::robot::DOF;

/// Taking an effect out must make some joint's re-simulated current or motion error over the
/// training split worse by at least this fraction for the effect to be kept.
pub const CONFIRM_GAIN: f64 = 0.02;
/// And by at least this much current (A): a tenth of a UR drive's 1 mA resolution.
pub const CONFIRM_ABS_CURRENT: f64 = 1e-4;
/// Or this much motion (rad).
pub const CONFIRM_ABS_Q: f64 = 1e-6;

/// Per-joint errors of one re-simulation over the training split: current MAE (A) and, where the
/// motion is simulated, joint-position MAE (rad).
#[derive(Debug, Clone, Copy)]
pub struct Errors {
    pub current: [f64; DOF],
    pub q: Option<[f64; DOF]>,
}

/// One (effect, joint) that is identified: `joint` None for an effect without joints (payload).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Item {
    effect: usize,
    joint: Option<usize>,
}

/// The identified set with `item` taken out.
fn without(effects: &[IdentifiedEffect], item: Item) -> Vec<IdentifiedEffect> {
    let mut out = Vec::with_capacity(effects.len());
    for (k, e) in effects.iter().enumerate() {
        if k != item.effect {
            out.push(e.clone());
            continue;
        }
        if let Some(j) = item.joint {
            let i = e.joints.iter().position(|x| *x == j).unwrap_or(0);
            if e.joints.len() > 1 {
                out.push(e.without_joint(i));
            }
        }
    }
    out
}

/// Whether the re-simulation `wo` without an item is worse than `all` with it on some joint.
/// Whether the re-simulation needs what `wo` lacks: some joint's current or motion gets worse
/// without it by [`CONFIRM_GAIN`], and the arm's as a whole (summed over the joints) too — a
/// term that helps one joint only by making the others worse (a payload standing in for a
/// torque-constant error) explains nothing about the arm.
fn needed(all: &Errors, wo: &Errors) -> bool {
    let worse = |a: f64, b: f64, abs: f64| b > a * (1.0 + CONFIRM_GAIN) && b - a > abs;
    let sum = |x: &[f64; DOF]| x.iter().sum::<f64>();
    let current = (0..DOF).any(|j| worse(all.current[j], wo.current[j], CONFIRM_ABS_CURRENT))
        && sum(&wo.current) > sum(&all.current);
    let motion = match (all.q, wo.q) {
        (Some(a), Some(b)) => {
            (0..DOF).any(|j| worse(a[j], b[j], CONFIRM_ABS_Q)) && sum(&b) > sum(&a)
        }
        _ => false,
    };
    current || motion
}

/// Keep the identified effects the re-simulation needs. `resim` re-simulates the recording with
/// a set of effects and returns its errors over the training split; `without` does the same for
/// a set with an item taken out, after whatever correction of the remaining values the caller
/// makes (`Err` when the set does not form an effects file or the simulation fails: the item
/// is then kept). Returns the confirmed set and one note per dropped item.
pub fn confirm<E: Send>(
    effects: Vec<IdentifiedEffect>,
    resim: impl Fn(&[IdentifiedEffect]) -> Result<Errors, E>,
    without_item: impl Fn(&[IdentifiedEffect]) -> Result<Errors, E> + Sync,
) -> Result<(Vec<IdentifiedEffect>, Vec<String>), E> {
    let items: Vec<Item> = effects
        .iter()
        .enumerate()
        .flat_map(|(k, e)| {
            if e.joints.is_empty() {
                vec![Item {
                    effect: k,
                    joint: None,
                }]
            } else {
                e.joints
                    .iter()
                    .map(|j| Item {
                        effect: k,
                        joint: Some(*j),
                    })
                    .collect()
            }
        })
        .collect();
    if items.is_empty() {
        return Ok((effects, Vec::new()));
    }
    let all = resim(&effects)?;
    let verdicts: Vec<(Item, Option<Errors>)> = items
        .par_iter()
        .map(|it| (*it, without_item(&without(&effects, *it)).ok()))
        .collect();
    let mut notes = Vec::new();
    let mut drop: Vec<Item> = Vec::new();
    for (it, wo) in verdicts {
        let Some(wo) = wo else { continue };
        if !needed(&all, &wo) {
            let e = &effects[it.effect];
            let what = match it.joint {
                Some(j) => format!("{} on joint {j}", e.kind),
                None => e.kind.clone(),
            };
            notes.push(format!(
                "{what}: fitted by the regression but not confirmed by the re-simulation (taking \
                 it out and correcting the friction, lag and torque-constant terms once leaves \
                 every joint's current and motion within {:.0} % of the fit with it, or the \
                 arm's as a whole closer): dropped",
                100.0 * CONFIRM_GAIN
            ));
            drop.push(it);
        }
    }
    let mut kept = Vec::new();
    for (k, e) in effects.into_iter().enumerate() {
        let gone: Vec<Option<usize>> = drop
            .iter()
            .filter(|d| d.effect == k)
            .map(|d| d.joint)
            .collect();
        if gone.contains(&None) {
            continue;
        }
        let jointless = e.joints.is_empty();
        let mut e = e;
        for j in gone.into_iter().flatten() {
            if let Some(i) = e.joints.iter().position(|x| *x == j) {
                e = e.without_joint(i);
            }
        }
        // An effect without joints (a payload) is kept whole unless it was dropped above.
        if jointless || !e.joints.is_empty() {
            kept.push(e);
        }
    }
    Ok((kept, notes))
}

/// Per-joint errors of a re-simulation against the hardware over the training split.
pub fn errors(
    y: &[Vec<f64>; DOF],
    q: &[Vec<f64>; DOF],
    sp: &Splits,
    current: &[[f64; DOF]],
    sim_q: Option<&[[f64; DOF]]>,
) -> Errors {
    let r = sp.train();
    let n = r.len().max(1) as f64;
    let mae = |f: &dyn Fn(usize) -> f64| r.clone().map(f).sum::<f64>() / n;
    Errors {
        current: std::array::from_fn(|j| mae(&|t| (y[j][t] - current[t][j]).abs())),
        q: sim_q.map(|s| std::array::from_fn(|j| mae(&|t| (q[j][t] - s[t][j]).abs()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::test_effect as effect;
    use serde_json::json;

    /// A stand-in re-simulation: joint j's current error is 1 + 0.5 per missing true effect on j;
    /// effects that are not true change nothing.
    fn fake(set: &[IdentifiedEffect]) -> Result<Errors, ()> {
        let truth = [("coulomb", 1usize), ("coulomb", 2), ("viscous", 0)];
        let mut current = [1.0; DOF];
        if !set.iter().any(|e| e.kind == "payload") {
            current[1] += 0.5;
        }
        for (kind, j) in truth {
            let has = set.iter().any(|e| e.kind == kind && e.joints.contains(&j));
            if !has {
                current[j] += 0.5;
            }
        }
        Ok(Errors { current, q: None })
    }

    #[test]
    fn drops_what_the_resimulation_does_not_need_and_keeps_the_rest() {
        let found = vec![
            effect("coulomb", vec![1, 2, 4], "torque", vec![1.0, 2.0, 3.0]),
            effect("viscous", vec![0], "coeff", vec![0.5]),
            effect("armature", vec![5], "inertia", vec![0.1]),
            effect("payload", vec![], "mass", vec![1.5]),
        ];
        let (kept, notes) = confirm(found, fake, fake).unwrap();
        assert_eq!(kept.len(), 3, "{kept:?}");
        // An effect without joints the re-simulation needs stays.
        assert_eq!(kept[2].kind, "payload");
        assert_eq!(kept[0].kind, "coulomb");
        assert_eq!(kept[0].joints, vec![1, 2]);
        // The parameter list follows the joints.
        assert_eq!(kept[0].params["torque"], json!([1.0, 2.0]));
        assert_eq!(kept[0].uncertainty["torque"], json!([1.0, 2.0]));
        assert_eq!(kept[1].kind, "viscous");
        assert_eq!(notes.len(), 2);
        assert!(notes.iter().any(|n| n.starts_with("armature on joint 5")));
    }

    #[test]
    fn tables_parse_back_as_effects_files() {
        let mut p = effect("payload", vec![], "mass", vec![0.5]);
        p.params.insert("com".into(), json!([0.0, 0.0, 0.01]));
        let c = effect("coulomb", vec![1, 3], "torque", vec![1.5, 0.25]);
        let text = [p.toml(), c.toml()].join("\n");
        let fx = crate::actuator::Effects::parse(&text, "<test>").unwrap();
        assert_eq!(fx.effects.len(), 2);
        let t = fx.per_joint(crate::actuator::EffectKind::Coulomb, "torque", 0.0);
        assert_eq!(t[3], 0.25);
        assert_eq!(t[0], 0.0);
    }
}
