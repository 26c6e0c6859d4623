//! A small known control task for testing the trainer: a 2-D point mass driven by acceleration
//! commands must reach a random goal and stop there. Observation (6): position, velocity,
//! goal − position; action (2): acceleration in [-1, 1] × 2 m/s²; reward −|goal − position| per
//! step (dt 0.05 s, 60 steps, a time limit); success: within 0.1 m of the goal at the end.
//! A still policy earns about −0.8 per step; one that reaches and holds the goal ≈ −0.2.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use calm::ppo::{EnvError, StepResult, VecEnv};

const DT: f32 = 0.05;
const STEPS: usize = 60;

pub struct PointMass {
    n: usize,
    state: Vec<[f32; 6]>, // px, py, vx, vy, gx, gy
    t: Vec<usize>,
    rng: ChaCha8Rng,
}

impl PointMass {
    pub fn new(n: usize, seed: u64) -> Self {
        PointMass {
            n,
            state: vec![[0.0; 6]; n],
            t: vec![0; n],
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
    fn reset_one(&mut self, e: usize) {
        let r = &mut self.rng;
        self.state[e] = [
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
            0.0,
            0.0,
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
        ];
        self.t[e] = 0;
    }
    fn obs(s: &[f32; 6]) -> [f32; 6] {
        [s[0], s[1], s[2], s[3], s[4] - s[0], s[5] - s[1]]
    }
    fn dist(s: &[f32; 6]) -> f32 {
        ((s[4] - s[0]).powi(2) + (s[5] - s[1]).powi(2)).sqrt()
    }
}

impl VecEnv for PointMass {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn obs_dim(&self) -> usize {
        6
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn reset(&mut self) -> Result<Vec<f32>, EnvError> {
        for e in 0..self.n {
            self.reset_one(e);
        }
        Ok(self.state.iter().flat_map(Self::obs).collect())
    }
    fn step(&mut self, actions: &[f32]) -> Result<StepResult, EnvError> {
        let n = self.n;
        if actions.len() != n * 2 {
            return Err(EnvError(format!(
                "point mass: {n} envs need {} actions, got {}",
                n * 2,
                actions.len()
            )));
        }
        if let Some(i) = actions.iter().position(|a| !a.is_finite()) {
            return Err(EnvError(format!(
                "point mass: action {i} is not finite ({})",
                actions[i]
            )));
        }
        let (mut obs, mut final_obs) = (Vec::with_capacity(n * 6), Vec::with_capacity(n * 6));
        let (mut reward, mut done, mut truncated, mut success) =
            (vec![0.0; n], vec![false; n], vec![false; n], vec![None; n]);
        for e in 0..n {
            let s = &mut self.state[e];
            for k in 0..2 {
                let a = actions[e * 2 + k].clamp(-1.0, 1.0) * 2.0;
                s[2 + k] += a * DT;
                s[k] += s[2 + k] * DT;
            }
            self.t[e] += 1;
            reward[e] = -Self::dist(s);
            final_obs.extend(Self::obs(s));
            if self.t[e] >= STEPS {
                done[e] = true;
                truncated[e] = true;
                success[e] = Some(Self::dist(s) < 0.1);
                self.reset_one(e);
            }
            obs.extend(Self::obs(&self.state[e]));
        }
        Ok(StepResult {
            obs,
            reward,
            done,
            truncated,
            final_obs,
            success,
        })
    }
}
