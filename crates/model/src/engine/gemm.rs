//! Single-threaded matrix products on row-major f32 slices for the training engine, over the
//! `gemm` crate (the kernel candle-core uses). The engine parallelises across micro-batches, so
//! every product here runs on the calling thread: measured on this machine, gemm 0.19 reaches
//! 75-99 GFLOP per CPU-second on the training shapes, the same as Debian's OpenBLAS 0.3.21
//! (Cooperlake / Haswell kernels, 77-92), so a BLAS would not make these products faster.
//!
//! Soundness: a [`View`] carries its shape (rows, cols) and strides and is bounds-checked
//! against its slice when it is made; [`matmul`] takes m, k and n from the views themselves and
//! checks that the inner dimensions agree and that the destination holds m x n. So no call from
//! safe code can make the unsafe kernel read or write outside a slice: a wrong shape panics with
//! the shapes in the message, in debug and release builds. The checks are a few integer
//! operations per product, none per element.

use gemm::{gemm, Parallelism};

/// A strided `rows x cols` matrix view of a slice: element (i, j) at `data[i * rs + j * cs]`,
/// every such index inside the slice (checked when the view is made).
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

/// The index of element (rows - 1, cols - 1) plus one, i.e. the slice length a `rows x cols`
/// matrix with strides `rs`, `cs` needs (0 when empty); `None` on overflow.
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> Option<usize> {
    if rows == 0 || cols == 0 {
        return Some(0);
    }
    (rows - 1).checked_mul(rs)?.checked_add((cols - 1).checked_mul(cs)?)?.checked_add(1)
}

impl<'a> View<'a> {
    /// The `rows x cols` matrix in `s` with row stride `rs` and column stride `cs`; panics
    /// unless every element lies inside `s`.
    pub fn new(s: &'a [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        match extent(rows, cols, rs, cs) {
            Some(need) if need <= s.len() => Self { data: s, rows, cols, rs, cs },
            _ => panic!(
                "gemm view out of bounds: {rows} x {cols} with strides ({rs}, {cs}) needs more than the {} elements of its slice",
                s.len()
            ),
        }
    }

    /// Row-major `rows x cols` matrix stored in `s` with row stride `rs`.
    pub fn rows(s: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        Self::new(s, rows, cols, rs, 1)
    }

    /// The transpose of the row-major `rows x cols` matrix in `s` (a `cols x rows` view).
    pub fn transposed(s: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        Self::new(s, cols, rows, 1, rs)
    }

    /// (rows, cols).
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }
}

/// `dst[m x n] (row stride dst_rs) = (acc ? dst : 0) + scale * lhs[m x k] * rhs[k x n]`, with
/// m, k from `lhs` and n from `rhs`. Panics when `rhs` is not k x n or `dst` cannot hold m x n
/// rows of stride `dst_rs` (>= n).
pub(crate) fn matmul(dst: &mut [f32], dst_rs: usize, lhs: View<'_>, rhs: View<'_>, acc: bool, scale: f32) {
    let ((m, k), (k2, n)) = (lhs.shape(), rhs.shape());
    assert!(k == k2, "gemm shapes disagree: lhs {m} x {k} times rhs {k2} x {n}");
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        dst_rs >= n && extent(m, n, dst_rs, 1).is_some_and(|need| need <= dst.len()),
        "gemm destination out of bounds: {m} x {n} with row stride {dst_rs} in {} elements",
        dst.len()
    );
    if k == 0 {
        if !acc {
            for r in 0..m {
                dst[r * dst_rs..r * dst_rs + n].fill(0.0);
            }
        }
        return;
    }
    // SAFETY: every index the kernel forms is inside a slice: `lhs` is m x k and `rhs` k x n
    // (their shapes, checked against their slices in `View::new`, and k agrees, checked above);
    // `dst` holds m rows of n at stride dst_rs >= n (checked above), so the kernel's writes do
    // not overlap one another. `dst` is a `&mut` borrow, so it aliases neither input.
    unsafe {
        gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            acc,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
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
    matmul(y, out, View::rows(x, m, inp, inp), View::transposed(w, out, inp, inp), false, 1.0);
}

