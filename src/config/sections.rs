//! The sections of a run configuration and their validation.

use serde::{Deserialize, Serialize};

use super::check::{self, V};
use crate::robot::ModelName;

/// A full run configuration (one profile).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Free-form profile name, reported in outputs.
    pub profile: String,
    pub robot: RobotSection,
    pub sim: SimSection,
    pub scene: SceneSection,
    pub randomization: RandomizationSection,
    pub collect: CollectSection,
    pub mapper: MapperSection,
    pub ppo: PpoSection,
    pub task: TaskSection,
    pub teacher: TeacherSection,
    pub router: RouterSection,
    pub demos: DemosSection,
    pub student: StudentSection,
    pub dagger: DaggerSection,
    pub safety: SafetySection,
}

/// Paired current collection (`calm collect-current`): random Cartesian waypoints joined by
/// time-parameterised joint trajectories (the paper's MoveIt step).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectSection {
    /// Flange waypoints are drawn uniformly in this box, base frame (m).
    pub workspace_min: [f64; 3],
    pub workspace_max: [f64; 3],
    /// Largest tilt of the tool axis away from pointing straight down (rad).
    pub tilt_max: f64,
    /// Each segment runs at a random fraction of the joint velocity limits.
    pub speed_fraction: [f64; 2],
    /// Joint acceleration limit of the time law (rad/s²).
    pub accel_max: f64,
    /// Pause at each waypoint, drawn uniformly (s).
    pub dwell: [f64; 2],
    /// Every collision shape stays this far above the table top (m).
    pub table_clearance: f64,
    /// Probability that a waypoint's pause is a long hold instead (default 0: none), so the
    /// recording holds still poses for seconds, as a squeeze does.
    #[serde(default)]
    pub long_dwell_probability: f64,
    /// Length of a long hold, drawn uniformly (s; default [2, 6]).
    #[serde(default = "default_long_dwell")]
    pub long_dwell: [f64; 2],
}

fn default_pgs_iterations() -> usize {
    1
}

fn default_twin_pgs_iterations() -> usize {
    4
}

fn default_long_dwell() -> [f64; 2] {
    [2.0, 6.0]
}

/// Which arm, and where it is mounted in the world.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    pub model: ModelName,
    /// Base position in the world frame (m). The world's z = 0 is the table top.
    pub mount_xyz: [f64; 3],
    /// Base orientation, fixed-axis roll, pitch, yaw (rad).
    pub mount_rpy: [f64; 3],
}

/// Physics and low-level control (docs/CONTRACT.md §1).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSection {
    /// Physics rate (Hz); the contract fixes 120.
    pub physics_hz: f64,
    /// Policy rate (Hz); the contract fixes 30. physics_hz / policy_hz must be an integer.
    pub policy_hz: f64,
    /// PD updates per physics step (default 1): each is one rapier step of dt / pd_updates with
    /// the stiffness torque of its start state (the damping is implicit in the engine).
    /// Formerly `pd_substeps`, still accepted.
    #[serde(alias = "pd_substeps")]
    pub pd_updates: usize,
    /// Rapier solver iterations per rapier step (`IntegrationParameters::num_solver_iterations`;
    /// quick 2, paper 4): more cut the squeeze's creep. Formerly `substeps`, still accepted.
    #[serde(alias = "substeps")]
    pub solver_iterations: usize,
    /// Projected Gauss–Seidel passes over the constraints in each solver iteration
    /// (`IntegrationParameters::num_internal_pgs_iterations`; default 1, rapier's).
    #[serde(default = "default_pgs_iterations")]
    pub pgs_iterations: usize,
    /// PGS passes per solver iteration of the hardware twin whenever its effects include a dry
    /// joint friction (`coulomb`, `stribeck`, `load_friction`; default 4; the twin uses the
    /// larger of this and `pgs_iterations`). The engine solves that friction as one velocity
    /// constraint per joint, coupled through the arm's mass matrix, and a single pass leaves a
    /// stopped joint sliding at a speed the reported velocity does not show: the shoulder then
    /// creeps across its whole friction band (up to 1.1 A) in the seconds after a stop, with
    /// the commanded arm still. Four passes converge (as eight do; docs/MAPPER.md, "The twin's
    /// friction holds"). A twin without dry friction steps exactly as the simulator.
    #[serde(default = "default_twin_pgs_iterations")]
    pub twin_pgs_iterations: usize,
    /// PD stiffness per joint (N·m/rad).
    pub kp: [f64; 6],
    /// PD damping per joint (N·m·s/rad).
    pub kd: [f64; 6],
    /// Saturation of the PD torque per joint (N·m).
    pub torque_limit: [f64; 6],
    /// Reflected rotor inertia per joint (kg·m²).
    pub armature: [f64; 6],
    /// Viscous joint damping inside the physics engine (N·m·s/rad).
    pub joint_damping: [f64; 6],
    /// Action scale s: q*_t = q*_{t-1} + s·a_t (rad per unit action).
    pub action_scale: f64,
    /// Actions are clipped to [-action_clip, action_clip] before scaling.
    pub action_clip: f64,
    /// Joint configuration at reset (rad).
    pub home_q: [f64; 6],
    /// Contact friction combination: "coulomb" (exact cone) or "simplified" (rapier's default).
    pub friction_model: String,
    /// Let bodies at rest fall asleep (faster with the box resting; off for exact force reads).
    pub sleeping: bool,
}

/// The fixed table and the nominal box (before randomization).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSection {
    /// Table extent (m): x, y, thickness. Its top is at world z = 0.
    pub table_size: [f64; 3],
    /// Table top centre in the world frame, x and y (m).
    pub table_center_xy: [f64; 2],
    /// Tilt of the table about the world x axis (rad); 0 for a level table (tests use it).
    pub table_tilt: f64,
    /// Box edge lengths (m): x, y, z.
    pub box_size: [f64; 3],
    pub box_mass: f64,
    /// Box initial centre xy in the world frame (m) and yaw (rad).
    pub box_xy: [f64; 2],
    pub box_yaw: f64,
    /// Friction coefficients: box–table and box–robot links.
    pub box_table_friction: f64,
    pub box_link_friction: f64,
    /// Task frame origin (grasp region centre) on the table top, world xy (m).
    pub task_origin_xy: [f64; 2],
}

/// Domain randomization ranges, drawn per episode from the episode seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomizationSection {
    pub enabled: bool,
    /// Per-axis box edge ranges (m): [[x_lo, x_hi], [y_lo, y_hi], [z_lo, z_hi]].
    pub box_size: [[f64; 2]; 3],
    pub box_mass: [f64; 2],
    pub box_table_friction: [f64; 2],
    pub box_link_friction: [f64; 2],
    /// Offset of the box start from `scene.box_xy` (m), x and y ranges.
    pub box_dx: [f64; 2],
    pub box_dy: [f64; 2],
    /// Box start yaw offset range (rad).
    pub box_dyaw: [f64; 2],
    /// Multiplicative range for kp and kd.
    pub gain_scale: [f64; 2],
    /// Actions are delayed by 0..=action_delay_max policy steps (drawn per episode).
    pub action_delay_max: usize,
    /// Observation noise standard deviations: q (rad), q̇ (rad/s), τ (N·m), box position (m),
    /// box orientation (rad).
    pub noise_q: f64,
    pub noise_qd: f64,
    pub noise_tau: f64,
    pub noise_box_pos: f64,
    pub noise_box_rot: f64,
}

