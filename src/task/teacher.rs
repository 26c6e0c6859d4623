//! Teacher training: behaviour cloning from the scripted controller (with DAgger relabelling) as
//! a warm start, then PPO with model selection, checkpoints ([`crate::nn::Checkpoint`]) and a
//! final evaluation. [`train_teacher`] runs the steps: [`start`] (fresh with the warm start, or
//! resumed), [`run_ppo`] (iterations, selection, checkpoints), [`final_evaluation`] and
//! [`write_outcome`].

use std::io::Write;
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::env::{StageEnv, TaskError};
use super::eval::{evaluate, EvalJob, EvalReport, Handoff, NetworkTeacher, HANDOFF_FORMAT};
use super::obs::Stage;
use super::scripted::Script;
use crate::config::Config;
use crate::nn::Checkpoint;
use crate::ppo::{IterationStats, PolicyArch, Ppo, PpoError, VecEnv};
use crate::sim::SimSnapshot;

/// Load a trained teacher folder (policy.bpk + state.json) for `stage`.
pub fn load_teacher(dir: &Path, stage: Stage) -> Result<NetworkTeacher, PpoError> {
    let (policy, norm, arch) = Ppo::load_policy(dir)?;
    if arch.obs_dim != stage.teacher_obs_dim() || arch.act_dim != 6 {
        return Err(PpoError::Checkpoint {
            path: dir.display().to_string(),
            message: format!(
                "policy takes {} observations, the {:?} teacher {}",
                arch.obs_dim,
                stage,
                stage.teacher_obs_dim()
            ),
        });
    }
    Ok(NetworkTeacher {
        policy,
        norm,
        label: dir.display().to_string(),
    })
}

/// A handoff buffer made by running a trained teacher of the stage before `stage`: its
/// successful terminal states over `episodes` independent episodes. `prev_resets` are that
/// teacher's own start states (none for reposition).
pub struct HandoffJob<'a> {
    pub cfg: &'a Config,
    /// The stage that will start from the buffer (grasp or lift).
    pub stage: Stage,
    /// The previous stage's teacher folder.
    pub teacher: &'a Path,
    pub prev_resets: Vec<SimSnapshot>,
    pub episodes: usize,
    pub seed: u64,
    pub threads: usize,
}

/// Build the handoff buffer of [`HandoffJob`]: the buffer and the previous teacher's
/// evaluation report (its success rate is the buffer's yield).
pub fn handoff_from_teacher(
    job: HandoffJob,
    on_episode: impl FnMut(usize),
) -> Result<(Handoff, EvalReport), TaskError> {
    let Some(prev) = job.stage.previous() else {
        return Err(TaskError::NoHandoffStage(job.stage));
    };
    let mut teacher = load_teacher(job.teacher, prev)?;
    let eval = EvalJob {
        cfg: job.cfg,
        stage: prev,
        episodes: job.episodes,
        num_envs: 32,
        seed: job.seed,
        threads: job.threads,
        resets: job.prev_resets,
        keep_terminal: true,
    };
    let (report, states) = evaluate(eval, &mut teacher, on_episode)?;
    if states.is_empty() {
        return Err(TaskError::Handoff {
            path: job.teacher.display().to_string(),
            message: format!(
                "the {prev:?} teacher succeeded in none of {} episodes: no start states for {:?}",
                report.episodes, job.stage
            ),
        });
    }
    let h = Handoff {
        format: HANDOFF_FORMAT.into(),
        stage: prev,
        policy: job.teacher.display().to_string(),
        states,
    };
    Ok((h, report))
}

