//! Rotary position embedding (RoPE, half-split "rotate_half" convention of Llama/Qwen) and the
//! head-split op of the composed attention path: `[B, T, C]` columns `offset..offset + H*hd` ->
//! `[B, H, T, hd]`, optionally rotated at positions `0..T`, with backward (inverse rotation and
//! scatter back). The fused attention kernel and the KV cache call `RopeTable::rotate` directly.

use super::simd::simd_kernel;
use super::{slice_f32, with_f32};
use candle_core::{bail, CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;
use std::sync::Arc;

/// cos/sin of `pos * theta^(-2i/hd)` for every position < `max_pos` and `i < hd/2`.
#[derive(Debug, Clone)]
pub struct RopeTable {
    head_dim: usize,
    max_pos: usize,
    cos: Vec<f32>,
    sin: Vec<f32>,
}

impl RopeTable {
    pub fn new(head_dim: usize, max_pos: usize, theta: f32) -> Self {
        let half = head_dim / 2;
        let mut cos = Vec::with_capacity(max_pos * half);
        let mut sin = Vec::with_capacity(max_pos * half);
        for p in 0..max_pos {
            for i in 0..half {
                let freq = (theta as f64).powf(-2.0 * i as f64 / head_dim as f64);
                let a = p as f64 * freq;
                cos.push(a.cos() as f32);
                sin.push(a.sin() as f32);
            }
        }
        Self { head_dim, max_pos, cos, sin }
    }

    pub fn head_dim(&self) -> usize {
        self.head_dim
    }

    pub fn max_pos(&self) -> usize {
        self.max_pos
    }

    /// `dst = R(pos) src` (or `R(pos)^T src` when `inverse`), both of length `head_dim`.
    #[inline]
    pub fn rotate(&self, dst: &mut [f32], src: &[f32], pos: usize, inverse: bool) {
        let half = self.head_dim / 2;
        rotate_one(dst, src, &self.cos[pos * half..][..half], &self.sin[pos * half..][..half], inverse);
    }

    /// Rotates `rows` vectors at positions 0..rows: row r of `src` starts at `r * src_stride`,
    /// row r of `dst` at `r * head_dim` (contiguous).
    pub fn rotate_rows(&self, dst: &mut [f32], src: &[f32], src_stride: usize, rows: usize, inverse: bool) {
        assert!(rows <= self.max_pos, "rope: {rows} positions exceed the table ({})", self.max_pos);
        rotate_rows_kernel(dst, src, src_stride, rows, self, inverse);
    }
}

#[inline(always)]
fn rotate_one(dst: &mut [f32], src: &[f32], c: &[f32], s: &[f32], inverse: bool) {
    let half = c.len();
    let (x1, x2) = src[..2 * half].split_at(half);
    let (d1, d2) = dst[..2 * half].split_at_mut(half);
    if inverse {
        for i in 0..half {
            d1[i] = x1[i] * c[i] + x2[i] * s[i];
            d2[i] = x2[i] * c[i] - x1[i] * s[i];
        }
    } else {
        for i in 0..half {
            d1[i] = x1[i] * c[i] - x2[i] * s[i];
            d2[i] = x2[i] * c[i] + x1[i] * s[i];
        }
    }
}

simd_kernel! {
    /// `RopeTable::rotate_rows` (the table gives the head size and the angles).
    fn rotate_rows_kernel(dst: &mut [f32], src: &[f32], src_stride: usize, rows: usize, table: &RopeTable, inverse: bool) {
        let (hd, cos, sin) = (table.head_dim, &table.cos[..], &table.sin[..]);
        let half = hd / 2;
        for r in 0..rows {
            let c = &cos[r * half..][..half];
            let s = &sin[r * half..][..half];
            rotate_one(&mut dst[r * hd..][..hd], &src[r * src_stride..][..hd], c, s, inverse);
        }
    }
}

/// Head split (+ RoPE) as a differentiable op.
struct SplitHeads {
    heads: usize,
    width: usize,
    offset: usize,
    rope: Option<Arc<RopeTable>>,
}

impl SplitHeads {
    fn hd(&self) -> usize {
        self.width / self.heads
    }
}

impl CustomOp1 for SplitHeads {
    fn name(&self) -> &'static str {
        "split-heads-rope"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_f32(st, l, self.name())?;
        let (b, t, c) = l.shape().dims3()?;
        if self.offset + self.width > c {
            bail!("split-heads: columns {}..{} exceed width {c}", self.offset, self.offset + self.width);
        }
        if let Some(r) = &self.rope {
            if t > r.max_pos() {
                bail!("split-heads: sequence length {t} exceeds the RoPE table ({})", r.max_pos());
            }
        }
        let (h, hd) = (self.heads, self.hd());
        let mut y = vec![0f32; b * h * t * hd];
        y.par_chunks_mut(t * hd).enumerate().for_each(|(bh, out)| {
            let (bi, hi) = (bh / h, bh % h);
            for ti in 0..t {
                let start = (bi * t + ti) * c + self.offset + hi * hd;
                let src = &x[start..start + hd];
                let dst = &mut out[ti * hd..(ti + 1) * hd];
                match &self.rope {
                    Some(r) => r.rotate(dst, src, ti, false),
                    None => dst.copy_from_slice(src),
                }
            }
        });
        Ok((CpuStorage::F32(y), Shape::from((b, h, t, hd))))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let (b, t, c) = x.dims3()?;
        let (h, hd) = (self.heads, self.hd());
        let dx = with_f32(dy, self.name(), |g| {
            let mut dx = vec![0f32; b * t * c];
            dx.par_chunks_mut(t * c).enumerate().for_each(|(bi, dxb)| {
                for hi in 0..h {
                    for ti in 0..t {
                        let src = &g[((bi * h + hi) * t + ti) * hd..][..hd];
                        let start = ti * c + self.offset + hi * hd;
                        let dst = &mut dxb[start..start + hd];
                        match &self.rope {
                            Some(r) => r.rotate(dst, src, ti, true),
                            None => dst.copy_from_slice(src),
                        }
                    }
                }
            });
            Ok(dx)
        })?;
        Ok(Some(Tensor::from_vec(dx, x.shape(), x.device())?))
    }
}

