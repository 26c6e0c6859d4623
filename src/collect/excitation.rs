//! Identification excitations besides the random waypoints:
//!
//! - [`Fourier`]: periodic joint trajectories, a finite Fourier series per joint (the excitation
//!   of dynamic-parameter identification on UR arms: band-limited, so it excites inertia, gravity
//!   and friction without the high-frequency content the drives filter), faded in over the
//!   first 2 s, kept within the velocity limits and above the table;
//! - [`Sweeps`]: slow constant-velocity sweeps, one joint at a time, at a ladder of speeds
//!   from 0.01 rad/s up — the plateaus a friction curve (Coulomb, Stribeck, viscous) is read
//!   from.

use nalgebra::Isometry3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::trajectory::{lowest_point, min_duration, Segment};
use crate::config::CollectSection;
use crate::robot::{Joints, RobotModel, DOF};

/// Fundamental period of the Fourier excitation (s) and its number of harmonics (0.1–0.5 Hz).
pub const FOURIER_PERIOD_S: f64 = 10.0;
pub const FOURIER_HARMONICS: usize = 5;
/// Largest excursion from the centre pose per joint (rad): base and wrists wider.
const FOURIER_AMPLITUDE: Joints = [0.8, 0.5, 0.5, 0.8, 0.8, 1.0];
/// Fade-in time (s).
const FADE_S: f64 = 2.0;

/// A Fourier-series excitation about a centre pose.
#[derive(Debug, Clone)]
pub struct Fourier {
    centre: Joints,
    /// Per joint and harmonic: sine and cosine amplitudes (rad).
    a: [[f64; FOURIER_HARMONICS]; DOF],
    b: [[f64; FOURIER_HARMONICS]; DOF],
    w: f64,
}

impl Fourier {
    /// Random coefficients from `seed` (amplitudes falling as 1/harmonic), scaled so that each
    /// joint stays within its excursion and `speed_fraction[1]` of its velocity limit, and
    /// shrunk until every collision shape stays `table_clearance` above the base plane over a
    /// period.
    pub fn new(
        model: &RobotModel,
        cfg: &CollectSection,
        mount: Isometry3<f64>,
        centre: Joints,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4655_5249_4552);
        let w = 2.0 * std::f64::consts::PI / FOURIER_PERIOD_S;
        let mut f = Fourier {
            centre,
            a: [[0.0; FOURIER_HARMONICS]; DOF],
            b: [[0.0; FOURIER_HARMONICS]; DOF],
            w,
        };
        for j in 0..DOF {
            for l in 0..FOURIER_HARMONICS {
                let s = 1.0 / (l + 1) as f64;
                f.a[j][l] = rng.random_range(-1.0..1.0) * s;
                f.b[j][l] = rng.random_range(-1.0..1.0) * s;
            }
        }
        // Scale each joint to its excursion and speed bound over the fade-in and one period
        // (position and velocity are linear in the coefficients), with 2 % to spare for the
        // grid's sampling.
        let horizon = FADE_S + FOURIER_PERIOD_S;
        let grid: Vec<f64> = (0..=2400).map(|k| k as f64 * horizon / 2400.0).collect();
        for j in 0..DOF {
            let (mut pmax, mut vmax) = (0.0f64, 0.0f64);
            for &t in &grid {
                let (p, v) = f.faded(j, t);
                pmax = pmax.max(p.abs());
                vmax = vmax.max(v.abs());
            }
            let vlim = cfg.speed_fraction[1] * model.joints[j].limits.velocity;
            let k = 0.98 * (FOURIER_AMPLITUDE[j] / pmax.max(1e-9)).min(vlim / vmax.max(1e-9));
            for l in 0..FOURIER_HARMONICS {
                f.a[j][l] *= k;
                f.b[j][l] *= k;
            }
        }
        for _ in 0..20 {
            let low = grid
                .iter()
                .map(|&t| lowest_point(model, &mount, &f.sample(t).0))
                .fold(f64::INFINITY, f64::min);
            if low >= cfg.table_clearance {
                break;
            }
            for j in 0..DOF {
                for l in 0..FOURIER_HARMONICS {
                    f.a[j][l] *= 0.8;
                    f.b[j][l] *= 0.8;
                }
            }
        }
        f
    }

    /// Excursion and velocity of joint `j` from the series alone.
    fn joint(&self, j: usize, t: f64) -> (f64, f64) {
        let (mut p, mut v) = (0.0, 0.0);
        for l in 0..FOURIER_HARMONICS {
            let wl = self.w * (l + 1) as f64;
            let (s, c) = (wl * t).sin_cos();
            p += self.a[j][l] * s + self.b[j][l] * (c - 1.0);
            v += wl * (self.a[j][l] * c - self.b[j][l] * s);
        }
        (p, v)
    }

    /// Joint `j`'s excursion and velocity with the fade-in: the series times a smoothstep over
    /// the first 2 s.
    fn faded(&self, j: usize, t: f64) -> (f64, f64) {
        let s = (t / FADE_S).clamp(0.0, 1.0);
        let (e, de) = if s < 1.0 {
            (s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s) / FADE_S)
        } else {
            (1.0, 0.0)
        };
        let (p, v) = self.joint(j, t);
        (e * p, e * v + de * p)
    }

    /// The command at time `t` from the start: the series (zero at t = 0, so it starts at rest
    /// at the centre pose) faded in over the first 2 s, periodic after.
    pub fn sample(&self, t: f64) -> (Joints, Joints) {
        let mut q = self.centre;
        let mut qd = [0.0; DOF];
        for j in 0..DOF {
            let (p, v) = self.faded(j, t);
            q[j] += p;
            qd[j] = v;
        }
        (q, qd)
    }
}

