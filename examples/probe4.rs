use calm::collect::trajectory::lowest_point;
use calm::robot::{ModelName, RobotModel};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
fn main() {
    let m = RobotModel::builtin(ModelName::Ur7e);
    let home = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0];
    println!("home low {:.3} flange {:?}", lowest_point(&m, &Isometry3::identity(), &home), m.flange_pose(&home).translation.vector);
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let p = Isometry3::from_parts(Translation3::new(0.45, 0.0, 0.4), down);
    match m.inverse_kinematics(&p, &home) { Ok(s) => { for q in s.iter().take(3) { println!("{:?} low {:.3}", q.map(|v| (v*100.0).round()/100.0), lowest_point(&m, &Isometry3::identity(), q)); } }, Err(e) => println!("{e}") }
}
