//! DAgger for the student (paper § "Stage Aware Student and DAgger"): each round runs routed
//! episodes in which a Bernoulli(β) selector executes the router-selected teacher's action or
//! the student's, labels every visited state with the teacher's action (from its privileged
//! observation), aggregates the rounds with the demonstrations and retrains the student from
//! its previous weights. A round's data (`OUT/round-K`, a demonstration set holding every
//! episode, successful or not) and its student (`OUT/student-K`) are each written whole:
//! a killed run continues at the first missing one.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::actuator::Effects;
use crate::config::Config;
use crate::demos::{
    append_chunk, record, CurrentMode, DemoError, DemoSet, EpisodeEntry, EpisodeSteps, Manifest,
    ObservedBatch, ObserverSettings,
};
use crate::robot::Joints;
use crate::router::{act, End, RouterError};
use crate::student::{
    act_on, evaluate_student, load_student, save_student, train_student, StudentError,
    StudentEvalError, StudentEvalJob, StudentJob, StudentNet, StudentOutcome, StudentSpec,
};
use crate::task::{ObsHistory, TeacherPolicy};

#[derive(Debug, thiserror::Error)]
pub enum DaggerError {
    #[error(transparent)]
    Router(#[from] RouterError),
    #[error(transparent)]
    Student(#[from] StudentError),
    #[error(transparent)]
    Demos(#[from] DemoError),
    #[error(transparent)]
    Observed(#[from] crate::demos::ObservedError),
    #[error(transparent)]
    Eval(#[from] StudentEvalError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error("dagger: {0}")]
    Invalid(String),
}

/// What to run.
pub struct DaggerJob<'a> {
    pub cfg: &'a Config,
    /// The demonstrations the student was cloned from (aggregated with every round).
    pub demos: PathBuf,
    /// The student to start from.
    pub student: PathBuf,
    pub out: PathBuf,
    /// β per round: the probability that the teacher's action is executed.
    pub betas: Vec<f64>,
    pub episodes_per_round: usize,
    pub epochs_per_round: usize,
    /// Closed-loop validation episodes for each round's student (0: the last round is the
    /// result).
    pub select_episodes: usize,
    pub seed: u64,
    pub num_envs: usize,
    pub threads: usize,
    /// `Some((effects, name))`: the rounds and the selection run on the simulator plus these
    /// actuator effects (a twin plant, e.g. the gap diagnosis' identified effects), and the
    /// student observes that plant's measured current instead of its training channel — the
    /// fine-tuning that closes a task-level sim-to-real gap. `None`: the nominal simulator.
    pub twin: Option<(&'a Effects, String)>,
    /// Round folders of an earlier run (e.g. the student's own DAgger lineage), aggregated with
    /// the demonstrations and this run's rounds: fine-tuning keeps what those rounds taught.
    pub prior_rounds: Vec<PathBuf>,
}

/// One round's record.
#[derive(Debug, Clone, Serialize)]
pub struct RoundSummary {
    pub round: usize,
    pub beta: f64,
    pub episodes: usize,
    pub steps: usize,
    /// Of the round's mixed-control episodes, the fraction that reached the lift criterion.
    pub mixed_success_rate: f64,
    pub aggregated_steps: usize,
    pub student: String,
    pub training: Option<StudentOutcome>,
    /// The round's student's success on the validation episodes (when selecting).
    pub selection_success: Option<f64>,
}

/// What a round was run with (`round-K/round.json`): a resumed run must ask for the same.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct RoundInfo {
    beta: f64,
    episodes: usize,
    seed: u64,
    /// `sim`, or `twin:` and the effects' name.
    #[serde(default = "nominal_plant")]
    plant: String,
}

fn nominal_plant() -> String {
    "sim".into()
}

/// The complete `round-K` folders of a DAgger output folder, in round order.
pub fn round_folders(out: &Path) -> Result<Vec<PathBuf>, DaggerError> {
    let mut found: Vec<(usize, PathBuf)> = vec![];
    let entries = std::fs::read_dir(out)
        .map_err(|e| DaggerError::Invalid(format!("{}: {e}", out.display())))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if let Some(k) = name.strip_prefix("round-").and_then(|k| k.parse().ok()) {
            if Manifest::load(&e.path())
                .map(|m| m.complete)
                .unwrap_or(false)
            {
                found.push((k, e.path()));
            }
        }
    }
    if found.is_empty() {
        return Err(DaggerError::Invalid(format!(
            "{} holds no complete round-K folder",
            out.display()
        )));
    }
    found.sort();
    Ok(found.into_iter().map(|(_, p)| p).collect())
}

/// The seed of the selection episodes: a sequence no evaluation in the docs uses.
pub fn selection_seed(seed: u64) -> u64 {
    seed.wrapping_add(424_242)
}

#[derive(Debug, Clone, Serialize)]
pub struct DaggerSummary {
    pub rounds: Vec<RoundSummary>,
    /// The resulting student folder: the round with the best validation success when
    /// selecting — or the starting student, when no round beats it there — else the last.
    pub student: String,
    /// The starting student's success on the same validation episodes (when selecting).
    pub start_selection_success: Option<f64>,
    /// The last round's student.
    pub last_student: String,
}

/// Run `episodes` mixed-control episodes (the first ones started with `seed`) and return every
/// one with its teacher labels, and the fraction that succeeded.
#[allow(clippy::too_many_arguments)]
fn rollouts(
    cfg: &Config,
    net: &StudentNet,
    spec: &StudentSpec,
    teachers: &mut [&mut dyn TeacherPolicy; 3],
    beta: f64,
    episodes: usize,
    seed: u64,
    num_envs: usize,
    threads: usize,
    twin: Option<&Effects>,
) -> Result<(Vec<(EpisodeEntry, EpisodeSteps)>, f64), DaggerError> {
    let n = num_envs.min(episodes).max(1);
    let settings = ObserverSettings {
        current: if twin.is_some() {
            CurrentMode::Measured
        } else {
            spec.current
        },
        mapper: spec.mapper.as_deref().map(Path::new),
        latency: cfg.demos.pose_latency_steps,
        twin,
    };
    let mut ob = ObservedBatch::new(cfg, n, seed, threads, 0, settings)?;
    let selector = |i: usize, ob: &ObservedBatch| {
        ChaCha8Rng::seed_from_u64(ob.batch().episode_of(i).0 ^ 0xDA66_E700)
    };
    let mut rngs: Vec<ChaCha8Rng> = (0..n).map(|i| selector(i, &ob)).collect();
    let mut hist = vec![ObsHistory::new(); n];
    let mut steps: Vec<EpisodeSteps> = vec![vec![]; n];
    let mut done: Vec<Option<(EpisodeEntry, EpisodeSteps, bool)>> = vec![None; episodes];
    let mut count = 0;
    while count < episodes {
        let labels = act(ob.batch(), teachers)?;
        let stages = ob.batch().stages();
        for (i, o) in ob.observe().into_iter().enumerate() {
            hist[i].push(o);
            steps[i].push(record(&o, &labels[i], stages[i].index()));
        }
        let (own, _) = act_on(net, spec, &hist);
        let mut exec: Vec<Joints> = Vec::with_capacity(n);
        for i in 0..n {
            if own[i].iter().any(|v| !v.is_finite()) {
                return Err(DaggerError::Invalid(format!(
                    "the student's action for environment {i} is not finite"
                )));
            }
            exec.push(if rngs[i].random_bool(beta.clamp(0.0, 1.0)) {
                labels[i]
            } else {
                own[i]
            });
        }
        for f in ob.step(&exec)? {
            let i = f.env;
            let recs = std::mem::take(&mut steps[i]);
            let k = f.index as usize;
            if k < episodes && done[k].is_none() {
                let e = EpisodeEntry {
                    index: f.index,
                    seed: f.seed,
                    steps: recs.len(),
                    switches: f.switches,
                };
                done[k] = Some((e, recs, f.end == End::Success));
                count += 1;
            }
            hist[i].reset();
            rngs[i] = selector(i, &ob);
        }
    }
    let all: Vec<_> = done.into_iter().flatten().collect();
    let ok = all.iter().filter(|e| e.2).count() as f64 / all.len().max(1) as f64;
    Ok((all.into_iter().map(|(e, s, _)| (e, s)).collect(), ok))
}

/// The demonstrations and rounds 1..=r as one set, with the demonstrations' normalisation.
fn aggregate(demos: &DemoSet, rounds: &[DemoSet]) -> DemoSet {
    let mut set = demos.clone();
    for r in rounds {
        set.episodes.extend(r.episodes.iter().cloned());
        set.manifest.episodes += r.manifest.episodes;
        set.manifest.steps += r.manifest.steps;
    }
    set
}

/// Run the rounds (continuing a killed run at the first missing round or student).
pub fn dagger(
    job: &DaggerJob,
    teachers: [&mut dyn TeacherPolicy; 3],
    mut log: impl FnMut(&str),
) -> Result<DaggerSummary, DaggerError> {
    if job.betas.is_empty() || job.betas.iter().any(|b| !(0.0..=1.0).contains(b)) {
        return Err(DaggerError::Invalid(
            "--beta needs one value in [0, 1] per round".into(),
        ));
    }
    let mut teachers = teachers;
    let demos = DemoSet::load(&job.demos)?;
    let mut rounds: Vec<DemoSet> = job
        .prior_rounds
        .iter()
        .map(|d| DemoSet::load(d))
        .collect::<Result<_, _>>()?;
    if !job.prior_rounds.is_empty() {
        log(&format!(
            "aggregating {} earlier rounds ({} episodes) with the demonstrations",
            rounds.len(),
            rounds.iter().map(|r| r.episodes.len()).sum::<usize>()
        ));
    }
    let mut summary = vec![];
    let mut prev = job.student.clone();
    for (r, &beta) in job.betas.iter().enumerate() {
        let k = r + 1;
        let (round_dir, student_dir) = (
            job.out.join(format!("round-{k}")),
            job.out.join(format!("student-{k}")),
        );
        let (net, spec) = load_student(&prev)?;
        let info = RoundInfo {
            beta,
            episodes: job.episodes_per_round,
            seed: job.seed.wrapping_add(10_000 * k as u64),
            plant: job
                .twin
                .as_ref()
                .map_or_else(nominal_plant, |(_, n)| format!("twin:{n}")),
        };
        let info_path = round_dir.join("round.json");
        let done = Manifest::load(&round_dir)
            .map(|m| m.complete)
            .unwrap_or(false);
        if done {
            if let Ok(text) = std::fs::read_to_string(&info_path) {
                let had: RoundInfo = serde_json::from_str(&text)
                    .map_err(|e| DaggerError::Invalid(format!("{}: {e}", info_path.display())))?;
                if had != info {
                    return Err(DaggerError::Invalid(format!(
                        "{} was made with β {} and {} episodes (seed {}) on {}, this run asks for \
                         β {} and {} episodes on {}: use another --out or the same settings",
                        info_path.display(),
                        had.beta,
                        had.episodes,
                        had.seed,
                        had.plant,
                        info.beta,
                        info.episodes,
                        info.plant
                    )));
                }
            }
        }
        let mixed = if done {
            log(&format!("round {k}: data present"));
            None
        } else {
            log(&format!(
                "round {k}: β = {beta}, {} episodes",
                job.episodes_per_round
            ));
            let (eps, ok) = rollouts(
                job.cfg,
                &net,
                &spec,
                &mut teachers,
                beta,
                job.episodes_per_round,
                job.seed.wrapping_add(10_000 * k as u64),
                job.num_envs,
                job.threads,
                job.twin.as_ref().map(|(fx, _)| *fx),
            )?;
            let _ = std::fs::remove_dir_all(&round_dir);
            let mut settings = demos.manifest.settings.clone();
            settings.seed = job.seed.wrapping_add(10_000 * k as u64);
            let mut m = Manifest::new(settings, eps.len());
            append_chunk(&round_dir, &mut m, eps, job.episodes_per_round as u64, true)?;
            crate::report::write_atomic(&info_path, &serde_json::to_string_pretty(&info)?)
                .map_err(|e| DaggerError::Invalid(format!("{}: {e}", info_path.display())))?;
            Some(ok)
        };
        rounds.push(DemoSet::load(&round_dir)?);
        let set = aggregate(&demos, &rounds);
        let training = if student_dir.join("student.json").exists() {
            log(&format!("round {k}: student present"));
            None
        } else {
            let mut cfg = job.cfg.student.clone();
            cfg.epochs = job.epochs_per_round;
            let sj = StudentJob {
                set: &set,
                arch: spec.arch.clone(),
                cfg: &cfg,
                stage_head: spec.stage_head,
                seed: job.seed.wrapping_add(k as u64),
                checkpoint: student_dir.join("checkpoint"),
                resume: true,
                init_weights: Some(prev.join("weights.bpk")),
            };
            let (best, outcome) = train_student(sj, |_, _, _, _| {})?;
            let mut spec2 = spec.clone();
            spec2.demos = format!("{} + {} DAgger rounds", job.demos.display(), k);
            save_student(&student_dir, &best, &spec2, &outcome)?;
            log(&format!(
                "round {k}: retrained, held-out loss {:.4}",
                outcome.best_heldout_loss
            ));
            Some(outcome)
        };
        let selection_success = if job.select_episodes > 0 {
            Some(select(
                job,
                &student_dir,
                &student_dir.join("selection.json"),
                &mut log,
            )?)
        } else {
            None
        };
        let rs = rounds.last().map(|r| &r.manifest);
        summary.push(RoundSummary {
            round: k,
            beta,
            episodes: rs.map(|m| m.episodes).unwrap_or(0),
            steps: rs.map(|m| m.steps).unwrap_or(0),
            mixed_success_rate: mixed.unwrap_or(f64::NAN),
            aggregated_steps: set.manifest.steps,
            student: student_dir.display().to_string(),
            training,
            selection_success,
        });
        prev = student_dir;
    }
    let best = summary
        .iter()
        .filter_map(|r| r.selection_success.map(|s| (s, r)))
        .fold(None::<(f64, &RoundSummary)>, |b, (s, r)| match b {
            Some((bs, _)) if bs >= s => b,
            _ => Some((s, r)),
        });
    // The starting student is a candidate too: rounds that retrain a good student can make it
    // worse (closed-loop success swings by ±15 points between rounds at the quick size).
    let start = if job.select_episodes > 0 {
        Some(select(
            job,
            &job.student,
            &job.out.join("start-selection.json"),
            &mut log,
        )?)
    } else {
        None
    };
    let student = match (best, start) {
        (Some((bs, _)), Some(ss)) if ss > bs => {
            log(&format!(
                "no round beats the starting student on the selection episodes ({:.1} % vs {:.1} %): \
                 keeping {}",
                100.0 * ss,
                100.0 * bs,
                job.student.display()
            ));
            job.student.display().to_string()
        }
        (Some((_, r)), _) => r.student.clone(),
        (None, _) => prev.display().to_string(),
    };
    Ok(DaggerSummary {
        rounds: summary,
        student,
        start_selection_success: start,
        last_student: prev.display().to_string(),
    })
}

/// The closed-loop success of the student in `dir` on the selection episodes (kept in `cache`,
/// so a resumed run does not redo it).
fn select(
    job: &DaggerJob,
    dir: &Path,
    cache: &Path,
    log: &mut impl FnMut(&str),
) -> Result<f64, DaggerError> {
    #[derive(Serialize, Deserialize)]
    struct Selection {
        episodes: usize,
        seed: u64,
        success_rate: f64,
        #[serde(default = "nominal_plant")]
        plant: String,
    }
    let plant = job
        .twin
        .as_ref()
        .map_or_else(nominal_plant, |(_, n)| format!("twin:{n}"));
    let path = cache.to_path_buf();
    let seed = selection_seed(job.seed);
    if let Ok(text) = std::fs::read_to_string(&path) {
        if let Ok(s) = serde_json::from_str::<Selection>(&text) {
            if s.episodes == job.select_episodes && s.seed == seed && s.plant == plant {
                return Ok(s.success_rate);
            }
        }
    }
    let (net, spec) = load_student(dir)?;
    let rep = evaluate_student(
        StudentEvalJob {
            cfg: job.cfg,
            episodes: job.select_episodes,
            num_envs: job.num_envs,
            seed,
            threads: job.threads,
            mapper: None,
            twin: job.twin.as_ref().map(|(fx, _)| *fx),
        },
        &net,
        &spec,
        &dir.display().to_string(),
        |_| {},
    )?;
    let s = Selection {
        episodes: job.select_episodes,
        seed,
        success_rate: rep.report.success_rate,
        plant,
    };
    crate::report::write_atomic(&path, &serde_json::to_string_pretty(&s)?)
        .map_err(|e| DaggerError::Invalid(format!("{}: {e}", path.display())))?;
    log(&format!(
        "{}: {:.1} % on {} selection episodes (seed {seed})",
        dir.display(),
        100.0 * s.success_rate,
        s.episodes
    ));
    Ok(s.success_rate)
}