/// Everything `train-teacher` needs.
pub struct TeacherJob {
    pub cfg: Config,
    pub stage: Stage,
    pub out: PathBuf,
    pub seed: u64,
    /// Start states for grasp and lift (a handoff buffer of the previous stage).
    pub resets: Vec<SimSnapshot>,
    pub resume: bool,
    pub threads: usize,
    /// Stop PPO after this many minutes (a checkpoint is written; `--resume` continues).
    pub max_minutes: Option<f64>,
    /// Where `resets` came from (a file, or the teacher whose terminal states they are); `None`
    /// on a resume that reuses the folder's stored resets: the earlier run's `metrics.json`
    /// says.
    pub resets_from: Option<String>,
}

impl TeacherJob {
    /// The start states as the stage's episodes use them ([`super::env::stage_starts`]); the
    /// stored `resets.json` keeps `resets` whole, lead-ins included, for the next stage's buffer.
    pub fn starts(&self) -> Vec<SimSnapshot> {
        super::env::stage_starts(&self.cfg, self.stage, false, self.resets.clone())
    }
}

/// Behaviour-cloning summary (bc.json).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BcReport {
    pub rounds: usize,
    pub samples: usize,
    /// MSE of the last epoch after each round.
    pub mse: Vec<f64>,
    /// Success rate of the episodes that ended while collecting each round (round 0 = script).
    pub collect_success: Vec<f64>,
    pub wall_s: f64,
}

/// Model selection state (selection.json): (iteration, deterministic success) pairs and the best.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Selection {
    pub history: Vec<(usize, f64)>,
    pub best_iteration: Option<usize>,
    pub best_success: f64,
}

/// The result of a training run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TeacherOutcome {
    pub stage: Stage,
    pub iterations: usize,
    pub finished: bool,
    pub bc: Option<BcReport>,
    /// The iteration whose policy was kept, and its success on the selection episodes.
    pub selected_iteration: Option<usize>,
    pub selection_success: f64,
    pub eval: Option<EvalReport>,
    /// The kept and the final iteration over the same evaluation episodes (a finished run).
    #[serde(default)]
    pub curve_end: Option<CurveEnd>,
    /// Seconds of training over every invocation that wrote this outcome (a resumed run adds
    /// its own to the earlier `metrics.json`'s; the evaluations are not counted).
    pub train_wall_s: f64,
    /// Where the start states of grasp and lift came from.
    #[serde(default)]
    pub resets_from: Option<String>,
}

/// The end of a learning curve checked on the evaluation episodes: the kept and the final
/// iteration's deterministic policies over the same `teacher.eval_episodes` (seed +
/// 1,000,000). The kept iteration's selection score is the best of every `select_every`
/// iteration's score on `select_episodes`, so it sits above that policy's own success by about
/// the spread of those scores (at 90 % and 256 episodes one standard error is 1.9 points); the
/// evaluation episodes played no part in the choice.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CurveEnd {
    pub kept_iteration: usize,
    pub kept_success: f64,
    pub final_iteration: usize,
    pub final_success: f64,
    pub episodes: usize,
}

impl CurveEnd {
    /// How far (percentage points) the final iteration ends below the kept one; negative when
    /// it ends above.
    pub fn drop_points(&self) -> f64 {
        100.0 * (self.kept_success - self.final_success)
    }
}

/// The policy architecture of a teacher for `stage` under `cfg`.
pub fn teacher_arch(cfg: &Config, stage: Stage) -> PolicyArch {
    PolicyArch {
        obs_dim: stage.teacher_obs_dim(),
        act_dim: 6,
        hidden: cfg.ppo.hidden.clone(),
        activation: cfg.ppo.activation.clone(),
        init_log_std: cfg.ppo.init_log_std,
    }
}

