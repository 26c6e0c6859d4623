use calm::config::Config;
use calm::robot::{ModelName, RobotModel};
use calm::sim::{EpisodeParams, SimWorld};
fn main() {
    let mut c = Config::profile("quick").unwrap();
    c.scene.table_center_xy = [4.0, 4.0];
    c.scene.box_xy = [4.0, 4.0];
    c.randomization.enabled = false;
    if let Ok(v) = std::env::var("PDS") { c.sim.pd_substeps = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("SUBS") { c.sim.substeps = v.parse().unwrap(); }
    let model = RobotModel::builtin(ModelName::Ur7e);
    let mut w = SimWorld::new(&c, &model, EpisodeParams::nominal(&c, 0)).unwrap();
    let q0 = c.sim.home_q;
    let (amp, f) = (0.3, 0.5);
    let om = 2.0 * std::f64::consts::PI * f;
    let mut sq = [[0.0; 6]; 2];
    let mut maxe = [0.0f64; 6];
    for k in 0..960 {
        let t = (k + 1) as f64 / 120.0;
        let only: usize = std::env::var("ONLY").map(|v| v.parse().unwrap()).unwrap_or(99);
        let on = |i: usize| if only == 99 || only == i { 1.0 } else { 0.0 };
        let q: [f64; 6] = std::array::from_fn(|i| q0[i] + on(i) * amp * (om * t).sin());
        let qd: [f64; 6] = std::array::from_fn(|i| on(i) * amp * om * (om * t).cos());
        w.set_joint_targets(&q, &qd);
        w.step();
        if k % 30 == 0 { println!("t={t:.2} e1={:.4} tau={:?} g={:?}", w.q()[1]-q[1], w.tau().map(|v| v.round()), model.gravity_torque(w.q(), None).map(|v| v.round())); }
        for i in 0..6 { let e = w.q()[i] - q[i]; sq[(k >= 120) as usize][i] += e * e; if k >= 120 { maxe[i] = maxe[i].max(e.abs()); } }
    }
    println!("first 1s rms {:?}", sq[0].map(|s| (s / 120.0f64).sqrt()));
    println!("after    rms {:?}", sq[1].map(|s| (s / 840.0f64).sqrt()));
    println!("after    max {:?}", maxe);
}
