//! Observation layouts of docs/CONTRACT.md §3: the teacher sizes, and the deployable observation o^D
//! (34 values) with its one-second history, identical in simulation and on hardware.

use nalgebra::UnitQuaternion;

/// Teacher core: q, q̇, previous action, normalised τ^sim, normalised box size.
pub const CORE_DIM: usize = 27;
/// Privileged part up to the stage terms ξ (27..51).
pub const PRIVILEGED_BASE: usize = 51;
/// o^R = base + [sin 4ε^ψ, cos 4ε^ψ].
pub const OBS_R: usize = PRIVILEGED_BASE + 2;
/// o^G = base + [χ^G, ñ_hold, ñ_loss].
pub const OBS_G: usize = PRIVILEGED_BASE + 3;
/// o^L = base + [γ, κ, ñ_confirm, ñ_loss, ñ_hold, 𝟙[h ≥ h*]].
pub const OBS_L: usize = PRIVILEGED_BASE + 6;
/// Offsets into the teacher observation (docs/CONTRACT.md §3), for the scripted controllers.
pub(super) mod at {
    /// Joint positions q (6).
    pub const Q: usize = 0;
    /// Normalised box dimensions (3).
    pub const SIZE: usize = 24;
    /// Wrist-3 region in the box frame (3, m).
    pub const P_W: usize = 27;
    /// Upper-arm region in the box frame (3, m).
    pub const P_U: usize = 30;
    /// Normalised box clearance.
    pub const H: usize = 39;
    /// Normalised planar target error (2).
    pub const EPS: usize = 40;
    /// Normalised contact force from wrist 3, box frame (3).
    pub const F_W: usize = 42;
    /// Normalised contact force from the upper arm, box frame (3).
    pub const F_U: usize = 45;
    /// Stage terms ξ.
    pub const XI: usize = super::PRIVILEGED_BASE;
}

/// Deployable observation o^D.
pub const OBS_D: usize = 34;
/// History length of the student (one second at 30 Hz).
pub const HISTORY_K: usize = 30;

/// The three stages, in the one-hot order `[R, G, L]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Reposition,
    Grasp,
    Lift,
}

impl Stage {
    pub const ALL: [Stage; 3] = [Stage::Reposition, Stage::Grasp, Stage::Lift];
    pub fn index(self) -> usize {
        match self {
            Stage::Reposition => 0,
            Stage::Grasp => 1,
            Stage::Lift => 2,
        }
    }
    pub fn one_hot(self) -> [f32; 3] {
        let mut v = [0.0; 3];
        v[self.index()] = 1.0;
        v
    }
    /// The stage whose successful terminal states this stage starts from (none for reposition).
    pub fn previous(self) -> Option<Stage> {
        match self {
            Stage::Reposition => None,
            Stage::Grasp => Some(Stage::Reposition),
            Stage::Lift => Some(Stage::Grasp),
        }
    }
    /// Size of this stage's privileged teacher observation.
    pub fn teacher_obs_dim(self) -> usize {
        match self {
            Stage::Reposition => OBS_R,
            Stage::Grasp => OBS_G,
            Stage::Lift => OBS_L,
        }
    }
}

/// One deployable observation, in SI units before the saved normalisation is applied.
#[derive(Debug, Clone, PartialEq)]
pub struct DeployableObs {
    pub q: [f64; 6],
    pub qd: [f64; 6],
    /// Normalised current Ĩ (mapper prediction in simulation, measured current on hardware).
    pub current: [f64; 6],
    /// Estimated box position in the task frame.
    pub box_pos: [f64; 3],
    /// Estimated box orientation in the task frame.
    pub box_rot: UnitQuaternion<f64>,
    /// Normalised box dimensions s̃_b.
    pub box_size: [f64; 3],
    /// Previous executed action.
    pub prev_action: [f64; 6],
}

impl DeployableObs {
    /// The 34 values in the order of docs/CONTRACT.md §3; the quaternion as `[w, x, y, z]` with w ≥ 0 (q and −q are
    /// the same rotation; the sign is fixed so that the policy sees one of them).
    pub fn to_array(&self) -> [f32; OBS_D] {
        let mut v = [0.0f32; OBS_D];
        let put = |v: &mut [f32; OBS_D], at: usize, xs: &[f64]| {
            for (k, x) in xs.iter().enumerate() {
                v[at + k] = *x as f32;
            }
        };
        put(&mut v, 0, &self.q);
        put(&mut v, 6, &self.qd);
        put(&mut v, 12, &self.current);
        put(&mut v, 18, &self.box_pos);
        let c = self.box_rot.coords; // [x, y, z, w]
        let s = if c[3] < 0.0 { -1.0 } else { 1.0 };
        put(&mut v, 21, &[s * c[3], s * c[0], s * c[1], s * c[2]]);
        put(&mut v, 25, &self.box_size);
        put(&mut v, 28, &self.prev_action);
        v
    }
}

/// The last K deployable observations, oldest first; at an episode start it is filled with
/// copies of the first observation, and it stays continuous across teacher switches.
#[derive(Debug, Clone)]
pub struct ObsHistory {
    rows: Vec<[f32; OBS_D]>,
    head: usize,
    filled: bool,
}

impl Default for ObsHistory {
    fn default() -> Self {
        Self::new()
    }
}

static ZERO_ROW: [f32; OBS_D] = [0.0; OBS_D];

impl ObsHistory {
    pub fn new() -> Self {
        ObsHistory {
            rows: vec![[0.0; OBS_D]; HISTORY_K],
            head: 0,
            filled: false,
        }
    }
    /// Forget everything (episode start); the next push fills the whole history.
    pub fn reset(&mut self) {
        self.filled = false;
    }
    pub fn push(&mut self, o: [f32; OBS_D]) {
        if !self.filled {
            self.rows.iter_mut().for_each(|r| *r = o);
            self.head = 0;
            self.filled = true;
        } else {
            self.rows[self.head] = o;
            self.head = (self.head + 1) % HISTORY_K;
        }
    }
    /// The K rows, oldest first (zeros before the first push); no allocation.
    pub fn oldest_first(&self) -> impl Iterator<Item = &[f32; OBS_D]> + '_ {
        let zero: &[f32; OBS_D] = &ZERO_ROW;
        (0..HISTORY_K).map(move |i| {
            if self.filled {
                &self.rows[(self.head + i) % HISTORY_K]
            } else {
                zero
            }
        })
    }
    /// `[K · 34]`, oldest first; `None` before the first push.
    pub fn flatten(&self) -> Option<Vec<f32>> {
        self.filled.then(|| {
            (0..HISTORY_K)
                .flat_map(|i| self.rows[(self.head + i) % HISTORY_K])
                .collect()
        })
    }
}
