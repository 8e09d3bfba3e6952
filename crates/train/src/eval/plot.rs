//! Bar charts as PNG: per-task success rates with their 95% intervals (`success.png`) and the
//! relative degradation of Fig. 1 (`degradation.png`), head and tail tasks in two colours;
//! `grouped` draws several series per task (`vla report`'s Fig. 1, 2 and 4), on the same
//! `render_png` boilerplate.
//!
//! Drawn with `plotters` on its bitmap backend; text goes through `ab_glyph` with a TrueType font
//! from the system (`VLA_FONT`, else DejaVu Sans from Debian's `fonts-dejavu-core`, which
//! scripts/setup.sh installs). Without a font the bars are still drawn, without any text.
use super::error::{EvalError, Result};
use data::analysis::groups::Group;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::OnceLock;

/// One bar: a value in percent, optionally with an interval.
#[derive(Debug, Clone)]
pub struct Bar {
    pub label: String,
    pub value: f64,
    pub interval: Option<(f64, f64)>,
    pub group: Group,
}

const HEAD: RGBColor = RGBColor(31, 119, 180);
const TAIL: RGBColor = RGBColor(255, 127, 14);
const OTHER: RGBColor = RGBColor(140, 140, 140);

fn colour(g: Group) -> RGBColor {
    match g {
        Group::Head => HEAD,
        Group::Tail => TAIL,
        Group::Other => OTHER,
    }
}

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a sans-serif font once; false when none was found.
pub(crate) fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let env = std::env::var("VLA_FONT").ok();
        for p in env.iter().map(String::as_str).chain(FONT_PATHS.iter().copied()) {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        tracing::warn!(
            "no TrueType font found (install fonts-dejavu-core or set VLA_FONT); charts are drawn without text"
        );
        false
    })
}

fn plot_err(path: &Path) -> impl Fn(String) -> EvalError + '_ {
    move |message| EvalError::Plot { path: path.to_path_buf(), message }
}

/// Draws `bars` into `path` (PNG, written to a temporary name and renamed).
pub fn bar_chart(path: &Path, title: &str, y_label: &str, bars: &[Bar], y_range: (f64, f64)) -> Result<()> {
    if bars.is_empty() {
        return Err(plot_err(path)("nothing to plot".into()));
    }
    let size = ((90 * bars.len() as u32 + 180).max(640), 480u32);
    render_png(path, size, |root, text| {
        if text {
            draw_labelled(root, title, y_label, bars, y_range)
        } else {
            draw_plain(root, bars, y_range)
        }
    })
}

/// The boilerplate every chart shares: a white `w` x `h` bitmap, `draw(area, text)` (`text`:
/// a font is registered, so labels can be drawn), saved as PNG to a temporary name and renamed
/// to `path`.
pub(crate) fn render_png(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>, bool) -> DrawResult,
) -> Result<()> {
    let fail = plot_err(path);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        draw(&root, font_ready()).map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let tmp = path.with_extension("png.tmp");
    image::save_buffer_with_format(&tmp, &buf, w, h, image::ExtendedColorType::Rgb8, image::ImageFormat::Png)
        .map_err(|e| fail(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(EvalError::io(path))
}

pub(crate) type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// The series legend every chart draws: upper right, boxed, on translucent white.
pub(crate) fn draw_legend<'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
    font_px: u32,
) -> DrawResult {
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .label_font(("sans-serif", font_px))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

fn draw_labelled(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    y_label: &str,
    bars: &[Bar],
    (lo, hi): (f64, f64),
) -> DrawResult {
    let n = bars.len();
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 16))
        .margin(14)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d((0..n).into_segmented(), lo..hi)?;
    let label = |v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => bars.get(*i).map(|b| b.label.clone()).unwrap_or_default(),
        SegmentValue::Last => String::new(),
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_labels(n)
        .x_label_formatter(&label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .draw()?;
    for g in [Group::Head, Group::Tail, Group::Other] {
        if !bars.iter().any(|b| b.group == g) {
            continue;
        }
        let c = colour(g);
        chart
            .draw_series(bars.iter().enumerate().filter(|(_, b)| b.group == g).map(|(i, b)| {
                let mut r =
                    Rectangle::new([(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), b.value)], c.filled());
                r.set_margin(0, 0, 10, 10);
                r
            }))?
            .label(g.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], c.filled()));
    }
    chart.draw_series(bars.iter().enumerate().filter_map(|(i, b)| {
        b.interval
            .map(|(l, u)| ErrorBar::new_vertical(SegmentValue::CenterOf(i), l, b.value, u, BLACK.stroke_width(1), 10))
    }))?;
    let style = TextStyle::from(("sans-serif", 13).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
    let top = |b: &Bar| b.interval.map(|(_, u)| u).unwrap_or(b.value).max(b.value).max(0.0);
    chart.draw_series(bars.iter().enumerate().map(|(i, b)| {
        Text::new(format!("{:.0}", b.value), (SegmentValue::CenterOf(i), top(b) + 0.02 * (hi - lo)), style.clone())
    }))?;
    draw_legend(&mut chart, 14)?;
    Ok(())
}

/// Bars only, for machines without a font.
fn draw_plain(root: &DrawingArea<BitMapBackend<'_>, Shift>, bars: &[Bar], (lo, hi): (f64, f64)) -> DrawResult {
    let (w, h) = root.dim_in_pixel();
    let (left, right, top, bottom) = (40i32, w as i32 - 20, 20i32, h as i32 - 30);
    let y = |v: f64| bottom - ((v - lo) / (hi - lo) * f64::from(bottom - top)) as i32;
    let slot = (right - left) / bars.len() as i32;
    root.draw(&PathElement::new(vec![(left, y(0.0)), (right, y(0.0))], BLACK))?;
    for (i, b) in bars.iter().enumerate() {
        let x0 = left + i as i32 * slot + slot / 8;
        let x1 = left + (i as i32 + 1) * slot - slot / 8;
        root.draw(&Rectangle::new([(x0, y(0.0)), (x1, y(b.value))], colour(b.group).filled()))?;
        if let Some((l, u)) = b.interval {
            let xc = (x0 + x1) / 2;
            root.draw(&PathElement::new(vec![(xc, y(l)), (xc, y(u))], BLACK))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charts_are_written_as_png() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.png");
        let bars = vec![
            Bar { label: "T1".into(), value: 56.7, interval: Some((40.0, 70.0)), group: Group::Head },
            Bar { label: "T4".into(), value: -12.0, interval: None, group: Group::Tail },
        ];
        bar_chart(&p, "success", "%", &bars, (-20.0, 105.0)).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.width(), 640);
        // Both colours made it onto the image.
        let has = |c: RGBColor| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
        assert!(has(HEAD) && has(TAIL));
        assert!(bar_chart(&p, "x", "%", &[], (0.0, 1.0)).is_err());
    }
}
