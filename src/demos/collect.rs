//! `calm collect-demos`: routed episodes under domain randomization, each step's deployable
//! observation o^D (with the current channel of the chosen mode streamed at 120 Hz), the
//! router-selected teacher's action a* and the stage z; only complete successful episodes are
//! kept, in routed order (the lowest start indices), chunk by chunk, resumable.

use std::collections::BTreeMap;

use std::path::PathBuf;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::observed::{ObservedBatch, ObserverSettings};
use super::store::RECORD;
use super::store::{append_chunk, DemoError, DemoSettings, EpisodeEntry, EpisodeSteps, Manifest};
use crate::config::Config;
use crate::robot::Joints;
use crate::router::{act, End, RouterError};
use crate::task::{TeacherPolicy, OBS_D};

#[derive(Debug, thiserror::Error)]
pub enum CollectDemosError {
    #[error(transparent)]
    Store(#[from] DemoError),
    #[error(transparent)]
    Router(#[from] RouterError),
    #[error(transparent)]
    Observed(#[from] super::observed::ObservedError),
    #[error(
        "demonstration set '{dir}' was made with other settings ({what}); continue it with the \
         same ones or collect into another --out"
    )]
    OtherSettings { dir: PathBuf, what: String },
}

/// What to collect.
pub struct DemoJob<'a> {
    pub cfg: &'a Config,
    pub out: PathBuf,
    /// Successful episodes to keep.
    pub episodes: usize,
    pub settings: DemoSettings,
    /// The mapper folder for the mapped current.
    pub mapper: Option<PathBuf>,
    pub num_envs: usize,
    pub threads: usize,
    /// Kept episodes per chunk file (what a kill can lose at most).
    pub chunk_episodes: usize,
}

/// How a collection ended.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DemoSummary {
    pub out: String,
    pub episodes: usize,
    pub steps: usize,
    pub stage_steps: [usize; 3],
    /// Routed episodes judged (kept + failed) over the whole set.
    pub routed_episodes: u64,
    pub success_rate: f64,
    /// Episodes kept by this run (0: the set was already complete).
    pub new_episodes: usize,
    pub resumed: bool,
    pub wall_s: f64,
}

fn what_differs(a: &DemoSettings, b: &DemoSettings) -> String {
    let mut d = vec![];
    if a.current != b.current {
        d.push(format!(
            "current {} vs {}",
            a.current.name(),
            b.current.name()
        ));
    }
    if a.mapper != b.mapper {
        d.push(format!("mapper {:?} vs {:?}", a.mapper, b.mapper));
    }
    if a.teachers != b.teachers {
        d.push(format!("teachers {:?} vs {:?}", a.teachers, b.teachers));
    }
    if a.profile != b.profile {
        d.push(format!("profile {} vs {}", a.profile, b.profile));
    }
    if a.seed != b.seed {
        d.push(format!("seed {} vs {}", a.seed, b.seed));
    }
    if a.pose_latency_steps != b.pose_latency_steps {
        d.push("box pose latency".into());
    }
    if a.action_noise != b.action_noise {
        d.push(format!(
            "action noise {:?} vs {:?}",
            a.action_noise, b.action_noise
        ));
    }
    d.join(", ")
}

/// The set in `out`: continued when it was made with the same settings, new when there is none.
fn open(job: &DemoJob) -> Result<(Manifest, bool), CollectDemosError> {
    if !job.out.join("manifest.json").exists() {
        return Ok((Manifest::new(job.settings.clone(), job.episodes), false));
    }
    let mut m = Manifest::load(&job.out)?;
    if m.settings != job.settings {
        return Err(CollectDemosError::OtherSettings {
            dir: job.out.clone(),
            what: what_differs(&m.settings, &job.settings),
        });
    }
    m.target_episodes = job.episodes.max(m.episodes);
    m.complete = m.episodes >= m.target_episodes;
    Ok((m, true))
}

/// The executed actions' injected noise (`demos.action_noise`): per environment an AR(1)
/// process per joint, drawn from a generator seeded by the episode's own seed, so an episode's
/// noise does not depend on the batch it ran in or on a resume.
struct ActionNoise {
    sigma: f64,
    rho: f64,
    /// Per environment: the generator and the current noise (None until the episode's first
    /// step).
    state: Vec<Option<(ChaCha8Rng, Joints)>>,
}

impl ActionNoise {
    fn new([sigma, steps]: [f64; 2], n: usize) -> Self {
        let rho = if steps > 0.0 {
            (-1.0 / steps).exp()
        } else {
            0.0
        };
        ActionNoise {
            sigma,
            rho,
            state: vec![None; n],
        }
    }

