//! `import-rtde-csv`: UR `record.py` CSV (space separated, header names such as
//! `actual_current_0`) → paired recording, the real robot as the hardware side. The log is
//! resampled to 120 Hz and its commanded stream (`target_q`/`target_qd`, falling back to
//! `actual_q`/`actual_qd`) is replayed through the nominal simulator.

use std::path::Path;

use crate::actuator::drive_gains;
use crate::config::Config;
use crate::record::paired::{PairedInfo, PairedWriter};
use crate::robot::{ModelName, RobotModel};
use crate::sim::{EpisodeParams, SimWorld};

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("cannot read '{file}': {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("'{file}': missing column '{column}'")]
    MissingColumn { file: String, column: String },
    #[error("'{file}' line {line}: {message}")]
    Bad {
        file: String,
        line: usize,
        message: String,
    },
    #[error("'{file}': {message}")]
    Other { file: String, message: String },
}

/// The columns of one RTDE log, at its own rate.
#[derive(Debug, Clone)]
pub struct RtdeLog {
    pub time: Vec<f64>,
    pub cmd_q: Vec<[f64; 6]>,
    pub cmd_qd: Vec<[f64; 6]>,
    pub actual_q: Vec<[f64; 6]>,
    pub actual_qd: Vec<[f64; 6]>,
    pub current: Vec<[f64; 6]>,
    /// Whether the commanded stream came from `target_*` columns.
    pub from_target: bool,
}

pub fn read_rtde_csv(path: &Path) -> Result<RtdeLog, ImportError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ImportError::Io {
        file: file.clone(),
        source,
    })?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| ImportError::Other {
        file: file.clone(),
        message: "empty file".into(),
    })?;
    let names: Vec<&str> = header.split_whitespace().collect();
    let col = |name: &str| names.iter().position(|n| *n == name);
    let need = |name: &str| {
        col(name).ok_or_else(|| ImportError::MissingColumn {
            file: file.clone(),
            column: name.into(),
        })
    };
    let six = |prefix: &str| -> Option<[usize; 6]> {
        let v: Vec<usize> = (0..6)
            .filter_map(|i| col(&format!("{prefix}_{i}")))
            .collect();
        (v.len() == 6).then(|| [v[0], v[1], v[2], v[3], v[4], v[5]])
    };
    let need6 = |prefix: &str| {
        six(prefix).ok_or_else(|| ImportError::MissingColumn {
            file: file.clone(),
            column: format!("{prefix}_0..5"),
        })
    };
    let t_col = need("timestamp")?;
    let aq = need6("actual_q")?;
    let aqd = need6("actual_qd")?;
    let cur = need6("actual_current")?;
    let (tq, tqd, from_target) = match (six("target_q"), six("target_qd")) {
        (Some(a), Some(b)) => (a, b, true),
        _ => (aq, aqd, false),
    };
    let mut log = RtdeLog {
        time: vec![],
        cmd_q: vec![],
        cmd_qd: vec![],
        actual_q: vec![],
        actual_qd: vec![],
        current: vec![],
        from_target,
    };
    for (ln, line) in lines {
        let vals: Vec<&str> = line.split_whitespace().collect();
        if vals.len() != names.len() {
            return Err(ImportError::Bad {
                file: file.clone(),
                line: ln + 1,
                message: format!("{} values for {} columns", vals.len(), names.len()),
            });
        }
        let num = |c: usize| -> Result<f64, ImportError> {
            let v: f64 = vals[c].parse().map_err(|_| ImportError::Bad {
                file: file.clone(),
                line: ln + 1,
                message: format!("column '{}' value '{}' is not a number", names[c], vals[c]),
            })?;
            if !v.is_finite() {
                return Err(ImportError::Bad {
                    file: file.clone(),
                    line: ln + 1,
                    message: format!("column '{}' is {}", names[c], vals[c]),
                });
            }
            Ok(v)
        };
        let get6 = |cols: [usize; 6]| -> Result<[f64; 6], ImportError> {
            let mut o = [0.0; 6];
            for i in 0..6 {
                o[i] = num(cols[i])?;
            }
            Ok(o)
        };
        let t = num(t_col)?;
        if let Some(prev) = log.time.last() {
            if t <= *prev {
                return Err(ImportError::Bad {
                    file: file.clone(),
                    line: ln + 1,
                    message: format!("timestamp {t} does not increase (previous {prev})"),
                });
            }
        }
        log.time.push(t);
        log.cmd_q.push(get6(tq)?);
        log.cmd_qd.push(get6(tqd)?);
        log.actual_q.push(get6(aq)?);
        log.actual_qd.push(get6(aqd)?);
        log.current.push(get6(cur)?);
    }
    if log.time.len() < 2 {
        return Err(ImportError::Other {
            file,
            message: "fewer than 2 samples".into(),
        });
    }
    Ok(log)
}

fn lerp6(a: &[f64; 6], b: &[f64; 6], f: f64) -> [f64; 6] {
    std::array::from_fn(|i| a[i] + (b[i] - a[i]) * f)
}

/// Resample and replay; returns the number of 120 Hz samples written.
pub fn import_rtde(
    path: &Path,
    model: ModelName,
    cfg: &Config,
    out: &Path,
) -> Result<(usize, bool), super::CollectError> {
    let log = read_rtde_csv(path)?;
    let c = super::replay_config(cfg, model, log.cmd_q[0]);
    let rm = RobotModel::builtin(model);
    let mut sim = SimWorld::new(&c, &rm, EpisodeParams::nominal(&c, 0))?;
    let info = PairedInfo {
        model: model.as_str().into(),
        hardware: "robot".into(),
        rate_hz: c.sim.physics_hz,
        k_drive: drive_gains(model),
        effects_toml: String::new(),
        seed: 0,
        source: path.display().to_string(),
        excitation: "robot".into(),
    };
    let mut w = PairedWriter::create(out, &info)?;
    let dt = c.sim.dt();
    let t0 = log.time[0];
    let t_end = *log.time.last().unwrap();
    let mut k = 0usize;
    let mut n = 0usize;
    loop {
        let t = t0 + (n + 1) as f64 * dt;
        if t > t_end {
            break;
        }
        while k + 1 < log.time.len() && log.time[k + 1] < t {
            k += 1;
        }
        let (ta, tb) = (log.time[k], log.time[(k + 1).min(log.time.len() - 1)]);
        let f = if tb > ta {
            ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let kb = (k + 1).min(log.time.len() - 1);
        let q = lerp6(&log.cmd_q[k], &log.cmd_q[kb], f);
        let qd = lerp6(&log.cmd_qd[k], &log.cmd_qd[kb], f);
        sim.set_joint_targets(&q, &qd);
        sim.step();
        n += 1;
        let (hq, hqd, hi) = (
            lerp6(&log.actual_q[k], &log.actual_q[kb], f),
            lerp6(&log.actual_qd[k], &log.actual_qd[kb], f),
            lerp6(&log.current[k], &log.current[kb], f),
        );
        w.write(&super::paired_sample(
            n as f64 * dt,
            q,
            qd,
            &sim,
            hq,
            hqd,
            hi,
        ))?;
    }
    w.finish()?;
    Ok((n, log.from_target))
}
