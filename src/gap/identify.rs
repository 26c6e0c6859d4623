//! Which effect: grey-box terms fitted per joint on the training split, ranked by the error
//! reduction they bring on a validation block (the last quarter of the training split), and
//! added by forward selection until none reduces the validation MAE by at least
//! `MIN_GAIN` (relative). The final structure is refitted on the whole training split and scored
//! on the held-out 20 %. Uncertainties come from a moving-block bootstrap of the training split.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::features::{design, JointModel, ModelFeatures, Term, REST_V, SIGN_V};
use super::linalg::{lstsq, mae, predict};
use super::plausible::STRIBECK_RATIO;
use super::signals::{Signals, Splits};

/// Smallest relative validation-MAE reduction that admits a term.
pub const MIN_GAIN: f64 = 0.02;
/// Richer friction (Stribeck on top of Coulomb) must earn more.
pub const MIN_GAIN_STRIBECK: f64 = 0.25;
/// Smallest absolute reduction, as a fraction of the joint's initial (calibrated) validation
/// MAE: a term must explain at least 1 % of the gap it was asked to explain.
pub const MIN_GAIN_OF_GAP: f64 = 0.01;
/// And at least 0.1 mA: a tenth of a UR drive's current resolution (1 mA).
pub const MIN_GAIN_ABS: f64 = 1e-4;

const DELAY_GRID_MS: [f64; 25] = [
    1., 2., 3., 4., 5., 6., 7., 8., 9., 10., 12., 14., 16., 18., 20., 22., 25., 28., 31., 35., 40.,
    45., 50., 60., 70.,
];
const LAG_GRID_MS: [f64; 22] = [
    1., 2., 3., 4., 5., 6., 7., 8., 9., 10., 12., 14., 16., 18., 20., 22., 25., 28., 32., 36., 40.,
    50.,
];
/// Velocity scales of the Stribeck hump tried (rad/s).
pub const STRIBECK_VS: [f64; 5] = [0.02, 0.05, 0.1, 0.2, 0.4];

/// One accepted step of a joint's selection.
#[derive(Debug, Clone)]
pub struct Step {
    pub what: Candidate,
    pub held_before: f64,
    pub held_after: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Candidate {
    Term(Term),
    Delay(f64),
    Lag(f64),
}

/// The fitted model of one joint.
#[derive(Debug, Clone)]
pub struct JointFit {
    pub joint: usize,
    pub model: JointModel,
    pub theta: Vec<f64>,
    /// Bootstrap standard deviation of each θ.
    pub theta_std: Vec<f64>,
    pub steps: Vec<Step>,
    pub held_mae_calibrated: f64,
    pub held_mae_final: f64,
    pub residual_std: f64,
    /// Standard deviation of the joint's τ^sim over the training split (N·m): how much its
    /// load varies, moving or not (a resting elbow's gravity torque changes as the shoulder
    /// swings).
    pub tau_spread: f64,
    /// The final slope implies a torque constant inside its plausible range
    /// ([`Bounds::slope`]).
    pub slope_in_range: bool,
    pub moving: bool,
    /// Terms of the final model that a confounded alternative explains as well.
    pub ambiguous: Vec<Ambiguity>,
}

/// A chosen term and an alternative that fits the same joint's validation block within
/// [`MIN_GAIN`]: the recording cannot tell them apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ambiguity {
    pub chosen: Term,
    pub alternative: Term,
    pub val_mae_chosen: f64,
    pub val_mae_alternative: f64,
}

/// The terms that explain the same signal as `t` on joint `j` (the confounder groups): dry
/// friction with and without a load dependence; the masses that load the gravity joints.
pub fn confounders(t: Term, j: usize) -> Vec<Term> {
    let masses = || -> Vec<Term> {
        let mut v = vec![Term::Payload];
        if j == 1 || j == 2 {
            v.extend((j..4).map(Term::LinkMass));
        }
        v
    };
    match t {
        Term::Coulomb => vec![Term::Load],
        Term::Load => vec![Term::Coulomb],
        Term::Payload | Term::LinkMass(_) => masses().into_iter().filter(|u| *u != t).collect(),
        _ => Vec::new(),
    }
}

