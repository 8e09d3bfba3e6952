//! `Image` (one HxWx3 u8 frame) and `ImageConvention` (how a file stores frames).
//!
//! Image orientation: robosuite renders with OpenGL's bottom-left origin ("opengl"), so official
//! LIBERO files hold upside-down frames. Everything in memory here is upright. "Upright" follows
//! this project's simulator bridge (crates/sim/python/vla_bridge.py) and OpenVLA's LIBERO
//! preprocessing: rotate by 180 degrees (flip both axes). robosuite's own "opencv" macro flips
//! rows only, so our upright frames are the horizontal mirror of robosuite-"opencv" renders;
//! what matters for training is that dataset frames and simulator frames agree, and they do.

/// Orientation of the frames stored in a file (`data@macros_image_convention`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageConvention {
    /// Upside down, as robosuite renders them (official LIBERO files).
    OpenGl,
    /// Upright (what our writer stores by default).
    #[default]
    OpenCv,
}

impl ImageConvention {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::OpenGl => "opengl",
            Self::OpenCv => "opencv",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s.trim() {
            "opengl" => Some(Self::OpenGl),
            "opencv" => Some(Self::OpenCv),
            _ => None,
        }
    }

    /// Turns a frame stored in this convention upright, in place (its own inverse).
    pub fn to_upright(self, img: &mut Image) {
        if self == Self::OpenGl {
            img.rotate_180();
        }
    }

    /// Turns an upright frame into this convention, in place.
    pub fn from_upright(self, img: &mut Image) {
        self.to_upright(img);
    }
}

/// One HxWx3 u8 frame, row-major, upright unless a function says otherwise.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub h: usize,
    pub w: usize,
    pub data: Vec<u8>,
}

impl Image {
    /// Checks `data.len() == h*w*3`.
    pub fn new(h: usize, w: usize, data: Vec<u8>) -> Result<Self, String> {
        if data.len() != h * w * 3 {
            return Err(format!("image {h}x{w}x3 needs {} bytes, got {}", h * w * 3, data.len()));
        }
        Ok(Self { h, w, data })
    }

    pub fn zeros(h: usize, w: usize) -> Self {
        Self { h, w, data: vec![0; h * w * 3] }
    }

    /// RGB of pixel (y, x). Panics past the edge like slice indexing.
    pub fn pixel(&self, y: usize, x: usize) -> [u8; 3] {
        let i = (y * self.w + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Rotates by 180 degrees (flips both axes): pixel (y, x) goes to (h-1-y, w-1-x).
    pub fn rotate_180(&mut self) {
        let n = self.h * self.w;
        let d = &mut self.data[..n * 3];
        for i in 0..n / 2 {
            let j = n - 1 - i;
            for c in 0..3 {
                d.swap(i * 3 + c, j * 3 + c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotate_180_moves_pixels_and_is_an_involution() {
        let data: Vec<u8> = (0..2 * 3 * 3).map(|v| v as u8).collect();
        let orig = Image::new(2, 3, data).unwrap();
        let mut r = orig.clone();
        r.rotate_180();
        for y in 0..2 {
            for x in 0..3 {
                assert_eq!(r.pixel(y, x), orig.pixel(1 - y, 2 - x));
            }
        }
        r.rotate_180();
        assert_eq!(r, orig);
        // odd pixel count: the centre stays put
        let mut odd = Image::new(1, 3, (0..9).collect()).unwrap();
        odd.rotate_180();
        assert_eq!(odd.data, vec![6, 7, 8, 3, 4, 5, 0, 1, 2]);
    }

    #[test]
    fn convention_round_trip() {
        assert_eq!(ImageConvention::parse("opengl"), Some(ImageConvention::OpenGl));
        assert_eq!(ImageConvention::parse("opencv"), Some(ImageConvention::OpenCv));
        assert_eq!(ImageConvention::parse("OpenGL"), None);
        let up = Image::new(1, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        let mut g = up.clone();
        ImageConvention::OpenGl.from_upright(&mut g);
        assert_eq!(g.data, vec![4, 5, 6, 1, 2, 3]);
        ImageConvention::OpenGl.to_upright(&mut g);
        assert_eq!(g, up);
        let mut c = up.clone();
        ImageConvention::OpenCv.to_upright(&mut c);
        assert_eq!(c, up);
    }
}
