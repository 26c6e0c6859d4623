//! Routed episodes on a batch of simulator environments: each environment runs one history from
//! the reposition start distribution to the lift criterion or the time limit, with the teacher
//! the router picks acting at every step (no resets between stages).

use super::rule::{Decision, End, RouterState, Signals};
use super::RouterError;
use crate::collect::CommandStream;
use crate::config::Config;
use crate::robot::Joints;
use crate::sim::{BatchEnv, Env, Plant, SimSnapshot};
use crate::task::{reposition_start, task_config, Episode, Stage, TaskGeometry, TaskState};

/// What routed episodes run on: the task configuration of `cfg` on the nominal simulator, or on
/// the hardware twin with `twin`'s effects.
pub fn task_plant(cfg: &Config, twin: Option<&crate::actuator::Effects>) -> Plant {
    let task = task_config(cfg);
    match twin {
        Some(fx) => crate::twin::plant(&task, fx),
        None => Plant::nominal(&task),
    }
}

/// One finished routed episode.
#[derive(Debug, Clone, PartialEq)]
pub struct RoutedFinished {
    pub end: End,
    /// The stage whose teacher was acting at the end.
    pub stage: Stage,
    /// Stages completed: reposition, grasp, lift.
    pub reached: [bool; 3],
    pub switches: usize,
    pub steps: usize,
    pub unintended_steps: usize,
    pub table_steps: usize,
    pub seed: u64,
    /// Start order of the episode in this batch (0, 1, …), for unbiased evaluation.
    pub index: u64,
    /// The environment it ran in (which has started its next episode since).
    pub env: usize,
    /// The box family (`task.box_families()` index) and the box's start relative to its grasp
    /// region (task frame, m).
    pub family: usize,
    pub start_xy: [f64; 2],
}

/// The routed episode in one environment.
#[derive(Debug, Clone)]
struct Routed {
    router: RouterState,
    /// The active stage's bookkeeping (its counters feed the teacher's observation).
    stage: Episode,
    unintended_steps: usize,
    table_steps: usize,
}

impl Routed {
    fn new(s: &TaskState) -> Self {
        let mut stage = Episode::new(Stage::Reposition);
        stage.start(s);
        Routed {
            router: RouterState::default(),
            stage,
            unintended_steps: 0,
            table_steps: 0,
        }
    }

    /// Hand the episode to `stage`'s bookkeeping from state `s`; the executed action carries
    /// over (the teacher's previous-action channel stays continuous).
    fn enter(&mut self, stage: Stage, s: &TaskState, last: Joints) {
        let mut e = Episode::new(stage);
        e.prev_action = last;
        e.start(s);
        self.stage = e;
    }
}

/// A batch of routed episodes.
pub struct RoutedBatch {
    cfg: Config,
    geom: TaskGeometry,
    batch: BatchEnv,
    episodes: Vec<Routed>,
    states: Vec<TaskState>,
    seeds: Vec<u64>,
    index: Vec<u64>,
    /// Each environment's episode start: box family and position relative to its region.
    starts: Vec<(usize, [f64; 2])>,
    seed_base: u64,
    next_episode: u64,
    finished: Vec<RoutedFinished>,
    /// With [`RoutedBatch::record_commands`]: each environment's commanded (q, q̇) at the
    /// physics rate so far, and the streams of finished episodes (start index, stream).
    commands: Option<Vec<CommandStream>>,
    finished_commands: Vec<(u64, CommandStream)>,
    /// With [`RoutedBatch::record_handoffs`]: the stage whose hand-overs are kept, and the
    /// states at those hand-overs (episode start index, state with its routed history).
    handoffs: Option<(Stage, Vec<(u64, SimSnapshot)>)>,
}

impl RoutedBatch {
    /// `num_envs` environments, episode seeds derived from `seed` (the k-th episode started is
    /// the same whatever the batch size), `threads` simulation threads (0 = all cores).
    pub fn new(
        cfg: &Config,
        num_envs: usize,
        seed: u64,
        threads: usize,
    ) -> Result<Self, RouterError> {
        Self::starting_at(cfg, num_envs, seed, threads, 0)
    }

    /// As [`RoutedBatch::new`], the first episode started being episode `first` of the seed's
    /// sequence (a resumed collection continues where it stopped).
    pub fn starting_at(
        cfg: &Config,
        num_envs: usize,
        seed: u64,
        threads: usize,
        first: u64,
    ) -> Result<Self, RouterError> {
        Self::on_plant(
            &Plant::nominal(&task_config(cfg)),
            num_envs,
            seed,
            threads,
            first,
        )
    }

    /// As [`RoutedBatch::starting_at`] on `plant` (whose configuration must already be the
    /// task's, [`task_config`]): the nominal simulator or a hardware twin. The episodes (box,
    /// start pose, randomization) are the same on either; only the arm's physics differ.
    pub fn on_plant(
        plant: &Plant,
        num_envs: usize,
        seed: u64,
        threads: usize,
        first: u64,
    ) -> Result<Self, RouterError> {
        let cfg = plant.cfg.clone();
        let geom = TaskGeometry::new(&cfg, &plant.model);
        let seeds: Vec<u64> = (0..num_envs as u64).collect();
        let batch = BatchEnv::with_plant(plant, &seeds, threads)?;
        let mut me = RoutedBatch {
            cfg,
            geom,
            batch,
            episodes: Vec::with_capacity(num_envs),
            states: Vec::with_capacity(num_envs),
            seeds: vec![0; num_envs],
            index: vec![0; num_envs],
            starts: vec![(0, [0.0; 2]); num_envs],
            seed_base: seed,
            next_episode: first,
            finished: vec![],
            commands: None,
            finished_commands: vec![],
            handoffs: None,
        };
        for i in 0..num_envs {
            let s = me.start(i)?;
            me.states.push(s);
            me.episodes.push(Routed::new(&s));
        }
        Ok(me)
    }