/// Columns `offset..offset + width` of `x` [B, T, C] as heads [B, H, T, width/H], rotated at
/// positions 0..T when `rope` is given.
pub fn split_heads(
    x: &Tensor,
    heads: usize,
    width: usize,
    offset: usize,
    rope: Option<&Arc<RopeTable>>,
) -> Result<Tensor> {
    if heads == 0 || !width.is_multiple_of(heads) {
        bail!("split-heads: {heads} heads do not divide width {width}");
    }
    x.contiguous()?.apply_op1(SplitHeads { heads, width, offset, rope: rope.cloned() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{check_grad_fd, max_abs_diff, randn};
    use candle_core::Device;

    #[test]
    fn matches_candle_rope_reference() {
        // candle_nn::rotary_emb::rope_slow uses the same rotate_half convention on [B, H, T, D].
        let dev = Device::Cpu;
        let (b, t, h, hd) = (2, 5, 3, 8);
        let table = Arc::new(RopeTable::new(hd, 16, 10_000.0));
        let x = Tensor::from_vec(randn(&[b, t, h * hd], 1, 1.0), (b, t, h * hd), &dev).unwrap();
        let ours = split_heads(&x, h, h * hd, 0, Some(&table)).unwrap();
        let heads = x.reshape((b, t, h, hd)).unwrap().transpose(1, 2).unwrap().contiguous().unwrap();
        let cos = Tensor::from_vec(table.cos[..t * hd / 2].to_vec(), (t, hd / 2), &dev).unwrap();
        let sin = Tensor::from_vec(table.sin[..t * hd / 2].to_vec(), (t, hd / 2), &dev).unwrap();
        let reference = candle_nn::rotary_emb::rope_slow(&heads, &cos, &sin).unwrap();
        assert!(max_abs_diff(&ours, &reference) < 1e-6);
    }

    #[test]
    fn inverse_rotation_undoes_rotation() {
        let table = RopeTable::new(6, 8, 100.0);
        let x = randn(&[6], 3, 1.0);
        let (mut y, mut z) = (vec![0f32; 6], vec![0f32; 6]);
        table.rotate(&mut y, &x, 5, false);
        table.rotate(&mut z, &y, 5, true);
        assert!(x.iter().zip(&z).all(|(a, b)| (a - b).abs() < 1e-6));
    }

    #[test]
    fn grad_matches_finite_differences() {
        let table = Arc::new(RopeTable::new(4, 8, 10_000.0));
        check_grad_fd(&|x| split_heads(x, 2, 8, 8, Some(&table)), &[2, 3, 24], 4, 1e-2, 1e-2);
        check_grad_fd(&|x| split_heads(x, 2, 8, 0, None), &[1, 3, 8], 5, 1e-2, 1e-2);
    }
}
