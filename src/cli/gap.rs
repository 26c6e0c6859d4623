//! `calm gap diagnose` and `calm gap bench`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::common::ProfileArgs;
use super::error::{CalmError, Result};
use crate::actuator::Effects;
use crate::gap::policy::{run_policy, PolicySpec};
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
            let mut v = serde_json::to_value(&d)?;
            if let Some(pdir) = &a.policy {
                let spec = PolicySpec::load(pdir)?;
                let identified = Effects::parse(&d.effects_toml, "<identified>")?;
                let nominal = run_policy(&spec, &cfg, Effects::none(), 12.0)?;
                let with_effects = run_policy(&spec, &cfg, identified, 12.0)?;
                let hardware =
                    if rec.info.hardware == "twin" && !rec.info.effects_toml.trim().is_empty() {
                        let fx = Effects::parse(&rec.info.effects_toml, "<recording's twin>")?;
                        Some(run_policy(&spec, &cfg, fx, 12.0)?)
                    } else {
                        None
                    };
                v["policy"] = serde_json::json!({"folder": pdir.display().to_string(), "nominal": nominal, "identified_effects": with_effects,
                    "hardware": hardware, "hardware_note": if hardware.is_none() { "the hardware side is a real robot or a twin whose effects the recording withholds: not simulable here" } else { "the recording's twin" }});
            }
            if a.json {
                println!("{v}");
            } else {
                if let Some(p) = v.get("policy") {
                    eprintln!(
                        "policy: {}",
                        serde_json::to_string_pretty(p).unwrap_or_default()
                    );
                }
                eprintln!("{} effects identified; held-out current MAE {:.4} → {:.4} A ({:.0} % shrink); re-simulated {:.4} A", d.effects.len(), d.shrink.current_mae_before, d.shrink.current_mae_after, 100.0 * d.shrink.shrink, d.shrink.resim_current_mae_after);
                for e in &d.effects {
                    eprintln!("  {:<16} joints {:?}", e.kind, e.joints);
                }
            }
            Ok(())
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
            if a.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                eprintln!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
            }
            Ok(())
        }
    }
}