/// Validation MAE of `m` fitted on the fit block: over the whole validation block and over each
/// of its halves (a term must help on both to be admitted).
fn eval(
    sig: &Signals,
    mf: &ModelFeatures,
    j: usize,
    m: &JointModel,
    sp: &Splits,
) -> Option<(f64, [f64; 2])> {
    let cols = design(sig, mf, j, m);
    let th = lstsq(&cols, &sig.y[j], sp.fit())?;
    let v = sp.val();
    let mid = v.start + v.len() / 2;
    Some((
        mae(&cols, &th, &sig.y[j], v.clone()),
        [
            mae(&cols, &th, &sig.y[j], v.start..mid),
            mae(&cols, &th, &sig.y[j], mid..v.end),
        ],
    ))
}

fn admits(cur: &(f64, [f64; 2]), new: &(f64, [f64; 2]), gain: f64, gap: f64) -> bool {
    (0..2).all(|h| new.1[h] < cur.1[h] * (1.0 - gain))
        && cur.0 - new.0 > (MIN_GAIN_OF_GAP * gap).max(MIN_GAIN_ABS)
}

fn with(m: &JointModel, c: Candidate) -> JointModel {
    let mut m2 = m.clone();
    match c {
        Candidate::Term(t) => m2.terms.push(t),
        Candidate::Delay(d) => m2.delay = d,
        Candidate::Lag(l) => m2.lag = l,
    }
    m2
}

/// The best cycles-per-revolution of a ripple in the residual (periodogram over q).
fn ripple_cycles(sig: &Signals, j: usize, resid: &[f64], sp: &Splits) -> f64 {
    let mut best = (0.0, 0.0);
    for c in (4..=150).map(|c| c as f64) {
        let (mut s, mut co) = (0.0, 0.0);
        for k in sp.fit() {
            s += resid[k] * (c * sig.q[j][k]).sin();
            co += resid[k] * (c * sig.q[j][k]).cos();
        }
        let p = s * s + co * co;
        if p > best.1 {
            best = (c, p);
        }
    }
    best.0
}

/// Forward selection for joint `j`.
/// The command delay seen in the motion: the shift of the simulated joint motion that best
/// matches the hardware's (a current-loop lag does not move the joint, a command delay does).
/// `None` unless it explains at least 20 % of the motion gap on both validation halves.
pub fn motion_delay(sig: &Signals, j: usize, slope: f64, kp: f64, sp: &Splits) -> Option<f64> {
    let n = sig.n;
    let dtau: Vec<f64> = (0..n)
        .map(|k| (sig.y[j][k] / slope - sig.tau[j][k]) / kp)
        .collect();
    let v = sp.val();
    let mid = v.start + v.len() / 2;
    let score = |d: f64| -> Option<[f64; 2]> {
        let sim = if d > 0.0 {
            super::linalg::shift(&sig.sim_q[j], d)
        } else {
            sig.sim_q[j].clone()
        };
        let y: Vec<f64> = (0..n).map(|k| sig.q[j][k] - sim[k]).collect();
        let cols = vec![dtau.clone(), vec![1.0; n]];
        let th = lstsq(&cols, &y, sp.fit())?;
        Some([
            mae(&cols, &th, &y, v.start..mid),
            mae(&cols, &th, &y, mid..v.end),
        ])
    };
    let base = score(0.0)?;
    let best = DELAY_GRID_MS
        .iter()
        .filter_map(|ms| {
            let d = ms * 1e-3 / sig.dt;
            score(d).map(|s| (d, s))
        })
        .min_by(|a, b| (a.1[0] + a.1[1]).total_cmp(&(b.1[0] + b.1[1])))?;
    ((0..2).all(|h| best.1[h] < 0.8 * base[h])).then_some(best.0)
}