impl Config {
    pub(super) fn validate(&self) -> V {
        self.sim.validate()?;
        self.scene.validate()?;
        self.randomization.validate()?;
        self.collect.validate()?;
        self.mapper.validate()?;
        self.ppo.validate()?;
        self.task.validate()?;
        self.teacher.validate()?;
        self.router.validate()?;
        self.demos.validate()?;
        self.student.validate()?;
        self.dagger.validate()?;
        self.safety.validate()?;
        check::finite("robot.mount_xyz", &self.robot.mount_xyz)?;
        check::finite("robot.mount_rpy", &self.robot.mount_rpy)?;
        Ok(())
    }
}

impl SimSection {
    fn validate(&self) -> V {
        check::positive("sim.physics_hz", &[self.physics_hz])?;
        check::positive("sim.policy_hz", &[self.policy_hz])?;
        let ratio = self.physics_hz / self.policy_hz;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio < 1.0 {
            return check::err(
                "sim.policy_hz",
                format!("physics_hz / policy_hz = {ratio} must be a whole number ≥ 1"),
            );
        }
        if self.pd_updates == 0 || self.pd_updates > 32 {
            return check::err(
                "sim.pd_updates",
                format!("must be 1..=32, got {}", self.pd_updates),
            );
        }
        for (key, v) in [
            ("sim.solver_iterations", self.solver_iterations),
            ("sim.pgs_iterations", self.pgs_iterations),
            ("sim.twin_pgs_iterations", self.twin_pgs_iterations),
        ] {
            if v == 0 || v > 64 {
                return check::err(key, format!("must be 1..=64, got {v}"));
            }
        }
        check::positive("sim.kp", &self.kp)?;
        check::non_negative("sim.kd", &self.kd)?;
        check::positive("sim.torque_limit", &self.torque_limit)?;
        check::non_negative("sim.armature", &self.armature)?;
        check::non_negative("sim.joint_damping", &self.joint_damping)?;
        check::positive("sim.action_scale", &[self.action_scale])?;
        check::positive("sim.action_clip", &[self.action_clip])?;
        check::finite("sim.home_q", &self.home_q)?;
        if !matches!(self.friction_model.as_str(), "coulomb" | "simplified") {
            return check::err(
                "sim.friction_model",
                format!(
                    "must be \"coulomb\" or \"simplified\", got \"{}\"",
                    self.friction_model
                ),
            );
        }
        Ok(())
    }

    /// Physics steps per policy step (4 at 120/30 Hz).
    pub fn decimation(&self) -> usize {
        (self.physics_hz / self.policy_hz).round() as usize
    }
    pub fn dt(&self) -> f64 {
        1.0 / self.physics_hz
    }
}

impl SceneSection {
    fn validate(&self) -> V {
        check::positive("scene.table_size", &self.table_size)?;
        check::finite("scene.table_center_xy", &self.table_center_xy)?;
        check::finite("scene.table_tilt", &[self.table_tilt])?;
        if self.table_tilt.abs() > 1.2 {
            return check::err("scene.table_tilt", "must be within ±1.2 rad");
        }
        check::positive("scene.box_size", &self.box_size)?;
        check::positive("scene.box_mass", &[self.box_mass])?;
        check::finite("scene.box_xy", &self.box_xy)?;
        check::finite("scene.box_yaw", &[self.box_yaw])?;
        check::non_negative("scene.box_table_friction", &[self.box_table_friction])?;
        check::non_negative("scene.box_link_friction", &[self.box_link_friction])?;
        check::finite("scene.task_origin_xy", &self.task_origin_xy)?;
        Ok(())
    }
}

impl RandomizationSection {
    fn validate(&self) -> V {
        for (i, r) in self.box_size.iter().enumerate() {
            let key = format!("randomization.box_size[{i}]");
            check::range(&key, r)?;
            check::positive(&key, r)?;
        }
        for (key, r) in [
            ("randomization.box_mass", &self.box_mass),
            ("randomization.box_table_friction", &self.box_table_friction),
            ("randomization.box_link_friction", &self.box_link_friction),
            ("randomization.gain_scale", &self.gain_scale),
        ] {
            check::range(key, r)?;
            check::non_negative(key, r)?;
        }
        check::positive("randomization.box_mass", &self.box_mass)?;
        check::positive("randomization.gain_scale", &self.gain_scale)?;
        check::range("randomization.box_dx", &self.box_dx)?;
        check::range("randomization.box_dy", &self.box_dy)?;
        check::range("randomization.box_dyaw", &self.box_dyaw)?;
        if self.action_delay_max > 30 {
            return check::err(
                "randomization.action_delay_max",
                format!("at most 30 policy steps, got {}", self.action_delay_max),
            );
        }
        for (key, v) in [
            ("randomization.noise_q", self.noise_q),
            ("randomization.noise_qd", self.noise_qd),
            ("randomization.noise_tau", self.noise_tau),
            ("randomization.noise_box_pos", self.noise_box_pos),
            ("randomization.noise_box_rot", self.noise_box_rot),
        ] {
            check::non_negative(key, &[v])?;
        }
        Ok(())
    }
}

impl CollectSection {
    fn validate(&self) -> V {
        check::finite("collect.workspace_min", &self.workspace_min)?;
        check::finite("collect.workspace_max", &self.workspace_max)?;
        for i in 0..3 {
            if self.workspace_min[i] >= self.workspace_max[i] {
                return check::err(
                    "collect.workspace_max",
                    format!(
                        "axis {i}: max {} must exceed min {}",
                        self.workspace_max[i], self.workspace_min[i]
                    ),
                );
            }
        }
        check::non_negative("collect.tilt_max", &[self.tilt_max])?;
        check::range("collect.speed_fraction", &self.speed_fraction)?;
        check::positive("collect.speed_fraction", &self.speed_fraction)?;
        if self.speed_fraction[1] > 1.0 {
            return check::err(
                "collect.speed_fraction",
                "must not exceed 1 (the joint velocity limits)",
            );
        }
        check::positive("collect.accel_max", &[self.accel_max])?;
        check::range("collect.dwell", &self.dwell)?;
        check::non_negative("collect.dwell", &self.dwell)?;
        check::non_negative("collect.table_clearance", &[self.table_clearance])?;
        check::non_negative(
            "collect.long_dwell_probability",
            &[self.long_dwell_probability],
        )?;
        if self.long_dwell_probability > 1.0 {
            return check::err("collect.long_dwell_probability", "must not exceed 1");
        }
        check::range("collect.long_dwell", &self.long_dwell)?;
        check::non_negative("collect.long_dwell", &self.long_dwell)?;
        Ok(())
    }
}

fn capped_stride(stride: usize, cap: Option<usize>, windows: usize) -> usize {
    let stride = stride.max(1);
    match cap {
        Some(c) if c > 0 => stride.max(windows.div_ceil(c)),
        _ => stride,
    }
}

