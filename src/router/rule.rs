//! The privileged router's rule: which teacher acts, from the privileged task state and the
//! active stage's own bookkeeping (paper § "Stage Conditioned Rollout Collection").
//!
//! - Forward: reposition → grasp when the reposition stage completes (the box settled in the
//!   grasp region for `task.settle_steps`), grasp → lift when the grasp stage completes (latched
//!   and held for `task.grasp_hold_steps`), lift → success when the box is held at h* for
//!   `task.lift_hold_steps`. Each teacher so starts from the states it was trained from (the
//!   previous stage's successful terminal states).
//! - Backward, against rapid switching only after `router.min_dwell_steps` in the stage and a
//!   loss that persists for `router.lost_steps`: grasp → reposition when the box leaves the grasp
//!   region by `router.region_hysteresis` × the region tolerance; lift → grasp when the grasp
//!   is lost (quality below `router.lost_grasp_quality`) with the box back on the table, and at
//!   once when the lift stage reports the grasp lost or the box dropped with the box standing on
//!   the table (in the air or tipped, that ends the episode).
//! - End: an unsafe state (excessive force, robot–table contact, the box tipped or out of the
//!   workspace) ends the episode; so does `router.max_steps`.

use serde::Serialize;

use crate::config::{RouterSection, TaskSection};
use crate::task::{Outcome, Stage, TaskState};

/// What the router decides after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// The same teacher acts next.
    Continue,
    /// The same teacher acts next, with its stage bookkeeping restarted (a stage time limit ran
    /// out, or the grasp teacher lost its grasp and approaches again).
    Restart,
    /// Another teacher acts next.
    Switch(Stage),
    /// The episode ends.
    End(End),
}

/// Why a routed episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum End {
    Success,
    Timeout,
    /// An unsafe or unrecoverable state (the stage outcome that reported it).
    Unsafe(Outcome),
}

/// The router's per-episode state.
#[derive(Debug, Clone, PartialEq)]
pub struct RouterState {
    pub stage: Stage,
    /// Steps since the active teacher took over.
    pub dwell: usize,
    /// Consecutive steps with the position lost (grasp) or the grasp lost (lift).
    pub lost: usize,
    /// Stages completed at least once: reposition, grasp, lift.
    pub reached: [bool; 3],
    pub switches: usize,
    pub steps: usize,
}

impl Default for RouterState {
    fn default() -> Self {
        RouterState {
            stage: Stage::Reposition,
            dwell: 0,
            lost: 0,
            reached: [false; 3],
            switches: 0,
            steps: 0,
        }
    }
}

/// The privileged signals the backward rules read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Signals {
    /// The box is outside the grasp region widened by the hysteresis.
    pub position_lost: bool,
    /// Grasp quality (0..1, opposed forces at the designated regions).
    pub grasp_quality: f64,
    /// Lowest box point above the table (m).
    pub clearance: f64,
    /// The box stands (tilt within the stages' tipping limit, 0.35 rad).
    pub upright: bool,
}

impl Signals {
    pub fn read(s: &TaskState, task: &TaskSection, router: &RouterSection) -> Self {
        let h = router.region_hysteresis;
        Signals {
            position_lost: s.eps_xy[0].abs() > h * task.region_tol_xy[0]
                || s.eps_xy[1].abs() > h * task.region_tol_xy[1]
                || s.yaw_err.abs() > h * task.yaw_tol,
            grasp_quality: s.grasp_quality(task.grasp_force),
            clearance: s.clearance,
            upright: s.tilt <= 0.35,
        }
    }
}

impl RouterState {
    /// Account one step: `out` is what the active stage's bookkeeping reported for it.
    pub fn decide(&mut self, r: &RouterSection, out: Option<Outcome>, sig: &Signals) -> Decision {
        self.steps += 1;
        self.dwell += 1;
        let d = match out {
            Some(
                o @ (Outcome::ExcessiveForce
                | Outcome::RobotTableContact
                | Outcome::BoxTipped
                | Outcome::BoxLeftRegion),
            ) => Decision::End(End::Unsafe(o)),
            Some(Outcome::Success) => {
                self.reached[self.stage.index()] = true;
                match self.stage {
                    Stage::Reposition => Decision::Switch(Stage::Grasp),
                    Stage::Grasp => Decision::Switch(Stage::Lift),
                    Stage::Lift => Decision::End(End::Success),
                }
            }
            // A lift that lost its box hands back to the grasp teacher only with the box standing
            // on the table again; in the air or tipped it is unrecoverable.
            Some(o @ (Outcome::GraspLost | Outcome::BoxDropped)) => match self.stage {
                Stage::Lift if sig.clearance < 0.01 && sig.upright => {
                    Decision::Switch(Stage::Grasp)
                }
                Stage::Lift => Decision::End(End::Unsafe(o)),
                _ => Decision::Restart,
            },
            Some(Outcome::Timeout) => Decision::Restart,
            None => self.backward(r, sig),
        };
        let d = match d {
            Decision::End(_) => d,
            _ if self.steps >= r.max_steps => Decision::End(End::Timeout),
            _ => d,
        };
        match d {
            Decision::Switch(to) => {
                self.stage = to;
                self.dwell = 0;
                self.lost = 0;
                self.switches += 1;
            }
            Decision::Restart => {
                self.dwell = 0;
                self.lost = 0;
            }
            Decision::Continue | Decision::End(_) => {}
        }
        d
    }

