//! The diagnosis report folder: `summary.md` and PNG figures.

use std::path::Path;

use super::locate::REGIMES;
use super::{Diagnosis, GapError};
use crate::report::{grouped_bars, line_panels, write_atomic};

/// The held-out MAE cell of one effect. Effects that the re-simulation refinement adds have no
/// before/after of their own (NaN): the cell says so instead of printing `NaN → NaN`.
fn heldout_cell(before: f64, after: f64) -> String {
    if before.is_finite() && after.is_finite() {
        format!("{before:.4} → {after:.4}")
    } else {
        "not measured alone (added by the re-simulation refinement)".to_string()
    }
}

/// The plausibility section: every identified value against its documented range
/// (`plausible.rs`), the ones outside it with what they would mean.
fn plausibility(d: &Diagnosis) -> String {
    let mut md = String::from("## Plausibility\n\n");
    if d.implausible.is_empty() {
        md += "Every identified value is inside its documented plausible range \
               (`src/gap/plausible.rs`, scaled by the arm's rated torques, speeds and payload).\n\n";
        return md;
    }
    md += "Outside the documented plausible range (`src/gap/plausible.rs`):\n\n\
           | effect | joint | parameter | value | plausible range | what it would mean |\n\
           |---|---|---|---|---|---|\n";
    for v in &d.implausible {
        md += &format!(
            "| {} | {} | {} | {:.4} | {:.4}–{:.4} | {} |\n",
            v.kind, v.joint, v.param, v.value, v.range[0], v.range[1], v.meaning
        );
    }
    md + "\n"
}

