//! RTDE field types and values (big-endian on the wire), and the variable tables of a UR
//! e-series controller: which output and input names exist and what type each has.

use super::RtdeError;

/// An RTDE field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Bool,
    Uint8,
    Uint32,
    Uint64,
    Int32,
    Double,
    Vector3d,
    Vector6d,
    Vector6Int32,
    Vector6Uint32,
}

impl Kind {
    pub const ALL: [Kind; 10] = [
        Kind::Bool,
        Kind::Uint8,
        Kind::Uint32,
        Kind::Uint64,
        Kind::Int32,
        Kind::Double,
        Kind::Vector3d,
        Kind::Vector6d,
        Kind::Vector6Int32,
        Kind::Vector6Uint32,
    ];

    /// The name the controller uses in setup replies.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Bool => "BOOL",
            Kind::Uint8 => "UINT8",
            Kind::Uint32 => "UINT32",
            Kind::Uint64 => "UINT64",
            Kind::Int32 => "INT32",
            Kind::Double => "DOUBLE",
            Kind::Vector3d => "VECTOR3D",
            Kind::Vector6d => "VECTOR6D",
            Kind::Vector6Int32 => "VECTOR6INT32",
            Kind::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    pub fn from_name(s: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == s)
    }

    /// Bytes on the wire.
    pub fn size(self) -> usize {
        match self {
            Kind::Bool | Kind::Uint8 => 1,
            Kind::Uint32 | Kind::Int32 => 4,
            Kind::Uint64 | Kind::Double => 8,
            Kind::Vector3d => 24,
            Kind::Vector6d => 48,
            Kind::Vector6Int32 | Kind::Vector6Uint32 => 24,
        }
    }
}

/// One field's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Bool(bool),
    Uint8(u8),
    Uint32(u32),
    Uint64(u64),
    Int32(i32),
    Double(f64),
    Vector3d([f64; 3]),
    Vector6d([f64; 6]),
    Vector6Int32([i32; 6]),
    Vector6Uint32([u32; 6]),
}

impl Value {
    pub fn kind(&self) -> Kind {
        match self {
            Value::Bool(_) => Kind::Bool,
            Value::Uint8(_) => Kind::Uint8,
            Value::Uint32(_) => Kind::Uint32,
            Value::Uint64(_) => Kind::Uint64,
            Value::Int32(_) => Kind::Int32,
            Value::Double(_) => Kind::Double,
            Value::Vector3d(_) => Kind::Vector3d,
            Value::Vector6d(_) => Kind::Vector6d,
            Value::Vector6Int32(_) => Kind::Vector6Int32,
            Value::Vector6Uint32(_) => Kind::Vector6Uint32,
        }
    }

    /// The zero of a kind.
    pub fn zero(kind: Kind) -> Value {
        match kind {
            Kind::Bool => Value::Bool(false),
            Kind::Uint8 => Value::Uint8(0),
            Kind::Uint32 => Value::Uint32(0),
            Kind::Uint64 => Value::Uint64(0),
            Kind::Int32 => Value::Int32(0),
            Kind::Double => Value::Double(0.0),
            Kind::Vector3d => Value::Vector3d([0.0; 3]),
            Kind::Vector6d => Value::Vector6d([0.0; 6]),
            Kind::Vector6Int32 => Value::Vector6Int32([0; 6]),
            Kind::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
        }
    }

    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Value::Bool(b) => out.push(*b as u8),
            Value::Uint8(v) => out.push(*v),
            Value::Uint32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Uint64(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Int32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Double(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Vector3d(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6d(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Int32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Uint32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        }
    }

    /// Decode a value of `kind` from the front of `r`.
    pub fn decode(kind: Kind, r: &mut Reader) -> Result<Value, RtdeError> {
        Ok(match kind {
            Kind::Bool => Value::Bool(r.u8()? != 0),
            Kind::Uint8 => Value::Uint8(r.u8()?),
            Kind::Uint32 => Value::Uint32(r.u32()?),
            Kind::Uint64 => Value::Uint64(r.u64()?),
            Kind::Int32 => Value::Int32(r.u32()? as i32),
            Kind::Double => Value::Double(r.f64()?),
            Kind::Vector3d => Value::Vector3d([r.f64()?, r.f64()?, r.f64()?]),
            Kind::Vector6d => {
                let mut v = [0.0; 6];
                for x in &mut v {
                    *x = r.f64()?;
                }
                Value::Vector6d(v)
            }
            Kind::Vector6Int32 => {
                let mut v = [0; 6];
                for x in &mut v {
                    *x = r.u32()? as i32;
                }
                Value::Vector6Int32(v)
            }
            Kind::Vector6Uint32 => {
                let mut v = [0; 6];
                for x in &mut v {
                    *x = r.u32()?;
                }
                Value::Vector6Uint32(v)
            }
        })
    }

    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Double(v) => Some(v),
            Value::Int32(v) => Some(v as f64),
            Value::Uint32(v) => Some(v as f64),
            Value::Uint8(v) => Some(v as f64),
            Value::Uint64(v) => Some(v as f64),
            Value::Bool(v) => Some(v as u8 as f64),
            _ => None,
        }
    }
    pub fn as_vec6(&self) -> Option<[f64; 6]> {
        match *self {
            Value::Vector6d(v) => Some(v),
            _ => None,
        }
    }
    pub fn as_i32(&self) -> Option<i32> {
        match *self {
            Value::Int32(v) => Some(v),
            _ => None,
        }
    }
}