/// The physically plausible values of one joint's current model (`plausible.rs`), in the
/// units of its coefficients: a candidate term is admitted only if the fit with it keeps every
/// mass-like coefficient and the current/torque slope inside them. Without the bounds, the
/// inverse-dynamics columns of the link masses and the payload (computed from the *measured*
/// motion) can stand in for τ^sim itself when the motion differs from the simulation (a missed
/// backlash, a stiffer position loop): the slope collapses and a link mass ×2–4 explains the
/// current — a fit that says nothing about the arm.
#[derive(Debug, Clone, Copy)]
pub struct Bounds {
    /// The current/torque slope a (A/N·m): 1/(scale·k) over the plausible torque-constant scales.
    pub slope: [f64; 2],
    /// A link's mass scale (1 + coefficient/a).
    pub link_scale: [f64; 2],
    /// Payload mass (kg).
    pub payload: [f64; 2],
    /// The armature the fit adds to the simulator's own (kg·m²): the plausible total minus it.
    pub armature_extra: [f64; 2],
}

impl Bounds {
    /// Whether the coefficients `th` of model `m` stay physical. The slope is checked only where
    /// it is identifiable at all (`slope_free`: the calibrated fit's slope is itself plausible).
    fn admit(&self, m: &JointModel, th: &[f64], slope_free: bool) -> bool {
        let a = th[0];
        let inside = |r: [f64; 2], x: f64| x >= r[0] && x <= r[1];
        if slope_free && !inside(self.slope, a) {
            return false;
        }
        if !(a > 0.0) {
            // Coefficients in torque units need a positive slope.
            return !m
                .terms
                .iter()
                .any(|t| matches!(t, Term::LinkMass(_) | Term::Payload | Term::Armature));
        }
        // Friction opposes motion: its coefficients are not negative, and a Stribeck hump sits
        // on a sliding (Coulomb) level that does not vanish at speed.
        let coulomb = m
            .terms
            .iter()
            .position(|t| *t == Term::Coulomb)
            .map(|i| th[2 + m.terms[..i].iter().map(Term::columns).sum::<usize>()] / a);
        let mut col = 2;
        for t in &m.terms {
            let c = th[col] / a;
            let ok = match t {
                Term::LinkMass(_) => inside(self.link_scale, 1.0 + c),
                Term::Payload => inside(self.payload, c),
                Term::Armature => inside(self.armature_extra, c),
                Term::Coulomb | Term::Viscous | Term::Load => c >= 0.0,
                Term::Stribeck(_) => coulomb.is_some_and(|tc| {
                    tc > 0.0 && c >= 0.0 && inside(STRIBECK_RATIO, (tc + c) / tc)
                }),
                _ => true,
            };
            if !ok {
                return false;
            }
            col += t.columns();
        }
        true
    }
}

