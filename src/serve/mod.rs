//! `calm twin serve`: the hardware twin in the task scene served as a UR e-series controller —
//! RTDE on 30004 (outputs, input registers), a script port that accepts calm's control program
//! and runs its `servoj` loop against the twin every 2 ms, a dashboard on 29999 answering the
//! common queries, and the box pose sent as the documented UDP/JSON stream with noise, latency
//! and dropouts (the tracker a real cell would have). Physics stays at the simulator's rate
//! (120 Hz) inside the 500 Hz controller loop, in real time.

pub mod bench;
mod dashboard;
mod pose;
mod state;

pub use pose::PoseStreamConfig;
pub use state::{modes, ControllerTime, Halt, TwinController};

use std::net::{IpAddr, SocketAddr, TcpListener, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::actuator::Effects;
use crate::config::Config;
use crate::rtde::{parse_servo_program, RtdeServer, ServerConfig};

/// Where and how the twin is served.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Address to bind (loopback unless told otherwise).
    pub bind: IpAddr,
    /// Ports: RTDE (30004), script (30002), dashboard (29999); 0 picks a free one.
    pub rtde_port: u16,
    pub script_port: u16,
    pub dashboard_port: u16,
    pub pose: PoseStreamConfig,
    /// Seed of the first episode (the dashboard's `calm episode SEED` starts another).
    pub seed: u64,
    /// Run the 500 Hz controller loop and the RTDE connections under `SCHED_FIFO`
    /// (`rtde::realtime`) when the system allows it; a refusal is logged.
    pub realtime: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("twin serve: cannot bind {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Rtde(#[from] crate::rtde::RtdeError),
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error("twin serve: {0}")]
    Io(#[from] std::io::Error),
}

/// A running served twin; stops when dropped.
pub struct ServedTwin {
    rtde: RtdeServer,
    script: SocketAddr,
    dashboard: SocketAddr,
    controller: Arc<TwinController>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

fn bind(ip: IpAddr, port: u16) -> Result<TcpListener, ServeError> {
    let addr = SocketAddr::new(ip, port);
    TcpListener::bind(addr).map_err(|source| ServeError::Bind { addr, source })
}

impl ServedTwin {
    pub fn start(
        cfg: &Config,
        effects: Effects,
        sc: ServeConfig,
        log: crate::rtde::server::Log,
    ) -> Result<Self, ServeError> {
        let controller = Arc::new(TwinController::new(cfg, effects, sc.seed, log.clone())?);
        let stop = Arc::new(AtomicBool::new(false));
        let rtde = RtdeServer::start(
            bind(sc.bind, sc.rtde_port)?,
            controller.clone(),
            ServerConfig {
                log: log.clone(),
                realtime: sc.realtime.then_some(crate::rtde::SERVER_PRIORITY),
                ..ServerConfig::default()
            },
        )?;
        let script_l = bind(sc.bind, sc.script_port)?;
        let dash_l = bind(sc.bind, sc.dashboard_port)?;
        let (script, dashboard) = (script_l.local_addr()?, dash_l.local_addr()?);
        let mut threads = vec![];
        // The 500 Hz controller loop.
        {
            let (c, st, log, rt) = (controller.clone(), stop.clone(), log.clone(), sc.realtime);
            threads.push(std::thread::spawn(move || {
                let _rt = rt
                    .then(|| crate::rtde::realtime(crate::rtde::CONTROLLER_PRIORITY))
                    .and_then(|r| {
                        r.map_err(|e| {
                            log(format!(
                                "twin serve: no real-time priority for the 500 Hz loop ({e}); \
                                 it may jitter under load"
                            ))
                        })
                        .ok()
                    });
                let period = Duration::from_micros(2000);
                let t0 = Instant::now();
                let mut k: u32 = 0;
                while !st.load(Ordering::Relaxed) {
                    k = k.wrapping_add(1);
                    c.tick();
                    let next = t0 + period * k;
                    let now = Instant::now();
                    if next > now {
                        std::thread::sleep(next - now);
                    } else if now - next > Duration::from_millis(100) {
                        // Far behind (a paused process): resynchronise rather than race.
                        k = ((now - t0).as_micros() / 2000) as u32;
                    }
                }
            }));
        }
        // The script port: calm's program runs, anything else is refused with a log line.
        {
            let (c, st, log) = (controller.clone(), stop.clone(), log.clone());
            script_l.set_nonblocking(true)?;
            threads.push(std::thread::spawn(move || {
                while !st.load(Ordering::Relaxed) {
                    match script_l.accept() {
                        Ok((mut s, peer)) => {
                            let text = read_program(&mut s);
                            match parse_servo_program(&text) {
                                Some(p) => {
                                    log(format!("script: {peer} started calm's servo program"));
                                    c.run_program(p);
                                }
                                None => log(format!(
                                    "script: {peer} sent a program that is not calm's servo \
                                     program ({} bytes); the twin runs only that one",
                                    text.len()
                                )),
                            }
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            }));
        }
        // The dashboard.
        {
            let (c, st) = (controller.clone(), stop.clone());
            dash_l.set_nonblocking(true)?;
            threads.push(std::thread::spawn(move || {
                while !st.load(Ordering::Relaxed) {
                    match dash_l.accept() {
                        Ok((s, _)) => {
                            let (c, st) = (c.clone(), st.clone());
                            std::thread::spawn(move || dashboard::serve(s, &c, &st));
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            }));
        }
        // The box pose stream.
        if let Some(target) = sc.pose.target {
            let sock = UdpSocket::bind(SocketAddr::new(sc.bind, 0))?;
            let (c, st, pc) = (controller.clone(), stop.clone(), sc.pose.clone());
            threads.push(std::thread::spawn(move || {
                pose::stream(&sock, target, &c, &pc, &st)
            }));
        }
        Ok(ServedTwin {
            rtde,
            script,
            dashboard,
            controller,
            stop,
            threads,
        })
    }

    pub fn rtde_addr(&self) -> SocketAddr {
        self.rtde.local_addr()
    }
    pub fn script_addr(&self) -> SocketAddr {
        self.script
    }
    pub fn dashboard_addr(&self) -> SocketAddr {
        self.dashboard
    }
    pub fn controller(&self) -> &TwinController {
        &self.controller
    }

    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rtde.stop();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for ServedTwin {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A program sent to the script port: everything until the peer closes or pauses 200 ms.
fn read_program(s: &mut std::net::TcpStream) -> String {
    use std::io::Read;
    let _ = s.set_nonblocking(false);
    let _ = s.set_read_timeout(Some(Duration::from_millis(200)));
    let mut text = Vec::new();
    let mut buf = [0u8; 4096];
    while text.len() < 1 << 20 {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => text.extend_from_slice(&buf[..n]),
        }
    }
    String::from_utf8_lossy(&text).into_owned()
}
