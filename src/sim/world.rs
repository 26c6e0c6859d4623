//! The rapier world: the arm as a multibody built from the robot model, a fixed table and a
//! dynamic box; joint PD position control at the physics rate; state and contact readouts.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::contact::{BoxContacts, ContactForce, Region};
use super::convert::*;
use super::params::EpisodeParams;
use super::SimError;
use crate::config::Config;
use crate::robot::{Joints, RobotModel, Shape, DOF};

/// Collision groups: every contact pair in the scene is one of these.
const G_ARM: Group = Group::GROUP_1;
const G_BASE: Group = Group::GROUP_2;
const G_TABLE: Group = Group::GROUP_3;
const G_BOX: Group = Group::GROUP_4;

/// One simulated scene.
pub struct SimWorld {
    pub(crate) world: PhysicsWorld,
    model: RobotModel,
    /// Rigid bodies 0 (base) ..= 6 (wrist 3).
    bodies: [RigidBodyHandle; DOF + 1],
    joints: [MultibodyJointHandle; DOF],
    box_body: RigidBodyHandle,
    box_collider: ColliderHandle,
    table_collider: ColliderHandle,
    /// Every arm collider with the region it belongs to.
    arm_colliders: Vec<(ColliderHandle, Region)>,
    mount: Isometry3<f64>,
    params: EpisodeParams,
    tau_max: [f64; DOF],
    limits: [(f64, f64); DOF],
    target_q: Joints,
    target_qd: Joints,
    q: Joints,
    qd: Joints,
    tau: Joints,
    pd_updates: usize,
    solver_iterations: usize,
    dt: f64,
    time: f64,
    contacts: BoxContacts,
    /// Joint-side torque not produced by the drive (twin effects such as ripple), N·m.
    disturbance: Joints,
    /// Torque the drive adds to its PD law (a model-based feed-forward), N·m; part of τ^sim.
    feedforward: Joints,
    /// The rotor inertia and passive damping of each joint (the configuration's).
    armature: Joints,
    passive_damping: Joints,
}

/// The engine with gravity, the rapier step (dt / pd_updates), solver and PGS iterations and
/// friction model of the configuration.
fn physics_world(cfg: &Config) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    let ip = &mut world.integration_parameters;
    ip.dt = (cfg.sim.dt() / cfg.sim.pd_updates as f64) as f32;
    ip.num_solver_iterations = cfg.sim.solver_iterations;
    ip.num_internal_pgs_iterations = cfg.sim.pgs_iterations;
    // No automatic CCD: it only acts on a body that moves over half its thinnest extent in one
    // step (the box at > 8 m/s, a link tip at > 5 m/s at 120 Hz), which this scene never
    // reaches, and its per-body check runs on every step otherwise.
    ip.max_ccd_substeps = 0;
    ip.friction_model = match cfg.sim.friction_model.as_str() {
        "coulomb" => FrictionModel::Coulomb,
        _ => FrictionModel::Simplified,
    };
    world
}

