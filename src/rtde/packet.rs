//! RTDE packets (protocol versions 1 and 2) and their encoding: a big-endian header
//! `uint16 size` (header included) + `uint8 type`, then the payload. Every request has exactly
//! one reply with the same type byte; what a payload holds depends on the direction and on the
//! negotiated version, so decoding takes both.

use super::types::Reader;
use super::RtdeError;

/// Type bytes.
pub mod code {
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    pub const TEXT_MESSAGE: u8 = b'M';
    pub const DATA_PACKAGE: u8 = b'U';
    pub const SETUP_OUTPUTS: u8 = b'O';
    pub const SETUP_INPUTS: u8 = b'I';
    pub const START: u8 = b'S';
    pub const PAUSE: u8 = b'P';
}

/// The largest packet either side accepts (the header's size field is 16 bits; a 5.x
/// controller's full output list is under 2 kB).
pub const MAX_PACKET: usize = 16 * 1024;
pub const HEADER: usize = 3;

/// Who sends a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Client → controller (requests, input data).
    ToController,
    /// Controller → client (replies, output data, messages).
    ToClient,
}

/// One RTDE packet.
#[derive(Debug, Clone, PartialEq)]
pub enum Packet {
    RequestProtocolVersion(u16),
    ProtocolVersionAccepted(bool),
    GetControllerVersion,
    ControllerVersion {
        major: u32,
        minor: u32,
        bugfix: u32,
        build: u32,
    },
    /// v2: message, source, warning level; v1 sends only the level and the message.
    Text {
        message: String,
        source: String,
        level: u8,
    },
    /// v2 carries the output frequency; v1 has none.
    SetupOutputs {
        frequency: Option<f64>,
        names: Vec<String>,
    },
    /// v2 carries the recipe id; types comma-separated (`NOT_FOUND` for an unknown name).
    SetupOutputsReply {
        recipe: Option<u8>,
        types: Vec<String>,
    },
    SetupInputs {
        names: Vec<String>,
    },
    /// Recipe id and types (`IN_USE` where another client owns the input).
    SetupInputsReply {
        recipe: u8,
        types: Vec<String>,
    },
    Start,
    StartReply(bool),
    Pause,
    PauseReply(bool),
    /// A data package: v2 leads with the recipe id (v1 outputs have none: `recipe` 0).
    Data {
        recipe: u8,
        payload: Vec<u8>,
    },
}