/// How the mapper's learning rate moves over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// Halved after every second epoch without a better held-out loss.
    #[default]
    Plateau,
    /// Linear decay to zero over the model's epoch budget E (`max_epochs`):
    /// lr·(1 − (e − 1)/E) at epoch e, never below lr·0.5/E.
    Budget,
}

/// Which windows the mapper trains on mirrored (each drawn with probability ½ per epoch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mirror {
    /// The windows as recorded.
    Off,
    /// The whole window (all six joints) negated.
    Window,
    /// Each joint's channels and current negated independently (joints couple through τ^sim).
    Joint,
}

/// The most `[mapper] hysteresis_widths` a window encoding carries (its play operators' state
/// lives on the stack of each encoding).
pub const MAX_HYSTERESIS_WIDTHS: usize = 8;

/// Current-mapper training (`calm train-mapper`, docs/CONTRACT.md §4).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapperSection {
    /// History H (rows of a window) and forecast horizon F in 120 Hz samples (the paper: 120
    /// and 60).
    pub history: usize,
    pub horizon: usize,
    /// A longer history at the same cost: with `history_step` > 1 the window's newest
    /// `history_recent` rows are consecutive samples and its older rows `history_step` samples
    /// apart, so H rows reach back `history_recent + (H − history_recent)·history_step`
    /// samples (default 1: H consecutive samples, one second at H = 120).
    #[serde(default = "one")]
    pub history_step: usize,
    /// The consecutive newest rows of a dilated window (required when `history_step` > 1;
    /// dense supervision needs its positions among them).
    #[serde(default)]
    pub history_recent: Option<usize>,
    pub batch: usize,
    /// The epoch budget (each model's own where its section sets `max_epochs`): the same
    /// number of epochs, so the same trajectory, on any machine and under any load.
    pub max_epochs: usize,
    /// Early stopping: epochs without a better held-out loss before stopping.
    pub patience: usize,
    /// An epoch visits every `train_stride`-th training window (a new random offset each epoch).
    pub train_stride: usize,
    /// Every `eval_stride`-th held-out window enters the per-epoch held-out loss.
    pub eval_stride: usize,
    /// An epoch visits at most about this many training windows: on more data the stride
    /// grows (every k-th window, k = max(train_stride, ⌈windows / epoch_windows⌉)), so an
    /// epoch — the unit of early stopping and of the learning-rate schedule — means the same
    /// amount of training whatever the data (default: no cap).
    #[serde(default)]
    pub epoch_windows: Option<usize>,
    /// Likewise at most about this many held-out windows per held-out loss (default: no cap).
    #[serde(default)]
    pub eval_windows: Option<usize>,
    /// Wall-clock safety cap: no epoch starts that would end past it (judged by the longest
    /// epoch so far); the last checkpoint stays for `--resume`. The profiles set it well above
    /// what their epoch budgets take on a quiet machine, so that the epochs, not the machine's
    /// load, decide where a run ends; a run it stops reports `time_budget`.
    pub max_minutes: f64,
    /// Loss: Huber(δ) on normalised currents + λ_Δ·Huber on first differences + λ_Δ²·second.
    pub huber_delta: f64,
    pub lambda_d1: f64,
    pub lambda_d2: f64,
    /// Extra Huber weight on the first forecast step, the one streaming inference hands on
    /// (0 = the horizon's steps weigh alike).
    pub first_step_weight: f64,
    /// Per-joint loss weights σ_j^p (σ_j the joint's current standard deviation on the
    /// training data, the weights scaled to mean 1): 0 = every joint's normalised error weighs
    /// alike (default), 1 = each joint as its error in amperes does, the unit the mappers are
    /// judged in (the shoulder lift, σ ≈ 4.3 A, then weighs ~30× a wrist, σ ≈ 0.13 A).
    #[serde(default)]
    pub joint_weight_power: f64,
    /// Input encoding: velocity channels enter as asinh(q̇ / velocity_scale) (rad/s) before the
    /// z-score, so the direction of slow motion (which decides friction) stays visible.
    pub velocity_scale: f64,
    /// Position channels relative to the window's latest q^sim (see `Normalization`).
    pub relative_positions: bool,
    /// Hysteresis channels: widths (rad, at most 8) of play operators run over each window's
    /// q^sim rows, each adding six channels to a row — which way each joint last moved and how
    /// far back into a dead band of that width it has come since, the state of a dry friction
    /// or a backlash that a hold does not erase (docs/MAPPER.md, "Hysteresis channels";
    /// default none: 30 channels a row, as in the paper).
    #[serde(default)]
    pub hysteresis_widths: Vec<f64>,
    /// Load channels (rad/s; 0 = none, the default): six more channels a row,
    /// tanh(q̇^sim_j / v)·|τ^sim_j| with v this velocity — the shape of a dry friction that
    /// grows with the torque a joint carries, a product the networks otherwise build from sums
    /// (docs/MAPPER.md, "Load channels").
    #[serde(default)]
    pub load_channel_velocity: f64,
    /// Mirror augmentation: friction, damping, delays and drive gains are odd in the motion, so
    /// a window with its inputs and current negated is as physical as the recorded one.
    pub mirror_augmentation: Mirror,
    /// Learning-rate schedule (default: plateau halving).
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// Weight averaging: the held-out loss, the best checkpoint and the shipped model use an
    /// exponential moving average of the weights with this decay per optimiser step (0 = off,
    /// the raw weights; `nn::Ema`).
    #[serde(default)]
    pub ema_decay: f64,
    /// Global gradient-norm clip and AdamW weight decay.
    pub grad_clip: f64,
    pub weight_decay: f64,
    pub mlp: MlpSection,
    pub gru: GruSection,
    pub transformer: TransformerSection,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpSection {
    pub hidden: Vec<usize>,
    pub lr: f64,
    /// This model's schedule where it differs from `[mapper] lr_schedule`.
    #[serde(default)]
    pub lr_schedule: Option<LrSchedule>,
    /// This model's epoch budget where it differs from `[mapper] max_epochs` (default: none).
    #[serde(default)]
    pub max_epochs: Option<usize>,
    /// This model's load channels where they differ from `[mapper] load_channel_velocity`
    /// (rad/s, 0 = none; default: the shared value).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_channel_velocity: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GruSection {
    pub hidden: usize,
    pub layers: usize,
    /// Widths of a per-step ELU encoder before the GRU (default none: the window's rows enter
    /// the GRU as they are).
    #[serde(default)]
    pub encoder: Vec<usize>,
    /// Widths of an ELU MLP between the GRU's top state and the linear forecast (default none).
    #[serde(default)]
    pub head: Vec<usize>,
    /// Whether the head also reads the latest row as the GRU's input saw it (after the
    /// encoder), beside the top state (default false: the state alone).
    #[serde(default)]
    pub skip_input: bool,
    pub lr: f64,
    /// Dense supervision: the loss on the forecasts from each of the window's last k steps
    /// (1 = the final one only; see `Net::forward_tail`).
    #[serde(default = "one")]
    pub dense_positions: usize,
    /// This model's schedule where it differs from `[mapper] lr_schedule`.
    #[serde(default)]
    pub lr_schedule: Option<LrSchedule>,
    /// This model's epoch budget where it differs from `[mapper] max_epochs` (default: none).
    #[serde(default)]
    pub max_epochs: Option<usize>,
    /// This model's load channels where they differ from `[mapper] load_channel_velocity`
    /// (rad/s, 0 = none; default: the shared value).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_channel_velocity: Option<f64>,
}

