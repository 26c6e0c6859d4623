//! The hardware twin: the simulator plus the actuator effects of an effects file (docs/CONTRACT.md §5),
//! standing in for the physical robot. With `none.toml` it *is* the nominal simulator and its
//! current is exactly τ^sim / k_drive.
//!
//! Where each effect acts:
//! - dynamics: `coulomb`, `stribeck`, `load_friction` (a dry joint friction the engine solves as
//!   a constraint, its magnitude updated every step from q̇ and the last drive torque),
//!   `viscous` (implicit joint damping), `ripple` (a position-dependent joint torque),
//!   `payload`, `link_mass`, `armature` (the twin's own body parameters), `backlash` (a play
//!   operator between the commanded and the link-side target: the link stands still until the
//!   command has crossed the dead band), `controller_gains` (the twin's own PD gains),
//!   `feedforward` (a model-based position loop: the PD tracks the commanded trajectory at the
//!   step's start and adds the model torque of the commanded motion);
//! - command: `delay` (pure delay of the commanded q, q̇, linearly interpolated);
//! - measured current: `torque_constant` (I = τ_motor / (k_drive·scale)), `current_lag`
//!   (first-order lag), `current_noise` (white noise, then quantisation).

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::actuator::models::{
    quantize, ripple, stribeck_magnitude, Backlash, DelayLine, FirstOrderLag,
};
use crate::actuator::{drive_gains, EffectKind as K, Effects};
use crate::config::Config;
use crate::hardware::{CheckedCommand, Hardware, HardwareError, HardwareState};
use crate::robot::{Joints, Payload, RobotModel, DOF};
use crate::sim::{Actuation, EpisodeParams, Plant, SimError, SimWorld};

/// The commanded speed (rad/s) over which the feed-forward's dry friction turns on (tanh).
const FF_SIGN_V: f64 = 1e-3;

/// Per-joint effect parameters resolved from an effects file (zero, or none, where a joint has
/// no effect of a kind; torque-constant scale 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    pub coulomb: Joints,
    /// Stribeck (static torque, Coulomb torque, velocity) where the joint has one.
    pub stribeck: [Option<(f64, f64, f64)>; DOF],
    pub load: Joints,
    /// Ripple (amplitude, cycles per revolution).
    pub ripple: [(f64, f64); DOF],
    pub backlash: Joints,
    pub delay: Joints,
    pub lag: Joints,
    pub kt_scale: Joints,
    /// Current noise (std, quantum).
    pub noise: [(f64, f64); DOF],
}

pub fn resolve(e: &Effects) -> Resolved {
    let st = e.per_joint(K::Stribeck, "static_torque", -1.0);
    let sc = e.per_joint(K::Stribeck, "coulomb_torque", 0.0);
    let sv = e.per_joint(K::Stribeck, "velocity", 1.0);
    let ra = e.per_joint(K::Ripple, "amplitude", 0.0);
    let rc = e.per_joint(K::Ripple, "cycles_per_rev", 0.0);
    let ns = e.per_joint(K::CurrentNoise, "std", 0.0);
    let nq = e.per_joint(K::CurrentNoise, "quantum", 0.0);
    Resolved {
        coulomb: e.per_joint(K::Coulomb, "torque", 0.0),
        stribeck: std::array::from_fn(|j| (st[j] >= 0.0).then_some((st[j], sc[j], sv[j]))),
        load: e.per_joint(K::LoadFriction, "coeff", 0.0),
        ripple: std::array::from_fn(|j| (ra[j], rc[j])),
        backlash: e.per_joint(K::Backlash, "width", 0.0),
        delay: e.per_joint(K::Delay, "seconds", 0.0),
        lag: e.per_joint(K::CurrentLag, "time_constant", 0.0),
        kt_scale: e.per_joint(K::TorqueConstant, "scale", 1.0),
        noise: std::array::from_fn(|j| (ns[j], nq[j])),
    }
}

/// The robot model of the twin: link masses scaled and the payload merged into wrist 3.
pub fn twin_model(base: &RobotModel, effects: &Effects) -> RobotModel {
    let mut m = base.clone();
    let scale = effects.per_joint(K::LinkMass, "scale", 1.0);
    for j in 0..DOF {
        m.inertials[j].mass *= scale[j];
        m.inertials[j].inertia *= scale[j];
    }
    if let Some(p) = effects.get(K::Payload).next() {
        let c = p.param("com");
        let payload = Payload {
            mass: p.param("mass")[0],
            com: nalgebra::Vector3::new(c[0], c[1], c[2]),
        };
        m.inertials = m.inertials_with(Some(&payload));
    }
    m
}

/// Whether `effects` give the twin a dry joint friction (solved by the engine as a constraint).
pub fn has_dry_friction(effects: &Effects) -> bool {
    [K::Coulomb, K::Stribeck, K::LoadFriction]
        .into_iter()
        .any(|k| effects.has(k))
}

