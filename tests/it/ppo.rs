//! PPO correctness on a small known task (point-mass reach): with a fixed seed the trainer must
//! take the still policy's return (≈ −0.8 per step) to a reaching one within a bounded number of
//! iterations; a checkpoint resumes with the same policy, normaliser and learning rate.

use super::point_mass::PointMass;
use calm::config::Config;
use calm::ppo::{gae, EnvError, PolicyArch, Ppo, Rollout, StepResult, VecEnv};

fn settings() -> calm::config::PpoSection {
    let mut s = Config::profile("quick").unwrap().ppo;
    s.num_envs = 32;
    s.steps_per_env = 64;
    s.hidden = vec![64, 64];
    s.minibatches = 4;
    s.epochs = 5;
    s.lr = 3e-3;
    s
}

fn arch() -> PolicyArch {
    PolicyArch {
        obs_dim: 6,
        act_dim: 2,
        hidden: vec![64, 64],
        activation: "elu".into(),
        init_log_std: -0.5,
    }
}

#[test]
fn gae_matches_hand_computation_and_stops_at_episode_ends() {
    // One env, 3 steps, done after step 1: advantages do not leak across the boundary.
    let r = Rollout {
        n: 1,
        t: 3,
        values: vec![1.0, 2.0, 3.0],
        rewards: vec![1.0, 1.0, 1.0],
        dones: vec![false, true, false],
        ..Default::default()
    };
    let (g, l) = (0.9f32, 0.8f32);
    let (adv, ret) = gae(&r, &[4.0], g, l);
    let d2 = 1.0 + g * 4.0 - 3.0;
    let d1 = 1.0 - 2.0; // done: no bootstrap
    let d0 = 1.0 + g * 2.0 - 1.0;
    let a1 = d1;
    let a0 = d0 + g * l * a1;
    for (x, y) in adv.iter().zip([a0, a1, d2]) {
        assert!((x - y).abs() < 1e-6, "{adv:?}");
    }
    assert!((ret[0] - (a0 + 1.0)).abs() < 1e-6);
}

/// Successes of the deterministic (mean) policy over 64 fresh point-mass episodes.
fn deterministic_successes(ppo: &Ppo) -> usize {
    let pol = ppo.policy();
    let mut ev = PointMass::new(64, 99);
    let mut obs = ev.reset().unwrap();
    let mut successes = 0;
    for _ in 0..60 {
        let a = Ppo::act_mean(&pol, &ppo.norm, &obs, 6);
        let out = ev.step(&a).unwrap();
        successes += out.success.iter().filter(|s| **s == Some(true)).count();
        obs = out.obs;
    }
    successes
}

#[test]
fn slow_ppo_learns_point_mass_reach_within_bounded_iterations() {
    let _burn = super::common::burn_serial();
    // The learned criterion is a property of the policy, not of one trajectory of floats: the
    // stochastic policy succeeds in >= 80 % of its episodes with return > -16 AND the mean policy
    // reaches >= 48/64 fresh goals. Float summation order differs between CPUs (SIMD paths), so
    // the iteration at which this happens varies (92 here, 124 on another Xeon); the bound does not.
    let mut env = PointMass::new(32, 7);
    let mut ppo = Ppo::new(arch(), settings(), 7);
    let first = ppo.iterate(&mut env).unwrap();
    let mut last = first.clone();
    let mut det = 0;
    for _ in 0..249 {
        last = ppo.iterate(&mut env).unwrap();
        assert!(
            last.kl.is_finite() && last.value_loss.is_finite(),
            "{last:?}"
        );
        if last.success_rate >= 0.8 && last.mean_return > -16.0 {
            det = deterministic_successes(&ppo);
            if det >= 48 {
                break;
            }
        }
    }
    // The still policy returns about −48 over 60 steps; reaching and holding about −12.
    assert!(
        first.mean_return.is_nan() || first.mean_return < -30.0,
        "first iteration already good: {first:?}"
    );
    eprintln!(
        "point mass: {} iterations, return {:.1}, success {:.2}, deterministic {det}/64",
        last.iteration, last.mean_return, last.success_rate
    );
    assert!(
        last.mean_return > -16.0 && last.success_rate >= 0.8,
        "did not learn in 250 iterations: {last:?}"
    );
    assert!(det >= 48, "deterministic policy reached {det}/64");
}

