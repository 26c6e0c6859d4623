//! The demo's report: `demo.mcap` (every deploy topic, plus the measured, mapped and nominal
//! currents, the stage head's belief and the box height as plottable numbers), `report.md` and
//! its figures (box height with the lift line, joint currents, the stage head's belief).

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::json;

use super::{DemoError, Replayed};
use crate::deploy::{DeploySummary, LoggedEpisode};
use crate::record::foxglove::{pose_in_frame_schema, scene_update_schema};
use crate::record::McapLog;
use crate::report::{xy_panels, XyPanel};

/// What the report says about the run besides the data.
pub struct ReportMeta {
    pub command: String,
    pub policy: String,
    pub mapper: String,
    pub effects: String,
    pub seed: u64,
    pub lift_height: f64,
    pub hold_seconds: f64,
    pub policy_hz: f64,
}

/// One episode of the demo.
#[derive(Debug, Clone, Serialize)]
pub struct DemoEpisode {
    pub index: usize,
    /// The twin episode's seed (its box and start pose).
    pub seed: u64,
    pub box_size: [f64; 3],
    pub success: bool,
    pub stop: Option<String>,
    pub seconds: f64,
    pub policy_steps: usize,
    pub max_box_bottom: f64,
    /// The policy step the stage head first believed grasp / lift, if it did.
    pub first_grasp_step: Option<usize>,
    pub first_lift_step: Option<usize>,
    /// Steps where the log and the replay are compared.
    pub compared_steps: usize,
    /// Mean |measured − mapped| current per joint (A), and its mean over joints.
    pub current_mae_mapped_joint: [f64; 6],
    pub current_mae_mapped: f64,
    /// Mean |measured − nominal τ^sim/k_drive| current (A).
    pub current_mae_nominal: f64,
    /// RMS joint difference between the twin and the open-loop simulator replay (mrad).
    pub replay_q_rms_mrad: f64,
    /// Highest box bottom in the replay (m): whether the same actions lift the box in sim too.
    pub replay_max_box_bottom: f64,
}

pub struct DemoReport {
    pub report: PathBuf,
    pub mcap: PathBuf,
    pub figures: Vec<PathBuf>,
    pub episodes: Vec<DemoEpisode>,
}

fn softmax(l: &[f64; 3]) -> [f64; 3] {
    let m = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e = l.map(|x| (x - m).exp());
    let s: f64 = e.iter().sum();
    e.map(|x| x / s)
}

fn argmax(l: &[f64; 3]) -> usize {
    (0..3).max_by(|a, b| l[*a].total_cmp(&l[*b])).unwrap_or(0)
}

const STAGES: [&str; 3] = ["reposition", "grasp", "lift"];
const JOINTS: [&str; 6] = [
    "shoulder pan",
    "shoulder lift",
    "elbow",
    "wrist 1",
    "wrist 2",
    "wrist 3",
];