    /// The teachers' actions with the noise added and clipped to [−1, 1].
    fn apply(&mut self, ob: &ObservedBatch, actions: &[Joints]) -> Vec<Joints> {
        if self.sigma <= 0.0 {
            return actions.to_vec();
        }
        let (sigma, rho) = (self.sigma, self.rho);
        let innovation = sigma * (1.0 - rho * rho).sqrt();
        actions
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let (rng, e) = self.state[i].get_or_insert_with(|| {
                    let mut rng =
                        ChaCha8Rng::seed_from_u64(ob.batch().episode_of(i).0 ^ 0xDA47_0153);
                    let e = std::array::from_fn(|_| sigma * rng.sample::<f64, _>(StandardNormal));
                    (rng, e)
                });
                let mut out = *a;
                // With ρ = 0 the innovation is σ: white noise, the same draws.
                for k in 0..6 {
                    e[k] = rho * e[k] + innovation * rng.sample::<f64, _>(StandardNormal);
                    out[k] = (a[k] + e[k]).clamp(-1.0, 1.0);
                }
                out
            })
            .collect()
    }

    /// Environment `env` starts its next episode.
    fn restart(&mut self, env: usize) {
        self.state[env] = None;
    }
}

/// One recorded step: o^D, the teacher's action (in [-1, 1]) and the stage.
pub fn record(o: &[f32; OBS_D], action: &Joints, stage: usize) -> [f32; RECORD] {
    let mut r = [0.0f32; RECORD];
    r[..OBS_D].copy_from_slice(o);
    for k in 0..6 {
        r[OBS_D + k] = action[k].clamp(-1.0, 1.0) as f32;
    }
    r[RECORD - 1] = stage as f32;
    r
}

/// Collect until `job.episodes` successful episodes are kept; `on_kept(kept, target)` after
/// each kept episode.
pub fn collect_demos(
    job: &DemoJob,
    teachers: [&mut dyn TeacherPolicy; 3],
    mut on_kept: impl FnMut(usize, usize),
) -> Result<DemoSummary, CollectDemosError> {
    let t0 = std::time::Instant::now();
    let (mut m, resumed) = open(job)?;
    let before = m.episodes;
    let mut teachers = teachers;
    if !m.complete {
        let n = job.num_envs.max(1);
        let settings = ObserverSettings {
            current: job.settings.current,
            mapper: job.mapper.as_deref(),
            latency: job.settings.pose_latency_steps,
            twin: None,
        };
        let mut ob = ObservedBatch::new(
            job.cfg,
            n,
            job.settings.seed,
            job.threads,
            m.next_index,
            settings,
        )?;
        let mut steps: Vec<EpisodeSteps> = vec![vec![]; n];
        // Judged episodes not yet flushed, by start index (None: failed).
        let mut pending: BTreeMap<u64, Option<(EpisodeEntry, EpisodeSteps)>> = BTreeMap::new();
        let mut chunk: Vec<(EpisodeEntry, EpisodeSteps)> = vec![];
        let mut next = m.next_index;
        let mut kept = m.episodes;
        let mut noise = ActionNoise::new(job.settings.action_noise, n);
        while kept < m.target_episodes {
            let actions = act(ob.batch(), &mut teachers)?;
            let stages = ob.batch().stages();
            for (i, o) in ob.observe().into_iter().enumerate() {
                steps[i].push(record(&o, &actions[i], stages[i].index()));
            }
            let executed = noise.apply(&ob, &actions);
            for f in ob.step(&executed)? {
                noise.restart(f.env);
                let recs = std::mem::take(&mut steps[f.env]);
                let keep = (f.end == End::Success).then(|| {
                    let e = EpisodeEntry {
                        index: f.index,
                        seed: f.seed,
                        steps: recs.len(),
                        switches: f.switches,
                    };
                    (e, recs)
                });
                pending.insert(f.index, keep);
            }
            // Flush in routed order: the contiguous judged prefix, each full chunk written
            // before the episodes in it are reported.
            while kept < m.target_episodes {
                let Some(e) = pending.remove(&next) else {
                    break;
                };
                next += 1;
                if let Some(ep) = e {
                    chunk.push(ep);
                    kept += 1;
                    let done = kept >= m.target_episodes;
                    if chunk.len() >= job.chunk_episodes.max(1) || done {
                        append_chunk(&job.out, &mut m, std::mem::take(&mut chunk), next, done)?;
                    }
                    on_kept(kept, m.target_episodes);
                }
            }
        }
        if !m.complete {
            append_chunk(&job.out, &mut m, vec![], next, true)?;
        }
    }
    Ok(DemoSummary {
        out: job.out.display().to_string(),
        episodes: m.episodes,
        steps: m.steps,
        stage_steps: m.stage_steps,
        routed_episodes: m.next_index,
        success_rate: m.episodes as f64 / m.next_index.max(1) as f64,
        new_episodes: m.episodes - before,
        resumed,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}
