//! calm's URScript control program: a `servoj` loop that reads the joint target from six input
//! double registers and stops the arm when the watchdog register stops changing. Sent as text
//! to the controller's script port; the twin recognises it by its header line and runs the same
//! loop natively (it does not interpret URScript in general).

/// The parameters of the control program.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoProgram {
    /// First of six `input_double_register`s holding the joint target (rad).
    pub target_register: usize,
    /// The `input_int_register` the client increments every cycle.
    pub watchdog_register: usize,
    /// Controller cycles (2 ms) without a watchdog change before the arm is stopped.
    pub watchdog_cycles: u32,
    /// `servoj` time (s), lookahead time (s) and gain.
    pub servo_time: f64,
    pub lookahead: f64,
    pub gain: f64,
    /// Joint deceleration of the final `stopj` (rad/s²).
    pub stop_deceleration: f64,
}

impl Default for ServoProgram {
    fn default() -> Self {
        ServoProgram {
            target_register: 0,
            watchdog_register: 0,
            watchdog_cycles: 25,
            servo_time: 0.002,
            lookahead: 0.1,
            gain: 300.0,
            stop_deceleration: 4.0,
        }
    }
}

const HEADER: &str = "# calm-servo v1";

/// The program text.
pub fn servo_program(p: &ServoProgram) -> String {
    let t = p.target_register;
    let regs: Vec<String> = (0..6)
        .map(|k| format!("read_input_float_register({})", t + k))
        .collect();
    format!(
        "{HEADER} target_register={t} watchdog_register={w} watchdog_cycles={c} servo_time={st} \
         lookahead={la} gain={g} stop_deceleration={sd}\n\
         def calm_servo():\n\
         \x20 last = read_input_integer_register({w})\n\
         \x20 stale = 0\n\
         \x20 while stale < {c}:\n\
         \x20   w = read_input_integer_register({w})\n\
         \x20   if w == last:\n\
         \x20     stale = stale + 1\n\
         \x20   else:\n\
         \x20     stale = 0\n\
         \x20     last = w\n\
         \x20   end\n\
         \x20   q = [{q}]\n\
         \x20   servoj(q, 0, 0, {st}, {la}, {g})\n\
         \x20 end\n\
         \x20 stopj({sd})\n\
         end\n\
         calm_servo()\n",
        w = p.watchdog_register,
        c = p.watchdog_cycles,
        st = p.servo_time,
        la = p.lookahead,
        g = p.gain,
        sd = p.stop_deceleration,
        q = regs.join(", "),
    )
}

/// The parameters of a program written by [`servo_program`] (its header line), or `None` for
/// any other program.
pub fn parse_servo_program(text: &str) -> Option<ServoProgram> {
    let line = text.lines().next()?.strip_prefix(HEADER)?;
    let mut p = ServoProgram::default();
    for kv in line.split_whitespace() {
        let (k, v) = kv.split_once('=')?;
        match k {
            "target_register" => p.target_register = v.parse().ok()?,
            "watchdog_register" => p.watchdog_register = v.parse().ok()?,
            "watchdog_cycles" => p.watchdog_cycles = v.parse().ok()?,
            "servo_time" => p.servo_time = v.parse().ok()?,
            "lookahead" => p.lookahead = v.parse().ok()?,
            "gain" => p.gain = v.parse().ok()?,
            "stop_deceleration" => p.stop_deceleration = v.parse().ok()?,
            _ => return None,
        }
    }
    let ok = p.target_register + 6 <= 48
        && p.watchdog_register < 48
        && p.watchdog_cycles > 0
        && p.servo_time > 0.0
        && p.stop_deceleration > 0.0;
    ok.then_some(p)
}
