//! Routed evaluation (`calm route`, the paper's Fig. 6a): the first N routed episodes started,
//! their stage progression, switches, failures and unintended contacts.

use std::collections::BTreeMap;

use serde::Serialize;

use super::batch::{task_plant, RoutedBatch, RoutedFinished};
use super::rule::End;
use super::RouterError;
use crate::actuator::Effects;
use crate::collect::CommandStream;
use crate::config::Config;
use crate::robot::Joints;
use crate::sim::SimSnapshot;
use crate::task::{box_counts, BoxCounts, EpisodeStart, Stage, TeacherPolicy};

/// What to evaluate the routed teachers on.
#[derive(Debug, Clone)]
pub struct RouteJob<'a> {
    pub cfg: &'a Config,
    pub episodes: usize,
    /// Environments stepped together (the result does not depend on it).
    pub num_envs: usize,
    pub seed: u64,
    /// Simulation threads (0 = all cores).
    pub threads: usize,
    /// `Some`: run on the hardware twin with these effects instead of the nominal simulator.
    pub twin: Option<&'a Effects>,
}

/// Fractions of episodes that completed each stage.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Reached {
    pub reposition: f64,
    pub grasp: f64,
    pub lift: f64,
}

impl Reached {
    /// Counts of episodes that completed each stage, as fractions of `n` (0 when `n` is 0).
    fn fractions((r, g, l): (usize, usize, usize), n: usize) -> Self {
        let m = n.max(1) as f64;
        Reached {
            reposition: r as f64 / m,
            grasp: g as f64 / m,
            lift: l as f64 / m,
        }
    }
}

/// Stage-to-stage success: of the episodes that completed the earlier stage, the fraction that
/// completed the next.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Conditional {
    pub r_to_g: f64,
    pub g_to_l: f64,
}

/// Why the unsuccessful episodes ended.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Failures {
    pub timeout_before_reposition: usize,
    pub timeout_after_reposition: usize,
    pub timeout_after_grasp: usize,
    /// Unsafe or unrecoverable ends by reason.
    #[serde(rename = "unsafe")]
    pub unsafe_: BTreeMap<String, usize>,
    /// The same by the stage whose teacher was acting.
    pub unsafe_by_stage: BTreeMap<String, BTreeMap<String, usize>>,
}

/// One box family's routed episodes: how far they got and why the others ended.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BoxStages {
    pub reached: Reached,
    pub failures: Failures,
}

/// `calm route --json`.
#[derive(Debug, Clone, Serialize)]
pub struct RouteReport {
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub success_ci95: [f64; 2],
    pub reached: Reached,
    pub conditional: Conditional,
    pub switches_per_episode: f64,
    pub failures: Failures,
    /// Episodes with at least one unintended robot–box contact, and with robot–table contact.
    pub unintended_contact_episodes: usize,
    pub robot_table_contact_episodes: usize,
    pub mean_unintended_contact_steps: f64,
    pub mean_episode_steps: f64,
    /// The teachers of reposition, grasp and lift.
    pub teachers: [String; 3],
    pub seed: u64,
    pub wall_s: f64,
    /// Success and contact counts per box family (`task.boxes`).
    pub per_box: BTreeMap<String, BoxCounts>,
    /// Stage progression and failures per box family.
    pub per_box_stages: BTreeMap<String, BoxStages>,
    /// Every episode's start and success, for the success map; not in the JSON.
    #[serde(skip)]
    pub starts: Vec<EpisodeStart>,
}

impl RouteReport {
    /// The success map of the episodes' start positions, one panel per box family.
    pub fn plot_success_map(
        &self,
        path: &std::path::Path,
        what: &str,
    ) -> Result<(), crate::report::PlotError> {
        crate::task::plot_success_map(&self.starts, path, what)
    }
}

/// Wilson score interval (95 %) of `k` successes in `n` trials.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (z, n, p) = (1.96f64, n as f64, k as f64 / n as f64);
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Run the first `episodes` routed episodes started with `teachers` (reposition, grasp, lift).
pub fn route(
    job: RouteJob,
    teachers: [&mut dyn TeacherPolicy; 3],
    on_episode: impl FnMut(usize),
) -> Result<RouteReport, RouterError> {
    Ok(route_keeping(job, teachers, None, on_episode)?.0)
}

