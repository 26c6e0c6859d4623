//! Refinement through the simulator: the identified set is re-simulated, and what the
//! re-simulation still misses is regressed on the effects' own signatures.
//!
//! The per-joint regression (`identify.rs`) fits the current against the *nominal* simulator's
//! torque. Friction, a lag or a missed term also change the motion and with it the drive torque,
//! so that fit is only a first guess: two terms that look alike there (Coulomb and viscous
//! friction at the near-constant cruise speeds of a waypoint recording) can both be needed by
//! the arm, and one is then reported with the other's share. The re-simulation has every
//! dynamic consequence of the identified set in it; its residual y − I_resim is what the set
//! lacks, in current units, and it is close to linear in small changes of the dry and viscous
//! friction and of the current lag:
//!
//! - Coulomb: ΔT·sgn(q̇)/g while moving (and the friction held at rest, a latched sign);
//! - viscous: Δb·q̇/g;
//! - load friction: Δμ·|I|·sgn(q̇);
//! - current lag: −Δτ·dI/dt (a first-order lag of the reported current does not move the
//!   joint);
//! - torque constant: c·I, the new scale s₀/(1 + c) — added only to a set without mass terms
//!   (a link mass or a payload scales the same gravity current);
//!
//! with g = k_drive·scale the joint's torque per ampere. Each round fits the corrections of the
//! kinds a joint already has and, by forward selection on the validation block (both halves
//! better by [`REFINE_GAIN`]), the kinds it does not; re-simulates the proposal; and keeps a
//! joint's changes only where its re-simulated current got closer to the recording. The training
//! split decides; the held-out 20 % stays for the reported shrink. The confirmation
//! (`confirm.rs`) runs after it on the refined set.

use super::features::{REST_V, SIGN_V};
use super::identify::{bootstrap, MIN_GAIN, MIN_GAIN_ABS};
use super::linalg::{lstsq, mae};
use super::signals::{Signals, Splits};
use super::{IdentifiedEffect, TORQUE_CONSTANT_MIN};
use crate::robot::DOF;
use serde_json::{json, Map, Value};

/// A kind a joint lacks is added only if it lowers the re-simulation residual's validation MAE
/// on both halves of the validation block by this fraction.
pub const REFINE_GAIN: f64 = 0.05;
/// A joint's refined values are kept only if its re-simulated current MAE over the training
/// split falls by this fraction.
pub const KEEP_GAIN: f64 = 0.01;
/// Rounds of re-simulation and correction.
pub const ROUNDS: usize = 3;

/// The kinds refined here: linear in the residual of a re-simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Coulomb,
    Viscous,
    Load,
    Lag,
    Scale,
}

impl Kind {
    /// Kinds a joint may gain here. Load friction is only corrected where the regression found
    /// it: beside Coulomb friction it is confounded (`identify::confounders`).
    const ADDED: [Kind; 4] = [Kind::Coulomb, Kind::Viscous, Kind::Lag, Kind::Scale];
    const ALL: [Kind; 5] = [
        Kind::Coulomb,
        Kind::Viscous,
        Kind::Load,
        Kind::Lag,
        Kind::Scale,
    ];

    fn effect(self) -> &'static str {
        match self {
            Kind::Coulomb => "coulomb",
            Kind::Viscous => "viscous",
            Kind::Load => "load_friction",
            Kind::Lag => "current_lag",
            Kind::Scale => "torque_constant",
        }
    }

    fn param(self) -> &'static str {
        match self {
            Kind::Coulomb => "torque",
            Kind::Viscous | Kind::Load => "coeff",
            Kind::Lag => "time_constant",
            Kind::Scale => "scale",
        }
    }

    fn columns(self) -> usize {
        if self == Kind::Coulomb {
            2
        } else {
            1
        }
    }
}

/// The value of `kind.param` on joint `j` in `set`, if the set has it there.
fn get(set: &[IdentifiedEffect], kind: &str, param: &str, j: usize) -> Option<f64> {
    let e = set.iter().find(|e| e.kind == kind)?;
    let i = e.joints.iter().position(|x| *x == j)?;
    e.params.get(param)?.as_array()?.get(i)?.as_f64()
}