fn one() -> usize {
    1
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformerSection {
    pub d_model: usize,
    pub layers: usize,
    pub heads: usize,
    pub d_ff: usize,
    /// Dropout on the embedding and each residual branch during training.
    pub dropout: f64,
    /// Initial standard deviation of the learned positional table.
    pub pos_init_std: f64,
    pub lr: f64,
    /// Dense supervision, as for the GRU: the loss on the last k tokens' forecasts.
    #[serde(default = "one")]
    pub dense_positions: usize,
    /// Rows per token (default 1: every sample is a token, the paper's layout). With `patch =
    /// p` the window's H rows enter as H / p tokens of p consecutive rows each (one linear
    /// embedding of p × 30 inputs, the newest token ending at the latest sample), so attention
    /// and the feed-forward layers run over p× fewer tokens. Must divide `history`; dense
    /// supervision needs `patch = 1`.
    #[serde(default = "one")]
    pub patch: usize,
    /// This model's schedule where it differs from `[mapper] lr_schedule`.
    #[serde(default)]
    pub lr_schedule: Option<LrSchedule>,
    /// This model's epoch budget where it differs from `[mapper] max_epochs` (default: none).
    #[serde(default)]
    pub max_epochs: Option<usize>,
    /// This model's load channels where they differ from `[mapper] load_channel_velocity`
    /// (rad/s, 0 = none; default: the shared value).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_channel_velocity: Option<f64>,
}

impl MapperSection {
    /// Lay the window out as `step` / `recent` (`history_step`, `history_recent`; a command
    /// line's override), checked as a config file's values are; unchanged on error.
    pub fn set_history_layout(&mut self, step: usize, recent: Option<usize>) -> Result<(), String> {
        self.change_checked(|m| {
            m.history_step = step;
            m.history_recent = recent;
        })
    }

    /// Add the hysteresis channels of `widths` (`hysteresis_widths`; a command line's
    /// override, empty = none), checked as a config file's values are; unchanged on error.
    pub fn set_hysteresis_widths(&mut self, widths: Vec<f64>) -> Result<(), String> {
        self.change_checked(|m| m.hysteresis_widths = widths)
    }

    /// Group the Transformer's window rows `patch` to a token (`[mapper.transformer] patch`; a
    /// command line's override), checked as a config file's value is; unchanged on error.
    pub fn set_transformer_patch(&mut self, patch: usize) -> Result<(), String> {
        self.change_checked(|m| m.transformer.patch = patch)
    }

    /// Apply `change` if the result validates (the error names the key); unchanged otherwise.
    fn change_checked(&mut self, change: impl FnOnce(&mut Self)) -> Result<(), String> {
        let mut m = self.clone();
        change(&mut m);
        m.validate()
            .map_err(|e| format!("{}: {}", e.key, e.message))?;
        *self = m;
        Ok(())
    }

    /// The training stride on `windows` training windows ([`MapperSection::epoch_windows`]).
    pub fn train_stride_for(&self, windows: usize) -> usize {
        capped_stride(self.train_stride, self.epoch_windows, windows)
    }
    /// The held-out stride on `windows` held-out windows ([`MapperSection::eval_windows`]).
    pub fn eval_stride_for(&self, windows: usize) -> usize {
        capped_stride(self.eval_stride, self.eval_windows, windows)
    }

    fn validate(&self) -> V {
        for (key, v) in [
            ("mapper.history", self.history),
            ("mapper.horizon", self.horizon),
            ("mapper.batch", self.batch),
            ("mapper.max_epochs", self.max_epochs),
            ("mapper.patience", self.patience),
            ("mapper.train_stride", self.train_stride),
            ("mapper.eval_stride", self.eval_stride),
            ("mapper.gru.hidden", self.gru.hidden),
            ("mapper.gru.layers", self.gru.layers),
            ("mapper.transformer.d_model", self.transformer.d_model),
            ("mapper.transformer.layers", self.transformer.layers),
            ("mapper.transformer.heads", self.transformer.heads),
            ("mapper.transformer.d_ff", self.transformer.d_ff),
        ] {
            if v == 0 {
                return check::err(key, "must be ≥ 1");
            }
        }
        if self.history_step == 0 {
            return check::err("mapper.history_step", "must be ≥ 1");
        }
        // The rows dense supervision may use: all of a contiguous window, the recent ones of
        // a dilated one.
        let consecutive = if self.history_step > 1 {
            match self.history_recent {
                Some(r) if (1..=self.history).contains(&r) => r,
                Some(_) => {
                    return check::err(
                        "mapper.history_recent",
                        format!("must be in 1..={} (the history)", self.history),
                    )
                }
                None => {
                    return check::err("mapper.history_recent", "must be set when history_step > 1")
                }
            }
        } else {
            self.history
        };
        for (key, k) in [
            ("mapper.gru.dense_positions", self.gru.dense_positions),
            (
                "mapper.transformer.dense_positions",
                self.transformer.dense_positions,
            ),
        ] {
            if k == 0 || k > consecutive {
                return check::err(
                    key,
                    format!("must be in 1..={consecutive} (the history's consecutive rows)"),
                );
            }
        }
        let patch = self.transformer.patch;
        if patch == 0 || !self.history.is_multiple_of(patch) {
            return check::err(
                "mapper.transformer.patch",
                format!("must be ≥ 1 and divide history = {}", self.history),
            );
        }
        if patch > 1 && self.transformer.dense_positions > 1 {
            return check::err(
                "mapper.transformer.dense_positions",
                format!("must be 1 with patch = {patch} (a token is several rows)"),
            );
        }
        if !self
            .transformer
            .d_model
            .is_multiple_of(self.transformer.heads)
        {
            return check::err(
                "mapper.transformer.heads",
                format!("must divide d_model = {}", self.transformer.d_model),
            );
        }
        if self.mlp.hidden.is_empty() || self.mlp.hidden.contains(&0) {
            return check::err("mapper.mlp.hidden", "must list one or more positive widths");
        }
        if self.gru.encoder.contains(&0) {
            return check::err("mapper.gru.encoder", "widths must be positive");
        }
        if self.gru.head.contains(&0) {
            return check::err("mapper.gru.head", "widths must be positive");
        }
        for (key, e) in [
            ("mapper.mlp.max_epochs", self.mlp.max_epochs),
            ("mapper.gru.max_epochs", self.gru.max_epochs),
            ("mapper.transformer.max_epochs", self.transformer.max_epochs),
        ] {
            if e == Some(0) {
                return check::err(key, "must be ≥ 1");
            }
        }
        check::positive("mapper.max_minutes", &[self.max_minutes])?;
        if !(0.0..0.9).contains(&self.transformer.dropout) {
            return check::err("mapper.transformer.dropout", "must be in [0, 0.9)");
        }
        check::positive(
            "mapper.transformer.pos_init_std",
            &[self.transformer.pos_init_std],
        )?;
        check::positive("mapper.huber_delta", &[self.huber_delta])?;
        check::positive("mapper.velocity_scale", &[self.velocity_scale])?;
        check::positive("mapper.hysteresis_widths", &self.hysteresis_widths)?;
        let most = MAX_HYSTERESIS_WIDTHS;
        if self.hysteresis_widths.len() > most {
            return check::err(
                "mapper.hysteresis_widths",
                format!(
                    "lists {} widths, at most {most}",
                    self.hysteresis_widths.len()
                ),
            );
        }
        for (key, v) in [
            (
                "mapper.load_channel_velocity",
                Some(self.load_channel_velocity),
            ),
            (
                "mapper.mlp.load_channel_velocity",
                self.mlp.load_channel_velocity,
            ),
            (
                "mapper.gru.load_channel_velocity",
                self.gru.load_channel_velocity,
            ),
            (
                "mapper.transformer.load_channel_velocity",
                self.transformer.load_channel_velocity,
            ),
        ] {
            if let Some(v) = v {
                check::non_negative(key, &[v])?;
            }
        }
        check::non_negative("mapper.lambda_d1", &[self.lambda_d1])?;
        check::non_negative("mapper.lambda_d2", &[self.lambda_d2])?;
        check::non_negative("mapper.first_step_weight", &[self.first_step_weight])?;
        if !(0.0..=2.0).contains(&self.joint_weight_power) {
            return check::err("mapper.joint_weight_power", "must be in [0, 2]");
        }
        check::positive("mapper.grad_clip", &[self.grad_clip])?;
        if !(0.0..1.0).contains(&self.ema_decay) {
            return check::err("mapper.ema_decay", "must be in [0, 1) (0 = off)");
        }
        check::non_negative("mapper.weight_decay", &[self.weight_decay])?;
        for (key, lr) in [
            ("mapper.mlp.lr", self.mlp.lr),
            ("mapper.gru.lr", self.gru.lr),
            ("mapper.transformer.lr", self.transformer.lr),
        ] {
            check::positive(key, &[lr])?;
        }
        Ok(())
    }
}

/// PPO for the privileged teachers (issue 7; the paper: 512 environments on a GPU).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PpoSection {
    pub num_envs: usize,
    /// Steps collected per environment per iteration.
    pub steps_per_env: usize,
    pub epochs: usize,
    pub minibatches: usize,
    pub gamma: f64,
    pub lambda: f64,
    /// Surrogate and value clipping range.
    pub clip: f64,
    pub entropy_coef: f64,
    pub value_coef: f64,
    /// Initial learning rate, adapted within [lr_min, lr_max] to keep the KL near kl_target
    /// (0 = fixed learning rate).
    pub lr: f64,
    pub lr_min: f64,
    pub lr_max: f64,
    pub kl_target: f64,
    pub max_grad_norm: f64,
    /// Normalised observations are clipped to ±obs_clip.
    pub obs_clip: f64,
    pub hidden: Vec<usize>,
    /// "elu" or "tanh".
    pub activation: String,
    pub init_log_std: f64,
    /// Checkpoint every this many iterations.
    pub save_every: usize,
    /// The critic learns standardised returns (a running mean and standard deviation of the GAE
    /// returns, kept with the policy), so that value clipping at `clip` is a fraction of the
    /// return scale. Off (absent in older configs): the critic fits raw returns, and with
    /// returns in the hundreds (the stage success bonuses) the 0.2 value clip let it move 0.2
    /// per iteration — the critic never caught up and the cloned grasp teacher drifted from
    /// 100 % to 0 % in 300 iterations. Default in both profiles: true.
    #[serde(default)]
    pub value_normalization: bool,
    /// An iteration's remaining minibatch updates are skipped once a minibatch's KL exceeds
    /// `kl_stop × kl_target` (0 = off, absent in older configs). The KL-adaptive rate reacts
    /// after a step; this bounds how far one iteration moves the policy, which matters when
    /// fine-tuning a narrow (log-std −2.5) cloned actor whose KL overshoots even at `lr_min`.
    #[serde(default)]
    pub kl_stop: f64,
    /// Weight averaging (Polyak): model selection, the checkpoints' `policy.bpk` and the
    /// shipped teacher use an exponential moving average of the weights with this decay per
    /// optimiser step, from the first PPO update on (0 = off, the raw weights; absent in older
    /// configs). The rollouts still act with the raw weights. Without it a table-home
    /// reposition teacher at anchor 30 scored 940 of 1,000 at its kept iteration and 899 at
    /// its last one, 100 iterations later (README "Teachers").
    #[serde(default)]
    pub ema_decay: f64,
}