/// Input gradient `dx[m, inp] (+)= dy[m, out] W`.
pub(crate) fn linear_dx(dx: &mut [f32], dy: &[f32], w: &[f32], m: usize, out: usize, inp: usize, acc: bool) {
    matmul(dx, inp, View::rows(dy, m, out, out), View::rows(w, out, inp, inp), acc, 1.0);
}

/// Weight gradient `dw[out, inp] += dy[m, out]^T x[m, inp]`.
pub(crate) fn linear_dw(dw: &mut [f32], dy: &[f32], x: &[f32], m: usize, out: usize, inp: usize) {
    matmul(dw, inp, View::transposed(dy, m, out, out), View::rows(x, m, inp, inp), true, 1.0);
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

    #[test]
    fn strided_views_match_naive_loops() {
        // a [2 x 3] inside rows of 5, b^T from a [2 x 3] row-major buffer, into rows of 4.
        let a: Vec<f32> = (0..10).map(|i| i as f32).collect();
        let bt = [1.0, 2.0, 3.0, -1.0, 0.5, 2.0];
        let mut dst = vec![7.0; 8];
        matmul(&mut dst, 4, View::rows(&a, 2, 3, 5), View::transposed(&bt, 2, 3, 3), false, 2.0);
        let dense_a = [0.0, 1.0, 2.0, 5.0, 6.0, 7.0];
        let b = [1.0, -1.0, 2.0, 0.5, 3.0, 2.0];
        let want = naive(&dense_a, &b, 2, 2, 3);
        assert_eq!([dst[0], dst[1], dst[4], dst[5]], [2.0 * want[0], 2.0 * want[1], 2.0 * want[2], 2.0 * want[3]]);
        assert_eq!([dst[2], dst[3], dst[6], dst[7]], [7.0; 4], "columns past n are left alone");
    }

    #[test]
    #[should_panic(expected = "gemm view out of bounds: 3 x 4")]
    fn a_view_taller_than_its_slice_panics() {
        let s = [0.0f32; 11];
        View::rows(&s, 3, 4, 4);
    }

    #[test]
    #[should_panic(expected = "gemm view out of bounds")]
    fn strides_that_overflow_panic() {
        let s = [0.0f32; 4];
        View::new(&s, 3, 2, usize::MAX / 2 + 1, 1);
    }

    #[test]
    #[should_panic(expected = "gemm shapes disagree: lhs 2 x 3 times rhs 4 x 2")]
    fn inner_dimensions_must_agree() {
        let (a, b) = ([0.0f32; 6], [0.0f32; 8]);
        let mut d = [0.0f32; 4];
        matmul(&mut d, 2, View::rows(&a, 2, 3, 3), View::rows(&b, 4, 2, 2), false, 1.0);
    }

    #[test]
    #[should_panic(expected = "gemm destination out of bounds: 5 x 3")]
    fn a_wrong_row_count_cannot_reach_past_the_destination() {
        // The case: more rows than the buffers hold. Views of 5 rows do not fit 4-row
        // slices, so the caller must pass slices of the claimed size; the destination is checked too.
        let (x, w) = ([0.0f32; 20], [0.0f32; 12]);
        let mut y = [0.0f32; 12];
        linear_fwd(&mut y, &x, &w, 5, 3, 4);
    }

    #[test]
    #[should_panic(expected = "gemm view out of bounds: 5 x 4")]
    fn a_wrong_row_count_cannot_read_past_the_input() {
        let (x, w) = ([0.0f32; 16], [0.0f32; 12]);
        let mut y = [0.0f32; 15];
        linear_fwd(&mut y, &x, &w, 5, 3, 4);
    }

    #[test]
    #[should_panic(expected = "gemm destination out of bounds: 2 x 3 with row stride 2")]
    fn overlapping_destination_rows_are_refused() {
        let (a, b) = ([0.0f32; 4], [0.0f32; 6]);
        let mut d = [0.0f32; 8];
        matmul(&mut d, 2, View::rows(&a, 2, 2, 2), View::rows(&b, 2, 3, 3), false, 1.0);
    }
}
