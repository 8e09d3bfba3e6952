//! Frames stored inside LeRobot parquet files: PNG (LeRobot's image writer) or JPEG bytes,
//! decoded to RGB, and PNG encoding for our writer.

use image::ImageEncoder;

use crate::format::Image;

/// Decodes PNG / JPEG bytes to an RGB frame (grey or RGBA converted).
pub fn decode(bytes: &[u8]) -> Result<Image, String> {
    let img = image::load_from_memory(bytes).map_err(|e| format!("not a PNG / JPEG frame: {e}"))?;
    let rgb = img.into_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    Ok(Image { h, w, data: rgb.into_raw() })
}

/// Encodes an RGB frame as PNG (fast compression: these files are written once per dataset and
/// read many times, and PNG decoding speed barely depends on the level).
pub fn encode_png(img: &Image) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(img.data.len() / 2);
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Adaptive,
    );
    enc.write_image(&img.data, img.w as u32, img.h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| format!("PNG encoding: {e}"))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_is_exact_and_garbage_is_refused() {
        let data: Vec<u8> = (0..5 * 7 * 3).map(|i| (i * 13 % 256) as u8).collect();
        let img = Image::new(5, 7, data).unwrap();
        let back = decode(&encode_png(&img).unwrap()).unwrap();
        assert_eq!(back, img);
        assert!(decode(b"not an image").unwrap_err().contains("PNG / JPEG"));
    }
}