impl PpoSection {
    fn validate(&self) -> V {
        if !(0.0..1.0).contains(&self.ema_decay) {
            return check::err("ppo.ema_decay", "must be in [0, 1) (0 = off)");
        }
        for (key, v) in [
            ("ppo.num_envs", self.num_envs),
            ("ppo.steps_per_env", self.steps_per_env),
            ("ppo.epochs", self.epochs),
            ("ppo.minibatches", self.minibatches),
            ("ppo.save_every", self.save_every),
        ] {
            if v == 0 {
                return check::err(key, "must be ≥ 1");
            }
        }
        if self.num_envs * self.steps_per_env < self.minibatches {
            return check::err(
                "ppo.minibatches",
                "more minibatches than samples per iteration",
            );
        }
        for (key, v) in [("ppo.gamma", self.gamma), ("ppo.lambda", self.lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return check::err(key, "must be in [0, 1]");
            }
        }
        check::positive("ppo.clip", &[self.clip])?;
        check::non_negative("ppo.entropy_coef", &[self.entropy_coef])?;
        check::positive("ppo.value_coef", &[self.value_coef])?;
        check::positive("ppo.lr", &[self.lr, self.lr_min, self.lr_max])?;
        if !(self.lr_min <= self.lr && self.lr <= self.lr_max) {
            return check::err("ppo.lr", "must lie within [lr_min, lr_max]");
        }
        check::non_negative("ppo.kl_target", &[self.kl_target, self.kl_stop])?;
        check::positive("ppo.max_grad_norm", &[self.max_grad_norm])?;
        check::positive("ppo.obs_clip", &[self.obs_clip])?;
        check::finite("ppo.init_log_std", &[self.init_log_std])?;
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return check::err("ppo.hidden", "must list one or more positive widths");
        }
        if !matches!(self.activation.as_str(), "elu" | "tanh") {
            return check::err(
                "ppo.activation",
                format!("must be \"elu\" or \"tanh\", got \"{}\"", self.activation),
            );
        }
        Ok(())
    }
}

