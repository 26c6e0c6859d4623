//! `gap bench`: for each scenario (an effects file), collect paired data on the twin with it,
//! diagnose without it, and score the identified effects against the true ones.

use std::collections::BTreeSet;
use std::path::Path;

use serde::Serialize;
use serde_json::{json, Value};

use super::{diagnose, Diagnosis, GapError};
use crate::actuator::{drive_gains, EffectKind, Effects};
use crate::collect::{collect, free_space, Excitation};
use crate::config::Config;
use crate::record::paired::{PairedInfo, PairedRecording, PairedWriter};
use crate::twin::Twin;

/// (kind, joint) pairs an effects set claims; `payload` has no joint (usize::MAX). The noise is
/// a floor, not an explained gap (docs/CONTRACT.md §8), and is left out.
pub fn pairs_of_truth(e: &Effects) -> BTreeSet<(String, usize)> {
    let mut s = BTreeSet::new();
    for x in &e.effects {
        if x.kind == EffectKind::CurrentNoise {
            continue;
        }
        if x.kind == EffectKind::Payload {
            s.insert((x.kind.name().to_string(), usize::MAX));
        } else {
            for j in &x.joints {
                s.insert((x.kind.name().to_string(), *j));
            }
        }
    }
    s
}

pub fn pairs_of_diagnosis(d: &Diagnosis) -> BTreeSet<(String, usize)> {
    let mut s = BTreeSet::new();
    for e in &d.effects {
        if e.kind == "payload" {
            s.insert((e.kind.clone(), usize::MAX));
        } else {
            for j in &e.joints {
                s.insert((e.kind.clone(), *j));
            }
        }
    }
    s
}

/// Whether the recording of `d` excites (kind, joint) enough for it to be identified, by the
/// diagnosis's own excitation table (`excitation.rs`): the row of the kind's signature where
/// there is one, the joint's motion otherwise. A current lag counts as excited when it is at
/// least the smallest lag the recording resolves (`value` of its row) — the one place the true
/// value is read, to score, never to diagnose.
pub fn excited(d: &Diagnosis, truth: &Effects, kind: &str, joint: usize) -> bool {
    let row = |name: &str, j: usize| d.excitation.iter().find(|e| e.kind == name && e.joint == j);
    if kind == "payload" {
        return [1, 2]
            .iter()
            .any(|&j| row("link_mass / payload / torque_constant", j).is_some_and(|r| r.excited));
    }
    let signature = match kind {
        "coulomb" | "load_friction" => Some("coulomb"),
        "viscous" => Some("viscous"),
        "stribeck" => Some("stribeck"),
        "armature" => Some("armature"),
        "link_mass" | "torque_constant" => Some("link_mass / payload / torque_constant"),
        "ripple" => Some("ripple"),
        "current_lag" => Some("current_lag"),
        _ => None,
    };
    let Some(sig) = signature else {
        // Delay, backlash, gains: seen in the motion of a moving joint.
        return d
            .excitation
            .iter()
            .any(|e| e.joint == joint && e.joint_moves);
    };
    let Some(r) = row(sig, joint) else {
        return false;
    };
    if !r.joint_moves {
        return false;
    }
    if kind == "current_lag" {
        let tau = EffectKind::from_name(kind)
            .and_then(|k| {
                truth.get(k).find_map(|e| {
                    let i = e.joints.iter().position(|x| *x == joint)?;
                    e.param("time_constant").get(i).copied()
                })
            })
            .unwrap_or(0.0);
        return tau >= r.value;
    }
    r.excited
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    pub scenarios: usize,
    pub precision: f64,
    pub recall: f64,
    /// Recall over the true (effect, joint) pairs the recording excites ([`excited`]); the others
    /// are listed per scenario as `unexcited_pairs` and counted in `unexcited`.
    pub recall_excited: f64,
    pub unexcited: usize,
    /// Scenarios whose re-simulation with the identified effects is closer to the twin than the
    /// nominal simulator in current (held-out MAE) and, where simulated, in motion.
    pub resim_closer_than_nominal: usize,
    /// Scenarios with a gap to close (every scenario but `none` and noise-only ones).
    pub scenarios_with_gap: usize,
    pub median_shrink: f64,
    pub median_resim_shrink: f64,
    /// The re-simulation's held-out shrink of the gap above the noise floor, median over the
    /// scenarios with a gap: 1 − Σ_j max(after_j − f_j, 0) / Σ_j (before_j − f_j), f_j the MAE
    /// the scenario's true current noise alone leaves (std·√(2/π); read to score only).
    pub median_resim_shrink_above_noise: f64,
    pub none_clean: Option<bool>,
    pub per_scenario: Vec<Value>,
    pub wall_s: f64,
}

