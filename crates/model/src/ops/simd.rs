//! Small f32 kernels shared by the custom ops, and `simd_kernel!`, which compiles a kernel twice
//! (baseline x86-64 and AVX2+FMA) and picks the fast copy at run time. The workspace builds for the
//! baseline target, so without this the hand-written loops would be SSE2-only.
//!
//! `exp_approx` is a branch-free Cephes-style exp (range reduction + degree-6 polynomial, relative
//! error ~2e-7) that vectorises (no float-to-int casts), unlike libm's `expf`; softmax and SiLU
//! are dominated by it.

/// Whether AVX2 and FMA are available (checked once).
#[cfg(target_arch = "x86_64")]
pub fn has_avx2_fma() -> bool {
    use std::sync::OnceLock;
    static FLAG: OnceLock<bool> = OnceLock::new();
    *FLAG.get_or_init(|| is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"))
}

/// Defines `fn name(args) -> ret` whose body is compiled for the baseline and for AVX2+FMA.
/// Helpers called from the body must be `#[inline(always)]` to inherit the features.
macro_rules! simd_kernel {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn generic($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn fast($($arg: $ty),*) $(-> $ret)? { generic($($arg),*) }
            #[cfg(target_arch = "x86_64")]
            {
                if $crate::ops::simd::has_avx2_fma() {
                    // SAFETY: the CPU supports the features `fast` was compiled for.
                    return unsafe { fast($($arg),*) };
                }
            }
            generic($($arg),*)
        }
    };
}
pub(crate) use simd_kernel;

/// e^x for f32, branch-free; returns 0 below about -87.4 and saturates above 88.
#[inline(always)]
pub fn exp_approx(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    let x = x.clamp(-88.0, 88.0);
    let fx = (x * LOG2E + 0.5).floor();
    let r = x - fx * C1 - fx * C2;
    let z = r * r;
    let mut y = 1.987_569_1e-4f32;
    y = y * r + 1.398_199_9e-3;
    y = y * r + 8.333_452e-3;
    y = y * r + 4.166_579_6e-2;
    y = y * r + 1.666_666_5e-1;
    y = y * r + 0.5;
    y = y * z + r + 1.0;
    // 2^fx: fx + 127 is an integer in [0, 254], so adding 2^23 puts it in the low mantissa bits
    // (a float-to-int `as` cast would saturate-check and keep the loop scalar).
    let biased = (fx + (127.0 + 8_388_608.0)).to_bits() - 0x4B00_0000;
    y * f32::from_bits(biased << 23)
}

/// Logistic sigmoid via `exp_approx`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_approx(-x))
}

/// Sum with 8 independent accumulators (vectorisable without reassociation flags).
#[inline(always)]
pub fn sum(xs: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let chunks = xs.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            acc[l] += c[l];
        }
    }
    acc.iter().sum::<f32>() + rest.iter().sum::<f32>()
}

/// Dot product with 8 independent accumulators.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Maximum with 8 independent accumulators (-inf for an empty slice).
#[inline(always)]
pub fn max(xs: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; 8];
    let chunks = xs.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            acc[l] = if c[l] > acc[l] { c[l] } else { acc[l] };
        }
    }
    let m = acc.iter().fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
    rest.iter().fold(m, |m, &v| if v > m { v } else { m })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_approx_matches_std() {
        let mut worst = 0f32;
        let mut x = -80.0f32;
        while x < 80.0 {
            let rel = ((exp_approx(x) - x.exp()) / x.exp()).abs();
            worst = worst.max(rel);
            x += 0.0137;
        }
        assert!(worst < 1e-6, "worst relative error {worst}");
        assert_eq!(exp_approx(f32::NEG_INFINITY), 0.0);
        assert!(exp_approx(-100.0) < 1e-37);
        assert!(exp_approx(100.0).is_finite());
    }

    #[test]
    fn reductions_match_naive() {
        let xs: Vec<f32> = (0..37).map(|i| ((i * 7919) % 113) as f32 * 0.1 - 3.0).collect();
        let ys: Vec<f32> = (0..37).map(|i| ((i * 104729) % 97) as f32 * 0.05 - 2.0).collect();
        let naive_sum: f32 = xs.iter().sum();
        assert!((sum(&xs) - naive_sum).abs() < 1e-4);
        let naive_dot: f32 = xs.iter().zip(&ys).map(|(a, b)| a * b).sum();
        assert!((dot(&xs, &ys) - naive_dot).abs() < 1e-3);
        let naive_max = xs.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        assert_eq!(max(&xs), naive_max);
        assert_eq!(max(&[]), f32::NEG_INFINITY);
    }
}
