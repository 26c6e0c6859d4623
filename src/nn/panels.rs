//! AVX-512 matrix products on weights packed once into column panels: W `[k, n]` is stored as
//! ⌈n / 32⌉ panels of `[k, 32]` (zero-padded), so the micro-kernel streams each panel in memory
//! order. Many rows: register tiles of up to 8 rows × 32 columns (16 accumulators, the FMA
//! units kept busy); one row (a matrix-vector product, the GRU recurrence): four panels at a
//! time (8 independent accumulators instead of one dependency chain per panel).
//!
//! The kernels use `std::arch` intrinsics and must only run where the CPU has AVX-512F
//! (checked by [`Panels::forward`]'s caller through `host::has_avx512`); they are inlined into
//! the callers compiled for it.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Width of one panel (two 16-lane registers).
pub const NR: usize = 32;
/// Rows of one register tile.
pub const MR: usize = 8;

/// W `[k, n]` and the bias packed into panels of [`NR`] columns.
#[derive(Debug, Clone, Default)]
pub struct Panels {
    data: Vec<f32>,
    bias: Vec<f32>,
    k: usize,
    n: usize,
}

impl Panels {
    pub fn pack(w: &[f32], b: &[f32], k: usize, n: usize) -> Panels {
        let np = n.div_ceil(NR);
        let mut data = vec![0.0; np * k * NR];
        for p in 0..np {
            for kk in 0..k {
                for c in 0..NR.min(n - p * NR) {
                    data[(p * k + kk) * NR + c] = w[kk * n + p * NR + c];
                }
            }
        }
        let mut bias = vec![0.0; np * NR];
        bias[..n].copy_from_slice(&b[..n]);
        Panels { data, bias, k, n }
    }

    /// `out[rows, n] = x[rows, k]·W + b`.
    ///
    /// # Safety
    /// The CPU must support AVX-512F; slices must hold `rows·k` inputs and `rows·n` outputs.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub unsafe fn forward(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        let (k, n) = (self.k, self.n);
        assert!(x.len() >= rows * k && out.len() >= rows * n, "panel shapes");
        let np = n.div_ceil(NR);
        if rows == 1 {
            let mut p = 0;
            while p + 4 <= np {
                self.row4(x.as_ptr(), p, out.as_mut_ptr());
                p += 4;
            }
            while p < np {
                self.tile::<1>(x.as_ptr(), p, out.as_mut_ptr());
                p += 1;
            }
            return;
        }
        let mut r0 = 0;
        while r0 < rows {
            let xr = x.as_ptr().add(r0 * k);
            let or = out.as_mut_ptr().add(r0 * n);
            let rb = MR.min(rows - r0);
            for p in 0..np {
                match rb {
                    8 => self.tile::<8>(xr, p, or),
                    7 => self.tile::<7>(xr, p, or),
                    6 => self.tile::<6>(xr, p, or),
                    5 => self.tile::<5>(xr, p, or),
                    4 => self.tile::<4>(xr, p, or),
                    3 => self.tile::<3>(xr, p, or),
                    2 => self.tile::<2>(xr, p, or),
                    _ => self.tile::<1>(xr, p, or),
                }
            }
            r0 += rb;
        }
    }

    /// Rows 0..R of `x` (row stride k) × panel `p` into `out` (row stride n).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn tile<const R: usize>(&self, x: *const f32, p: usize, out: *mut f32) {
        let (k, n) = (self.k, self.n);
        let w = self.data.as_ptr().add(p * k * NR);
        let b0 = _mm512_loadu_ps(self.bias.as_ptr().add(p * NR));
        let b1 = _mm512_loadu_ps(self.bias.as_ptr().add(p * NR + 16));
        let mut a0 = [b0; R];
        let mut a1 = [b1; R];
        for kk in 0..k {
            let w0 = _mm512_loadu_ps(w.add(kk * NR));
            let w1 = _mm512_loadu_ps(w.add(kk * NR + 16));
            for i in 0..R {
                let xv = _mm512_set1_ps(*x.add(i * k + kk));
                a0[i] = _mm512_fmadd_ps(xv, w0, a0[i]);
                a1[i] = _mm512_fmadd_ps(xv, w1, a1[i]);
            }
        }
        let c0 = p * NR;
        let cols = NR.min(n - c0);
        for i in 0..R {
            store(out.add(i * n + c0), a0[i], a1[i], cols);
        }
    }

    /// One row × panels p..p+4.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn row4(&self, x: *const f32, p: usize, out: *mut f32) {
        let (k, n) = (self.k, self.n);
        let mut a = [_mm512_setzero_ps(); 8];
        for (q, v) in a.iter_mut().enumerate() {
            *v = _mm512_loadu_ps(self.bias.as_ptr().add(p * NR + q * 16));
        }
        let w: [*const f32; 4] = std::array::from_fn(|q| self.data.as_ptr().add((p + q) * k * NR));
        for kk in 0..k {
            let xv = _mm512_set1_ps(*x.add(kk));
            for q in 0..4 {
                let wq = w[q].add(kk * NR);
                a[2 * q] = _mm512_fmadd_ps(xv, _mm512_loadu_ps(wq), a[2 * q]);
                a[2 * q + 1] = _mm512_fmadd_ps(xv, _mm512_loadu_ps(wq.add(16)), a[2 * q + 1]);
            }
        }
        for q in 0..4 {
            let c0 = (p + q) * NR;
            store(out.add(c0), a[2 * q], a[2 * q + 1], NR.min(n - c0));
        }
    }
}

/// Store the first `cols` (≤ 32) lanes of (lo, hi) at `dst`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store(dst: *mut f32, lo: __m512, hi: __m512, cols: usize) {
    if cols >= NR {
        _mm512_storeu_ps(dst, lo);
        _mm512_storeu_ps(dst.add(16), hi);
    } else {
        let m = |c: usize| -> __mmask16 {
            if c >= 16 {
                0xFFFF
            } else {
                ((1u32 << c) - 1) as __mmask16
            }
        };
        _mm512_mask_storeu_ps(dst, m(cols), lo);
        if cols > 16 {
            _mm512_mask_storeu_ps(dst.add(16), m(cols - 16), hi);
        }
    }
}