/// The robot base in the world (`robot.mount_xyz`, `robot.mount_rpy`).
pub fn mount_pose(cfg: &Config) -> Isometry3<f64> {
    let [x, y, z] = cfg.robot.mount_xyz;
    let [r, p, yaw] = cfg.robot.mount_rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

/// Bodies 0 (base, fixed) ..= 6, dynamic with the model's mass properties, posed at `q0`.
fn add_arm_bodies(
    world: &mut PhysicsWorld,
    model: &RobotModel,
    mount: &Isometry3<f64>,
    q0: &Joints,
) -> [RigidBodyHandle; DOF + 1] {
    let poses = model.body_poses(q0);
    let mut bodies = [RigidBodyHandle::invalid(); DOF + 1];
    for b in 0..=DOF {
        let pose = iso_to_rapier(&(mount * poses[b]));
        let rb = if b == 0 {
            RigidBodyBuilder::fixed().pose(pose)
        } else {
            let inr = &model.inertials[b - 1];
            let m3 = nalgebra_to_mat3(&inr.inertia);
            RigidBodyBuilder::dynamic()
                .pose(pose)
                .additional_mass_properties(MassProperties::with_inertia_matrix(
                    vec_to_rapier(&inr.com),
                    inr.mass as f32,
                    m3,
                ))
                .can_sleep(false)
        };
        bodies[b] = world.bodies.insert(rb.build());
    }
    bodies
}

/// The arm's colliders, massless (mass comes from the URDF inertials), each with its region.
fn add_arm_colliders(
    world: &mut PhysicsWorld,
    model: &RobotModel,
    bodies: &[RigidBodyHandle; DOF + 1],
    params: &EpisodeParams,
) -> Vec<(ColliderHandle, Region)> {
    let mut arm_colliders = Vec::new();
    for (b, c) in &model.colliders {
        let region = Region::of_link(&c.link, *b);
        let groups = if *b == 0 {
            InteractionGroups::new(G_BASE, G_BOX, InteractionTestMode::And)
        } else {
            InteractionGroups::new(G_ARM, G_BOX | G_TABLE, InteractionTestMode::And)
        };
        let col = shape_collider(&c.shape)
            .position(iso_to_rapier(&(c.origin * shape_frame(&c.shape))))
            .density(0.0)
            .friction(params.box_link_friction as f32)
            .collision_groups(groups)
            .build();
        let h = world
            .colliders
            .insert_with_parent(col, bodies[*b], &mut world.bodies);
        arm_colliders.push((h, region));
    }
    arm_colliders
}

/// The six revolute multibody joints (rapier's turn about local X, mapped onto the URDF axis),
/// with armature, implicit PD damping, and the generalized coordinates set to `q0`.
fn add_arm_joints(
    world: &mut PhysicsWorld,
    model: &RobotModel,
    bodies: &[RigidBodyHandle; DOF + 1],
    cfg: &Config,
    params: &EpisodeParams,
    q0: &Joints,
) -> Result<[MultibodyJointHandle; DOF], SimError> {
    let mut joints = [MultibodyJointHandle::invalid(); DOF];
    for i in 0..DOF {
        let j = &model.joints[i];
        let x_to_axis =
            UnitQuaternion::rotation_between(&Vector3::x(), &j.axis).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
            });
        let frame2 = Isometry3::from_parts(Translation3::identity(), x_to_axis);
        let frame1 = j.origin * frame2;
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(iso_to_rapier(&frame1))
            .local_frame2(iso_to_rapier(&frame2))
            .contacts_enabled(false)
            .build();
        joints[i] = world
            .multibody_joints
            .insert(bodies[i], bodies[i + 1], joint, true)
            .ok_or_else(|| SimError::Build(format!("rapier refused joint {}", j.name)))?;
    }
    let (mb, _) = world
        .multibody_joints
        .get_mut(joints[0])
        .ok_or_else(|| SimError::Build("no multibody".into()))?;
    mb.set_self_contacts_enabled(false);
    // The first forward kinematics drops the fixed root's 6 dofs: set per-dof data after.
    mb.forward_kinematics(&world.bodies, false);
    if mb.ndofs() != DOF {
        return Err(SimError::Build(format!(
            "multibody has {} dofs, expected {DOF}",
            mb.ndofs()
        )));
    }
    for (k, v) in mb.armature_mut().iter_mut().enumerate() {
        *v = cfg.sim.armature[k] as f32;
    }
    // The PD's velocity term is integrated implicitly as joint damping (an explicit kd at
    // 120 Hz is unstable at UR gains); passive joint damping adds to it.
    for (k, v) in mb.damping_mut().iter_mut().enumerate() {
        *v = (params.kd[k] + cfg.sim.joint_damping[k]) as f32;
    }
    // Set the generalized coordinates to the start pose.
    let disp: Vec<f32> = q0.iter().map(|v| *v as f32).collect();
    mb.apply_displacements(&disp);
    mb.forward_kinematics(&world.bodies, false);
    mb.update_rigid_bodies(&mut world.bodies, true);
    Ok(joints)
}

