//! The client side of RTDE: connect, negotiate the protocol version (2, falling back to 1),
//! ask the controller's version, set up output and input recipes, start, then exchange data
//! packages — the newest output package wins.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use super::packet::{code, Direction, Framer, Packet};
use super::recipe::Recipe;
use super::types::Value;
use super::RtdeError;

/// One output package, decoded with its recipe's names.
#[derive(Debug, Clone, PartialEq)]
pub struct StateFrame {
    pub values: Vec<Value>,
    /// Output packages that arrived since the previous frame was returned and were dropped
    /// for this newer one.
    pub skipped: usize,
}

pub struct RtdeClient {
    stream: TcpStream,
    framer: Framer,
    version: u16,
    /// Shared, so each read decodes with it without a copy.
    outputs: Option<std::sync::Arc<Recipe>>,
    timeout: Duration,
    /// Text messages the controller sent (`source: message`), oldest first.
    pub messages: Vec<String>,
}

impl RtdeClient {
    /// Connect to `addr` (its RTDE port) within `timeout`; `timeout` also bounds every reply.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, RtdeError> {
        let stream = TcpStream::connect_timeout(&addr, timeout)?;
        stream.set_nodelay(true)?;
        Ok(RtdeClient {
            stream,
            framer: Framer::new(),
            version: 1,
            outputs: None,
            timeout,
            messages: vec![],
        })
    }

    pub fn version(&self) -> u16 {
        self.version
    }
    pub fn outputs(&self) -> Option<&Recipe> {
        self.outputs.as_deref()
    }

    fn send(&mut self, p: &Packet) -> Result<(), RtdeError> {
        let bytes = p.encode(self.version)?;
        self.stream.write_all(&bytes)?;
        Ok(())
    }

    /// Read once (until `deadline`) into the framer; `Ok(false)` on timeout.
    fn fill(&mut self, deadline: Instant) -> Result<bool, RtdeError> {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(false);
        }
        self.stream.set_nonblocking(false)?;
        self.stream.set_read_timeout(Some(left))?;
        self.read_once()
    }

    /// What has already arrived, without waiting.
    fn fill_now(&mut self) -> Result<bool, RtdeError> {
        self.stream.set_nonblocking(true)?;
        let r = self.read_once();
        self.stream.set_nonblocking(false)?;
        r
    }

    fn read_once(&mut self) -> Result<bool, RtdeError> {
        let mut buf = [0u8; 8192];
        match self.stream.read(&mut buf) {
            Ok(0) => Err(RtdeError::Closed),
            Ok(n) => {
                self.framer.push(&buf[..n]);
                Ok(true)
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => Ok(false),
            Err(e) => Err(e.into()),
        }
    }

    fn decode(&mut self, c: u8, payload: &[u8]) -> Result<Option<Packet>, RtdeError> {
        let p = Packet::decode(c, payload, Direction::ToClient, self.version)?;
        if let Packet::Text {
            message, source, ..
        } = &p
        {
            self.messages.push(format!("{source}: {message}"));
            return Ok(None);
        }
        Ok(Some(p))
    }

    /// The reply of type `want` (text messages in between are kept, output packages dropped).
    fn reply(&mut self, want: u8) -> Result<Packet, RtdeError> {
        let deadline = Instant::now() + self.timeout;
        loop {
            while let Some((c, payload)) = self.framer.next_frame()? {
                if let Some(p) = self.decode(c, &payload)? {
                    if c == want {
                        return Ok(p);
                    }
                    if c != code::DATA_PACKAGE {
                        return Err(RtdeError::Protocol(format!(
                            "expected a reply of type {}, got {}",
                            want as char, c as char
                        )));
                    }
                }
            }
            if !self.fill(deadline)? {
                return Err(RtdeError::Timeout(self.timeout));
            }
        }
    }

    /// Ask for protocol 2, else 1; returns the version in use.
    pub fn negotiate(&mut self) -> Result<u16, RtdeError> {
        for v in [2u16, 1] {
            self.send(&Packet::RequestProtocolVersion(v))?;
            if let Packet::ProtocolVersionAccepted(true) =
                self.reply(code::REQUEST_PROTOCOL_VERSION)?
            {
                self.version = v;
                return Ok(v);
            }
        }
        Err(RtdeError::Refused("protocol versions 2 and 1".into()))
    }

    /// (major, minor, bugfix, build).
    pub fn controller_version(&mut self) -> Result<[u32; 4], RtdeError> {
        self.send(&Packet::GetControllerVersion)?;
        match self.reply(code::GET_URCONTROL_VERSION)? {
            Packet::ControllerVersion {
                major,
                minor,
                bugfix,
                build,
            } => Ok([major, minor, bugfix, build]),
            p => Err(RtdeError::Protocol(format!("unexpected reply {p:?}"))),
        }
    }

    /// Set up the output recipe (`frequency` Hz, protocol 2).
    pub fn setup_outputs(&mut self, names: &[&str], frequency: f64) -> Result<Recipe, RtdeError> {
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        self.send(&Packet::SetupOutputs {
            frequency: Some(frequency),
            names: names.clone(),
        })?;
        match self.reply(code::SETUP_OUTPUTS)? {
            Packet::SetupOutputsReply { recipe, types } => {
                let r = Recipe::from_reply(recipe.unwrap_or(0), &names, &types)?;
                self.outputs = Some(std::sync::Arc::new(r.clone()));
                Ok(r)
            }
            p => Err(RtdeError::Protocol(format!("unexpected reply {p:?}"))),
        }
    }

    /// Set up an input recipe.
    pub fn setup_inputs(&mut self, names: &[&str]) -> Result<Recipe, RtdeError> {
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        self.send(&Packet::SetupInputs {
            names: names.clone(),
        })?;
        match self.reply(code::SETUP_INPUTS)? {
            Packet::SetupInputsReply { recipe, types } => {
                if recipe == 0 {
                    return Err(RtdeError::Refused(format!(
                        "input recipe {names:?}: {types:?}"
                    )));
                }
                Recipe::from_reply(recipe, &names, &types)
            }
            p => Err(RtdeError::Protocol(format!("unexpected reply {p:?}"))),
        }
    }

    pub fn start(&mut self) -> Result<(), RtdeError> {
        self.send(&Packet::Start)?;
        match self.reply(code::START)? {
            Packet::StartReply(true) => Ok(()),
            _ => Err(RtdeError::Refused("start".into())),
        }
    }

    pub fn pause(&mut self) -> Result<(), RtdeError> {
        self.send(&Packet::Pause)?;
        match self.reply(code::PAUSE)? {
            Packet::PauseReply(true) => Ok(()),
            _ => Err(RtdeError::Refused("pause".into())),
        }
    }

    /// Send one input package (no reply).
    pub fn send_inputs(&mut self, recipe: &Recipe, values: &[Value]) -> Result<(), RtdeError> {
        let payload = recipe.encode(values)?;
        self.send(&Packet::Data {
            recipe: recipe.id,
            payload,
        })
    }

    /// The newest output package: waits up to `timeout` for one, then takes whatever else has
    /// already arrived and keeps the last.
    pub fn recv_newest(&mut self, timeout: Duration) -> Result<StateFrame, RtdeError> {
        let recipe = self
            .outputs
            .clone()
            .ok_or_else(|| RtdeError::Protocol("no output recipe set up".into()))?;
        let deadline = Instant::now() + timeout;
        let mut newest: Option<Vec<u8>> = None;
        let mut count = 0usize;
        loop {
            while let Some((c, payload)) = self.framer.next_frame()? {
                match self.decode(c, &payload)? {
                    Some(Packet::Data {
                        recipe: id,
                        payload,
                    }) => {
                        if self.version >= 2 && id != recipe.id {
                            return Err(RtdeError::Protocol(format!(
                                "data package for recipe {id}, expected {}",
                                recipe.id
                            )));
                        }
                        count += 1;
                        newest = Some(payload);
                    }
                    Some(p) => return Err(RtdeError::Protocol(format!("unexpected packet {p:?}"))),
                    None => {}
                }
            }
            if newest.is_some() {
                // Drain what is already here without waiting.
                if !self.fill_now()? {
                    break;
                }
                continue;
            }
            if !self.fill(deadline)? {
                return Err(RtdeError::Timeout(timeout));
            }
        }
        let payload = newest.unwrap_or_default();
        Ok(StateFrame {
            values: recipe.decode(&payload)?,
            skipped: count.saturating_sub(1),
        })
    }

    /// Close the connection (pausing first is polite, not required).
    pub fn close(self) {
        let _ = self.stream.shutdown(std::net::Shutdown::Both);
    }
}
