//! Single-threaded matrix products on row-major f32 slices for the training engine, over the
//! `gemm` crate (the kernel candle-core uses). The engine parallelises across micro-batches, so
//! every product here runs on the calling thread: measured on this machine, gemm 0.19 reaches
//! 75-99 GFLOP per CPU-second on the training shapes, the same as Debian's OpenBLAS 0.3.21
//! (Cooperlake / Haswell kernels, 77-92), so a BLAS would not make these products faster.

use gemm::{gemm, Parallelism};

/// A strided matrix view: element (i, j) at `ptr[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    ptr: *const f32,
    rs: usize,
    cs: usize,
    _data: std::marker::PhantomData<&'a [f32]>,
}

impl<'a> View<'a> {
    /// Row-major `rows x cols` matrix stored in `s` with row stride `rs` (checks bounds).
    pub fn rows(s: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        assert!(rows == 0 || cols == 0 || (rows - 1) * rs + cols <= s.len(), "gemm view out of bounds");
        Self { ptr: s.as_ptr(), rs, cs: 1, _data: std::marker::PhantomData }
    }

    /// The transpose of the row-major `rows x cols` matrix in `s` (a `cols x rows` view).
    pub fn transposed(s: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        let v = Self::rows(s, rows, cols, rs);
        Self { ptr: v.ptr, rs: 1, cs: rs, _data: std::marker::PhantomData }
    }
}

/// `dst[m x n] (row stride dst_rs) = (acc ? dst : 0) + scale * lhs[m x k] * rhs[k x n]`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul(
    dst: &mut [f32],
    dst_rs: usize,
    m: usize,
    n: usize,
    k: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    acc: bool,
    scale: f32,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!((m - 1) * dst_rs + n <= dst.len(), "gemm destination out of bounds");
    if k == 0 {
        if !acc {
            for r in 0..m {
                dst[r * dst_rs..r * dst_rs + n].fill(0.0);
            }
        }
        return;
    }
    // SAFETY: the views were bounds-checked at construction for their shapes, which the caller
    // passes consistently (m x k and k x n); dst is checked above and does not alias the inputs
    // (it is a distinct &mut borrow).
    unsafe {
        gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            acc,
            lhs.ptr,
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.ptr,
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            scale,
            false,
            false,
            false,
            Parallelism::None,
        )
    }
}

/// Linear forward `y[m, out] = x[m, inp] W^T` (W is `[out, inp]`), overwriting `y`.
pub(crate) fn linear_fwd(y: &mut [f32], x: &[f32], w: &[f32], m: usize, out: usize, inp: usize) {
    matmul(y, out, m, out, inp, View::rows(x, m, inp, inp), View::transposed(w, out, inp, inp), false, 1.0);
}

/// Input gradient `dx[m, inp] (+)= dy[m, out] W`.
pub(crate) fn linear_dx(dx: &mut [f32], dy: &[f32], w: &[f32], m: usize, out: usize, inp: usize, acc: bool) {
    matmul(dx, inp, m, inp, out, View::rows(dy, m, out, out), View::rows(w, out, inp, inp), acc, 1.0);
}

/// Weight gradient `dw[out, inp] += dy[m, out]^T x[m, inp]`.
pub(crate) fn linear_dw(dw: &mut [f32], dy: &[f32], x: &[f32], m: usize, out: usize, inp: usize) {
    matmul(dw, inp, out, inp, m, View::transposed(dy, m, out, out), View::rows(x, m, inp, inp), true, 1.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, n: usize, k: usize) -> Vec<f32> {
        (0..m * n).map(|i| (0..k).map(|p| a[i / n * k + p] * b[p * n + i % n]).sum()).collect()
    }

    #[test]
    fn linear_products_match_naive_loops() {
        let (m, out, inp) = (5, 3, 4);
        let x: Vec<f32> = (0..m * inp).map(|i| i as f32 * 0.1 - 0.7).collect();
        let w: Vec<f32> = (0..out * inp).map(|i| (i % 5) as f32 * 0.3 - 0.4).collect();
        let wt: Vec<f32> = (0..inp * out).map(|i| w[(i % out) * inp + i / out]).collect();
        let mut y = vec![9.0; m * out];
        linear_fwd(&mut y, &x, &w, m, out, inp);
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(p, q)| (p - q).abs() < 1e-5);
        assert!(close(&y, &naive(&x, &wt, m, out, inp)));
        let mut dx = vec![1.0; m * inp];
        linear_dx(&mut dx, &y, &w, m, out, inp, true);
        let expect: Vec<f32> = naive(&y, &w, m, inp, out).iter().map(|v| v + 1.0).collect();
        assert!(close(&dx, &expect));
        let mut dw = vec![0.5; out * inp];
        linear_dw(&mut dw, &y, &x, m, out, inp);
        let yt: Vec<f32> = (0..out * m).map(|i| y[(i % m) * out + i / m]).collect();
        let expect: Vec<f32> = naive(&yt, &x, out, inp, m).iter().map(|v| v + 0.5).collect();
        assert!(close(&dw, &expect));
    }
}
