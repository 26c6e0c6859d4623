//! Sim-to-real gap diagnosis of a paired recording: where the gap lies (joints, motion regimes,
//! lag, motion), which unmodelled effect causes it (grey-box terms per joint, forward selection
//! with a held-out stopping rule, bootstrap uncertainties), and how far it shrinks (held-out
//! current MAE before/after; the identified effects re-simulated through the twin machinery).
//!
//! The diagnosis never reads the recording's effects file: only the signals.

pub mod bench;
mod features;
mod identify;
mod linalg;
mod locate;
pub mod policy;
pub mod report;
mod signals;

use rayon::prelude::*;
use serde::Serialize;
use serde_json::{json, Map, Value};

use crate::actuator::{EffectKind, Effects};
use crate::collect::replay_config;
use crate::config::Config;
use crate::hardware::{Hardware, JointCommand};
use crate::record::paired::PairedRecording;
use crate::robot::{ModelName, RobotModel, DOF};
use crate::twin::Twin;
use features::{ModelFeatures, Term};
use identify::{select_joint, select_motion, Candidate, JointFit, MotionFit};
pub use locate::Where;
use signals::{Signals, Splits};

#[derive(Debug, thiserror::Error)]
pub enum GapError {
    #[error("recording too short: {seconds:.1} s of data, the diagnosis needs at least {min:.0} s (20 % of it is held out)")]
    TooShort { seconds: f64, min: f64 },
    #[error("unknown robot model '{0}' in the recording")]
    Model(String),
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error("re-simulation: {0}")]
    Resim(String),
    #[error("{0}")]
    Io(String),
}

/// A fitted slope must depart from the documented drive gain by more than this (and 3 σ) to be
/// reported as a torque-constant error: smaller departures are confounded with mass terms.
pub const TORQUE_CONSTANT_MIN: f64 = 0.05;

/// Minimum recording length (s).
pub const MIN_SECONDS: f64 = 30.0;