/// Set `kind.param` on joint `j` to `value` (with its uncertainty), adding the joint or the
/// effect where missing; a value of 0 takes the joint out.
fn set_value(set: &mut Vec<IdentifiedEffect>, kind: Kind, j: usize, value: f64, sd: f64) {
    let (name, param) = (kind.effect(), kind.param());
    let pos = match set.iter().position(|e| e.kind == name) {
        Some(p) => p,
        None => {
            if value <= 0.0 {
                return;
            }
            set.push(IdentifiedEffect {
                kind: name.into(),
                joints: Vec::new(),
                params: Map::new(),
                uncertainty: Map::new(),
                heldout_mae_before: f64::NAN,
                heldout_mae_after: f64::NAN,
            });
            set.len() - 1
        }
    };
    let e = &mut set[pos];
    let arr = |m: &mut Map<String, Value>| -> Vec<f64> {
        m.get(param)
            .and_then(|v| v.as_array())
            .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(0.0)).collect())
            .unwrap_or_default()
    };
    let mut vals = arr(&mut e.params);
    let mut sds = arr(&mut e.uncertainty);
    sds.resize(vals.len(), 0.0);
    match e.joints.iter().position(|x| *x == j) {
        Some(i) if value > 0.0 => {
            vals[i] = value;
            sds[i] = sd;
        }
        Some(i) => {
            e.joints.remove(i);
            vals.remove(i);
            sds.remove(i);
        }
        None if value > 0.0 => {
            let i = e.joints.partition_point(|x| *x < j);
            e.joints.insert(i, j);
            vals.insert(i, value);
            sds.insert(i, sd);
        }
        None => {}
    }
    e.params.insert(param.into(), json!(vals));
    e.uncertainty.insert(param.into(), json!(sds));
    if e.joints.is_empty() {
        set.remove(pos);
    }
}

/// The columns of `kind` on joint `j` (current units per unit of the parameter).
fn columns(sig: &Signals, j: usize, current: &[f64], g: f64, kind: Kind) -> Vec<Vec<f64>> {
    let v = &sig.v[j];
    let n = sig.n;
    let moving = |k: usize| v[k].abs() > REST_V;
    let sgn = |k: usize| (v[k] / SIGN_V).tanh();
    match kind {
        Kind::Coulomb => {
            let mut latched = vec![0.0; n];
            let mut last = 0.0;
            for (k, l) in latched.iter_mut().enumerate() {
                if moving(k) {
                    last = v[k].signum();
                } else {
                    *l = last / g;
                }
            }
            vec![
                (0..n)
                    .map(|k| if moving(k) { sgn(k) / g } else { 0.0 })
                    .collect(),
                latched,
            ]
        }
        Kind::Viscous => vec![v.iter().map(|x| x / g).collect()],
        Kind::Load => vec![(0..n)
            .map(|k| {
                if moving(k) {
                    current[k].abs() * sgn(k)
                } else {
                    0.0
                }
            })
            .collect()],
        Kind::Lag => vec![(0..n)
            .map(|k| {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
                -(current[b] - current[a]) / ((b - a).max(1) as f64 * sig.dt)
            })
            .collect()],
        Kind::Scale => vec![current.to_vec()],
    }
}

/// One joint's proposal: for each chosen kind, its new value and standard deviation.
type Proposal = Vec<(Kind, f64, f64)>;

/// The joint a proposal is for: its re-simulated current, torque per ampere g, and whether its
/// slope (a torque constant) is identifiable.
struct JointRun<'a> {
    j: usize,
    current: &'a [f64],
    g: f64,
    slope: bool,
}

