//! Observation layouts of docs/CONTRACT.md §3: sizes, the deployable observation's order and quaternion
//! sign, and the history's initialisation and continuity.

use calm::task::{DeployableObs, ObsHistory, Stage, HISTORY_K, OBS_D};
use nalgebra::{UnitQuaternion, Vector3};

fn obs(k: f64, rot: UnitQuaternion<f64>) -> DeployableObs {
    DeployableObs {
        q: [k; 6],
        qd: [k + 0.1; 6],
        current: [k + 0.2; 6],
        box_pos: [1.0, 2.0, 3.0],
        box_rot: rot,
        box_size: [0.5, 0.6, 0.7],
        prev_action: [k + 0.3; 6],
    }
}

#[test]
fn teacher_observation_sizes_follow_the_contract() {
    assert_eq!(
        [Stage::Reposition, Stage::Grasp, Stage::Lift].map(|s| s.teacher_obs_dim()),
        [53, 54, 57]
    );
    assert_eq!(Stage::Grasp.one_hot(), [0.0, 1.0, 0.0]);
    assert_eq!(OBS_D, 34);
}

#[test]
fn deployable_observation_order_and_quaternion_sign() {
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4);
    let neg = UnitQuaternion::new_unchecked(-r.into_inner()); // the same rotation, w < 0
    let a = obs(1.0, r).to_array();
    let b = obs(1.0, neg).to_array();
    assert_eq!(a, b, "q and -q must give one observation");
    assert!(a[21] > 0.0);
    assert!(
        (a[21] - (0.2f64).cos() as f32).abs() < 1e-6
            && (a[24] - (0.2f64).sin() as f32).abs() < 1e-6
    );
    assert_eq!(&a[0..6], &[1.0; 6]);
    assert_eq!(a[6], 1.1);
    assert_eq!(a[12], 1.2);
    assert_eq!(&a[18..21], &[1.0, 2.0, 3.0]);
    assert_eq!(&a[25..28], &[0.5, 0.6, 0.7]);
    assert_eq!(a[28], 1.3);
}

#[test]
fn history_starts_with_copies_and_slides_oldest_first() {
    let mut h = ObsHistory::new();
    assert!(h.flatten().is_none());
    let id = UnitQuaternion::identity();
    h.push(obs(0.0, id).to_array());
    let f = h.flatten().unwrap();
    assert_eq!(f.len(), HISTORY_K * OBS_D);
    assert!(
        f.chunks(OBS_D).all(|r| r[0] == 0.0),
        "filled with copies of the first observation"
    );
    for k in 1..=40 {
        h.push(obs(k as f64, id).to_array());
    }
    let f = h.flatten().unwrap();
    let firsts: Vec<f32> = f.chunks(OBS_D).map(|r| r[0]).collect();
    assert_eq!(firsts, (11..=40).map(|k| k as f32).collect::<Vec<_>>());
    h.reset();
    h.push(obs(7.0, id).to_array());
    assert!(h.flatten().unwrap().chunks(OBS_D).all(|r| r[0] == 7.0));
}