/// Collect DAgger-relabelled data and clone the script into `ppo`'s actor.
fn warm_start(
    job: &TeacherJob,
    ppo: &mut Ppo,
    mut log: impl FnMut(&str),
) -> Result<BcReport, TaskError> {
    let t0 = std::time::Instant::now();
    let tc = &job.cfg.teacher;
    let mut env = StageEnv::new(
        &job.cfg,
        job.stage,
        job.cfg.ppo.num_envs,
        job.seed ^ 0xB0C,
        job.threads,
        job.starts(),
    )?;
    let od = env.obs_dim();
    let mut rng = ChaCha8Rng::seed_from_u64(job.seed ^ 0xDA66E5);
    let noise = Normal::new(0.0, tc.bc_noise.max(1e-12)).expect("finite std");
    let (mut all_obs, mut all_act) = (vec![], vec![]);
    let mut rep = BcReport {
        rounds: tc.bc_rounds,
        samples: 0,
        mse: vec![],
        collect_success: vec![],
        wall_s: 0.0,
    };
    let script = Script::new(&job.cfg);
    for round in 0..tc.bc_rounds {
        let mut obs = env.observations();
        let (mut ok, mut ended) = (0usize, 0usize);
        let policy = ppo.policy();
        for _ in 0..tc.bc_steps {
            let labels = script.actions(job.stage, &obs, od);
            let exec = if round == 0 {
                labels.clone()
            } else {
                Ppo::act_mean(&policy, &ppo.norm, &obs, od)
            };
            let exec: Vec<f32> = exec
                .iter()
                .map(|a| {
                    if tc.bc_noise > 0.0 {
                        (a + noise.sample(&mut rng) as f32).clamp(-1.0, 1.0)
                    } else {
                        *a
                    }
                })
                .collect();
            all_obs.extend_from_slice(&obs);
            all_act.extend_from_slice(&labels);
            let r = env.step_checked(&exec)?;
            for s in r.success.iter().flatten() {
                ended += 1;
                ok += *s as usize;
            }
            obs = r.obs;
        }
        let _ = env.take_finished();
        rep.collect_success.push(if ended > 0 {
            ok as f64 / ended as f64
        } else {
            f64::NAN
        });
        let mse = ppo.behaviour_clone(&all_obs, &all_act, tc.bc_epochs, tc.bc_batch, tc.bc_lr)?;
        rep.mse.push(mse);
        log(&format!(
            "bc round {round}: {} samples, mse {mse:.5}, success while collecting {:.2}",
            all_obs.len() / od,
            rep.collect_success[round]
        ));
    }
    rep.samples = all_obs.len() / od;
    rep.wall_s = t0.elapsed().as_secs_f64();
    Ok(rep)
}

/// Metrics lines of a resumed run: keep those up to the checkpoint's iteration.
fn trim_log(path: &Path, upto: usize) -> Result<(), TaskError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    // Lines are read as plain JSON: NaN metrics (no episode ended in an iteration) are `null`.
    let iteration = |l: &str| {
        serde_json::from_str::<serde_json::Value>(l)
            .ok()
            .and_then(|v| v["iteration"].as_u64())
    };
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| iteration(l).is_some_and(|i| i as usize <= upto))
        .collect();
    let mut body = kept.join("\n");
    if !body.is_empty() {
        body.push('\n');
    }
    crate::report::write_atomic(path, &body).map_err(|e| TaskError::io(path, e))
}

