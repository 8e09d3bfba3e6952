//! Image input handling. The model takes images as f32 tensors [B, 3, H, W] with values in [0, 1]
//! (channel-first, RGB); `hwc_u8_to_tensor` builds that from the simulator's u8 H x W x 3 frames.
//! `patchify` normalises to [-1, 1] and cuts non-overlapping p x p patches by index arithmetic
//! (no conv2d: its backward is ~3x slower in Candle here, and images need no gradient anyway).

use candle_core::{bail, Device, Result, Tensor};
use rayon::prelude::*;

/// u8 images (each H x W x 3, row-major RGB) -> f32 [B, 3, H, W] in [0, 1].
pub fn hwc_u8_to_tensor(images: &[&[u8]], height: usize, width: usize) -> Result<Tensor> {
    let plane = height * width;
    let mut out = vec![0f32; images.len() * 3 * plane];
    for (i, (img, dst)) in images.iter().zip(out.chunks_exact_mut(3 * plane)).enumerate() {
        if img.len() != plane * 3 {
            bail!("image {i}: {} bytes, expected {height} x {width} x 3 = {}", img.len(), plane * 3);
        }
        for (p, px) in img.chunks_exact(3).enumerate() {
            for c in 0..3 {
                dst[c * plane + p] = px[c] as f32 / 255.0;
            }
        }
    }
    Tensor::from_vec(out, (images.len(), 3, height, width), &Device::Cpu)
}

/// Checks that `x` is f32 [B, 3, size, size] and returns B.
fn check_images(x: &Tensor, what: &str, size: usize) -> Result<usize> {
    match x.dims() {
        &[b, 3, h, w] if h == size && w == size => {
            if x.dtype() != candle_core::DType::F32 {
                bail!("{what}: expected f32 values in [0, 1], got {:?}", x.dtype());
            }
            Ok(b)
        }
        d => bail!("{what}: expected shape [B, 3, {size}, {size}] (f32 in [0, 1]), got {d:?}"),
    }
}

/// Normalised patches [B * cams, N, 3 * p * p] (rows ordered (sample, camera); patch vectors
/// ordered (channel, dy, dx); patches in raster order) from one or two image tensors.
pub fn patchify(images: &Tensor, wrist: Option<&Tensor>, size: usize, patch: usize) -> Result<Tensor> {
    let (out, rows, n, pd) = patchify_vec(images, wrist, size, patch)?;
    Tensor::from_vec(out, (rows, n, pd), &Device::Cpu)
}

/// `patchify` as a flat vector, with its shape `(B * cams, N, 3 * p * p)`.
pub(crate) fn patchify_vec(
    images: &Tensor,
    wrist: Option<&Tensor>,
    size: usize,
    patch: usize,
) -> Result<(Vec<f32>, usize, usize, usize)> {
    let b = check_images(images, "images", size)?;
    if let Some(w) = wrist {
        let bw = check_images(w, "wrist images", size)?;
        if bw != b {
            bail!("wrist images: batch {bw} != agentview batch {b}");
        }
    }
    let cams: Vec<Vec<f32>> = std::iter::once(images)
        .chain(wrist)
        .map(|t| t.contiguous()?.flatten_all()?.to_vec1::<f32>())
        .collect::<Result<_>>()?;
    let ncam = cams.len();
    let side = size / patch;
    let (n, pd, plane) = (side * side, 3 * patch * patch, size * size);
    let mut out = vec![0f32; b * ncam * n * pd];
    out.par_chunks_mut(n * pd).enumerate().for_each(|(row, dst)| {
        let (bi, ci) = (row / ncam, row % ncam);
        let src = &cams[ci][bi * 3 * plane..(bi + 1) * 3 * plane];
        for (pi, pv) in dst.chunks_exact_mut(pd).enumerate() {
            let (py, px) = (pi / side, pi % side);
            let mut k = 0;
            for c in 0..3 {
                for dy in 0..patch {
                    let start = c * plane + (py * patch + dy) * size + px * patch;
                    for &v in &src[start..start + patch] {
                        pv[k] = v * 2.0 - 1.0;
                        k += 1;
                    }
                }
            }
        }
    });
    Ok((out, b * ncam, n, pd))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn u8_conversion_is_channel_first_and_scaled() {
        let img: Vec<u8> = vec![0, 128, 255, 10, 20, 30]; // 1 x 2 pixels
        let t = hwc_u8_to_tensor(&[&img], 1, 2).unwrap();
        assert_eq!(t.dims(), &[1, 3, 1, 2]);
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let e = [0.0, 10.0, 128.0, 20.0, 255.0, 30.0].map(|x: f32| x / 255.0);
        assert!(v.iter().zip(e).all(|(a, b)| (a - b).abs() < 1e-7));
        assert!(hwc_u8_to_tensor(&[&img[..5]], 1, 2).is_err());
    }

    #[test]
    fn patches_match_reshape_permute_reference() {
        let (b, s, p) = (2, 8, 4);
        let vals: Vec<f32> = (0..b * 3 * s * s).map(|i| (i % 255) as f32 / 255.0).collect();
        let x = Tensor::from_vec(vals, (b, 3, s, s), &Device::Cpu).unwrap();
        let ours = patchify(&x, None, s, p).unwrap();
        let reference = x
            .reshape((b, 3, s / p, p, s / p, p))
            .unwrap()
            .permute((0, 2, 4, 1, 3, 5))
            .unwrap()
            .reshape((b, (s / p) * (s / p), 3 * p * p))
            .unwrap()
            .affine(2.0, -1.0)
            .unwrap();
        let d = (ours - reference).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(d < 1e-6);
    }

    #[test]
    fn wrist_rows_interleave_and_shapes_are_checked() {
        let dev = Device::Cpu;
        let a = Tensor::zeros((2, 3, 8, 8), candle_core::DType::F32, &dev).unwrap();
        let w = Tensor::ones((2, 3, 8, 8), candle_core::DType::F32, &dev).unwrap();
        let p = patchify(&a, Some(&w), 8, 4).unwrap();
        assert_eq!(p.dims(), &[4, 4, 48]);
        let rows = p.max_keepdim(2).unwrap().max_keepdim(1).unwrap().flatten_all().unwrap();
        assert_eq!(rows.to_vec1::<f32>().unwrap(), vec![-1.0, 1.0, -1.0, 1.0]);
        assert!(patchify(&a, None, 16, 4).is_err());
        let bad = Tensor::zeros((2, 8, 8, 3), candle_core::DType::F32, &dev).unwrap();
        assert!(patchify(&bad, None, 8, 4).is_err());
    }
}
