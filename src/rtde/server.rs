//! The controller side of RTDE, for serving a simulated robot: accepts clients on a listener,
//! answers version, setup, start and pause requests as a UR e-series controller does, streams
//! output packages at each client's frequency and writes its input packages into the
//! [`Controller`]. A peer that sends something undecodable is disconnected with a logged
//! reason; no peer can block another (a thread per client, bounded reads and writes).

use std::collections::HashSet;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::packet::{Direction, Framer, Packet};
use super::recipe::{answer, Recipe, Side};
use super::types::{Kind, Value};
use super::RtdeError;

/// What a served controller provides.
pub trait Controller: Send + Sync + 'static {
    /// The values of output variables `names` (of `kinds`) now, appended to `out` in order. A
    /// variable the controller does not model is reported as the zero of its kind.
    fn outputs(&self, names: &[String], kinds: &[Kind], out: &mut Vec<Value>);
    /// A client wrote input variable `name`.
    fn input(&self, name: &str, value: Value);
    /// (major, minor, bugfix, build) of the controller software.
    fn version(&self) -> [u32; 4] {
        [5, 21, 0, 0]
    }
}

/// An event log line sink.
pub type Log = Arc<dyn Fn(String) + Send + Sync>;

/// Server settings.
#[derive(Clone)]
pub struct ServerConfig {
    /// Highest protocol version accepted (2; 1 makes the server refuse version 2, as an old
    /// controller does).
    pub max_version: u16,
    /// A client silent for this long before starting is dropped.
    pub idle_timeout: Duration,
    /// A write that cannot complete in this time drops the client (a reader that stalls).
    pub write_timeout: Duration,
    pub log: Log,
    /// Run each connection's thread under `SCHED_FIFO` at this priority (`None`: normal
    /// priority); a refusal is logged and the connection runs at normal priority.
    pub realtime: Option<i32>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            max_version: 2,
            idle_timeout: Duration::from_secs(30),
            write_timeout: Duration::from_millis(200),
            log: Arc::new(|s| eprintln!("{s}")),
            realtime: Some(super::SERVER_PRIORITY),
        }
    }
}

/// A running RTDE server (stops when dropped or on [`RtdeServer::stop`]).
pub struct RtdeServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Input variables claimed by a client (another client asking for one gets `IN_USE`).
type Claims = Arc<Mutex<HashSet<String>>>;

