use calm::config::Config;
use calm::robot::{ModelName, RobotModel};
use calm::sim::{EpisodeParams, SimWorld};
fn main() {
    let mut c = Config::profile("quick").unwrap();
    c.scene.table_center_xy = [4.0, 4.0];
    c.scene.box_xy = [4.0, 4.0];
    c.randomization.enabled = false;
    c.sim.sleeping = false;
    if let Ok(v) = std::env::var("PDS") { c.sim.pd_substeps = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("SUBS") { c.sim.substeps = v.parse().unwrap(); }
    c.sim.home_q = [0.0, -1.488, 1.08, 1.58, 1.836, -0.3675];
    let model = RobotModel::builtin(ModelName::Ur7e);
    let mut w = SimWorld::new(&c, &model, EpisodeParams::nominal(&c, 0)).unwrap();
    let q0 = c.sim.home_q;
    println!("M diag = {:?}", (0..6).map(|i| model.mass_matrix(&q0, None)[(i,i)]).collect::<Vec<_>>());
    w.set_joint_targets(&q0, &[0.0; 6]);
    println!("before {:?}", w.engine_dof_params());
    w.step();
    println!("after {:?}", w.engine_dof_params());
    for k in 0..720 {
        w.step();
        if k % 12 == 11 && k < 50 {
            let g = model.gravity_torque(w.q(), None);
            println!("t={:.2} q0={:.6} qd={:?}\n tau={:?}\n g  ={:?}", w.time(), w.q()[0], w.qd().map(|v| (v*1e4).round()/1e4), w.tau().map(|v| (v*1e3).round()/1e3), g.map(|v| (v*1e3).round()/1e3));
        }
    }
}
#[allow(dead_code)]
fn _unused() {}
