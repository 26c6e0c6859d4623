//! The effect models as plain functions and small state machines over joint signals. The twin
//! runs them; the gap diagnosis fits them — one definition, two uses.

/// Stribeck friction magnitude at speed |v|: τ_c + (τ_s − τ_c)·exp(−(v/v_s)²).
pub fn stribeck_magnitude(v: f64, static_torque: f64, coulomb_torque: f64, velocity: f64) -> f64 {
    coulomb_torque + (static_torque - coulomb_torque) * (-(v / velocity).powi(2)).exp()
}

/// Position-dependent torque ripple amplitude·sin(cycles·q).
pub fn ripple(q: f64, amplitude: f64, cycles: f64) -> f64 {
    amplitude * (cycles * q).sin()
}

/// Backlash as a play (hysteresis) operator: the link side follows the motor side only once
/// the motor has taken up the dead band of total width `width`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backlash {
    pub width: f64,
    pub output: f64,
}

impl Backlash {
    pub fn new(width: f64, initial: f64) -> Self {
        Backlash {
            width,
            output: initial,
        }
    }
    /// Advance with motor-side input `x`; returns (link-side output, engaged).
    pub fn update(&mut self, x: f64) -> (f64, bool) {
        let h = self.width / 2.0;
        if x - self.output > h {
            self.output = x - h;
            (self.output, true)
        } else if self.output - x > h {
            self.output = x + h;
            (self.output, true)
        } else {
            (self.output, h == 0.0)
        }
    }
}

/// A pure delay of `seconds` on a signal sampled at `dt`, with linear interpolation between
/// samples.
#[derive(Debug, Clone)]
pub struct DelayLine {
    buf: std::collections::VecDeque<f64>,
    whole: usize,
    frac: f64,
}

impl DelayLine {
    pub fn new(seconds: f64, dt: f64, initial: f64) -> Self {
        let d = (seconds / dt).max(0.0);
        let whole = d.floor() as usize;
        let frac = d - whole as f64;
        let buf = std::iter::repeat_n(initial, whole + 2).collect();
        DelayLine { buf, whole, frac }
    }
    pub fn push(&mut self, x: f64) -> f64 {
        self.buf.push_back(x);
        while self.buf.len() > self.whole + 2 {
            self.buf.pop_front();
        }
        let n = self.buf.len();
        let a = self.buf[n - 1 - self.whole];
        let b = self.buf[n - 2 - self.whole];
        a + (b - a) * self.frac
    }
}

/// First-order lag with time constant `tau`, discretised exactly for a sample time `dt`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderLag {
    alpha: f64,
    pub state: f64,
    initialised: bool,
}

impl FirstOrderLag {
    pub fn new(tau: f64, dt: f64) -> Self {
        let alpha = if tau <= 0.0 {
            1.0
        } else {
            1.0 - (-dt / tau).exp()
        };
        FirstOrderLag {
            alpha,
            state: 0.0,
            initialised: false,
        }
    }
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    pub fn update(&mut self, x: f64) -> f64 {
        if !self.initialised {
            self.state = x;
            self.initialised = true;
        } else {
            self.state += self.alpha * (x - self.state);
        }
        self.state
    }
}

/// Quantise to a step (no-op for quantum 0).
pub fn quantize(x: f64, quantum: f64) -> f64 {
    if quantum > 0.0 {
        (x / quantum).round() * quantum
    } else {
        x
    }
}