/// The learning curve PNG from the metrics log.
/// The learning curve of a teacher run: return, stochastic training success with the
/// deterministic selection scores (`deterministic`: iteration, success) over it, KL, learning
/// rate and entropy per iteration.
pub fn plot_curve(
    log: &Path,
    png: &Path,
    stage: Stage,
    deterministic: &[(usize, f64)],
    end: Option<&CurveEnd>,
) -> Result<(), TaskError> {
    let text = std::fs::read_to_string(log).map_err(|e| TaskError::io(log, e))?;
    let rows: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    let num = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    let t: Vec<f64> = rows.iter().map(|r| num(r, "iteration")).collect();
    // Iterations in which no episode ended carry the last value forward.
    let col = |f: &dyn Fn(&serde_json::Value) -> f64| {
        let mut last = f64::NAN;
        rows.iter()
            .map(|r| {
                let v = f(r);
                if v.is_finite() {
                    last = v;
                }
                last
            })
            .collect::<Vec<f64>>()
    };
    let line = |v: Vec<f64>| -> Vec<(f64, f64)> { t.iter().copied().zip(v).collect() };
    let det: Vec<(f64, f64)> = deterministic.iter().map(|&(i, s)| (i as f64, s)).collect();
    let panels: Vec<crate::report::XyPanel> = vec![
        (
            "mean return".to_string(),
            vec![("return".to_string(), line(col(&|r| num(r, "mean_return"))))],
        ),
        (
            "stage success: noisy policy (training) and mean policy (selection)".to_string(),
            vec![
                (
                    "training".to_string(),
                    line(col(&|r| num(r, "success_rate"))),
                ),
                ("deterministic".to_string(), det),
            ]
            .into_iter()
            .chain(end.map(|e| {
                (
                    format!("kept and final, {} evaluation episodes", e.episodes),
                    vec![
                        (e.kept_iteration as f64, e.kept_success),
                        (e.final_iteration as f64, e.final_success),
                    ],
                )
            }))
            .collect(),
        ),
        (
            "KL".to_string(),
            vec![("kl".to_string(), line(col(&|r| num(r, "kl"))))],
        ),
        (
            "learning rate x 1000, entropy / 10".to_string(),
            vec![
                (
                    "lr x 1000".to_string(),
                    line(col(&|r| num(r, "lr") * 1000.0)),
                ),
                (
                    "entropy/10".to_string(),
                    line(col(&|r| num(r, "entropy") / 10.0)),
                ),
            ],
        ),
    ];
    crate::report::xy_panels(
        png,
        &format!("{stage:?} teacher: PPO after the warm start"),
        "PPO iteration",
        &panels,
        "",
    )
    .map_err(TaskError::from)
}

/// Train a teacher: warm start (unless resuming), PPO with checkpoints, final evaluation.
pub fn train_teacher(
    job: &TeacherJob,
    mut on_iter: impl FnMut(&IterationStats),
    mut log: impl FnMut(&str),
) -> Result<TeacherOutcome, TaskError> {
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&job.out).map_err(|e| TaskError::io(&job.out, e))?;
    let files = Files::of(&job.out);
    // What an earlier invocation on this folder recorded (a resume carries its time and the
    // resets' origin over). Read as plain JSON: an outcome's non-finite figures are nulls.
    let earlier: Option<serde_json::Value> = job
        .resume
        .then(|| std::fs::read_to_string(job.out.join("metrics.json")).ok())
        .flatten()
        .and_then(|t| serde_json::from_str(&t).ok());
    let earlier_wall_s = earlier
        .as_ref()
        .and_then(|v| v["train_wall_s"].as_f64())
        .unwrap_or(0.0);
    let earlier_resets_from = earlier
        .as_ref()
        .and_then(|v| v["resets_from"].as_str().map(str::to_string));
    let (mut ppo, bc) = start(job, &files, &mut log)?;
    if let Some(prev) = job.stage.previous() {
        Handoff {
            format: HANDOFF_FORMAT.into(),
            stage: prev,
            policy: "training resets".into(),
            states: job.resets.clone(),
        }
        .save(&job.out.join("resets.json"))?;
    }
    let deadline = job
        .max_minutes
        .map(|m| t0 + std::time::Duration::from_secs_f64(m * 60.0));
    let sel = run_ppo(job, &files, &mut ppo, deadline, &mut on_iter, &mut log)?;
    let finished = ppo.iteration >= job.cfg.teacher.iterations;
    let train_wall_s = earlier_wall_s + t0.elapsed().as_secs_f64();
    let (eval, curve_end) = if finished {
        let r = final_evaluation(job, &files)?;
        log(&format!(
            "evaluation: {}/{} successes",
            r.successes, r.episodes
        ));
        let end = curve_end(job, &ppo, sel.best_iteration, &r)?;
        log(&format!(
            "curve end on the {} evaluation episodes: kept iteration {} {:.3}, final {} {:.3}",
            end.episodes,
            end.kept_iteration,
            end.kept_success,
            end.final_iteration,
            end.final_success
        ));
        (Some(r), Some(end))
    } else {
        (None, None)
    };
    plot_curve(
        &files.metrics,
        &job.out.join("learning_curve.png"),
        job.stage,
        &sel.history,
        curve_end.as_ref(),
    )?;
    let out = TeacherOutcome {
        stage: job.stage,
        iterations: ppo.iteration,
        finished,
        bc,
        selected_iteration: sel.best_iteration,
        selection_success: sel.best_success,
        eval,
        curve_end,
        train_wall_s,
        resets_from: job.resets_from.clone().or_else(|| {
            earlier_resets_from.or_else(|| {
                job.stage
                    .previous()
                    .map(|_| job.out.join("resets.json").display().to_string())
            })
        }),
    };
    write_outcome(job, &out)?;
    Ok(out)
}

