//! `calm gap diagnose` and `calm gap bench`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::common::ProfileArgs;
use super::error::{CalmError, Result};
use super::output::{emit, pretty};
use crate::gap::policy::{policy_report, PolicyReport};
use crate::gap::{bench::run_bench, diagnose, report::write_report};
use crate::record::paired::PairedRecording;

#[derive(Debug, Subcommand)]
pub enum GapCmd {
    /// Diagnose a paired recording: where the gap lies, which effect causes it, how far it shrinks.
    Diagnose(DiagnoseArgs),
    /// Score the diagnosis on scenarios: collect on the twin with each effects file (withheld),
    /// diagnose, compare with the truth.
    Bench(BenchArgs),
}

#[derive(Debug, Args)]
pub struct DiagnoseArgs {
    /// Paired MCAP (from collect-current or import-rtde-csv).
    #[arg(long)]
    pub data: PathBuf,
    /// Write summary.md, effects.toml and PNG figures here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// A policy folder (policy.toml): report its success on the nominal simulator, on the
    /// simulator plus the identified effects, and on the hardware side when that is the twin.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Folder of effects files, one scenario each.
    #[arg(long, default_value = "configs/gap-scenarios")]
    pub scenarios: PathBuf,
    /// Minutes of paired data per scenario.
    #[arg(long, default_value_t = 4.0)]
    pub minutes: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scratch folder for the recordings.
    #[arg(long, default_value = "runs/gap-bench")]
    pub work: PathBuf,
    #[command(flatten)]
    pub profile: ProfileArgs,
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: GapCmd) -> Result<()> {
    match cmd {
        GapCmd::Diagnose(a) => {
            let cfg = a.profile.load()?;
            let rec = PairedRecording::load(&a.data)?;
            let d = diagnose(&rec, &cfg)?;
            if let Some(dir) = &a.report {
                write_report(&d, dir, &a.data.display().to_string())?;
            }
            let policy = a
                .policy
                .as_deref()
                .map(|dir| policy_report(dir, &cfg, &d.effects_toml, &rec.info))
                .transpose()?;
            #[derive(serde::Serialize)]
            struct Out<'a> {
                #[serde(flatten)]
                diagnosis: &'a crate::gap::Diagnosis,
                #[serde(skip_serializing_if = "Option::is_none")]
                policy: Option<PolicyReport>,
            }
            let out = Out {
                diagnosis: &d,
                policy,
            };
            emit(a.json, &out, |o| {
                let mut text = String::new();
                if let Some(p) = &o.policy {
                    text += &format!("policy: {}\n", pretty(p));
                }
                text += &format!(
                    "{} effects identified; held-out current MAE {:.4} → {:.4} A ({:.0} % \
                     shrink); re-simulated {:.4} A",
                    d.effects.len(),
                    d.shrink.current_mae_before,
                    d.shrink.current_mae_after,
                    100.0 * d.shrink.shrink,
                    d.shrink.resim_current_mae_after
                );
                for e in &d.effects {
                    text += &format!("\n  {:<16} joints {:?}", e.kind, e.joints);
                }
                text
            })
        }
        GapCmd::Bench(a) => {
            if !(a.minutes > 0.0) {
                return Err(CalmError::arg("--minutes", "must be positive"));
            }
            let cfg = a.profile.load()?;
            let n = std::fs::read_dir(&a.scenarios)
                .map(|d| d.count())
                .unwrap_or(0) as u64;
            let bar = super::common::progress(n, "gap bench");
            let r = run_bench(&cfg, &a.scenarios, a.minutes, a.seed, &a.work, |name| {
                bar.set_message(format!("gap bench ({name} done)"));
                bar.inc(1);
            })?;
            bar.finish_and_clear();
            emit(a.json, &r, pretty)
        }
    }
}