/// As [`route`], also keeping the state of every hand-over to `handoff` in those episodes, in
/// episode order (with its routed history: the stage's starts as the router hands them over).
pub fn route_keeping(
    job: RouteJob,
    teachers: [&mut dyn TeacherPolicy; 3],
    handoff: Option<Stage>,
    mut on_episode: impl FnMut(usize),
) -> Result<(RouteReport, Vec<SimSnapshot>), RouterError> {
    let t0 = std::time::Instant::now();
    let names: [String; 3] = std::array::from_fn(|k| teachers[k].name());
    let mut teachers = teachers;
    let n = job.num_envs.min(job.episodes).max(1);
    let plant = task_plant(job.cfg, job.twin);
    let mut batch = RoutedBatch::on_plant(&plant, n, job.seed, job.threads, 0)?;
    if let Some(stage) = handoff {
        batch.record_handoffs(stage);
    }
    let mut kept: Vec<(u64, SimSnapshot)> = vec![];
    let mut done: Vec<Option<RoutedFinished>> = vec![None; job.episodes];
    let mut count = 0;
    while count < job.episodes {
        let actions = act(&batch, &mut teachers)?;
        batch.step(&actions)?;
        kept.extend(
            batch
                .take_handoffs()
                .into_iter()
                .filter(|(k, _)| (*k as usize) < job.episodes),
        );
        for f in batch.take_finished() {
            let k = f.index as usize;
            if k < job.episodes && done[k].is_none() {
                done[k] = Some(f);
                count += 1;
                on_episode(count);
            }
        }
    }
    let all: Vec<RoutedFinished> = done.into_iter().flatten().collect();
    // Stable: an episode's hand-overs keep their order.
    kept.sort_by_key(|(k, _)| *k);
    let states = kept.into_iter().map(|(_, s)| s).collect();
    let r = report(&all, names, job.cfg, job.seed, t0.elapsed().as_secs_f64());
    Ok((r, states))
}

/// The commanded joint streams of the first `episodes` routed episodes (in start order, every
/// episode whatever its end): the task's own motions — slow approaches, pushes against the box,
/// squeezes held through the lift — for the mapper's task excitation.
pub fn command_streams(
    job: RouteJob,
    teachers: [&mut dyn TeacherPolicy; 3],
    mut on_episode: impl FnMut(usize),
) -> Result<Vec<CommandStream>, RouterError> {
    let mut teachers = teachers;
    let n = job.num_envs.min(job.episodes).max(1);
    let plant = task_plant(job.cfg, job.twin);
    let mut batch = RoutedBatch::on_plant(&plant, n, job.seed, job.threads, 0)?;
    batch.record_commands();
    let mut done: Vec<Option<CommandStream>> = vec![None; job.episodes];
    let mut count = 0;
    while count < job.episodes {
        let actions = act(&batch, &mut teachers)?;
        batch.step(&actions)?;
        for (k, stream) in batch.take_commands() {
            let k = k as usize;
            if k < job.episodes && done[k].is_none() {
                done[k] = Some(stream);
                count += 1;
                on_episode(count);
            }
        }
    }
    Ok(done.into_iter().flatten().collect())
}

/// Every environment's action from its active teacher (one batched call per teacher).
pub fn act(
    batch: &RoutedBatch,
    teachers: &mut [&mut dyn TeacherPolicy; 3],
) -> Result<Vec<Joints>, RouterError> {
    let stages = batch.stages();
    let mut actions = vec![[0.0; 6]; batch.len()];
    for stage in Stage::ALL {
        let envs: Vec<usize> = (0..batch.len()).filter(|&i| stages[i] == stage).collect();
        if envs.is_empty() {
            continue;
        }
        let od = stage.teacher_obs_dim();
        let mut obs = Vec::with_capacity(envs.len() * od);
        for &i in &envs {
            batch.teacher_observation(i, &mut obs);
        }
        let a = teachers[stage.index()].act(&obs, od);
        if a.len() != envs.len() * 6 {
            return Err(RouterError::Teacher {
                stage,
                message: format!(
                    "returned {} values for {} environments",
                    a.len(),
                    envs.len()
                ),
            });
        }
        for (j, &i) in envs.iter().enumerate() {
            actions[i] = std::array::from_fn(|k| a[j * 6 + k] as f64);
        }
    }
    Ok(actions)
}