/// The files of a teacher folder during training.
struct Files {
    /// The resumable PPO state.
    checkpoint: Checkpoint,
    /// The policy kept by model selection.
    best: Checkpoint,
    metrics: PathBuf,
    selection: PathBuf,
    bc: PathBuf,
}

impl Files {
    fn of(out: &Path) -> Self {
        Files {
            checkpoint: Checkpoint::new(out.join("checkpoint")),
            best: Checkpoint::new(out.join("best")),
            metrics: out.join("metrics.jsonl"),
            selection: out.join("selection.json"),
            bc: out.join("bc.json"),
        }
    }
}

fn ppo_settings(job: &TeacherJob) -> crate::config::PpoSection {
    let mut ppo_cfg = job.cfg.ppo.clone();
    ppo_cfg.kl_target = job.cfg.teacher.ppo_kl_target;
    ppo_cfg
}

/// A resumed run from the checkpoint (its metrics log trimmed to it), or a fresh one: the
/// behaviour-cloning warm start, the exploration noise and PPO rate of the fine-tuning, and a
/// first checkpoint.
fn start(
    job: &TeacherJob,
    files: &Files,
    log: &mut impl FnMut(&str),
) -> Result<(Ppo, Option<BcReport>), TaskError> {
    let arch = teacher_arch(&job.cfg, job.stage);
    let tc = &job.cfg.teacher;
    let ppo_cfg = ppo_settings(job);
    if let Some(from) = files.checkpoint.resume_point().filter(|_| job.resume) {
        let p = Ppo::load(&from, &arch, &ppo_cfg)?;
        trim_log(&files.metrics, p.iteration)?;
        log(&format!("resumed at iteration {}", p.iteration));
        let bc = std::fs::read_to_string(&files.bc)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        return Ok((p, bc));
    }
    if job.resume {
        log("no checkpoint to resume: starting fresh");
    }
    let _ = std::fs::remove_file(&files.metrics);
    let mut p = Ppo::new(arch, ppo_cfg, job.seed);
    let mut bc = None;
    if tc.bc_rounds > 0 {
        let r = warm_start(job, &mut p, &mut *log)?;
        let text = serde_json::to_string_pretty(&r).map_err(|e| TaskError::json(&files.bc, e))?;
        crate::report::write_atomic(&files.bc, &text).map_err(|e| TaskError::io(&files.bc, e))?;
        bc = Some(r);
        p.set_log_std(tc.init_log_std);
        p.lr = tc.ppo_lr.clamp(job.cfg.ppo.lr_min, job.cfg.ppo.lr_max);
    }
    let _ = std::fs::remove_file(&files.selection);
    files.checkpoint.save(|w| p.save(w.dir()))?;
    Ok((p, bc))
}

