//! The contact sheet `vla augment` writes next to its output (paper §IV Step 2, for people): for
//! the first grafted demo of every tail task, its source head demo's first, middle and last
//! frames of the segment beside the grafted demo's frames at the same steps. The robot is in the
//! same pose in both groups, so the difference is the swapped object.
use anyhow::{bail, Context, Result};
use data::apa::contact_sheet::{compose, scale_for, SheetLayout};
use data::format::{AttrValue, DatasetReader, Image};
use std::path::{Path, PathBuf};

/// What one row shows.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Row {
    pub tail_file: PathBuf,
    pub head_file: PathBuf,
    pub head_demo: String,
    pub steps: [usize; 3],
}

fn text(extra: &std::collections::BTreeMap<String, AttrValue>, key: &str, file: &Path) -> Result<String> {
    match extra.get(key) {
        Some(AttrValue::Text(t)) => Ok(t.clone()),
        _ => bail!("{}: demo 0 has no {key} attribute (not written by `vla augment`)", file.display()),
    }
}

/// Writes `path` (PNG, atomically) from the first demo of each augmented file.
pub fn write(files: &[PathBuf], path: &Path) -> Result<Vec<Row>> {
    let mut tiles: Vec<(Vec<Image>, Vec<Image>)> = Vec::new();
    let mut rows = Vec::new();
    for f in files {
        let r = DatasetReader::open(f).with_context(|| format!("opening {}", f.display()))?;
        if r.num_demos() == 0 {
            continue;
        }
        let extra = r.demo_extra(0)?;
        let head_file = PathBuf::from(text(&extra, "apa_head_file", f)?);
        let head_demo = text(&extra, "apa_head_demo", f)?;
        let h = DatasetReader::open(&head_file)
            .with_context(|| format!("opening the source file {}", head_file.display()))?;
        let hi = h
            .demo_names()
            .iter()
            .position(|n| *n == head_demo)
            .with_context(|| format!("{} has no {head_demo}", head_file.display()))?;
        let len = r.demo_len(0)?;
        let steps = [0, len / 2, len.saturating_sub(1)];
        let src = steps.iter().map(|&t| h.frame(hi, t)).collect::<std::result::Result<Vec<_>, _>>()?;
        let graft = steps.iter().map(|&t| r.frame(0, t)).collect::<std::result::Result<Vec<_>, _>>()?;
        tiles.push((src, graft));
        rows.push(Row { tail_file: f.clone(), head_file, head_demo, steps });
    }
    if tiles.is_empty() {
        bail!("no augmented demos to show");
    }
    let size = tiles[0].0[0].w;
    let refs: Vec<(Vec<&Image>, Vec<&Image>)> =
        tiles.iter().map(|(s, g)| (s.iter().collect(), g.iter().collect())).collect();
    let layout = SheetLayout { scale: scale_for(size, 160), ..Default::default() };
    let img = compose(&refs, layout)?;
    let rgb = image::RgbImage::from_raw(img.w as u32, img.h as u32, img.data).context("contact sheet buffer size")?;
    let tmp = path.with_extension("png.tmp");
    rgb.save_with_format(&tmp, image::ImageFormat::Png).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(rows)
}