#[test]
fn checkpoint_resumes_policy_normaliser_and_schedule() {
    let _burn = super::common::burn_serial();
    let dir = tempfile::tempdir().unwrap();
    let mut env = PointMass::new(16, 3);
    let mut s = settings();
    s.num_envs = 16;
    s.steps_per_env = 16;
    let mut ppo = Ppo::new(arch(), s.clone(), 3);
    for _ in 0..3 {
        ppo.iterate(&mut env).unwrap();
    }
    ppo.save(dir.path()).unwrap();
    let back = Ppo::load(dir.path(), &arch(), &s).unwrap();
    assert_eq!(back.iteration, 3);
    assert_eq!(back.lr, ppo.lr);
    assert_eq!(back.norm, ppo.norm);
    let obs = PointMass::new(8, 5).reset().unwrap();
    assert_eq!(
        Ppo::act_mean(&back.policy(), &back.norm, &obs, 6),
        Ppo::act_mean(&ppo.policy(), &ppo.norm, &obs, 6)
    );
    // Another architecture is refused, with the reason.
    let mut other = arch();
    other.hidden = vec![32];
    let e = Ppo::load(dir.path(), &other, &s).err().unwrap().to_string();
    assert!(e.contains("architecture"), "{e}");
    std::fs::write(dir.path().join("policy.bpk"), b"garbage").unwrap();
    assert!(Ppo::load(dir.path(), &arch(), &s).is_err());
}

#[test]
fn behaviour_cloning_fits_the_actor_mean_and_refuses_bad_data() {
    let _burn = super::common::burn_serial();
    // Targets a = tanh(W·o) of a fixed W: the cloned mean must fit them well.
    let mut ppo = Ppo::new(arch(), settings(), 5);
    let n = 2048;
    let obs: Vec<f32> = (0..n * 6)
        .map(|i| (((i * 7919) % 2000) as f32 / 1000.0) - 1.0)
        .collect();
    let targets: Vec<f32> = obs
        .chunks(6)
        .flat_map(|o| {
            [
                (o[0] - 0.5 * o[3]).tanh(),
                (0.8 * o[1] + o[4] * o[5]).tanh(),
            ]
        })
        .collect();
    let var: f32 = targets.iter().map(|t| t * t).sum::<f32>() / targets.len() as f32;
    let mse = ppo.behaviour_clone(&obs, &targets, 40, 256, 3e-3).unwrap();
    assert!(
        mse < 0.05 * var as f64,
        "mse {mse} vs target variance {var}"
    );
    let pred = Ppo::act_mean(&ppo.policy(), &ppo.norm, &obs[..6 * 8], 6);
    for (p, t) in pred.iter().zip(&targets[..16]) {
        assert!((p - t).abs() < 0.15, "{p} vs {t}");
    }
    let mut bad = obs.clone();
    bad[3] = f32::NAN;
    assert!(ppo.behaviour_clone(&bad, &targets, 1, 256, 1e-3).is_err());
    assert!(ppo
        .behaviour_clone(&obs, &targets[1..], 1, 256, 1e-3)
        .is_err());
}

/// An environment that fails part-way through a rollout (as a simulator can).
struct FailingEnv {
    inner: PointMass,
    steps_left: usize,
}

impl VecEnv for FailingEnv {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.inner.act_dim()
    }
    fn reset(&mut self) -> Result<Vec<f32>, EnvError> {
        self.inner.reset()
    }
    fn step(&mut self, actions: &[f32]) -> Result<StepResult, EnvError> {
        if self.steps_left == 0 {
            return Err(EnvError("simulated contact blow-up".into()));
        }
        self.steps_left -= 1;
        self.inner.step(actions)
    }
}

#[test]
fn regression_env_failure_is_an_error_not_a_panic() {
    let _burn = super::common::burn_serial();
    let mut env = FailingEnv {
        inner: PointMass::new(4, 1),
        steps_left: 5,
    };
    let mut ppo = Ppo::new(arch(), settings(), 1);
    let e = ppo
        .iterate(&mut env)
        .map(|_| ())
        .expect_err("a failing environment must fail the iteration")
        .to_string();
    assert!(
        e.contains("iteration 1") && e.contains("simulated contact blow-up"),
        "{e}"
    );
    assert_eq!(ppo.iteration, 0, "a failed iteration is not counted");
    // The point mass refuses non-finite actions instead of integrating them.
    let mut pm = PointMass::new(2, 1);
    pm.reset().unwrap();
    let e = pm
        .step(&[0.0, f32::NAN, 0.0, 0.0])
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not finite"), "{e}");
}