/// The speeds of the friction sweeps (rad/s), each capped at half the joint's limit; slow and
/// fast alternate so that any stretch of the recording (the diagnosis holds out the last
/// fifth) holds both.
pub const SWEEP_SPEEDS: [f64; 7] = [0.01, 0.8, 0.02, 0.4, 0.05, 0.2, 0.1];
/// Half-range of a sweep about the centre pose (rad) and the longest plateau (s).
const SWEEP_HALF_RANGE: Joints = [0.6, 0.4, 0.4, 0.8, 0.8, 1.0];
const SWEEP_PLATEAU_S: f64 = 6.0;
const SWEEP_ACCEL: f64 = 1.0;

/// Slow constant-velocity sweeps: joint by joint, speed by speed, out and back.
#[derive(Debug, Clone)]
pub struct Sweeps {
    centre: Joints,
    vlim: Joints,
    next: usize,
}

impl Sweeps {
    pub fn new(model: &RobotModel, centre: Joints) -> Self {
        Sweeps {
            centre,
            vlim: std::array::from_fn(|j| 0.5 * model.joints[j].limits.velocity),
            next: 0,
        }
    }

    /// The next sweep's commands at `dt`: joint `j` from the centre out by up to its half-range
    /// at one speed (a trapezoidal velocity law), back past the centre, and home, then a 0.5 s
    /// rest. Joints take turns at each speed (every joint moves in every part of the
    /// recording), then the next speed; the ladder repeats.
    pub fn next_chunk(&mut self, dt: f64) -> Vec<(Joints, Joints)> {
        let j = self.next % DOF;
        let v = SWEEP_SPEEDS[(self.next / DOF) % SWEEP_SPEEDS.len()].min(self.vlim[j]);
        self.next += 1;
        let d = SWEEP_HALF_RANGE[j].min(v * SWEEP_PLATEAU_S / 2.0);
        let c = self.centre[j];
        let mut out = Vec::new();
        for (from, to) in [(c, c + d), (c + d, c - d), (c - d, c)] {
            out.extend(
                trapezoid(from, to, v, SWEEP_ACCEL, dt)
                    .into_iter()
                    .map(|(p, pv)| {
                        let mut q = self.centre;
                        let mut qd = [0.0; DOF];
                        q[j] = p;
                        qd[j] = pv;
                        (q, qd)
                    }),
            );
        }
        let rest = (0.5 / dt).round() as usize;
        out.extend(std::iter::repeat_n((self.centre, [0.0; DOF]), rest));
        out
    }
}