/// Relative error of each identified parameter against the truth, for matched pairs.
fn param_errors(truth: &Effects, d: &Diagnosis) -> Vec<Value> {
    let mut out = Vec::new();
    for e in &d.effects {
        let Some(kind) = EffectKind::from_name(&e.kind) else {
            continue;
        };
        for t in truth.get(kind) {
            for (name, vals) in &e.params {
                let tv = t.param(name);
                let Some(arr) = vals.as_array() else { continue };
                if kind == EffectKind::Payload {
                    for (i, x) in arr.iter().enumerate() {
                        if let (Some(x), Some(tr)) = (x.as_f64(), tv.get(i)) {
                            if tr.abs() > 1e-9 {
                                out.push(json!({"kind": e.kind, "param": name, "index": i, "true": tr, "identified": x, "rel_error": (x - tr).abs() / tr.abs()}));
                            }
                        }
                    }
                    continue;
                }
                for (pos, j) in e.joints.iter().enumerate() {
                    if let Some(tpos) = t.joints.iter().position(|tj| tj == j) {
                        if let (Some(x), Some(tr)) =
                            (arr.get(pos).and_then(|x| x.as_f64()), tv.get(tpos))
                        {
                            let rel = if tr.abs() > 1e-12 {
                                (x - tr).abs() / tr.abs()
                            } else {
                                f64::NAN
                            };
                            out.push(json!({"kind": e.kind, "param": name, "joint": j, "true": tr, "identified": x, "rel_error": rel}));
                        }
                    }
                }
            }
        }
    }
    out
}

/// A bench scenario: an effects file that may carry a `[bench]` table saying how the recording
/// is excited (`excitation = "random"` (the default) | `"fourier"` | `"friction-sweeps"`): a
/// scenario whose effect needs its own excitation (the excitation table's remedy) is recorded
/// with it.
pub fn load_scenario(path: &Path) -> Result<(Effects, Excitation), GapError> {
    let text = std::fs::read_to_string(path).map_err(|e| GapError::io(path, e))?;
    let name = path.display().to_string();
    let mut root: toml::Table = text.parse().map_err(|source| GapError::Scenario {
        path: path.to_path_buf(),
        message: format!("not TOML: {source}"),
    })?;
    let bad = |message: String| GapError::Scenario {
        path: path.to_path_buf(),
        message,
    };
    let excitation = match root.remove("bench") {
        None => Excitation::Random,
        Some(toml::Value::Table(t)) => {
            if let Some(k) = t.keys().find(|k| *k != "excitation") {
                return Err(bad(format!(
                    "[bench]: unknown key '{k}' (only `excitation`)"
                )));
            }
            match t.get("excitation").map(|v| v.as_str()) {
                None | Some(Some("random")) => Excitation::Random,
                Some(Some("fourier")) => Excitation::Fourier,
                Some(Some("friction-sweeps")) => Excitation::FrictionSweeps,
                Some(other) => {
                    return Err(bad(format!(
                        "[bench] excitation {other:?}: expected \"random\", \"fourier\" or \
                         \"friction-sweeps\""
                    )))
                }
            }
        }
        Some(_) => return Err(bad("`bench` must be a table".into())),
    };
    let effects = Effects::parse(&toml::to_string(&root).unwrap_or_default(), &name)?;
    Ok((effects, excitation))
}

