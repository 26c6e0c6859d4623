//! [`JointLimiter`]: a [`Hardware`] wrapping another and clamping every command into joint
//! limits before the wrapped robot sees it, counting what it clamped.

use super::{CheckedCommand, Hardware, HardwareError, HardwareState, JointCommand};
use crate::robot::{JointLimits, Joints, DOF};

/// Clamps positions into `[lower, upper]` and velocities into `±velocity` per joint.
pub struct JointLimiter<H> {
    inner: H,
    limits: [JointLimits; DOF],
    clamped: u64,
}

impl<H: Hardware> JointLimiter<H> {
    pub fn new(inner: H, limits: [JointLimits; DOF]) -> Self {
        JointLimiter {
            inner,
            limits,
            clamped: 0,
        }
    }
    /// Commands that had at least one value clamped so far.
    pub fn clamped(&self) -> u64 {
        self.clamped
    }
    pub fn inner(&self) -> &H {
        &self.inner
    }
    pub fn into_inner(self) -> H {
        self.inner
    }
}

impl<H: Hardware> Hardware for JointLimiter<H> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn period(&self) -> f64 {
        self.inner.period()
    }
    fn apply(&mut self, cmd: &CheckedCommand) -> Result<HardwareState, HardwareError> {
        let l = &self.limits;
        let q: Joints = std::array::from_fn(|j| cmd.q[j].clamp(l[j].lower, l[j].upper));
        let qd: Joints = std::array::from_fn(|j| cmd.qd[j].clamp(-l[j].velocity, l[j].velocity));
        if q != cmd.q || qd != cmd.qd {
            self.clamped += 1;
        }
        self.inner
            .apply(&CheckedCommand::new(JointCommand { q, qd })?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot that remembers the last command it was given.
    struct Dummy {
        last: Option<JointCommand>,
    }

    impl Hardware for Dummy {
        fn name(&self) -> &str {
            "dummy"
        }
        fn period(&self) -> f64 {
            0.002
        }
        fn apply(&mut self, cmd: &CheckedCommand) -> Result<HardwareState, HardwareError> {
            self.last = Some(**cmd);
            Ok(HardwareState {
                time: 0.0,
                q: cmd.q,
                qd: cmd.qd,
                current: [0.0; DOF],
            })
        }
    }

    fn limits() -> [JointLimits; DOF] {
        [JointLimits {
            lower: -1.0,
            upper: 2.0,
            velocity: 0.5,
            effort: 10.0,
        }; DOF]
    }

    #[test]
    fn commands_inside_the_limits_pass_unchanged() {
        let mut h = JointLimiter::new(Dummy { last: None }, limits());
        let cmd = JointCommand {
            q: [0.5, -0.9, 1.9, 0.0, 1.0, -0.5],
            qd: [0.1, -0.4, 0.0, 0.2, 0.0, 0.49],
        };
        h.exchange(&cmd).unwrap();
        assert_eq!(h.inner().last, Some(cmd));
        assert_eq!(h.clamped(), 0);
    }

    #[test]
    fn commands_outside_are_clamped_and_counted() {
        let mut h = JointLimiter::new(Dummy { last: None }, limits());
        let cmd = JointCommand {
            q: [3.0, -5.0, 0.0, 0.0, 0.0, 0.0],
            qd: [0.0, 0.0, 9.0, -9.0, 0.0, 0.0],
        };
        let st = h.exchange(&cmd).unwrap();
        assert_eq!(st.q[..2], [2.0, -1.0]);
        assert_eq!(h.inner().last.unwrap().qd[2..4], [0.5, -0.5]);
        assert_eq!(h.clamped(), 1);
    }

    #[test]
    fn non_finite_commands_never_reach_the_robot() {
        let mut h = JointLimiter::new(Dummy { last: None }, limits());
        let mut cmd = JointCommand {
            q: [0.0; DOF],
            qd: [0.0; DOF],
        };
        cmd.q[4] = f64::NAN;
        let e = h.exchange(&cmd).unwrap_err();
        assert!(
            matches!(
                e,
                HardwareError::BadCommand {
                    what: "q",
                    index: 4,
                    ..
                }
            ),
            "{e}"
        );
        assert!(h.inner().last.is_none());
    }
}