/// Comma-separated names; empty entries (a trailing comma, as SDU's ur_rtde sends) are dropped,
/// as a UR controller does.
fn names(text: &str) -> Vec<String> {
    text.split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

impl Packet {
    pub fn code(&self) -> u8 {
        use code::*;
        match self {
            Packet::RequestProtocolVersion(_) | Packet::ProtocolVersionAccepted(_) => {
                REQUEST_PROTOCOL_VERSION
            }
            Packet::GetControllerVersion | Packet::ControllerVersion { .. } => {
                GET_URCONTROL_VERSION
            }
            Packet::Text { .. } => TEXT_MESSAGE,
            Packet::SetupOutputs { .. } | Packet::SetupOutputsReply { .. } => SETUP_OUTPUTS,
            Packet::SetupInputs { .. } | Packet::SetupInputsReply { .. } => SETUP_INPUTS,
            Packet::Start | Packet::StartReply(_) => START,
            Packet::Pause | Packet::PauseReply(_) => PAUSE,
            Packet::Data { .. } => DATA_PACKAGE,
        }
    }

    /// The whole packet, header included, as protocol `version` sends it.
    pub fn encode(&self, version: u16) -> Result<Vec<u8>, RtdeError> {
        let mut p = vec![0u8, 0, self.code()];
        let short = |p: &mut Vec<u8>, s: &str| {
            let b = &s.as_bytes()[..s.len().min(255)];
            p.push(b.len() as u8);
            p.extend_from_slice(b);
        };
        match self {
            Packet::RequestProtocolVersion(v) => p.extend_from_slice(&v.to_be_bytes()),
            Packet::ProtocolVersionAccepted(ok)
            | Packet::StartReply(ok)
            | Packet::PauseReply(ok) => p.push(*ok as u8),
            Packet::GetControllerVersion | Packet::Start | Packet::Pause => {}
            Packet::ControllerVersion {
                major,
                minor,
                bugfix,
                build,
            } => {
                for v in [major, minor, bugfix, build] {
                    p.extend_from_slice(&v.to_be_bytes());
                }
            }
            Packet::Text {
                message,
                source,
                level,
            } => {
                if version >= 2 {
                    short(&mut p, message);
                    short(&mut p, source);
                    p.push(*level);
                } else {
                    p.push(*level);
                    p.extend_from_slice(message.as_bytes());
                }
            }
            Packet::SetupOutputs { frequency, names } => {
                if version >= 2 {
                    p.extend_from_slice(&frequency.unwrap_or(125.0).to_be_bytes());
                }
                p.extend_from_slice(names.join(",").as_bytes());
            }
            Packet::SetupOutputsReply { recipe, types } => {
                if version >= 2 {
                    p.push(recipe.unwrap_or(0));
                }
                p.extend_from_slice(types.join(",").as_bytes());
            }
            Packet::SetupInputs { names } => p.extend_from_slice(names.join(",").as_bytes()),
            Packet::SetupInputsReply { recipe, types } => {
                p.push(*recipe);
                p.extend_from_slice(types.join(",").as_bytes());
            }
            Packet::Data { recipe, payload } => {
                // Protocol 1's output packages carry no recipe id (their recipe is 0).
                if version >= 2 || *recipe != 0 {
                    p.push(*recipe);
                }
                p.extend_from_slice(payload);
            }
        }
        if p.len() > MAX_PACKET {
            return Err(RtdeError::Oversized {
                size: p.len(),
                max: MAX_PACKET,
            });
        }
        let n = (p.len() as u16).to_be_bytes();
        p[0] = n[0];
        p[1] = n[1];
        Ok(p)
    }

    /// Decode a payload of type `code` sent in `dir` under protocol `version`.
    pub fn decode(
        code: u8,
        payload: &[u8],
        dir: Direction,
        version: u16,
    ) -> Result<Packet, RtdeError> {
        use code::*;
        use Direction::*;
        let mut r = Reader::new(payload);
        let pk = match (code, dir) {
            (REQUEST_PROTOCOL_VERSION, ToController) => Packet::RequestProtocolVersion(r.u16()?),
            (REQUEST_PROTOCOL_VERSION, ToClient) => Packet::ProtocolVersionAccepted(r.u8()? != 0),
            (GET_URCONTROL_VERSION, ToController) => Packet::GetControllerVersion,
            (GET_URCONTROL_VERSION, ToClient) => Packet::ControllerVersion {
                major: r.u32()?,
                minor: r.u32()?,
                bugfix: r.u32()?,
                build: r.u32()?,
            },
            (TEXT_MESSAGE, _) => {
                if version >= 2 {
                    let message = r.short_string()?;
                    let source = r.short_string()?;
                    let level = r.u8()?;
                    Packet::Text {
                        message,
                        source,
                        level,
                    }
                } else {
                    let level = r.u8()?;
                    Packet::Text {
                        message: r.rest_string(),
                        source: String::new(),
                        level,
                    }
                }
            }
            (SETUP_OUTPUTS, ToController) => {
                let frequency = if version >= 2 { Some(r.f64()?) } else { None };
                if let Some(f) = frequency {
                    if !(f > 0.0 && f <= 500.0) {
                        return Err(RtdeError::Protocol(format!(
                            "output frequency {f} Hz outside (0, 500]"
                        )));
                    }
                }
                Packet::SetupOutputs {
                    frequency,
                    names: names(&r.rest_string()),
                }
            }
            (SETUP_OUTPUTS, ToClient) => {
                let recipe = if version >= 2 { Some(r.u8()?) } else { None };
                Packet::SetupOutputsReply {
                    recipe,
                    types: names(&r.rest_string()),
                }
            }
            (SETUP_INPUTS, ToController) => Packet::SetupInputs {
                names: names(&r.rest_string()),
            },
            (SETUP_INPUTS, ToClient) => Packet::SetupInputsReply {
                recipe: r.u8()?,
                types: names(&r.rest_string()),
            },
            (START, ToController) => Packet::Start,
            (START, ToClient) => Packet::StartReply(r.u8()? != 0),
            (PAUSE, ToController) => Packet::Pause,
            (PAUSE, ToClient) => Packet::PauseReply(r.u8()? != 0),
            (DATA_PACKAGE, ToClient) if version < 2 => Packet::Data {
                recipe: 0,
                payload: payload.to_vec(),
            },
            (DATA_PACKAGE, _) => {
                let recipe = r.u8()?;
                Packet::Data {
                    recipe,
                    payload: payload[1..].to_vec(),
                }
            }
            (c, _) => return Err(RtdeError::UnknownType(c)),
        };
        Ok(pk)
    }
}

/// Reassembles packets from a byte stream: bytes in any split (partial reads, several packets
/// in one read), each complete packet out once; a size below the header or above
/// [`MAX_PACKET`] is an error (the stream cannot be resynchronised after it).
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
}

impl Framer {
    pub fn new() -> Self {
        Framer::default()
    }
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }
    /// The next complete packet as (type byte, payload), `None` while incomplete.
    pub fn next_frame(&mut self) -> Result<Option<(u8, Vec<u8>)>, RtdeError> {
        if self.buf.len() < HEADER {
            return Ok(None);
        }
        let size = u16::from_be_bytes([self.buf[0], self.buf[1]]) as usize;
        if size < HEADER {
            return Err(RtdeError::Protocol(format!(
                "packet size {size} is smaller than its header"
            )));
        }
        if size > MAX_PACKET {
            return Err(RtdeError::Oversized {
                size,
                max: MAX_PACKET,
            });
        }
        if self.buf.len() < size {
            return Ok(None);
        }
        let code = self.buf[2];
        let payload = self.buf[HEADER..size].to_vec();
        self.buf.drain(..size);
        Ok(Some((code, payload)))
    }
    /// Bytes held that do not yet form a packet.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}