/// The table's collider and the frame of its top (centre and tilt), which the box rests on.
struct Table {
    collider: ColliderHandle,
    top_centre: Vector3<f64>,
    tilt: UnitQuaternion<f64>,
}

/// The table slab's centre in the world: its top at world z = 0, tilted about x through the top
/// centre (`scene.table_center_xy`, `scene.table_tilt`, `scene.table_size`).
pub fn table_pose(cfg: &Config) -> Isometry3<f64> {
    let s = &cfg.scene;
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), s.table_tilt);
    let top_centre = Vector3::new(s.table_center_xy[0], s.table_center_xy[1], 0.0);
    Isometry3::from_parts(Translation3::from(top_centre), tilt)
        * Isometry3::translation(0.0, 0.0, -s.table_size[2] / 2.0)
}

/// A fixed slab whose top is at world z = 0 (tilted about x through the top centre).
fn add_table(world: &mut PhysicsWorld, cfg: &Config, params: &EpisodeParams) -> Table {
    let s = &cfg.scene;
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), s.table_tilt);
    let top_centre = Vector3::new(s.table_center_xy[0], s.table_center_xy[1], 0.0);
    let table_pose = table_pose(cfg);
    let table_body = world.bodies.insert(
        RigidBodyBuilder::fixed()
            .pose(iso_to_rapier(&table_pose))
            .build(),
    );
    let table_col = ColliderBuilder::cuboid(
        (s.table_size[0] / 2.0) as f32,
        (s.table_size[1] / 2.0) as f32,
        (s.table_size[2] / 2.0) as f32,
    )
    .friction(params.box_table_friction as f32)
    .collision_groups(InteractionGroups::new(
        G_TABLE,
        G_BOX | G_ARM,
        InteractionTestMode::And,
    ))
    .build();
    let collider = world
        .colliders
        .insert_with_parent(table_col, table_body, &mut world.bodies);
    Table {
        collider,
        top_centre,
        tilt,
    }
}

/// The box, resting on the table top at its start pose.
fn add_box(
    world: &mut PhysicsWorld,
    cfg: &Config,
    params: &EpisodeParams,
    table: &Table,
) -> (RigidBodyHandle, ColliderHandle) {
    let [bx, by, bz] = params.box_size;
    let c = table.top_centre;
    let on_top = Isometry3::from_parts(Translation3::from(c), table.tilt)
        * Isometry3::from_parts(
            Translation3::new(
                params.box_xy[0] - c.x,
                params.box_xy[1] - c.y,
                bz / 2.0 + 1e-4,
            ),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), params.box_yaw),
        );
    let box_body = world.bodies.insert(
        RigidBodyBuilder::dynamic()
            .pose(iso_to_rapier(&on_top))
            .can_sleep(cfg.sim.sleeping)
            .build(),
    );
    let box_col = ColliderBuilder::cuboid((bx / 2.0) as f32, (by / 2.0) as f32, (bz / 2.0) as f32)
        .mass(params.box_mass as f32)
        // Friction of a pair = box (1.0) × the other collider's coefficient.
        .friction(1.0)
        .friction_combine_rule(CoefficientCombineRule::Multiply)
        .collision_groups(InteractionGroups::new(
            G_BOX,
            G_ARM | G_BASE | G_TABLE,
            InteractionTestMode::And,
        ))
        .build();
    let box_collider = world
        .colliders
        .insert_with_parent(box_col, box_body, &mut world.bodies);
    (box_body, box_collider)
}

impl SimWorld {
    /// Build the scene for one episode at the configured home pose.
    pub fn new(cfg: &Config, model: &RobotModel, params: EpisodeParams) -> Result<Self, SimError> {
        Self::new_at(cfg, model, params, &cfg.sim.home_q)
    }

