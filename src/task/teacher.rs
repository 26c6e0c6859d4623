//! Teacher training: behaviour cloning from the scripted controller (with DAgger relabelling) as a warm start, then PPO.

use std::path::Path;

use super::eval::NetworkTeacher;
use super::obs::Stage;
use crate::ppo::{Ppo, PpoError};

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

use std::io::Write;
use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::env::{StageEnv, TaskError};
use super::eval::{evaluate, EvalReport, Handoff, HANDOFF_FORMAT};
use super::scripted::scripted_action;
use crate::config::Config;
use crate::ppo::{IterationStats, PolicyArch, VecEnv};
use crate::sim::SimSnapshot;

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
    pub train_wall_s: f64,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> TaskError {
    TaskError::Handoff {
        path: path.display().to_string(),
        message: e.to_string(),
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
        job.resets.clone(),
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
    let scale = job.cfg.sim.action_scale;
    for round in 0..tc.bc_rounds {
        let mut obs = env.observations();
        let (mut ok, mut ended) = (0usize, 0usize);
        let policy = ppo.policy();
        for _ in 0..tc.bc_steps {
            let labels: Vec<f32> = obs
                .chunks(od)
                .flat_map(|o| scripted_action(job.stage, &job.cfg.task, scale, o))
                .collect();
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

/// Write a checkpoint as one unit: into `ck.tmp`, then swapped in by renames, so that a kill at
/// any moment leaves either the previous or the new checkpoint whole (`ck` or `ck.old`).
fn save_checkpoint(ppo: &Ppo, ck: &Path) -> Result<(), TaskError> {
    let tmp = ck.with_extension("tmp");
    let old = ck.with_extension("old");
    let _ = std::fs::remove_dir_all(&tmp);
    ppo.save(&tmp).map_err(|e| io_err(&tmp, e))?;
    let _ = std::fs::remove_dir_all(&old);
    if ck.exists() {
        std::fs::rename(ck, &old).map_err(|e| io_err(ck, e))?;
    }
    std::fs::rename(&tmp, ck).map_err(|e| io_err(ck, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// The checkpoint to resume from: `ck`, or `ck.old` if a kill fell between the two renames.
fn resume_point(ck: &Path) -> Option<PathBuf> {
    [ck.to_path_buf(), ck.with_extension("old")]
        .into_iter()
        .find(|d| d.join("state.json").exists())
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
    crate::report::write_atomic(path, &body).map_err(|e| io_err(path, e))
}

/// The learning curve PNG from the metrics log.
pub fn plot_curve(log: &Path, png: &Path, stage: Stage) -> Result<(), TaskError> {
    let text = std::fs::read_to_string(log).map_err(|e| io_err(log, e))?;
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
    let panels = vec![
        (
            "mean return".to_string(),
            vec![("return".to_string(), col(&|r| num(r, "mean_return")))],
        ),
        (
            "stage success rate (stochastic policy)".to_string(),
            vec![("success".to_string(), col(&|r| num(r, "success_rate")))],
        ),
        (
            "KL".to_string(),
            vec![("kl".to_string(), col(&|r| num(r, "kl")))],
        ),
        (
            "learning rate x 1000, entropy / 10".to_string(),
            vec![
                ("lr x 1000".to_string(), col(&|r| num(r, "lr") * 1000.0)),
                ("entropy/10".to_string(), col(&|r| num(r, "entropy") / 10.0)),
            ],
        ),
    ];
    crate::report::line_panels_x(
        png,
        &format!("{stage:?} teacher: PPO after the warm start"),
        "PPO iteration",
        &t,
        &panels,
        "",
    )
    .map_err(|e| io_err(png, e))
}

/// Train a teacher: warm start (unless resuming), PPO with checkpoints, final evaluation.
pub fn train_teacher(
    job: &TeacherJob,
    mut on_iter: impl FnMut(&IterationStats),
    mut log: impl FnMut(&str),
) -> Result<TeacherOutcome, TaskError> {
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&job.out).map_err(|e| io_err(&job.out, e))?;
    let ck = job.out.join("checkpoint");
    let metrics = job.out.join("metrics.jsonl");
    let arch = teacher_arch(&job.cfg, job.stage);
    let tc = job.cfg.teacher.clone();
    let mut ppo_cfg = job.cfg.ppo.clone();
    ppo_cfg.kl_target = tc.ppo_kl_target;
    let mut bc = None;
    let mut ppo = if let Some(from) = resume_point(&ck).filter(|_| job.resume) {
        let p = Ppo::load(&from, &arch, &ppo_cfg).map_err(|e| io_err(&from, e))?;
        trim_log(&metrics, p.iteration)?;
        log(&format!("resumed at iteration {}", p.iteration));
        p
    } else {
        if job.resume {
            log("no checkpoint to resume: starting fresh");
        }
        let _ = std::fs::remove_file(&metrics);
        let mut p = Ppo::new(arch.clone(), ppo_cfg.clone(), job.seed);
        if tc.bc_rounds > 0 {
            let r = warm_start(job, &mut p, &mut log)?;
            let text = serde_json::to_string_pretty(&r).map_err(|e| io_err(&job.out, e))?;
            crate::report::write_atomic(&job.out.join("bc.json"), &text)
                .map_err(|e| io_err(&job.out, e))?;
            bc = Some(r);
            p.set_log_std(tc.init_log_std);
            p.lr = tc.ppo_lr.clamp(job.cfg.ppo.lr_min, job.cfg.ppo.lr_max);
        }
        let _ = std::fs::remove_file(job.out.join("selection.json"));
        save_checkpoint(&p, &ck)?;
        p
    };
    if bc.is_none() {
        bc = std::fs::read_to_string(job.out.join("bc.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
    }
    if job.stage != Stage::Reposition {
        let prev = if job.stage == Stage::Grasp {
            Stage::Reposition
        } else {
            Stage::Grasp
        };
        Handoff {
            format: HANDOFF_FORMAT.into(),
            stage: prev,
            policy: "training resets".into(),
            states: job.resets.clone(),
        }
        .save(&job.out.join("resets.json"))?;
    }
    let mut env = StageEnv::new(
        &job.cfg,
        job.stage,
        job.cfg.ppo.num_envs,
        job.seed.wrapping_add(ppo.iteration as u64 * 7919),
        job.threads,
        job.resets.clone(),
    )?;
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics)
        .map_err(|e| io_err(&metrics, e))?;
    let deadline = job
        .max_minutes
        .map(|m| t0 + std::time::Duration::from_secs_f64(m * 60.0));
    // Model selection: the deterministic policy's success on held-apart seeds.
    let best_dir = job.out.join("best");
    let best_file = job.out.join("selection.json");
    let mut sel: Selection = std::fs::read_to_string(&best_file)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    sel.history.retain(|(i, _)| *i <= ppo.iteration);
    let select = |ppo: &Ppo, sel: &mut Selection| -> Result<(), TaskError> {
        let mut t = NetworkTeacher {
            policy: ppo.policy(),
            norm: ppo.norm.clone(),
            label: "selection".into(),
        };
        let (r, _) = evaluate(
            &job.cfg,
            job.stage,
            &mut t,
            tc.select_episodes,
            64,
            job.seed.wrapping_add(500_000),
            job.threads,
            job.resets.clone(),
            false,
            |_| {},
        )?;
        sel.history.push((ppo.iteration, r.success_rate));
        if sel.best_iteration.is_none() || r.success_rate >= sel.best_success {
            sel.best_iteration = Some(ppo.iteration);
            sel.best_success = r.success_rate;
            save_checkpoint(ppo, &best_dir)?;
        }
        let text = serde_json::to_string_pretty(sel).map_err(|e| io_err(&best_file, e))?;
        crate::report::write_atomic(&best_file, &text).map_err(|e| io_err(&best_file, e))
    };
    if sel.best_iteration.is_none() {
        select(&ppo, &mut sel)?;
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
        let st = ppo.iterate(&mut env)?;
        writeln!(
            file,
            "{}",
            serde_json::to_string(&st).map_err(|e| io_err(&metrics, e))?
        )
        .map_err(|e| io_err(&metrics, e))?;
        on_iter(&st);
        if ppo.iteration % tc.select_every == 0 {
            select(&ppo, &mut sel)?;
            log(&format!(
                "iteration {}: deterministic success {:.3} (best {:.3} at {})",
                ppo.iteration,
                sel.history.last().map(|h| h.1).unwrap_or(f64::NAN),
                sel.best_success,
                sel.best_iteration.unwrap_or(0)
            ));
        }
        if ppo.iteration % job.cfg.ppo.save_every == 0 {
            file.flush().map_err(|e| io_err(&metrics, e))?;
            save_checkpoint(&ppo, &ck)?;
        }
    }
    file.flush().map_err(|e| io_err(&metrics, e))?;
    save_checkpoint(&ppo, &ck)?;
    let finished = ppo.iteration >= tc.iterations;
    plot_curve(&metrics, &job.out.join("learning_curve.png"), job.stage)?;
    let train_wall_s = t0.elapsed().as_secs_f64();
    let mut eval = None;
    if finished {
        // The selected policy, then its independent evaluation from the stage's reset states.
        let from = resume_point(&best_dir).unwrap_or(best_dir.clone());
        let best = Ppo::load(&from, &arch, &ppo_cfg).map_err(|e| io_err(&from, e))?;
        best.save(&job.out).map_err(|e| io_err(&job.out, e))?;
        let mut teacher = load_teacher(&job.out, job.stage).map_err(|e| io_err(&job.out, e))?;
        teacher.label = format!("teacher-{}", stage_label(job.stage));
        let (r, _) = evaluate(
            &job.cfg,
            job.stage,
            &mut teacher,
            tc.eval_episodes,
            64,
            job.seed.wrapping_add(1_000_000),
            job.threads,
            job.resets.clone(),
            false,
            |_| {},
        )?;
        log(&format!(
            "evaluation: {}/{} successes",
            r.successes, r.episodes
        ));
        eval = Some(r);
    }
    let out = TeacherOutcome {
        stage: job.stage,
        iterations: ppo.iteration,
        finished,
        bc,
        selected_iteration: sel.best_iteration,
        selection_success: sel.best_success,
        eval,
        train_wall_s,
    };
    let text = serde_json::to_string_pretty(&out).map_err(|e| io_err(&job.out, e))?;
    crate::report::write_atomic(&job.out.join("metrics.json"), &text)
        .map_err(|e| io_err(&job.out, e))?;
    let cfg_text = toml::to_string(&job.cfg).map_err(|e| io_err(&job.out, e))?;
    crate::report::write_atomic(&job.out.join("config.toml"), &cfg_text)
        .map_err(|e| io_err(&job.out, e))?;
    Ok(out)
}

pub fn stage_label(s: Stage) -> &'static str {
    match s {
        Stage::Reposition => "reposition",
        Stage::Grasp => "grasp",
        Stage::Lift => "lift",
    }
}