/// One identified effect (CONTRACT §5 names).
#[derive(Debug, Clone, Serialize)]
pub struct IdentifiedEffect {
    pub kind: String,
    pub joints: Vec<usize>,
    pub params: Map<String, Value>,
    /// One standard deviation per parameter value (bootstrap).
    pub uncertainty: Map<String, Value>,
    pub heldout_mae_before: f64,
    pub heldout_mae_after: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Shrink {
    pub current_mae_nominal: f64,
    pub current_mae_before: f64,
    pub current_mae_after: f64,
    pub shrink: f64,
    pub resim_current_mae_after: f64,
    pub resim_shrink: f64,
    pub q_mae_before: f64,
    pub q_mae_after: f64,
    pub per_joint: Vec<Value>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    #[serde(rename = "where")]
    pub where_: Where,
    pub effects: Vec<IdentifiedEffect>,
    pub shrink: Shrink,
    /// Held-out residual std per joint after the identified effects (A): the noise floor.
    pub noise_floor: [f64; DOF],
    /// What could not be identified, and why.
    pub notes: Vec<String>,
    pub effects_toml: String,
    pub samples: usize,
    pub seconds: f64,
    pub model: String,
    pub hardware: String,
    pub wall_s: f64,
    /// 15 s of the held-out part for the report's figure (not in the JSON).
    #[serde(skip)]
    pub traces: Traces,
}

/// Time series for plotting: t, and per joint hardware current, calibrated baseline, re-simulation.
#[derive(Debug, Clone, Default)]
pub struct Traces {
    pub t: Vec<f64>,
    pub hardware: Vec<Vec<f64>>,
    pub calibrated: Vec<Vec<f64>>,
    pub resim: Vec<Vec<f64>>,
}

fn vals(v: &[f64]) -> Value {
    json!(v)
}

/// Diagnose a paired recording against the nominal simulator of `cfg`.
pub fn diagnose(rec: &PairedRecording, cfg: &Config) -> Result<Diagnosis, GapError> {
    let start = std::time::Instant::now();
    let seconds = rec.duration();
    if seconds < MIN_SECONDS {
        return Err(GapError::TooShort {
            seconds,
            min: MIN_SECONDS,
        });
    }
    let model_name: ModelName = rec
        .info
        .model
        .parse()
        .map_err(|_| GapError::Model(rec.info.model.clone()))?;
    let model = RobotModel::builtin(model_name);
    let sig = Signals::from(rec, &model);
    let sp = Splits::new(sig.n, (rec.info.rate_hz as usize).min(sig.n / 10));
    let k = rec.info.k_drive;
    let mf = ModelFeatures::new(&sig, &model);

    let where_ = locate::locate(&sig, &sp, &k);
    // The command delay is read off the motion first (it moves the joints; a current lag does not).
    let calib: Vec<f64> = (0..DOF).map(|j| where_.calibration[j][0]).collect();
    let delays: Vec<Option<f64>> = (0..DOF)
        .into_par_iter()
        .map(|j| {
            if calib[j] > 0.0 {
                identify::motion_delay(&sig, j, calib[j], cfg.sim.kp[j], &sp)
            } else {
                None
            }
        })
        .collect();
    let delays = common_delay(delays);
    let fits: Vec<JointFit> = (0..DOF)
        .into_par_iter()
        .map(|j| select_joint(&sig, &mf, j, &sp, delays[j]))
        .collect();
    let motions: Vec<MotionFit> = (0..DOF)
        .into_par_iter()
        .map(|j| {
            select_motion(
                &sig,
                j,
                fits[j].theta[0],
                cfg.sim.kp[j],
                fits[j].model.delay,
                &sp,
            )
        })
        .collect();
    // Motion effects (backlash, softer gains) also shape the drive torque. Re-simulate the
    // commands with them and explain the current against that torque, so the current channel
    // does not invent terms for what the motion effects already account for.
    let mut sig = sig;
    let fits = if motions
        .iter()
        .any(|m| m.backlash.is_some() || m.kp_scale.is_some())
    {
        let mut noop = Vec::new();
        let (_, motion_tomls) = assemble(&fits, &motions, &k, cfg, &mut noop, true);
        let fx = Effects::parse(&motion_tomls.join("\n"), "<motion effects>")
            .map_err(|e| GapError::Resim(e.to_string()))?;
        let rcfg = replay_config(cfg, model_name, rec.samples[0].cmd_q);
        let mut tw = Twin::new(&rcfg, fx, 0).map_err(|e| GapError::Resim(e.to_string()))?;
        for (n, s) in rec.samples.iter().enumerate() {
            let st = tw
                .exchange(&JointCommand {
                    q: s.cmd_q,
                    qd: s.cmd_qd,
                })
                .map_err(|e| GapError::Resim(e.to_string()))?;
            let tau = tw.world().tau();
            for j in 0..DOF {
                sig.tau[j][n] = tau[j];
                sig.sim_q[j][n] = st.q[j];
            }
        }
        // Against the simulation with the motion effects, a dead band no longer looks like a delay.
        let delays: Vec<Option<f64>> = (0..DOF)
            .into_par_iter()
            .map(|j| {
                if calib[j] > 0.0 {
                    identify::motion_delay(&sig, j, calib[j], cfg.sim.kp[j], &sp)
                } else {
                    None
                }
            })
            .collect();
        let delays = common_delay(delays);
        (0..DOF)
            .into_par_iter()
            .map(|j| select_joint(&sig, &mf, j, &sp, delays[j]))
            .collect()
    } else {
        fits
    };

    let mut notes = Vec::new();
    for f in &fits {
        if !f.moving {
            notes.push(format!("joint {}: no motion (|q̇| ≤ 0.05 rad/s): friction, delay, armature and ripple cannot be identified on it", f.joint));
        }
    }
    let (effects, toml_effects) = assemble(&fits, &motions, &k, cfg, &mut notes, false);
    let noise_floor: [f64; DOF] = std::array::from_fn(|j| fits[j].residual_std);
    let mut all = toml_effects.clone();
    let noisy: Vec<usize> = (0..DOF).filter(|&j| noise_floor[j] > 1e-3).collect();
    if !noisy.is_empty() {
        all.push(format!(
            "[[effect]]\nkind = \"current_noise\"\njoints = {:?}\nstd = [{}]\nquantum = [{}]\n",
            noisy,
            noisy
                .iter()
                .map(|&j| format!("{:.6}", noise_floor[j]))
                .collect::<Vec<_>>()
                .join(", "),
            noisy
                .iter()
                .map(|&j| format!("{:.6}", quantum(&sig.y[j])))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let effects_toml = all.join("\n");

    // Re-simulate the recorded commands through the nominal simulator plus the identified
    // effects (without the noise, which only adds to any MAE).
    let resim_text = toml_effects.join("\n");
    let identified =
        Effects::parse(&resim_text, "<identified>").map_err(|e| GapError::Resim(e.to_string()))?;
    let rcfg = replay_config(cfg, model_name, rec.samples[0].cmd_q);
    let mut twin = Twin::new(&rcfg, identified, 0).map_err(|e| GapError::Resim(e.to_string()))?;
    let mut resim_i = vec![[0.0; DOF]; sig.n];
    let mut resim_q = vec![[0.0; DOF]; sig.n];
    for (n, s) in rec.samples.iter().enumerate() {
        let st = twin
            .exchange(&JointCommand {
                q: s.cmd_q,
                qd: s.cmd_qd,
            })
            .map_err(|e| GapError::Resim(e.to_string()))?;
        resim_i[n] = st.current;
        resim_q[n] = st.q;
    }
    let held = sp.held();
    let hn = held.len().max(1) as f64;
    let mut per_joint = Vec::new();
    let (mut nom, mut before, mut after, mut rs, mut qb, mut qa) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for j in 0..DOF {
        let nom_j = held
            .clone()
            .map(|t| (sig.y[j][t] - sig.tau[j][t] / k[j]).abs())
            .sum::<f64>()
            / hn;
        let rs_j = held
            .clone()
            .map(|t| (sig.y[j][t] - resim_i[t][j]).abs())
            .sum::<f64>()
            / hn;
        let qb_j = held
            .clone()
            .map(|t| (sig.q[j][t] - rec.samples[t].sim_q[j]).abs())
            .sum::<f64>()
            / hn;
        let qa_j = held
            .clone()
            .map(|t| (sig.q[j][t] - resim_q[t][j]).abs())
            .sum::<f64>()
            / hn;
        per_joint.push(json!({"joint": j, "current_mae_nominal": nom_j, "current_mae_before": fits[j].held_mae_calibrated,
            "current_mae_after": fits[j].held_mae_final, "resim_current_mae_after": rs_j, "q_mae_before": qb_j, "q_mae_after": qa_j}));
        nom += nom_j / DOF as f64;
        before += fits[j].held_mae_calibrated / DOF as f64;
        after += fits[j].held_mae_final / DOF as f64;
        rs += rs_j / DOF as f64;
        qb += qb_j / DOF as f64;
        qa += qa_j / DOF as f64;
    }
    let shrink = Shrink {
        current_mae_nominal: nom,
        current_mae_before: before,
        current_mae_after: after,
        shrink: if before > 0.0 {
            1.0 - after / before
        } else {
            0.0
        },
        resim_current_mae_after: rs,
        resim_shrink: if before > 0.0 { 1.0 - rs / before } else { 0.0 },
        q_mae_before: qb,
        q_mae_after: qa,
        per_joint,
    };
    let tr_range = sp.train_end..(sp.train_end + (15.0 / sig.dt) as usize).min(sig.n);
    let traces = Traces {
        t: tr_range.clone().map(|k| k as f64 * sig.dt).collect(),
        hardware: (0..DOF)
            .map(|j| tr_range.clone().map(|k| sig.y[j][k]).collect())
            .collect(),
        calibrated: (0..DOF)
            .map(|j| {
                tr_range
                    .clone()
                    .map(|k| where_.calibration[j][0] * sig.tau[j][k] + where_.calibration[j][1])
                    .collect()
            })
            .collect(),
        resim: (0..DOF)
            .map(|j| tr_range.clone().map(|k| resim_i[k][j]).collect())
            .collect(),
    };
    Ok(Diagnosis {
        traces,
        where_,
        effects,
        shrink,
        noise_floor,
        notes,
        effects_toml,
        samples: sig.n,
        seconds,
        model: rec.info.model.clone(),
        hardware: rec.info.hardware.clone(),
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// A command delay belongs to the controller's pipeline, which all joints share: a delay seen in
/// the motion of fewer than `MIN_DELAY_JOINTS` joints is another effect's signature (a dead band
/// also makes a joint trail) and is dropped.
pub const MIN_DELAY_JOINTS: usize = 3;

fn common_delay(d: Vec<Option<f64>>) -> Vec<Option<f64>> {
    if d.iter().filter(|x| x.is_some()).count() >= MIN_DELAY_JOINTS {
        d
    } else {
        vec![None; d.len()]
    }
}

/// The smallest step between distinct current values (the sensor's quantum), 0 if none.
fn quantum(y: &[f64]) -> f64 {
    let mut v: Vec<f64> = y.iter().take(20000).copied().collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    let mut q = f64::INFINITY;
    for w in v.windows(2) {
        let d = w[1] - w[0];
        if d > 1e-9 {
            q = q.min(d);
        }
    }
    if q.is_finite() && q > 1e-5 {
        // Only a real grid if values are multiples of it.
        let on_grid = y
            .iter()
            .take(2000)
            .all(|x| ((x / q) - (x / q).round()).abs() < 1e-3);
        if on_grid {
            return q;
        }
    }
    0.0
}

struct Acc {
    joints: Vec<usize>,
    params: Vec<(String, Vec<f64>)>,
    sd: Vec<(String, Vec<f64>)>,
    before: Vec<f64>,
    after: Vec<f64>,
}

impl Acc {
    fn new() -> Self {
        Acc {
            joints: vec![],
            params: vec![],
            sd: vec![],
            before: vec![],
            after: vec![],
        }
    }
    fn push(&mut self, j: usize, vals: &[(&str, f64, f64)], before: f64, after: f64) {
        self.joints.push(j);
        for (name, v, s) in vals {
            match self.params.iter_mut().find(|(n, _)| n == name) {
                Some((_, list)) => list.push(*v),
                None => self.params.push((name.to_string(), vec![*v])),
            }
            match self.sd.iter_mut().find(|(n, _)| n == name) {
                Some((_, list)) => list.push(*s),
                None => self.sd.push((name.to_string(), vec![*s])),
            }
        }
        self.before.push(before);
        self.after.push(after);
    }
}

/// Turn per-joint fits into effects (JSON entries and TOML tables).
/// `motion_only`: just the backlash and controller-gain tables (for the intermediate re-simulation).
fn assemble(
    fits: &[JointFit],
    motions: &[MotionFit],
    k: &[f64; DOF],
    cfg: &Config,
    notes: &mut Vec<String>,
    motion_only: bool,
) -> (Vec<IdentifiedEffect>, Vec<String>) {
    use std::collections::BTreeMap;
    let mut acc: BTreeMap<EffectKind, Acc> = BTreeMap::new();
    let mut payloads: Vec<(Vec<f64>, Vec<f64>, f64, f64)> = Vec::new();
    let mut link: BTreeMap<usize, (f64, f64, f64, f64)> = BTreeMap::new();
    for f in fits {
        let j = f.joint;
        let (a_fit, sa) = (f.theta[0], f.theta_std[0]);
        // The slope converts current-unit coefficients to torque; on a joint whose τ^sim barely
        // varies it is not identifiable and the documented drive gain is used instead.
        let slope_ok = f.moving && a_fit > 0.0 && sa < 0.1 * a_fit;
        let a = if slope_ok { a_fit } else { 1.0 / k[j] };
        if !slope_ok && f.moving {
            notes.push(format!("joint {j}: τ^sim too small to identify the current/torque slope (fit {a_fit:.4} ± {sa:.4} A/N·m); torque_constant not identifiable, the documented drive gain is used"));
        }
        // Column offsets of each term.
        let mut col = 2;
        let mut offsets = Vec::new();
        for t in &f.model.terms {
            offsets.push(col);
            col += t.columns();
        }
        let step_of = |c: Candidate| {
            f.steps
                .iter()
                .find(|s| s.what == c)
                .map(|s| (s.held_before, s.held_after))
                .unwrap_or((f64::NAN, f64::NAN))
        };
        let coulomb_idx = f.model.terms.iter().position(|t| *t == Term::Coulomb);
        let stribeck = f
            .model
            .terms
            .iter()
            .position(|t| matches!(t, Term::Stribeck(_)));
        for (ti, t) in f.model.terms.iter().enumerate() {
            let o = offsets[ti];
            let (hb, ha) = step_of(Candidate::Term(*t));
            let th = f.theta[o] / a;
            let sd = f.theta_std[o] / a.abs();
            match *t {
                Term::Coulomb if stribeck.is_none() => acc
                    .entry(EffectKind::Coulomb)
                    .or_insert_with(Acc::new)
                    .push(j, &[("torque", th.abs(), sd)], hb, ha),
                Term::Coulomb => {}
                Term::Stribeck(vs) => {
                    let oc = offsets[coulomb_idx.unwrap_or(ti)];
                    let tc = f.theta[oc] / a;
                    let (hb0, _) = step_of(Candidate::Term(Term::Coulomb));
                    acc.entry(EffectKind::Stribeck)
                        .or_insert_with(Acc::new)
                        .push(
                            j,
                            &[
                                ("static_torque", (tc + th).max(0.0), sd),
                                ("coulomb_torque", tc.max(0.0), f.theta_std[oc] / a.abs()),
                                ("velocity", vs, 0.0),
                            ],
                            hb0,
                            ha,
                        );
                }
                Term::Viscous => acc
                    .entry(EffectKind::Viscous)
                    .or_insert_with(Acc::new)
                    .push(j, &[("coeff", th.max(0.0), sd)], hb, ha),
                Term::Load => acc
                    .entry(EffectKind::LoadFriction)
                    .or_insert_with(Acc::new)
                    .push(j, &[("coeff", th.max(0.0), sd)], hb, ha),
                Term::Ripple(c) => {
                    let amp = (f.theta[o].hypot(f.theta[o + 1])) / a;
                    acc.entry(EffectKind::Ripple).or_insert_with(Acc::new).push(
                        j,
                        &[("amplitude", amp, sd), ("cycles_per_rev", c, 0.0)],
                        hb,
                        ha,
                    )
                }
                Term::Armature => {
                    let inertia = (cfg.sim.armature[j] + th).max(0.0);
                    acc.entry(EffectKind::Armature)
                        .or_insert_with(Acc::new)
                        .push(j, &[("inertia", inertia, sd)], hb, ha)
                }
                Term::LinkMass(i) => {
                    let e = link.entry(i).or_insert((0.0, 0.0, hb, ha));
                    let w = 1.0 / (sd * sd).max(1e-12);
                    e.0 += w * (1.0 + th);
                    e.1 += w;
                }
                Term::Payload => {
                    let v: Vec<f64> = vec![f.theta[o] / a, 0.0, 0.0, 0.0];
                    let s: Vec<f64> = vec![f.theta_std[o] / a.abs(), 1.0, 1.0, 1.0];
                    payloads.push((v, s, hb, ha));
                }
            }
        }
        if f.model.delay > 0.0 {
            let (hb, ha) = step_of(Candidate::Delay(f.model.delay));
            acc.entry(EffectKind::Delay).or_insert_with(Acc::new).push(
                j,
                &[("seconds", f.model.delay * cfg.sim.dt(), 0.5e-3)],
                hb,
                ha,
            );
        }
        if f.model.lag > 0.0 {
            let (hb, ha) = step_of(Candidate::Lag(f.model.lag));
            acc.entry(EffectKind::CurrentLag)
                .or_insert_with(Acc::new)
                .push(j, &[("time_constant", f.model.lag, 0.0005)], hb, ha);
        }
        // Torque constant: the fitted slope against the documented drive gain.
        let scale = 1.0 / (a * k[j]);
        let sd_scale = sa / (a * a * k[j]);
        if slope_ok {
            if (scale - 1.0).abs() > (3.0 * sd_scale).max(TORQUE_CONSTANT_MIN) {
                acc.entry(EffectKind::TorqueConstant)
                    .or_insert_with(Acc::new)
                    .push(
                        j,
                        &[("scale", scale, sd_scale)],
                        f.held_mae_calibrated,
                        f.held_mae_calibrated,
                    );
            }
        }
    }
    if motion_only {
        acc.clear();
        payloads.clear();
        link.clear();
    }
    for (i, (ws, w, hb, ha)) in &link {
        acc.entry(EffectKind::LinkMass)
            .or_insert_with(Acc::new)
            .push(*i, &[("scale", ws / w, (1.0 / w).sqrt())], *hb, *ha);
    }
    // Like the delay, the low-level position loop is the controller's: softer gains seen on fewer
    // than MIN_DELAY_JOINTS joints are another effect's trace (stick-slip also makes a joint trail).
    let gain_joints = motions
        .iter()
        .filter(|m| {
            m.kp_scale
                .map(|(s, _)| (0.2..=3.0).contains(&s))
                .unwrap_or(false)
        })
        .count();
    let gains_common = gain_joints >= MIN_DELAY_JOINTS;
    if gain_joints > 0 && !gains_common {
        notes.push(format!("softer/stiffer position loop seen on only {gain_joints} joint(s): not reported as controller_gains"));
    }
    for m in motions {
        if let Some((w, s)) = m.backlash {
            if w > 0.0 {
                acc.entry(EffectKind::Backlash)
                    .or_insert_with(Acc::new)
                    .push(m.joint, &[("width", w, s)], m.held_before, m.held_after);
            }
        }
        if let Some((s, sd)) = m.kp_scale {
            if s > 3.0 || s < 0.2 {
                notes.push(format!("joint {}: the hardware's position loop tracks like kp × {s:.1} of the simulator PD — outside what the twin's gains model (0.2–3) and not re-simulated", m.joint));
            } else if gains_common && s > 0.0 && s.is_finite() {
                acc.entry(EffectKind::ControllerGains)
                    .or_insert_with(Acc::new)
                    .push(
                        m.joint,
                        &[("kp_scale", s, sd), ("kd_scale", 1.0, 0.0)],
                        m.held_before,
                        m.held_after,
                    );
            }
        }
    }
    if acc.contains_key(&EffectKind::ControllerGains) {
        notes.push("controller_gains: kd_scale is not identifiable from these signals and is reported as 1".into());
    }
    let mut out = Vec::new();
    let mut tomls = Vec::new();
    for (kind, a) in acc {
        let mut params = Map::new();
        let mut unc = Map::new();
        for (n, v) in &a.params {
            params.insert(n.clone(), vals(v));
        }
        for (n, v) in &a.sd {
            unc.insert(n.clone(), vals(v));
        }
        let mut t = format!(
            "[[effect]]\nkind = \"{}\"\njoints = {:?}\n",
            kind.name(),
            a.joints
        );
        for (n, v) in &a.params {
            t += &format!(
                "{n} = [{}]\n",
                v.iter()
                    .map(|x| format!("{x:.6}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        tomls.push(t);
        out.push(IdentifiedEffect {
            kind: kind.name().into(),
            joints: a.joints.clone(),
            params,
            uncertainty: unc,
            heldout_mae_before: a.before.iter().sum::<f64>() / a.before.len() as f64,
            heldout_mae_after: a.after.iter().sum::<f64>() / a.after.len() as f64,
        });
    }
    if !payloads.is_empty() {
        // Inverse-variance average over the joints that selected it.
        let mut est = [0.0; 4];
        let mut sd = [0.0; 4];
        for c in 0..4 {
            let (mut ws, mut w) = (0.0, 0.0);
            for (v, s, _, _) in &payloads {
                let wi = 1.0 / (s[c] * s[c]).max(1e-12);
                ws += wi * v[c];
                w += wi;
            }
            est[c] = ws / w;
            sd[c] = (1.0 / w).sqrt();
        }
        let com = [0.0, 0.0, 0.0];
        let hb = payloads.iter().map(|p| p.2).sum::<f64>() / payloads.len() as f64;
        let ha = payloads.iter().map(|p| p.3).sum::<f64>() / payloads.len() as f64;
        let mut params = Map::new();
        params.insert("mass".into(), json!([est[0]]));
        params.insert("com".into(), json!(com));
        let mut unc = Map::new();
        unc.insert("mass".into(), json!([sd[0]]));
        unc.insert("com".into(), json!([f64::NAN, f64::NAN, f64::NAN]));
        let _ = &sd[1..];
        if est[0] > 0.0 {
            tomls.push(format!(
                "[[effect]]\nkind = \"payload\"\nmass = {:.6}\ncom = [{:.6}, {:.6}, {:.6}]\n",
                est[0], com[0], com[1], com[2]
            ));
            out.push(IdentifiedEffect {
                kind: "payload".into(),
                joints: vec![],
                params,
                uncertainty: unc,
                heldout_mae_before: hb,
                heldout_mae_after: ha,
            });
        } else {
            notes.push(format!(
                "payload term selected but its mass came out negative ({:.3} kg): not reported",
                est[0]
            ));
        }
    }
    (out, tomls)
}