    /// Build the scene with the arm at rest at `q0` (PD target `q0`). The steps, in the order
    /// the engine's handles depend on: the engine and its integration parameters, the arm's
    /// bodies, colliders and multibody joints, the table, the box.
    pub fn new_at(
        cfg: &Config,
        model: &RobotModel,
        params: EpisodeParams,
        q0: &Joints,
    ) -> Result<Self, SimError> {
        if let Some(i) = q0.iter().position(|v| !v.is_finite()) {
            return Err(SimError::Build(format!("start joint {i} is not finite")));
        }
        let mut world = physics_world(cfg);
        let mount = mount_pose(cfg);
        let q0 = *q0;
        let bodies = add_arm_bodies(&mut world, model, &mount, &q0);
        let arm_colliders = add_arm_colliders(&mut world, model, &bodies, &params);
        let joints = add_arm_joints(&mut world, model, &bodies, cfg, &params, &q0)?;
        let table = add_table(&mut world, cfg, &params);
        let (box_body, box_collider) = add_box(&mut world, cfg, &params, &table);
        let limits =
            std::array::from_fn(|i| (model.joints[i].limits.lower, model.joints[i].limits.upper));
        let mut w = SimWorld {
            world,
            model: model.clone(),
            bodies,
            joints,
            box_body,
            box_collider,
            table_collider: table.collider,
            arm_colliders,
            mount,
            params,
            tau_max: cfg.sim.torque_limit,
            limits,
            target_q: q0,
            target_qd: [0.0; DOF],
            q: q0,
            qd: [0.0; DOF],
            tau: [0.0; DOF],
            pd_updates: cfg.sim.pd_updates,
            solver_iterations: cfg.sim.solver_iterations,
            dt: cfg.sim.dt(),
            time: 0.0,
            contacts: BoxContacts::default(),
            disturbance: [0.0; DOF],
            feedforward: [0.0; DOF],
            armature: cfg.sim.armature,
            passive_damping: cfg.sim.joint_damping,
        };
        w.read_joint_state();
        w.tau = w.pd_torque();
        Ok(w)
    }

    /// Set the PD targets (position clamped to the joint limits, velocity feed-forward).
    pub fn set_joint_targets(&mut self, q: &Joints, qd: &Joints) {
        for i in 0..DOF {
            self.target_q[i] = q[i].clamp(self.limits[i].0, self.limits[i].1);
            self.target_qd[i] = qd[i];
        }
    }

    /// Place the box (at rest) at `pose` in the world: restoring a stored state.
    pub fn set_box_pose(&mut self, pose: &Isometry3<f64>) {
        let b = &mut self.world.bodies[self.box_body];
        b.set_position(iso_to_rapier(pose), true);
        b.set_linvel(Vector::new(0.0, 0.0, 0.0), true);
        b.set_angvel(Vector::new(0.0, 0.0, 0.0), true);
        b.wake_up(true);
    }

    /// Set the arm's joint velocities (rad/s) and the box's linear and angular velocity (world
    /// frame): restoring a stored state that was moving.
    pub fn set_velocities(&mut self, qd: &Joints, box_lin: &Vector3<f64>, box_ang: &Vector3<f64>) {
        let ids = self.link_ids();
        if let Some((mb, _)) = self.world.multibody_joints.get_mut(self.joints[0]) {
            // A link's generalized-velocity index is the degrees of freedom of the links before
            // it (links are stored parent first).
            let offsets: Vec<usize> = mb
                .links()
                .scan(0, |n, l| {
                    let at = *n;
                    *n += l.joint.ndofs();
                    Some(at)
                })
                .collect();
            let mut v = mb.generalized_velocity_mut();
            for (i, id) in ids.iter().enumerate() {
                if let Some(&at) = id.and_then(|id| offsets.get(id)) {
                    v[at] = qd[i] as Real;
                }
            }
        }
        let b = &mut self.world.bodies[self.box_body];
        b.set_linvel(vec_to_rapier(box_lin), true);
        b.set_angvel(vec_to_rapier(box_ang), true);
        self.read_joint_state();
    }