/// Samples (position, velocity) every `dt` of a move `from → to` with peak speed `v` and
/// acceleration `a` (a triangle when the move is too short for a plateau).
fn trapezoid(from: f64, to: f64, v: f64, a: f64, dt: f64) -> Vec<(f64, f64)> {
    let d = (to - from).abs();
    let sgn = (to - from).signum();
    let (ta, vp) = if v * v / a > d {
        let vp = (a * d).sqrt();
        (vp / a, vp)
    } else {
        (v / a, v)
    };
    let tc = (d - vp * ta) / vp;
    let total = 2.0 * ta + tc;
    let n = (total / dt).ceil() as usize;
    (1..=n)
        .map(|k| {
            let t = (k as f64 * dt).min(total);
            let (s, sv) = if t < ta {
                (0.5 * a * t * t, a * t)
            } else if t < ta + tc {
                (0.5 * a * ta * ta + vp * (t - ta), vp)
            } else {
                let r = total - t;
                (d - 0.5 * a * r * r, a * r)
            };
            (from + sgn * s, sgn * sv)
        })
        .collect()
}

/// From `q0` to `q1` with the quintic law at a quarter of the velocity limits, then `dwell` s.
pub fn approach(model: &RobotModel, q0: Joints, q1: Joints, accel: f64, dwell: f64) -> Segment {
    let vmax: Joints = std::array::from_fn(|j| 0.25 * model.joints[j].limits.velocity);
    let dq: Joints = std::array::from_fn(|j| q1[j] - q0[j]);
    Segment {
        q0,
        q1,
        duration: min_duration(&dq, &vmax, accel),
        dwell,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourier_starts_at_rest_at_the_centre_and_keeps_to_its_limits() {
        let cfg = crate::config::Config::profile("quick").unwrap();
        let model = RobotModel::builtin(cfg.robot.model);
        let mount = crate::sim::mount_pose(&cfg);
        let home = cfg.sim.home_q;
        let f = Fourier::new(&model, &cfg.collect, mount, home, 3);
        let (q0, qd0) = f.sample(0.0);
        assert_eq!(q0, home);
        assert!(qd0.iter().all(|v| v.abs() < 1e-12));
        let mut moved = [0.0f64; DOF];
        for k in 0..3000 {
            let t = k as f64 * 0.01;
            let (q, qd) = f.sample(t);
            assert!(lowest_point(&model, &mount, &q) >= cfg.collect.table_clearance - 1e-9);
            for j in 0..DOF {
                let vlim = cfg.collect.speed_fraction[1] * model.joints[j].limits.velocity;
                assert!(
                    qd[j].abs() <= vlim * 1.0001,
                    "joint {j} at {t} s: {}",
                    qd[j]
                );
                assert!((q[j] - home[j]).abs() <= FOURIER_AMPLITUDE[j] + 1e-9);
                moved[j] = moved[j].max((q[j] - home[j]).abs());
            }
            // Periodic after the fade-in.
            if t > FADE_S {
                let (q2, _) = f.sample(t + FOURIER_PERIOD_S);
                assert!((0..DOF).all(|j| (q2[j] - q[j]).abs() < 1e-9));
            }
        }
        assert!(
            moved.iter().all(|m| *m > 0.05),
            "every joint moves: {moved:?}"
        );
    }

    #[test]
    fn trapezoid_reaches_its_target_at_its_speed() {
        let s = trapezoid(0.2, -0.4, 0.1, 1.0, 1.0 / 120.0);
        let (p, v) = *s.last().unwrap();
        assert!((p + 0.4).abs() < 1e-9 && v.abs() < 1e-9);
        let vmax = s.iter().map(|x| x.1.abs()).fold(0.0, f64::max);
        assert!((vmax - 0.1).abs() < 1e-9);
        // Positions are continuous: no step larger than the speed allows.
        for w in s.windows(2) {
            assert!((w[1].0 - w[0].0).abs() <= 0.1 / 120.0 + 1e-12);
        }
    }
}
