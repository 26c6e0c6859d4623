//! Actuator effects the nominal simulator does not model (docs/CONTRACT.md §5): the effects-file format,
//! the effect models, and the drive gains that turn torque into motor current.

mod drive;
mod effects;
pub mod models;

pub use drive::drive_gains;
pub use effects::{Effect, EffectKind, Effects, EffectsError, Sign};
