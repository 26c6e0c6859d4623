//! Element-wise math that the compiler can vectorise: an `exp` without a libm call, and a way
//! to run a kernel compiled for the CPU's vector extensions.
//!
//! libm's `expf` is a scalar call per element; in a PPO update it took ~10 % of the time (perf,
//! `calm bench ppo --profile paper`), as much as a fifth of the matrix products. [`exp`] is
//! branch-free arithmetic (range reduction to |r| ≤ ln 2 / 2 and a degree-7 polynomial), so a
//! loop over a slice compiles to 16-wide AVX-512 (8-wide AVX2) code inside [`vectorized`].

/// log2(e), and ln 2 split in a high part exact in f32 and the rest (Cody–Waite).
const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5 · 2²³: adding and subtracting it rounds an f32 of magnitude < 2²² to the nearest integer.
const ROUND: f32 = 12_582_912.0;

/// eˣ for f32, within 2 × 10⁻⁷ relative of the exact value for x in [−87, 88] (checked in the
/// unit test against f64); below −87 it returns e⁻⁸⁷ (≈ 1.6 × 10⁻³⁸) instead of a subnormal or
/// zero, above 88 it returns e⁸⁸; NaN stays NaN.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    // Taylor series of eʳ to r⁷ (|r| ≤ 0.347: the first term left out is < 6 × 10⁻⁹).
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // 2ⁿ from its exponent bits (n in [−126, 127] after the clamp; NaN gives n = 0 and p NaN).
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    p * scale
}

/// Lanes of the reductions below: independent partial results that the compiler keeps in one
/// vector register (a single running sum is a chain of dependent scalar adds).
const LANES: usize = 16;

/// Σ x, summed in [`LANES`] interleaved partial sums (so not in index order).
#[inline(always)]
pub fn sum(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let chunks = x.chunks_exact(LANES);
    let rest: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for k in 0..LANES {
            acc[k] += c[k];
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// Σ a·b, in [`LANES`] interleaved partial sums.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "dot of slices of different lengths");
    let mut acc = [0.0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let rest: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..LANES {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// The largest element (−∞ for an empty slice; NaNs are skipped, as by `f32::max`).
#[inline(always)]
pub fn max(x: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let chunks = x.chunks_exact(LANES);
    let rest = chunks
        .remainder()
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    for c in chunks {
        for k in 0..LANES {
            acc[k] = acc[k].max(c[k]);
        }
    }
    acc.iter().copied().fold(rest, f32::max)
}

/// Run `f` compiled with AVX-512 (or AVX2 + FMA) where the CPU has it (`host::isa`, which
/// `CALM_FROZEN_ISA` caps), else as it is. `f` is inlined into the feature-enabled function,
/// so its loops are vectorised for those extensions.
#[inline(always)]
pub fn vectorized<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        use super::host::{isa, Isa};
        match isa() {
            // SAFETY: `isa()` reports an extension only when the CPU supports it.
            Isa::Avx512 => return unsafe { run_avx512(f) },
            // SAFETY: as above.
            Isa::Avx2 => return unsafe { run_avx2(f) },
            Isa::Plain => {}
        }
    }
    f()
}

/// # Safety
/// The CPU must support AVX-512F/VL, AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
unsafe fn run_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_within_2e7_relative_over_the_f32_range_and_keeps_nan() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 88.0 {
            let want = (x as f64).exp();
            let got = exp(x) as f64;
            worst = worst.max(((got - want) / want).abs());
            x += 0.000_37;
        }
        assert!(worst < 2e-7, "worst relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(f32::NAN).is_nan());
        assert!(exp(-1.0e4) > 0.0 && exp(-1.0e4) < 1.0e-37);
        assert!(exp(f32::NEG_INFINITY) < 1.0e-37);
        assert!(exp(1.0e4).is_finite());
    }

    #[test]
    fn lane_reductions_equal_the_plain_ones() {
        for n in [0usize, 1, 15, 16, 17, 100, 1000] {
            let a: Vec<f32> = (0..n)
                .map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.01)
                .collect();
            let b: Vec<f32> = (0..n)
                .map(|i| ((i * 13 % 29) as f32 - 14.0) * 0.1)
                .collect();
            let s: f64 = a.iter().map(|v| *v as f64).sum();
            let d: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
            assert!((sum(&a) as f64 - s).abs() < 1e-4, "sum n={n}");
            assert!((dot(&a, &b) as f64 - d).abs() < 1e-3, "dot n={n}");
            let m = a.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            assert_eq!(max(&a), m, "max n={n}");
        }
    }

    #[test]
    fn vectorized_loop_gives_the_scalar_values() {
        let xs: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) * 0.05).collect();
        let mut out = vec![0.0f32; xs.len()];
        vectorized(|| {
            for (o, &x) in out.iter_mut().zip(&xs) {
                *o = exp(x);
            }
        });
        for (o, &x) in out.iter().zip(&xs) {
            assert_eq!(*o, exp(x));
        }
    }
}
