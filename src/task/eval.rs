//! Teacher evaluation (independent success over N episodes from the stage's own reset states)
//! and the handoff buffers: successful terminal states of one stage, stored on disk, that seed
//! the next stage's episodes.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::env::{StageEnv, TaskError};
use super::obs::Stage;
use super::scripted::Script;
use crate::config::Config;
use crate::ppo::{ActorCritic, Ppo, RunningNorm, VecEnv};
use crate::sim::SimSnapshot;

/// Anything that maps a batch of raw teacher observations to actions in [-1, 1].
pub trait TeacherPolicy {
    fn act(&mut self, obs: &[f32], obs_dim: usize) -> Vec<f32>;
    fn name(&self) -> String;
}

/// The stage's scripted controller.
pub struct ScriptedTeacher {
    stage: Stage,
    script: Script,
}

impl ScriptedTeacher {
    pub fn new(stage: Stage, cfg: &Config) -> Self {
        ScriptedTeacher {
            stage,
            script: Script::new(cfg),
        }
    }
}

impl TeacherPolicy for ScriptedTeacher {
    fn act(&mut self, obs: &[f32], od: usize) -> Vec<f32> {
        self.script.actions(self.stage, obs, od)
    }
    fn name(&self) -> String {
        "scripted".into()
    }
}

/// A trained network, deterministic (its mean action).
pub struct NetworkTeacher {
    pub policy: ActorCritic,
    pub norm: RunningNorm,
    pub label: String,
}

impl TeacherPolicy for NetworkTeacher {
    fn act(&mut self, obs: &[f32], od: usize) -> Vec<f32> {
        Ppo::act_mean(&self.policy, &self.norm, obs, od)
    }
    fn name(&self) -> String {
        self.label.clone()
    }
}

/// `eval-teacher --json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    pub stage: Stage,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub failures: BTreeMap<String, usize>,
    pub policy: String,
    pub seed: u64,
    /// Episodes with at least one unintended robot–box contact, and with robot–table contact.
    pub unintended_contact_episodes: usize,
    pub robot_table_contact_episodes: usize,
    pub mean_unintended_contact_steps: f64,
    pub mean_episode_steps: f64,
    pub wall_s: f64,
    /// The same counts per box family (`task.boxes`), by name.
    #[serde(default)]
    pub per_box: BTreeMap<String, BoxCounts>,
    /// Every episode's start (box family, start position relative to its grasp region in the
    /// task frame, m) and outcome, for the success map (`success_map.png`); not in the JSON.
    #[serde(skip)]
    pub starts: Vec<EpisodeStart>,
}

/// Success and contact counts of one box family.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct BoxCounts {
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub unintended_contact_episodes: usize,
    pub robot_table_contact_episodes: usize,
}

/// One episode's start and whether it succeeded.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpisodeStart {
    pub family: String,
    pub xy: [f64; 2],
    pub success: bool,
}

/// Per-family counts of finished episodes: (family, success, unintended, table) tuples.
pub fn box_counts(
    names: &[String],
    episodes: impl Iterator<Item = (usize, bool, bool, bool)>,
) -> BTreeMap<String, BoxCounts> {
    let mut out: BTreeMap<String, BoxCounts> = BTreeMap::new();
    for (f, ok, unintended, table) in episodes {
        let name = names.get(f).cloned().unwrap_or_else(|| format!("box-{f}"));
        let c = out.entry(name).or_default();
        c.episodes += 1;
        c.successes += ok as usize;
        c.unintended_contact_episodes += unintended as usize;
        c.robot_table_contact_episodes += table as usize;
    }
    for c in out.values_mut() {
        c.success_rate = c.successes as f64 / c.episodes.max(1) as f64;
    }
    out
}

/// What to evaluate a policy on.
#[derive(Debug, Clone)]
pub struct EvalJob<'a> {
    pub cfg: &'a Config,
    pub stage: Stage,
    pub episodes: usize,
    /// Environments stepped together (the result does not depend on it).
    pub num_envs: usize,
    pub seed: u64,
    /// Simulation threads (0 = all cores).
    pub threads: usize,
    /// Start states for grasp and lift (a handoff buffer of the previous stage).
    pub resets: Vec<SimSnapshot>,
    /// Keep the successful terminal states (the next stage's handoff buffer).
    pub keep_terminal: bool,
}