pub fn select_joint(
    sig: &Signals,
    mf: &ModelFeatures,
    j: usize,
    sp: &Splits,
    fixed_delay: Option<f64>,
    bounds: &Bounds,
) -> JointFit {
    let moving = sig.moves(j, sp, false);
    let mut m = JointModel {
        delay: fixed_delay.unwrap_or(0.0),
        ..JointModel::default()
    };
    let mut cur = eval(sig, mf, j, &m, sp).unwrap_or((f64::INFINITY, [f64::INFINITY; 2]));
    let gap = cur.0;
    let fitted = |mm: &JointModel| lstsq(&design(sig, mf, j, mm), &sig.y[j], sp.fit());
    let slope_free = fitted(&m)
        .map(|th| th[0] >= bounds.slope[0] && th[0] <= bounds.slope[1])
        .unwrap_or(false);
    // Whether the fit of a model keeps its physical coefficients plausible.
    let plausible = |mm: &JointModel| {
        fitted(mm)
            .map(|th| bounds.admit(mm, &th, slope_free))
            .unwrap_or(false)
    };
    let mut accepted: Vec<(Candidate, f64, f64)> = Vec::new();
    loop {
        let mut cands: Vec<Candidate> = Vec::new();
        let has = |t: &dyn Fn(&Term) -> bool| m.terms.iter().any(t);
        if moving {
            if !has(&|t| *t == Term::Coulomb) {
                cands.push(Candidate::Term(Term::Coulomb));
            } else if !has(&|t| matches!(t, Term::Stribeck(_))) {
                cands.extend(
                    STRIBECK_VS
                        .iter()
                        .map(|v| Candidate::Term(Term::Stribeck(*v))),
                );
            }
            if !has(&|t| *t == Term::Viscous) {
                cands.push(Candidate::Term(Term::Viscous));
            }
            if !has(&|t| *t == Term::Load) {
                cands.push(Candidate::Term(Term::Load));
            }
            if !has(&|t| *t == Term::Armature) {
                cands.push(Candidate::Term(Term::Armature));
            }
            // A command delay moves the joint as well: it is taken from the motion
            // (`motion_delay`), never invented by the current channel alone.
            if !has(&|t| matches!(t, Term::Ripple(_))) {
                let cols = design(sig, mf, j, &m);
                if let Some(th) = lstsq(&cols, &sig.y[j], sp.fit()) {
                    let resid: Vec<f64> = (0..sig.n)
                        .map(|k| sig.y[j][k] - predict(&cols, &th, k))
                        .collect();
                    cands.push(Candidate::Term(Term::Ripple(ripple_cycles(
                        sig, j, &resid, sp,
                    ))));
                }
            }
        }
        if m.lag == 0.0 {
            cands.extend(LAG_GRID_MS.iter().map(|l| Candidate::Lag(l * 1e-3)));
        }
        // Mass terms move the gravity load of every joint below them: they are looked for on the
        // gravity-loaded shoulder and elbow only, where they show most, and then hold for all.
        // A payload loads wrist 1 too; the mass of wrist 2 and 3 cannot be told from a payload
        // and is not a candidate.
        let gravity_joint = j == 1 || j == 2;
        if (1..=3).contains(&j) && !has(&|t| *t == Term::Payload) {
            cands.push(Candidate::Term(Term::Payload));
        }
        let mass_links = if gravity_joint { j..4 } else { 0..0 };
        for i in mass_links {
            if !has(&|t| *t == Term::LinkMass(i)) {
                cands.push(Candidate::Term(Term::LinkMass(i)));
            }
        }
        let best = cands
            .iter()
            .filter_map(|c| eval(sig, mf, j, &with(&m, *c), sp).map(|e| (*c, e)))
            .filter(|(c, e)| {
                admits(
                    &cur,
                    e,
                    if matches!(c, Candidate::Term(Term::Stribeck(_))) {
                        MIN_GAIN_STRIBECK
                    } else {
                        MIN_GAIN
                    },
                    gap,
                )
            })
            // A Stribeck curve is a breakaway hump: static friction above the Coulomb level.
            .filter(|(c, _)| match c {
                Candidate::Term(Term::Stribeck(_)) => {
                    let mm = with(&m, *c);
                    let cols = design(sig, mf, j, &mm);
                    lstsq(&cols, &sig.y[j], sp.fit())
                        .map(|th| th[th.len() - 1] * th[0] > 0.0)
                        .unwrap_or(false)
                }
                _ => true,
            })
            // Constrained selection: a term that helps only with unphysical values explains
            // nothing about the arm.
            .filter(|(c, _)| plausible(&with(&m, *c)))
            .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0));
        match best {
            Some((c, e)) => {
                accepted.push((c, cur.0, e.0));
                m = with(&m, c);
                cur = e;
            }
            None => break,
        }
    }
    // Identifiability: a chosen term that a confounded alternative replaces at the same
    // validation error is reported as ambiguous, not as the explanation.
    let mut ambiguous = Vec::new();
    for (i, t) in m.terms.iter().enumerate() {
        for u in confounders(*t, j) {
            if m.terms.contains(&u) {
                continue;
            }
            let mut mm = m.clone();
            mm.terms[i] = u;
            if let (true, Some(e)) = (plausible(&mm), eval(sig, mf, j, &mm, sp)) {
                if e.0 <= cur.0 * (1.0 + MIN_GAIN) {
                    ambiguous.push(Ambiguity {
                        chosen: *t,
                        alternative: u,
                        val_mae_chosen: cur.0,
                        val_mae_alternative: e.0,
                    });
                }
            }
        }
    }
    // Refit every prefix on the whole training split and score it on the held-out part.
    let held = |mm: &JointModel| -> (f64, Vec<f64>, Vec<Vec<f64>>) {
        let cols = design(sig, mf, j, mm);
        let th = lstsq(&cols, &sig.y[j], sp.train()).unwrap_or_else(|| vec![0.0; cols.len()]);
        (mae(&cols, &th, &sig.y[j], sp.held()), th, cols)
    };
    // Stribeck contains Coulomb (docs/CONTRACT.md §8): keep the richer curve only if the held-out data
    // prefer it by a clear margin.
    if let Some(pos) = m.terms.iter().position(|t| matches!(t, Term::Stribeck(_))) {
        let mut simpler = m.clone();
        simpler.terms.remove(pos);
        let (h_rich, _, _) = held(&m);
        let (h_simple, _, _) = held(&simpler);
        if h_rich > h_simple * (1.0 - MIN_GAIN_STRIBECK) {
            let st = m.terms[pos];
            m = simpler;
            accepted.retain(|(c, _, _)| *c != Candidate::Term(st));
        }
    }
    let mut prefix = JointModel::default();
    let (held_cal, _, _) = held(&prefix);
    let mut steps = Vec::new();
    let mut prev = held_cal;
    if let Some(d) = fixed_delay {
        prefix.delay = d;
        let (h, _, _) = held(&prefix);
        steps.push(Step {
            what: Candidate::Delay(d),
            held_before: prev,
            held_after: h,
        });
        prev = h;
    }
    for (c, vb, va) in &accepted {
        prefix = with(&prefix, *c);
        let (h, _, _) = held(&prefix);
        let _ = (vb, va);
        steps.push(Step {
            what: *c,
            held_before: prev,
            held_after: h,
        });
        prev = h;
    }
    let (held_final, theta, cols) = held(&m);
    let resid: Vec<f64> = sp
        .held()
        .map(|k| sig.y[j][k] - predict(&cols, &theta, k))
        .collect();
    let mean = resid.iter().sum::<f64>() / resid.len().max(1) as f64;
    let residual_std =
        (resid.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / resid.len().max(1) as f64).sqrt();
    let theta_std = bootstrap(&cols, &sig.y[j], sp, 30, 1000 + j as u64);
    let slope_in_range = theta
        .first()
        .is_some_and(|a| (bounds.slope[0]..=bounds.slope[1]).contains(a));
    let tau_train: Vec<f64> = sp.train().map(|k| sig.tau[j][k]).collect();
    let tau_mean = tau_train.iter().sum::<f64>() / tau_train.len().max(1) as f64;
    let tau_spread = (tau_train
        .iter()
        .map(|t| (t - tau_mean).powi(2))
        .sum::<f64>()
        / tau_train.len().max(1) as f64)
        .sqrt();
    JointFit {
        joint: j,
        model: m,
        theta,
        theta_std,
        steps,
        held_mae_calibrated: held_cal,
        held_mae_final: held_final,
        residual_std,
        tau_spread,
        slope_in_range,
        moving,
        ambiguous,
    }
}

