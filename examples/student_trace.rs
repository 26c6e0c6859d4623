//! Where a student's episodes end (diagnostics): the student acts as in `calm eval`, the routed
//! teachers label every step, and each finished episode prints its start, end, length, the
//! mean and largest student–teacher action gap, the step of the largest gap, whether the arm
//! was in the push posture (elbow below −0.4 rad) and the lowest link above the table.
//! `cargo run --release --example student_trace -- CONFIG STUDENT R G L EPISODES SEED`

use std::path::Path;

use calm::config::Config;
use calm::demos::{ObservedBatch, ObserverSettings};
use calm::router::act;
use calm::student::{act_on, load_student};
use calm::task::teacher::load_teacher;
use calm::task::{ObsHistory, Stage, TeacherPolicy};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let cfg = Config::load(Path::new(&a[1])).unwrap();
    let (net, spec) = load_student(Path::new(&a[2])).unwrap();
    let mut ts: Vec<_> = (0..3)
        .map(|k| load_teacher(Path::new(&a[3 + k]), Stage::ALL[k]).unwrap())
        .collect();
    let episodes: usize = a[6].parse().unwrap();
    let seed: u64 = a[7].parse().unwrap();
    let n = 16.min(episodes);
    let settings = ObserverSettings {
        current: spec.current,
        mapper: spec.mapper.as_deref().map(Path::new),
        latency: cfg.demos.pose_latency_steps,
        twin: None,
    };
    let mut ob = ObservedBatch::new(&cfg, n, seed, 0, 0, settings).unwrap();
    let mut hist = vec![ObsHistory::new(); n];
    // Per env: (sum of gaps, steps, max gap, step of max, push steps, min link height).
    let mut acc = vec![(0.0f64, 0usize, 0.0f64, 0usize, 0usize, f64::INFINITY); n];
    let mut count = 0;
    println!(
        "idx family start_dx start_dy end stage steps mean_gap max_gap at push_steps min_link_z"
    );
    while count < episodes {
        let obs = ob.observe();
        if std::env::var("TRACE0").is_ok() && acc[0].1 < 3 {
            eprintln!(
                "obs {} {:?}",
                acc[0].1,
                obs[0].map(|v| (v * 1000.0).round() / 1000.0)
            );
        }
        for (h, o) in hist.iter_mut().zip(obs) {
            h.push(o);
        }
        let (actions, _) = act_on(&net, &spec, &hist);
        let [r, g, l] = &mut ts[..] else {
            unreachable!()
        };
        let mut tp: [&mut dyn TeacherPolicy; 3] = [r, g, l];
        let labels = act(ob.batch(), &mut tp).unwrap();
        for i in 0..n {
            let gap = actions[i]
                .iter()
                .zip(&labels[i])
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt();
            let e = &mut acc[i];
            if i == 0 && std::env::var("TRACE0").is_ok() && e.1 < 40 {
                eprintln!(
                    "step {} gap {:.3} student {:?} teacher {:?}",
                    e.1,
                    gap,
                    actions[i].map(|v| (v * 100.0).round() / 100.0),
                    labels[i].map(|v| (v * 100.0).round() / 100.0)
                );
            }
            e.0 += gap;
            e.1 += 1;
            if gap > e.2 {
                e.2 = gap;
                e.3 = e.1;
            }
            let q = ob.batch().states()[i].q;
            e.4 += (q[2] < -0.4) as usize;
            let w = ob.batch().envs()[i].world();
            let z = w
                .link_poses()
                .iter()
                .skip(2)
                .map(|p| p.translation.z)
                .fold(f64::INFINITY, f64::min);
            e.5 = e.5.min(z);
        }
        for f in ob.step(&actions).unwrap() {
            hist[f.env].reset();
            let e = std::mem::replace(&mut acc[f.env], (0.0, 0, 0.0, 0, 0, f64::INFINITY));
            if (f.index as usize) < episodes {
                count += 1;
                println!(
                    "{} {} {:.3} {:.3} {:?} {:?} {} {:.3} {:.3} {} {} {:.3}",
                    f.index,
                    f.family,
                    f.start_xy[0],
                    f.start_xy[1],
                    f.end,
                    f.stage,
                    f.steps,
                    e.0 / e.1.max(1) as f64,
                    e.2,
                    e.3,
                    e.4,
                    e.5
                );
            }
        }
    }
}
