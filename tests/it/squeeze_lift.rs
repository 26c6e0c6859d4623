//! Feasibility of the CALM lift in this simulator: a scripted whole-arm squeeze between the
//! upper-arm link and wrist 3 lifts the large paper box ≥ 0.20 m for 5 s, and fails without
//! friction (so the check is not vacuous).

use calm::config::Config;
use calm::sim::Env;
use calm::task::squeeze_lift::{run_squeeze_lift, squeeze_lift_config};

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