    /// Dry (Coulomb-type) joint friction, N·m per joint: the largest torque friction may exert,
    /// solved by the engine as a constraint (exact stick and slip). The nominal simulator has
    /// none; the twin sets it every step.
    pub fn set_dry_friction(&mut self, torque: &Joints) {
        if let Some((mb, _)) = self.world.multibody_joints.get_mut(self.joints[0]) {
            for (k, v) in mb.frictions_mut().iter_mut().enumerate() {
                *v = torque[k].max(0.0) as f32;
            }
        }
    }

    /// A joint torque added to the drive's (not part of τ^sim), held until changed.
    pub fn set_disturbance(&mut self, torque: &Joints) {
        self.disturbance = *torque;
    }

    /// A torque the drive adds to its PD law, held until changed (zero by default): a
    /// model-based feed-forward. Unlike a disturbance it is the drive's own torque, so it is
    /// part of τ^sim, and it saturates with the PD at the torque limit.
    pub fn set_feedforward(&mut self, torque: &Joints) {
        self.feedforward = *torque;
    }

    /// Advance one physics step (1/120 s with the contract's rates) as `pd_updates` rapier
    /// steps. The PD law `clamp(kp(q* − q) + kd(q̇* − q̇), ±τmax)` is split so that it stays
    /// stable at UR gains: its damping `−kd·q̇` is integrated implicitly by the engine (joint
    /// damping), and the rest is applied as a joint torque from the step's start state,
    /// `drive = clamp(kp(q* − q) + kd(q̇* − q̇), ±τmax) + kd·q̇`. The torque applied over the
    /// step is then `drive − kd·q̇_end` (the saturated PD up to `kd·Δq̇`), and τ^sim is its mean
    /// over the step, `drive − kd·(q_end − q_start)/h`: exactly the damping impulse divided by
    /// the step length.
    pub fn step(&mut self) {
        let h = self.dt / self.pd_updates as f64;
        let mut tau_sum = [0.0; DOF];
        for _ in 0..self.pd_updates {
            let q_start = self.q;
            let drive = self.drive_torque();
            let applied: Joints = std::array::from_fn(|i| drive[i] + self.disturbance[i]);
            self.apply_joint_torques(&applied);
            self.world.step();
            self.read_joint_state();
            for i in 0..DOF {
                tau_sum[i] += drive[i] - self.params.kd[i] * (self.q[i] - q_start[i]) / h;
            }
        }
        self.tau = tau_sum.map(|t| t / self.pd_updates as f64);
        self.time += self.dt;
        self.contacts = self.read_contacts();
    }

    /// Saturated PD law (plus the feed-forward torque) at the current state.
    fn pd_torque(&self) -> Joints {
        std::array::from_fn(|i| {
            let raw = self.params.kp[i] * (self.target_q[i] - self.q[i])
                + self.params.kd[i] * (self.target_qd[i] - self.qd[i])
                + self.feedforward[i];
            raw.clamp(-self.tau_max[i], self.tau_max[i])
        })
    }

    /// The explicit joint torque: the saturated PD plus the part the implicit damping removes.
    fn drive_torque(&self) -> Joints {
        let pd = self.pd_torque();
        std::array::from_fn(|i| pd[i] + self.params.kd[i] * self.qd[i])
    }

    /// Joint torque τ_i acts on body i+1 about the joint axis, and its reaction on body i.
    fn apply_joint_torques(&mut self, tau: &Joints) {
        for b in 0..=DOF {
            if let Some(rb) = self.world.bodies.get_mut(self.bodies[b]) {
                rb.reset_torques(false);
            }
        }
        for i in 0..DOF {
            let child = self.bodies[i + 1];
            let rot = *self.world.bodies[child].rotation();
            let axis = rot * vec_to_rapier(&self.model.joints[i].axis.into_inner());
            let t = axis * tau[i] as f32;
            self.world.bodies[child].add_torque(t, true);
            if i > 0 {
                self.world.bodies[self.bodies[i]].add_torque(-t, true);
            }
        }
    }