/// Moving-block bootstrap (2 s blocks) of the least-squares coefficients on the training split.
pub fn bootstrap(cols: &[Vec<f64>], y: &[f64], sp: &Splits, reps: usize, seed: u64) -> Vec<f64> {
    let block = 240usize;
    let train = sp.train();
    let len = train.len();
    if len < 2 * block {
        return vec![f64::NAN; cols.len()];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws: Vec<Vec<f64>> = Vec::new();
    for _ in 0..reps {
        let mut idx = Vec::with_capacity(len);
        while idx.len() < len {
            let s = train.start + rng.random_range(0..len - block);
            idx.extend(s..s + block);
        }
        idx.truncate(len);
        let bc: Vec<Vec<f64>> = cols
            .iter()
            .map(|c| idx.iter().map(|&k| c[k]).collect())
            .collect();
        let by: Vec<f64> = idx.iter().map(|&k| y[k]).collect();
        if let Some(th) = lstsq(&bc, &by, 0..len) {
            draws.push(th);
        }
    }
    (0..cols.len())
        .map(|c| {
            let m = draws.iter().map(|d| d[c]).sum::<f64>() / draws.len().max(1) as f64;
            (draws.iter().map(|d| (d[c] - m).powi(2)).sum::<f64>()
                / (draws.len().max(2) - 1) as f64)
                .sqrt()
        })
        .collect()
}

/// Smallest relative reduction of the motion-gap MAE (each validation half) for backlash or gains.
pub const MOTION_GAIN: f64 = 0.20;

/// Motion channel of one joint: q_hw − q_sim explained by the delay (−d·q̇), the extra torque
/// the drive delivers (Δτ/kp), and, if selected, backlash (sgn q̇_cmd) and softer gains (e_sim).
#[derive(Debug, Clone)]
pub struct MotionFit {
    pub joint: usize,
    pub backlash: Option<(f64, f64)>,
    pub kp_scale: Option<(f64, f64)>,
    pub held_before: f64,
    pub held_after: f64,
}

pub fn select_motion(
    sig: &Signals,
    j: usize,
    slope: f64,
    kp: f64,
    delay: f64,
    sp: &Splits,
) -> MotionFit {
    let n = sig.n;
    // The command delay found in the current channel moves the whole motion: compare with the
    // delayed simulation.
    let sim_d = if delay > 0.0 {
        super::linalg::shift(&sig.sim_q[j], delay)
    } else {
        sig.sim_q[j].clone()
    };
    let y: Vec<f64> = (0..n).map(|k| sig.q[j][k] - sim_d[k]).collect();
    let dtau: Vec<Vec<f64>> = vec![(0..n)
        .map(|k| (sig.y[j][k] / slope - sig.tau[j][k]) / kp)
        .collect()];
    let base = vec![dtau[0].clone(), sig.v[j].clone(), vec![1.0; n]];
    // A dead band puts the link on the side of the last commanded direction, and it stays
    // there through a hold: the sign of the command's motion, latched while the command rests.
    let mut last = 0.0;
    let sgn: Vec<f64> = sig.cmd_qd[j]
        .iter()
        .map(|v| {
            if v.abs() > REST_V {
                last = (v / SIGN_V).tanh();
            }
            last
        })
        .collect();
    let err: Vec<f64> = (0..n).map(|k| sig.cmd_q[j][k] - sig.sim_q[j][k]).collect();
    let fit = |cols: &[Vec<f64>], r: std::ops::Range<usize>, e: std::ops::Range<usize>| {
        lstsq(cols, &y, r).map(|th| (mae(cols, &th, &y, e), th))
    };
    let v = sp.val();
    let mid = v.start + v.len() / 2;
    let halves = |cols: &[Vec<f64>]| -> Option<[f64; 2]> {
        let th = lstsq(cols, &y, sp.fit())?;
        Some([
            mae(cols, &th, &y, v.start..mid),
            mae(cols, &th, &y, mid..v.end),
        ])
    };
    let moving = sig.moves(j, sp, true);
    let mut cols = base;
    let mut cur = halves(&cols).unwrap_or([f64::INFINITY; 2]);
    let gap0 = cur[0] + cur[1];
    let held_before = fit(&cols, sp.train(), sp.held())
        .map(|x| x.0)
        .unwrap_or(f64::NAN);
    let mut chosen: Vec<usize> = Vec::new(); // 0 backlash, 1 gains
    if moving {
        loop {
            let mut best: Option<(usize, [f64; 2])> = None;
            for (id, extra) in [(0usize, &sgn), (1usize, &err)] {
                if chosen.contains(&id) {
                    continue;
                }
                let mut c2 = cols.clone();
                c2.push(extra.clone());
                if let (Some((_, th)), Some(h)) = (fit(&c2, sp.fit(), sp.val()), halves(&c2)) {
                    let coef = th[th.len() - 1];
                    // Backlash makes the link lag the command (negative coefficient); softer or
                    // stiffer gains must differ from the simulator's by more than 10 %.
                    if (id == 0 && coef >= 0.0)
                        || (id == 1 && (1.0 / (1.0 - coef) - 1.0).abs() < 0.2)
                    {
                        continue;
                    }
                    let ok = (0..2).all(|i| h[i] < cur[i] * (1.0 - MOTION_GAIN))
                        && cur[0] + cur[1] - h[0] - h[1] > 0.05 * gap0;
                    if ok
                        && best
                            .map(|b: (usize, [f64; 2])| h[0] + h[1] < b.1[0] + b.1[1])
                            .unwrap_or(true)
                    {
                        best = Some((id, h));
                    }
                }
            }
            match best {
                Some((id, e)) => {
                    cols.push(if id == 0 { sgn.clone() } else { err.clone() });
                    chosen.push(id);
                    cur = e;
                }
                _ => break,
            }
        }
    }
    let (held_after, th) =
        fit(&cols, sp.train(), sp.held()).unwrap_or((f64::NAN, vec![0.0; cols.len()]));
    let sd = bootstrap(&cols, &y, sp, 20, 77 + j as u64);
    let mut out = MotionFit {
        joint: j,
        backlash: None,
        kp_scale: None,
        held_before,
        held_after,
    };
    for (pos, id) in chosen.iter().enumerate() {
        let c = 3 + pos;
        if *id == 0 {
            // The linear fit sees the dead band only while it is taken up; refine the width with
            // the play operator on the command: q_hw ≈ q_sim_d + (play(q_cmd, w) − q_cmd).
            let w0 = -2.0 * th[c];
            let cmd_d = if delay > 0.0 {
                super::linalg::shift(&sig.cmd_q[j], delay)
            } else {
                sig.cmd_q[j].clone()
            };
            let score = |w: f64| -> f64 {
                let mut play = crate::actuator::models::Backlash::new(w, cmd_d[0]);
                let mut e = 0.0;
                for k in 0..sp.train_end {
                    let (o, _) = play.update(cmd_d[k]);
                    if k >= sp.start {
                        e += (sig.q[j][k] - (sim_d[k] + o - cmd_d[k])).abs();
                    }
                }
                e
            };
            // Log-spaced over [0.2, 5]·w0 (the linear estimate can be off by several times).
            let w = (0..=160)
                .map(|i| w0 * 0.2 * 25f64.powf(i as f64 / 160.0))
                .min_by(|a, b| score(*a).total_cmp(&score(*b)))
                .unwrap_or(w0);
            out.backlash = Some((w, 2.0 * sd[c]));
        } else {
            let s = 1.0 / (1.0 - th[c]);
            out.kp_scale = Some((s, sd[c] * s * s));
        }
    }
    out
}