impl RtdeServer {
    /// Serve `controller` on `listener` (one thread per client).
    pub fn start(
        listener: TcpListener,
        controller: Arc<dyn Controller>,
        cfg: ServerConfig,
    ) -> Result<Self, RtdeError> {
        let addr = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let stop = Arc::new(AtomicBool::new(false));
        let claims: Claims = Arc::new(Mutex::new(HashSet::new()));
        let st = stop.clone();
        let thread = std::thread::spawn(move || {
            while !st.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((stream, peer)) => {
                        let (c, cfg, st, claims) =
                            (controller.clone(), cfg.clone(), st.clone(), claims.clone());
                        std::thread::spawn(move || {
                            let log = cfg.log.clone();
                            log(format!("rtde: client {peer} connected"));
                            let _rt = cfg.realtime.and_then(|p| match super::realtime(p) {
                                Ok(g) => Some(g),
                                Err(e) => {
                                    log(format!(
                                        "rtde: no real-time priority for {peer} ({e}); its \
                                         packages may jitter under load"
                                    ));
                                    None
                                }
                            });
                            let mut conn = Connection::new(stream, c, cfg, claims);
                            let why = conn.run(&st, _rt.is_some());
                            conn.release();
                            log(format!("rtde: client {peer} disconnected: {why}"));
                        });
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => {
                        std::thread::sleep(Duration::from_millis(5))
                    }
                    Err(e) => {
                        (cfg.log)(format!("rtde: accept failed: {e}"));
                        std::thread::sleep(Duration::from_millis(50));
                    }
                }
            }
        });
        Ok(RtdeServer {
            addr,
            stop,
            thread: Some(thread),
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for RtdeServer {
    fn drop(&mut self) {
        self.stop();
    }
}

struct Connection {
    stream: TcpStream,
    framer: Framer,
    controller: Arc<dyn Controller>,
    cfg: ServerConfig,
    claims: Claims,
    claimed: Vec<String>,
    version: u16,
    /// Shared, so each package reads it without a copy of its names.
    outputs: Option<(Arc<Recipe>, Duration)>,
    inputs: Vec<Recipe>,
    started: bool,
    values: Vec<Value>,
}

impl Connection {
    fn new(
        stream: TcpStream,
        controller: Arc<dyn Controller>,
        cfg: ServerConfig,
        claims: Claims,
    ) -> Self {
        Connection {
            stream,
            framer: Framer::new(),
            controller,
            cfg,
            claims,
            claimed: vec![],
            version: 1,
            outputs: None,
            inputs: vec![],
            started: false,
            values: vec![],
        }
    }

    fn release(&mut self) {
        if let Ok(mut c) = self.claims.lock() {
            for n in self.claimed.drain(..) {
                c.remove(&n);
            }
        }
    }

    fn send(&mut self, p: &Packet) -> Result<(), RtdeError> {
        let b = p.encode(self.version)?;
        self.stream.write_all(&b)?;
        Ok(())
    }

    /// Serve until the peer leaves, misbehaves or the server stops; returns why.
    fn run(&mut self, stop: &AtomicBool, realtime: bool) -> String {
        // Reads never block (socket timeouts are as coarse as the kernel's tick); the loop
        // sleeps with the finer thread timer instead.
        if let Err(e) = self
            .stream
            .set_nodelay(true)
            .and_then(|_| self.stream.set_nonblocking(true))
        {
            return format!("socket setup failed: {e}");
        }
        let mut next_out = Instant::now();
        let mut last_heard = Instant::now();
        let mut buf = [0u8; 8192];
        loop {
            if stop.load(Ordering::Relaxed) {
                return "server stopped".into();
            }
            match self.stream.read(&mut buf) {
                Ok(0) => return "the client closed the connection".into(),
                Ok(n) => {
                    last_heard = Instant::now();
                    self.framer.push(&buf[..n]);
                    loop {
                        match self.framer.next_frame() {
                            Ok(Some((c, payload))) => {
                                if let Err(e) = self.handle(c, &payload) {
                                    return format!("bad packet: {e}");
                                }
                            }
                            Ok(None) => break,
                            Err(e) => return format!("bad stream: {e}"),
                        }
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    let nap = match (&self.outputs, self.started) {
                        (Some(_), true) => next_out.saturating_duration_since(Instant::now()),
                        _ => Duration::from_millis(2),
                    };
                    // Sleep most of the wait, then yield through the last 200 µs: the thread
                    // timer overshoots by tens of µs, which would show as period jitter. A
                    // real-time thread sleeps until 150 µs before and spins the rest without a
                    // system call (it holds its core for that long; normal threads cannot
                    // take it from it, so the send is on time even on a loaded machine).
                    if realtime {
                        if nap > Duration::from_micros(250) {
                            std::thread::sleep(
                                (nap - Duration::from_micros(150)).min(Duration::from_millis(1)),
                            );
                        } else {
                            std::hint::spin_loop();
                        }
                    } else if nap > Duration::from_micros(300) {
                        std::thread::sleep(
                            (nap - Duration::from_micros(200)).min(Duration::from_millis(1)),
                        );
                    } else {
                        std::thread::yield_now();
                    }
                }
                Err(e) => return format!("read failed: {e}"),
            }
            if !self.started && last_heard.elapsed() > self.cfg.idle_timeout {
                return format!("idle for {:?} before starting", self.cfg.idle_timeout);
            }
            if self.started {
                if let Some((recipe, period)) = &self.outputs {
                    let now = Instant::now();
                    if now >= next_out {
                        let (recipe, period) = (Arc::clone(recipe), *period);
                        self.values.clear();
                        self.controller
                            .outputs(&recipe.names, &recipe.kinds, &mut self.values);
                        let payload = match recipe.encode(&self.values) {
                            Ok(p) => p,
                            Err(e) => return format!("controller outputs: {e}"),
                        };
                        if let Err(e) = self.send(&Packet::Data {
                            recipe: recipe.id,
                            payload,
                        }) {
                            return format!("write failed: {e}");
                        }
                        next_out += period;
                        if next_out + period < now {
                            // Fell behind (a stalled reader): skip, keep the newest.
                            next_out = now + period;
                        }
                    }
                }
            }
        }
    }

    fn handle(&mut self, c: u8, payload: &[u8]) -> Result<(), RtdeError> {
        let p = Packet::decode(c, payload, Direction::ToController, self.version)?;
        match p {
            Packet::RequestProtocolVersion(v) => {
                let ok = (1..=self.cfg.max_version).contains(&v);
                if ok {
                    self.version = v;
                }
                self.send(&Packet::ProtocolVersionAccepted(ok))
            }
            Packet::GetControllerVersion => {
                let [major, minor, bugfix, build] = self.controller.version();
                self.send(&Packet::ControllerVersion {
                    major,
                    minor,
                    bugfix,
                    build,
                })
            }
            Packet::SetupOutputs { frequency, names } => {
                let types = answer(Side::Output, &names);
                let unknown: Vec<&String> = names
                    .iter()
                    .zip(&types)
                    .filter(|(_, t)| *t == "NOT_FOUND")
                    .map(|(n, _)| n)
                    .collect();
                if !unknown.is_empty() {
                    (self.cfg.log)(format!("rtde: unknown outputs asked for: {unknown:?}"));
                }
                let f = frequency.unwrap_or(125.0);
                // Protocol 1 numbers no output recipe (its packages carry no id).
                let id = if self.version >= 2 { 1 } else { 0 };
                self.outputs = Recipe::from_reply(id, &names, &types)
                    .ok()
                    .map(|r| (Arc::new(r), Duration::from_secs_f64(1.0 / f)));
                self.send(&Packet::SetupOutputsReply {
                    recipe: Some(id),
                    types,
                })
            }
            Packet::SetupInputs { names } => {
                let mut types = answer(Side::Input, &names);
                let mut claims = self
                    .claims
                    .lock()
                    .map_err(|_| RtdeError::Protocol("claims lock".into()))?;
                for (n, t) in names.iter().zip(types.iter_mut()) {
                    if t != "NOT_FOUND" && claims.contains(n) && !self.claimed.contains(n) {
                        *t = "IN_USE".into();
                    }
                }
                let id = match Recipe::from_reply(self.inputs.len() as u8 + 1, &names, &types) {
                    Ok(r) if self.inputs.len() < 254 => {
                        for n in &names {
                            if claims.insert(n.clone()) {
                                self.claimed.push(n.clone());
                            }
                        }
                        let id = r.id;
                        self.inputs.push(r);
                        id
                    }
                    _ => 0,
                };
                drop(claims);
                self.send(&Packet::SetupInputsReply { recipe: id, types })
            }
            Packet::Start => {
                self.started = self.outputs.is_some() || !self.inputs.is_empty();
                let ok = self.started;
                self.send(&Packet::StartReply(ok))
            }
            Packet::Pause => {
                self.started = false;
                self.send(&Packet::PauseReply(true))
            }
            Packet::Data { recipe, payload } => {
                let r = self
                    .inputs
                    .iter()
                    .find(|r| r.id == recipe)
                    .ok_or_else(|| RtdeError::Protocol(format!("no input recipe {recipe}")))?;
                let values = r.decode(&payload)?;
                for (n, v) in r.names.iter().zip(values) {
                    self.controller.input(n, v);
                }
                Ok(())
            }
            Packet::Text {
                message, source, ..
            } => {
                (self.cfg.log)(format!("rtde: client message from {source}: {message}"));
                Ok(())
            }
            other => Err(RtdeError::Protocol(format!(
                "{other:?} is not a request a client sends"
            ))),
        }
    }
}