/// The teacher stages (issue 7): the task's box and start distributions, stage thresholds and
/// episode lengths. The task uses its own box (the large paper box standing, squeezed across its
/// x side) and overrides `scene`/`randomization` box values for the stage environments; physics
/// randomization (friction, mass, gains, delay) comes from `randomization`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TaskSection {
    /// Box edge ranges (m), x (squeeze axis), y, z (height), of a single box family (older
    /// configs); `boxes` replaces it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub box_size: Option<[[f64; 2]; 3]>,
    /// The box families of the task, each drawn with probability ∝ `weight` per episode. Both
    /// profiles: the paper's two boxes standing in the squeeze (`calm sim squeeze-lift --box`).
    #[serde(default)]
    pub boxes: Vec<TaskBox>,
    /// The footprint [x, y] (m) whose grasp region is centred on `scene.task_origin_xy` (the
    /// large box). Another footprint's region keeps that box's face nearest the robot (−x) and
    /// its edge nearest the robot's base (+y) where the reference box has them: its centre is
    /// offset by ((x − ref_x)/2, (ref_y − y)/2) in the task frame. Absent (older configs): one
    /// region centre for every box.
    #[serde(default)]
    pub region_reference: Option<[f64; 2]>,
    pub box_mass: [f64; 2],
    /// Reposition start: box centre offset from the task origin (m, task frame) and yaw (rad).
    pub start_dx: [f64; 2],
    pub start_dy: [f64; 2],
    pub start_dyaw: [f64; 2],
    /// The arm's start: the squeeze pose with wrist 1 opened by this much (rad), shoulder pan offset (rad).
    pub start_open: [f64; 2],
    pub start_pan: [f64; 2],
    /// The arm's start from a fixed home pose instead (issue 17): joint positions (rad) and a
    /// uniform per-joint noise (± rad); the reposition stage then begins with the free-space
    /// approach to the squeeze pose. Absent (both profiles today): the squeeze-pose start above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_home: Option<HomeStart>,
    /// Reposition start: the start layout (box position and yaw, and the squeeze-pose arm's
    /// shoulder pan) turned about the robot base's z axis by a bearing drawn from this range
    /// (rad), so that the box stands anywhere along an arc. Absent: not turned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_bearing: Option<[f64; 2]>,
    /// Grasp regions that turn with the shoulder pan (rad, a range around 0): the squeeze is the
    /// same at any pan angle, so a box whose pose is its region's turned about the robot base by
    /// an angle φ in this range is in a grasp region (ε and the yaw error are measured in the
    /// region turned by the φ of the box's bearing, clamped to the range). Absent: φ = 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region_pan: Option<[f64; 2]>,
    /// Grasp and lift episodes that start from a stored handoff state (the previous stage's
    /// success) first hold it for this many policy steps (zero actions, not counted in the
    /// episode), so that the stage begins in a world whose contacts have been solved for a few
    /// steps, as when the router hands over mid-episode; a freshly restored world starts its
    /// contact solver cold. Absent: 0, the stage begins at the restored state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub handoff_settle_steps: Option<usize>,
    /// Lift episodes start in a running world, as the router hands over: each stored start
    /// carries its episode since the drawn scene (the reposition and grasp teachers' actions)
    /// and is replayed into a fresh world, which arrives warm (contact solver, delayed actions)
    /// at exactly the stored state. Handoff buffers made for the lift keep those histories.
    /// Grasp episodes still start cold: replaying some 400 reposition steps before each 50-step
    /// grasp would make its training several times slower, and the grasp teacher completes the
    /// router's hand-overs either way. Absent: false, lift starts restore cold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_lift_starts: Option<bool>,
    /// Reposition success: |ε_x|, |ε_y| (m), yaw error mod 180° (rad), box speed (m/s), for settle_steps.
    pub region_tol_xy: [f64; 2],
    pub yaw_tol: f64,
    pub settle_speed: f64,
    pub settle_steps: usize,
    /// Grasp: wrist-3 and upper-arm forces (N) that count as a firm opposed grasp, steps to latch,
    /// steps to hold after the latch.
    pub grasp_force: f64,
    pub latch_steps: usize,
    pub grasp_hold_steps: usize,
    /// Contact force on the box beyond which the episode ends as unsafe (N).
    pub max_force: f64,
    /// Lift: target clearance h* (m) and the hold at or above it (policy steps; 150 = 5 s).
    pub lift_height: f64,
    pub lift_hold_steps: usize,
    /// Episode lengths (policy steps) of reposition, grasp, lift.
    pub max_steps: [usize; 3],
}

/// Centre of the grasp region of a box of edges `size` in the task frame (m), for the reference
/// footprint `reference` (`task.region_reference`; none: the task origin for every box).
pub fn region_centre(reference: Option<[f64; 2]>, size: &[f64; 3]) -> [f64; 2] {
    match reference {
        Some([rx, ry]) => [0.5 * (size[0] - rx), 0.5 * (ry - size[1])],
        None => [0.0, 0.0],
    }
}

/// A reposition start with the arm at home (`[task.start_home]`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HomeStart {
    /// The home pose (rad). The shoulder lift and wrist 1 are written on the branch of the
    /// squeeze pose (e.g. 3π/2 for "upper arm up"), so that the approach never swings the upper
    /// arm down through the table.
    pub q: [f64; 6],
    /// Uniform noise per joint (± rad, ≥ 0).
    pub noise: f64,
}

/// One box family of the task (`[[task.boxes]]`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TaskBox {
    /// "large", "small", … (reports per box use it).
    pub name: String,
    /// Edge ranges (m) in the standing orientation of its grasp: x (squeeze axis), y, z (height).
    pub size: [[f64; 2]; 3],
    /// Relative probability of this family per episode.
    pub weight: f64,
}

impl TaskBox {
    /// The middle of each edge range.
    pub fn nominal(&self) -> [f64; 3] {
        self.size.map(|r| 0.5 * (r[0] + r[1]))
    }
}

impl TaskSection {
    /// The box families: `boxes`, or the single family of `box_size` (named "large").
    pub fn box_families(&self) -> Vec<TaskBox> {
        if !self.boxes.is_empty() {
            return self.boxes.clone();
        }
        self.box_size
            .map(|size| TaskBox {
                name: "large".into(),
                size,
                weight: 1.0,
            })
            .into_iter()
            .collect()
    }

    /// The family a box of edges `size` belongs to: the one whose nominal size is nearest.
    pub fn family_of(&self, size: &[f64; 3]) -> usize {
        let fams = self.box_families();
        let d = |f: &TaskBox| {
            let n = f.nominal();
            (0..3).map(|k| (n[k] - size[k]).powi(2)).sum::<f64>()
        };
        (0..fams.len())
            .min_by(|&a, &b| d(&fams[a]).total_cmp(&d(&fams[b])))
            .unwrap_or(0)
    }

    /// Centre of the grasp region of a box of edges `size`, in the task frame (m).
    pub fn region_centre(&self, size: &[f64; 3]) -> [f64; 2] {
        region_centre(self.region_reference, size)
    }