pub fn run_bench(
    cfg: &Config,
    dir: &Path,
    minutes: f64,
    seed: u64,
    work: &Path,
    mut on_done: impl FnMut(&str),
) -> Result<BenchResult, GapError> {
    let start = std::time::Instant::now();
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| GapError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().map(|x| x == "toml").unwrap_or(false))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(GapError::NoScenarios(dir.to_path_buf()));
    }
    std::fs::create_dir_all(work).map_err(|e| GapError::io(work, e))?;
    let (mut tp, mut fp, mut fneg) = (0usize, 0usize, 0usize);
    let (mut tp_x, mut fneg_x, mut unexcited) = (0usize, 0usize, 0usize);
    let (mut closer, mut with_gap) = (0usize, 0usize);
    let mut shrinks = Vec::new();
    let mut resims = Vec::new();
    let mut above = Vec::new();
    let mut per = Vec::new();
    let mut none_clean = None;
    for (i, f) in files.iter().enumerate() {
        let name = f.file_stem().unwrap().to_string_lossy().to_string();
        let (truth, excitation) = load_scenario(f)?;
        let out = work.join(format!("{name}.mcap"));
        let s = seed + i as u64;
        let info = PairedInfo {
            model: cfg.robot.model.as_str().into(),
            hardware: "twin".into(),
            rate_hz: cfg.sim.physics_hz,
            k_drive: drive_gains(cfg.robot.model),
            // Withheld: the recording does not carry the scenario's effects.
            effects_toml: String::new(),
            seed: s,
            source: "gap bench (scenario withheld)".into(),
            excitation: excitation.name().into(),
        };
        let mut w = PairedWriter::create(&out, &info)?;
        let mut twin = Twin::new(&free_space(cfg), truth.clone(), s)?;
        collect(
            cfg,
            &mut twin,
            minutes * 60.0,
            s,
            &excitation,
            &mut w,
            |_| {},
        )?;
        w.finish()?;
        let rec = PairedRecording::load(&out)?;
        let d = diagnose(&rec, cfg)?;
        let t = pairs_of_truth(&truth);
        let g = pairs_of_diagnosis(&d);
        let stp = t.intersection(&g).count();
        let sfp = g.difference(&t).count();
        let sfn = t.difference(&g).count();
        tp += stp;
        fp += sfp;
        fneg += sfn;
        let (ex, unex): (Vec<_>, Vec<_>) = t
            .iter()
            .cloned()
            .partition(|(kind, j)| excited(&d, &truth, kind, *j));
        let ex: BTreeSet<_> = ex.into_iter().collect();
        let unex: BTreeSet<_> = unex.into_iter().collect();
        tp_x += ex.intersection(&g).count();
        fneg_x += ex.difference(&g).count();
        unexcited += unex.len();
        let sh = &d.shrink;
        let current_closer = sh.resim_current_mae_after < sh.current_mae_nominal;
        let motion_closer = !(sh.q_mae_after > sh.q_mae_before);
        let is_closer = current_closer && motion_closer;
        if !t.is_empty() {
            with_gap += 1;
            closer += is_closer as usize;
        }
        if name == "none" {
            none_clean = Some(d.effects.is_empty());
        }
        let floor = truth.per_joint(EffectKind::CurrentNoise, "std", 0.0);
        let above_noise = {
            let f = |j: usize| floor[j] * (2.0 / std::f64::consts::PI).sqrt();
            let p = &d.shrink.per_joint;
            let before: f64 = (0..p.len())
                .map(|j| (p[j].current_mae_before - f(j)).max(0.0))
                .sum();
            let after: f64 = (0..p.len())
                .map(|j| (p[j].resim_current_mae_after - f(j)).max(0.0))
                .sum();
            if before > 0.0 {
                1.0 - after / before
            } else {
                0.0
            }
        };
        if !t.is_empty() {
            shrinks.push(d.shrink.shrink);
            resims.push(d.shrink.resim_shrink);
            above.push(above_noise);
        }
        let fmt = |s: &BTreeSet<(String, usize)>| {
            s.iter()
                .map(|(k, j)| {
                    if *j == usize::MAX {
                        k.clone()
                    } else {
                        format!("{k}:{j}")
                    }
                })
                .collect::<Vec<_>>()
        };
        per.push(json!({
            "scenario": name, "true": fmt(&t), "identified": fmt(&g),
            "true_positives": stp, "false_positives": sfp, "false_negatives": sfn,
            "false_positive_pairs": fmt(&g.difference(&t).cloned().collect()),
            "missed_pairs": fmt(&t.difference(&g).cloned().collect()),
            "unexcited_pairs": fmt(&unex),
            "current_mae_nominal": d.shrink.current_mae_nominal,
            "resim_current_mae_after": d.shrink.resim_current_mae_after,
            "resim_closer_than_nominal": is_closer,
            "shrink": d.shrink.shrink, "resim_shrink": d.shrink.resim_shrink,
            "resim_shrink_above_noise": above_noise,
            "current_mae_before": d.shrink.current_mae_before, "current_mae_after": d.shrink.current_mae_after,
            "q_mae_before": d.shrink.q_mae_before, "q_mae_after": d.shrink.q_mae_after,
            "param_errors": param_errors(&truth, &d), "diagnosis_s": d.wall_s,
            "ambiguous": d.ambiguous.iter().map(|a| format!("{}:{} ~ {}", a.chosen, a.joint, a.alternative)).collect::<Vec<_>>(),
        }));
        on_done(&name);
        let _ = std::fs::remove_file(&out);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            f64::NAN
        } else {
            v[v.len() / 2]
        }
    };
    Ok(BenchResult {
        scenarios: files.len(),
        precision: if tp + fp > 0 {
            tp as f64 / (tp + fp) as f64
        } else {
            1.0
        },
        recall: if tp + fneg > 0 {
            tp as f64 / (tp + fneg) as f64
        } else {
            1.0
        },
        recall_excited: if tp_x + fneg_x > 0 {
            tp_x as f64 / (tp_x + fneg_x) as f64
        } else {
            1.0
        },
        unexcited,
        resim_closer_than_nominal: closer,
        scenarios_with_gap: with_gap,
        median_shrink: median(&mut shrinks),
        median_resim_shrink: median(&mut resims),
        median_resim_shrink_above_noise: median(&mut above),
        none_clean,
        per_scenario: per,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scenario_may_name_its_excitation_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let effect = "[[effect]]\nkind = \"current_lag\"\ntime_constant = [0.005, 0.005, \
                      0.005, 0.005, 0.005, 0.005]\n";
        let (fx, ex) = load_scenario(&write("plain.toml", effect)).unwrap();
        assert_eq!(ex.name(), "random");
        assert_eq!(pairs_of_truth(&fx).len(), 6);
        let (_, ex) = load_scenario(&write(
            "fourier.toml",
            &format!("[bench]\nexcitation = \"fourier\"\n\n{effect}"),
        ))
        .unwrap();
        assert_eq!(ex.name(), "fourier");
        for (name, text) in [
            ("key.toml", format!("[bench]\nminutes = 3\n{effect}")),
            (
                "value.toml",
                format!("[bench]\nexcitation = \"task\"\n{effect}"),
            ),
            ("top.toml", format!("seed = 3\n{effect}")),
        ] {
            let err = load_scenario(&write(name, &text)).unwrap_err().to_string();
            assert!(!err.is_empty(), "{name}");
            assert!(
                err.contains("bench") || err.contains("unknown key"),
                "{name}: {err}"
            );
        }
    }
}
