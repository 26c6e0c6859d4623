//! Diagnostics: how much of a mapper's held-out error on one joint has the shape of a dry
//! friction it got wrong. For each model, the first-step error e = Î − I of joint J is fitted by
//! least squares on [1, s, s·|τ^sim|, τ^sim], s the sign of q̇^sim (0 below 5 mrad/s): a constant
//! offset, a friction offset, a friction that grows with the joint's torque (a load-dependent
//! friction) and a torque-constant error. Prints the coefficients (A, A, A/(N·m), A/(N·m)) and
//! the MAE before and after removing the fit (docs/MAPPER.md, "Load channels").
//! `cargo run --release --example friction_shape -- JOINT DATA.mcap MODEL_DIR...`
use calm::mapper::{load_model, MapperData};
use calm::record::paired::PairedRecording;
use nalgebra::{Matrix4, Vector4};
use std::path::Path;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 4 {
        eprintln!("usage: friction_shape JOINT DATA.mcap MODEL_DIR...");
        std::process::exit(2);
    }
    let j: usize = a[1].parse().expect("JOINT is 0..5");
    assert!(j < 6, "JOINT is 0..5");
    let rec = PairedRecording::load(Path::new(&a[2])).expect("a paired recording");
    let data = MapperData::from_recording(&rec);
    println!("{} joint {j}", a[2]);
    for dir in &a[3..] {
        let model = load_model(Path::new(dir)).expect("a mapper model folder");
        let wins = data.held_windows(model.span(), model.windows().1, 2);
        let pred = model.forecast_batch(&data.x, &wins);
        let rows: Vec<(Vector4<f64>, f64)> = wins
            .iter()
            .zip(&pred)
            .map(|(&t, p)| {
                let (qd, tau) = (data.x[t][18 + j], data.x[t][24 + j]);
                let s = if qd.abs() > 0.005 { qd.signum() } else { 0.0 };
                (
                    Vector4::new(1.0, s, s * tau.abs(), tau),
                    p[0][j] - data.y[t][j],
                )
            })
            .collect();
        let (mut ata, mut atb) = (Matrix4::zeros(), Vector4::zeros());
        for (x, e) in &rows {
            ata += x * x.transpose();
            atb += x * *e;
        }
        let c = ata.lu().solve(&atb).unwrap_or_default();
        let n = rows.len().max(1) as f64;
        let mae = rows.iter().map(|(_, e)| e.abs()).sum::<f64>() / n;
        let rest = rows.iter().map(|(x, e)| (e - c.dot(x)).abs()).sum::<f64>() / n;
        println!(
            "  {dir}: offset {:+.4}  friction {:+.4}  friction·|τ| {:+.5}  τ {:+.5}  MAE {mae:.4} -> {rest:.4} ({} windows)",
            c[0],
            c[1],
            c[2],
            c[3],
            rows.len()
        );
    }
}
