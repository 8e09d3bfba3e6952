//! A contact sheet for looking at grafted demos (paper §IV Step 2): one row per demo, the source
//! head demo's frames on the left and the grafted demo's frames at the same steps on the right,
//! so the swapped object is seen in the same robot pose. Tiles are scaled up by an integer
//! factor (nearest neighbour) so that 64-pixel frames stay readable.
use super::{ApaError, Result};
use crate::format::Image;

/// Layout of a sheet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SheetLayout {
    /// Integer upscaling of every tile.
    pub scale: usize,
    /// Pixels between tiles.
    pub gap: usize,
    /// Extra pixels between the source group and the grafted group of a row.
    pub group_gap: usize,
    pub background: [u8; 3],
}

impl Default for SheetLayout {
    fn default() -> Self {
        Self { scale: 1, gap: 2, group_gap: 10, background: [255, 255, 255] }
    }
}

/// The smallest integer scale that makes a `size`-pixel tile at least `min_px` wide.
pub fn scale_for(size: usize, min_px: usize) -> usize {
    if size == 0 {
        return 1;
    }
    min_px.div_ceil(size).max(1)
}

/// Composes rows of (source tiles, grafted tiles). Every tile must have the same size and every
/// row the same numbers of tiles.
pub fn compose(rows: &[(Vec<&Image>, Vec<&Image>)], l: SheetLayout) -> Result<Image> {
    let bad = |reason: String| ApaError::Parameter { name: "contact sheet", reason };
    let first = rows.first().and_then(|(s, g)| s.first().or(g.first())).ok_or_else(|| bad("no tiles".into()))?;
    let (h, w) = (first.h, first.w);
    let (ns, ng) = (rows[0].0.len(), rows[0].1.len());
    if l.scale == 0 {
        return Err(bad("scale must be at least 1".into()));
    }
    for (i, (s, g)) in rows.iter().enumerate() {
        if s.len() != ns || g.len() != ng {
            return Err(bad(format!("row {i} has {}+{} tiles, row 0 has {ns}+{ng}", s.len(), g.len())));
        }
        if let Some(t) = s.iter().chain(g.iter()).find(|t| (t.h, t.w) != (h, w)) {
            return Err(bad(format!("row {i}: a {}x{} tile among {h}x{w} tiles", t.h, t.w)));
        }
    }
    let (th, tw) = (h * l.scale, w * l.scale);
    let n = ns + ng;
    let width = l.gap + n * (tw + l.gap) + if ns > 0 && ng > 0 { l.group_gap } else { 0 };
    let height = l.gap + rows.len() * (th + l.gap);
    let mut out = Image { h: height, w: width, data: l.background.repeat(width * height) };
    for (r, (s, g)) in rows.iter().enumerate() {
        let y0 = l.gap + r * (th + l.gap);
        for (c, tile) in s.iter().chain(g.iter()).enumerate() {
            let x0 = l.gap + c * (tw + l.gap) + if c >= ns && ns > 0 { l.group_gap } else { 0 };
            for y in 0..th {
                for x in 0..tw {
                    let src = ((y / l.scale) * w + x / l.scale) * 3;
                    let dst = ((y0 + y) * width + x0 + x) * 3;
                    out.data[dst..dst + 3].copy_from_slice(&tile.data[src..src + 3]);
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tile(v: u8) -> Image {
        Image { h: 2, w: 3, data: vec![v; 18] }
    }

    #[test]
    fn tiles_land_where_the_layout_says() {
        let (a, b, c) = (tile(10), tile(20), tile(30));
        let l = SheetLayout { scale: 2, gap: 1, group_gap: 3, background: [0, 0, 0] };
        let img = compose(&[(vec![&a], vec![&b, &c]), (vec![&c], vec![&a, &b])], l).unwrap();
        assert_eq!((img.w, img.h), (1 + 3 * (6 + 1) + 3, 1 + 2 * (4 + 1)));
        assert_eq!(img.pixel(1, 1), [10, 10, 10]);
        assert_eq!(img.pixel(4, 6), [10, 10, 10], "scaled tile spans 6 columns");
        assert_eq!(img.pixel(1, 7), [0, 0, 0], "gap");
        assert_eq!(img.pixel(1, 1 + 7 + 3), [20, 20, 20], "first grafted tile after the group gap");
        assert_eq!(img.pixel(6, 1), [30, 30, 30], "second row");
        assert_eq!(scale_for(64, 128), 2);
        assert_eq!(scale_for(128, 128), 1);
        assert_eq!(scale_for(100, 128), 2);
    }

    #[test]
    fn mismatched_tiles_are_refused() {
        let (a, big) = (tile(1), Image { h: 4, w: 4, data: vec![0; 48] });
        assert!(compose(&[], SheetLayout::default()).is_err());
        assert!(compose(&[(vec![&a], vec![&big])], SheetLayout::default()).is_err());
        assert!(compose(&[(vec![&a], vec![&a]), (vec![&a], vec![])], SheetLayout::default()).is_err());
    }
}
