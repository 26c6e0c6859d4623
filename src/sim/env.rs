//! The policy-rate environment (docs/CONTRACT.md §1): incremental joint-position actions at 30 Hz, each
//! held for 4 physics steps at 120 Hz; and a batch of independent envs stepped in parallel.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use super::actuation::{Actuation, Plant};
use super::contact::BoxContacts;
use super::params::EpisodeParams;
use super::world::SimWorld;
use super::SimError;
use crate::config::Config;
use crate::robot::{Joints, RobotModel, DOF};

/// One physics-rate sample, kept for recording and current mapping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsSample {
    pub time: f64,
    pub target_q: Joints,
    pub target_qd: Joints,
    pub q: Joints,
    pub qd: Joints,
    pub tau: Joints,
    /// The motor current the hardware measures (A): τ^sim / k_drive on the nominal simulator,
    /// the actuation's measurement on a twin.
    pub current: Joints,
}

/// What a policy step returns: the state after its last physics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOut {
    pub time: f64,
    pub q: Joints,
    pub qd: Joints,
    pub tau: Joints,
    pub box_pose: Isometry3<f64>,
    pub box_linvel: Vector3<f64>,
    pub box_angvel: Vector3<f64>,
    pub contacts: BoxContacts,
    /// The action actually executed this step (after delay and clipping).
    pub executed_action: Joints,
}

/// A restorable state of an episode: its parameters, the arm at `q` moving at `qd` with PD
/// target `target_q`, and the box pose and velocity. The state alone does not keep the contact
/// solver's warm start, the pending delayed action or an actuation's internal state; with a
/// [`LeadIn`] restoring replays the episode from an earlier stored state and arrives with all of
/// them as they were. Files written before the velocities were kept load with the arm and the
/// box at rest; files without lead-ins restore cold.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimSnapshot {
    pub params: EpisodeParams,
    pub q: Joints,
    pub target_q: Joints,
    /// Box centre (m) and orientation quaternion `[w, x, y, z]` in the world.
    pub box_position: [f64; 3],
    pub box_quaternion: [f64; 4],
    /// Joint velocities (rad/s); zero in older files.
    #[serde(default)]
    pub qd: Joints,
    /// Box linear (m/s) and angular (rad/s) velocity in the world; zero in older files.
    #[serde(default)]
    pub box_linvel: [f64; 3],
    #[serde(default)]
    pub box_angvel: [f64; 3],
    /// How to reach this state warm; `None` restores it cold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lead_in: Option<LeadIn>,
}

/// The way an environment reached a state since its episode started or it was last restored:
/// where from and the policy actions it stepped since (as `f32`, the policies' own precision).
/// [`Env::restore`] replays them, so a restored world continues exactly as the original did (the
/// contact solver warm, the delayed actions pending), not from a cold start.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeadIn {
    pub from: LeadInStart,
    /// The clipped actions stepped from there, in order.
    pub actions: Vec<[f32; DOF]>,
}

/// Where a [`LeadIn`] starts.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum LeadInStart {
    /// A drawn episode start ([`Env::reset_with`]): its parameters and the arm's start pose,
    /// exactly as given (a stored state keeps the simulator's rounding of them, which a replay
    /// would feel).
    Drawn {
        params: Box<EpisodeParams>,
        q0: Joints,
    },
    /// A stored state without a lead-in of its own, restored cold.
    Stored(Box<SimSnapshot>),
}

/// Longest lead-in an environment records (policy steps); past it, snapshots restore cold.
pub const MAX_LEAD_IN_STEPS: usize = 2000;

/// How far a replayed lead-in may arrive from its stored state (rad for the joints, m for the
/// box) before restoring fails: a replay on the same simulator is exact to the actions' `f32`
/// rounding; a buffer made by another simulator version or configuration is not.
pub const LEAD_IN_TOLERANCE: f64 = 1e-3;