    fn validate(&self) -> V {
        let fams = self.box_families();
        if fams.is_empty() {
            return check::err("task.boxes", "give one or more [[task.boxes]]");
        }
        if self.box_size.is_some() && !self.boxes.is_empty() {
            return check::err("task.box_size", "give either box_size or [[task.boxes]]");
        }
        for (j, f) in fams.iter().enumerate() {
            for (i, r) in f.size.iter().enumerate() {
                let key = format!("task.boxes[{j}].size[{i}]");
                check::range(&key, r)?;
                check::positive(&key, r)?;
            }
            check::positive(&format!("task.boxes[{j}].weight"), &[f.weight])?;
            if fams[..j].iter().any(|g| g.name == f.name) {
                return check::err("task.boxes", format!("two families named '{}'", f.name));
            }
        }
        if let Some(r) = &self.region_reference {
            check::positive("task.region_reference", r)?;
        }
        check::range("task.box_mass", &self.box_mass)?;
        check::positive("task.box_mass", &self.box_mass)?;
        for (k, r) in [
            ("task.start_dx", &self.start_dx),
            ("task.start_dy", &self.start_dy),
            ("task.start_dyaw", &self.start_dyaw),
            ("task.start_open", &self.start_open),
            ("task.start_pan", &self.start_pan),
        ] {
            check::range(k, r)?;
        }
        if let Some(h) = &self.start_home {
            check::finite("task.start_home.q", &h.q)?;
            if !(h.noise >= 0.0 && h.noise <= 0.5) {
                return check::err("task.start_home.noise", "must be within [0, 0.5] rad");
            }
        }
        for (k, r) in [
            ("task.start_bearing", &self.start_bearing),
            ("task.region_pan", &self.region_pan),
        ] {
            if let Some(r) = r {
                check::range(k, r)?;
                if r[0] < -1.2 || r[1] > 1.2 {
                    return check::err(k, "must lie within ±1.2 rad");
                }
            }
        }
        if self.handoff_settle_steps.is_some_and(|n| n > 30) {
            return check::err(
                "task.handoff_settle_steps",
                "must be at most 30 policy steps",
            );
        }
        check::positive("task.region_tol_xy", &self.region_tol_xy)?;
        check::positive(
            "task.yaw_tol",
            &[
                self.yaw_tol,
                self.settle_speed,
                self.grasp_force,
                self.max_force,
                self.lift_height,
            ],
        )?;
        if self.settle_steps == 0
            || self.latch_steps == 0
            || self.lift_hold_steps == 0
            || self.max_steps.contains(&0)
        {
            return check::err("task", "step counts must be ≥ 1");
        }
        if self.max_steps[2] <= self.lift_hold_steps {
            return check::err(
                "task.max_steps",
                "the lift episode must be longer than lift_hold_steps",
            );
        }
        Ok(())
    }
}

/// A teacher setting for every stage alike (a number) or per stage (`[reposition, grasp, lift]`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum PerStage {
    All(f64),
    Each([f64; 3]),
}

impl Default for PerStage {
    fn default() -> Self {
        PerStage::All(0.0)
    }
}

impl PerStage {
    /// The value of stage `index` (0 reposition, 1 grasp, 2 lift).
    pub fn of(&self, index: usize) -> f64 {
        match self {
            PerStage::All(v) => *v,
            PerStage::Each(v) => v[index],
        }
    }

    fn values(&self) -> Vec<f64> {
        match self {
            PerStage::All(v) => vec![*v],
            PerStage::Each(v) => v.to_vec(),
        }
    }
}

/// Teacher training (`calm train-teacher`): the behaviour-cloning warm start from the stage's
/// scripted controller (DAgger-relabelled rounds), then PPO (`[ppo]`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TeacherSection {
    /// Rounds of data: round 0 executes the script, later rounds the cloned policy, every state
    /// labelled with the script's action (0 = no warm start).
    pub bc_rounds: usize,
    /// Policy steps per environment per round.
    pub bc_steps: usize,
    pub bc_epochs: usize,
    pub bc_batch: usize,
    pub bc_lr: f64,
    /// Gaussian noise (action units) on executed actions while collecting, to visit off-script states.
    pub bc_noise: f64,
    /// PPO exploration after the warm start (log std of every action).
    pub init_log_std: f64,
    /// First PPO iterations fit the critic only (the cloned actor stays put).
    pub critic_warmup: usize,
    /// PPO iterations.
    pub iterations: usize,
    /// PPO learning rate for fine-tuning a cloned actor (replaces ppo.lr; the KL schedule then
    /// adapts it within [ppo.lr_min, ppo.lr_max]).
    pub ppo_lr: f64,
    /// KL target of the adaptive learning rate while fine-tuning (replaces ppo.kl_target).
    pub ppo_kl_target: f64,
    /// Keep the observation normaliser of the warm start fixed during PPO.
    pub freeze_normalizer: bool,
    /// Weight of the scripted-controller anchor during PPO: the actor's loss adds this × the
    /// mean squared distance of its mean action from the stage's scripted action on the
    /// states it visits (0 = plain PPO; absent in older configs). Without it a fine-tuned
    /// lift teacher random-walked from 0.98 to 0.00 deterministic success in 50 iterations (the
    /// policy gradient of ~10 long episodes per iteration is mostly noise).
    /// One weight for every stage, or `[reposition, grasp, lift]`.
    #[serde(default)]
    pub anchor_coef: PerStage,
    /// Every this many iterations the deterministic policy is scored on `select_episodes`
    /// episodes (seeds apart from the final evaluation's); the best one is kept.
    pub select_every: usize,
    pub select_episodes: usize,
    /// Episodes of the final independent evaluation.
    pub eval_episodes: usize,
}

impl TeacherSection {
    fn validate(&self) -> V {
        if self.bc_rounds > 0 && (self.bc_steps == 0 || self.bc_epochs == 0 || self.bc_batch == 0) {
            return check::err(
                "teacher.bc_steps",
                "bc_steps, bc_epochs and bc_batch must be ≥ 1 when bc_rounds > 0",
            );
        }
        check::positive("teacher.bc_lr", &[self.bc_lr])?;
        check::non_negative("teacher.bc_noise", &[self.bc_noise])?;
        check::finite("teacher.init_log_std", &[self.init_log_std])?;
        if self.eval_episodes == 0 || self.select_every == 0 || self.select_episodes == 0 {
            return check::err(
                "teacher.eval_episodes",
                "eval_episodes, select_every and select_episodes must be ≥ 1",
            );
        }
        check::positive("teacher.ppo_lr", &[self.ppo_lr])?;
        check::non_negative("teacher.ppo_kl_target", &[self.ppo_kl_target])?;
        check::non_negative("teacher.anchor_coef", &self.anchor_coef.values())?;
        Ok(())
    }
}

/// The privileged router (`calm route`, and the routed rollouts of demonstrations and DAgger):
/// which teacher acts when (`router::RouterState`). Forward switches use the stages' own
/// completion tests (`[task]`); these settings govern the backward switches and the episode.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RouterSection {
    /// Steps a teacher acts before the router may hand control back to the earlier one
    /// (minimum dwell; quick and paper 10 = ⅓ s).
    pub min_dwell_steps: usize,
    /// Consecutive steps a loss of position or grasp must persist before the hand-back (5).
    pub lost_steps: usize,
    /// The position counts as lost beyond this multiple of `task.region_tol_xy` and
    /// `task.yaw_tol` (hysteresis against the reposition stage's own tolerance; 1.5).
    pub region_hysteresis: f64,
    /// In the lift, the grasp counts as lost below this grasp quality with the box on the
    /// table (0.3, the lift stage's own loss threshold).
    pub lost_grasp_quality: f64,
    /// Policy steps of a routed episode (the three stages' `task.max_steps` together: 600).
    pub max_steps: usize,
}