/// Compare one logged episode with its replay.
fn episode_row(
    e: &LoggedEpisode,
    r: &Replayed,
    o: &crate::deploy::EpisodeOutcome,
    seed: u64,
) -> DemoEpisode {
    let n = e.steps.len().min(r.mapped.len());
    let (mut mm, mut mn, mut dq) = ([0.0; 6], 0.0, 0.0);
    for k in 0..n {
        let s = &e.steps[k];
        for j in 0..6 {
            mm[j] += (s.current[j] - r.mapped[k][j]).abs();
            mn += (s.current[j] - r.nominal[k][j]).abs();
            dq += (s.q[j] - r.q[k][j]).powi(2);
        }
    }
    let nf = n.max(1) as f64;
    let mm = mm.map(|v| v / nf);
    let first = |stage: usize| {
        e.steps
            .iter()
            .position(|s| argmax(&s.stage_logits) == stage)
    };
    DemoEpisode {
        index: e.index,
        seed,
        box_size: e.box_size,
        success: o.success,
        stop: o.stop.clone(),
        seconds: o.seconds,
        policy_steps: o.policy_steps,
        max_box_bottom: o.max_box_bottom,
        first_grasp_step: first(1),
        first_lift_step: first(2),
        compared_steps: n,
        current_mae_mapped_joint: mm,
        current_mae_mapped: mm.iter().sum::<f64>() / 6.0,
        current_mae_nominal: mn / (6.0 * nf),
        replay_q_rms_mrad: 1e3 * (dq / (6.0 * nf)).sqrt(),
        replay_max_box_bottom: r
            .box_bottom
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Copy the deploy log into `demo.mcap` and add the comparison topics.
fn write_mcap(
    path: &Path,
    deploy_log: &Path,
    logged: &[LoggedEpisode],
    replays: &[Replayed],
    lift_height: f64,
) -> Result<PathBuf, DemoError> {
    let mut log = McapLog::create(path)?;
    let object = json!({"type": "object"});
    for m in crate::record::read_messages(deploy_log, None)? {
        let schema = match m.schema.as_str() {
            "foxglove.PoseInFrame" => pose_in_frame_schema(),
            "foxglove.SceneUpdate" => scene_update_schema(),
            _ => object.clone(),
        };
        let ch = log.channel(&m.topic, &m.schema, &schema)?;
        log.write(ch, m.log_time as f64 * 1e-9, &m.data)?;
    }
    let cur = log.channel("/demo/current", "calm.CurrentComparison", &object)?;
    let stage = log.channel("/demo/stage", "calm.StageBelief", &object)?;
    let height = log.channel("/demo/box_height", "calm.BoxHeight", &object)?;
    for (e, r) in logged.iter().zip(replays) {
        for (k, s) in e.steps.iter().enumerate().take(r.mapped.len()) {
            let t = s.t;
            log.write(
                cur,
                t,
                &json!({"t": t, "episode": e.index, "measured": s.current,
                        "mapped": r.mapped[k], "nominal": r.nominal[k]}),
            )?;
            let p = softmax(&s.stage_logits);
            log.write(
                stage,
                t,
                &json!({"t": t, "episode": e.index, "stage": argmax(&s.stage_logits),
                        "name": STAGES[argmax(&s.stage_logits)], "p": p}),
            )?;
            log.write(
                height,
                t,
                &json!({"t": t, "episode": e.index, "twin": s.box_bottom,
                        "sim_replay": r.box_bottom[k], "lift_height": lift_height}),
            )?;
        }
    }
    Ok(log.finish()?)
}

/// Seconds since the episode's first step.
fn times(e: &LoggedEpisode) -> Vec<f64> {
    let t0 = e.steps.first().map(|s| s.t).unwrap_or(0.0);
    e.steps.iter().map(|s| s.t - t0).collect()
}

/// The replay's box height as a plot series, ended where the box fell off the table (more
/// than 5 cm below its top), which would otherwise set the panel's scale to its fall.
fn replay_series(t: &[f64], bottom: &[f64]) -> (String, Vec<(f64, f64)>) {
    let v: Vec<(f64, f64)> = t
        .iter()
        .zip(bottom)
        .map(|(t, b)| (*t, *b))
        .take_while(|(_, b)| *b >= -0.05)
        .collect();
    let name = if v.len() < t.len().min(bottom.len()) {
        "sim replay (until the box fell off the table)"
    } else {
        "sim replay"
    };
    (name.into(), v)
}

fn figures(
    dir: &Path,
    logged: &[LoggedEpisode],
    replays: &[Replayed],
    lift: f64,
) -> Result<Vec<PathBuf>, DemoError> {
    let mut box_panels: Vec<XyPanel> = vec![];
    let mut stage_panels: Vec<XyPanel> = vec![];
    for (e, r) in logged.iter().zip(replays) {
        let t = times(e);
        let end = t.last().copied().unwrap_or(1.0);
        let twin = t.iter().zip(&e.steps).map(|(t, s)| (*t, s.box_bottom));
        box_panels.push((
            format!("episode {} (box bottom, m)", e.index),
            vec![
                ("twin (pose stream)".into(), twin.collect()),
                replay_series(&t, &r.box_bottom),
                (
                    format!("lift line {lift:.2} m"),
                    vec![(0.0, lift), (end, lift)],
                ),
            ],
        ));
        stage_panels.push((
            format!("episode {} (stage head belief)", e.index),
            (0..3)
                .map(|i| {
                    let v = t
                        .iter()
                        .zip(&e.steps)
                        .map(|(t, s)| (*t, softmax(&s.stage_logits)[i]))
                        .collect();
                    (format!("p({})", STAGES[i]), v)
                })
                .collect(),
        ));
    }
    let mut out = vec![];
    let p = dir.join("box_height.png");
    xy_panels(
        &p,
        "Box height: twin (tracked) and the same actions in the nominal simulator",
        "t [s]",
        &box_panels,
        "m",
    )?;
    out.push(p);
    if let (Some(e), Some(r)) = (logged.first(), replays.first()) {
        let t = times(e);
        let panels: Vec<XyPanel> = (0..6)
            .map(|j| {
                let pick = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
                    (0..t.len().min(r.mapped.len()))
                        .map(|k| (t[k], f(k)))
                        .collect()
                };
                (
                    format!("{} (A)", JOINTS[j]),
                    vec![
                        ("measured (twin)".into(), pick(&|k| e.steps[k].current[j])),
                        ("mapped (sim + mapper)".into(), pick(&|k| r.mapped[k][j])),
                        ("nominal τ/k (sim)".into(), pick(&|k| r.nominal[k][j])),
                    ],
                )
            })
            .collect();
        let p = dir.join("currents.png");
        xy_panels(
            &p,
            &format!("Joint currents, episode {}", e.index),
            "t [s]",
            &panels,
            "A",
        )?;
        out.push(p);
    }
    let p = dir.join("stage.png");
    xy_panels(
        &p,
        "The student's stage head: which stage it believes it is in",
        "t [s]",
        &stage_panels,
        "probability",
    )?;
    out.push(p);
    Ok(out)
}

/// Write `demo.mcap`, the figures and `report.md` into `dir`.
pub fn write_report(
    dir: &Path,
    deploy_log: &Path,
    deployed: &DeploySummary,
    logged: &[LoggedEpisode],
    replays: &[Replayed],
    meta: &ReportMeta,
) -> Result<DemoReport, DemoError> {
    let rows: Vec<DemoEpisode> = logged
        .iter()
        .zip(replays)
        .zip(&deployed.per_episode)
        .map(|((e, r), o)| episode_row(e, r, o, meta.seed + e.index as u64))
        .collect();
    let mcap = write_mcap(
        &dir.join("demo.mcap"),
        deploy_log,
        logged,
        replays,
        meta.lift_height,
    )?;
    let figs = figures(dir, logged, replays, meta.lift_height)?;
    let mut md = String::new();
    let push = |md: &mut String, s: &str| {
        md.push_str(s);
        md.push('\n');
    };
    push(&mut md, "# calm demo");
    push(&mut md, "");
    push(
        &mut md,
        &format!(
            "**{}/{} episodes lifted the box** (lowest corner ≥ {:.2} m for {:.0} s, judged from \
             the box pose stream) — the student `{}` deployed over RTDE on the hardware twin \
             (`{}`) served on loopback, with the safety layer.",
            deployed.successes,
            deployed.episodes,
            meta.lift_height,
            meta.hold_seconds,
            meta.policy,
            meta.effects
        ),
    );
    push(&mut md, "");
    push(
        &mut md,
        &format!("Command: `{}` (seed {}).", meta.command, meta.seed),
    );
    push(&mut md, "");
    push(&mut md, "## Episodes");
    push(&mut md, "");
    push(
        &mut md,
        "| episode | seed | box (cm) | result | time (s) | max box bottom (m) | stage head: grasp / lift from (s) | current MAE mapped / nominal (A) | replay: q RMS (mrad), max box bottom (m) |",
    );
    push(&mut md, "|---|---|---|---|---|---|---|---|---|");
    let secs = |k: Option<usize>| {
        k.map(|k| format!("{:.1}", k as f64 / meta.policy_hz))
            .unwrap_or_else(|| "–".into())
    };
    for r in &rows {
        let result = if r.success {
            "lifted".to_string()
        } else {
            format!(
                "not lifted{}",
                r.stop
                    .as_ref()
                    .map(|s| format!(" ({s})"))
                    .unwrap_or_else(|| " (time limit)".into())
            )
        };
        push(
            &mut md,
            &format!(
                "| {} | {} | {:.1} × {:.1} × {:.1} | {} | {:.1} | {:.3} | {} / {} | {:.3} / {:.3} | {:.1}, {:.3} |",
                r.index,
                r.seed,
                100.0 * r.box_size[0],
                100.0 * r.box_size[1],
                100.0 * r.box_size[2],
                result,
                r.seconds,
                r.max_box_bottom,
                secs(r.first_grasp_step),
                secs(r.first_lift_step),
                r.current_mae_mapped,
                r.current_mae_nominal,
                r.replay_q_rms_mrad,
                r.replay_max_box_bottom
            ),
        );
    }
    push(&mut md, "");
    push(
        &mut md,
        &format!(
            "Policy loop: {:.2} ms mean period, {:.2} ms p99 (30 Hz target: {:.2} ms). Stops: {}.",
            deployed.loop_.period_mean_ms,
            deployed.loop_.period_p99_ms,
            1e3 / meta.policy_hz,
            if deployed.stops.is_empty() {
                "none".to_string()
            } else {
                deployed
                    .stops
                    .iter()
                    .map(|(k, n)| format!("{k} × {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        ),
    );
    push(&mut md, "");
    push(&mut md, "## Current alignment on the deployed motion");
    push(&mut md, "");
    push(
        &mut md,
        &format!(
            "Each episode's actions are replayed open loop in the nominal simulator from the same \
             scene, with the current mapper (`{}`) streaming at 120 Hz as in demonstration \
             collection. *Mapped* is what the student saw in training; *measured* is what the \
             twin gives it now; *nominal* is τ^sim/k_drive. Where the replay's motion departs from \
             the twin's (contact, the twin's delay and friction), the comparison includes that \
             departure: the replay columns above say how far.",
            meta.mapper
        ),
    );
    push(&mut md, "");
    let mut head = "| episode |".to_string();
    let mut rule = "|---|".to_string();
    for j in JOINTS {
        head.push_str(&format!(" {j} |"));
        rule.push_str("---|");
    }
    push(&mut md, &(head + " mean | nominal mean |"));
    push(&mut md, &(rule + "---|---|"));
    for r in &rows {
        let mut line = format!("| {} |", r.index);
        for v in r.current_mae_mapped_joint {
            line.push_str(&format!(" {v:.3} |"));
        }
        line.push_str(&format!(
            " {:.3} | {:.3} |",
            r.current_mae_mapped, r.current_mae_nominal
        ));
        push(&mut md, &line);
    }
    push(&mut md, "");
    push(&mut md, "## Figures");
    push(&mut md, "");
    for f in &figs {
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("figure");
        push(&mut md, &format!("![{name}]({name})"));
        push(&mut md, "");
    }
    push(&mut md, "## The MCAP");
    push(&mut md, "");
    push(
        &mut md,
        "`demo.mcap` opens in Foxglove (File → Open local file). A 3D panel on `/deploy/scene` \
         (frame `world`) shows the measured arm, the table and the tracked box; Plot panels on \
         `/demo/current.measured[0]` against `/demo/current.mapped[0]` (and the other joints), \
         `/demo/box_height.twin` with `/demo/box_height.lift_height`, and `/demo/stage.p[2]` show \
         the figures above live; `/deploy/events` lists every episode start, success, timeout and \
         safety stop with its reason. `/robot/state`, `/deploy/observation`, `/deploy/action` and \
         `/box/pose` are the deploy log's own topics.",
    );
    let report = dir.join("report.md");
    crate::report::write_atomic(&report, &md).map_err(|e| DemoError::io(&report, e))?;
    Ok(DemoReport {
        report,
        mcap,
        figures: figs,
        episodes: rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_replay_series_ends_where_the_box_fell_off_the_table() {
        let t = [0.0, 0.1, 0.2, 0.3];
        let (name, v) = replay_series(&t, &[0.0, 0.1, -0.2, -40.0]);
        assert_eq!(v, vec![(0.0, 0.0), (0.1, 0.1)]);
        assert!(name.contains("fell off"), "{name}");
        let (name, v) = replay_series(&t, &[0.0, 0.1, 0.2, -0.01]);
        assert_eq!(v.len(), 4);
        assert_eq!(name, "sim replay");
    }
}