fn propose(
    sig: &Signals,
    sp: &Splits,
    jr: &JointRun,
    set: &[IdentifiedEffect],
    range: &dyn Fn(Kind) -> [f64; 2],
) -> Proposal {
    let JointRun {
        j,
        current,
        g,
        slope,
    } = *jr;
    let r: Vec<f64> = (0..sig.n).map(|k| sig.y[j][k] - current[k]).collect();
    let present: Vec<Kind> = Kind::ALL
        .into_iter()
        .filter(|k| get(set, k.effect(), k.param(), j).is_some())
        .filter(|k| slope || *k != Kind::Scale)
        .collect();
    let cols_of = |kinds: &[Kind]| -> Vec<Vec<f64>> {
        kinds
            .iter()
            .flat_map(|k| columns(sig, j, current, g, *k))
            .collect()
    };
    let v = sp.val();
    let mid = v.start + v.len() / 2;
    let halves = |kinds: &[Kind]| -> Option<[f64; 2]> {
        if kinds.is_empty() {
            let m = |r2: std::ops::Range<usize>| {
                let len = r2.len().max(1) as f64;
                r2.map(|k| r[k].abs()).sum::<f64>() / len
            };
            return Some([m(v.start..mid), m(mid..v.end)]);
        }
        let cols = cols_of(kinds);
        let th = lstsq(&cols, &r, sp.fit())?;
        Some([
            mae(&cols, &th, &r, v.start..mid),
            mae(&cols, &th, &r, mid..v.end),
        ])
    };
    // The value a kind's coefficient gives, from the fit of `kinds` on `range`.
    let values = |kinds: &[Kind], th: &[f64]| -> Vec<(Kind, f64)> {
        let mut c = 0;
        kinds
            .iter()
            .map(|k| {
                let x = match k {
                    Kind::Scale => {
                        let old = get(set, k.effect(), k.param(), j).unwrap_or(1.0);
                        (*k, old / (1.0 + th[c]))
                    }
                    _ => (
                        *k,
                        get(set, k.effect(), k.param(), j).unwrap_or(0.0) + th[c],
                    ),
                };
                c += k.columns();
                x
            })
            .collect()
    };
    let physical = |kinds: &[Kind]| -> bool {
        let cols = cols_of(kinds);
        lstsq(&cols, &r, sp.fit())
            .map(|th| {
                values(kinds, &th).iter().all(|(k, x)| {
                    let r = range(*k);
                    let new = *x > r[0] && *x <= r[1];
                    present.contains(k)
                        || match k {
                            Kind::Scale => new && (x - 1.0).abs() > TORQUE_CONSTANT_MIN,
                            _ => new && *x > 0.0,
                        }
                })
            })
            .unwrap_or(false)
    };
    let mut chosen = present.clone();
    let Some(mut cur) = halves(&chosen) else {
        return Vec::new();
    };
    loop {
        let masses = set
            .iter()
            .any(|e| e.kind == "link_mass" || e.kind == "payload");
        let best = Kind::ADDED
            .into_iter()
            .filter(|k| !chosen.contains(k))
            .filter(|k| *k != Kind::Scale || (slope && !masses))
            .filter_map(|k| {
                let mut c2 = chosen.clone();
                c2.push(k);
                halves(&c2).map(|h| (c2, h))
            })
            .filter(|(_, h)| {
                (0..2).all(|i| h[i] < cur[i] * (1.0 - REFINE_GAIN))
                    && cur[0] + cur[1] - h[0] - h[1] > 2.0 * MIN_GAIN_ABS
            })
            .filter(|(c2, _)| physical(c2))
            .min_by(|a, b| (a.1[0] + a.1[1]).total_cmp(&(b.1[0] + b.1[1])));
        match best {
            Some((c2, h)) => {
                chosen = c2;
                cur = h;
            }
            None => break,
        }
    }
    if chosen.is_empty() {
        return Vec::new();
    }
    let cols = cols_of(&chosen);
    let Some(th) = lstsq(&cols, &r, sp.train()) else {
        return Vec::new();
    };
    let sd = bootstrap(&cols, &r, sp, 20, 4242 + j as u64);
    let mut c = 0;
    values(&chosen, &th)
        .into_iter()
        .map(|(k, x)| {
            let s = sd.get(c).copied().unwrap_or(0.0);
            c += k.columns();
            let r = range(k);
            // The scale's deviation from that of its coefficient c (s = s₀/(1 + c)).
            let s = if k == Kind::Scale { s * x } else { s };
            // A kind the regression found keeps its value above the plausible range (it is
            // flagged as implausible, not silently cut); a correction never makes it negative.
            let hi = if present.contains(&k) {
                f64::INFINITY
            } else {
                r[1]
            };
            (k, x.clamp(r[0].max(0.0), hi), s)
        })
        .collect()
}

