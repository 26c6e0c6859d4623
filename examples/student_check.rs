//! A student on its own demonstrations (diagnostics): for the first steps of demo episodes,
//! the stored teacher action against the student's action on the stored o^D history.
//! `cargo run --release --example student_check -- STUDENT DEMOS EPISODE STEPS`

use std::path::Path;

use calm::demos::DemoSet;
use calm::student::{act_on, load_student};
use calm::task::ObsHistory;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (net, spec) = load_student(Path::new(&a[1])).unwrap();
    let set = DemoSet::load(Path::new(&a[2])).unwrap();
    let e: usize = a[3].parse().unwrap();
    let steps: usize = a[4].parse().unwrap();
    let ep = &set.episodes[e];
    let mut h = ObsHistory::new();
    for t in 0..steps.min(ep.obs.len()) {
        h.push(ep.obs[t]);
        if t < 3 {
            println!(
                "obs {t} {:?}",
                ep.obs[t].map(|v| (v * 1000.0).round() / 1000.0)
            );
        }
        let (act, _) = act_on(&net, &spec, std::slice::from_ref(&h));
        let r = |v: f64| (v * 100.0).round() / 100.0;
        println!(
            "step {t} stage {} stored {:?} student {:?}",
            ep.stages[t],
            ep.actions[t].map(|v| r(v as f64)),
            act[0].map(r)
        );
    }
}