/// The twin's configuration: armature replaced, viscous friction added as joint damping, and,
/// with a dry joint friction, at least `sim.twin_pgs_iterations` PGS passes per solver
/// iteration (so that the friction holds a stopped joint).
pub fn twin_config(cfg: &Config, effects: &Effects) -> Config {
    let mut c = cfg.clone();
    if has_dry_friction(effects) {
        c.sim.pgs_iterations = c.sim.pgs_iterations.max(c.sim.twin_pgs_iterations);
    }
    let arm = effects.per_joint(K::Armature, "inertia", -1.0);
    let visc = effects.per_joint(K::Viscous, "coeff", 0.0);
    for j in 0..DOF {
        if arm[j] >= 0.0 {
            c.sim.armature[j] = arm[j];
        }
        c.sim.joint_damping[j] += visc[j];
    }
    c
}

/// The twin's actuator effects around the engine, for any scene: the free-space [`Twin`]
/// behind `Hardware`, and the task environments of `calm eval --hardware twin`.
#[derive(Clone)]
pub struct TwinActuation {
    fx: Resolved,
    k_drive: Joints,
    kp_scale: Joints,
    kd_scale: Joints,
    /// `feedforward` scale per joint (0: the plain PD).
    ff_scale: Joints,
    /// The last commanded velocity after delay and backlash (for the commanded acceleration).
    last_qd: Joints,
    delay_q: Vec<DelayLine>,
    delay_qd: Vec<DelayLine>,
    backlash: Vec<Backlash>,
    lag: Vec<FirstOrderLag>,
    rng: ChaCha8Rng,
    dt: f64,
}

impl TwinActuation {
    /// The effects of `effects` on `cfg`'s robot, their states at rest at `q0`, noise from `seed`.
    pub fn new(cfg: &Config, effects: &Effects, q0: &Joints, seed: u64) -> Self {
        let fx = resolve(effects);
        let dt = cfg.sim.dt();
        let mut a = TwinActuation {
            k_drive: drive_gains(cfg.robot.model),
            kp_scale: effects.per_joint(K::ControllerGains, "kp_scale", 1.0),
            kd_scale: effects.per_joint(K::ControllerGains, "kd_scale", 1.0),
            ff_scale: effects.per_joint(K::Feedforward, "scale", 0.0),
            last_qd: [0.0; DOF],
            delay_q: vec![],
            delay_qd: vec![],
            backlash: vec![],
            lag: vec![],
            rng: ChaCha8Rng::seed_from_u64(0),
            fx,
            dt,
        };
        a.reset(q0, seed);
        a
    }

    fn reset(&mut self, q0: &Joints, seed: u64) {
        let (fx, dt) = (&self.fx, self.dt);
        self.delay_q = (0..DOF)
            .map(|j| DelayLine::new(fx.delay[j], dt, q0[j]))
            .collect();
        self.delay_qd = (0..DOF)
            .map(|j| DelayLine::new(fx.delay[j], dt, 0.0))
            .collect();
        self.backlash = (0..DOF)
            .map(|j| Backlash::new(fx.backlash[j], q0[j]))
            .collect();
        self.lag = (0..DOF)
            .map(|j| FirstOrderLag::new(fx.lag[j], dt))
            .collect();
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7475_7769_6e00);
        self.last_qd = [0.0; DOF];
    }

    /// The dry friction magnitude of each joint at velocity `qd` and drive torque `tau`.
    fn dry_friction(&self, qd: &Joints, tau: &Joints) -> Joints {
        std::array::from_fn(|j| {
            let s = self.fx.stribeck[j]
                .map(|(st, sc, v)| stribeck_magnitude(qd[j], st, sc, v))
                .unwrap_or(0.0);
            self.fx.coulomb[j] + s + self.fx.load[j] * tau[j].abs()
        })
    }

    /// A model-based position loop (`feedforward`, scale s per joint) on the target (q*, q̇*):
    /// the PD tracks the commanded trajectory where it is at the step's start, q* − s·q̇*·dt
    /// (the plain PD chases the step's end point, a step behind), and the drive adds s × the
    /// model torque of the commanded motion — the inverse dynamics of the twin's bodies at
    /// (q*, q̇*, q̈*) with q̈* the backward difference of q̇*, plus its rotor inertia, passive
    /// damping and dry friction at q̇*. The PD then only corrects what the model misses, which
    /// is how an industrial arm's servo tracks ~20× closer than a PD of the same gains.
    fn feedforward(&mut self, world: &SimWorld, tq: &mut Joints, tqd: &Joints) -> Joints {
        let acc: Joints = std::array::from_fn(|j| (tqd[j] - self.last_qd[j]) / self.dt);
        self.last_qd = *tqd;
        let rigid = world.model().inverse_dynamics(tq, tqd, &acc, None);
        let (arm, damp) = (world.armature(), world.passive_damping());
        let body: Joints = std::array::from_fn(|j| rigid[j] + arm[j] * acc[j] + damp[j] * tqd[j]);
        let dry = self.dry_friction(tqd, &body);
        std::array::from_fn(|j| {
            let s = self.ff_scale[j];
            tq[j] -= s * tqd[j] * self.dt;
            s * (body[j] + dry[j] * (tqd[j] / FF_SIGN_V).tanh())
        })
    }

    /// The twin's own PD gains from the episode's.
    fn scale_gains(&self, params: &mut EpisodeParams) {
        for j in 0..DOF {
            params.kp[j] *= self.kp_scale[j];
            params.kd[j] *= self.kd_scale[j];
        }
    }
}