/// A re-simulation: current and joint position per sample (no positions where the motion is
/// replayed, not simulated).
pub type Resimulated = (Vec<[f64; DOF]>, Vec<[f64; DOF]>);

/// Multipliers of the backlash widths tried through the re-simulation: a coarse pass, then a
/// fine one about the best.
const WIDTH_COARSE: [f64; 8] = [0.7, 0.85, 1.0, 1.15, 1.3, 1.45, 1.6, 1.8];
const WIDTH_FINE: [f64; 5] = [0.94, 0.97, 1.0, 1.03, 1.06];

/// The dead bands through the simulated motion. The motion channel reads a width off a linear
/// fit and a play operator on the *command*, beside a delay fitted before it: the two trade, and
/// a width short by a third leaves a trail that a few-millisecond delay then explains. Each
/// joint's width is scaled by the multiplier whose re-simulated motion is closest to the
/// recording over the training split (all joints' widths move together in one re-simulation;
/// each joint takes its own best).
fn backlash_widths<E: Send>(
    mut set: Vec<IdentifiedEffect>,
    sig: &Signals,
    sp: &Splits,
    resim: &(impl Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync),
) -> Result<(Vec<IdentifiedEffect>, Option<String>), E> {
    use rayon::prelude::*;
    let Some(pos) = set.iter().position(|e| e.kind == "backlash") else {
        return Ok((set, None));
    };
    let joints = set[pos].joints.clone();
    let widths: Vec<f64> = joints
        .iter()
        .map(|j| get(&set, "backlash", "width", *j).unwrap_or(0.0))
        .collect();
    let scaled = |f: &[f64]| -> Vec<IdentifiedEffect> {
        let mut out = set.clone();
        out[pos].params.insert(
            "width".into(),
            json!(widths.iter().zip(f).map(|(w, m)| w * m).collect::<Vec<_>>()),
        );
        out
    };
    let mut best = vec![1.0; joints.len()];
    for pass in [&WIDTH_COARSE[..], &WIDTH_FINE[..]] {
        let trials: Vec<Vec<f64>> = pass
            .iter()
            .map(|m| best.iter().map(|b| b * m).collect())
            .collect();
        let runs: Vec<Result<Resimulated, E>> =
            trials.par_iter().map(|f| resim(&scaled(f))).collect();
        let mut errs = Vec::new();
        for r in runs {
            let (_, q) = r?;
            if q.is_empty() {
                return Ok((set, None));
            }
            errs.push(
                joints
                    .iter()
                    .map(|j| train_mae(&sig.q, &q, sp, *j))
                    .collect::<Vec<_>>(),
            );
        }
        best = (0..joints.len())
            .map(|i| {
                let k = (0..trials.len())
                    .min_by(|a, b| errs[*a][i].total_cmp(&errs[*b][i]))
                    .unwrap_or(0);
                trials[k][i]
            })
            .collect();
    }
    if best.iter().all(|m| (m - 1.0).abs() < 1e-9) {
        return Ok((set, None));
    }
    let note = format!(
        "backlash widths through the re-simulated motion: {}",
        joints
            .iter()
            .zip(widths.iter().zip(&best))
            .map(|(j, (w, m))| format!("joint {j} {:.4} → {:.4} rad", w, w * m))
            .collect::<Vec<_>>()
            .join(", ")
    );
    set = scaled(&best);
    Ok((set, Some(note)))
}

/// Joint `j`'s MAE over the training split between a recorded signal and its re-simulation
/// (`measured[j]` against `simulated[·][j]`: the current, or the joint position).
fn train_mae(measured: &[Vec<f64>; DOF], simulated: &[[f64; DOF]], sp: &Splits, j: usize) -> f64 {
    let r = sp.train();
    let n = r.len().max(1) as f64;
    r.map(|t| (measured[j][t] - simulated[t][j]).abs())
        .sum::<f64>()
        / n
}

