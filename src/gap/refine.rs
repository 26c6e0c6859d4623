//! Refinement through the simulator: the identified set is re-simulated, and what the
//! re-simulation still misses is regressed on the effects' own signatures.
//!
//! The per-joint regression (`identify.rs`) fits the current against the *nominal* simulator's
//! torque. Friction, a lag or a missed term also change the motion and with it the drive torque,
//! so that fit is only a first guess: two terms that look alike there (Coulomb and viscous
//! friction at the near-constant cruise speeds of a waypoint recording; a breakaway hump or a
//! load dependence beside a higher Coulomb level) can both be needed by the arm, and one is then
//! reported with the other's share. The re-simulation has every dynamic consequence of the
//! identified set in it; its residual y − I_resim is what the set lacks, in current units, and
//! it is close to linear in small changes of the dry and viscous friction and of the current
//! lag:
//!
//! - Coulomb: ΔT·sgn(q̇)/g while moving (and the friction held at rest, a latched sign); on a
//!   joint with a Stribeck curve it moves the whole curve;
//! - Stribeck hump: Δh·exp(−(q̇/v_s)²)·sgn(q̇)/g while moving;
//! - viscous: Δb·q̇/g;
//! - load friction: Δμ·|I|·sgn(q̇);
//! - current lag: −Δτ·dI/dt (a first-order lag of the reported current does not move the
//!   joint);
//! - torque constant: c·I, the new scale s₀/(1 + c) — added only to a set without mass terms
//!   (a link mass or a payload scales the same gravity current); one corrected to within
//!   `TORQUE_CONSTANT_MIN` of the drive gain goes;
//!
//! with g = k_drive·scale the joint's torque per ampere. [`Refiner::refine`]:
//!
//! 1. scales the backlash widths to the re-simulated motion (`backlash_widths`);
//! 2. starts each joint's dry friction as Coulomb friction (`coulomb_first`);
//! 3. runs up to [`ROUNDS`] rounds: each fits the corrections of the kinds a joint has and, by
//!    forward selection on the validation block (both halves better by [`REFINE_GAIN`] and by a
//!    share of the joint's gap), the kinds it lacks; re-simulates the proposal; and keeps a
//!    joint's changes where its re-simulated current got [`KEEP_GAIN`] closer;
//! 4. chooses each joint's dry friction among Coulomb, Stribeck, load and Coulomb + load friction
//!    by re-simulation, the simplest within `MIN_GAIN` of the best (`dry_friction`);
//! 5. runs the rounds again where the dry friction changed.
//!
//! The training split decides; the held-out 20 % stays for the reported shrink. The
//! confirmation (`confirm.rs`) runs after it on the refined set, with [`Refiner::correct`] (one
//! round of corrections, nothing added) applied to each set it tests.

use super::features::{REST_V, SIGN_V};
use super::identify::{bootstrap, MIN_GAIN, MIN_GAIN_ABS, MIN_GAIN_OF_GAP, STRIBECK_VS};
use super::linalg::{lstsq, mae};
use super::plausible::STRIBECK_RATIO;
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
/// The longest current lag (s) a round adds: a drive's own current loop. A
/// longer one (a filter of the reported signal, plausible up to `plausible.rs`'s bound) is the
/// regression's to find from the current alone; here it would stand in for the viscous
/// friction that shapes the same residual.
pub const LAG_MAX: f64 = 0.010;
/// Rounds of re-simulation and correction.
pub const ROUNDS: usize = 6;

/// The kinds refined here: linear in the residual of a re-simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Coulomb,
    Viscous,
    Load,
    Lag,
    Scale,
    /// A Stribeck curve's hump (static minus sliding torque) at its velocity scale.
    Hump,
}

impl Kind {
    /// Kinds a joint may gain in a round. Load friction and the Stribeck hump are only
    /// corrected there: `dry_friction` chooses a joint's dry friction (beside Coulomb friction
    /// they are confounded, `identify::confounders`).
    const ADDED: [Kind; 4] = [Kind::Coulomb, Kind::Viscous, Kind::Lag, Kind::Scale];
    const ALL: [Kind; 6] = [
        Kind::Coulomb,
        Kind::Viscous,
        Kind::Load,
        Kind::Lag,
        Kind::Scale,
        Kind::Hump,
    ];