impl SimSnapshot {
    pub fn box_pose(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.box_quaternion;
        let p = self.box_position;
        let q = nalgebra::Quaternion::new(w, x, y, z);
        // A quaternion read from the simulator is unit to its own precision: renormalising it
        // would move the restored box by a rounding step, and a replayed lead-in apart.
        let rotation = if (q.norm() - 1.0).abs() < 1e-6 {
            UnitQuaternion::new_unchecked(q)
        } else {
            UnitQuaternion::from_quaternion(q)
        };
        Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation)
    }
    /// Every number is finite and the quaternion is not degenerate.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::BadSnapshot(m));
        let all: Vec<f64> = self
            .q
            .iter()
            .chain(&self.target_q)
            .chain(&self.box_position)
            .chain(&self.box_quaternion)
            .chain(&self.qd)
            .chain(&self.box_linvel)
            .chain(&self.box_angvel)
            .copied()
            .collect();
        if all.iter().any(|v| !v.is_finite()) {
            return bad("a value is not finite".into());
        }
        let n: f64 = self
            .box_quaternion
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return bad(format!("box quaternion has norm {n}, expected 1"));
        }
        if self.params.box_size.iter().any(|s| !(*s > 0.0)) || !(self.params.box_mass > 0.0) {
            return bad("box size and mass must be positive".into());
        }
        if let Some(l) = &self.lead_in {
            match &l.from {
                LeadInStart::Stored(from) if from.lead_in.is_some() => {
                    return bad("a lead-in's start has a lead-in of its own".into());
                }
                LeadInStart::Stored(from) => from
                    .validate()
                    .map_err(|e| SimError::BadSnapshot(format!("lead-in start: {e}")))?,
                LeadInStart::Drawn { params, q0 } => {
                    if q0.iter().any(|v| !v.is_finite()) {
                        return bad("a lead-in's start pose is not finite".into());
                    }
                    if params.box_size.iter().any(|s| !(*s > 0.0)) || !(params.box_mass > 0.0) {
                        return bad("a lead-in's box size and mass must be positive".into());
                    }
                }
            }
            if l.actions.len() > MAX_LEAD_IN_STEPS {
                return bad(format!(
                    "lead-in of {} steps, at most {MAX_LEAD_IN_STEPS}",
                    l.actions.len()
                ));
            }
            if l.actions.iter().flatten().any(|v| !v.is_finite()) {
                return bad("a lead-in action is not finite".into());
            }
        }
        Ok(())
    }

    /// Whether restoring replays the whole episode since its drawn scene.
    pub fn replays_from_draw(&self) -> bool {
        matches!(
            self.lead_in,
            Some(LeadIn {
                from: LeadInStart::Drawn { .. },
                ..
            })
        )
    }

    /// The same state without its lead-in (restores cold).
    pub fn cold(&self) -> SimSnapshot {
        SimSnapshot {
            lead_in: None,
            ..self.clone()
        }
    }
}

/// A single environment.
pub struct Env {
    cfg: Config,
    model: RobotModel,
    world: SimWorld,
    pending: VecDeque<Joints>,
    last_action: Joints,
    steps: u64,
    physics: Vec<PhysicsSample>,
    actuation: Option<Box<dyn Actuation>>,
    k_drive: Joints,
    /// Since the episode started or was restored: where from and the actions stepped (`None`
    /// past [`MAX_LEAD_IN_STEPS`]).
    lead: Option<LeadIn>,
}

impl Env {
    pub fn new(cfg: &Config, seed: u64) -> Result<Self, SimError> {
        let model = RobotModel::builtin(cfg.robot.model);
        let params = EpisodeParams::draw(cfg, seed);
        Self::with_params(cfg, &model, params)
    }

    /// An env with explicit episode parameters (tests, replay of a recorded episode).
    pub fn with_params(
        cfg: &Config,
        model: &RobotModel,
        params: EpisodeParams,
    ) -> Result<Self, SimError> {
        Self::build(cfg, model, params, None)
    }

    /// An env of `plant` (the nominal simulator or a twin) with these episode parameters.
    pub fn with_plant(plant: &Plant, params: EpisodeParams) -> Result<Self, SimError> {
        let act = plant.actuation.as_ref().map(|make| make());
        Self::build(&plant.cfg, &plant.model, params, act)
    }

    fn build(
        cfg: &Config,
        model: &RobotModel,
        mut params: EpisodeParams,
        mut actuation: Option<Box<dyn Actuation>>,
    ) -> Result<Self, SimError> {
        let q0 = cfg.sim.home_q;
        let lead = Some(LeadIn {
            from: LeadInStart::Drawn {
                params: Box::new(params.clone()),
                q0,
            },
            actions: vec![],
        });
        if let Some(a) = actuation.as_mut() {
            a.start(&mut params, &q0);
        }
        let world = SimWorld::new_at(cfg, model, params, &q0)?;
        let decimation = cfg.sim.decimation();
        Ok(Env {
            cfg: cfg.clone(),
            model: model.clone(),
            world,
            pending: VecDeque::new(),
            last_action: [0.0; DOF],
            steps: 0,
            physics: Vec::with_capacity(decimation),
            actuation,
            k_drive: crate::actuator::drive_gains(cfg.robot.model),
            lead,
        })
    }

