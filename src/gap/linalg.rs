//! Small numerical helpers: least squares on column-major features, signal operators.

/// Least squares θ = argmin Σ_k∈range (y_k − Σ_c θ_c X_c[k])², with a tiny ridge for
/// conditioning. Returns None if the normal equations are singular.
pub fn lstsq(cols: &[Vec<f64>], y: &[f64], range: std::ops::Range<usize>) -> Option<Vec<f64>> {
    let p = cols.len();
    let mut a = nalgebra::DMatrix::<f64>::zeros(p, p);
    let mut b = nalgebra::DVector::<f64>::zeros(p);
    let mut row = vec![0.0; p];
    for k in range {
        for c in 0..p {
            row[c] = cols[c][k];
        }
        for i in 0..p {
            b[i] += row[i] * y[k];
            for j in i..p {
                a[(i, j)] += row[i] * row[j];
            }
        }
    }
    for i in 0..p {
        for j in 0..i {
            a[(i, j)] = a[(j, i)];
        }
    }
    let scale = (0..p).map(|i| a[(i, i)]).fold(0.0, f64::max).max(1e-300);
    for i in 0..p {
        a[(i, i)] += 1e-12 * scale;
    }
    let x = a.cholesky()?.solve(&b);
    Some(x.iter().copied().collect())
}

pub fn predict(cols: &[Vec<f64>], theta: &[f64], k: usize) -> f64 {
    cols.iter().zip(theta).map(|(c, t)| c[k] * t).sum()
}

pub fn mae(cols: &[Vec<f64>], theta: &[f64], y: &[f64], range: std::ops::Range<usize>) -> f64 {
    let n = range.len().max(1) as f64;
    range
        .map(|k| (y[k] - predict(cols, theta, k)).abs())
        .sum::<f64>()
        / n
}

/// x delayed by `d` samples (fractional, linear interpolation; the start is held).
pub fn shift(x: &[f64], d: f64) -> Vec<f64> {
    let whole = d.floor() as usize;
    let frac = d - whole as f64;
    (0..x.len())
        .map(|k| {
            let a = x[k.saturating_sub(whole)];
            let b = x[k.saturating_sub(whole + 1)];
            a + (b - a) * frac
        })
        .collect()
}

/// First-order lag with time constant `tau` at sample time `dt` (exact discretisation).
pub fn lag(x: &[f64], tau: f64, dt: f64) -> Vec<f64> {
    if tau <= 0.0 {
        return x.to_vec();
    }
    let alpha = 1.0 - (-dt / tau).exp();
    let mut out = Vec::with_capacity(x.len());
    let mut s = x.first().copied().unwrap_or(0.0);
    for &v in x {
        s += alpha * (v - s);
        out.push(s);
    }
    out
}

/// Lag (in samples, within ±max) at which `b` best matches `a` shifted: positive = b lags a.
pub fn xcorr_lag(a: &[f64], b: &[f64], max: usize) -> i64 {
    let ma = a.iter().sum::<f64>() / a.len().max(1) as f64;
    let mb = b.iter().sum::<f64>() / b.len().max(1) as f64;
    let mut best = (0i64, f64::NEG_INFINITY);
    for l in -(max as i64)..=(max as i64) {
        let mut s = 0.0;
        for i in 0..a.len() {
            let j = i as i64 + l;
            if j >= 0 && (j as usize) < b.len() {
                s += (a[i] - ma) * (b[j as usize] - mb);
            }
        }
        if s > best.1 {
            best = (l, s);
        }
    }
    best.0
}

pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return 0.0;
    }
    s[((s.len() - 1) as f64 * q).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xcorr_finds_a_known_lag() {
        let a: Vec<f64> = (0..2000)
            .map(|k| (k as f64 * 0.05).sin() + (k as f64 * 0.013).cos())
            .collect();
        let b = shift(&a, 3.0);
        assert_eq!(xcorr_lag(&a, &b, 12), 3);
        assert_eq!(xcorr_lag(&a, &a, 12), 0);
    }

    #[test]
    fn lstsq_recovers_coefficients() {
        let x: Vec<f64> = (0..500).map(|k| (k as f64 * 0.1).sin()).collect();
        let y: Vec<f64> = x.iter().map(|v| 2.0 * v + 0.5).collect();
        let th = lstsq(&[x, vec![1.0; 500]], &y, 0..500).unwrap();
        assert!((th[0] - 2.0).abs() < 1e-9 && (th[1] - 0.5).abs() < 1e-9);
    }
}