impl RouterSection {
    fn validate(&self) -> V {
        if self.min_dwell_steps == 0 || self.lost_steps == 0 || self.max_steps == 0 {
            return check::err(
                "router.min_dwell_steps",
                "min_dwell_steps, lost_steps and max_steps must be ≥ 1",
            );
        }
        if !(self.region_hysteresis >= 1.0) || !self.region_hysteresis.is_finite() {
            return check::err(
                "router.region_hysteresis",
                format!("must be ≥ 1, got {}", self.region_hysteresis),
            );
        }
        if !(0.0..=1.0).contains(&self.lost_grasp_quality) {
            return check::err(
                "router.lost_grasp_quality",
                format!("must be in [0, 1], got {}", self.lost_grasp_quality),
            );
        }
        Ok(())
    }
}

/// Routed demonstrations (`calm collect-demos`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemosSection {
    /// Successful routed episodes to keep (quick 300, paper 2,000).
    pub episodes: usize,
    /// Delay of the camera-like box pose estimate in policy steps (2 = 67 ms; its noise is
    /// `randomization.noise_box_pos` / `noise_box_rot`).
    pub pose_latency_steps: usize,
    /// Kept episodes per chunk file: a kill loses at most the chunk being filled (50).
    pub chunk_episodes: usize,
    /// Noise injected into the executed action (DART): each joint's executed action is the
    /// teacher's plus a Gaussian of this standard deviation (action units, clipped to [−1, 1]),
    /// while the label stays the teacher's clean action, so the set shows how the teachers
    /// correct the deviations a student makes. 0 (the default): the teachers act as they are.
    #[serde(default)]
    pub action_noise: f64,
    /// Correlation time of that noise in policy steps: an AR(1) process with coefficient
    /// exp(−1 / steps) and the same stationary deviation (a student's error persists over
    /// many steps; white noise is smoothed away by the PD tracking). 0 (the default): white.
    #[serde(default)]
    pub action_noise_steps: f64,
}

impl DemosSection {
    fn validate(&self) -> V {
        if self.episodes == 0 || self.chunk_episodes == 0 {
            return check::err("demos.episodes", "episodes and chunk_episodes must be ≥ 1");
        }
        if !(0.0..=1.0).contains(&self.action_noise) {
            return check::err(
                "demos.action_noise",
                format!("must be in [0, 1], got {}", self.action_noise),
            );
        }
        if !(self.action_noise_steps >= 0.0 && self.action_noise_steps.is_finite()) {
            return check::err(
                "demos.action_noise_steps",
                format!("must be finite and ≥ 0, got {}", self.action_noise_steps),
            );
        }
        if self.pose_latency_steps > 30 {
            return check::err(
                "demos.pose_latency_steps",
                format!("must be at most 30 (1 s), got {}", self.pose_latency_steps),
            );
        }
        Ok(())
    }
}

/// The stage-aware student and its behaviour cloning (`calm train-student`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StudentSection {
    /// Per-step encoder width, GRU width and layers (paper 256, 256, 2).
    pub encoder: usize,
    pub hidden: usize,
    pub layers: usize,
    /// Hidden widths of the action head (paper [256, 256]) and the stage head (paper [128]).
    pub action_head: Vec<usize>,
    pub stage_head: Vec<usize>,
    /// AdamW learning rate and weight decay (paper 3e-4).
    pub lr: f64,
    pub weight_decay: f64,
    /// Batch size (paper 1,024) and epochs (paper 40).
    pub batch: usize,
    pub epochs: usize,
    /// λ_z, the weight of the stage cross-entropy against the action loss.
    pub stage_loss_weight: f64,
    /// Fraction of the demonstration episodes held out for validation (the last ones).
    pub val_fraction: f64,
    /// Every n-th step of each episode is a training sample (1 = all).
    pub train_stride: usize,
}

impl StudentSection {
    fn validate(&self) -> V {
        if self.encoder == 0
            || self.hidden == 0
            || self.layers == 0
            || self.batch == 0
            || self.epochs == 0
            || self.train_stride == 0
            || self.action_head.contains(&0)
            || self.stage_head.contains(&0)
        {
            return check::err(
                "student",
                "sizes, batch, epochs and train_stride must be ≥ 1",
            );
        }
        check::positive("student.lr", &[self.lr])?;
        check::non_negative(
            "student.weight_decay",
            &[self.weight_decay, self.stage_loss_weight],
        )?;
        if !(self.val_fraction > 0.0 && self.val_fraction < 0.5) {
            return check::err(
                "student.val_fraction",
                format!("must be in (0, 0.5), got {}", self.val_fraction),
            );
        }
        Ok(())
    }
}

/// DAgger for the student (`calm dagger`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DaggerSection {
    /// β per round: the probability that the teacher's action is executed (paper 0.5, 0.3, 0.1).
    pub betas: Vec<f64>,
    /// Mixed-control routed episodes per round, every one kept with its teacher labels.
    pub episodes_per_round: usize,
    /// Epochs of each warm-started retraining on the aggregate.
    pub epochs_per_round: usize,
    /// Closed-loop validation episodes for each round's student (0 = none): the result of
    /// `calm dagger` is the round with the highest success on them (their seeds are disjoint
    /// from the evaluation seeds, docs/CONTRACT.md §7).
    pub select_episodes: usize,
}

impl DaggerSection {
    fn validate(&self) -> V {
        if self.betas.is_empty() || self.betas.iter().any(|b| !(0.0..=1.0).contains(b)) {
            return check::err("dagger.betas", "one value in [0, 1] per round");
        }
        if self.episodes_per_round == 0 || self.epochs_per_round == 0 {
            return check::err(
                "dagger.episodes_per_round",
                "episodes_per_round and epochs_per_round must be ≥ 1",
            );
        }
        Ok(())
    }
}

/// The deploy safety layer (`calm deploy`), checked before every command sent to a robot and
/// independent of the policy: a target outside these limits is never sent; the episode ends
/// with a controlled stop and a logged reason instead.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    /// Margin inside the robot model's joint position limits (rad).
    pub position_margin: f64,
    /// Largest commanded joint speed (rad/s): bounds the target step per control cycle.
    pub max_joint_speed: f64,
    /// Per-joint motor current limit (A); a measured current above it stops the episode.
    pub max_current: [f64; 6],
    /// The flange (TCP) and the elbow must stay inside this box, robot base frame (m).
    pub workspace_min: [f64; 3],
    pub workspace_max: [f64; 3],
    /// A box pose older than this (s) stops the episode.
    pub pose_max_age: f64,
    /// A robot state older than this (s) stops the episode.
    pub read_timeout: f64,
    /// Episode time limit (s).
    pub episode_seconds: f64,
}

impl SafetySection {
    fn validate(&self) -> V {
        check::non_negative("safety.position_margin", &[self.position_margin])?;
        check::positive(
            "safety.max_joint_speed",
            &[
                self.max_joint_speed,
                self.pose_max_age,
                self.read_timeout,
                self.episode_seconds,
            ],
        )?;
        check::positive("safety.max_current", &self.max_current)?;
        check::finite("safety.workspace_min", &self.workspace_min)?;
        check::finite("safety.workspace_max", &self.workspace_max)?;
        if (0..3).any(|i| self.workspace_min[i] >= self.workspace_max[i]) {
            return check::err(
                "safety.workspace_min",
                "each minimum must be below its maximum",
            );
        }
        Ok(())
    }
}