/// The report of finished routed episodes (`teachers` names the policies that acted).
pub fn report(
    all: &[RoutedFinished],
    teachers: [String; 3],
    cfg: &Config,
    seed: u64,
    wall_s: f64,
) -> RouteReport {
    let n = all.len();
    let m = n.max(1) as f64;
    let box_names: Vec<String> = cfg
        .task
        .box_families()
        .into_iter()
        .map(|f| f.name)
        .collect();
    let successes = all.iter().filter(|f| f.end == End::Success).count();
    let (r, g, l) = reached_counts(all.iter());
    let ratio = |a: usize, b: usize| if b > 0 { a as f64 / b as f64 } else { 0.0 };
    let failures = failures_of(all.iter());
    let per_box_stages = box_names
        .iter()
        .enumerate()
        .filter_map(|(k, name)| {
            let of = || all.iter().filter(move |f| f.family == k);
            let n = of().count();
            (n > 0).then(|| {
                let stages = BoxStages {
                    reached: Reached::fractions(reached_counts(of()), n),
                    failures: failures_of(of()),
                };
                (name.clone(), stages)
            })
        })
        .collect();
    RouteReport {
        episodes: n,
        successes,
        success_rate: successes as f64 / m,
        success_ci95: wilson95(successes, n),
        reached: Reached::fractions((r, g, l), n),
        conditional: Conditional {
            r_to_g: ratio(g, r),
            g_to_l: ratio(l, g),
        },
        switches_per_episode: all.iter().map(|f| f.switches as f64).sum::<f64>() / m,
        failures,
        unintended_contact_episodes: all.iter().filter(|f| f.unintended_steps > 0).count(),
        robot_table_contact_episodes: all.iter().filter(|f| f.table_steps > 0).count(),
        mean_unintended_contact_steps: all.iter().map(|f| f.unintended_steps as f64).sum::<f64>()
            / m,
        mean_episode_steps: all.iter().map(|f| f.steps as f64).sum::<f64>() / m,
        teachers,
        seed,
        wall_s,
        per_box: box_counts(
            &box_names,
            all.iter().map(|f| {
                (
                    f.family,
                    f.end == End::Success,
                    f.unintended_steps > 0,
                    f.table_steps > 0,
                )
            }),
        ),
        per_box_stages,
        starts: all
            .iter()
            .map(|f| EpisodeStart {
                family: box_names.get(f.family).cloned().unwrap_or_default(),
                xy: f.start_xy,
                success: f.end == End::Success,
            })
            .collect(),
    }
}

/// Episodes that completed reposition, grasp and lift.
fn reached_counts<'a>(eps: impl Iterator<Item = &'a RoutedFinished>) -> (usize, usize, usize) {
    eps.fold((0, 0, 0), |(r, g, l), f| {
        (
            r + f.reached[0] as usize,
            g + f.reached[1] as usize,
            l + f.reached[2] as usize,
        )
    })
}

/// Why the unsuccessful ones of these episodes ended.
fn failures_of<'a>(eps: impl Iterator<Item = &'a RoutedFinished>) -> Failures {
    let mut failures = Failures {
        timeout_before_reposition: 0,
        timeout_after_reposition: 0,
        timeout_after_grasp: 0,
        unsafe_: BTreeMap::new(),
        unsafe_by_stage: BTreeMap::new(),
    };
    for f in eps {
        match f.end {
            End::Success => {}
            End::Timeout if f.reached[1] => failures.timeout_after_grasp += 1,
            End::Timeout if f.reached[0] => failures.timeout_after_reposition += 1,
            End::Timeout => failures.timeout_before_reposition += 1,
            End::Unsafe(o) => {
                *failures.unsafe_.entry(o.name().to_string()).or_insert(0) += 1;
                *failures
                    .unsafe_by_stage
                    .entry(crate::task::teacher::stage_label(f.stage).to_string())
                    .or_default()
                    .entry(o.name().to_string())
                    .or_insert(0) += 1;
            }
        }
    }
    failures
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_brackets_the_rate_and_narrows_with_n() {
        let [lo, hi] = wilson95(90, 100);
        assert!(lo < 0.9 && hi > 0.9 && lo > 0.8 && hi < 0.96, "{lo} {hi}");
        let [lo2, hi2] = wilson95(900, 1000);
        assert!(hi2 - lo2 < hi - lo);
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
        assert!(wilson95(0, 10)[0] == 0.0 && wilson95(10, 10)[1] == 1.0);
    }
}