    fn backward(&mut self, r: &RouterSection, sig: &Signals) -> Decision {
        let lost = match self.stage {
            Stage::Reposition => false,
            Stage::Grasp => sig.position_lost,
            Stage::Lift => sig.grasp_quality < r.lost_grasp_quality && sig.clearance < 0.01,
        };
        self.lost = if lost { self.lost + 1 } else { 0 };
        if self.dwell >= r.min_dwell_steps && self.lost >= r.lost_steps {
            match self.stage {
                Stage::Grasp => return Decision::Switch(Stage::Reposition),
                Stage::Lift => return Decision::Switch(Stage::Grasp),
                Stage::Reposition => {}
            }
        }
        Decision::Continue
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> RouterSection {
        RouterSection {
            min_dwell_steps: 4,
            lost_steps: 2,
            region_hysteresis: 1.5,
            lost_grasp_quality: 0.3,
            max_steps: 50,
        }
    }

    const FINE: Signals = Signals {
        position_lost: false,
        grasp_quality: 0.9,
        clearance: 0.0,
        upright: true,
    };

    #[test]
    fn stages_advance_on_completion_and_the_lift_ends_the_episode() {
        let mut st = RouterState::default();
        let r = cfg();
        assert_eq!(st.decide(&r, None, &FINE), Decision::Continue);
        assert_eq!(
            st.decide(&r, Some(Outcome::Success), &FINE),
            Decision::Switch(Stage::Grasp)
        );
        assert_eq!(
            st.decide(&r, Some(Outcome::Success), &FINE),
            Decision::Switch(Stage::Lift)
        );
        assert_eq!(
            st.decide(&r, Some(Outcome::Success), &FINE),
            Decision::End(End::Success)
        );
        assert_eq!(st.reached, [true, true, true]);
        assert_eq!(st.switches, 2);
    }

    #[test]
    fn a_lost_position_hands_back_only_after_dwell_and_persistence() {
        let r = cfg();
        let mut st = RouterState {
            stage: Stage::Grasp,
            ..Default::default()
        };
        let lost = Signals {
            position_lost: true,
            ..FINE
        };
        // Dwell 1..3: too early even though the loss persists.
        for _ in 0..3 {
            assert_eq!(st.decide(&r, None, &lost), Decision::Continue);
        }
        // A single good step resets the persistence.
        assert_eq!(st.decide(&r, None, &FINE), Decision::Continue);
        assert_eq!(st.decide(&r, None, &lost), Decision::Continue);
        assert_eq!(
            st.decide(&r, None, &lost),
            Decision::Switch(Stage::Reposition)
        );
        assert_eq!(st.dwell, 0);
    }

    #[test]
    fn a_lost_grasp_in_the_lift_returns_to_the_grasp_teacher() {
        let r = cfg();
        let mut st = RouterState {
            stage: Stage::Lift,
            dwell: 10,
            ..Default::default()
        };
        // Low quality while the box is in the air is not a hand-back (the lift teacher holds).
        let weak_up = Signals {
            grasp_quality: 0.1,
            clearance: 0.1,
            ..FINE
        };
        for _ in 0..5 {
            assert_eq!(st.decide(&r, None, &weak_up), Decision::Continue);
        }
        // Dropped but still in the air (or tipped): unrecoverable.
        let mut in_air = st.clone();
        assert_eq!(
            in_air.decide(&r, Some(Outcome::BoxDropped), &weak_up),
            Decision::End(End::Unsafe(Outcome::BoxDropped))
        );
        let tipped = Signals {
            upright: false,
            ..FINE
        };
        assert_eq!(
            st.clone().decide(&r, Some(Outcome::GraspLost), &tipped),
            Decision::End(End::Unsafe(Outcome::GraspLost))
        );
        // Back on the table and standing: the grasp teacher takes over.
        assert_eq!(
            st.decide(&r, Some(Outcome::BoxDropped), &FINE),
            Decision::Switch(Stage::Grasp)
        );
        // The grasp teacher losing its grasp restarts its approach.
        assert_eq!(
            st.decide(&r, Some(Outcome::GraspLost), &FINE),
            Decision::Restart
        );
    }

    #[test]
    fn unsafe_states_and_the_time_limit_end_the_episode() {
        let r = cfg();
        let mut st = RouterState::default();
        assert_eq!(
            st.decide(&r, Some(Outcome::ExcessiveForce), &FINE),
            Decision::End(End::Unsafe(Outcome::ExcessiveForce))
        );
        let mut st = RouterState::default();
        let mut last = Decision::Continue;
        for _ in 0..r.max_steps {
            last = st.decide(&r, None, &FINE);
        }
        assert_eq!(last, Decision::End(End::Timeout));
        assert_eq!(st.steps, r.max_steps);
    }
}