/// A countdown with a large constant cost: observation [t / 20, 1], reward −50 per step, a
/// terminal state after 20 steps. V(t) = −50 (1 − γ^(20 − t)) / (1 − γ): −50 … −910 at γ 0.99,
/// the scale of the stage success bonuses.
struct Countdown {
    t: Vec<usize>,
}

const COUNTDOWN: usize = 20;

impl Countdown {
    fn obs(&self) -> Vec<f32> {
        self.t
            .iter()
            .flat_map(|&t| [t as f32 / COUNTDOWN as f32, 1.0])
            .collect()
    }
    fn value(t: usize, gamma: f64) -> f64 {
        -50.0 * (1.0 - gamma.powi((COUNTDOWN - t) as i32)) / (1.0 - gamma)
    }
}

impl VecEnv for Countdown {
    fn num_envs(&self) -> usize {
        self.t.len()
    }
    fn obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn reset(&mut self) -> Result<Vec<f32>, EnvError> {
        // Staggered starts, so every step of the countdown is in every batch.
        for (e, t) in self.t.iter_mut().enumerate() {
            *t = e % COUNTDOWN;
        }
        Ok(self.obs())
    }
    fn step(&mut self, _actions: &[f32]) -> Result<StepResult, EnvError> {
        let n = self.t.len();
        let mut done = vec![false; n];
        for (e, t) in self.t.iter_mut().enumerate() {
            *t += 1;
            done[e] = *t == COUNTDOWN;
        }
        let final_obs = self.obs();
        self.t
            .iter_mut()
            .filter(|t| **t == COUNTDOWN)
            .for_each(|t| *t = 0);
        Ok(StepResult {
            obs: self.obs(),
            reward: vec![-50.0; n],
            truncated: vec![false; n],
            success: done.iter().map(|d| d.then_some(false)).collect(),
            done,
            final_obs,
        })
    }
}

/// A small actor-critic for the countdown.
fn countdown_arch() -> PolicyArch {
    PolicyArch {
        obs_dim: 2,
        act_dim: 1,
        hidden: vec![32, 32],
        activation: "elu".into(),
        init_log_std: -0.5,
    }
}

/// Mean relative error of the critic against the true values of the countdown after `iters`
/// critic-only iterations.
/// One observation per countdown step, the states the tests read the actor and critic on.
fn countdown_states() -> Vec<f32> {
    (0..COUNTDOWN)
        .flat_map(|t| [t as f32 / COUNTDOWN as f32, 1.0])
        .collect()
}

/// The anchor tests' reference controller: 0.5 for every action.
fn half(obs: &[f32]) -> Vec<f32> {
    vec![0.5f32; obs.len() / 2]
}

/// The largest distance of a mean action from the anchor's 0.5.
fn gap_to_half(mean: &[f32]) -> f32 {
    mean.iter().map(|m| (m - 0.5).abs()).fold(0.0f32, f32::max)
}

fn countdown_value_error(value_normalization: bool, iters: usize) -> f64 {
    let mut s = settings();
    s.value_normalization = value_normalization;
    let arch = countdown_arch();
    let mut env = Countdown { t: vec![0; 40] };
    let mut ppo = Ppo::new(arch, s.clone(), 3);
    ppo.actor_frozen = true;
    for _ in 0..iters {
        ppo.iterate(&mut env).unwrap();
    }
    let obs = countdown_states();
    let v = ppo.state_values(&obs);
    (0..COUNTDOWN)
        .map(|t| {
            let truth = Countdown::value(t, s.gamma);
            (v[t] as f64 - truth).abs() / truth.abs()
        })
        .sum::<f64>()
        / COUNTDOWN as f64
}

#[test]
fn value_normalization_lets_the_critic_fit_returns_in_the_hundreds() {
    let _burn = super::common::burn_serial();
    // With raw returns the 0.2 value clip lets the critic move 0.2 per iteration: after 40
    // iterations it is still far from values of −50 … −910 (the grasp teacher's drift). With
    // standardised returns it fits them.
    let normalised = countdown_value_error(true, 40);
    let raw = countdown_value_error(false, 40);
    assert!(normalised < 0.1, "normalised critic error {normalised}");
    assert!(
        raw > 0.5,
        "raw critic error {raw}: the clip no longer binds?"
    );
}

