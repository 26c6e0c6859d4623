//! Routed environments with their deployable observations: a [`RoutedBatch`] and one
//! [`Observer`] per environment, kept in step (observers restart with their environment's next
//! episode). The one loop under demonstrations, student evaluation and DAgger.

use std::path::Path;

use rayon::prelude::*;

use super::observe::{CurrentMode, Observer};
use crate::actuator::Effects;
use crate::config::Config;
use crate::robot::Joints;
use crate::router::{task_plant, RoutedBatch, RoutedFinished, RouterError};
use crate::task::OBS_D;

#[derive(Debug, thiserror::Error)]
pub enum ObservedError {
    #[error(transparent)]
    Router(#[from] RouterError),
    #[error(transparent)]
    Mapper(#[from] crate::mapper::ModelFolderError),
    #[error("the mapped current needs a mapper folder")]
    NoMapper,
}

/// What the observers see (current mode, mapper, box-pose latency in policy steps), and on
/// what: the nominal simulator, or the hardware twin with these effects.
#[derive(Debug, Clone, Copy)]
pub struct ObserverSettings<'a> {
    pub current: CurrentMode,
    pub mapper: Option<&'a Path>,
    pub latency: usize,
    /// `Some`: the environments are hardware twins with these effects (their current, read in
    /// [`CurrentMode::Measured`], is the twin's measurement).
    pub twin: Option<&'a Effects>,
}

pub struct ObservedBatch {
    batch: RoutedBatch,
    obs: Vec<Observer>,
}

impl ObservedBatch {
    /// `num_envs` routed environments from episode `first` of `seed`'s sequence.
    pub fn new(
        cfg: &Config,
        num_envs: usize,
        seed: u64,
        threads: usize,
        first: u64,
        o: ObserverSettings,
    ) -> Result<Self, ObservedError> {
        let plant = task_plant(cfg, o.twin);
        let batch = RoutedBatch::on_plant(&plant, num_envs, seed, threads, first)?;
        let mut obs = Vec::with_capacity(num_envs);
        for i in 0..num_envs {
            let mapper = match (o.current, o.mapper) {
                (CurrentMode::Mapped, Some(d)) => {
                    Some(crate::mapper::streaming(crate::mapper::load_model(d)?, 4))
                }
                (CurrentMode::Mapped, None) => return Err(ObservedError::NoMapper),
                _ => None,
            };
            let mut ob = Observer::new(batch.config(), o.current, mapper, o.latency);
            ob.start(batch.episode_of(i).0, &batch.envs()[i], &batch.states()[i]);
            obs.push(ob);
        }
        Ok(ObservedBatch { batch, obs })
    }

    pub fn batch(&self) -> &RoutedBatch {
        &self.batch
    }
    pub fn len(&self) -> usize {
        self.obs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }

    /// Every environment's o^D now (on every core).
    pub fn observe(&mut self) -> Vec<[f32; OBS_D]> {
        let states = self.batch.states();
        self.obs
            .par_iter_mut()
            .enumerate()
            .map(|(i, o)| o.observe(&states[i]))
            .collect()
    }

    /// Step with `actions`; observers of finished episodes restart with the next one, the others
    /// stream the step (the mapper runs here, on every core). Returns the finished episodes.
    pub fn step(&mut self, actions: &[Joints]) -> Result<Vec<RoutedFinished>, RouterError> {
        self.batch.step(actions)?;
        let finished = self.batch.take_finished();
        let mut restarted = vec![false; self.obs.len()];
        for f in &finished {
            let i = f.env;
            let (seed, _) = self.batch.episode_of(i);
            self.obs[i].start(seed, &self.batch.envs()[i], &self.batch.states()[i]);
            restarted[i] = true;
        }
        let (envs, states) = (self.batch.envs(), self.batch.states());
        self.obs.par_iter_mut().enumerate().for_each(|(i, o)| {
            if !restarted[i] {
                o.after_step(&envs[i], &actions[i], &states[i]);
            }
        });
        Ok(finished)
    }
}
