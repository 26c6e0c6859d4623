//! Confounded effects tested as a group: a payload is one mass seen consistently on every
//! gravity-loaded joint, whereas a torque-constant error is a separate scale on each. On one
//! joint the two look alike (both scale its gravity torque), so the per-joint fits read a
//! payload as torque constants; across the joints the payload is one parameter where the
//! torque constants are three. The group test fits both hypotheses on the same data and keeps
//! the payload when it explains the joints as well with its one parameter.

use super::features::{design, ModelFeatures, Term};
use super::identify::{JointFit, MIN_GAIN};
use super::linalg::predict;
use super::signals::{Signals, Splits};
use crate::robot::DOF;

/// The joints a payload loads through gravity that the test uses (shoulder, elbow, wrist 1).
pub const GRAVITY_JOINTS: [usize; 3] = [1, 2, 3];

/// Both hypotheses on the gravity joints.
#[derive(Debug, Clone)]
pub struct PayloadGroup {
    pub joints: Vec<usize>,
    /// The common payload mass (kg) with the documented drive gains, and its standard error.
    pub mass: f64,
    pub mass_sd: f64,
    /// Its centre of mass in the flange frame (m), from the first moment m·c the static
    /// gravity columns resolve, and the standard errors.
    pub com: [f64; 3],
    pub com_sd: [f64; 3],
    /// Validation MAE summed over the joints: one payload vs a free slope per joint.
    pub val_payload: f64,
    pub val_torque_constants: f64,
    /// The payload explains the joints within [`MIN_GAIN`] of the free slopes, with a
    /// positive mass.
    pub prefer_payload: bool,
}

/// Fit one payload shared by the gravity joints — its mass and first moment m·c (slopes fixed
/// at 1/k, every other term of each joint's selected model free) — against the per-joint models
/// with their free slopes. A tool's centre of mass sits centimetres off the flange: without it
/// the mass comes out wrong and a link mass takes up the difference.
/// `None` when fewer than two of those joints move with an identifiable slope.
pub fn payload_group(
    sig: &Signals,
    mf: &ModelFeatures,
    fits: &[JointFit],
    sp: &Splits,
    k: &[f64; DOF],
) -> Option<PayloadGroup> {
    let joints: Vec<usize> = GRAVITY_JOINTS
        .iter()
        .copied()
        .filter(|&j| fits[j].moving && fits[j].theta[0] > 0.0)
        .collect();
    if joints.len() < 2 {
        return None;
    }
    // Per joint: the selected model without a payload of its own, plus the payload column
    // (last), all through the joint's lag.
    let designs: Vec<Vec<Vec<f64>>> = joints
        .iter()
        .map(|&j| {
            let mut m = fits[j].model.clone();
            m.terms.retain(|t| *t != Term::Payload);
            m.terms.push(Term::Payload);
            design(sig, mf, j, &m)
        })
        .collect();
    // Unknowns: the mass, the first moment (3), then each joint's columns other than τ^sim and
    // the payload.
    const SHARED: usize = 4;
    let widths: Vec<usize> = designs.iter().map(|c| c.len() - 2).collect();
    let p = SHARED + widths.iter().sum::<usize>();
    let mut a = nalgebra::DMatrix::<f64>::zeros(p, p);
    let mut b = nalgebra::DVector::<f64>::zeros(p);
    let mut row = nalgebra::DVector::<f64>::zeros(p);
    let rows = |g: usize, t: usize, row: &mut nalgebra::DVector<f64>| -> f64 {
        let (j, cols) = (joints[g], &designs[g]);
        row.fill(0.0);
        let last = cols.len() - 1;
        row[0] = cols[last][t] / k[j];
        for i in 0..3 {
            row[1 + i] = mf.payload[j][1 + i][t] / k[j];
        }
        let off = SHARED + widths[..g].iter().sum::<usize>();
        for c in 1..last {
            row[off + c - 1] = cols[c][t];
        }
        sig.y[j][t] - cols[0][t] / k[j]
    };
    for g in 0..joints.len() {
        for t in sp.fit() {
            let y = rows(g, t, &mut row);
            a.ger(1.0, &row, &row, 1.0);
            b.axpy(y, &row, 1.0);
        }
    }
    let scale = (0..p).map(|i| a[(i, i)]).fold(0.0, f64::max).max(1e-300);
    for i in 0..p {
        a[(i, i)] += 1e-12 * scale;
    }
    let chol = a.clone().cholesky()?;
    let th = chol.solve(&b);
    let (mut val_payload, mut sse, mut m_fit) = (0.0, 0.0, 0usize);
    for g in 0..joints.len() {
        let v = sp.val();
        let n = v.len().max(1) as f64;
        val_payload += v
            .map(|t| (rows(g, t, &mut row) - row.dot(&th)).abs())
            .sum::<f64>()
            / n;
        for t in sp.fit() {
            sse += (rows(g, t, &mut row) - row.dot(&th)).powi(2);
            m_fit += 1;
        }
    }
    let sigma2 = sse / (m_fit.saturating_sub(p)).max(1) as f64;
    let inv = chol.inverse();
    let sd = |i: usize| (sigma2 * inv[(i, i)]).sqrt();
    let mass_sd = sd(0);
    // The free-slope models, as selected (their own payload term, if any, left out).
    let mut val_torque_constants = 0.0;
    for (g, &j) in joints.iter().enumerate() {
        let cols = &designs[g][..designs[g].len() - 1];
        let th = super::linalg::lstsq(cols, &sig.y[j], sp.fit())?;
        let v = sp.val();
        let n = v.len().max(1) as f64;
        val_torque_constants += v
            .map(|t| (sig.y[j][t] - predict(cols, &th, t)).abs())
            .sum::<f64>()
            / n;
    }
    let mass = th[0];
    let per_kg = |x: f64| if mass > 0.0 { x / mass } else { 0.0 };
    Some(PayloadGroup {
        joints,
        mass,
        mass_sd,
        com: std::array::from_fn(|i| per_kg(th[1 + i])),
        com_sd: std::array::from_fn(|i| per_kg(sd(1 + i))),
        val_payload,
        val_torque_constants,
        prefer_payload: mass > 3.0 * mass_sd
            && val_payload <= val_torque_constants * (1.0 + MIN_GAIN),
    })
}