/// PPO iterations until the configured count or the deadline: a metrics line per iteration,
/// model selection every `select_every` (the best policy kept in `best/`), a checkpoint every
/// `save_every` and at the end. Returns the selection state.
fn run_ppo(
    job: &TeacherJob,
    files: &Files,
    ppo: &mut Ppo,
    deadline: Option<std::time::Instant>,
    on_iter: &mut impl FnMut(&IterationStats),
    log: &mut impl FnMut(&str),
) -> Result<Selection, TaskError> {
    let tc = &job.cfg.teacher;
    let mut env = StageEnv::new(
        &job.cfg,
        job.stage,
        job.cfg.ppo.num_envs,
        job.seed.wrapping_add(ppo.iteration as u64 * 7919),
        job.threads,
        job.starts(),
    )?;
    // The stage's scripted controller, the anchor of the fine-tuning.
    let (stage, scripted) = (job.stage, Script::new(&job.cfg));
    let od = stage.teacher_obs_dim();
    let script = move |obs: &[f32]| -> Vec<f32> { scripted.actions(stage, obs, od) };
    let metrics = &files.metrics;
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(metrics)
        .map_err(|e| TaskError::io(metrics, e))?;
    // Model selection: the deterministic policy's success on held-apart seeds.
    let mut sel: Selection = std::fs::read_to_string(&files.selection)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    sel.history.retain(|(i, _)| *i <= ppo.iteration);
    if sel.best_iteration.is_none() {
        select(job, files, ppo, &mut sel)?;
        log(&format!(
            "iteration {}: deterministic success {:.3} on {} selection episodes",
            ppo.iteration, sel.best_success, tc.select_episodes
        ));
    }
    while ppo.iteration < tc.iterations {
        if deadline.is_some_and(|d| std::time::Instant::now() > d) {
            break;
        }
        ppo.actor_frozen = ppo.iteration < tc.critic_warmup && tc.bc_rounds > 0;
        ppo.norm_frozen = tc.freeze_normalizer && tc.bc_rounds > 0;
        ppo.anchor_coef = tc.anchor_coef.of(job.stage.index());
        let st = ppo.iterate_anchored(&mut env, Some(&script))?;
        let line = serde_json::to_string(&st).map_err(|e| TaskError::json(metrics, e))?;
        writeln!(file, "{line}").map_err(|e| TaskError::io(metrics, e))?;
        on_iter(&st);
        if ppo.iteration.is_multiple_of(tc.select_every) {
            select(job, files, ppo, &mut sel)?;
            log(&format!(
                "iteration {}: deterministic success {:.3} (best {:.3} at {})",
                ppo.iteration,
                sel.history.last().map(|h| h.1).unwrap_or(f64::NAN),
                sel.best_success,
                sel.best_iteration.unwrap_or(0)
            ));
        }
        if ppo.iteration.is_multiple_of(job.cfg.ppo.save_every) {
            file.flush().map_err(|e| TaskError::io(metrics, e))?;
            files.checkpoint.save(|w| ppo.save(w.dir()))?;
        }
    }
    file.flush().map_err(|e| TaskError::io(metrics, e))?;
    files.checkpoint.save(|w| ppo.save(w.dir()))?;
    Ok(sel)
}

/// Evaluate the deterministic policy on the selection seeds; keep it in `best/` when it is at
/// least as good as the best so far.
fn select(
    job: &TeacherJob,
    files: &Files,
    ppo: &Ppo,
    sel: &mut Selection,
) -> Result<(), TaskError> {
    let tc = &job.cfg.teacher;
    let mut t = NetworkTeacher {
        policy: ppo.policy(),
        norm: ppo.norm.clone(),
        label: "selection".into(),
    };
    let eval = EvalJob {
        cfg: &job.cfg,
        stage: job.stage,
        episodes: tc.select_episodes,
        num_envs: 64,
        seed: job.seed.wrapping_add(500_000),
        threads: job.threads,
        resets: job.resets.clone(),
        keep_terminal: false,
    };
    let (r, _) = evaluate(eval, &mut t, |_| {})?;
    sel.history.push((ppo.iteration, r.success_rate));
    if sel.best_iteration.is_none() || r.success_rate >= sel.best_success {
        sel.best_iteration = Some(ppo.iteration);
        sel.best_success = r.success_rate;
        files.best.save(|w| ppo.save(w.dir()))?;
    }
    let text =
        serde_json::to_string_pretty(sel).map_err(|e| TaskError::json(&files.selection, e))?;
    crate::report::write_atomic(&files.selection, &text)
        .map_err(|e| TaskError::io(&files.selection, e))
}

