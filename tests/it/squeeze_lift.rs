//! Feasibility of the CALM lift in this simulator: a scripted whole-arm squeeze between the
//! upper-arm link and wrist 3 lifts the large paper box ≥ 0.20 m for 5 s, and fails without
//! friction (so the check is not vacuous).

use calm::config::Config;
use calm::sim::Env;
use calm::task::squeeze_lift::{
    run_squeeze_lift, run_squeeze_lift_for, squeeze_lift_config, squeeze_lift_config_for, Layout,
    PaperBox,
};

fn lift(profile: &str, mass: f64, friction: f64) -> calm::task::squeeze_lift::LiftOutcome {
    let cfg = squeeze_lift_config(&Config::profile(profile).unwrap(), mass, friction);
    let mut env = Env::new(&cfg, 0).unwrap();
    run_squeeze_lift(&mut env, 12.0, |_, _| Ok(())).unwrap()
}

#[test]
fn scripted_squeeze_lifts_the_large_box_for_five_seconds() {
    for profile in ["quick", "paper"] {
        for mass in [0.3, 1.0] {
            let o = lift(profile, mass, 0.5);
            assert!(o.success, "{profile} {mass} kg: {o:?}");
            assert!(o.max_clearance >= 0.2 && o.longest_hold_s >= 5.0);
            assert_eq!(o.robot_table_contact_steps, 0, "{profile} {mass} kg");
            assert!(
                o.squeeze_n > 5.0,
                "the box is held by the squeeze, not resting on something"
            );
        }
    }
}

#[test]
fn without_friction_the_squeeze_cannot_lift() {
    let o = lift("quick", 0.5, 0.0);
    assert!(!o.success, "{o:?}");
    assert!(o.max_clearance < 0.2, "{o:?}");
}

#[test]
fn scripted_squeeze_lifts_the_small_box_too() {
    // The paper's second box (26 × 18.5 × 15.5 cm) standing on end: the same squeeze, moved
    // sideways so that wrist 3 presses inside its edge.
    let layout = Layout::of(PaperBox::Small);
    assert_eq!(layout.size, [0.185, 0.155, 0.26]);
    for profile in ["quick", "paper"] {
        for mass in [0.3, 1.0] {
            let cfg =
                squeeze_lift_config_for(&Config::profile(profile).unwrap(), &layout, mass, 0.5);
            let mut env = Env::new(&cfg, 0).unwrap();
            let o = run_squeeze_lift_for(&mut env, &layout, 12.0, |_, _| Ok(())).unwrap();
            assert!(o.success, "{profile} {mass} kg: {o:?}");
            assert_eq!(o.robot_table_contact_steps, 0, "{profile} {mass} kg");
            assert_eq!(o.unintended_contact_steps, 0, "{profile} {mass} kg: {o:?}");
            assert!(o.squeeze_n > 5.0, "{o:?}");
        }
    }
    // At the large box's place the small box is missed by wrist 3 (the check is not vacuous).
    let mut off = layout;
    off.xy = Layout::of(PaperBox::Large).xy;
    let cfg = squeeze_lift_config_for(&Config::profile("quick").unwrap(), &off, 0.5, 0.5);
    let mut env = Env::new(&cfg, 0).unwrap();
    let o = run_squeeze_lift_for(&mut env, &off, 12.0, |_, _| Ok(())).unwrap();
    assert!(!o.success, "{o:?}");
}
