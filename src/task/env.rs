//! A stage environment for a teacher: a batch of simulator envs (`sim::BatchEnv`) with the stage's
//! resets, observations, rewards and terminations, as a [`VecEnv`] for PPO. Reposition starts
//! from drawn scenes; grasp and lift start from stored terminal states of the previous stage
//! (the handoff buffers).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::episode::{Episode, Outcome, SQUEEZE_Q};
use super::obs::Stage;
use super::state::{TaskGeometry, TaskState};
use crate::config::Config;
use crate::ppo::{EnvError, StepResult, VecEnv};
use crate::robot::{Joints, RobotModel};
use crate::sim::{BatchEnv, EpisodeParams, SimError, SimSnapshot};

/// One finished episode.
#[derive(Debug, Clone)]
pub struct Finished {
    pub outcome: Outcome,
    pub steps: usize,
    pub unintended_steps: usize,
    pub table_steps: usize,
    /// The terminal state, kept for successful episodes when the env collects handoff states.
    pub terminal: Option<SimSnapshot>,
    pub seed: u64,
    /// Start order of the episode in this env (0, 1, …), for unbiased evaluation.
    pub index: u64,
    /// The box family (`task.box_families()` index) and the box's start position in the task
    /// frame relative to its grasp region (m).
    pub family: usize,
    pub start_xy: [f64; 2],
}

/// The scene config of the teacher stages: `cfg` with sleeping off (contact forces are read every
/// step).
pub fn task_config(cfg: &Config) -> Config {
    let mut c = cfg.clone();
    c.sim.sleeping = false;
    c
}

/// Draw a reposition start: physics from `randomization` (when enabled), box and arm from `task`.
pub fn reposition_start(cfg: &Config, seed: u64) -> (EpisodeParams, Joints) {
    let mut p = EpisodeParams::draw(cfg, seed);
    let t = &cfg.task;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7A5C_0000_0000_0001);
    let fams = t.box_families();
    let total: f64 = fams.iter().map(|f| f.weight).sum();
    // One family draws nothing (older single-box configs keep their episode sequences).
    let mut pick = if fams.len() > 1 {
        rng.random::<f64>() * total
    } else {
        0.0
    };
    let fam = fams
        .iter()
        .find(|f| {
            pick -= f.weight;
            pick < 0.0
        })
        .unwrap_or(&fams[fams.len() - 1]);
    let mut u = |r: [f64; 2]| crate::sim::uniform(&mut rng, r);
    p.box_size = [u(fam.size[0]), u(fam.size[1]), u(fam.size[2])];
    p.box_mass = u(t.box_mass);
    // Offsets from the box's own grasp region, in the task frame (its axes are the world's).
    let o = cfg.scene.task_origin_xy;
    let c = t.region_centre(&p.box_size);
    p.box_xy = [o[0] + c[0] + u(t.start_dx), o[1] + c[1] + u(t.start_dy)];
    p.box_yaw = u(t.start_dyaw);
    let mut q = SQUEEZE_Q;
    q[3] += u(t.start_open);
    q[0] += u(t.start_pan);
    if let Some(h) = &t.start_home {
        q = std::array::from_fn(|j| h.q[j] + u([-h.noise, h.noise]));
    }
    if let Some(range) = t.start_bearing {
        // The layout turned about the robot base (the world origin); a squeeze-pose arm turns
        // with it, an arm at home stays there.
        let phi = u(range);
        let (s, c) = phi.sin_cos();
        let [x, y] = p.box_xy;
        p.box_xy = [c * x - s * y, s * x + c * y];
        p.box_yaw += phi;
        if t.start_home.is_none() {
            q[0] += phi;
        }
    }
    (p, q)
}

/// Whether `stage`'s stored starts are replayed from their lead-ins (warm) rather than restored
/// cold: the lift's with `task.warm_lift_starts`, and the grasp's too while its terminal states
/// are being collected for such a lift (`for_handoff`), so that those carry the whole episode.
pub fn replays_starts(cfg: &Config, stage: Stage, for_handoff: bool) -> bool {
    let warm = cfg.task.warm_lift_starts.unwrap_or(false);
    match stage {
        Stage::Reposition => false,
        Stage::Grasp => warm && for_handoff,
        Stage::Lift => warm,
    }
}

/// `states` as `stage` starts from them: with their lead-ins where [`replays_starts`], else
/// without (restored cold, and smaller on disk).
pub fn stage_starts(
    cfg: &Config,
    stage: Stage,
    for_handoff: bool,
    states: Vec<SimSnapshot>,
) -> Vec<SimSnapshot> {
    if replays_starts(cfg, stage, for_handoff) {
        states
    } else {
        states.into_iter().map(|s| s.cold()).collect()
    }
}

