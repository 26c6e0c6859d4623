//! Diagnostics: where a mapper's held-out (or, with `train`, training) error lies, per joint:
//! moving vs still, time since a stop or start, commanded speed, and commanded travel since the
//! last direction reversal (how the friction state was found to matter).
//! `cargo run --release --example mapper_residuals -- DATA.mcap MODEL_DIR [train]`
use calm::mapper::{load_model, MapperData};
use calm::record::paired::PairedRecording;
use std::path::Path;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rec = PairedRecording::load(Path::new(&a[1])).unwrap();
    let data = MapperData::from_recording(&rec);
    let model = load_model(Path::new(&a[2])).unwrap();
    let (span, f) = (model.span(), model.windows().1);
    let wins = if a.get(3).map(|s| s == "train").unwrap_or(false) {
        data.train_windows(span, f, 1)
    } else {
        data.held_windows(span, f, 1)
    };
    let pred = model.forecast_batch(&data.x, &wins);
    // time since command velocity was last zero (per joint)
    let n = data.len();
    let mut since_move = vec![[0usize; 6]; n];
    let mut since_stop = vec![[0usize; 6]; n];
    for k in 1..n {
        for j in 0..6 {
            let moving = data.x[k][6 + j].abs() > 1e-9;
            since_move[k][j] = if moving { 0 } else { since_move[k - 1][j] + 1 };
            since_stop[k][j] = if moving { since_stop[k - 1][j] + 1 } else { 0 };
        }
    }
    // commanded travel since the last direction reversal (play-operator view)
    let mut travel = vec![[0.0f64; 6]; n];
    let mut anchor = data.x[0];
    let mut dir = [0.0f64; 6];
    for k in 1..n {
        for j in 0..6 {
            let dq = data.x[k][j] - data.x[k - 1][j];
            if dq.abs() > 1e-12 && dq.signum() != dir[j] {
                dir[j] = dq.signum();
                anchor[j] = data.x[k - 1][j];
            }
            travel[k][j] = (data.x[k][j] - anchor[j]).abs();
        }
    }
    // Mean first-step error of joint j over the windows ending where `select(t)` holds
    // (absolute, or signed for the bias), and how many there were.
    let mean_err = |j: usize, signed: bool, select: &dyn Fn(usize) -> bool| {
        let (mut s, mut c) = (0.0, 0usize);
        for (&t, p) in wins.iter().zip(&pred) {
            if select(t) {
                let e = p[0][j] - data.y[t][j];
                s += if signed { e } else { e.abs() };
                c += 1;
            }
        }
        (s / c.max(1) as f64, c)
    };
    for j in 0..6 {
        let mut line = format!("joint {j}:");
        for (lo, hi, name) in [
            (0usize, 0usize, "moving"),
            (1, 12, "still 0-0.1s"),
            (13, 36, "still 0.1-0.3s"),
            (37, 1_000_000, "still >0.3s"),
        ] {
            let (m, c) = mean_err(j, false, &|t| (lo..=hi).contains(&since_move[t][j]));
            line += &format!("  {name}: {m:.3} A (n {c})");
        }
        println!("{line}  total {:.3}", mean_err(j, false, &|_| true).0);
        let mut l2 = String::from("   moving, steps since start:");
        for (lo, hi) in [(1usize, 12usize), (13, 36), (37, 1_000_000)] {
            let (m, c) = mean_err(j, false, &|t| (lo..=hi).contains(&since_stop[t][j]));
            l2 += &format!(" [{lo}-{hi}] {m:.3} (n {c})");
        }
        println!("{l2}");
        let mut l3 = String::from("   moving, by |qd_cmd| [rad/s]:");
        for (lo, hi) in [
            (0.0, 0.003),
            (0.003, 0.01),
            (0.01, 0.03),
            (0.03, 0.1),
            (0.1, 10.0),
        ] {
            let (m, c) = mean_err(j, false, &|t| {
                let v = data.x[t][6 + j].abs();
                v > 1e-9 && (lo..hi).contains(&v)
            });
            l3 += &format!(" [{lo}-{hi}) {m:.3} (n {c})");
        }
        println!("{l3}");
        let mut l4 = String::from("   by commanded travel since reversal [mrad]:");
        for (lo, hi) in [
            (0.0, 1.0),
            (1.0, 3.0),
            (3.0, 10.0),
            (10.0, 30.0),
            (30.0, 1e9),
        ] {
            let (m, c) = mean_err(j, false, &|t| (lo..hi).contains(&(travel[t][j] * 1000.0)));
            l4 += &format!(" [{lo}-{hi}) {m:.3} (n {c})");
        }
        println!("{l4}");
        let mut taus: Vec<f64> = wins.iter().map(|&t| data.x[t][24 + j]).collect();
        taus.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| taus[((taus.len() - 1) as f64 * f) as usize];
        let edges = [q(0.0) - 1.0, q(0.2), q(0.4), q(0.6), q(0.8), q(1.0) + 1.0];
        let mut l5 = String::from("   mean signed error by τ^sim quintile:");
        for w in edges.windows(2) {
            let (m, _) = mean_err(j, true, &|t| (w[0]..w[1]).contains(&data.x[t][24 + j]));
            l5 += &format!(" [{:.1},{:.1}) {m:+.3}", w[0], w[1]);
        }
        println!("{l5}");
    }
}