#[test]
fn the_anchor_term_holds_the_actor_near_a_reference_controller() {
    let _burn = super::common::burn_serial();
    // The countdown's reward does not depend on the action, so the surrogate carries no signal:
    // with an anchor the actor's mean goes to the anchor's action, without one it stays near its
    // initial zero.
    let arch = countdown_arch();
    let obs = countdown_states();
    let mut gaps = vec![];
    for coef in [10.0, 0.0] {
        let mut ppo = Ppo::new(arch.clone(), settings(), 5);
        ppo.anchor_coef = coef;
        let mut env = Countdown { t: vec![0; 40] };
        for _ in 0..30 {
            ppo.iterate_anchored(&mut env, Some(&half)).unwrap();
        }
        let mean = Ppo::act_mean(&ppo.policy(), &ppo.norm, &obs, 2);
        gaps.push(gap_to_half(&mean));
    }
    // An anchor that returns the wrong number of actions is an error, not a silent zero.
    let mut ppo = Ppo::new(arch, settings(), 5);
    ppo.anchor_coef = 1.0;
    let short = |_: &[f32]| vec![0.0f32; 3];
    let mut env = Countdown { t: vec![0; 40] };
    assert!(ppo.iterate_anchored(&mut env, Some(&short)).is_err());
    assert!(
        gaps[0] < 0.1,
        "anchored actor is {} from the anchor",
        gaps[0]
    );
    assert!(
        gaps[1] > 0.3,
        "unanchored actor moved to the anchor anyway: {}",
        gaps[1]
    );
}

#[test]
fn the_weight_average_lags_the_trained_actor_and_survives_a_checkpoint() {
    let _burn = super::common::burn_serial();
    // The anchor pulls the trained actor's mean from 0 to 0.5; the averaged policy follows it
    // with a lag, is what `policy()` evaluates, and comes back from a checkpoint as it was, with
    // the trained weights beside it.
    let arch = countdown_arch();
    let obs = countdown_states();
    let mut s = settings();
    s.ema_decay = 0.99;
    let mut ppo = Ppo::new(arch.clone(), s.clone(), 5);
    ppo.anchor_coef = 10.0;
    let start = gap_to_half(&Ppo::act_mean(&ppo.policy(), &ppo.norm, &obs, 2));
    let mut env = Countdown { t: vec![0; 40] };
    ppo.iterate_anchored(&mut env, Some(&half)).unwrap();
    let avg = Ppo::act_mean(&ppo.policy(), &ppo.norm, &obs, 2);
    let raw = Ppo::act_mean(&ppo.trained_policy(), &ppo.norm, &obs, 2);
    assert!(
        gap_to_half(&raw) < gap_to_half(&avg) && gap_to_half(&avg) < start - 0.05,
        "start {start}, average {}, trained {}",
        gap_to_half(&avg),
        gap_to_half(&raw)
    );
    let dir = tempfile::tempdir().unwrap();
    ppo.save(dir.path()).unwrap();
    assert!(dir.path().join("raw.bpk").exists());
    let back = Ppo::load(dir.path(), &arch, &s).unwrap();
    assert_eq!(Ppo::act_mean(&back.policy(), &back.norm, &obs, 2), avg);
    assert_eq!(
        Ppo::act_mean(&back.trained_policy(), &back.norm, &obs, 2),
        raw
    );
    // A teacher folder's policy is the average.
    let (p, norm, _) = Ppo::load_policy(dir.path()).unwrap();
    assert_eq!(Ppo::act_mean(&p, &norm, &obs, 2), avg);
    // Without averaging the evaluated policy is the trained one, and no raw file is left.
    let mut plain = Ppo::new(arch, settings(), 5);
    plain.iterate(&mut Countdown { t: vec![0; 40] }).unwrap();
    assert_eq!(
        Ppo::act_mean(&plain.policy(), &plain.norm, &obs, 2),
        Ppo::act_mean(&plain.trained_policy(), &plain.norm, &obs, 2)
    );
    plain.save(dir.path()).unwrap();
    assert!(!dir.path().join("raw.bpk").exists());
}