    /// Whether actuator effects run between the command and the engine (a twin).
    pub fn is_actuated(&self) -> bool {
        self.actuation.is_some()
    }

    /// Start a new episode: parameters drawn from `seed`, scene rebuilt (cheaper than cloning).
    pub fn reset(&mut self, seed: u64) -> Result<(), SimError> {
        let params = EpisodeParams::draw(&self.cfg, seed);
        let q0 = self.cfg.sim.home_q;
        self.reset_with(params, &q0)
    }

    /// Start an episode from a stored state (same parameters, arm and box where they were).
    /// With a lead-in, the state it starts from is restored and its actions replayed; the
    /// arrival must match the stored state within [`LEAD_IN_TOLERANCE`].
    pub fn restore(&mut self, snap: &SimSnapshot) -> Result<(), SimError> {
        snap.validate()?;
        let Some(l) = &snap.lead_in else {
            self.restore_cold(snap)?;
            return Ok(());
        };
        match &l.from {
            LeadInStart::Drawn { params, q0 } => self.reset_with((**params).clone(), q0)?,
            LeadInStart::Stored(from) => self.restore_cold(from)?,
        }
        for a in &l.actions {
            self.step(&a.map(f64::from))?;
        }
        let q = self.world.q();
        let dq = (0..DOF)
            .map(|j| (q[j] - snap.q[j]).abs())
            .fold(0.0, f64::max);
        let dx =
            (self.world.box_pose().translation.vector - Vector3::from(snap.box_position)).norm();
        if dq > LEAD_IN_TOLERANCE || dx > LEAD_IN_TOLERANCE {
            return Err(SimError::LeadInDiverged {
                steps: l.actions.len(),
                joint_rad: dq,
                box_m: dx,
            });
        }
        Ok(())
    }

    fn restore_cold(&mut self, snap: &SimSnapshot) -> Result<(), SimError> {
        self.reset_with(snap.params.clone(), &snap.q)?;
        self.world.set_joint_targets(&snap.target_q, &[0.0; DOF]);
        self.world.set_box_pose(&snap.box_pose());
        self.world.set_velocities(
            &snap.qd,
            &Vector3::from(snap.box_linvel),
            &Vector3::from(snap.box_angvel),
        );
        self.lead = Some(LeadIn {
            from: LeadInStart::Stored(Box::new(snap.cold())),
            actions: vec![],
        });
        Ok(())
    }

    /// Start an episode with these parameters and the arm at rest at `q0`.
    pub fn reset_with(&mut self, mut params: EpisodeParams, q0: &Joints) -> Result<(), SimError> {
        self.lead = Some(LeadIn {
            from: LeadInStart::Drawn {
                params: Box::new(params.clone()),
                q0: *q0,
            },
            actions: vec![],
        });
        if let Some(a) = self.actuation.as_mut() {
            a.start(&mut params, q0);
        }
        self.world = SimWorld::new_at(&self.cfg, &self.model, params.clone(), q0)?;
        self.pending.clear();
        self.last_action = [0.0; DOF];
        self.steps = 0;
        self.physics.clear();
        Ok(())
    }

    /// The current state as a restorable snapshot.
    pub fn snapshot(&self) -> SimSnapshot {
        let p = self.world.box_pose();
        let c = p.rotation.coords;
        let (lin, ang) = self.world.box_velocity();
        SimSnapshot {
            params: self.world.params().clone(),
            q: *self.world.q(),
            target_q: *self.world.target_q(),
            box_position: p.translation.vector.into(),
            box_quaternion: [c[3], c[0], c[1], c[2]],
            qd: *self.world.qd(),
            box_linvel: lin.into(),
            box_angvel: ang.into(),
            lead_in: self.lead.clone(),
        }
    }