/// What each joint allows to be refined.
#[derive(Debug, Clone, Copy)]
pub struct Joints {
    /// The joint moves: friction and lag are identified only there.
    pub moving: [bool; DOF],
    /// Its current/torque slope is identifiable: a torque constant may be added or corrected.
    pub slope: [bool; DOF],
}

/// Refine `set` through the re-simulation `resim` (the set → re-simulated current per sample).
/// `joints`: what each joint allows; `k`: the drive gains;
/// `range(kind, param, j)`: the plausible range of a value. Returns the refined set and one
/// note per round that changed it.
pub fn refine<E: Send>(
    mut set: Vec<IdentifiedEffect>,
    sig: &Signals,
    sp: &Splits,
    k: &[f64; DOF],
    joints: &Joints,
    range: impl Fn(&str, &str, usize) -> [f64; 2],
    resim: impl Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync,
) -> Result<(Vec<IdentifiedEffect>, Vec<String>), E> {
    let mut notes = Vec::new();
    let (set0, width_note) = backlash_widths(set, sig, sp, &resim)?;
    set = set0;
    notes.extend(width_note);
    let mut current = resim(&set)?.0;
    for round in 1..=ROUNDS {
        let mut proposal = set.clone();
        let mut changes: Vec<(usize, Proposal)> = Vec::new();
        for j in (0..DOF).filter(|&j| joints.moving[j]) {
            let scale = get(&set, "torque_constant", "scale", j).unwrap_or(1.0);
            let g = k[j] * scale;
            let cur_j: Vec<f64> = current.iter().map(|c| c[j]).collect();
            let up = |kind: Kind| range(kind.effect(), kind.param(), j);
            let jr = JointRun {
                j,
                current: &cur_j,
                g,
                slope: joints.slope[j],
            };
            let p = propose(sig, sp, &jr, &set, &up);
            if p.is_empty() {
                continue;
            }
            for (kind, x, s) in &p {
                set_value(&mut proposal, *kind, j, *x, *s);
            }
            changes.push((j, p));
        }
        if changes.is_empty() {
            break;
        }
        let next = resim(&proposal)?.0;
        let mut reverted = Vec::new();
        let mut improved = Vec::new();
        for (j, p) in changes {
            let (before, after) = (
                train_mae(&sig.y, &current, sp, j),
                train_mae(&sig.y, &next, sp, j),
            );
            if after < before * (1.0 - KEEP_GAIN) && before - after > MIN_GAIN_ABS {
                improved.push((j, p, before, after));
            } else {
                reverted.push(j);
            }
        }
        if improved.is_empty() {
            break;
        }
        // Joints whose re-simulation did not improve keep their old values.
        let mut out = set.clone();
        let mut said = Vec::new();
        for (j, p, before, after) in &improved {
            let what: Vec<String> = p
                .iter()
                .map(|(kind, x, _)| {
                    let old = get(&set, kind.effect(), kind.param(), *j);
                    match old {
                        Some(o) => format!("{} {:.4} → {:.4}", kind.effect(), o, x),
                        None => format!("{} {:.4} (added)", kind.effect(), x),
                    }
                })
                .collect();
            for (kind, x, s) in p {
                set_value(&mut out, *kind, *j, *x, *s);
            }
            said.push(format!(
                "joint {j}: {} (training re-sim MAE {:.4} → {:.4} A)",
                what.join(", "),
                before,
                after
            ));
        }
        set = out;
        current = if reverted.is_empty() {
            next
        } else {
            resim(&set)?.0
        };
        notes.push(format!(
            "refined through the re-simulation, round {round}: {}",
            said.join("; ")
        ));
    }
    let (set, swapped) = prefer_coulomb(set, sig, sp, k, &resim, &current)?;
    notes.extend(swapped);
    Ok((set, notes))
}