/// Terminal states of `stage` kept for the next stage's buffer: with their lead-ins only where
/// a warm lift will replay them (reposition terminals through the grasp, grasp terminals
/// directly).
pub fn handoff_states(cfg: &Config, stage: Stage, states: Vec<SimSnapshot>) -> Vec<SimSnapshot> {
    if cfg.task.warm_lift_starts.unwrap_or(false) && stage != Stage::Lift {
        states
    } else {
        states.into_iter().map(|s| s.cold()).collect()
    }
}

pub struct StageEnv {
    pub stage: Stage,
    cfg: Config,
    geom: TaskGeometry,
    batch: BatchEnv,
    episodes: Vec<Episode>,
    seeds: Vec<u64>,
    index: Vec<u64>,
    family: Vec<usize>,
    start_xy: Vec<[f64; 2]>,
    resets: Vec<SimSnapshot>,
    rng: ChaCha8Rng,
    seed_base: u64,
    next_episode: u64,
    /// Keep the terminal state of successful episodes (handoff collection).
    pub collect_terminal: bool,
    /// Episodes finished since the last `take_finished`.
    finished: Vec<Finished>,
    states: Vec<TaskState>,
}

#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error("the {0:?} stage starts from stored states of the previous stage: give a non-empty reset buffer (--resets FILE)")]
    NoResets(Stage),
    #[error("the {0:?} stage has no previous stage to take a handoff buffer from")]
    NoHandoffStage(Stage),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("handoff file '{path}': {message}")]
    Handoff { path: String, message: String },
    #[error(transparent)]
    Ppo(#[from] crate::ppo::PpoError),
    #[error("teacher checkpoint: {0}")]
    Checkpoint(#[from] crate::nn::CheckpointError),
    #[error("'{path}': {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("'{path}': {source}")]
    Json {
        path: std::path::PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("configuration as TOML: {0}")]
    Toml(#[from] toml::ser::Error),
    #[error("learning curve: {0}")]
    Plot(#[from] crate::report::PlotError),
}

impl TaskError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        TaskError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
    pub(crate) fn json(path: &std::path::Path, source: serde_json::Error) -> Self {
        TaskError::Json {
            path: path.to_path_buf(),
            source,
        }
    }
}

impl StageEnv {
    /// `resets`: stored start states (required for grasp and lift, ignored for reposition); a
    /// state with a lead-in is replayed into the world (warm), one without restored cold
    /// ([`stage_starts`] picks).
    pub fn new(
        cfg: &Config,
        stage: Stage,
        num_envs: usize,
        seed: u64,
        threads: usize,
        resets: Vec<SimSnapshot>,
    ) -> Result<Self, TaskError> {
        if stage != Stage::Reposition && resets.is_empty() {
            return Err(TaskError::NoResets(stage));
        }
        let cfg = task_config(cfg);
        let model = RobotModel::builtin(cfg.robot.model);
        let geom = TaskGeometry::new(&cfg, &model);
        let seeds: Vec<u64> = (0..num_envs as u64).collect();
        let batch = BatchEnv::new(&cfg, &seeds, threads)?;
        let mut me = StageEnv {
            stage,
            cfg,
            geom,
            batch,
            episodes: vec![Episode::new(stage); num_envs],
            seeds: vec![0; num_envs],
            index: vec![0; num_envs],
            family: vec![0; num_envs],
            start_xy: vec![[0.0; 2]; num_envs],
            resets,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x57A6_E000),
            seed_base: seed,
            next_episode: 0,
            collect_terminal: false,
            finished: vec![],
            states: vec![],
        };
        for i in 0..num_envs {
            me.reset_env(i)?;
        }
        me.states = (0..num_envs)
            .map(|i| TaskState::read(me.batch.envs()[i].world(), &me.geom))
            .collect();
        Ok(me)
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }
    pub fn geometry(&self) -> &TaskGeometry {
        &self.geom
    }

    /// Episode seed of the k-th episode of this env (deterministic in the env's seed).
    fn episode_seed(&self, k: u64) -> u64 {
        self.seed_base.wrapping_mul(1_000_003).wrapping_add(k)
    }

    fn reset_env(&mut self, i: usize) -> Result<(), TaskError> {
        let k = self.next_episode;
        let seed = self.episode_seed(k);
        self.next_episode += 1;
        self.index[i] = k;
        let env = &mut self.batch.envs_mut()[i];
        match self.stage {
            Stage::Reposition => {
                let (p, q) = reposition_start(&self.cfg, seed);
                env.reset_with(p, &q)?;
            }
            _ => {
                let k = self.rng.random_range(0..self.resets.len());
                let mut snap = self.resets[k].clone();
                // Per-episode noise streams differ even when a stored state repeats.
                snap.params.seed = seed;
                env.restore(&snap)?;
                for _ in 0..self.cfg.task.handoff_settle_steps.unwrap_or(0) {
                    env.step(&[0.0; 6])?;
                }
            }
        }
        self.seeds[i] = seed;
        self.episodes[i] = Episode::new(self.stage);
        let s = TaskState::read(env.world(), &self.geom);
        self.family[i] = self.cfg.task.family_of(&s.box_size);
        self.start_xy[i] = s.eps_xy;
        self.episodes[i].start(&s);
        if i < self.states.len() {
            self.states[i] = s;
        }
        Ok(())
    }

    /// Observations of every env, row-major.
    pub fn observations(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.num_envs() * self.obs_dim());
        for (e, s) in self.episodes.iter().zip(&self.states) {
            e.observation(&self.cfg.task, &self.geom, s, &mut out);
        }
        out
    }

    /// The privileged states of the last step.
    pub fn states(&self) -> &[TaskState] {
        &self.states
    }
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }

    /// Env `i`'s simulated world.
    pub fn world(&self, i: usize) -> &crate::sim::SimWorld {
        self.batch.envs()[i].world()
    }

    /// Bit mask of the bodies (0 = base … 6 = wrist 3) in unintended contact with the box in env `i`.
    pub fn unintended_bodies(&self, i: usize) -> u8 {
        self.batch.envs()[i].world().contacts().other_bodies
    }

    /// Finished episodes since the last call.
    pub fn take_finished(&mut self) -> Vec<Finished> {
        std::mem::take(&mut self.finished)
    }

    /// Step with actions in [-1, 1] (non-finite values are an error, not a silent zero).
    pub fn step_checked(&mut self, actions: &[f32]) -> Result<StepResult, TaskError> {
        let n = self.num_envs();
        let od = self.obs_dim();
        if actions.len() != n * 6 {
            return Err(TaskError::Sim(SimError::BatchSize {
                envs: n,
                actions: actions.len() / 6,
            }));
        }
        let acts: Vec<Joints> = (0..n)
            .map(|i| std::array::from_fn(|k| actions[i * 6 + k] as f64))
            .collect();
        self.batch.step(&acts)?;
        let mut res = StepResult {
            obs: vec![],
            reward: vec![0.0; n],
            done: vec![false; n],
            truncated: vec![false; n],
            final_obs: Vec::with_capacity(n * od),
            success: vec![None; n],
        };
        for i in 0..n {
            let s = TaskState::read(self.batch.envs()[i].world(), &self.geom);
            let a: Joints = acts[i].map(|v| v.clamp(-1.0, 1.0));
            let (r, out) = self.episodes[i].step(&self.cfg.task, &a, &s);
            self.states[i] = s;
            res.reward[i] = r.total() as f32;
            self.episodes[i].observation(&self.cfg.task, &self.geom, &s, &mut res.final_obs);
            if let Some(o) = out {
                res.done[i] = true;
                res.truncated[i] = o == Outcome::Timeout;
                res.success[i] = Some(o == Outcome::Success);
                let e = &self.episodes[i];
                let terminal = (self.collect_terminal && o == Outcome::Success)
                    .then(|| self.batch.envs()[i].snapshot());
                self.finished.push(Finished {
                    outcome: o,
                    steps: e.steps,
                    unintended_steps: e.unintended_steps,
                    table_steps: e.table_steps,
                    terminal,
                    seed: self.seeds[i],
                    index: self.index[i],
                    family: self.family[i],
                    start_xy: self.start_xy[i],
                });
            }
        }
        for i in 0..n {
            if res.done[i] {
                self.reset_env(i)?;
            }
        }
        res.obs = self.observations();
        Ok(res)
    }
}

impl VecEnv for StageEnv {
    fn num_envs(&self) -> usize {
        self.batch.len()
    }
    fn obs_dim(&self) -> usize {
        self.stage.teacher_obs_dim()
    }
    fn act_dim(&self) -> usize {
        6
    }
    fn reset(&mut self) -> Result<Vec<f32>, EnvError> {
        for i in 0..self.num_envs() {
            self.reset_env(i)
                .map_err(|e| EnvError(format!("{:?} stage, resetting env {i}: {e}", self.stage)))?;
        }
        Ok(self.observations())
    }
    fn step(&mut self, actions: &[f32]) -> Result<StepResult, EnvError> {
        self.step_checked(actions)
            .map_err(|e| EnvError(format!("{:?} stage step: {e}", self.stage)))
    }
}
