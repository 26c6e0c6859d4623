//! `calm eval`: a student (or the routed teachers) over full episodes on a hardware.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::common::{progress, BatchArgs, ProfileArgs};
use super::error::{CalmError, Result};
use super::output::emit;
use super::route::teachers;
use crate::actuator::Effects;
use crate::router::{route, RouteJob};
use crate::student::{evaluate_student, load_student, StudentEvalJob};

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum HardwareArg {
    /// The nominal simulator.
    Sim,
    /// The hardware twin with an effects file (measured current).
    Twin,
}

/// The twin's effects when `--effects` is not given.
pub const DEFAULT_TWIN_EFFECTS: &str = "configs/effects/ur7e-default.toml";

/// The twin's effects file (`--effects`, else [`DEFAULT_TWIN_EFFECTS`]) and its effects.
pub fn twin_effects(given: Option<&std::path::Path>) -> Result<(PathBuf, Effects)> {
    let p = given.map_or_else(|| PathBuf::from(DEFAULT_TWIN_EFFECTS), PathBuf::from);
    let fx = Effects::load(&p)?;
    Ok((p, fx))
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A student folder (from train-student), or `routed` for the shipped teachers routed.
    #[arg(long, default_value = "runs/student")]
    pub policy: String,
    #[arg(long, value_enum, default_value = "sim")]
    pub hardware: HardwareArg,
    /// Effects file of the twin [default: configs/effects/ur7e-default.toml].
    #[arg(long)]
    pub effects: Option<PathBuf>,
    #[arg(long, default_value_t = 1000)]
    pub episodes: usize,
    #[command(flatten)]
    pub batch: BatchArgs,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: EvalArgs) -> Result<()> {
    if a.episodes == 0 || a.batch.envs == 0 {
        return Err(CalmError::arg("--episodes/--envs", "must be ≥ 1"));
    }
    if a.hardware == HardwareArg::Sim && a.effects.is_some() {
        return Err(CalmError::arg(
            "--effects",
            "applies to --hardware twin only (the nominal simulator has no effects)",
        ));
    }
    let cfg = a.profile.load()?;
    let effects = match a.hardware {
        HardwareArg::Sim => None,
        HardwareArg::Twin => {
            let (p, fx) = twin_effects(a.effects.as_deref())?;
            eprintln!("eval: twin effects {}", p.display());
            Some(fx)
        }
    };
    let hw = if effects.is_some() { "twin" } else { "sim" };
    let bar = progress(a.episodes as u64, "eval");
    if a.policy == "routed" {
        let ([mut r, mut g, mut l], _) = teachers(None, &cfg)?;
        let job = RouteJob {
            cfg: &cfg,
            episodes: a.episodes,
            num_envs: a.batch.envs,
            seed: a.batch.seed,
            threads: a.batch.threads,
            twin: effects.as_ref(),
        };
        let rep = route(job, [r.as_mut(), g.as_mut(), l.as_mut()], |k| {
            bar.set_position(k as u64)
        })?;
        bar.finish_and_clear();
        return emit(a.json, &rep, |r| {
            format!(
                "routed teachers on {hw}: {}/{} ({:.1} %)",
                r.successes,
                r.episodes,
                100.0 * r.success_rate
            )
        });
    }
    let dir = PathBuf::from(&a.policy);
    let (net, spec) = load_student(&dir)?;
    eprintln!(
        "eval: student {} (trained with current {}) on {hw}{}, {} episodes, seed {}",
        dir.display(),
        spec.current.name(),
        if effects.is_some() {
            " with its measured current"
        } else {
            ""
        },
        a.episodes,
        a.batch.seed
    );
    let job = StudentEvalJob {
        cfg: &cfg,
        episodes: a.episodes,
        num_envs: a.batch.envs,
        seed: a.batch.seed,
        threads: a.batch.threads,
        mapper: None,
        twin: effects.as_ref(),
    };
    let rep = evaluate_student(job, &net, &spec, &a.policy, |k| bar.set_position(k as u64))?;
    bar.finish_and_clear();
    emit(a.json, &rep, |r| {
        format!(
            "student on {hw}: {}/{} ({:.1} %, 95 % {:.1}–{:.1}); reached R {:.1} % G {:.1} % L {:.1} %; stage head agrees {:.1} %",
            r.report.successes,
            r.report.episodes,
            100.0 * r.report.success_rate,
            100.0 * r.report.success_ci95[0],
            100.0 * r.report.success_ci95[1],
            100.0 * r.report.reached.reposition,
            100.0 * r.report.reached.grasp,
            100.0 * r.report.reached.lift,
            100.0 * r.stage_head_accuracy.unwrap_or(f64::NAN)
        )
    })
}
