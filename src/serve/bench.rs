//! `calm bench rtde`: the 500 Hz driver loop against the served twin on loopback — the period
//! between consecutive state packages as the driver sees them (mean, p50, p99, jitter) and the
//! round trip from writing a target to receiving a package whose `target_q` carries it.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::{PoseStreamConfig, ServeConfig, ServeError, ServedTwin};
use crate::actuator::Effects;
use crate::config::Config;
use crate::hardware::{Hardware, JointCommand};
use crate::rtde::{DriverConfig, ServoProgram, UrDriver};

#[derive(Debug, Clone, Serialize)]
pub struct RtdeBench {
    pub seconds: f64,
    pub cycles: usize,
    pub period_mean_ms: f64,
    pub period_p50_ms: f64,
    pub period_p99_ms: f64,
    /// p99 of |period − 2 ms|.
    pub jitter_p99_ms: f64,
    pub round_trip_p50_ms: f64,
    pub round_trip_p99_ms: f64,
    /// Packages the driver dropped for a newer one.
    pub skipped: usize,
    /// Whether the loops ran under real-time (FIFO) priority (`rtde::realtime`).
    pub realtime: bool,
}

pub fn bench_rtde(cfg: &Config, seconds: f64, realtime: bool) -> Result<RtdeBench, ServeError> {
    let tw = ServedTwin::start(
        cfg,
        Effects::none(),
        ServeConfig {
            bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
            rtde_port: 0,
            script_port: 0,
            dashboard_port: 0,
            pose: PoseStreamConfig::default(),
            seed: 0,
            realtime,
        },
        Arc::new(|_| {}),
    )?;
    let mut d = UrDriver::connect(DriverConfig {
        rtde: tw.rtde_addr(),
        script: tw.script_addr(),
        frequency: 500.0,
        read_timeout: Duration::from_millis(100),
        connect_timeout: Duration::from_secs(2),
        program: ServoProgram::default(),
        send_program: true,
    })?;
    let rt = realtime
        .then(|| crate::rtde::realtime(crate::rtde::CLIENT_PRIORITY).ok())
        .flatten();
    let t0 = Instant::now();
    while !tw.controller().program_running() && t0.elapsed() < Duration::from_secs(2) {
        d.watch()?;
    }
    let hold = d.status().target_q;
    let (mut periods, mut trips) = (vec![], vec![]);
    let mut skipped = 0;
    let mut last = Instant::now();
    let mut sent_at: Vec<Instant> = vec![];
    let mut seen = 0usize;
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        // Write k carries a mark of k nanoradians on the last wrist (no motion to speak of), so
        // the package whose target_q first carries it dates its round trip.
        let k = sent_at.len();
        let mut q = hold;
        q[5] += (k + 1) as f64 * 1e-9;
        sent_at.push(Instant::now());
        d.exchange(&JointCommand { q, qd: [0.0; 6] })
            .map_err(|e| crate::rtde::RtdeError::Protocol(e.to_string()))?;
        let now = Instant::now();
        periods.push(now.duration_since(last).as_secs_f64() * 1e3);
        last = now;
        skipped += d.status().skipped;
        let carried = ((d.status().target_q[5] - hold[5]) / 1e-9).round();
        if carried >= 1.0 {
            let m = carried as usize;
            if m > seen && m <= sent_at.len() {
                trips.push(now.duration_since(sent_at[m - 1]).as_secs_f64() * 1e3);
                seen = m;
            }
        }
    }
    d.close();
    let periods: Vec<f64> = periods.into_iter().skip(10).collect();
    let mean = periods.iter().sum::<f64>() / periods.len().max(1) as f64;
    let mut jit: Vec<f64> = periods.iter().map(|p| (p - 2.0).abs()).collect();
    let mut ps = periods.clone();
    ps.sort_by(f64::total_cmp);
    jit.sort_by(f64::total_cmp);
    trips.sort_by(f64::total_cmp);
    Ok(RtdeBench {
        seconds,
        cycles: periods.len(),
        period_mean_ms: mean,
        period_p50_ms: crate::report::percentile(&ps, 0.5),
        period_p99_ms: crate::report::percentile(&ps, 0.99),
        jitter_p99_ms: crate::report::percentile(&jit, 0.99),
        round_trip_p50_ms: crate::report::percentile(&trips, 0.5),
        round_trip_p99_ms: crate::report::percentile(&trips, 0.99),
        skipped,
        realtime: rt.is_some(),
    })
}
