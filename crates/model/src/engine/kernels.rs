//! Row kernels of the training engine that the custom ops do not already provide (the RMSNorm
//! rows, forward and backward, are `ops::rmsnorm`'s): bias add / column sums, dropout masks and
//! the cross-entropy rows. Each runs on the calling thread (the engine parallelises across
//! micro-batches) and is compiled for AVX2+FMA via `simd_kernel!`.

use crate::ops::simd::{exp_approx, max, simd_kernel, sum};
use rand::{Rng, SeedableRng};

simd_kernel! {
    /// `y[r, :] += b` for every row.
    pub(crate) fn add_rows(y: &mut [f32], b: &[f32]) {
        let n = b.len();
        for row in y.chunks_exact_mut(n) {
            for i in 0..n {
                row[i] += b[i];
            }
        }
    }
}

simd_kernel! {
    /// `g += column sums of dy` (rows of width `g.len()`): the bias gradient.
    pub(crate) fn col_sums_acc(g: &mut [f32], dy: &[f32]) {
        let n = g.len();
        for row in dy.chunks_exact(n) {
            for i in 0..n {
                g[i] += row[i];
            }
        }
    }
}

simd_kernel! {
    /// `a += b` elementwise.
    pub(crate) fn add_assign(a: &mut [f32], b: &[f32]) {
        for i in 0..a.len().min(b.len()) {
            a[i] += b[i];
        }
    }
}

simd_kernel! {
    /// `a *= b` elementwise.
    pub(crate) fn mul_assign(a: &mut [f32], b: &[f32]) {
        for i in 0..a.len().min(b.len()) {
            a[i] *= b[i];
        }
    }
}

/// Fills `mask` with inverted-dropout factors: 0 with probability `p`, else `1 / (1 - p)`.
pub(crate) fn dropout_mask(mask: &mut [f32], p: f32, seed: u64) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let keep = 1.0 / (1.0 - p);
    for m in mask.iter_mut() {
        *m = if rng.random::<f32>() < p { 0.0 } else { keep };
    }
}

simd_kernel! {
    /// Cross-entropy of logits rows (width `c`) against `targets`: returns the summed loss and the
    /// number of rows whose first maximum is the target; with `grad`, writes
    /// `scale * (softmax - onehot)` over `grad` (same shape as `logits`).
    pub(crate) fn cross_entropy_rows(
        logits: &[f32],
        targets: &[u32],
        c: usize,
        grad: Option<&mut [f32]>,
        scale: f32,
    ) -> (f64, usize) {
        let mut total = 0f64;
        let mut hits = 0;
        let mut grad = grad;
        for (r, (row, &t)) in logits.chunks_exact(c).zip(targets).enumerate() {
            let m = max(row);
            let t = t as usize;
            if crate::ops::cross_entropy::argmax(row) == t {
                hits += 1;
            }
            match grad.as_deref_mut() {
                Some(g) => {
                    let gr = &mut g[r * c..(r + 1) * c];
                    for i in 0..c {
                        gr[i] = exp_approx(row[i] - m);
                    }
                    let s = sum(gr);
                    total += (m + s.ln() - row[t]) as f64;
                    let inv = scale / s;
                    for v in gr.iter_mut() {
                        *v *= inv;
                    }
                    gr[t] -= scale;
                }
                None => {
                    let mut s = 0f32;
                    for &v in row {
                        s += exp_approx(v - m);
                    }
                    total += (m + s.ln() - row[t]) as f64;
                }
            }
        }
        (total, hits)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cross_entropy_rows_match_the_definition() {
        let logits = [1.0f32, 2.0, 0.5, -1.0, 0.0, 3.0];
        let mut g = [0f32; 6];
        let (loss, hits) = cross_entropy_rows(&logits, &[1, 0], 3, Some(&mut g), 0.5);
        let lse = |r: &[f32]| r.iter().map(|v| v.exp()).sum::<f32>().ln();
        let expect = (lse(&logits[..3]) - 2.0) + (lse(&logits[3..]) + 1.0);
        assert!((loss as f32 - expect).abs() < 1e-5);
        assert_eq!(hits, 1);
        let p0 = (2.0f32).exp() / logits[..3].iter().map(|v| v.exp()).sum::<f32>();
        assert!((g[1] - 0.5 * (p0 - 1.0)).abs() < 1e-6);
        assert!((g.iter().sum::<f32>()).abs() < 1e-6);
    }

    #[test]
    fn dropout_mask_keeps_the_expectation() {
        let mut m = vec![0f32; 10_000];
        dropout_mask(&mut m, 0.25, 3);
        let mean = m.iter().sum::<f32>() / m.len() as f32;
        assert!((mean - 1.0).abs() < 0.03, "{mean}");
        assert!(m.iter().all(|&v| v == 0.0 || (v - 4.0 / 3.0).abs() < 1e-6));
    }
}