    /// Each joint's link index in the arm's multibody.
    fn link_ids(&self) -> [Option<usize>; DOF] {
        std::array::from_fn(|i| {
            self.world
                .multibody_joints
                .get(self.joints[i])
                .map(|(_, id)| id)
        })
    }

    fn read_joint_state(&mut self) {
        let ids = self.link_ids();
        let Some((mb, _)) = self.world.multibody_joints.get(self.joints[0]) else {
            return;
        };
        for (i, id) in ids.iter().enumerate() {
            if let Some(link) = mb.link(id.unwrap_or(0)) {
                self.q[i] = link.joint.coords()[3] as f64;
                self.qd[i] = mb.joint_velocity(link)[0] as f64;
            }
        }
    }

    fn read_contacts(&self) -> BoxContacts {
        let box_pose = self.box_pose();
        let inv_rot = box_pose.rotation.inverse();
        // Impulses are those of the last rapier step (dt / pd_updates).
        let dt = self.dt / self.pd_updates as f64;
        let sub_dt = dt / self.solver_iterations as f64;
        let np = &self.world.narrow_phase;
        let mut out = BoxContacts::default();
        let read = |other: ColliderHandle| -> Option<ContactForce> {
            let pair = np.contact_pair(other, self.box_collider)?;
            let box_is_2 = pair.collider2 == self.box_collider;
            let sign = if box_is_2 { 1.0 } else { -1.0 };
            let mut f = ContactForce::default();
            for m in pair.solver_manifolds() {
                if m.data.solver_contacts.is_empty() {
                    continue;
                }
                let n = vec_from_rapier(m.data.normal);
                let mut fric = Vector3::zeros();
                for sc in &m.data.solver_contacts {
                    let idx = (sc.contact_id[0] & 0x7fff_ffff) as usize;
                    let Some(pt) = m.points.get(idx) else {
                        continue;
                    };
                    // Speculative contacts (within the prediction distance, no impulse) carry no
                    // force and do not count as touching.
                    if pt.data.impulse <= 0.0 {
                        continue;
                    }
                    f.normal += n * (pt.data.impulse as f64 / dt) * sign;
                    fric -= vec_from_rapier(pt.data.warmstart_tangent_world) / sub_dt * sign;
                    f.points += 1;
                }
                f.friction += fric;
            }
            (f.points > 0).then(|| ContactForce {
                normal: inv_rot * f.normal,
                friction: inv_rot * f.friction,
                points: f.points,
            })
        };
        for (h, region) in &self.arm_colliders {
            if let Some(f) = read(*h) {
                out.add(*region, &f);
            }
        }
        if let Some(f) = read(self.table_collider) {
            out.table = f;
        }
        // Robot–table contact (unintended) from the narrow phase, arm colliders only.
        out.robot_table = self.arm_colliders.iter().any(|(h, r)| {
            *r != Region::Base
                && np
                    .contact_pair(*h, self.table_collider)
                    .map(|p| p.has_any_active_contact())
                    .unwrap_or(false)
        });
        out
    }