/// Dry friction with and without a load dependence confound wherever a joint's torque barely
/// changes (`identify::confounders`): load friction μ·|τ| at a near-constant |τ| is a Coulomb
/// torque. Coulomb friction is the standard model and load friction has to earn its place: on
/// every joint with load friction and no Coulomb term, the load term is replaced by the Coulomb
/// torque that the re-simulation without it asks for, and the swap is kept where the
/// re-simulated current over the training split is within [`MIN_GAIN`] of the load version's.
fn prefer_coulomb<E: Send>(
    set: Vec<IdentifiedEffect>,
    sig: &Signals,
    sp: &Splits,
    k: &[f64; DOF],
    resim: &(impl Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync),
    current: &[[f64; DOF]],
) -> Result<(Vec<IdentifiedEffect>, Vec<String>), E> {
    let load_only: Vec<usize> = (0..DOF)
        .filter(|&j| {
            get(&set, "load_friction", "coeff", j).is_some()
                && get(&set, "coulomb", "torque", j).is_none()
        })
        .collect();
    if load_only.is_empty() {
        return Ok((set, Vec::new()));
    }
    let mut without = set.clone();
    for &j in &load_only {
        set_value(&mut without, Kind::Load, j, 0.0, 0.0);
    }
    let (cur_wo, _) = resim(&without)?;
    let mut candidate = without.clone();
    let mut tried = Vec::new();
    for &j in &load_only {
        let g = k[j] * get(&set, "torque_constant", "scale", j).unwrap_or(1.0);
        let cur_j: Vec<f64> = cur_wo.iter().map(|c| c[j]).collect();
        let r: Vec<f64> = (0..sig.n).map(|t| sig.y[j][t] - cur_j[t]).collect();
        let cols = columns(sig, j, &cur_j, g, Kind::Coulomb);
        if let Some(th) = lstsq(&cols, &r, sp.train()) {
            if th[0] > 0.0 {
                let sd = bootstrap(&cols, &r, sp, 20, 4343 + j as u64);
                set_value(&mut candidate, Kind::Coulomb, j, th[0], sd[0]);
                tried.push((j, th[0], sd[0]));
            }
        }
    }
    if tried.is_empty() {
        return Ok((set, Vec::new()));
    }
    let (cur_c, _) = resim(&candidate)?;
    let mut out = set.clone();
    let mut notes = Vec::new();
    for (j, torque, sd) in tried {
        let (with_load, with_coulomb) = (
            train_mae(&sig.y, current, sp, j),
            train_mae(&sig.y, &cur_c, sp, j),
        );
        if with_coulomb <= with_load * (1.0 + MIN_GAIN) {
            set_value(&mut out, Kind::Load, j, 0.0, 0.0);
            set_value(&mut out, Kind::Coulomb, j, torque, sd);
            notes.push(format!(
                "joint {j}: load friction and a Coulomb torque of {torque:.4} N·m re-simulate the \
                 current equally (training MAE {with_load:.4} vs {with_coulomb:.4} A): the simpler \
                 Coulomb friction is reported; constant-velocity sweeps under two loads would \
                 separate them"
            ));
        }
    }
    Ok((out, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::test_effect as effect;

    #[test]
    fn values_are_set_added_and_removed_per_joint() {
        let mut set = vec![effect("coulomb", vec![0, 2], "torque", vec![3.0, 2.0])];
        set_value(&mut set, Kind::Coulomb, 1, 1.5, 0.1);
        assert_eq!(set[0].joints, vec![0, 1, 2]);
        assert_eq!(get(&set, "coulomb", "torque", 1), Some(1.5));
        assert_eq!(get(&set, "coulomb", "torque", 2), Some(2.0));
        set_value(&mut set, Kind::Coulomb, 0, 0.0, 0.0);
        assert_eq!(set[0].joints, vec![1, 2]);
        set_value(&mut set, Kind::Viscous, 4, 2.0, 0.1);
        assert_eq!(get(&set, "viscous", "coeff", 4), Some(2.0));
        set_value(&mut set, Kind::Viscous, 4, 0.0, 0.0);
        assert!(set.iter().all(|e| e.kind != "viscous"));
        // A zero for a kind the set lacks adds nothing.
        set_value(&mut set, Kind::Lag, 3, 0.0, 0.0);
        assert!(set.iter().all(|e| e.kind != "current_lag"));
    }
}