/// The selected policy written into the teacher folder, then its independent evaluation from
/// the stage's reset states.
fn final_evaluation(job: &TeacherJob, files: &Files) -> Result<EvalReport, TaskError> {
    let arch = teacher_arch(&job.cfg, job.stage);
    let from = files
        .best
        .resume_point()
        .unwrap_or_else(|| files.best.dir().to_path_buf());
    let best = Ppo::load(&from, &arch, &ppo_settings(job))?;
    best.save(&job.out)?;
    let mut teacher = load_teacher(&job.out, job.stage)?;
    teacher.label = format!("teacher-{}", stage_label(job.stage));
    let (r, _) = evaluate(evaluation_episodes(job), &mut teacher, |_| {})?;
    r.plot_success_map(&job.out.join("success_map.png"))?;
    Ok(r)
}

/// The final evaluation's episodes: `teacher.eval_episodes` from seed + 1,000,000, apart from
/// the training and selection seeds.
fn evaluation_episodes(job: &TeacherJob) -> EvalJob<'_> {
    EvalJob {
        cfg: &job.cfg,
        stage: job.stage,
        episodes: job.cfg.teacher.eval_episodes,
        num_envs: 64,
        seed: job.seed.wrapping_add(1_000_000),
        threads: job.threads,
        resets: job.resets.clone(),
        keep_terminal: false,
    }
}

/// The final iteration's deterministic policy (`ppo`, as selection sees it) over the kept
/// policy's evaluation episodes; the kept policy's own report when they are the same
/// iteration.
fn curve_end(
    job: &TeacherJob,
    ppo: &Ppo,
    kept_iteration: Option<usize>,
    kept: &EvalReport,
) -> Result<CurveEnd, TaskError> {
    let kept_iteration = kept_iteration.unwrap_or(ppo.iteration);
    let final_success = if kept_iteration == ppo.iteration {
        kept.success_rate
    } else {
        let mut t = NetworkTeacher {
            policy: ppo.policy(),
            norm: ppo.norm.clone(),
            label: format!("teacher-{} final iteration", stage_label(job.stage)),
        };
        evaluate(evaluation_episodes(job), &mut t, |_| {})?
            .0
            .success_rate
    };
    Ok(CurveEnd {
        kept_iteration,
        kept_success: kept.success_rate,
        final_iteration: ppo.iteration,
        final_success,
        episodes: kept.episodes,
    })
}

/// `metrics.json` and the `config.toml` the teacher was trained with.
fn write_outcome(job: &TeacherJob, out: &TeacherOutcome) -> Result<(), TaskError> {
    let m = job.out.join("metrics.json");
    let text = serde_json::to_string_pretty(out).map_err(|e| TaskError::json(&m, e))?;
    crate::report::write_atomic(&m, &text).map_err(|e| TaskError::io(&m, e))?;
    let c = job.out.join("config.toml");
    let cfg_text = toml::to_string(&job.cfg)?;
    crate::report::write_atomic(&c, &cfg_text).map_err(|e| TaskError::io(&c, e))
}

pub fn stage_label(s: Stage) -> &'static str {
    match s {
        Stage::Reposition => "reposition",
        Stage::Grasp => "grasp",
        Stage::Lift => "lift",
    }
}