    pub fn q(&self) -> &Joints {
        &self.q
    }
    pub fn qd(&self) -> &Joints {
        &self.qd
    }
    /// PD effort τ^sim of the last physics step (N·m).
    pub fn tau(&self) -> &Joints {
        &self.tau
    }
    pub fn target_q(&self) -> &Joints {
        &self.target_q
    }
    pub fn target_qd(&self) -> &Joints {
        &self.target_qd
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn params(&self) -> &EpisodeParams {
        &self.params
    }
    pub fn model(&self) -> &RobotModel {
        &self.model
    }
    /// Rotor inertia per joint (kg·m²), as the engine runs it.
    pub fn armature(&self) -> &Joints {
        &self.armature
    }
    /// Passive joint damping per joint (N·m·s/rad), besides the PD's.
    pub fn passive_damping(&self) -> &Joints {
        &self.passive_damping
    }
    /// Robot base pose in the world.
    pub fn mount(&self) -> &Isometry3<f64> {
        &self.mount
    }
    /// Contacts on the box measured in the last physics step.
    pub fn contacts(&self) -> &BoxContacts {
        &self.contacts
    }
    pub fn box_pose(&self) -> Isometry3<f64> {
        iso_from_rapier(self.world.bodies[self.box_body].position())
    }
    /// Box linear and angular velocity in the world frame.
    pub fn box_velocity(&self) -> (Vector3<f64>, Vector3<f64>) {
        let b = &self.world.bodies[self.box_body];
        (vec_from_rapier(b.linvel()), vec_from_rapier(b.angvel()))
    }
    /// Height of the box's lowest corner above the table top (m; the world's z = 0).
    pub fn box_clearance(&self) -> f64 {
        let p = self.box_pose();
        let s = self.params().box_size;
        let mut low = f64::INFINITY;
        for sx in [-0.5, 0.5] {
            for sy in [-0.5, 0.5] {
                for sz in [-0.5, 0.5] {
                    let corner = nalgebra::Point3::new(sx * s[0], sy * s[1], sz * s[2]);
                    low = low.min(p.transform_point(&corner).z);
                }
            }
        }
        low
    }
    /// World poses of bodies 0..=6 as the physics engine holds them.
    pub fn link_poses(&self) -> [Isometry3<f64>; DOF + 1] {
        std::array::from_fn(|b| iso_from_rapier(self.world.bodies[self.bodies[b]].position()))
    }
    /// Arm collision shapes with their world poses (for visualisation).
    pub fn arm_shapes(&self) -> Vec<(String, Shape, Isometry3<f64>)> {
        let poses = self.link_poses();
        self.model
            .colliders
            .iter()
            .map(|(b, c)| (c.name.clone(), c.shape, poses[*b] * c.origin))
            .collect()
    }
    /// Table pose (centre of the slab) and half extents.
    pub fn table(&self) -> (Isometry3<f64>, Vector3<f64>) {
        let c = &self.world.colliders[self.table_collider];
        let he = c
            .shape()
            .as_cuboid()
            .map(|cb| vec_from_rapier(cb.half_extents))
            .unwrap_or_default();
        (iso_from_rapier(c.position()), he)
    }
}

/// URDF cylinders and capsules run along z; rapier's along y.
fn shape_frame(shape: &Shape) -> Isometry3<f64> {
    match shape {
        Shape::Cylinder { .. } | Shape::Capsule { .. } => Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        ),
        _ => Isometry3::identity(),
    }
}

fn shape_collider(shape: &Shape) -> ColliderBuilder {
    match *shape {
        Shape::Box { size } => ColliderBuilder::cuboid(
            (size[0] / 2.0) as f32,
            (size[1] / 2.0) as f32,
            (size[2] / 2.0) as f32,
        ),
        Shape::Cylinder { radius, length } => {
            ColliderBuilder::cylinder((length / 2.0) as f32, radius as f32)
        }
        Shape::Capsule { radius, length } => {
            ColliderBuilder::capsule_y((length / 2.0) as f32, radius as f32)
        }
        Shape::Sphere { radius } => ColliderBuilder::ball(radius as f32),
    }
}

fn nalgebra_to_mat3(m: &nalgebra::Matrix3<f64>) -> rapier3d::math::Matrix {
    rapier3d::math::Matrix::from_cols(
        Vector::new(m[(0, 0)] as f32, m[(1, 0)] as f32, m[(2, 0)] as f32),
        Vector::new(m[(0, 1)] as f32, m[(1, 1)] as f32, m[(2, 1)] as f32),
        Vector::new(m[(0, 2)] as f32, m[(1, 2)] as f32, m[(2, 2)] as f32),
    )
}