    fn effect(self) -> &'static str {
        match self {
            Kind::Coulomb => "coulomb",
            Kind::Viscous => "viscous",
            Kind::Load => "load_friction",
            Kind::Lag => "current_lag",
            Kind::Scale => "torque_constant",
            Kind::Hump => "stribeck",
        }
    }

    fn param(self) -> &'static str {
        match self {
            Kind::Coulomb => "torque",
            Kind::Viscous | Kind::Load => "coeff",
            Kind::Lag => "time_constant",
            Kind::Scale => "scale",
            Kind::Hump => "hump",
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
/// A Stribeck joint's Coulomb torque is its curve's sliding level.
fn get(set: &[IdentifiedEffect], kind: &str, param: &str, j: usize) -> Option<f64> {
    match (kind, param) {
        ("coulomb", "torque") => {
            if let Some(x) = get_raw(set, "stribeck", "coulomb_torque", j) {
                return Some(x);
            }
        }
        ("stribeck", "hump") => {
            return Some(
                get_raw(set, "stribeck", "static_torque", j)?
                    - get_raw(set, "stribeck", "coulomb_torque", j)?,
            )
        }
        _ => {}
    }
    get_raw(set, kind, param, j)
}

fn get_raw(set: &[IdentifiedEffect], kind: &str, param: &str, j: usize) -> Option<f64> {
    let e = set.iter().find(|e| e.kind == kind)?;
    let i = e.joints.iter().position(|x| *x == j)?;
    e.params.get(param)?.as_array()?.get(i)?.as_f64()
}

/// Set `kind.param` on joint `j` to `value` (with its uncertainty), adding the joint or the
/// effect where missing; a value of 0 takes the joint out.
/// On a Stribeck joint a Coulomb torque moves the whole curve (its static and sliding levels);
/// a hump moves the static level alone, and a hump of 0 leaves Coulomb friction.
fn set_value(set: &mut Vec<IdentifiedEffect>, kind: Kind, j: usize, value: f64, sd: f64) {
    if kind == Kind::Hump {
        let Some(sc) = get_raw(set, "stribeck", "coulomb_torque", j) else {
            return;
        };
        let vs = get_raw(set, "stribeck", "velocity", j).unwrap_or(STRIBECK_VS[0]);
        if value <= 0.0 {
            remove_joint(set, "stribeck", j);
            set_value(set, Kind::Coulomb, j, sc, sd);
        } else {
            let curve = Curve {
                static_torque: sc + value,
                coulomb_torque: sc,
                velocity: vs,
                sd: [sd, sd],
            };
            set_stribeck(set, j, curve);
        }
        return;
    }
    if kind == Kind::Coulomb && has_stribeck(set, j) {
        let (Some(st), Some(sc), Some(vs)) = (
            get_raw(set, "stribeck", "static_torque", j),
            get_raw(set, "stribeck", "coulomb_torque", j),
            get_raw(set, "stribeck", "velocity", j),
        ) else {
            return;
        };
        if value <= 0.0 {
            remove_joint(set, "stribeck", j);
            return;
        }
        let curve = Curve {
            static_torque: st + value - sc,
            coulomb_torque: value,
            velocity: vs,
            sd: [sd, sd],
        };
        set_stribeck(set, j, curve);
        return;
    }
    let (name, param) = (kind.effect(), kind.param());
    if value <= 0.0 && !set.iter().any(|e| e.kind == name) {
        return;
    }
    let pos = effect_index(set, name);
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
fn columns(
    sig: &Signals,
    set: &[IdentifiedEffect],
    j: usize,
    current: &[f64],
    g: f64,
    kind: Kind,
) -> Vec<Vec<f64>> {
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
        Kind::Hump => {
            let vs = get_raw(set, "stribeck", "velocity", j).unwrap_or(STRIBECK_VS[0]);
            vec![hump(sig, j, g, vs)]
        }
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
    /// The smallest validation-MAE reduction (A) that adds a kind (`min_gain`).
    min_gain: f64,
    /// Whether kinds the joint lacks may be added (or only its present ones corrected).
    add: bool,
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
        min_gain,
        add,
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
            .flat_map(|k| columns(sig, set, j, current, g, *k))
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
            .filter(|_| add)
            .filter(|k| !chosen.contains(k))
            .filter(|k| *k != Kind::Scale || (slope && !masses))
            .filter_map(|k| {
                let mut c2 = chosen.clone();
                c2.push(k);
                halves(&c2).map(|h| (c2, h))
            })
            .filter(|(_, h)| {
                (0..2).all(|i| h[i] < cur[i] * (1.0 - REFINE_GAIN))
                    && cur[0] + cur[1] - h[0] - h[1] > 2.0 * min_gain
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
    let out: Proposal = values(&chosen, &th)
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
        .collect();
    // A torque constant corrected to within `TORQUE_CONSTANT_MIN` of the drive gain is the
    // drive gain (the regression's reporting rule): it goes, and the other kinds are refit on
    // the current at scale 1.
    let old_scale = get(set, "torque_constant", "scale", j);
    let near_one = out
        .iter()
        .any(|(k, x, _)| *k == Kind::Scale && (x - 1.0).abs() <= TORQUE_CONSTANT_MIN);
    if let (true, Some(s0)) = (near_one, old_scale) {
        let mut at_one = set.to_vec();
        set_value(&mut at_one, Kind::Scale, j, 0.0, 0.0);
        let current1: Vec<f64> = current.iter().map(|c| c * s0).collect();
        let jr1 = JointRun {
            current: &current1,
            g: g / s0,
            slope: false,
            ..*jr
        };
        let mut p = propose(sig, sp, &jr1, &at_one, range);
        p.push((Kind::Scale, 0.0, 0.0));
        return p;
    }
    out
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

/// The refinement's fixed inputs: the recording and its splits, the drive gains, what each
/// joint allows, the plausible ranges and the re-simulation.
pub struct Refiner<'a, F, R> {
    sig: &'a Signals,
    sp: &'a Splits,
    k: [f64; DOF],
    joints: Joints,
    /// `range(kind, param, j)`: the plausible range of a value.
    range: F,
    /// A set of effects → its re-simulation.
    resim: R,
    /// Per joint, the smallest validation-MAE reduction (A) that adds a kind (`min_gains`).
    min_gain: [f64; DOF],
}

impl<'a, F, R> Refiner<'a, F, R>
where
    F: Fn(&str, &str, usize) -> [f64; 2] + Sync,
{
    /// A refiner over recording `sig` with drive gains `k`; re-simulates the nominal simulator
    /// once for the joints' gaps.
    pub fn new<E: Send>(
        sig: &'a Signals,
        sp: &'a Splits,
        k: [f64; DOF],
        joints: Joints,
        range: F,
        resim: R,
    ) -> Result<Self, E>
    where
        R: Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync,
    {
        let min_gain = min_gains(&resim(&[])?.0, sig, sp);
        Ok(Refiner {
            sig,
            sp,
            k,
            joints,
            range,
            resim,
            min_gain,
        })
    }

    /// Refine `set` through the re-simulation: the backlash widths, the rounds from Coulomb
    /// friction (`coulomb_first`), the dry-friction choice (`dry_friction`), and rounds again
    /// where that changed. Returns the refined set and a note per step that changed it.
    pub fn refine<E: Send>(
        &self,
        set: Vec<IdentifiedEffect>,
    ) -> Result<(Vec<IdentifiedEffect>, Vec<String>), E>
    where
        R: Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync,
    {
        let mut notes = Vec::new();
        let (set, width_note) = backlash_widths(set, self.sig, self.sp, &self.resim)?;
        notes.extend(width_note);
        let (set, load_joints) = coulomb_first(set, self.sig, self.sp);
        let sim = (self.resim)(&set)?;
        let mut round = 0;
        let (set, sim, n1) = self.rounds(set, sim, &mut round, ROUNDS, true)?;
        notes.extend(n1);
        let (set, sim, n2, changed) = dry_friction(self, set, sim, &load_joints)?;
        notes.extend(n2);
        if !changed {
            return Ok((set, notes));
        }
        // Rounds again: the viscous and lag terms beside the dry friction were fitted to the
        // other curve.
        let (set, _, n3) = self.rounds(set, sim, &mut round, ROUNDS, true)?;
        notes.extend(n3);
        Ok((set, notes))
    }

    /// One round of corrections of the kinds `set` has (an identified set with something
    /// changed, such as an effect taken out; nothing is added): the set and its re-simulation.
    pub fn correct<E: Send>(
        &self,
        set: Vec<IdentifiedEffect>,
    ) -> Result<(Vec<IdentifiedEffect>, Resimulated), E>
    where
        R: Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync,
    {
        let sim = (self.resim)(&set)?;
        let (set, sim, _) = self.rounds(set, sim, &mut 0, 1, false)?;
        Ok((set, sim))
    }

    /// Up to `max` refinement rounds (numbered on from `round`; `add`: kinds a joint lacks may
    /// be added): the set, its re-simulation and a note per round that changed it.
    fn rounds<E: Send>(
        &self,
        mut set: Vec<IdentifiedEffect>,
        mut sim: Resimulated,
        round: &mut usize,
        max: usize,
        add: bool,
    ) -> Result<(Vec<IdentifiedEffect>, Resimulated, Vec<String>), E>
    where
        R: Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync,
    {
        let mut notes = Vec::new();
        for _ in 0..max {
            *round += 1;
            let round = *round;
            let (sig, sp, k, joints) = (self.sig, self.sp, &self.k, &self.joints);
            let (range, resim, min_gain) = (&self.range, &self.resim, &self.min_gain);
            let mut proposal = set.clone();
            let mut changes: Vec<(usize, Proposal)> = Vec::new();
            for j in (0..DOF).filter(|&j| joints.moving[j]) {
                let scale = get(&set, "torque_constant", "scale", j).unwrap_or(1.0);
                let g = k[j] * scale;
                let cur_j: Vec<f64> = sim.0.iter().map(|c| c[j]).collect();
                let up = |kind: Kind| {
                    let r = range(kind.effect(), kind.param(), j);
                    match kind {
                        Kind::Lag => [r[0], r[1].min(LAG_MAX)],
                        _ => r,
                    }
                };
                let jr = JointRun {
                    j,
                    current: &cur_j,
                    g,
                    slope: joints.slope[j],
                    min_gain: min_gain[j],
                    add,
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
            let next = resim(&proposal)?;
            let mut reverted = Vec::new();
            let mut improved = Vec::new();
            for (j, p) in changes {
                let (before, after) = (
                    train_mae(&sig.y, &sim.0, sp, j),
                    train_mae(&sig.y, &next.0, sp, j),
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
                        let name = if *kind == Kind::Hump {
                            "stribeck hump"
                        } else {
                            kind.effect()
                        };
                        match old {
                            Some(_) if *x == 0.0 => format!("{name} removed"),
                            Some(o) => format!("{name} {o:.4} → {x:.4}"),
                            None => format!("{name} {x:.4} (added)"),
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
            sim = if reverted.is_empty() {
                next
            } else {
                resim(&set)?
            };
            notes.push(format!(
                "refined through the re-simulation, round {round}: {}",
                said.join("; ")
            ));
        }
        Ok((set, sim, notes))
    }
}

/// Per joint, the smallest validation-MAE reduction (A) that adds a kind: as in the regression
/// (`identify::MIN_GAIN_OF_GAP`), a share of the gap the nominal simulator leaves there, and at
/// least `MIN_GAIN_ABS`.
fn min_gains(nominal: &[[f64; DOF]], sig: &Signals, sp: &Splits) -> [f64; DOF] {
    let v = sp.val();
    let n = v.len().max(1) as f64;
    std::array::from_fn(|j| {
        let gap = v
            .clone()
            .map(|t| (sig.y[j][t] - nominal[t][j]).abs())
            .sum::<f64>()
            / n;
        (MIN_GAIN_OF_GAP * gap).max(MIN_GAIN_ABS)
    })
}

/// The position of effect `kind` in `set`, added without joints where missing.
fn effect_index(set: &mut Vec<IdentifiedEffect>, kind: &str) -> usize {
    if let Some(p) = set.iter().position(|e| e.kind == kind) {
        return p;
    }
    set.push(IdentifiedEffect {
        kind: kind.into(),
        joints: Vec::new(),
        params: Map::new(),
        uncertainty: Map::new(),
        heldout_mae_before: f64::NAN,
        heldout_mae_after: f64::NAN,
    });
    set.len() - 1
}

/// Whether joint `j` has a Stribeck curve in `set`.
fn has_stribeck(set: &[IdentifiedEffect], j: usize) -> bool {
    get_raw(set, "stribeck", "static_torque", j).is_some()
}

/// Take joint `j` out of effect `kind` (every parameter), dropping the effect when empty.
fn remove_joint(set: &mut Vec<IdentifiedEffect>, kind: &str, j: usize) {
    let Some(pos) = set.iter().position(|e| e.kind == kind) else {
        return;
    };
    let Some(i) = set[pos].joints.iter().position(|x| *x == j) else {
        return;
    };
    set[pos] = set[pos].without_joint(i);
    if set[pos].joints.is_empty() {
        set.remove(pos);
    }
}

/// A joint's Stribeck curve: static and Coulomb torques (N·m), velocity scale (rad/s), and the
/// standard deviations of the two torques.
#[derive(Debug, Clone, Copy)]
struct Curve {
    static_torque: f64,
    coulomb_torque: f64,
    velocity: f64,
    sd: [f64; 2],
}

/// Put joint `j`'s dry friction as Stribeck curve `c` (its Coulomb term goes).
fn set_stribeck(set: &mut Vec<IdentifiedEffect>, j: usize, c: Curve) {
    remove_joint(set, "coulomb", j);
    remove_joint(set, "stribeck", j);
    let pos = effect_index(set, "stribeck");
    let e = &mut set[pos];
    let i = e.joints.partition_point(|x| *x < j);
    e.joints.insert(i, j);
    let values = [
        ("static_torque", c.static_torque, c.sd[0]),
        ("coulomb_torque", c.coulomb_torque, c.sd[1]),
        ("velocity", c.velocity, 0.0),
    ];
    for (name, x, sd) in values {
        for (m, v) in [(&mut e.params, x), (&mut e.uncertainty, sd)] {
            let entry = m.entry(name).or_insert_with(|| json!([]));
            if let Some(a) = entry.as_array_mut() {
                a.insert(i.min(a.len()), json!(v));
            }
        }
    }
}

/// The Stribeck hump's column on joint `j` while it moves: exp(−(v/v_s)²)·sgn(v)/g.
fn hump(sig: &Signals, j: usize, g: f64, vs: f64) -> Vec<f64> {
    sig.v[j]
        .iter()
        .map(|&v| {
            if v.abs() > REST_V {
                (-(v / vs).powi(2)).exp() * (v / SIGN_V).tanh() / g
            } else {
                0.0
            }
        })
        .collect()
}

/// The dry friction the refinement starts from: Coulomb friction on every joint that has dry
/// friction. A Stribeck curve keeps its sliding level; load friction μ·|τ| becomes the Coulomb
/// torque of its mean over the moving training samples. The richer curves then have to earn
/// their place through the re-simulation (`dry_friction`). Returns the set and the joints on
/// which the regression found load friction (only there is it tried again: beside Coulomb
/// friction it is confounded, `identify::confounders`).
fn coulomb_first(
    mut set: Vec<IdentifiedEffect>,
    sig: &Signals,
    sp: &Splits,
) -> (Vec<IdentifiedEffect>, Vec<usize>) {
    let mut load_joints = Vec::new();
    for j in 0..DOF {
        if let Some(sc) = get_raw(&set, "stribeck", "coulomb_torque", j) {
            remove_joint(&mut set, "stribeck", j);
            set_value(&mut set, Kind::Coulomb, j, sc, 0.0);
        }
        if let Some(mu) = get_raw(&set, "load_friction", "coeff", j) {
            load_joints.push(j);
            remove_joint(&mut set, "load_friction", j);
            let moving: Vec<usize> = sp.train().filter(|&t| sig.v[j][t].abs() > REST_V).collect();
            let mean_tau = moving.iter().map(|&t| sig.tau[j][t].abs()).sum::<f64>()
                / moving.len().max(1) as f64;
            let tc = get_raw(&set, "coulomb", "torque", j).unwrap_or(0.0) + mu * mean_tau;
            set_value(&mut set, Kind::Coulomb, j, tc, 0.0);
        }
    }
    (set, load_joints)
}

/// One dry-friction alternative re-simulated: the set with it on `joints`, and its current.
struct Scored<'a> {
    dry: Dry,
    current: Vec<[f64; DOF]>,
    set: &'a [IdentifiedEffect],
    joints: &'a [usize],
}

/// A joint's dry-friction alternatives, simplest first.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Dry {
    Coulomb,
    Stribeck,
    Load,
    CoulombLoad,
}

impl Dry {
    fn complexity(self) -> usize {
        match self {
            Dry::Coulomb => 0,
            Dry::Stribeck | Dry::Load => 1,
            Dry::CoulombLoad => 2,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Dry::Coulomb => "Coulomb friction",
            Dry::Stribeck => "a Stribeck curve",
            Dry::Load => "load friction",
            Dry::CoulombLoad => "Coulomb and load friction",
        }
    }
}

/// Dry friction decided through the re-simulation. The regression sees the dry friction
/// through the nominal simulator's motion, where a breakaway hump, a load dependence and a
/// higher Coulomb level with more viscous friction look alike; the re-simulated residual has
/// the friction's own effect on the motion in it. From the Coulomb friction of
/// [`coulomb_first`], each moving joint's alternatives are fitted on the re-simulated residual
/// and re-simulated (all joints of one alternative together):
///
/// - a Stribeck hump (the velocity scale of `identify::STRIBECK_VS` that fits best), proposed
///   only where it lowers the residual's validation MAE on both halves by [`REFINE_GAIN`] with
///   a plausible breakaway ratio (`plausible::STRIBECK_RATIO`);
/// - load friction instead of the Coulomb torque, and beside it, on the joints where the
///   regression found load friction.
///
/// Each joint takes the simplest alternative whose re-simulated training current is within
/// [`MIN_GAIN`] of the best one's, and a note names the experiment that would separate a close
/// call.
fn dry_friction<E: Send, F, R>(
    rf: &Refiner<F, R>,
    set: Vec<IdentifiedEffect>,
    sim: Resimulated,
    load_joints: &[usize],
) -> Result<(Vec<IdentifiedEffect>, Resimulated, Vec<String>, bool), E>
where
    F: Fn(&str, &str, usize) -> [f64; 2] + Sync,
    R: Fn(&[IdentifiedEffect]) -> Result<Resimulated, E> + Sync,
{
    let (sig, sp, k, joints) = (rf.sig, rf.sp, &rf.k, &rf.joints);
    let (range, resim, min_gain) = (&rf.range, &rf.resim, &rf.min_gain);
    let current = &sim.0;
    let g_of = |j: usize| k[j] * get(&set, "torque_constant", "scale", j).unwrap_or(1.0);
    let v = sp.val();
    let mid = v.start + v.len() / 2;
    // Per alternative: the set with every joint's proposal, and which joints it changed.
    let mut alt: Vec<(Dry, Vec<IdentifiedEffect>, Vec<usize>)> =
        [Dry::Stribeck, Dry::Load, Dry::CoulombLoad]
            .into_iter()
            .map(|d| (d, set.clone(), Vec::new()))
            .collect();
    for j in (0..DOF).filter(|&j| joints.moving[j]) {
        let Some(tc0) = get_raw(&set, "coulomb", "torque", j) else {
            continue;
        };
        let g = g_of(j);
        let cur_j: Vec<f64> = current.iter().map(|c| c[j]).collect();
        let r: Vec<f64> = (0..sig.n).map(|t| sig.y[j][t] - cur_j[t]).collect();
        let coulomb = columns(sig, &set, j, &cur_j, g, Kind::Coulomb);
        let halves = |cols: &[Vec<f64>], r: &[f64]| -> Option<([f64; 2], Vec<f64>)> {
            let th = lstsq(cols, r, sp.fit())?;
            Some((
                [
                    mae(cols, &th, r, v.start..mid),
                    mae(cols, &th, r, mid..v.end),
                ],
                th,
            ))
        };
        let Some((base, _)) = halves(&coulomb, &r) else {
            continue;
        };
        // A Stribeck hump on the Coulomb level.
        let smax = range("stribeck", "static_torque", j)[1];
        let best = STRIBECK_VS
            .iter()
            .filter_map(|&vs| {
                let mut cols = coulomb.clone();
                cols.push(hump(sig, j, g, vs));
                let (h, th) = halves(&cols, &r)?;
                let (tc, dh) = (tc0 + th[0], th[2]);
                let ok = (0..2).all(|i| h[i] < base[i] * (1.0 - REFINE_GAIN))
                    && base[0] + base[1] - h[0] - h[1] > 2.0 * min_gain[j]
                    && tc > 0.0
                    && dh > 0.0
                    && tc + dh <= smax
                    && (tc + dh) / tc <= STRIBECK_RATIO[1];
                ok.then_some((vs, h[0] + h[1], cols))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((vs, _, cols)) = best {
            if let Some(th) = lstsq(&cols, &r, sp.train()) {
                let sd = bootstrap(&cols, &r, sp, 20, 4545 + j as u64);
                let tc = tc0 + th[0];
                let curve = Curve {
                    static_torque: tc + th[2].max(0.0),
                    coulomb_torque: tc.max(0.0),
                    velocity: vs,
                    sd: [sd[0].hypot(sd[2]), sd[0]],
                };
                set_stribeck(&mut alt[0].1, j, curve);
                alt[0].2.push(j);
            }
        }
        if !load_joints.contains(&j) {
            continue;
        }
        let load = columns(sig, &set, j, &cur_j, g, Kind::Load);
        let mu_max = range("load_friction", "coeff", j)[1];
        // Load friction instead of the Coulomb torque: the residual with that torque put back.
        let r_wo: Vec<f64> = (0..sig.n)
            .map(|t| r[t] + tc0 * (coulomb[0][t] + coulomb[1][t]))
            .collect();
        let cols = vec![load[0].clone(), coulomb[1].clone()];
        if let Some(th) = lstsq(&cols, &r_wo, sp.train()) {
            if th[0] > 0.0 && th[0] <= mu_max {
                let sd = bootstrap(&cols, &r_wo, sp, 20, 4747 + j as u64);
                let a = &mut alt[1].1;
                remove_joint(a, "coulomb", j);
                set_value(a, Kind::Load, j, th[0], sd[0]);
                alt[1].2.push(j);
            }
        }
        // And beside it.
        let mut cols = coulomb.clone();
        cols.push(load[0].clone());
        if let Some(th) = lstsq(&cols, &r, sp.train()) {
            if th[2] > 0.0 && th[2] <= mu_max && tc0 + th[0] > 0.0 {
                let sd = bootstrap(&cols, &r, sp, 20, 4848 + j as u64);
                let a = &mut alt[2].1;
                set_value(a, Kind::Coulomb, j, tc0 + th[0], sd[0]);
                set_value(a, Kind::Load, j, th[2], sd[2]);
                alt[2].2.push(j);
            }
        }
    }
    // Re-simulate each alternative that changed a joint.
    let mut scored: Vec<Scored> = Vec::new();
    for (dry, set, joints) in &alt {
        if !joints.is_empty() {
            scored.push(Scored {
                dry: *dry,
                current: resim(set)?.0,
                set,
                joints,
            });
        }
    }
    let mut out = set.clone();
    let mut changed = false;
    let mut notes = Vec::new();
    for j in 0..DOF {
        let mut options: Vec<(Dry, f64)> = vec![(Dry::Coulomb, train_mae(&sig.y, current, sp, j))];
        for sc in scored.iter().filter(|sc| sc.joints.contains(&j)) {
            options.push((sc.dry, train_mae(&sig.y, &sc.current, sp, j)));
        }
        if options.len() == 1 {
            continue;
        }
        let best = options.iter().map(|o| o.1).fold(f64::INFINITY, f64::min);
        let pick = options
            .iter()
            .filter(|o| o.1 <= best * (1.0 + MIN_GAIN) || o.1 - best <= MIN_GAIN_ABS)
            .min_by(|a, b| {
                a.0.complexity()
                    .cmp(&b.0.complexity())
                    .then(a.1.total_cmp(&b.1))
            })
            .copied()
            .unwrap_or(options[0]);
        let close: Vec<String> = options
            .iter()
            .filter(|o| o.0 != pick.0 && o.1 <= best * (1.0 + MIN_GAIN))
            .map(|o| format!("{} {:.4} A", o.0.name(), o.1))
            .collect();
        if pick.0 != Dry::Coulomb {
            changed = true;
            let a = scored
                .iter()
                .find(|sc| sc.dry == pick.0)
                .expect("a picked alternative was scored")
                .set;
            for kind in ["coulomb", "stribeck", "load_friction"] {
                remove_joint(&mut out, kind, j);
            }
            copy_joint(&mut out, a, j);
        }
        let all: Vec<String> = options
            .iter()
            .map(|o| format!("{} {:.4}", o.0.name(), o.1))
            .collect();
        let mut note = format!(
            "joint {j}: dry friction through the re-simulation: {} (training re-sim MAE [A]: {})",
            pick.0.name(),
            all.join(", ")
        );
        if !close.is_empty() {
            note.push_str(&format!(
                "; {} {} it as well and the simpler is reported: slow constant-velocity sweeps \
                 under two loads (`--excitation friction-sweeps`) would separate them",
                close.join(", "),
                if close.len() == 1 {
                    "re-simulates"
                } else {
                    "re-simulate"
                }
            ));
        }
        if pick.0 != Dry::Coulomb || !close.is_empty() {
            notes.push(note);
        }
    }
    let sim = if changed { resim(&out)? } else { sim };
    Ok((out, sim, notes, changed))
}

/// Copy joint `j`'s dry friction (Coulomb, Stribeck, load) from `from` into `set`.
fn copy_joint(set: &mut Vec<IdentifiedEffect>, from: &[IdentifiedEffect], j: usize) {
    if let (Some(st), Some(sc), Some(vs)) = (
        get_raw(from, "stribeck", "static_torque", j),
        get_raw(from, "stribeck", "coulomb_torque", j),
        get_raw(from, "stribeck", "velocity", j),
    ) {
        let sd = |p: &str| uncertainty(from, "stribeck", p, j).unwrap_or(0.0);
        let curve = Curve {
            static_torque: st,
            coulomb_torque: sc,
            velocity: vs,
            sd: [sd("static_torque"), sd("coulomb_torque")],
        };
        set_stribeck(set, j, curve);
    }
    for kind in [Kind::Coulomb, Kind::Load] {
        if let Some(x) = get_raw(from, kind.effect(), kind.param(), j) {
            let sd = uncertainty(from, kind.effect(), kind.param(), j).unwrap_or(0.0);
            set_value(set, kind, j, x, sd);
        }
    }
}

/// The standard deviation of `kind.param` on joint `j` in `set`.
fn uncertainty(set: &[IdentifiedEffect], kind: &str, param: &str, j: usize) -> Option<f64> {
    let e = set.iter().find(|e| e.kind == kind)?;
    let i = e.joints.iter().position(|x| *x == j)?;
    e.uncertainty.get(param)?.as_array()?.get(i)?.as_f64()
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

    #[test]
    fn a_stribeck_curve_moves_with_its_coulomb_level_and_its_hump() {
        let mut set = vec![effect("coulomb", vec![0], "torque", vec![3.0])];
        let curve = Curve {
            static_torque: 5.0,
            coulomb_torque: 3.2,
            velocity: 0.05,
            sd: [0.1, 0.1],
        };
        set_stribeck(&mut set, 1, curve);
        // Joint 1's Coulomb level is its curve's sliding level.
        assert_eq!(get(&set, "coulomb", "torque", 1), Some(3.2));
        assert!((get(&set, "stribeck", "hump", 1).unwrap() - 1.8).abs() < 1e-12);
        // A Coulomb correction moves the whole curve; a hump correction the static level.
        set_value(&mut set, Kind::Coulomb, 1, 3.0, 0.1);
        assert!((get_raw(&set, "stribeck", "static_torque", 1).unwrap() - 4.8).abs() < 1e-12);
        set_value(&mut set, Kind::Hump, 1, 1.0, 0.1);
        assert_eq!(get_raw(&set, "stribeck", "static_torque", 1), Some(4.0));
        assert_eq!(get_raw(&set, "coulomb", "torque", 1), None);
        // A hump of zero leaves Coulomb friction at the sliding level.
        set_value(&mut set, Kind::Hump, 1, 0.0, 0.0);
        assert!(!has_stribeck(&set, 1));
        assert_eq!(get_raw(&set, "coulomb", "torque", 1), Some(3.0));
        assert_eq!(set.iter().filter(|e| e.kind == "stribeck").count(), 0);
    }

    #[test]
    fn a_joint_leaves_every_parameter_of_a_multi_parameter_effect() {
        let mut set = Vec::new();
        for (j, st) in [(1, 5.0), (2, 3.5)] {
            let curve = Curve {
                static_torque: st,
                coulomb_torque: st - 1.0,
                velocity: 0.05,
                sd: [0.0, 0.0],
            };
            set_stribeck(&mut set, j, curve);
        }
        remove_joint(&mut set, "stribeck", 1);
        assert_eq!(set[0].joints, vec![2]);
        for p in ["static_torque", "coulomb_torque", "velocity"] {
            assert_eq!(set[0].params[p].as_array().unwrap().len(), 1, "{p}");
        }
        assert_eq!(get_raw(&set, "stribeck", "static_torque", 2), Some(3.5));
        let mut copy = Vec::new();
        copy_joint(&mut copy, &set, 2);
        assert_eq!(get_raw(&copy, "stribeck", "coulomb_torque", 2), Some(2.5));
    }
}