    fn start(&mut self, i: usize) -> Result<TaskState, RouterError> {
        let k = self.next_episode;
        self.next_episode += 1;
        let seed = self.seed_base.wrapping_mul(1_000_003).wrapping_add(k);
        let (p, q) = reposition_start(&self.cfg, seed);
        let env = &mut self.batch.envs_mut()[i];
        env.reset_with(p, &q)?;
        self.seeds[i] = seed;
        self.index[i] = k;
        let s = TaskState::read(env.world(), &self.geom);
        self.starts[i] = (self.cfg.task.family_of(&s.box_size), s.eps_xy);
        Ok(s)
    }

    pub fn len(&self) -> usize {
        self.batch.len()
    }
    pub fn is_empty(&self) -> bool {
        self.batch.is_empty()
    }
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    /// The active stage (whose teacher acts next) of every environment.
    pub fn stages(&self) -> Vec<Stage> {
        self.episodes.iter().map(|e| e.router.stage).collect()
    }
    /// The privileged states after the last step.
    pub fn states(&self) -> &[TaskState] {
        &self.states
    }
    pub fn envs(&self) -> &[Env] {
        self.batch.envs()
    }
    /// Episode seed and start index of the episode running in environment `i`.
    pub fn episode_of(&self, i: usize) -> (u64, u64) {
        (self.seeds[i], self.index[i])
    }

    /// Environment `i`'s observation for its active teacher (docs/CONTRACT.md §3), appended to
    /// `out`.
    pub fn teacher_observation(&self, i: usize, out: &mut Vec<f32>) {
        self.episodes[i]
            .stage
            .observation(&self.cfg.task, &self.geom, &self.states[i], out);
    }

    /// Finished episodes since the last call.
    pub fn take_finished(&mut self) -> Vec<RoutedFinished> {
        std::mem::take(&mut self.finished)
    }

    /// Keep the commanded joint stream (PD target and velocity feed-forward at the physics
    /// rate) of every episode from the next step on; [`RoutedBatch::take_commands`] hands
    /// over those of finished episodes.
    pub fn record_commands(&mut self) {
        self.commands = Some(vec![vec![]; self.len()]);
    }

    /// Keep the state of every hand-over to `stage` from the next step on (with the episode's
    /// history since its drawn start, so that a restore replays it warm);
    /// [`RoutedBatch::take_handoffs`] hands them over.
    pub fn record_handoffs(&mut self, stage: Stage) {
        self.handoffs = Some((stage, vec![]));
    }

    /// The hand-over states kept since the last call, with their episode's start index.
    pub fn take_handoffs(&mut self) -> Vec<(u64, SimSnapshot)> {
        self.handoffs
            .as_mut()
            .map(|(_, v)| std::mem::take(v))
            .unwrap_or_default()
    }

    /// The command streams of episodes finished since the last call, with their start index.
    pub fn take_commands(&mut self) -> Vec<(u64, CommandStream)> {
        std::mem::take(&mut self.finished_commands)
    }

    /// Step every environment with its action in [-1, 1]; finished episodes are recorded and
    /// their environments start the next episode.
    pub fn step(&mut self, actions: &[Joints]) -> Result<(), RouterError> {
        if let Some((i, k)) = actions
            .iter()
            .enumerate()
            .find_map(|(i, a)| a.iter().position(|v| !v.is_finite()).map(|k| (i, k)))
        {
            return Err(RouterError::BadAction {
                env: i,
                index: k,
                value: actions[i][k],
            });
        }
        self.batch.step(actions)?;
        if let Some(c) = self.commands.as_mut() {
            for (buf, env) in c.iter_mut().zip(self.batch.envs()) {
                buf.extend(
                    env.physics_samples()
                        .iter()
                        .map(|p| (p.target_q, p.target_qd)),
                );
            }
        }
        for i in 0..self.len() {
            let (task, router) = (&self.cfg.task, &self.cfg.router);
            let s = TaskState::read(self.batch.envs()[i].world(), &self.geom);
            let a: Joints = actions[i].map(|v| v.clamp(-1.0, 1.0));
            let ep = &mut self.episodes[i];
            let (_, out) = ep.stage.step(task, &a, &s);
            ep.unintended_steps += s.unintended_contact as usize;
            ep.table_steps += s.robot_table as usize;
            let sig = Signals::read(&s, task, router);
            self.states[i] = s;
            match ep.router.decide(router, out, &sig) {
                Decision::Continue => {}
                Decision::Restart => {
                    let stage = ep.router.stage;
                    ep.enter(stage, &s, a);
                }
                Decision::Switch(to) => {
                    ep.enter(to, &s, a);
                    if let Some((stage, kept)) = self.handoffs.as_mut() {
                        if *stage == to {
                            kept.push((self.index[i], self.batch.envs()[i].snapshot()));
                        }
                    }
                }
                Decision::End(end) => {
                    self.finished.push(RoutedFinished {
                        end,
                        stage: ep.router.stage,
                        reached: ep.router.reached,
                        switches: ep.router.switches,
                        steps: ep.router.steps,
                        unintended_steps: ep.unintended_steps,
                        table_steps: ep.table_steps,
                        seed: self.seeds[i],
                        index: self.index[i],
                        env: i,
                        family: self.starts[i].0,
                        start_xy: self.starts[i].1,
                    });
                    if let Some(c) = self.commands.as_mut() {
                        self.finished_commands
                            .push((self.index[i], std::mem::take(&mut c[i])));
                    }
                    let s = self.start(i)?;
                    self.states[i] = s;
                    self.episodes[i] = Routed::new(&s);
                }
            }
        }
        Ok(())
    }
}
