//! Drive gains: joint torque per motor ampere (N·m/A), per model and joint.
//!
//! UR publishes no torque constants. docs/ROBOT.md gives values identified on a real UR10e
//! (10.0, 10.7, 8.5, 9.0, 9.5, 10.1 N·m/A) and ~8–11 N·m/A as the plausible range for the big
//! joints. We use the UR10e figures for the UR10e, and for the smaller arms values in that range
//! scaled so that their documented current magnitudes come out (a UR3e shoulder swing reaching
//! ±2.5 A; wrists under 1 A). These are assumptions of the model, not measurements; the gap
//! diagnosis reports a fitted slope that departs from them as a `torque_constant` finding.

use crate::robot::{ModelName, DOF};

pub fn drive_gains(model: ModelName) -> [f64; DOF] {
    match model {
        ModelName::Ur10e => [10.0, 10.7, 8.5, 9.0, 9.5, 10.1],
        ModelName::Ur7e => [9.6, 9.6, 8.8, 6.0, 6.0, 6.0],
        ModelName::Ur3e => [8.0, 8.0, 7.0, 4.0, 4.0, 4.0],
    }
}