pub fn write_report(d: &Diagnosis, dir: &Path, source: &str) -> Result<(), GapError> {
    std::fs::create_dir_all(dir).map_err(|e| GapError::io(dir, e))?;
    let joints: Vec<String> = (0..6).map(crate::robot::joint_label).collect();
    // Where: MAE per regime per joint.
    let series: Vec<(String, Vec<f64>)> = REGIMES
        .iter()
        .filter(|r| **r != "contact")
        .map(|r| {
            (
                r.to_string(),
                d.where_
                    .per_joint
                    .iter()
                    .map(|pj| pj.regimes[*r]["mae"].as_f64().unwrap_or(f64::NAN))
                    .collect(),
            )
        })
        .collect();
    grouped_bars(
        &dir.join("where.png"),
        "Residual of the calibrated baseline by regime",
        "current MAE [A]",
        &joints,
        &series,
    )?;
    // Shrink per joint.
    let pj = &d.shrink.per_joint;
    let get = |f: fn(&super::JointShrink) -> f64| pj.iter().map(f).collect::<Vec<f64>>();
    let shrink_series = vec![
        ("nominal τ/k".to_string(), get(|p| p.current_mae_nominal)),
        (
            "calibrated (before)".to_string(),
            get(|p| p.current_mae_before),
        ),
        (
            "identified effects (after)".to_string(),
            get(|p| p.current_mae_after),
        ),
        (
            "re-simulated with effects".to_string(),
            get(|p| p.resim_current_mae_after),
        ),
    ];
    grouped_bars(
        &dir.join("shrink.png"),
        "Held-out current MAE per joint",
        "current MAE [A]",
        &joints,
        &shrink_series,
    )?;
    let panels: Vec<crate::report::Panel> = (0..6)
        .map(|j| {
            (
                crate::robot::joint_label(j),
                vec![
                    ("hardware current".to_string(), d.traces.hardware[j].clone()),
                    (
                        "calibrated baseline".to_string(),
                        d.traces.calibrated[j].clone(),
                    ),
                    (
                        "re-simulated with identified effects".to_string(),
                        d.traces.resim[j].clone(),
                    ),
                ],
            )
        })
        .collect();
    line_panels(
        &dir.join("traces.png"),
        "Held-out current: hardware vs calibrated baseline vs re-simulation",
        &d.traces.t,
        &panels,
        "current [A]",
    )?;

    let mut md = String::new();
    md += &format!("# Sim-to-real gap diagnosis\n\nRecording: `{source}` ({} model, {} hardware), {} samples, {:.1} s. Chronological split: first 80 % for fitting (its last quarter for selection), last 20 % held out. Diagnosis took {:.1} s.\n\n", d.model, d.hardware, d.samples, d.seconds, d.wall_s);
    md += "## Where the gap lies\n\nResidual of the calibrated baseline (per-joint `a·τ^sim + c`, fitted on the training split).\n\n| joint | MAE [A] | share | lag [ms] | q gap [mrad] | worst regime |\n|---|---|---|---|---|---|\n";
    for p in &d.where_.per_joint {
        let worst = REGIMES
            .iter()
            .filter_map(|r| p.regimes[*r]["mae"].as_f64().map(|m| (r, m)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(r, m)| format!("{r} ({m:.4} A)"))
            .unwrap_or_default();
        md += &format!(
            "| {} | {:.4} | {:.1} % | {:.1} | {:.3} | {} |\n",
            p.joint,
            p.mae,
            100.0 * p.share,
            1e3 * d.where_.lag_s[p.joint],
            1e3 * d.where_.q_mae[p.joint],
            worst
        );
    }
    md += "\n![where](where.png)\n\n## Which effects\n\nSelected by forward selection on the validation block; MAE on the held-out 20 % before and after each effect (mean over its joints).\n\n| effect | joints | parameters (± 1 σ) | held-out MAE before → after [A] |\n|---|---|---|---|\n";
    if d.effects.is_empty() {
        md += "| none | | no term reduced the validation error by ≥ 1 % | |\n";
    }
    for e in &d.effects {
        let params: Vec<String> = e
            .params
            .iter()
            .map(|(n, v)| {
                let sd = e
                    .uncertainty
                    .get(n)
                    .and_then(|u| u.as_array().cloned())
                    .unwrap_or_default();
                let vals: Vec<String> = v
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .enumerate()
                            .map(|(i, x)| {
                                format!(
                                    "{:.4}±{:.4}",
                                    x.as_f64().unwrap_or(0.0),
                                    sd.get(i).and_then(|s| s.as_f64()).unwrap_or(0.0)
                                )
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                format!("{n} = [{}]", vals.join(", "))
            })
            .collect();
        md += &format!(
            "| {} | {:?} | {} | {} |\n",
            e.kind,
            e.joints,
            params.join("; "),
            heldout_cell(e.heldout_mae_before, e.heldout_mae_after)
        );
    }
    md += &format!(
        "\nNoise floor (held-out residual std after the effects) [A]: {:?}\n\n",
        d.noise_floor.map(|x| (x * 1e4).round() / 1e4)
    );
    md += &plausibility(d);
    let s = &d.shrink;
    let pl = &d.position_loop;
    md += &format!(
        "## Position loop\n\nThe recording tracks its command with {:.3} mrad RMS, the simulator's PD \
         with {:.3} mrad ({:.1}× {}). {}\n\n",
        1e3 * pl.hw_tracking_rms,
        1e3 * pl.sim_tracking_rms,
        pl.tighter_by,
        if pl.tighter_by >= 1.0 { "closer" } else { "looser" },
        match (pl.feedforward_scale, pl.servo_tracking_rms) {
            (Some(scale), Some(rms)) => format!(
                "That is a model-based servo, stiffer than any PD the twin runs: the current is \
                 fitted against the torque of the nominal simulator with such a servo, and the \
                 re-simulation runs the recorded commands through the twin's servo \
                 (`feedforward`: the PD tracks the commanded trajectory and the drive adds the \
                 model torque of the commanded motion) with the identified joint effects. Its \
                 feed-forward scale, identified from the motion, is {scale:.3}; the re-simulated \
                 motion is then {:.3} mrad RMS from the recording's (training split). {}",
                1e3 * rms,
                match pl.command_delay {
                    Some(d) => format!(
                        "The motion trails the command by {:.1} ms, a command delay in front of \
                         the servo, re-simulated as a `delay` on every joint.",
                        1e3 * d
                    ),
                    None => "It has no command delay in front of it.".into(),
                }
            ),
            _ => "The re-simulation runs the recorded commands through the simulator's PD with the \
                  identified effects."
                .into(),
        }
    );
    let q_after = format!("{:.3} mrad", 1e3 * s.q_mae_after);
    md += &format!("## How far it shrinks\n\n| measure | before | after |\n|---|---|---|\n| held-out current MAE, nominal τ/k | {:.4} A | |\n| held-out current MAE, calibrated → identified effects | {:.4} A | {:.4} A ({:.0} % shrink) |\n| re-simulation with the identified effects | {:.4} A | {:.4} A ({:.0} % shrink) |\n| q tracking gap (sim vs hardware → re-simulation vs hardware) | {:.3} mrad | {} |\n\n![shrink](shrink.png)\n\n![traces](traces.png)\n\n",
        s.current_mae_nominal, s.current_mae_before, s.current_mae_after, 100.0 * s.shrink, s.current_mae_before, s.resim_current_mae_after, 100.0 * s.resim_shrink, 1e3 * s.q_mae_before, q_after);
    let missing: Vec<_> = d
        .excitation
        .iter()
        .filter(|e| !e.excited && e.joint_moves)
        .collect();
    md += &format!(
        "## Excitation\n\n{} of {} (joint, effect kind) pairs are excited enough to be identified \
         from this recording{}\n\n",
        d.excitation.len() - d.excitation.iter().filter(|e| !e.excited).count(),
        d.excitation.len(),
        if missing.is_empty() {
            " (joints without motion aside).".to_string()
        } else {
            "; on the moving joints these are not, so their effects cannot be found here:"
                .to_string()
        }
    );
    if !missing.is_empty() {
        md += "| joint | effect kind | measure | value | needed | recording that supplies it |\n|---|---|---|---|---|---|\n";
        for e in missing {
            md += &format!(
                "| {} | {} | {} | {:.4} | {} {} | `calm collect-current --excitation {}` |\n",
                e.joint,
                e.kind,
                e.measure,
                e.value,
                if e.measure.starts_with("smallest") {
                    "≤"
                } else {
                    "≥"
                },
                e.needed,
                e.remedy
            );
        }
        md += "\n";
    }
    if !d.notes.is_empty() {
        md += "## Notes\n\n";
        for n in &d.notes {
            md += &format!("- {n}\n");
        }
        md += "\n";
    }
    md += "## Identified effects file\n\n```toml\n";
    md += &d.effects_toml;
    md += "```\n";
    let summary = dir.join("summary.md");
    write_atomic(&summary, &md).map_err(|e| GapError::io(&summary, e))?;
    let effects = dir.join("effects.toml");
    write_atomic(&effects, &d.effects_toml).map_err(|e| GapError::io(&effects, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::heldout_cell;

    #[test]
    fn heldout_cell_says_when_an_effect_was_not_measured_alone() {
        assert_eq!(heldout_cell(0.2713, 0.0536), "0.2713 → 0.0536");
        for (b, a) in [(f64::NAN, f64::NAN), (0.1, f64::NAN)] {
            let c = heldout_cell(b, a);
            assert!(
                !c.contains("NaN") && c.contains("not measured alone"),
                "{c}"
            );
        }
    }
}
