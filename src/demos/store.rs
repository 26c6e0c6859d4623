//! The demonstration set on disk (docs/CONTRACT.md §6):
//!
//! - `manifest.json`: the format, what made the set (current mode, mapper, teachers, profile,
//!   seed, box-pose latency), the counts (episodes, steps, steps per stage), the chunk list
//!   with each chunk's episodes (start index, seed, steps, switches), where collection stands
//!   (`next_index`, the first routed episode not yet judged; `complete`), and the o^D
//!   normalisation statistics computed from the demonstrations (`obs_mean`, `obs_std`, 34
//!   each; `obs_sum`, `obs_sumsq` keep them exact across a resume).
//! - `chunk-NNNNN.bin`: the steps of its episodes in order, each step `RECORD` = 41
//!   little-endian f32: o^D (34, raw: current in A or N·m, box dimensions / 0.3 m), the
//!   teacher's action a* (6, in [-1, 1]), the router's stage z (1: 0 = R, 1 = G, 2 = L).
//!
//! A chunk is written whole (a temporary file, then a rename) before the manifest that lists
//! it, so a killed collection leaves a consistent set that `collect-demos` continues.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::observe::CurrentMode;
use crate::task::{HISTORY_K, OBS_D};

pub const FORMAT: &str = "calm-demos-1";
/// f32 values per recorded step: o^D, a*, z.
pub const RECORD: usize = OBS_D + 6 + 1;

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("demonstration set '{path}': {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("demonstration set '{path}': manifest.json: {source}")]
    Manifest {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("demonstration set '{path}': {message}")]
    Invalid { path: PathBuf, message: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DemoError + '_ {
    move |source| DemoError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What made the set; a resumed collection must agree with it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoSettings {
    pub current: CurrentMode,
    /// The mapper folder (mapped current only).
    pub mapper: Option<String>,
    /// The reposition, grasp and lift teachers.
    pub teachers: [String; 3],
    pub profile: String,
    pub seed: u64,
    /// Delay of the box pose estimate (policy steps).
    pub pose_latency_steps: usize,
    /// The executed actions' injected noise: standard deviation and correlation time (steps);
    /// absent in sets made before it (no noise).
    #[serde(default)]
    pub action_noise: [f64; 2],
}

/// One kept (successful) routed episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    /// Its start index in the seed's sequence of routed episodes.
    pub index: u64,
    pub seed: u64,
    pub steps: usize,
    pub switches: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkEntry {
    pub file: String,
    pub episodes: Vec<EpisodeEntry>,
    pub steps: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// History length K the observations are meant for.
    pub history: usize,
    pub settings: DemoSettings,
    /// Episodes to keep.
    pub target_episodes: usize,
    /// Routed episodes 0..next_index have been judged (kept if successful).
    pub next_index: u64,
    pub complete: bool,
    pub episodes: usize,
    pub steps: usize,
    /// Steps the router gave to reposition, grasp and lift.
    pub stage_steps: [usize; 3],
    pub chunks: Vec<ChunkEntry>,
    pub obs_mean: Vec<f64>,
    pub obs_std: Vec<f64>,
    pub obs_sum: Vec<f64>,
    pub obs_sumsq: Vec<f64>,
}

impl Manifest {
    pub fn new(settings: DemoSettings, target_episodes: usize) -> Self {
        Manifest {
            format: FORMAT.into(),
            obs_dim: OBS_D,
            act_dim: 6,
            history: HISTORY_K,
            settings,
            target_episodes,
            next_index: 0,
            complete: false,
            episodes: 0,
            steps: 0,
            stage_steps: [0; 3],
            chunks: vec![],
            obs_mean: vec![0.0; OBS_D],
            obs_std: vec![1.0; OBS_D],
            obs_sum: vec![0.0; OBS_D],
            obs_sumsq: vec![0.0; OBS_D],
        }
    }

    pub fn load(dir: &Path) -> Result<Self, DemoError> {
        let p = dir.join("manifest.json");
        let text = std::fs::read_to_string(&p).map_err(io(dir))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|source| DemoError::Manifest {
            path: dir.to_path_buf(),
            source,
        })?;
        let bad = |message: String| DemoError::Invalid {
            path: dir.to_path_buf(),
            message,
        };
        if m.format != FORMAT {
            return Err(bad(format!("format '{}', expected '{FORMAT}'", m.format)));
        }
        if m.obs_dim != OBS_D || m.act_dim != 6 {
            return Err(bad(format!(
                "observations of {} and actions of {} values; this build uses {OBS_D} and 6",
                m.obs_dim, m.act_dim
            )));
        }
        for v in [&m.obs_mean, &m.obs_std, &m.obs_sum, &m.obs_sumsq] {
            if v.len() != OBS_D || v.iter().any(|x| !x.is_finite()) {
                return Err(bad(
                    "normalisation statistics are not 34 finite values".into()
                ));
            }
        }
        if m.obs_std.iter().any(|s| !(*s > 0.0)) {
            return Err(bad("normalisation std must be > 0".into()));
        }
        let counted: usize = m.chunks.iter().map(|c| c.episodes.len()).sum();
        if counted != m.episodes {
            return Err(bad(format!(
                "{} episodes listed, {} counted",
                counted, m.episodes
            )));
        }
        Ok(m)
    }

    fn save(&self, dir: &Path) -> Result<(), DemoError> {
        let text = serde_json::to_string_pretty(self).map_err(|source| DemoError::Manifest {
            path: dir.to_path_buf(),
            source,
        })?;
        crate::report::write_atomic(&dir.join("manifest.json"), &text).map_err(io(dir))
    }

    /// Mean and std per channel from the running sums (std floored at 1e-6).
    fn refresh_stats(&mut self) {
        let n = self.steps.max(1) as f64;
        for k in 0..OBS_D {
            let mean = self.obs_sum[k] / n;
            let var = (self.obs_sumsq[k] / n - mean * mean).max(0.0);
            self.obs_mean[k] = mean;
            self.obs_std[k] = var.sqrt().max(1e-6);
        }
    }
}

/// One episode's recorded steps.
pub type EpisodeSteps = Vec<[f32; RECORD]>;

/// Append a chunk of kept episodes, then the manifest that lists it (with `next_index`, the
/// first routed episode not yet judged, and `complete`).
pub fn append_chunk(
    dir: &Path,
    m: &mut Manifest,
    episodes: Vec<(EpisodeEntry, EpisodeSteps)>,
    next_index: u64,
    complete: bool,
) -> Result<(), DemoError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    if !episodes.is_empty() {
        let file = format!("chunk-{:05}.bin", m.chunks.len());
        let mut bytes = Vec::new();
        let mut entries = Vec::new();
        let mut steps = 0;
        for (e, recs) in episodes {
            for r in &recs {
                for v in r {
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
                for k in 0..OBS_D {
                    let x = r[k] as f64;
                    m.obs_sum[k] += x;
                    m.obs_sumsq[k] += x * x;
                }
                let z = (r[RECORD - 1] as usize).min(2);
                m.stage_steps[z] += 1;
            }
            steps += recs.len();
            entries.push(e);
        }
        let path = dir.join(&file);
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, &bytes).map_err(io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
        m.episodes += entries.len();
        m.steps += steps;
        m.chunks.push(ChunkEntry {
            file,
            episodes: entries,
            steps,
        });
        m.refresh_stats();
    }
    m.next_index = next_index;
    m.complete = complete;
    m.save(dir)
}

/// A loaded demonstration set: per episode its o^D rows, teacher actions and stages.
#[derive(Debug, Clone)]
pub struct DemoSet {
    pub manifest: Manifest,
    pub episodes: Vec<DemoEpisode>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DemoEpisode {
    pub entry: EpisodeEntry,
    pub obs: Vec<[f32; OBS_D]>,
    pub actions: Vec<[f32; 6]>,
    pub stages: Vec<u8>,
}

impl DemoSet {
    /// Load and check every chunk against the manifest (sizes, finite values, stages, action
    /// range); errors name the file.
    pub fn load(dir: &Path) -> Result<Self, DemoError> {
        let manifest = Manifest::load(dir)?;
        let mut episodes = Vec::with_capacity(manifest.episodes);
        for c in &manifest.chunks {
            let path = dir.join(&c.file);
            let bad = |message: String| DemoError::Invalid {
                path: path.clone(),
                message,
            };
            let bytes = std::fs::read(&path).map_err(io(&path))?;
            if bytes.len() != c.steps * RECORD * 4 {
                return Err(bad(format!(
                    "{} bytes, the manifest lists {} steps of {RECORD} f32",
                    bytes.len(),
                    c.steps
                )));
            }
            let vals: Vec<f32> = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if vals.iter().any(|v| !v.is_finite()) {
                return Err(bad("holds a non-finite value".into()));
            }
            let mut at = 0;
            for e in &c.episodes {
                let rows = &vals[at * RECORD..(at + e.steps) * RECORD];
                at += e.steps;
                let mut ep = DemoEpisode {
                    entry: e.clone(),
                    obs: Vec::with_capacity(e.steps),
                    actions: Vec::with_capacity(e.steps),
                    stages: Vec::with_capacity(e.steps),
                };
                for r in rows.chunks_exact(RECORD) {
                    ep.obs.push(std::array::from_fn(|k| r[k]));
                    let a: [f32; 6] = std::array::from_fn(|k| r[OBS_D + k]);
                    if a.iter().any(|v| v.abs() > 1.0) {
                        return Err(bad(format!(
                            "episode {}: an action outside [-1, 1]",
                            e.index
                        )));
                    }
                    ep.actions.push(a);
                    let z = r[RECORD - 1];
                    if !(z == 0.0 || z == 1.0 || z == 2.0) {
                        return Err(bad(format!(
                            "episode {}: stage {z} is not 0, 1 or 2",
                            e.index
                        )));
                    }
                    ep.stages.push(z as u8);
                }
                episodes.push(ep);
            }
            if at != c.steps {
                return Err(bad(format!(
                    "its episodes add up to {at} steps, the chunk holds {}",
                    c.steps
                )));
            }
        }
        Ok(DemoSet { manifest, episodes })
    }
}
