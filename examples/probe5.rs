use calm::actuator::Effects;
use calm::collect::replay_config;
use calm::config::Config;
use calm::hardware::{Hardware, JointCommand};
use calm::record::paired::PairedRecording;
use calm::robot::ModelName;
use calm::twin::Twin;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rec = PairedRecording::load(std::path::Path::new(&a[1])).unwrap();
    let fx = Effects::load(std::path::Path::new(&a[2])).unwrap();
    let cfg = Config::profile("quick").unwrap();
    let start_home = a.get(3).is_some();
    let home = if start_home { cfg.sim.home_q } else { rec.samples[0].cmd_q };
    let rcfg = replay_config(&cfg, ModelName::Ur7e, home);
    let mut tw = Twin::new(&rcfg, fx, 0).unwrap();
    let mut err = [0.0; 6];
    for s in &rec.samples {
        let st = tw.exchange(&JointCommand { q: s.cmd_q, qd: s.cmd_qd }).unwrap();
        for j in 0..6 { err[j] += (st.current[j] - s.hw_current[j]).abs(); }
    }
    println!("resim MAE vs hw: {:?}", err.map(|e| e / rec.samples.len() as f64));
}