/// Run `episodes` episodes (the first `episodes` started, so the sample is not biased toward
/// short episodes) and return the report and, if `keep_terminal`, the successful terminal states.
pub fn evaluate(
    job: EvalJob,
    policy: &mut dyn TeacherPolicy,
    mut on_episode: impl FnMut(usize),
) -> Result<(EvalReport, Vec<SimSnapshot>), TaskError> {
    let EvalJob {
        cfg,
        stage,
        episodes,
        num_envs,
        seed,
        threads,
        resets,
        keep_terminal,
    } = job;
    let t0 = std::time::Instant::now();
    let n = num_envs.min(episodes).max(1);
    let resets = super::env::stage_starts(cfg, stage, keep_terminal, resets);
    let mut env = StageEnv::new(cfg, stage, n, seed, threads, resets)?;
    env.collect_terminal = keep_terminal;
    let od = env.obs_dim();
    let mut obs = env.observations();
    let mut done: Vec<Option<super::env::Finished>> = vec![None; episodes];
    let mut count = 0;
    while count < episodes {
        let a = policy.act(&obs, od);
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(TaskError::Sim(crate::sim::SimError::BadAction {
                index: i % 6,
                value: a[i] as f64,
            }));
        }
        let r = env.step_checked(&a)?;
        obs = r.obs;
        for f in env.take_finished() {
            let k = f.index as usize;
            if k < episodes && done[k].is_none() {
                done[k] = Some(f);
                count += 1;
                on_episode(count);
            }
        }
    }
    let all: Vec<_> = done.into_iter().flatten().collect();
    let mut failures = BTreeMap::new();
    let mut terminal = vec![];
    let mut successes = 0;
    for f in &all {
        if f.outcome == super::Outcome::Success {
            successes += 1;
            if let Some(s) = &f.terminal {
                terminal.push(s.clone());
            }
        } else {
            *failures.entry(f.outcome.name().to_string()).or_insert(0) += 1;
        }
    }
    let m = all.len().max(1) as f64;
    let names: Vec<String> = cfg
        .task
        .box_families()
        .into_iter()
        .map(|f| f.name)
        .collect();
    let per_box = box_counts(
        &names,
        all.iter().map(|f| {
            (
                f.family,
                f.outcome == super::Outcome::Success,
                f.unintended_steps > 0,
                f.table_steps > 0,
            )
        }),
    );
    let starts = all
        .iter()
        .map(|f| EpisodeStart {
            family: names.get(f.family).cloned().unwrap_or_default(),
            xy: f.start_xy,
            success: f.outcome == super::Outcome::Success,
        })
        .collect();
    let report = EvalReport {
        stage,
        episodes: all.len(),
        successes,
        success_rate: successes as f64 / m,
        failures,
        policy: policy.name(),
        seed,
        unintended_contact_episodes: all.iter().filter(|f| f.unintended_steps > 0).count(),
        robot_table_contact_episodes: all.iter().filter(|f| f.table_steps > 0).count(),
        mean_unintended_contact_steps: all.iter().map(|f| f.unintended_steps as f64).sum::<f64>()
            / m,
        mean_episode_steps: all.iter().map(|f| f.steps as f64).sum::<f64>() / m,
        wall_s: t0.elapsed().as_secs_f64(),
        per_box,
        starts,
    };
    Ok((report, super::env::handoff_states(cfg, stage, terminal)))
}

impl EvalReport {
    /// The success map of the episodes' start positions, one panel per box family.
    pub fn plot_success_map(&self, path: &Path) -> Result<(), TaskError> {
        let what = format!("{:?} {}", self.stage, self.policy);
        Ok(plot_success_map(&self.starts, path, &what)?)
    }
}

/// Success over the box's start position relative to its grasp region (task frame, cm), one
/// panel per box family.
pub fn plot_success_map(
    starts: &[EpisodeStart],
    path: &Path,
    what: &str,
) -> Result<(), crate::report::PlotError> {
    let mut panels: Vec<crate::report::MapPanel> = vec![];
    for st in starts {
        let p = match panels.iter().position(|(n, _)| *n == st.family) {
            Some(i) => &mut panels[i],
            None => {
                panels.push((st.family.clone(), vec![]));
                let last = panels.len() - 1;
                &mut panels[last]
            }
        };
        p.1.push((100.0 * st.xy[0], 100.0 * st.xy[1], st.success));
    }
    let title = format!("{what}: success over the box start (relative to its grasp region)");
    crate::report::success_maps(
        path,
        &title,
        "x (cm, away from the robot)",
        "y (cm)",
        &panels,
    )
}

/// A handoff buffer on disk: the successful terminal states of `stage`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Handoff {
    pub format: String,
    /// The stage whose successful terminal states these are.
    pub stage: Stage,
    /// Which policy produced them.
    pub policy: String,
    pub states: Vec<SimSnapshot>,
}

pub const HANDOFF_FORMAT: &str = "calm-handoff-1";

impl Handoff {
    pub fn save(&self, path: &Path) -> Result<(), TaskError> {
        if let Some(d) = path.parent() {
            if !d.as_os_str().is_empty() {
                std::fs::create_dir_all(d).map_err(|e| TaskError::io(d, e))?;
            }
        }
        let text = serde_json::to_string(self).map_err(|e| TaskError::json(path, e))?;
        crate::report::write_atomic(path, &text).map_err(|e| TaskError::io(path, e))
    }

    /// Load and check a buffer; `for_stage` is the stage that will start from it (its states
    /// must come from the stage before).
    pub fn load(path: &Path, for_stage: Stage) -> Result<Handoff, TaskError> {
        let err = |m: String| TaskError::Handoff {
            path: path.display().to_string(),
            message: m,
        };
        let text = std::fs::read_to_string(path).map_err(|e| TaskError::io(path, e))?;
        let h: Handoff =
            serde_json::from_str(&text).map_err(|e| err(format!("not a handoff buffer: {e}")))?;
        if h.format != HANDOFF_FORMAT {
            return Err(err(format!(
                "format '{}', expected '{HANDOFF_FORMAT}'",
                h.format
            )));
        }
        let Some(want) = for_stage.previous() else {
            return Err(err(
                "the reposition stage starts from drawn scenes, not from a buffer".into(),
            ));
        };
        if h.stage != want {
            return Err(err(format!(
                "holds {:?} terminal states; the {:?} stage starts from {:?} states",
                h.stage, for_stage, want
            )));
        }
        if h.states.is_empty() {
            return Err(err("holds no states".into()));
        }
        for (i, s) in h.states.iter().enumerate() {
            s.validate().map_err(|m| err(format!("state {i}: {m}")))?;
        }
        Ok(h)
    }
}
