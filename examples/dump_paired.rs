//! Dumps a paired recording as CSV (t, cmd_q, cmd_qd, sim_q, sim_qd, sim_tau, hw_q, hw_qd,
//! hw_current) for offline analysis. `cargo run --release --example dump_paired -- IN.mcap OUT.csv`
use calm::record::paired::PairedRecording;
use std::io::Write;
use std::path::Path;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rec = PairedRecording::load(Path::new(&a[1])).expect("load");
    let mut out = std::io::BufWriter::new(std::fs::File::create(&a[2]).expect("create"));
    for s in &rec.samples {
        let mut row = vec![s.t];
        for v in [
            &s.cmd_q,
            &s.cmd_qd,
            &s.sim_q,
            &s.sim_qd,
            &s.sim_tau,
            &s.hw_q,
            &s.hw_qd,
            &s.hw_current,
        ] {
            row.extend_from_slice(v);
        }
        let line: Vec<String> = row.iter().map(|v| format!("{v:.9e}")).collect();
        writeln!(out, "{}", line.join(",")).unwrap();
    }
}