    /// One policy step: validate and clip the action, apply the episode's action delay, move the
    /// joint targets by `s·a` (interpolated over the physics steps, with the matching velocity
    /// feed-forward) and advance `decimation` physics steps.
    pub fn step(&mut self, action: &Joints) -> Result<StepOut, SimError> {
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            return Err(SimError::BadAction {
                index: i,
                value: action[i],
            });
        }
        let clip = self.cfg.sim.action_clip;
        let a: Joints = action.map(|v| v.clamp(-clip, clip));
        if let Some(l) = self.lead.as_mut() {
            if l.actions.len() < MAX_LEAD_IN_STEPS {
                l.actions.push(a.map(|v| v as f32));
            } else {
                self.lead = None;
            }
        }
        self.pending.push_back(a);
        let delay = self.world.params().action_delay;
        let exec = if self.pending.len() > delay {
            self.pending.pop_front().unwrap()
        } else {
            [0.0; DOF]
        };
        let s = self.cfg.sim.action_scale;
        let n = self.cfg.sim.decimation();
        let t_policy = 1.0 / self.cfg.sim.policy_hz;
        let start = *self.world.target_q();
        let qd_ff: Joints = std::array::from_fn(|i| s * exec[i] / t_policy);
        self.physics.clear();
        for k in 1..=n {
            let frac = k as f64 / n as f64;
            let tq: Joints = std::array::from_fn(|i| start[i] + frac * s * exec[i]);
            let current = match self.actuation.as_mut() {
                Some(act) => {
                    act.drive(&mut self.world, &tq, &qd_ff);
                    self.world.step();
                    act.measure(&self.world)
                }
                None => {
                    self.world.set_joint_targets(&tq, &qd_ff);
                    self.world.step();
                    let tau = self.world.tau();
                    std::array::from_fn(|j| tau[j] / self.k_drive[j])
                }
            };
            let (target_q, target_qd) = if self.actuation.is_some() {
                // The command as sent, not the link-side target the effects made of it.
                let lim = &self.model.joints;
                let tq: Joints =
                    std::array::from_fn(|j| tq[j].clamp(lim[j].limits.lower, lim[j].limits.upper));
                (tq, qd_ff)
            } else {
                (*self.world.target_q(), *self.world.target_qd())
            };
            self.physics.push(PhysicsSample {
                time: self.world.time(),
                target_q,
                target_qd,
                q: *self.world.q(),
                qd: *self.world.qd(),
                tau: *self.world.tau(),
                current,
            });
        }
        self.last_action = exec;
        self.steps += 1;
        Ok(self.out())
    }

    fn out(&self) -> StepOut {
        let (lv, av) = self.world.box_velocity();
        StepOut {
            time: self.world.time(),
            q: *self.world.q(),
            qd: *self.world.qd(),
            tau: *self.world.tau(),
            box_pose: self.world.box_pose(),
            box_linvel: lv,
            box_angvel: av,
            contacts: *self.world.contacts(),
            executed_action: self.last_action,
        }
    }

    /// The current state without stepping.
    pub fn state(&self) -> StepOut {
        self.out()
    }

    /// The physics-rate samples of the last policy step.
    pub fn physics_samples(&self) -> &[PhysicsSample] {
        &self.physics
    }
    pub fn world(&self) -> &SimWorld {
        &self.world
    }
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    pub fn steps(&self) -> u64 {
        self.steps
    }
}

/// N independent envs stepped in parallel. Each env is its own world with its own seed, so a
/// batch is bit-identical whatever the thread count.
pub struct BatchEnv {
    envs: Vec<Env>,
    pool: rayon::ThreadPool,
}

impl BatchEnv {
    /// `threads` = 0 uses rayon's default (all cores).
    pub fn new(cfg: &Config, seeds: &[u64], threads: usize) -> Result<Self, SimError> {
        Self::with_plant(&Plant::nominal(cfg), seeds, threads)
    }

    /// A batch of `plant`'s environments (the nominal simulator or a twin).
    pub fn with_plant(plant: &Plant, seeds: &[u64], threads: usize) -> Result<Self, SimError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let cfg = &plant.cfg;
        let envs = pool.install(|| {
            seeds
                .par_iter()
                .map(|s| Env::with_plant(plant, EpisodeParams::draw(cfg, *s)))
                .collect::<Result<Vec<_>, _>>()
        })?;
        Ok(BatchEnv { envs, pool })
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    pub fn step(&mut self, actions: &[Joints]) -> Result<Vec<StepOut>, SimError> {
        if actions.len() != self.envs.len() {
            return Err(SimError::BatchSize {
                envs: self.envs.len(),
                actions: actions.len(),
            });
        }
        let envs = &mut self.envs;
        if self.pool.current_num_threads() == 1 {
            // On the calling thread: a one-thread pool only adds a hand-off and a wake-up per
            // batch step (~5 % of a 16-env step in `calm bench sim --threads 1`).
            return envs
                .iter_mut()
                .zip(actions)
                .map(|(e, a)| e.step(a))
                .collect();
        }
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(actions.par_iter())
                .map(|(e, a)| e.step(a))
                .collect()
        })
    }

    pub fn reset(&mut self, index: usize, seed: u64) -> Result<(), SimError> {
        self.envs[index].reset(seed)
    }

    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
    pub fn envs_mut(&mut self) -> &mut [Env] {
        &mut self.envs
    }
}