/// A bounds-checked big-endian reader over a payload.
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], RtdeError> {
        if self.buf.len() - self.pos < n {
            return Err(RtdeError::Truncated {
                need: n,
                have: self.buf.len() - self.pos,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    pub fn u8(&mut self) -> Result<u8, RtdeError> {
        Ok(self.take(1)?[0])
    }
    pub fn u16(&mut self) -> Result<u16, RtdeError> {
        let b = self.take(2)?;
        Ok(u16::from_be_bytes([b[0], b[1]]))
    }
    pub fn u32(&mut self) -> Result<u32, RtdeError> {
        let b = self.take(4)?;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub fn u64(&mut self) -> Result<u64, RtdeError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_be_bytes(a))
    }
    pub fn f64(&mut self) -> Result<f64, RtdeError> {
        Ok(f64::from_bits(self.u64()?))
    }
    /// A `uint8` length and that many bytes of text (lossy UTF-8).
    pub fn short_string(&mut self) -> Result<String, RtdeError> {
        let n = self.u8()? as usize;
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
    /// The rest of the payload as text.
    pub fn rest_string(&mut self) -> String {
        let s = String::from_utf8_lossy(&self.buf[self.pos..]).into_owned();
        self.pos = self.buf.len();
        s
    }
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }
}

/// The type of an output variable of a UR e-series controller (5.x), or `None` (the controller
/// answers `NOT_FOUND`).
pub fn output_kind(name: &str) -> Option<Kind> {
    use Kind::*;
    let k = match name {
        "timestamp"
        | "actual_execution_time"
        | "speed_scaling"
        | "target_speed_fraction"
        | "actual_momentum"
        | "actual_main_voltage"
        | "actual_robot_voltage"
        | "actual_robot_current"
        | "standard_analog_input0"
        | "standard_analog_input1"
        | "standard_analog_output0"
        | "standard_analog_output1"
        | "io_current"
        | "euromap67_24V_voltage"
        | "euromap67_24V_current"
        | "tool_analog_input0"
        | "tool_analog_input1"
        | "tool_output_current"
        | "tool_temperature"
        | "tcp_force_scalar"
        | "payload" => Double,
        "target_q"
        | "target_qd"
        | "target_qdd"
        | "target_current"
        | "target_moment"
        | "actual_q"
        | "actual_qd"
        | "actual_current"
        | "joint_control_output"
        | "actual_TCP_pose"
        | "actual_TCP_speed"
        | "actual_TCP_force"
        | "target_TCP_pose"
        | "target_TCP_speed"
        | "joint_temperatures"
        | "actual_joint_voltage"
        | "ft_raw_wrench"
        | "payload_inertia"
        | "actual_current_as_torque"
        | "actual_current_window"
        | "joint_position_deviation_ratio" => Vector6d,
        "actual_tool_accelerometer" | "elbow_position" | "elbow_velocity" | "payload_cog" => {
            Vector3d
        }
        "actual_digital_input_bits" | "actual_digital_output_bits" => Uint64,
        "robot_mode" | "safety_mode" | "safety_status" | "tool_output_voltage" => Int32,
        "joint_mode" => Vector6Int32,
        "runtime_state"
        | "robot_status_bits"
        | "safety_status_bits"
        | "analog_io_types"
        | "euromap67_input_bits"
        | "euromap67_output_bits"
        | "tool_mode"
        | "tool_analog_input_types"
        | "output_bit_registers0_to_31"
        | "output_bit_registers32_to_63"
        | "input_bit_registers0_to_31"
        | "input_bit_registers32_to_63"
        | "script_control_line" => Uint32,
        "tool_output_mode" | "tool_digital_output0_mode" | "tool_digital_output1_mode" => Uint8,
        _ => return register_kind(name, &["output_", "input_"]),
    };
    Some(k)
}

/// The type of an input variable (one a client may write), or `None` (`NOT_FOUND`).
pub fn input_kind(name: &str) -> Option<Kind> {
    use Kind::*;
    let k = match name {
        "speed_slider_mask" | "input_bit_registers0_to_31" | "input_bit_registers32_to_63" => {
            Uint32
        }
        "speed_slider_fraction" | "standard_analog_output_0" | "standard_analog_output_1" => Double,
        "standard_digital_output_mask"
        | "standard_digital_output"
        | "configurable_digital_output_mask"
        | "configurable_digital_output"
        | "tool_digital_output_mask"
        | "tool_digital_output"
        | "standard_analog_output_mask"
        | "standard_analog_output_type" => Uint8,
        "external_force_torque" => Vector6d,
        _ => return register_kind(name, &["input_"]),
    };
    Some(k)
}

/// `<prefix>int_register_N` (0–47) INT32, `<prefix>double_register_N` DOUBLE,
/// `<prefix>bit_register_N` (64–127) BOOL.
fn register_kind(name: &str, prefixes: &[&str]) -> Option<Kind> {
    for p in prefixes {
        let Some(rest) = name.strip_prefix(p) else {
            continue;
        };
        for (stem, kind, lo, hi) in [
            ("int_register_", Kind::Int32, 0, 47),
            ("double_register_", Kind::Double, 0, 47),
            ("bit_register_", Kind::Bool, 64, 127),
        ] {
            if let Some(n) = rest.strip_prefix(stem) {
                let ok = !n.is_empty()
                    && n.len() <= 3
                    && n.bytes().all(|b| b.is_ascii_digit())
                    && (n == "0" || !n.starts_with('0'));
                if ok {
                    let v: u32 = n.parse().ok()?;
                    if (lo..=hi).contains(&v) {
                        return Some(kind);
                    }
                }
            }
        }
    }
    None
}
