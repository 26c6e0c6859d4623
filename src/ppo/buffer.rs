//! Rollout storage `[T, N]` and generalised advantage estimation with time-out bootstrapping.

/// One iteration's experience, time-major: index `t * n + e`.
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    pub n: usize,
    pub t: usize,
    /// Normalised observations `[T·N, obs_dim]`.
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub logp: Vec<f32>,
    /// Action means and log-stds of the behaviour policy (for the exact KL).
    pub mean: Vec<f32>,
    pub values: Vec<f32>,
    /// Rewards, with γ·V(final obs) already added where an episode hit its time limit.
    pub rewards: Vec<f32>,
    /// The episode ended at this step (terminal or time limit).
    pub dones: Vec<bool>,
    /// Anchor actions `[T·N, act_dim]` for the observations (empty without an anchor).
    pub anchor: Vec<f32>,
}

/// GAE(γ, λ): returns (advantages, returns) for a rollout and the bootstrap values of the
/// observations after its last step.
pub fn gae(r: &Rollout, last_values: &[f32], gamma: f32, lambda: f32) -> (Vec<f32>, Vec<f32>) {
    let (n, t) = (r.n, r.t);
    let mut adv = vec![0.0f32; n * t];
    for e in 0..n {
        let mut next_adv = 0.0f32;
        let mut next_v = last_values[e];
        for s in (0..t).rev() {
            let i = s * n + e;
            let not_done = if r.dones[i] { 0.0 } else { 1.0 };
            let delta = r.rewards[i] + gamma * next_v * not_done - r.values[i];
            next_adv = delta + gamma * lambda * not_done * next_adv;
            adv[i] = next_adv;
            next_v = r.values[i];
        }
    }
    let ret = adv.iter().zip(&r.values).map(|(a, v)| a + v).collect();
    (adv, ret)
}
