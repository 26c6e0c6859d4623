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
//!   command has crossed the dead band), `controller_gains` (the twin's own PD gains);
//! - command: `delay` (pure delay of the commanded q, q̇, linearly interpolated);
//! - measured current: `torque_constant` (I = τ_motor / (k_drive·scale)), `current_lag`
//!   (first-order lag), `current_noise` (white noise, then quantisation).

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
use crate::sim::{EpisodeParams, SimError, SimWorld};

/// Per-joint effect parameters resolved from an effects file.
#[derive(Debug, Clone, PartialEq)]
struct Resolved {
    coulomb: Joints,
    stribeck: [Option<(f64, f64, f64)>; DOF],
    load: Joints,
    ripple: [(f64, f64); DOF],
    backlash: Joints,
    delay: Joints,
    lag: Joints,
    kt_scale: Joints,
    noise: [(f64, f64); DOF],
}

fn resolve(e: &Effects) -> Resolved {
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

/// The twin's configuration: armature replaced, viscous friction added as joint damping.
pub fn twin_config(cfg: &Config, effects: &Effects) -> Config {
    let mut c = cfg.clone();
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

pub struct Twin {
    world: SimWorld,
    fx: Resolved,
    k_drive: Joints,
    delay_q: Vec<DelayLine>,
    delay_qd: Vec<DelayLine>,
    backlash: Vec<Backlash>,
    lag: Vec<FirstOrderLag>,
    rng: ChaCha8Rng,
    effects: Effects,
    dt: f64,
}

impl Twin {
    /// A twin of `cfg`'s robot and scene with `effects`, its noise seeded by `seed`.
    pub fn new(cfg: &Config, effects: Effects, seed: u64) -> Result<Self, SimError> {
        let base = RobotModel::builtin(cfg.robot.model);
        let model = twin_model(&base, &effects);
        let tcfg = twin_config(cfg, &effects);
        let mut params = EpisodeParams::nominal(&tcfg, seed);
        let kp = effects.per_joint(K::ControllerGains, "kp_scale", 1.0);
        let kd = effects.per_joint(K::ControllerGains, "kd_scale", 1.0);
        for j in 0..DOF {
            params.kp[j] *= kp[j];
            params.kd[j] *= kd[j];
        }
        let world = SimWorld::new(&tcfg, &model, params)?;
        let fx = resolve(&effects);
        let dt = cfg.sim.dt();
        let q0 = cfg.sim.home_q;
        Ok(Twin {
            k_drive: drive_gains(cfg.robot.model),
            delay_q: (0..DOF)
                .map(|j| DelayLine::new(fx.delay[j], dt, q0[j]))
                .collect(),
            delay_qd: (0..DOF)
                .map(|j| DelayLine::new(fx.delay[j], dt, 0.0))
                .collect(),
            backlash: (0..DOF)
                .map(|j| Backlash::new(fx.backlash[j], q0[j]))
                .collect(),
            lag: (0..DOF)
                .map(|j| FirstOrderLag::new(fx.lag[j], dt))
                .collect(),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x7475_7769_6e00),
            world,
            fx,
            effects,
            dt,
        })
    }

    pub fn world(&self) -> &SimWorld {
        &self.world
    }
    pub fn effects(&self) -> &Effects {
        &self.effects
    }
    pub fn drive_gains(&self) -> &Joints {
        &self.k_drive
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
        let mut tq = [0.0; DOF];
        let mut tqd = [0.0; DOF];
        for j in 0..DOF {
            let qc = self.delay_q[j].push(cmd.q[j]);
            let qdc = self.delay_qd[j].push(cmd.qd[j]);
            let (ql, engaged) = if self.fx.backlash[j] > 0.0 {
                self.backlash[j].update(qc)
            } else {
                (qc, true)
            };
            tq[j] = ql;
            tqd[j] = if engaged { qdc } else { 0.0 };
        }
        self.world.set_joint_targets(&tq, &tqd);
        let q = *self.world.q();
        let qd = *self.world.qd();
        let tau_prev = *self.world.tau();
        let dry: Joints = std::array::from_fn(|j| {
            let s = self.fx.stribeck[j]
                .map(|(st, sc, v)| stribeck_magnitude(qd[j], st, sc, v))
                .unwrap_or(0.0);
            self.fx.coulomb[j] + s + self.fx.load[j] * tau_prev[j].abs()
        });
        self.world.set_dry_friction(&dry);
        let dist: Joints =
            std::array::from_fn(|j| ripple(q[j], self.fx.ripple[j].0, self.fx.ripple[j].1));
        self.world.set_disturbance(&dist);
        self.world.step();
        let tau = *self.world.tau();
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
        Ok(HardwareState {
            time: self.world.time(),
            q: *self.world.q(),
            qd: *self.world.qd(),
            current,
        })
    }
}