impl Actuation for TwinActuation {
    fn start(&mut self, params: &mut EpisodeParams, q0: &Joints) {
        self.scale_gains(params);
        self.reset(q0, params.seed);
    }

    fn drive(&mut self, world: &mut SimWorld, q: &Joints, qd: &Joints) {
        let mut tq = [0.0; DOF];
        let mut tqd = [0.0; DOF];
        for j in 0..DOF {
            let qc = self.delay_q[j].push(q[j]);
            let qdc = self.delay_qd[j].push(qd[j]);
            let (ql, engaged) = if self.fx.backlash[j] > 0.0 {
                self.backlash[j].update(qc)
            } else {
                (qc, true)
            };
            tq[j] = ql;
            tqd[j] = if engaged { qdc } else { 0.0 };
        }
        if self.ff_scale.iter().any(|&s| s > 0.0) {
            let ff = self.feedforward(world, &mut tq, &tqd);
            world.set_feedforward(&ff);
        }
        world.set_joint_targets(&tq, &tqd);
        let q = *world.q();
        let qd = *world.qd();
        let dry = self.dry_friction(&qd, world.tau());
        world.set_dry_friction(&dry);
        let dist: Joints =
            std::array::from_fn(|j| ripple(q[j], self.fx.ripple[j].0, self.fx.ripple[j].1));
        world.set_disturbance(&dist);
    }

    fn measure(&mut self, world: &SimWorld) -> Joints {
        let tau = *world.tau();
        let mut current = [0.0; DOF];
        for j in 0..DOF {
            let raw = tau[j] / (self.k_drive[j] * self.fx.kt_scale[j]);
            let lagged = self.lag[j].update(raw);
            let (std, quantum) = self.fx.noise[j];
            let noisy = if std > 0.0 {
                lagged + Normal::new(0.0, std).unwrap().sample(&mut self.rng)
            } else {
                lagged
            };
            current[j] = quantize(noisy, quantum);
        }
        current
    }
}

/// The twin of `cfg`'s robot with `effects` as a [`Plant`]: environments built from it run the
/// task scene (table, box, randomization) with the twin's body parameters, gains and actuator
/// effects, and measure the twin's current.
pub fn plant(cfg: &Config, effects: &Effects) -> Plant {
    let base = RobotModel::builtin(cfg.robot.model);
    let model = twin_model(&base, effects);
    let tcfg = twin_config(cfg, effects);
    let (c, fx) = (tcfg.clone(), effects.clone());
    Plant {
        cfg: tcfg,
        model,
        actuation: Some(Arc::new(move || {
            Box::new(TwinActuation::new(&c, &fx, &c.sim.home_q, 0)) as Box<dyn Actuation>
        })),
        name: "twin".into(),
    }
}

/// The twin behind the `Hardware` trait, in the scene of `cfg` (free space for current
/// collection and gap replays).
pub struct Twin {
    world: SimWorld,
    act: TwinActuation,
    effects: Effects,
    dt: f64,
}

impl Twin {
    /// A twin of `cfg`'s robot and scene with `effects`, its noise seeded by `seed`.
    pub fn new(cfg: &Config, effects: Effects, seed: u64) -> Result<Self, SimError> {
        Self::in_scene(
            cfg,
            effects,
            EpisodeParams::nominal(cfg, seed),
            &cfg.sim.home_q,
        )
    }

    /// A twin in the scene of one episode (box, frictions, gains of `params`, the twin's own
    /// gain scaling applied on top) with the arm at rest at `q0`; noise from `params.seed`.
    pub fn in_scene(
        cfg: &Config,
        effects: Effects,
        mut params: EpisodeParams,
        q0: &Joints,
    ) -> Result<Self, SimError> {
        let base = RobotModel::builtin(cfg.robot.model);
        let model = twin_model(&base, &effects);
        let tcfg = twin_config(cfg, &effects);
        let mut act = TwinActuation::new(cfg, &effects, q0, params.seed);
        act.start(&mut params, q0);
        let world = SimWorld::new_at(&tcfg, &model, params, q0)?;
        Ok(Twin {
            world,
            act,
            effects,
            dt: cfg.sim.dt(),
        })
    }

    pub fn world(&self) -> &SimWorld {
        &self.world
    }
    pub fn effects(&self) -> &Effects {
        &self.effects
    }
    pub fn drive_gains(&self) -> &Joints {
        &self.act.k_drive
    }
}

impl Hardware for Twin {
    fn name(&self) -> &str {
        "twin"
    }
    fn period(&self) -> f64 {
        self.dt
    }

    fn apply(&mut self, cmd: &CheckedCommand) -> Result<HardwareState, HardwareError> {
        self.act.drive(&mut self.world, &cmd.q, &cmd.qd);
        self.world.step();
        let current = self.act.measure(&self.world);
        Ok(HardwareState {
            time: self.world.time(),
            q: *self.world.q(),
            qd: *self.world.qd(),
            current,
        })
    }
}
