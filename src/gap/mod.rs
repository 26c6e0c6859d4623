//! Sim-to-real gap diagnosis of a paired recording: where the gap lies (joints, motion regimes,
//! lag, motion), which unmodelled effect causes it (grey-box terms per joint, forward selection
//! with a held-out stopping rule, bootstrap uncertainties), and how far it shrinks (held-out
//! current MAE before/after; the identified effects re-simulated through the twin machinery).
//!
//! The diagnosis never reads the recording's effects file: only the signals.

pub mod bench;
mod confirm;
pub mod excitation;
mod features;
mod groups;
mod identify;
pub mod kinematic;
mod linalg;
mod locate;
pub mod plausible;
pub mod policy;
mod refine;
pub mod report;
mod signals;

use std::collections::BTreeMap;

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
    #[error(
        "recording too short: {seconds:.1} s of data, the diagnosis needs at least {min:.0} \
     s (20 % of it is held out)"
    )]
    TooShort { seconds: f64, min: f64 },
    #[error("unknown robot model '{0}' in the recording")]
    Model(String),
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error("re-simulation: the identified effects do not form an effects file: {0}")]
    Effects(#[from] crate::actuator::EffectsError),
    #[error("re-simulation: {0}")]
    Sim(#[from] crate::sim::SimError),
    #[error("re-simulation: {0}")]
    Hardware(#[from] crate::hardware::HardwareError),
    #[error("collecting a scenario's recording: {0}")]
    Collect(#[from] crate::collect::CollectError),
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("report figure: {0}")]
    Plot(#[from] crate::report::PlotError),
    #[error("policy folder '{path}': {message}")]
    Policy {
        path: std::path::PathBuf,
        message: String,
    },
    #[error("policy folder '{path}': policy.toml: {source}")]
    PolicyToml {
        path: std::path::PathBuf,
        #[source]
        source: toml::de::Error,
    },
    #[error("no .toml scenarios in {0}")]
    NoScenarios(std::path::PathBuf),
    #[error("scenario {path}: {message}")]
    Scenario {
        path: std::path::PathBuf,
        message: String,
    },
}

impl GapError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        GapError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// A fitted slope must depart from the documented drive gain by more than this (and 3 σ) to be
/// reported as a torque-constant error: smaller departures are confounded with mass terms.
pub const TORQUE_CONSTANT_MIN: f64 = 0.05;
/// Passes of refinement and confirmation: another one follows a confirmation that dropped a
/// term.
pub const CONFIRM_PASSES: usize = 2;

/// Minimum recording length (s).
pub const MIN_SECONDS: f64 = 30.0;

/// One identified effect (docs/CONTRACT.md §5 names).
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

impl IdentifiedEffect {
    /// The effect without its `i`-th joint (and that joint's parameter and uncertainty values).
    pub(crate) fn without_joint(&self, i: usize) -> IdentifiedEffect {
        let mut out = self.clone();
        out.joints.remove(i);
        for map in [&mut out.params, &mut out.uncertainty] {
            for v in map.values_mut() {
                if let Some(a) = v.as_array_mut() {
                    if i < a.len() {
                        a.remove(i);
                    }
                }
            }
        }
        out
    }

    /// Its TOML table (docs/CONTRACT.md §5).
    pub fn toml(&self) -> String {
        let num = |v: &Value| v.as_f64().map(|x| format!("{x:.6}")).unwrap_or("0".into());
        let list = |v: &Value| {
            v.as_array()
                .map(|a| a.iter().map(num).collect::<Vec<_>>().join(", "))
                .unwrap_or_default()
        };
        let mut t = format!("[[effect]]\nkind = \"{}\"\n", self.kind);
        if self.kind == "payload" {
            let mass = self.params.get("mass").and_then(|m| m.get(0)).map(num);
            t += &format!("mass = {}\n", mass.unwrap_or("0".into()));
            if let Some(c) = self.params.get("com") {
                t += &format!("com = [{}]\n", list(c));
            }
            return t;
        }
        t += &format!("joints = {:?}\n", self.joints);
        for (name, v) in &self.params {
            t += &format!("{name} = [{}]\n", list(v));
        }
        t
    }
}

/// One identified effect for the unit tests (its values also as its uncertainties).
#[cfg(test)]
fn test_effect(kind: &str, joints: Vec<usize>, param: &str, vals: Vec<f64>) -> IdentifiedEffect {
    let mut params = Map::new();
    params.insert(param.into(), json!(vals));
    IdentifiedEffect {
        kind: kind.into(),
        joints,
        params: params.clone(),
        uncertainty: params,
        heldout_mae_before: 0.0,
        heldout_mae_after: 0.0,
    }
}

/// A set of identified effects as one effects file.
fn effects_text(set: &[IdentifiedEffect]) -> String {
    set.iter()
        .map(IdentifiedEffect::toml)
        .collect::<Vec<_>>()
        .join("\n")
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
    pub per_joint: Vec<JointShrink>,
}

/// One joint's line of [`Shrink`].
#[derive(Debug, Clone, Serialize)]
pub struct JointShrink {
    pub joint: usize,
    pub current_mae_nominal: f64,
    pub current_mae_before: f64,
    pub current_mae_after: f64,
    pub resim_current_mae_after: f64,
    pub q_mae_before: f64,
    pub q_mae_after: f64,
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
    /// The recording's position loop against the simulator's, and which re-simulation ran.
    pub position_loop: kinematic::PositionLoop,
    /// Identified values outside their physically plausible range (`plausible.rs`); empty when
    /// every value is within it.
    pub implausible: Vec<Implausible>,
    /// Per joint and effect kind: whether the recording excites it enough to be identified
    /// (`excitation.rs`).
    pub excitation: Vec<excitation::Excited>,
    /// Confounded effects the recording cannot tell apart (`identify::confounders`).
    pub ambiguous: Vec<Ambiguous>,
    pub samples: usize,
    pub seconds: f64,
    pub model: String,
    pub hardware: String,
    pub wall_s: f64,
    /// 15 s of the held-out part for the report's figure (not in the JSON).
    #[serde(skip)]
    pub traces: Traces,
}

/// Two effects that explain a joint's current equally well on this recording, and the
/// experiment that would separate them.
#[derive(Debug, Clone, Serialize)]
pub struct Ambiguous {
    pub joint: usize,
    /// The effect reported (kind, and the link for a link mass).
    pub chosen: String,
    pub alternative: String,
    pub val_mae_chosen: f64,
    pub val_mae_alternative: f64,
    pub experiment: String,
}

/// The effect name of a confounded term (a link mass names its link).
fn term_name(t: features::Term) -> String {
    use features::Term as T;
    match t {
        T::Coulomb => "coulomb".into(),
        T::Load => "load_friction".into(),
        T::Payload => "payload".into(),
        T::LinkMass(i) => format!("link_mass (link {i})"),
        other => format!("{other:?}"),
    }
}

/// What would tell the two apart.
fn separating_experiment(a: features::Term, b: features::Term) -> String {
    use features::Term as T;
    let friction = |t: T| matches!(t, T::Coulomb | T::Load);
    if friction(a) && friction(b) {
        "slow constant-velocity sweeps of this joint under two different loads (`calm \
         collect-current --excitation friction-sweeps`, once more with a known payload): \
         Coulomb friction stays the same, load friction grows with the transmitted torque"
            .into()
    } else {
        "motions that turn the wrist and swing the forearm with the shoulder held (`calm \
         collect-current --excitation fourier`), or the same recording with a known mass at the \
         flange: a payload loads every gravity joint through the flange position, a link's mass \
         only the joints below that link"
            .into()
    }
}

/// One identified value outside its plausible range, with what it would mean.
#[derive(Debug, Clone, Serialize)]
pub struct Implausible {
    pub kind: String,
    pub joint: usize,
    pub param: String,
    pub value: f64,
    pub range: [f64; 2],
    pub meaning: String,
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

/// Diagnose a paired recording against the nominal simulator of `cfg`. The steps: locate the
/// gap ([`locate::locate`]), fit each joint's current and motion ([`fit_currents`],
/// [`select_motion`]), refit the current against a re-simulation with the motion effects where
/// there are any ([`refit_with_motion_effects`]), turn the fits into effects ([`assemble`]),
/// re-simulate the recording with them ([`resimulate`]) and measure the shrink
/// ([`measure_shrink`]).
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
    let mut sig = Signals::from(rec, &model);
    let sp = Splits::new(sig.n, (rec.info.rate_hz as usize).min(sig.n / 10));
    let k = rec.info.k_drive;
    let mf = ModelFeatures::new(&sig, &model);

    let bounds: [identify::Bounds; DOF] =
        std::array::from_fn(|j| bounds(j, &model, model_name, &k, cfg));
    let where_ = locate::locate(&sig, &sp, &k);
    let calib: Vec<f64> = (0..DOF).map(|j| where_.calibration[j][0]).collect();
    // The simulator's torque and the calibrated baseline on it: what "before" means whatever the
    // position loop turns out to be.
    let tau_sim = sig.tau.clone();
    let moving: [bool; DOF] = std::array::from_fn(|j| sig.moves(j, &sp, true));
    let mut position_loop = kinematic::position_loop(&sig, &sp, &moving);
    // The recording's loop is stiffer than any PD the twin runs: a model-based servo. The
    // current is fitted against the torque of the nominal simulator with such a servo (the
    // torque of the commanded motion and what its feedback adds), and the motion channel
    // compares the recording's motion with the servo's (its own parameter is fitted below).
    let servo_loop: Vec<IdentifiedEffect> = if position_loop.servo {
        kinematic::servo_loop(1.0, position_loop.command_delay, sig.dt)
    } else {
        Vec::new()
    };
    if position_loop.servo {
        let replay = replay_config(cfg, model_name, rec.samples[0].cmd_q);
        let fx = Effects::parse(&effects_text(&servo_loop), "<servo>")?;
        simulate_into(rec, &mut sig, fx, &replay)?;
    }
    let excitation = excitation::assess(&sig, &sp, &model, &k);
    let fits = fit_currents(&sig, &mf, &sp, &calib, cfg, &bounds);
    let motions: Vec<MotionFit> = (0..DOF)
        .into_par_iter()
        .map(|j| {
            let mut m = select_motion(
                &sig,
                j,
                fits[j].theta[0],
                cfg.sim.kp[j],
                fits[j].model.delay,
                &sp,
            );
            if position_loop.servo {
                // A servo's tracking is not a PD's: no PD gain scale to read off it.
                m.kp_scale = None;
            }
            m
        })
        .collect();
    let fits = if motions
        .iter()
        .any(|m| m.backlash.is_some() || m.kp_scale.is_some())
    {
        let replay = replay_config(cfg, model_name, rec.samples[0].cmd_q);
        refit_with_motion_effects(
            rec,
            &mut sig,
            (&fits, &motions),
            &servo_loop,
            &k,
            cfg,
            &replay,
        )?;
        fit_currents(&sig, &mf, &sp, &calib, cfg, &bounds)
    } else {
        fits
    };

    let mut notes = Vec::new();
    for f in &fits {
        if !f.moving {
            notes.push(format!(
                "joint {}: no motion (|q̇| ≤ {} rad/s): friction, delay, armature and ripple \
                 cannot be identified on it",
                f.joint,
                signals::MOVING_V
            ));
        }
    }
    // A payload is one mass on every gravity joint: tested as a group against the torque
    // constants the per-joint slopes would report, when they would report them on two or more
    // of those joints or a joint chose a payload term.
    let tc_joints = groups::GRAVITY_JOINTS
        .iter()
        .filter(|&&j| torque_constant(&fits[j], &k).is_some())
        .count();
    let chose_payload = fits
        .iter()
        .any(|f| f.model.terms.contains(&features::Term::Payload));
    let group = if tc_joints >= 2 || chose_payload {
        groups::payload_group(&sig, &mf, &fits, &sp, &k).map(|mut g| {
            let max = plausible::range("payload", "mass", 5, &model, model_name)
                .map(|r| r[1])
                .unwrap_or(f64::INFINITY);
            g.prefer_payload &= g.mass <= max;
            g
        })
    } else {
        None
    };
    let mut ambiguous_groups = Vec::new();
    if let Some(g) = &group {
        notes.push(format!(
            "payload vs torque constants on joints {:?}: one payload of {:.3} ± {:.3} kg with \
             the documented drive gains gives validation MAE {:.4} A (summed), free slopes \
             {:.4} A: reported as {}",
            g.joints,
            g.mass,
            g.mass_sd,
            g.val_payload,
            g.val_torque_constants,
            if g.prefer_payload {
                "the payload"
            } else {
                "per-joint terms"
            }
        ));
        let close = (g.val_payload - g.val_torque_constants).abs()
            <= identify::MIN_GAIN * g.val_payload.min(g.val_torque_constants);
        if close && tc_joints > 0 {
            ambiguous_groups.push(Ambiguous {
                joint: g.joints[0],
                chosen: if g.prefer_payload {
                    "payload"
                } else {
                    "torque_constant"
                }
                .into(),
                alternative: if g.prefer_payload {
                    "torque_constant"
                } else {
                    "payload"
                }
                .into(),
                val_mae_chosen: g.val_payload.min(g.val_torque_constants),
                val_mae_alternative: g.val_payload.max(g.val_torque_constants),
                experiment: "the same motions once more with a known mass added at the flange: \
                 a torque-constant error scales the currents by the same factor, a payload adds \
                 the same torque per kilogram"
                    .into(),
            });
        }
    }
    let effects = assemble(&fits, &motions, group.as_ref(), &k, cfg, &mut notes, false);
    // A servo's command delay is read off its motion (`PositionLoop::command_delay`); the
    // current channel's delay model is a PD's.
    let effects: Vec<IdentifiedEffect> = if position_loop.servo {
        effects.into_iter().filter(|e| e.kind != "delay").collect()
    } else {
        effects
    };
    // Re-simulate the recorded commands through the nominal simulator plus a set of effects
    // (without the noise, which only adds to any MAE).
    let replay = replay_config(cfg, model_name, rec.samples[0].cmd_q);
    // A servo loop: the share of the model torque it feeds forward, from the motion channel
    // (the regression's effects beside it).
    let servo: Vec<IdentifiedEffect> = if position_loop.servo {
        let joint_effects = effects_text(&effects);
        let delay = position_loop.command_delay;
        let with_servo = |scale: f64| {
            let servo = kinematic::servo_loop(scale, delay, sig.dt);
            format!("{}\n{joint_effects}", effects_text(&servo))
        };
        let (scale, rms) = kinematic::fit_feedforward(|scale| -> Result<f64, GapError> {
            let r = resimulate(rec, &replay, Effects::parse(&with_servo(scale), "<servo>")?)?;
            Ok(kinematic::motion_rms(&sig, &sp, &moving, &r.q))
        })?;
        position_loop.feedforward_scale = Some(scale);
        position_loop.servo_tracking_rms = Some(rms);
        // Its held-out current MAE: the joint effects through the simulator's PD, and through
        // the servo.
        let held_mae = |r: &Resim| {
            let held = sp.held();
            let n = (held.len() * DOF).max(1) as f64;
            held.map(|t| {
                (0..DOF)
                    .map(|j| (sig.y[j][t] - r.current[t][j]).abs())
                    .sum::<f64>()
            })
            .sum::<f64>()
                / n
        };
        let mut servo = kinematic::servo_loop(scale, delay, sig.dt);
        let before = held_mae(&resimulate(
            rec,
            &replay,
            Effects::parse(&joint_effects, "<pd>")?,
        )?);
        let after = held_mae(&resimulate(
            rec,
            &replay,
            Effects::parse(&with_servo(scale), "<servo>")?,
        )?);
        for e in &mut servo {
            e.heldout_mae_before = before;
            e.heldout_mae_after = after;
        }
        servo
    } else {
        Vec::new()
    };
    let run = |set: &[IdentifiedEffect]| -> Result<Resim, GapError> {
        let mut text = effects_text(set);
        if !servo.is_empty() {
            text = format!("{}\n{text}", effects_text(&servo));
        }
        let fx = Effects::parse(&text, "<identified>")?;
        resimulate(rec, &replay, fx)
    };
    // What the re-simulation of the regression's set still misses (`refine.rs`), then what it
    // does not need (`confirm.rs`).
    let joints = refine::Joints {
        moving: std::array::from_fn(|j| fits[j].moving),
        slope: std::array::from_fn(|j| slope_identifiable(&fits[j])),
    };
    let refiner = refine::Refiner::new(
        &sig,
        &sp,
        k,
        joints,
        |kind: &str, param: &str, j: usize| {
            plausible::range(kind, param, j, &model, model_name)
                .unwrap_or([f64::NEG_INFINITY, f64::INFINITY])
        },
        |set: &[IdentifiedEffect]| run(set).map(|r| (r.current, r.q)),
    )?;
    // An effect is needed if the set without it, its friction, lag and torque-constant terms
    // corrected once through the re-simulation, reproduces the recording worse.
    let errors_of = |r: &refine::Resimulated| {
        let q = (!r.1.is_empty()).then_some(&r.1[..]);
        confirm::errors(&sig.y, &sig.q, &sp, &r.0, q)
    };
    // Refined, confirmed, and where the confirmation dropped something, refined and confirmed
    // once more: the values beside a dropped term were fitted with it.
    let mut effects = effects;
    for pass in 0..CONFIRM_PASSES {
        let (refined_set, refined) = refiner.refine(effects)?;
        notes.extend(refined);
        let (confirmed, dropped) = confirm::confirm(
            refined_set,
            |set| run(set).map(|r| errors_of(&(r.current, r.q))),
            |set| refiner.correct(set.to_vec()).map(|(_, r)| errors_of(&r)),
        )?;
        effects = confirmed;
        let done = dropped.is_empty();
        notes.extend(dropped);
        if done {
            break;
        }
        if pass + 1 == CONFIRM_PASSES {
            effects = refiner.correct(effects)?.0;
        }
    }
    let effects = controller_wide(effects, &mut notes);
    let resim = run(&effects)?;
    // The servo is the loop the joint effects were refined and confirmed inside; it is reported
    // first.
    let effects: Vec<IdentifiedEffect> = servo.iter().cloned().chain(effects).collect();
    let ambiguous: Vec<Ambiguous> = ambiguous_groups
        .into_iter()
        .chain(fits.iter().flat_map(|f| {
            f.ambiguous.iter().map(|a| Ambiguous {
                joint: f.joint,
                chosen: term_name(a.chosen),
                alternative: term_name(a.alternative),
                val_mae_chosen: a.val_mae_chosen,
                val_mae_alternative: a.val_mae_alternative,
                experiment: separating_experiment(a.chosen, a.alternative),
            })
        }))
        .collect();
    for a in &ambiguous {
        notes.push(format!(
            "ambiguous on joint {}: {} (validation MAE {:.4} A) and {} ({:.4} A) explain the \
             current equally; this recording cannot tell them apart — {}",
            a.joint, a.chosen, a.val_mae_chosen, a.alternative, a.val_mae_alternative, a.experiment
        ));
    }
    let toml_effects: Vec<String> = effects.iter().map(IdentifiedEffect::toml).collect();
    let implausible: Vec<Implausible> = effects
        .iter()
        .flat_map(|e| {
            plausible::violations(&e.kind, &e.joints, &e.params, &model, model_name)
                .into_iter()
                .map(|(joint, param, value, range)| Implausible {
                    kind: e.kind.clone(),
                    joint,
                    param,
                    value,
                    range,
                    meaning: plausible::meaning(&e.kind).into(),
                })
        })
        .collect();
    for v in &implausible {
        notes.push(format!(
            "implausible: {} {} on joint {} = {:.4} outside [{:.4}, {:.4}] — {}",
            v.kind, v.param, v.joint, v.value, v.range[0], v.range[1], v.meaning
        ));
    }
    let noise_floor: [f64; DOF] = std::array::from_fn(|j| fits[j].residual_std);
    let mut all = toml_effects.clone();
    all.extend(noise_table(&noise_floor, &sig));
    let effects_toml = all.join("\n");

    if let (Some(scale), Some(rms)) = (
        position_loop.feedforward_scale,
        position_loop.servo_tracking_rms,
    ) {
        notes.push(format!(
            "position loop: the recording follows its command {:.1}× closer than the simulator's \
             PD (tracking RMS {:.2} vs {:.2} mrad; {:.1}× behind their best-fitting command \
             delays): a model-based servo, which no PD the twin runs reproduces. The current is \
             fitted against the torque of the nominal simulator with a servo, and the \
             re-simulation runs the commands through the twin's servo (`feedforward`), its \
             feed-forward scale {scale:.3} identified from the motion (training-split motion RMS \
             {:.3} mrad); {}",
            position_loop.tighter_by,
            1e3 * position_loop.hw_tracking_rms,
            1e3 * position_loop.sim_tracking_rms,
            position_loop.sim_delayed_rms / position_loop.hw_delayed_rms.max(1e-12),
            1e3 * rms,
            match position_loop.command_delay {
                Some(d) => format!(
                    "the motion trails the command by {:.1} ms: a command delay in front of the \
                     servo, re-simulated as a `delay` on every joint",
                    1e3 * d
                ),
                None => format!(
                    "no command delay (the motion trails the command by {:.1} ms, under {:.0} ms: \
                     the servo's own tracking lag)",
                    1e3 * position_loop.motion_delay,
                    1e3 * kinematic::SERVO_DELAY_MIN
                ),
            }
        ));
    }
    let shrink = measure_shrink(
        rec,
        &sig,
        &tau_sim,
        &where_,
        &sp,
        &k,
        &fits,
        &resim,
        position_loop.servo,
    );
    let traces = traces(&sig, &tau_sim, &sp, &where_, &resim);
    Ok(Diagnosis {
        traces,
        where_,
        effects,
        shrink,
        noise_floor,
        notes,
        effects_toml,
        position_loop,
        implausible,
        excitation,
        ambiguous,
        samples: sig.n,
        seconds,
        model: rec.info.model.clone(),
        hardware: rec.info.hardware.clone(),
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Per joint: the command delay read off the motion first (it moves the joints; a current lag
/// does not), kept only where enough joints share it, then the grey-box current fit.
/// Joint `j`'s plausible coefficient ranges ([`plausible::range`]) in the units of its fit.
fn bounds(
    j: usize,
    model: &RobotModel,
    name: ModelName,
    k: &[f64; DOF],
    cfg: &Config,
) -> identify::Bounds {
    let r = |kind: &str, param: &str| {
        plausible::range(kind, param, j, model, name).unwrap_or([f64::NEG_INFINITY, f64::INFINITY])
    };
    let tc = r("torque_constant", "scale");
    let arm = r("armature", "inertia");
    identify::Bounds {
        slope: [1.0 / (tc[1] * k[j]), 1.0 / (tc[0] * k[j])],
        link_scale: r("link_mass", "scale"),
        payload: r("payload", "mass"),
        armature_extra: [arm[0] - cfg.sim.armature[j], arm[1] - cfg.sim.armature[j]],
    }
}

fn fit_currents(
    sig: &Signals,
    mf: &ModelFeatures,
    sp: &Splits,
    calib: &[f64],
    cfg: &Config,
    bounds: &[identify::Bounds; DOF],
) -> Vec<JointFit> {
    let delays: Vec<Option<f64>> = (0..DOF)
        .into_par_iter()
        .map(|j| {
            if calib[j] > 0.0 {
                identify::motion_delay(sig, j, calib[j], cfg.sim.kp[j], sp)
            } else {
                None
            }
        })
        .collect();
    let delays = common_delay(delays);
    (0..DOF)
        .into_par_iter()
        .map(|j| select_joint(sig, mf, j, sp, delays[j], &bounds[j]))
        .collect()
}

/// Motion effects (backlash, softer gains) also shape the drive torque. Re-simulate the commands
/// with them and replace the simulated torque and position in `sig`, so the current channel,
/// refit against that torque, does not invent terms for what the motion effects already account
/// for (and a dead band no longer looks like a delay). `servo_loop` is the recording's servo
/// where it has one (the motion effects act inside it).
fn refit_with_motion_effects(
    rec: &PairedRecording,
    sig: &mut Signals,
    (fits, motions): (&[JointFit], &[MotionFit]),
    servo_loop: &[IdentifiedEffect],
    k: &[f64; DOF],
    cfg: &Config,
    replay: &Config,
) -> Result<(), GapError> {
    let mut noop = Vec::new();
    let mut motion = servo_loop.to_vec();
    motion.extend(assemble(fits, motions, None, k, cfg, &mut noop, true));
    let fx = Effects::parse(&effects_text(&motion), "<motion effects>")?;
    simulate_into(rec, sig, fx, replay)
}

/// Re-simulate the recording's commands through the nominal simulator plus `fx` and put the
/// simulated torque and position in `sig` in place of the nominal simulator's.
fn simulate_into(
    rec: &PairedRecording,
    sig: &mut Signals,
    fx: Effects,
    replay: &Config,
) -> Result<(), GapError> {
    let r = resimulate(rec, replay, fx)?;
    for (n, (tau, q)) in r.tau.iter().zip(&r.q).enumerate() {
        for j in 0..DOF {
            sig.tau[j][n] = tau[j];
            sig.sim_q[j][n] = q[j];
        }
    }
    Ok(())
}

/// The `current_noise` table of the joints whose residual is above the 1 mA floor.
fn noise_table(noise_floor: &[f64; DOF], sig: &Signals) -> Option<String> {
    let noisy: Vec<usize> = (0..DOF).filter(|&j| noise_floor[j] > 1e-3).collect();
    if noisy.is_empty() {
        return None;
    }
    let list = |f: &dyn Fn(usize) -> f64| {
        noisy
            .iter()
            .map(|&j| format!("{:.6}", f(j)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    Some(format!(
        "[[effect]]\nkind = \"current_noise\"\njoints = {:?}\nstd = [{}]\nquantum = [{}]\n",
        noisy,
        list(&|j| noise_floor[j]),
        list(&|j| quantum(&sig.y[j]))
    ))
}

/// The recording's commands re-simulated through a twin: current and position per sample.
struct Resim {
    current: Vec<[f64; DOF]>,
    q: Vec<[f64; DOF]>,
    /// The drive torque τ^sim of each step.
    tau: Vec<[f64; DOF]>,
}

fn resimulate(rec: &PairedRecording, replay: &Config, fx: Effects) -> Result<Resim, GapError> {
    let mut twin = Twin::new(replay, fx, 0)?;
    let n = rec.samples.len();
    let mut out = Resim {
        current: vec![[0.0; DOF]; n],
        q: vec![[0.0; DOF]; n],
        tau: vec![[0.0; DOF]; n],
    };
    for (i, s) in rec.samples.iter().enumerate() {
        let st = twin.exchange(&JointCommand {
            q: s.cmd_q,
            qd: s.cmd_qd,
        })?;
        out.current[i] = st.current;
        out.q[i] = st.q;
        out.tau[i] = *twin.world().tau();
    }
    Ok(out)
}

/// Held-out MAE before and after, per joint and on average (docs/CONTRACT.md §8).
#[allow(clippy::too_many_arguments)]
fn measure_shrink(
    rec: &PairedRecording,
    sig: &Signals,
    tau_sim: &[Vec<f64>; DOF],
    where_: &Where,
    sp: &Splits,
    k: &[f64; DOF],
    fits: &[JointFit],
    resim: &Resim,
    measured_motion: bool,
) -> Shrink {
    let held = sp.held();
    let hn = held.len().max(1) as f64;
    let mae = |f: &dyn Fn(usize) -> f64| held.clone().map(f).sum::<f64>() / hn;
    // The calibrated baseline is on the simulator's torque; where the fits ran on another
    // torque (the servo simulator's), it is recomputed from the located calibration.
    let per_joint: Vec<JointShrink> = (0..DOF)
        .map(|j| {
            let [a, c] = [where_.calibration[j][0], where_.calibration[j][1]];
            JointShrink {
                joint: j,
                current_mae_nominal: mae(&|t| (sig.y[j][t] - tau_sim[j][t] / k[j]).abs()),
                current_mae_before: if measured_motion {
                    mae(&|t| (sig.y[j][t] - (a * tau_sim[j][t] + c)).abs())
                } else {
                    fits[j].held_mae_calibrated
                },
                current_mae_after: fits[j].held_mae_final,
                resim_current_mae_after: mae(&|t| (sig.y[j][t] - resim.current[t][j]).abs()),
                q_mae_before: mae(&|t| (sig.q[j][t] - rec.samples[t].sim_q[j]).abs()),
                q_mae_after: mae(&|t| (sig.q[j][t] - resim.q[t][j]).abs()),
            }
        })
        .collect();
    let mean =
        |f: &dyn Fn(&JointShrink) -> f64| per_joint.iter().map(|p| f(p) / DOF as f64).sum::<f64>();
    let before = mean(&|p| p.current_mae_before);
    let after = mean(&|p| p.current_mae_after);
    let rs = mean(&|p| p.resim_current_mae_after);
    Shrink {
        current_mae_nominal: mean(&|p| p.current_mae_nominal),
        current_mae_before: before,
        current_mae_after: after,
        shrink: if before > 0.0 {
            1.0 - after / before
        } else {
            0.0
        },
        resim_current_mae_after: rs,
        resim_shrink: if before > 0.0 { 1.0 - rs / before } else { 0.0 },
        q_mae_before: mean(&|p| p.q_mae_before),
        q_mae_after: mean(&|p| p.q_mae_after),
        per_joint,
    }
}

/// 15 s of the held-out part for the report's figure.
fn traces(
    sig: &Signals,
    tau_sim: &[Vec<f64>; DOF],
    sp: &Splits,
    where_: &Where,
    resim: &Resim,
) -> Traces {
    let tr_range = sp.train_end..(sp.train_end + (15.0 / sig.dt) as usize).min(sig.n);
    Traces {
        t: tr_range.clone().map(|k| k as f64 * sig.dt).collect(),
        hardware: (0..DOF)
            .map(|j| tr_range.clone().map(|k| sig.y[j][k]).collect())
            .collect(),
        calibrated: (0..DOF)
            .map(|j| {
                tr_range
                    .clone()
                    .map(|k| where_.calibration[j][0] * tau_sim[j][k] + where_.calibration[j][1])
                    .collect()
            })
            .collect(),
        resim: (0..DOF)
            .map(|j| tr_range.clone().map(|k| resim.current[k][j]).collect())
            .collect(),
    }
}

/// The controller's effects (a command delay, its gains) are the controller's on every joint: what
/// the confirmation leaves of them on fewer than [`MIN_DELAY_JOINTS`] joints is another effect's
/// trace, as in [`common_delay`], and is dropped with a note.
fn controller_wide(
    effects: Vec<IdentifiedEffect>,
    notes: &mut Vec<String>,
) -> Vec<IdentifiedEffect> {
    effects
        .into_iter()
        .filter(|e| {
            let controller = e.kind == "delay" || e.kind == "controller_gains";
            let keep = !controller || e.joints.len() >= MIN_DELAY_JOINTS;
            if !keep {
                notes.push(format!(
                    "{} confirmed on joint(s) {:?} only: a controller-wide effect needs at least \
                     {MIN_DELAY_JOINTS} joints, dropped",
                    e.kind, e.joints
                ));
            }
            keep
        })
        .collect()
}

/// A command delay belongs to the controller's pipeline, which all joints share: a delay seen in
/// the motion of fewer than `MIN_DELAY_JOINTS` joints is another effect's signature (a dead band
/// also makes a joint trail) and is dropped.
pub const MIN_DELAY_JOINTS: usize = 3;

/// When most of the joints that show it agree (more than half of them, and at least
/// [`MIN_DELAY_JOINTS`], within [`DELAY_AGREEMENT`] of their median), the delay is the
/// controller's: the median of those that agree is given to every joint (a joint whose motion
/// did not show it, or showed it shorter or longer — a dead band or friction hides or stretches
/// a trail — is still behind the same pipeline).
fn common_delay(d: Vec<Option<f64>>) -> Vec<Option<f64>> {
    let mut found: Vec<f64> = d.iter().flatten().copied().collect();
    if found.len() < MIN_DELAY_JOINTS {
        return vec![None; d.len()];
    }
    found.sort_by(f64::total_cmp);
    let median = found[found.len() / 2];
    let agree: Vec<f64> = found
        .iter()
        .copied()
        .filter(|x| *x <= median * DELAY_AGREEMENT && *x * DELAY_AGREEMENT >= median)
        .collect();
    if agree.len() >= MIN_DELAY_JOINTS && 2 * agree.len() > found.len() {
        vec![Some(agree[agree.len() / 2]); d.len()]
    } else {
        d
    }
}

/// The largest ratio between the delays of the joints that show one for them to count as one
/// controller delay.
pub const DELAY_AGREEMENT: f64 = 1.5;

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
/// `motion_only`: just the backlash and controller-gain tables (for the intermediate
/// re-simulation).
#[allow(clippy::too_many_arguments)]
fn assemble(
    fits: &[JointFit],
    motions: &[MotionFit],
    group: Option<&groups::PayloadGroup>,
    k: &[f64; DOF],
    cfg: &Config,
    notes: &mut Vec<String>,
    motion_only: bool,
) -> Vec<IdentifiedEffect> {
    let mut asm = Assembly {
        group_payload: group.map(|g| g.prefer_payload).unwrap_or(false),
        ..Assembly::default()
    };
    for f in fits {
        asm.add_current_fit(f, k, cfg, notes);
    }
    if motion_only {
        asm = Assembly::default();
    }
    asm.pool_link_masses(notes);
    asm.add_motion_fits(motions, notes);
    if asm.acc.contains_key(&EffectKind::ControllerGains) {
        notes.push(
            "controller_gains: kd_scale is not identifiable from these signals and is reported \
             as 1"
                .into(),
        );
    }
    let mut out = render(&asm.acc);
    let grouped = group.filter(|g| g.prefer_payload && !motion_only).map(|g| {
        let f = &fits[g.joints[0]];
        (
            vec![g.mass, g.com[0], g.com[1], g.com[2]],
            vec![g.mass_sd, g.com_sd[0], g.com_sd[1], g.com_sd[2]],
            f.held_mae_calibrated,
            f.held_mae_final,
        )
    });
    let (payloads, com) = match grouped {
        Some(p) => (vec![p], true),
        None => (asm.payloads.clone(), false),
    };
    out.extend(payload_effect(&payloads, com, notes));
    out
}

/// A payload estimate: values and standard deviations (mass, then the centre of mass in the
/// flange frame, 0 with sd 1 where the estimate has none), held-out MAE before and after.
type PayloadFit = (Vec<f64>, Vec<f64>, f64, f64);

/// Effects under assembly: per kind, plus the link-mass terms (pooled by link) and the payload
/// terms (pooled over the joints that selected one).
#[derive(Default)]
struct Assembly {
    acc: BTreeMap<EffectKind, Acc>,
    payloads: Vec<PayloadFit>,
    /// Per link: Σ w·scale, Σ w, held-out MAE before and after.
    link: BTreeMap<usize, (f64, f64, f64, f64)>,
    /// The group test preferred one payload to the gravity joints' torque constants: neither
    /// those nor the per-joint payload terms are reported.
    group_payload: bool,
}

/// Whether a joint's current/torque slope is identifiable: the joint moves, or its load varies
/// enough and the slope is plausible ([`STATIC_SLOPE_SPREAD`]), and the fitted slope is positive within 10 % (a joint whose
/// τ^sim barely varies has no slope to read).
fn slope_identifiable(f: &JointFit) -> bool {
    let (a, sa) = (f.theta[0], f.theta_std[0]);
    let load_varies =
        f.moving || (f.slope_in_range && a * f.tau_spread >= STATIC_SLOPE_SPREAD * f.residual_std);
    a > 0.0 && sa < 0.1 * a && load_varies
}

/// A joint that does not move still shows its current/torque slope where its load varies (a
/// resting elbow holds a gravity torque that changes as the shoulder swings): when the current
/// that variation drives (slope × the spread of τ^sim) is at least this many times the fit's
/// residual noise, and the slope is a plausible torque constant. Otherwise a bootstrap-precise
/// slope can still be a correlate of something else (the resting base of a swinging UR3e: a
/// "torque constant" of 0.15).
pub const STATIC_SLOPE_SPREAD: f64 = 3.0;

/// The torque-constant scale a joint's fitted slope implies, with its standard deviation, when
/// it departs from the documented drive gain by more than [`TORQUE_CONSTANT_MIN`] and 3 σ.
fn torque_constant(f: &JointFit, k: &[f64; DOF]) -> Option<(f64, f64)> {
    let (a, sa) = (f.theta[0], f.theta_std[0]);
    let slope_ok = slope_identifiable(f);
    let scale = 1.0 / (a * k[f.joint]);
    let sd_scale = sa / (a * a * k[f.joint]);
    (slope_ok && (scale - 1.0).abs() > (3.0 * sd_scale).max(TORQUE_CONSTANT_MIN))
        .then_some((scale, sd_scale))
}

impl Assembly {
    fn push(&mut self, kind: EffectKind, j: usize, vals: &[(&str, f64, f64)], hb: f64, ha: f64) {
        self.acc
            .entry(kind)
            .or_insert_with(Acc::new)
            .push(j, vals, hb, ha);
    }

    /// The current channel's terms of one joint, in torque units via the fitted slope, and the
    /// torque constant that slope implies.
    fn add_current_fit(
        &mut self,
        f: &JointFit,
        k: &[f64; DOF],
        cfg: &Config,
        notes: &mut Vec<String>,
    ) {
        let j = f.joint;
        let (a_fit, sa) = (f.theta[0], f.theta_std[0]);
        // The slope converts current-unit coefficients to torque; on a joint whose τ^sim barely
        // varies it is not identifiable and the documented drive gain is used instead.
        let slope_ok = slope_identifiable(f);
        let a = if slope_ok { a_fit } else { 1.0 / k[j] };
        if !slope_ok && f.moving {
            notes.push(format!(
                "joint {j}: τ^sim too small to identify the current/torque slope (fit \
                 {a_fit:.4} ± {sa:.4} A/N·m); torque_constant not identifiable, the documented \
                 drive gain is used"
            ));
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
                Term::Coulomb if stribeck.is_none() => {
                    self.push(EffectKind::Coulomb, j, &[("torque", th.abs(), sd)], hb, ha)
                }
                Term::Coulomb => {}
                Term::Stribeck(vs) => {
                    let oc = offsets[coulomb_idx.unwrap_or(ti)];
                    let tc = f.theta[oc] / a;
                    let (hb0, _) = step_of(Candidate::Term(Term::Coulomb));
                    self.push(
                        EffectKind::Stribeck,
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
                Term::Viscous => self.push(
                    EffectKind::Viscous,
                    j,
                    &[("coeff", th.max(0.0), sd)],
                    hb,
                    ha,
                ),
                Term::Load => self.push(
                    EffectKind::LoadFriction,
                    j,
                    &[("coeff", th.max(0.0), sd)],
                    hb,
                    ha,
                ),
                Term::Ripple(c) => {
                    let amp = (f.theta[o].hypot(f.theta[o + 1])) / a;
                    self.push(
                        EffectKind::Ripple,
                        j,
                        &[("amplitude", amp, sd), ("cycles_per_rev", c, 0.0)],
                        hb,
                        ha,
                    )
                }
                Term::Armature => {
                    let inertia = (cfg.sim.armature[j] + th).max(0.0);
                    self.push(EffectKind::Armature, j, &[("inertia", inertia, sd)], hb, ha)
                }
                Term::LinkMass(i) => {
                    let e = self.link.entry(i).or_insert((0.0, 0.0, hb, ha));
                    let w = 1.0 / (sd * sd).max(1e-12);
                    e.0 += w * (1.0 + th);
                    e.1 += w;
                }
                Term::Payload if self.group_payload => {}
                Term::Payload => {
                    let v: Vec<f64> = vec![f.theta[o] / a, 0.0, 0.0, 0.0];
                    let s: Vec<f64> = vec![f.theta_std[o] / a.abs(), 1.0, 1.0, 1.0];
                    self.payloads.push((v, s, hb, ha));
                }
            }
        }
        if f.model.delay > 0.0 {
            let (hb, ha) = step_of(Candidate::Delay(f.model.delay));
            self.push(
                EffectKind::Delay,
                j,
                &[("seconds", f.model.delay * cfg.sim.dt(), 0.5e-3)],
                hb,
                ha,
            );
        }
        if f.model.lag > 0.0 {
            let (hb, ha) = step_of(Candidate::Lag(f.model.lag));
            self.push(
                EffectKind::CurrentLag,
                j,
                &[("time_constant", f.model.lag, 0.0005)],
                hb,
                ha,
            );
        }
        if let (Some((scale, sd_scale)), false) = (torque_constant(f, k), self.group_payload) {
            self.push(
                EffectKind::TorqueConstant,
                j,
                &[("scale", scale, sd_scale)],
                f.held_mae_calibrated,
                f.held_mae_calibrated,
            );
        }
    }

    /// One `link_mass` entry per link, the inverse-variance mean of the joints that saw it. A
    /// pooled scale outside the plausible range (each joint's fit was inside it on the fitting
    /// block) is a mass term standing in for something else and is not re-simulated.
    fn pool_link_masses(&mut self, notes: &mut Vec<String>) {
        let link = std::mem::take(&mut self.link);
        let [lo, hi] = plausible::LINK_MASS_SCALE;
        for (i, (ws, w, hb, ha)) in &link {
            let scale = ws / w;
            if !(lo..=hi).contains(&scale) {
                notes.push(format!(
                    "link_mass of link {i}: the pooled scale {scale:.3} is outside the plausible \
                     {lo}–{hi} (a mass term absorbing another effect): dropped"
                ));
                continue;
            }
            self.push(
                EffectKind::LinkMass,
                *i,
                &[("scale", ws / w, (1.0 / w).sqrt())],
                *hb,
                *ha,
            );
        }
    }

    /// Backlash per joint, and controller gains where enough joints share them.
    fn add_motion_fits(&mut self, motions: &[MotionFit], notes: &mut Vec<String>) {
        const KP: [f64; 2] = kinematic::KP_SCALE;
        // Like the delay, the low-level position loop is the controller's: softer gains seen on
        // fewer than MIN_DELAY_JOINTS joints are another effect's trace (stick-slip also makes a
        // joint trail).
        let gain_joints = motions
            .iter()
            .filter(|m| {
                m.kp_scale
                    .map(|(s, _)| (KP[0]..=KP[1]).contains(&s))
                    .unwrap_or(false)
            })
            .count();
        let gains_common = gain_joints >= MIN_DELAY_JOINTS;
        if gain_joints > 0 && !gains_common {
            notes.push(format!(
                "softer/stiffer position loop seen on only {gain_joints} joint(s): not reported \
                 as controller_gains"
            ));
        }
        for m in motions {
            if let Some((w, s)) = m.backlash {
                if w > 0.0 {
                    self.push(
                        EffectKind::Backlash,
                        m.joint,
                        &[("width", w, s)],
                        m.held_before,
                        m.held_after,
                    );
                }
            }
            if let Some((s, sd)) = m.kp_scale {
                // Not `!(KP[0]..=KP[1]).contains(&s)`: a NaN scale must fall through to the
                // check below, not be reported.
                #[allow(clippy::manual_range_contains)]
                let outside = s > KP[1] || s < KP[0];
                if outside {
                    notes.push(format!(
                        "joint {}: the hardware's position loop tracks like kp × {s:.1} of the \
                         simulator PD — outside what the twin's gains model ({}–{}) and not \
                         re-simulated",
                        m.joint, KP[0], KP[1]
                    ));
                } else if gains_common && s > 0.0 && s.is_finite() {
                    self.push(
                        EffectKind::ControllerGains,
                        m.joint,
                        &[("kp_scale", s, sd), ("kd_scale", 1.0, 0.0)],
                        m.held_before,
                        m.held_after,
                    );
                }
            }
        }
    }
}

/// The per-kind effects as JSON entries.
fn render(acc: &BTreeMap<EffectKind, Acc>) -> Vec<IdentifiedEffect> {
    acc.iter()
        .map(|(kind, a)| {
            let table = |list: &[(String, Vec<f64>)]| -> Map<String, Value> {
                list.iter().map(|(n, v)| (n.clone(), vals(v))).collect()
            };
            IdentifiedEffect {
                kind: kind.name().into(),
                joints: a.joints.clone(),
                params: table(&a.params),
                uncertainty: table(&a.sd),
                heldout_mae_before: a.before.iter().sum::<f64>() / a.before.len() as f64,
                heldout_mae_after: a.after.iter().sum::<f64>() / a.after.len() as f64,
            }
        })
        .collect()
}

/// The payload: the inverse-variance average over the joints that selected it, reported when
/// its mass is positive.
/// The payload effect of the per-joint or grouped estimates; `with_com`: the estimates carry a
/// centre of mass (the group fit), else it is reported as 0.
fn payload_effect(
    payloads: &[PayloadFit],
    with_com: bool,
    notes: &mut Vec<String>,
) -> Option<IdentifiedEffect> {
    if payloads.is_empty() {
        return None;
    }
    let mut est = [0.0; 4];
    let mut sd = [0.0; 4];
    for c in 0..4 {
        let (mut ws, mut w) = (0.0, 0.0);
        for (v, s, _, _) in payloads {
            let wi = 1.0 / (s[c] * s[c]).max(1e-12);
            ws += wi * v[c];
            w += wi;
        }
        est[c] = ws / w;
        sd[c] = (1.0 / w).sqrt();
    }
    if !(est[0] > 0.0) {
        notes.push(format!(
            "payload term selected but its mass came out negative ({:.3} kg): not reported",
            est[0]
        ));
        return None;
    }
    let (com, com_sd) = if with_com {
        ([est[1], est[2], est[3]], [sd[1], sd[2], sd[3]])
    } else {
        ([0.0; 3], [f64::NAN; 3])
    };
    let hb = payloads.iter().map(|p| p.2).sum::<f64>() / payloads.len() as f64;
    let ha = payloads.iter().map(|p| p.3).sum::<f64>() / payloads.len() as f64;
    let mut params = Map::new();
    params.insert("mass".into(), json!([est[0]]));
    params.insert("com".into(), json!(com));
    let mut unc = Map::new();
    unc.insert("mass".into(), json!([sd[0]]));
    unc.insert("com".into(), json!(com_sd));
    Some(IdentifiedEffect {
        kind: "payload".into(),
        joints: vec![],
        params,
        uncertainty: unc,
        heldout_mae_before: hb,
        heldout_mae_after: ha,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resting_joint_has_a_slope_to_read_only_where_its_load_varies() {
        let fit = |moving: bool, tau_spread: f64| JointFit {
            joint: 2,
            model: features::JointModel {
                delay: 0.0,
                lag: 0.0,
                terms: Vec::new(),
            },
            theta: vec![0.12],
            theta_std: vec![0.001],
            steps: Vec::new(),
            held_mae_calibrated: 0.05,
            held_mae_final: 0.05,
            residual_std: 0.07,
            tau_spread,
            slope_in_range: true,
            moving,
            ambiguous: Vec::new(),
        };
        // A resting elbow whose gravity torque swings by 6 N·m (0.76 A against 0.07 A of
        // noise), and a resting base whose torque barely moves (0.02 A).
        assert!(slope_identifiable(&fit(false, 6.3)));
        assert!(!slope_identifiable(&fit(false, 0.15)));
        // A moving joint needs no load spread; an imprecise slope is never read.
        assert!(slope_identifiable(&fit(true, 0.15)));
        let mut imprecise = fit(true, 6.3);
        imprecise.theta_std[0] = 0.02;
        assert!(!slope_identifiable(&imprecise));
        // A resting joint's slope that no plausible torque constant gives is not read.
        let mut implausible = fit(false, 6.3);
        implausible.slope_in_range = false;
        assert!(!slope_identifiable(&implausible));
    }

    #[test]
    fn a_delay_most_joints_agree_on_is_the_controllers() {
        let ms = |x: &[Option<f64>]| -> Vec<Option<f64>> {
            x.iter().map(|d| d.map(|s| s * 1e-3)).collect()
        };
        // Five joints at 12 ms and one at 7: the 7 is a trail friction shortened.
        let d = common_delay(ms(&[
            Some(12.0),
            Some(7.0),
            Some(12.0),
            Some(12.0),
            Some(12.0),
            Some(12.0),
        ]));
        assert!(
            d.iter().all(|x| (x.unwrap() - 0.012).abs() < 1e-12),
            "{d:?}"
        );
        // A joint that showed none is behind the same pipeline.
        let d = common_delay(ms(&[Some(4.0), None, Some(5.0), Some(4.0), None, None]));
        assert!(
            d.iter().all(|x| (x.unwrap() - 0.004).abs() < 1e-12),
            "{d:?}"
        );
        // Two joints are not a controller.
        let d = common_delay(ms(&[Some(4.0), None, Some(4.0), None, None, None]));
        assert!(d.iter().all(|x| x.is_none()), "{d:?}");
        // No majority: each joint keeps its own.
        let two_groups = ms(&[
            Some(4.0),
            Some(4.0),
            Some(4.0),
            Some(20.0),
            Some(20.0),
            Some(20.0),
        ]);
        assert_eq!(common_delay(two_groups.clone()), two_groups);
    }
}
